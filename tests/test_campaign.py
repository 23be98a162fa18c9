from types import SimpleNamespace

import numpy as np
import pytest

from drake_mpccbf.cli import main
from drake_mpccbf.verification.campaign import (
    CONTROLLERS,
    FAMILIES,
    MIN_BODY_GAP_M,
    TIMING_COLUMNS,
    RunSpec,
    aggregate,
    campaign_scenario,
    campaign_specs,
    run_campaign,
    run_spec,
)


def test_families_are_seeded_and_shaped():
    for family in FAMILIES:
        a, b = campaign_scenario(family, 3, "oracle"), campaign_scenario(family, 3, "lidar")
        assert a.obstacles == b.obstacles and a.start == b.start  # same scenario for both perception modes
        assert campaign_scenario(family, 4, "oracle").obstacles != a.obstacles
    speeds = {
        f: [np.linalg.norm(o.velocity) for i in range(20) for o in campaign_scenario(f, i, "oracle").obstacles]
        for f in FAMILIES
    }
    assert max(speeds["static"]) == 0.0
    assert 0.05 <= min(speeds["crossing"]) and max(speeds["crossing"]) <= 0.15
    assert min(speeds["fast"]) > 0.22  # faster than the robot
    for family in FAMILIES:  # solid bodies the LiDAR can separate: no two obstacles ever touch
        for i in range(20):
            obstacles = campaign_scenario(family, i, "oracle").obstacles
            for t in np.arange(0.0, 40.0, 0.1):
                for j, a in enumerate(obstacles):
                    for b in obstacles[j + 1 :]:
                        offset = np.subtract(a.position, b.position) + t * np.subtract(a.velocity, b.velocity)
                        assert np.linalg.norm(offset) - a.radius - b.radius >= MIN_BODY_GAP_M - 1e-9
    with pytest.raises(ValueError, match="unknown family 'sideways'"):
        campaign_scenario("sideways", 0, "oracle")


def _without_timing(rows):
    return [{k: v for k, v in row.to_json().items() if k not in TIMING_COLUMNS} for row in rows]


SMALL = ("mpc_cbf", "cbvf_qp")


@pytest.fixture(scope="module")
def small_campaign():
    # one controller of each kind, one with each barrier (CONTROLLERS has them all)
    specs = campaign_specs(1, families=("crossing", "fast"), perceptions=("oracle",), controllers=SMALL)
    return specs, run_campaign(specs, workers=1, progress=False)


def test_results_do_not_depend_on_the_number_of_workers(small_campaign):
    specs, serial = small_campaign
    parallel = run_campaign(specs, workers=2, progress=False)
    assert _without_timing(parallel) == _without_timing(serial)


def test_same_results_on_a_dask_local_cluster(small_campaign):
    from distributed import LocalCluster

    specs, serial = small_campaign
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        on_dask = run_campaign(specs, scheduler=cluster.scheduler_address, progress=False)
    assert _without_timing(on_dask) == _without_timing(serial)


def test_aggregate_rates(small_campaign):
    _, rows = small_campaign
    table = aggregate(rows)
    assert {(t.family, t.controller) for t in table} == {(f, c) for f in ("crossing", "fast") for c in SMALL}
    assert set(SMALL) <= set(CONTROLLERS)
    for entry, row in zip(table, sorted(rows, key=lambda r: (r.spec.family, r.spec.controller)), strict=True):
        assert entry.runs == 1 and entry.success_rate == float(row.success)
        assert entry.min_clearance_m == row.min_clearance_m and entry.fallback_steps == row.fallback_steps
    for row in rows:  # how near the goal position each run ended: inside the tolerance where it arrived
        assert 0.0 <= row.final_distance_m < 2.6 and (row.final_distance_m < 0.15 or not row.reached)


def test_compare_cli_writes_tables_and_figures(tmp_path, capsys):
    args = ["compare", "--out", str(tmp_path), "--scenarios-per-family", "1", "--family", "head_on"]
    assert main(args + ["--perception", "oracle", "--workers", "1", "--quiet"]) == 0
    assert (tmp_path / "comparison.csv").read_text().count("\n") == 5  # header + 4 controllers (N = 20: fast, mixed)
    page = (tmp_path / "comparison.md").read_text()
    assert "| head_on | oracle | mpc_cbf | 1 |" in page
    title, blank, date, commit, machine, libraries, command, robot, blank_after = page.splitlines()[:9]
    assert (title, blank, robot, blank_after) == ("# MPC-CBF vs CBF-QP: 4 runs", "", "- robot: ideal (ideal plant)", "")
    assert date.startswith("- date: ") and date.endswith(" UTC") and commit.startswith("- commit: ")
    assert machine.startswith("- machine: ") and "cores, Python" in machine and libraries.startswith("- libraries: ")
    assert command == f"- command: `drake-mpccbf {' '.join(args)} --perception oracle --workers 1 --quiet`"
    for figure in ("success_vs_speed.png", "clearance.png"):
        assert (tmp_path / figure).read_bytes()[:4] == b"\x89PNG"
    report = (tmp_path / "report.html").read_text()
    assert "<td>head_on</td>" in report and "src='clearance.png'" in report


