"""A run's summary: summary.json's keys in their order, and read back from the file as it was written."""

import dataclasses as dc
import json

import numpy as np
import pytest

from drake_mpccbf.hardware.hil import HilSummary, LoopTiming
from drake_mpccbf.run_values import OdometrySummary, PoseError, RunSummary
from drake_mpccbf.runs.folder import to_strict_json

KEYS = [  # docs/guide/run-folder.md
    "scenario",
    "perception",
    "lidar_fault_injection",
    "reached",
    "time_to_goal_s",
    "final_error",
    "final_error_norm",
    "goal_tolerance",
    "min_h",
    "min_clearance_m",
    "min_body_gap_m",
    "collided",
    "keep_out_entries_by_own_motion",
    "moves_toward_obstacle_inside_keep_out",
    "stop_reason",
    "fallback_steps",
    "blind_steps",
    "blind_reasons",
    "steps",
    "max_abs_v",
    "max_abs_omega",
    "plant",
    "robot_profile",
    "mismatch_study",
    "commands_outside_wheel_limits",
    "min_dcbf_margin",
    "solve_time_ms",
    "step_time_ms",
    "step_time_after_first_ms",
    "solver",
    "horizon",
]
ESTIMATOR_KEYS = [
    "position_rmse_m",
    "radius_error_m",
    "velocity_rmse_mps",
    "samples",
    "detection_rate",
    "false_track_scans",
    "first_detection_s",
    "time_per_scan_ms",
]
SENSOR_KEYS = [
    "scans_judged",
    "healthy_scans",
    "unhealthy_scans",
    "unverifiable_scans",
    "unplaced_scans",
    "last_unplaced_reason",
    "returned_fraction_median",
    "range_noise_median_m",
    "warning",
    "max_scan_age_s",
    "max_estimate_age_s",
]
DRIFT = OdometrySummary(
    reached=True,
    final_error=PoseError(0.01, 0.02, 0.03),
    final_drift_m=0.12,
    max_drift_m=0.15,
    final_heading_drift_rad=0.04,
)


def _written(data: dict) -> dict:
    """What a strict JSON file of ``data`` reads back as."""
    return json.loads(to_strict_json(data))


def test_summary_json_keys_in_order(run_scenario):
    oracle = run_scenario("paper-static", "perception=oracle").summary.to_json()
    assert list(oracle) == [*KEYS, "beyond_tables_steps", "time_capped_steps"]
    assert list(oracle["final_error"]) == ["x", "y", "theta"] and list(oracle["solve_time_ms"]) == [
        "median",
        "p95",
        "max",
    ]
    lidar = run_scenario("paper-dynamic", "lidar.noise_std=0.01").summary.to_json()
    assert list(lidar) == [*KEYS, "estimator", "sensor", "beyond_tables_steps", "time_capped_steps"]
    assert list(lidar["estimator"]) == ESTIMATOR_KEYS and list(lidar["sensor"]) == SENSOR_KEYS
    assert lidar["estimator"]["first_detection_s"] == [0.4] and list(lidar["estimator"]["time_per_scan_ms"]) == [
        "median",
        "p95",
    ]
    drifting = dc.replace(run_scenario("paper-static", "perception=oracle").summary, odometry=DRIFT).to_json()
    assert list(drifting) == [*KEYS, "odometry", "beyond_tables_steps", "time_capped_steps"]
    assert drifting["odometry"]["final_error"] == {"x": 0.01, "y": 0.02, "theta": 0.03}


def test_a_summary_reads_back_from_its_file(run_scenario):
    lidar = run_scenario("paper-dynamic", "lidar.noise_std=0.01").summary
    drifting = dc.replace(run_scenario("paper-static", "perception=oracle").summary, odometry=DRIFT)
    for summary in (lidar, drifting):
        assert RunSummary.from_json(_written(summary.to_json())) == summary


def test_arrived_is_by_the_odometry_when_it_drifts(run_scenario):
    summary = run_scenario("paper-static", "perception=oracle").summary
    assert summary.arrived and summary.reached
    missed = dc.replace(summary, reached=False)
    assert not missed.arrived
    assert dc.replace(missed, odometry=DRIFT).arrived  # it stopped where its odometry said the goal is
    assert not dc.replace(summary, odometry=dc.replace(DRIFT, reached=False)).arrived


def test_a_hil_summary_is_the_run_summary_and_the_link(run_scenario):
    run = run_scenario("paper-dynamic", "lidar.noise_std=0.01").summary
    timing = LoopTiming(samples=3, median=100.0, p99=101.5, max=102.0)
    hil = HilSummary(
        run=run,
        domain_id=7,
        stamped=False,
        lost="",
        warm_up_s=0.5,
        start_acknowledged=True,
        time_s=27.6,
        final_pose=(2.9, 3.1, 0.8),
        last_blind_reason="",
        loop_interval_ms=timing,
        loop_jitter_ms=dc.replace(timing, median=0.2),
        round_trip_ms=dc.replace(timing, samples=27),
        odometry_rejected=0,
        scans_refused={"ranges": 2},
        scans_stamped_by_arrival=0,
        odometry_taken_as_it_came=1,
        zero_commands={"goal reached": 1},
        bag_path="run/run.mcap",
        bag_messages={"/cmd_vel": 277},
    )
    data = hil.to_json()
    link = [
        "lost",
        "warm_up_s",
        "start_acknowledged",
        "time_s",
        "final_pose",
        "min_h_static",
        "last_blind_reason",
        "loop_interval_ms",
        "loop_jitter_ms",
        "round_trip_ms",
        "odometry_rejected",
        "scans_refused",
        "scans_stamped_by_arrival",
        "odometry_taken_as_it_came",
        "zero_commands",
        "bag",
    ]
    run_keys = [*KEYS[1:], "estimator", "sensor", "beyond_tables_steps", "time_capped_steps"]
    assert list(data) == ["scenario", "domain_id", "stamped", *run_keys, *link]
    assert data["min_h_static"] == run.min_h and data["bag"] == {"path": "run/run.mcap", "messages": {"/cmd_vel": 277}}
    assert HilSummary.from_json(_written(data)) == hil


def test_step_times_hold_the_whole_sample_and_the_estimator(run_scenario):
    from drake_mpccbf.runs.metrics import step_work_s

    result = run_scenario("paper-dynamic", "lidar.noise_std=0.01")
    s, summary = result.signals, result.summary
    sampled = np.isfinite(s["solve_time_s"])
    # The whole sample holds its parts: the planner's reference and the solve.
    assert np.all(s["step_time_s"][sampled] > s["solve_time_s"][sampled] + s["plan_time_s"][sampled])
    work = step_work_s(s)
    assert np.all(work[:-1] >= s["step_time_s"][:-1]) and np.isnan(work[-1])
    # Every estimator update lands in one period: the periods hold the controller's samples and all of them.
    assert np.nansum(work) == pytest.approx(np.nansum(s["step_time_s"]) + np.sum(s["estimator_time_s"]))
    times = summary.step_time_ms
    assert 0 < times.median <= times.p99 <= times.max == pytest.approx(1e3 * np.nanmax(work))
    assert summary.step_time_after_first_ms.max <= times.max
