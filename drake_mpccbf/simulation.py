"""Run a scenario's closed loop with Drake's Simulator and write its run folder.

Recording: a Simulator monitor samples the diagram after every step. With
only periodic events at dt, steps end exactly at the samples t_k, before
that instant's updates, so the monitor sees the pose z_k and the
diagnostics of t_{k-1}; commands are matched to samples by the diagnostics'
own time stamps. The run stops when ||z_k - z_f|| < goal_tolerance (heading
error wrapped), as in Algorithm 1, or at the time limit; the last sample's
command is zero (the robot stops there).
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_mpccbf.diagram import build_closed_loop
from drake_mpccbf.dynamics import pose_error
from drake_mpccbf.perception.health import HEALTHY, UNHEALTHY, UNVERIFIABLE
from drake_mpccbf.policy import SafePolicy
from drake_mpccbf.scenario import Scenario, dump_scenario
from drake_mpccbf.verification.run_metrics import (
    ESTIMATE_FIELDS,
    barrier_history,
    body_gap_history,
    clearance_history,
    estimator_accuracy,
    own_motion_violations,
    percentiles_ms,
    reason_counts,
)


@dc.dataclass
class RunResult:
    """A finished run: its logged signals (see ``signals``) and its summary."""

    scenario: Scenario
    signals: dict[str, np.ndarray]
    summary: dict


def simulate(
    scenario: Scenario,
    name: str = "",
    progress: bool = False,
    policy: SafePolicy | None = None,
    meshcat: Meshcat | None = None,
) -> RunResult:
    """Simulate ``scenario`` until the goal is reached or the time limit.

    ``policy``: see build_closed_loop. ``meshcat``: draw the loop there live, paced to wall-clock time.
    """
    loop = build_closed_loop(scenario, policy, meshcat)
    simulator = Simulator(loop.diagram)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    root = simulator.get_mutable_context()
    contexts = {system: system.GetMyContextFromRoot(root) for system in (loop.robot, loop.obstacles, loop.controller)}
    goal = scenario.goal.as_array()
    samples: list[tuple[float, np.ndarray, object]] = []
    diagnostics: dict[int, object] = {}
    scans: dict[float, object] = {}
    estimates: dict[float, tuple[object, object]] = {}
    reports: dict[float, object] = {}  # the estimator's diagnostics after each judged scan
    ages = {"scan": [0.0], "estimate": [0.0]}  # the oldest scan and estimate the loop ran on [s]
    if loop.lidar is not None:
        contexts[loop.lidar] = loop.lidar.GetMyContextFromRoot(root)
        contexts[loop.estimator] = loop.estimator.GetMyContextFromRoot(root)
    dt = scenario.controller.dt
    reported = [0.0]

    def monitor(context):
        t = context.get_time()
        pose = loop.robot.GetOutputPort("pose").Eval(contexts[loop.robot]).copy()
        obstacles = loop.obstacles.GetOutputPort("obstacles_W").Eval(contexts[loop.obstacles])
        samples.append((t, pose, obstacles))
        latest = loop.controller.GetOutputPort("diagnostics").Eval(contexts[loop.controller])
        if latest.mode != "idle":
            diagnostics[round(latest.time / dt)] = latest
        if loop.lidar is not None:
            scan = loop.lidar.GetOutputPort("scan").Eval(contexts[loop.lidar])
            if np.isfinite(scan.stamp):
                scans[scan.stamp] = scan
            report = loop.estimator.GetOutputPort("diagnostics").Eval(contexts[loop.estimator])
            estimate = loop.estimator.GetOutputPort("obstacles_W").Eval(contexts[loop.estimator])
            if np.isfinite(report.scan_stamp):
                reports[report.scan_stamp] = report
                if not report.blind_reason:  # a fresh view, not the last trusted one held while blind
                    estimates[report.scan_stamp] = (estimate, report)
                ages["scan"].append(report.scan_age_s)
                ages["estimate"].append(t - estimate.stamp)
        if progress and t - reported[0] >= 5.0:
            reported[0] = t
            print(f"  t = {t:5.1f} s  distance to goal {np.linalg.norm(pose_error(pose, goal)):.3f}", flush=True)
        if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance:
            return EventStatus.ReachedTermination(loop.diagram, "goal reached")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.time_limit_s)
    signals = _signals(scenario, samples, diagnostics)
    signals.update(_perception_signals(scans, estimates))
    signals.update(_health_signals(reports))
    summary = _summary(scenario, name, signals)
    if loop.lidar is not None:
        summary["sensor"] = _sensor_summary(signals, reports, ages)
    return RunResult(scenario, signals, summary)


def _health_signals(reports: dict) -> dict[str, np.ndarray]:
    """Per judged scan (H,): its stamp, verdict, beams that should return and did, wall range noise [m]."""
    if not reports:
        return {}
    ordered = [reports[k] for k in sorted(reports)]
    return {
        "health_stamp": np.array([r.scan_stamp for r in ordered]),
        "health_verdict": np.array([r.health.verdict for r in ordered]),
        "health_expected_beams": np.array([r.health.expected_beams for r in ordered]),
        "health_returned_beams": np.array([r.health.returned_beams for r in ordered]),
        "health_range_noise_m": np.array([r.health.range_noise_m for r in ordered]),
    }


def _sensor_summary(signals: dict, reports: dict, ages: dict) -> dict:
    """What the LiDAR's health was over the run (see perception/health.py)."""
    verdicts = signals.get("health_verdict", np.zeros(0, dtype=str))
    expected = signals.get("health_expected_beams", np.zeros(0))
    judged = expected > 0
    fraction = signals["health_returned_beams"][judged] / expected[judged] if judged.any() else np.zeros(0)
    last = reports[max(reports)] if reports else None
    unverifiable = int(np.sum(verdicts == UNVERIFIABLE))
    return {
        "scans_judged": len(verdicts),
        "healthy_scans": int(np.sum(verdicts == HEALTHY)),
        "unhealthy_scans": int(np.sum(verdicts == UNHEALTHY)),
        "unverifiable_scans": unverifiable,
        "unplaced_scans": last.unplaced_scans if last else 0,
        "last_unplaced_reason": last.unplaced_reason if last else "",
        "returned_fraction_median": float(np.median(fraction)) if fraction.size else None,
        "range_noise_median_m": float(np.nanmedian(signals["health_range_noise_m"]))
        if np.isfinite(signals.get("health_range_noise_m", np.zeros(0))).any()
        else None,
        "warning": (
            f"{unverifiable} of {len(verdicts)} scans could not be judged: nothing the "
            "sensor should see (no walls in range, nothing confirmed), so a dead LiDAR would look like this "
            "empty world (docs/sensor-health.md)"
            if unverifiable
            else ""
        ),
        "max_scan_age_s": float(np.nanmax(ages["scan"])),
        "max_estimate_age_s": float(np.nanmax(ages["estimate"])),
    }