def test_crossing_84_with_lidar_outruns_the_obstacle_it_runs_ahead_of():
    # A one-step least-unsafe fallback would keep turning the robot across the obstacle's path, into the
    # keep-out circle (min h -0.008 m^2 after 21 fallback steps).
    row = run_spec(RunSpec("crossing", 84, "lidar", "mpc_cbf"))
    assert row.success and row.min_h >= 0.0
    assert row.fallback_steps <= 10  # 3 with the estimates' keep-out fixed at their stamp, 9 grown with age


def test_mixed_24_on_the_burger_with_lidar_is_not_driven_into_a_mover_by_a_phantom():
    # A tentative track (a fit across two statics, r 0.58 m) coasted hidden for 3 s would grow its keep-out by
    # 3 sigma at 1.5 m/s until it held the robot, and the kernel fallback would flee it into a real mover
    # (min h -0.145, a collision). A hidden tentative track dies at its second scan without a detection.
    row = run_spec(RunSpec("mixed", 24, "lidar", "mpc_cbf_viability", overrides=("robot_profile=burger",)))
    assert not row.collision and row.min_h >= 0.0 and row.reached


def test_a_campaign_on_another_plant_draws_the_same_scenarios():
    overrides = ("robot_profile=burger",)
    default, burger = (
        campaign_scenario("mixed", 7, "oracle"),
        campaign_scenario("mixed", 7, "oracle", seed=0, overrides=overrides),
    )
    assert burger.plant.model == "turtlebot3" and burger.robot.wheel_speed_max == 0.2097
    assert burger.obstacles == default.obstacles and burger.start == default.start
    (spec,) = campaign_specs(
        1, families=["static"], perceptions=["oracle"], controllers=["mpc_cbf"], overrides=overrides
    )
    assert spec.overrides == overrides


def test_a_drifting_run_that_stops_at_the_goal_by_its_odometry_is_no_timeout():
    """The robot can only stop where its odometry says the goal is: that run arrived (by ground truth it missed
    by the drift, which ``reached`` still says): neither a timeout nor, where it stands, a deadlock."""
    drift = (
        "robot_profile=burger",
        "plant.wheel_slip=[0.03, 0.0]",
        "plant.gyro_bias_rad_s=0.004",
        "goal_tolerance=0.05",
    )
    row = run_spec(RunSpec("static", 1, "oracle", "mpc_cbf", overrides=drift))
    assert not row.reached and row.success and not row.timeout and not row.deadlock


def test_an_unreachable_scheduler_is_refused_in_seconds_before_any_run():
    import socket
    import time

    from drake_mpccbf.verification import campaign

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{probe.getsockname()[1]}"  # closed again: nothing listens there
    started = time.monotonic()
    with pytest.raises(campaign.SchedulerError, match="Connection refused"):
        run_campaign([RunSpec("static", 0, "oracle", "mpc_cbf")], scheduler=address, progress=False)
    assert time.monotonic() - started < 5.0  # the Dask client waited 30 s


def test_a_run_counts_the_steps_beyond_the_kernel_tables_and_leaves_the_saying_to_the_campaign(monkeypatch):
    import warnings

    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.verification import campaign
    from drake_mpccbf.viability.kernel import BeyondTablesWarning

    fast = load_scenario(
        "paper-dynamic", overrides=["perception=oracle", "obstacles.0.velocity=[-0.6,-0.6]", "time_limit_s=1"]
    )
    monkeypatch.setattr(campaign, "campaign_scenario", lambda *args, **kwargs: fast)  # faster than the tables' 0.5 m/s
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        row = run_spec(RunSpec("fast", 0, "oracle", "cbvf_qp"))
    assert row.beyond_tables_steps == row.steps == 10
    assert [w for w in caught if issubclass(w.category, BeyondTablesWarning)] == []  # a worker prints nothing


