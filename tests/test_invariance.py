import json

import numpy as np
import pytest
from scipy.stats import binom, kstest

from drake_mpccbf.barriers import keep_out_barrier
from drake_mpccbf.cli import main
from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.policy import keep_out_radii
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.invariance import (
    check_cost_decrease,
    check_one_step,
    clopper_pearson_upper,
    sample_safe_states,
)


def test_clopper_pearson_known_values():
    assert clopper_pearson_upper(0, 10) == pytest.approx(1 - 0.05 ** (1 / 10), rel=1e-9)
    assert clopper_pearson_upper(0, 10_000) == pytest.approx(2.9953e-4, rel=1e-4)
    assert clopper_pearson_upper(10, 10) == 1.0
    # The defining property: P(Binomial(n, p_upper) <= k) = 5 %.
    for k, n in ((1, 20), (5, 100), (37, 1000)):
        assert binom.cdf(k, n, clopper_pearson_upper(k, n)) == pytest.approx(0.05, abs=1e-6)
    with pytest.raises(ValueError):
        clopper_pearson_upper(0, 0)


def test_sampler_distribution():
    scenario = load_scenario("paper-static")
    states, near = sample_safe_states(
        np.random.default_rng(0), 4000, scenario, boundary_fraction=0.5, boundary_width=0.3
    )
    assert states.shape == (4000, 3) and near.sum() == 2000
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    radii = keep_out_radii(obstacles, scenario.controller, obstacles.stamp)
    h = keep_out_barrier(states[:, None, :2], obstacles.centres()[None], radii)
    assert np.all(h > 0)  # every sample is in the safe set
    w = scenario.workspace
    assert np.all(
        (states[:, 0] >= w.x_min) & (states[:, 0] <= w.x_max) & (states[:, 1] >= w.y_min) & (states[:, 1] <= w.y_max)
    )
    clearance = np.linalg.norm(states[near, :2] - obstacles.centres()[0], axis=1) - radii[0]
    assert clearance.min() >= 0 and clearance.max() <= 0.3
    assert kstest(clearance, "uniform", args=(0, 0.3)).pvalue > 0.01
    assert kstest(states[:, 2], "uniform", args=(-np.pi, 2 * np.pi)).pvalue > 0.01
    far = states[~near]
    assert kstest(far[:, 0], "uniform", args=(w.x_min, w.x_max - w.x_min)).pvalue > 0.001


def test_one_step_check_has_no_violation_on_feasible_solves():
    scenario = load_scenario("paper-dynamic", overrides=["perception=oracle"])
    states, _ = sample_safe_states(np.random.default_rng(1), 40, scenario)
    results = check_one_step(scenario, states)
    assert len(results) == 40
    assert not any(r.violation for r in results if r.mode != "fallback")


def test_one_step_check_flags_a_violation():
    # An obstacle charging at 1 m/s from right beside the robot: nothing keeps the DCBF.
    scenario = load_scenario(
        "paper-static",
        overrides=["obstacles.0.velocity=[-1.0, 0.0]", "obstacles.0.position=[0.5, 0.0]", "start.x=-0.5"],
    )
    (result,) = check_one_step(scenario, np.array([[0.0, 0.0, 0.0]]))
    assert result.mode == "fallback" and result.violation and result.margin < 0


def test_cost_decrease_check_away_from_obstacles():
    scenario = load_scenario("paper-static")
    states = np.column_stack([np.random.default_rng(2).uniform(-1, 4, (10, 2)), np.zeros(10)])
    result = check_cost_decrease(scenario, states)
    assert result.samples == 10 and 0 <= result.cost_decrease_fraction <= 1
    assert result.goal_distance_decrease_fraction >= 0.8


REPORT_KEYS = [  # an entry of invariance.json
    "scenario",
    "overrides",
    "seed",
    "plant",
    "samples",
    "near_boundary_samples",
    "feasible",
    "fallbacks",
    "violations",
    "violations_when_feasible",
    "distance_violations",
    "violation_upper_bound_95",
    "min_margin",
    "closed_loop",
    "stability",
    "kernel",
]
KERNEL_KEYS = [
    "tables_key",
    "certificate",
    "samples",
    "undecided_fraction",
    "one_step_infeasible_samples",
    "viability_infeasible_samples",
    "violations",
    "violations_inside_kernel",
    "inside_then_outside",
    "inside_then_not_inside",
    "unexplained_violations",
    "viability_condition_violations",
    "rollouts_lidar",
    "rollouts_oracle",
]


def test_verify_cli_writes_report_and_counterexamples_replay(tmp_path, capsys):
    args = ["verify", "--out", str(tmp_path), "--scenario", "paper-static", "--samples", "20", "--rollouts", "2"]
    args += ["--rollout-s", "2", "--stability-samples", "4", "--quiet"]
    assert main(args) == 0
    report = json.loads((tmp_path / "invariance.json").read_text())["paper-static"]
    assert list(report) == REPORT_KEYS and list(report["kernel"]) == KERNEL_KEYS
    assert list(report["plant"]) == [
        "robot_profile",
        "mismatch_study",
        "one_step",
        "rollouts",
        "hidden_state",
        "controller_response",
    ]
    assert list(report["stability"]) == ["samples", "cost_decrease_fraction", "goal_distance_decrease_fraction"]
    assert report["samples"] == 20 and report["violations_when_feasible"] == 0
    assert report["closed_loop"]["rollouts"] == 2
    by_cause = report["kernel"]["violations"]
    assert list(by_cause) == ["infeasible", "feasible"] and list(by_cause["feasible"]) == [
        "inside",
        "outside",
        "undecided",
    ]
    counterexamples = json.loads((tmp_path / "counterexamples.json").read_text())
    assert len(counterexamples) == 10 and list(counterexamples[0])[:2] == ["scenario", "overrides"]
    assert list(counterexamples[0])[-1] == "violation"
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "counterexamples.json"), "--index", "0"]) == 0
    replayed = json.loads(capsys.readouterr().out)["replayed"]
    assert replayed["margin"] == pytest.approx(counterexamples[0]["margin"], abs=1e-6)


def test_verify_on_the_burger_samples_its_hidden_state_and_the_compensated_controller_keeps_every_promise():
    from drake_mpccbf.verification.invariance import verify_configuration

    sizes = {"samples": 300, "rollouts": 0, "rollout_s": 1.0, "seed": 0, "workers": 1, "progress": False}
    plain = verify_configuration(
        "paper-dynamic", ("mismatch_study=true", "plant.model=turtlebot3", "robot.wheel_speed_max=0.2097"), **sizes
    )
    compensated = verify_configuration("paper-dynamic", ("robot_profile=burger",), **sizes)
    assert compensated.plant.one_step == "turtlebot3" and "sampled" in compensated.plant.hidden_state
    assert compensated.plant.controller_response.bound_error is True
    # The controller planning for the ideal robot breaks its one-step promise on the Burger; predicting the lag
    # and the latency, and keeping the promise within the derived bound, it keeps it wherever it solved.
    assert plain.violations_when_feasible > 0
    assert compensated.violations_when_feasible == 0


def test_the_burgers_one_step_check_needs_its_hidden_state():
    scenario = load_scenario("paper-dynamic", overrides=("robot_profile=burger",))
    with pytest.raises(ValueError, match="needs a hidden state per sample"):
        check_one_step(scenario, np.array([[0.0, 0.0, 0.0]]))