def _perception_signals(scans: dict, estimates: dict) -> dict[str, np.ndarray]:
    """Scans (S, B_max) NaN-padded and estimates (E, T_max, 7) NaN-padded; empty without LiDAR."""
    if not scans:
        return {}
    scan_list = [scans[k] for k in sorted(scans)]
    width = max(len(scan.ranges) for scan in scan_list)
    ranges = np.full((len(scan_list), width), np.nan)
    for i, scan in enumerate(scan_list):
        ranges[i, : len(scan.ranges)] = scan.ranges
    frames = [estimates[k] for k in sorted(estimates)]
    tracks = max([len(estimate) for estimate, _ in frames] + [1])
    table = np.full((len(frames), tracks, len(ESTIMATE_FIELDS)), np.nan)
    ids = np.full((len(frames), tracks), -1, dtype=int)
    for i, (estimate, _) in enumerate(frames):
        for j, o in enumerate(estimate.obstacles):
            table[i, j] = [*o.p_WO, o.radius, *o.v_WO, o.position_std(), float(o.confirmed)]
            ids[i, j] = o.track_id
    return {
        "scan_stamp": np.array([scan.stamp for scan in scan_list]),
        "scan_ranges": ranges,
        "scan_beams": np.array([len(scan.ranges) for scan in scan_list]),
        "scan_angle_min": np.array([scan.angle_min for scan in scan_list]),
        "scan_angle_increment": np.array([scan.angle_increment for scan in scan_list]),
        "estimate_stamp": np.array([estimate.stamp for estimate, _ in frames]),
        "estimates": table,
        "estimate_ids": ids,
        "estimator_time_s": np.array([report.processing_time_s for _, report in frames]),
    }


def _signals(scenario: Scenario, samples, diagnostics) -> dict[str, np.ndarray]:
    dt = scenario.controller.dt
    N = scenario.controller.horizon
    # Keep one record per sample instant (the monitor may run twice at t=0).
    by_index = {round(t / dt): (t, pose, obstacles) for t, pose, obstacles in samples}
    indices = sorted(by_index)
    K, M = len(indices), len(scenario.obstacles)
    signals = {
        "t": np.array([by_index[i][0] for i in indices]),
        "pose": np.array([by_index[i][1] for i in indices]).reshape(K, 3),
        "command": np.zeros((K, 2)),
        "obstacles_true": np.zeros((K, M, 3)),
        "fallback": np.zeros(K, dtype=bool),
        "mode": np.full(K, "", dtype="<U8"),
        "reason": np.full(K, "", dtype="<U200"),
        "solve_time_s": np.full(K, np.nan),
        "dcbf_margin": np.full(K, np.nan),
        "predicted_states": np.full((K, N + 1, 3), np.nan),
        "reference_states": np.full((K, N + 1, 3), np.nan),
    }
    for row, i in enumerate(indices):
        obstacles = by_index[i][2]
        signals["obstacles_true"][row, :, :2] = obstacles.centres()
        signals["obstacles_true"][row, :, 2] = obstacles.keep_out_radii(scenario.controller.safety_margin)
        d = diagnostics.get(i)
        if d is None or row == K - 1:
            continue
        signals["command"][row] = d.command
        signals["fallback"][row] = d.is_fallback
        signals["mode"][row] = d.mode
        signals["reason"][row] = d.fallback_reason
        signals["solve_time_s"][row] = d.solve_time_s
        signals["dcbf_margin"][row] = d.dcbf_margin
        if d.predicted_states.shape == (N + 1, 3):
            signals["predicted_states"][row] = d.predicted_states
        if d.reference_states.shape == (N + 1, 3):
            signals["reference_states"][row] = d.reference_states
    signals["h_true"] = barrier_history(signals["pose"], signals["obstacles_true"])
    return signals