def test_a_campaign_says_once_how_many_runs_met_an_obstacle_beyond_the_tables(monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    from drake_mpccbf.verification import campaign
    from drake_mpccbf.viability.kernel import BeyondTablesWarning

    monkeypatch.setattr(campaign, "ProcessPoolExecutor", ThreadPoolExecutor)
    monkeypatch.setattr(
        campaign,
        "run_spec",
        lambda spec: SimpleNamespace(spec=spec, beyond_tables_steps=spec.index, time_capped_steps=0, success=True),
    )
    with pytest.warns(BeyondTablesWarning) as caught:
        rows = run_campaign([RunSpec("fast", i, "lidar", "cbvf_qp") for i in range(4)], workers=2, progress=False)
    said = [str(w.message) for w in caught if issubclass(w.category, BeyondTablesWarning)]
    assert len(said) == 1 and "in 3 of 4 runs, at 6 steps in all" in said[0], said
    assert [row.spec.index for row in rows] == [0, 1, 2, 3]


def test_a_run_counts_the_steps_whose_solve_stopped_at_the_cpu_cap(monkeypatch):
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.mpc.problem import CPU_TIME_CAP
    from drake_mpccbf.simulation import simulate
    from drake_mpccbf.verification import campaign

    keys = ["perception=oracle", "controller.accept_feasible_reference=false", "time_limit_s=1"]
    capped = simulate(load_scenario("paper-static", overrides=[*keys, "controller.max_solve_time_s=0.000001"]))
    # Every step solves, and no IPOPT solve of this program ends within a microsecond of CPU time.
    assert capped.summary.time_capped_steps == capped.summary.steps == 10
    assert CPU_TIME_CAP in capped.signals["reason"][0]  # the fallback says why
    assert simulate(load_scenario("paper-static", overrides=keys)).summary.time_capped_steps == 0

    monkeypatch.setattr(campaign, "campaign_scenario", lambda *args, **kwargs: capped.scenario)
    assert run_spec(RunSpec("static", 0, "oracle", "mpc_cbf")).time_capped_steps == 10  # the campaign's row says it


def test_a_campaign_says_once_how_many_runs_had_a_solve_stopped_at_the_cpu_cap(monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    from drake_mpccbf.verification import campaign

    monkeypatch.setattr(campaign, "ProcessPoolExecutor", ThreadPoolExecutor)
    monkeypatch.setattr(
        campaign,
        "run_spec",
        lambda spec: SimpleNamespace(spec=spec, beyond_tables_steps=0, time_capped_steps=2 * spec.index, success=True),
    )
    with pytest.warns(campaign.TimeCapWarning) as caught:
        run_campaign([RunSpec("mixed", i, "oracle", "mpc_cbf") for i in range(3)], workers=2, progress=False)
    said = [str(w.message) for w in caught if issubclass(w.category, campaign.TimeCapWarning)]
    assert len(said) == 1 and "in 2 of 3 runs, at 6 steps in all" in said[0], said


def test_a_failed_scenario_is_searched_once_for_a_way_through_and_its_rows_say_none_was_found():
    # at 0.05 m/s the 2.35 m to the goal's tolerance take 47 s: no robot gets there in the 40 s limit
    slow = ("robot.v_max=0.05",)
    specs = [RunSpec("static", 0, perception, "cbf_qp", overrides=slow) for perception in ("oracle", "lidar")]
    rows = run_campaign(specs + [RunSpec("static", 0, "oracle", "cbf_qp")], workers=2, progress=False)
    assert [(r.success, r.way_through) for r in rows] == [(False, False), (False, False), (True, None)]
    for group in aggregate(rows[:2]):  # one run each, with the LiDAR and with the oracle
        assert (group.no_way_through, group.controller_failures, group.success_rate) == (1, 0, 0.0)
        assert np.isnan(group.passable_success_rate)


def test_an_interrupted_campaign_keeps_its_runs_and_resumes_with_the_rest(tmp_path):
    import dataclasses as dc
    import json

    from drake_mpccbf.verification.campaign import read_journal

    specs = [RunSpec("static", i, "oracle", "cbf_qp") for i in range(2)]
    journal = tmp_path / "runs.jsonl"
    rows = run_campaign(specs, workers=1, progress=False, journal=journal)
    assert read_journal(journal) == {row.spec: dc.replace(row, way_through=None) for row in rows}
    # Interrupted after the first run, with the second line cut short: the first is kept, not run again.
    first = dc.replace(rows[0], fallback_steps=999)
    journal.write_text(json.dumps(first.to_json()) + "\n" + json.dumps(rows[1].to_json())[:40])
    resumed = run_campaign(specs, workers=1, progress=False, journal=journal)
    assert resumed[0].fallback_steps == 999 and _without_timing(resumed[1:]) == _without_timing(rows[1:])
    assert set(read_journal(journal)) == set(specs)
    with pytest.raises(ValueError, match="holds 1 of another campaign's runs, the first RunSpec.*index=1"):
        run_campaign(specs[:1] + [RunSpec("static", 5, "oracle", "cbf_qp")], progress=False, journal=journal)
