"""Closed loop through the LiDAR and the estimator (the default diagram)."""

import numpy as np
import pytest

from drake_mpccbf.config import load_scenario
from drake_mpccbf.diagram import build_closed_loop
from drake_mpccbf.verification.target_matrix import target_failures


def test_default_diagram_closes_the_loop_through_the_lidar():
    loop = build_closed_loop(load_scenario("paper-static"))
    assert loop.lidar is not None and loop.estimator is not None
    oracle = build_closed_loop(load_scenario("paper-static", overrides=["perception=oracle"]))
    assert oracle.lidar is None and oracle.estimator is None


NOISY = ("lidar.noise_std=0.03", "estimator.measurement_std=0.03", "estimator.max_fit_rms=0.045")  # set together


@pytest.mark.parametrize("sensor", [("lidar.noise_std=0.01",), NOISY], ids=["1cm", "3cm"])
@pytest.mark.parametrize("name", ["paper-static", "paper-dynamic"])
def test_paper_scenarios_are_safe_with_perception(run_scenario, name, sensor):
    result = run_scenario(name, *sensor)
    s = result.summary
    assert s.perception == "lidar"
    failures = target_failures(s, name, 0.22, 2.84, tight=False)
    if sensor == NOISY:  # its 3 sigma keep-out varies by centimetres scan to scan: the MPC falls back, safely
        failures = [f for f in failures if not f.endswith("fallback steps in the static scenario")]
    assert failures == []
    assert np.all(result.signals["h_true"] >= 0)  # against the true obstacles


def test_estimator_accuracy_on_the_moving_obstacle(run_scenario):
    e = run_scenario("paper-dynamic", "lidar.noise_std=0.01").summary.estimator
    assert e.position_rmse_m <= 0.02 and e.radius_error_m <= 0.02 and e.velocity_rmse_mps <= 0.03
    assert e.detection_rate > 0.95 and e.samples > 100


def test_run_folder_keeps_scans_and_estimates(run_scenario):
    signals = run_scenario("paper-dynamic", "lidar.noise_std=0.01").signals
    S = len(signals["scan_stamp"])
    assert signals["scan_ranges"].shape[0] == S and S > 100
    assert np.all((signals["scan_beams"] >= 350) & (signals["scan_beams"] <= 360))
    np.testing.assert_allclose(np.diff(signals["scan_stamp"]), 0.2, atol=1e-9)
    assert signals["estimates"].shape[0] == len(signals["estimate_stamp"]) and signals["estimates"].shape[2] == 7


def test_crowded_scenario_completes_with_perception(run_scenario):
    scenario = load_scenario("crowded")
    assert sum(not any(o.velocity) for o in scenario.obstacles) >= 5
    moving = [o for o in scenario.obstacles if any(o.velocity)]
    assert len(moving) >= 2
    result = run_scenario("crowded")
    s = result.summary
    assert s.reached and s.min_h >= 0 and np.all(result.signals["h_true"] >= 0)
    # Both moving obstacles' paths cross the robot's path.
    path = result.signals["pose"][:, :2]
    t_end = result.signals["t"][-1]
    for o in moving:
        start = np.asarray(o.position)
        end = start + t_end * np.asarray(o.velocity)
        assert _polyline_crosses_segment(path, start, end)


def _polyline_crosses_segment(path: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    def side(p, q, r):
        return np.sign((q[0] - p[0]) * (r[..., 1] - p[1]) - (q[1] - p[1]) * (r[..., 0] - p[0]))

    s1, s2 = side(a, b, path[:-1]), side(a, b, path[1:])
    for i in np.flatnonzero(s1 * s2 < 0):
        if side(path[i], path[i + 1], a) * side(path[i], path[i + 1], b) < 0:
            return True
    return False


@pytest.mark.parametrize("heading", [0.0, 0.6])
def test_no_blind_start_next_to_an_obstacle(heading):
    # A robot that drove before the estimator confirmed the track (about 0.6 s) would enter the keep-out circle
    # when it starts within a few cm of it, facing the obstacle: it waits for the first estimate.
    from drake_mpccbf.simulation import simulate

    scenario = load_scenario(
        "paper-static", overrides=["start.x=1.03", "start.y=1.5", f"start.theta={heading}", "time_limit_s=3"]
    )
    result = simulate(scenario)
    assert result.signals["h_true"][0, 0] < 0.03  # starts 2 cm outside the keep-out circle
    assert result.summary.min_h >= 0
    np.testing.assert_allclose(result.signals["command"][0], [0.0, 0.0])  # waits for the first estimate