def _summary(scenario: Scenario, name: str, signals: dict[str, np.ndarray]) -> dict:
    t, pose, command = signals["t"], signals["pose"], signals["command"]
    error = pose_error(pose[-1], scenario.goal.as_array())
    reached = bool(np.linalg.norm(error) < scenario.goal_tolerance)
    h = signals["h_true"]
    gaps = clearance_history(pose, signals["obstacles_true"])
    body_gap = body_gap_history(pose, signals["obstacles_true"][..., :2], [o.radius for o in scenario.obstacles])
    summary = {
        "scenario": name,
        "perception": scenario.perception,
        "reached": reached,
        "time_to_goal_s": float(t[-1]) if reached else None,
        "final_error": {"x": float(abs(error[0])), "y": float(abs(error[1])), "theta": float(abs(error[2]))},
        "final_error_norm": float(np.linalg.norm(error)),
        "goal_tolerance": scenario.goal_tolerance,
        "min_h": float(h.min()) if h.size else None,
        "min_clearance_m": float(gaps.min()) if gaps.size else None,
        "min_body_gap_m": float(body_gap.min()) if body_gap.size else None,
        "collided": bool(body_gap.size and body_gap.min() < 0),
        **own_motion_violations(pose, signals["obstacles_true"]),
        "stop_reason": _stop_reason(scenario, signals, reached),
        "fallback_steps": int(signals["fallback"].sum()),
        "blind_steps": int(np.sum(signals["mode"] == "blind")),
        "blind_reasons": reason_counts(signals["reason"][signals["mode"] == "blind"]),
        "steps": int(len(t) - 1),
        "max_abs_v": float(np.abs(command[:, 0]).max()),
        "max_abs_omega": float(np.abs(command[:, 1]).max()),
        "min_dcbf_margin": float(np.nanmin(signals["dcbf_margin"])) if len(t) > 1 else None,
        "solve_time_ms": percentiles_ms(signals["solve_time_s"]),
        "solver": scenario.controller.solver,
        "horizon": scenario.controller.horizon,
    }
    if "estimates" in signals:
        accuracy = estimator_accuracy(signals["estimate_stamp"], signals["estimates"], scenario.obstacles)
        timing = percentiles_ms(signals["estimator_time_s"])
        accuracy["time_per_scan_ms"] = {"median": timing["median"], "p95": timing["p95"]}
        summary["estimator"] = accuracy
    return summary


def _stop_reason(scenario: Scenario, signals: dict[str, np.ndarray], reached: bool) -> str:
    """Why the run ended: the goal, or the time limit and what the robot was doing then."""
    if reached:
        return "goal reached"
    mode, reason, t = signals["mode"], signals["reason"], signals["t"]
    why = f"time limit ({scenario.time_limit_s:g} s)"
    last = int(np.flatnonzero(mode != "")[-1]) if (mode != "").any() else None
    if last is None:
        return why
    if mode[last] in ("blind", "waiting"):
        since = last
        while since > 0 and mode[since - 1] == mode[last]:
            since -= 1
        what = "blind" if mode[last] == "blind" else "waiting for a first obstacle estimate"
        why += f": {what} since {t[since]:.1f} s"
        if reason[last]:
            why += f" ({reason[last]})"
    return why


def write_run_folder(result: RunResult, out_dir: Path | str, figures: bool = True) -> Path:
    """Write summary.json, signals.npz, scenario.yaml and, with ``figures``, the PNG figures,
    animation.gif, replay.html (Meshcat, offline) and report.html to out_dir."""
    from drake_mpccbf.run_folder import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", result.summary)  # strict JSON: NaN and infinities as null
    np.savez_compressed(out / "signals.npz", **result.signals)
    (out / "scenario.yaml").write_text(dump_scenario(result.scenario))
    if figures:
        from drake_mpccbf.plots import save_run_figures
        from drake_mpccbf.visualization.animation import write_animation
        from drake_mpccbf.visualization.replay import replay_frames, write_replay
        from drake_mpccbf.visualization.report import write_run_report

        frames = replay_frames(result)
        save_run_figures(result, out)
        write_animation(result, out / "animation.gif", frames)
        write_replay(result, out / "replay.html", frames)
        write_run_report(result.summary, out)
    return out
