"""Closed-loop targets on the paper scenarios (the full matrix is marked slow)."""

import dataclasses as dc

import numpy as np
import pytest

from drake_mpccbf.run_values import PoseError
from drake_mpccbf.verification.target_matrix import TargetCase, default_matrix, run_case, target_failures

PAPER = ["paper-static", "paper-dynamic"]


@pytest.mark.parametrize("perception", ["lidar", "oracle"])
@pytest.mark.parametrize("name", PAPER)
def test_paper_scenario_reaches_goal_safely(run_scenario, name, perception):
    result = run_scenario(name, f"perception={perception}")
    s = result.summary
    assert target_failures(s, name, 0.22, 2.84, tight=False) == []
    assert s.reached and s.final_error_norm < 0.15
    assert s.min_h >= 0 and np.all(result.signals["h_true"] >= 0)
    assert np.all(np.abs(result.signals["command"]) <= [0.22, 2.84])
    if name == "paper-static":
        assert s.fallback_steps == 0


def test_moving_obstacle_is_avoided_at_close_range(run_scenario):
    # The head-on obstacle really forces an avoidance: the robot leaves the straight line to the goal (y = x),
    # which crosses the obstacle's path, and passes within 0.3 m of the keep-out circle.
    result = run_scenario("paper-dynamic", "perception=oracle")
    assert 0 <= result.summary.min_clearance_m < 0.3
    pose = result.signals["pose"]
    assert np.max(np.abs(pose[:, 1] - pose[:, 0])) / np.sqrt(2) > 0.3  # [m] off the line


@pytest.mark.parametrize("name", PAPER)
def test_tight_tolerance_beats_paper_errors(run_scenario, name):
    s = run_scenario(name, "goal_tolerance=0.05").summary
    assert target_failures(s, name, 0.22, 2.84, tight=True) == []
    assert s.time_to_goal_s <= 60.0


@pytest.mark.parametrize(
    "case",
    [
        TargetCase("paper-static", heading=np.pi / 2),
        TargetCase("paper-dynamic", heading=-np.pi),
        TargetCase("paper-static", horizon=20),
        TargetCase("paper-dynamic", horizon=20, heading=-np.pi / 2),
    ],
    ids=lambda c: f"{c.scenario}-N{c.horizon}-theta{c.heading:+.2f}",
)
def test_tuning_is_robust_sample(case):
    assert run_case(case).failures == ()


@pytest.mark.slow
@pytest.mark.parametrize("case", default_matrix(), ids=lambda c: f"{c.scenario}-N{c.horizon}-theta{c.heading:+.2f}")
def test_tuning_is_robust_full_matrix(case):
    assert run_case(case).failures == ()


def test_target_check_catches_misses(run_scenario):
    summary = dc.replace(
        run_scenario("paper-static", "perception=oracle").summary,
        reached=False,
        final_error_norm=0.3,
        min_h=-0.01,
        max_abs_v=0.3,
        max_abs_omega=1.0,
        fallback_steps=2,
        final_error=PoseError(0.1, 0.0, 0.0),
    )
    assert target_failures(summary, "paper-static", 0.22, 2.84, tight=True) == [
        "goal not reached (final error norm 0.300)",
        "min_h = -0.01 < 0",
        "input limits exceeded",
        "2 fallback steps in the static scenario",
        "final error x = 0.1000 >= paper's 0.0824",
    ]
