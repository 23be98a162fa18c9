"""The first step's model-error margin grows with the command's change from the one in flight: holding a command
costs only its own misses, so a Burger at rest near an obstacle is not left without a plan.

A margin for the largest change the input set allows (0.42 m/s, 5.2 rad/s) asks V to rise by 0.024 m in the
first step, more than a robot at rest can do below V = 0.12 m: there the MPC found no plan, the fallback held
the robot still, and the run deadlocked (campaign mixed 14 with the LiDAR, 394 fallback steps in 400).
"""

import hypothesis
import hypothesis.strategies as st
import numpy as np
import pytest

from drake_mpccbf import Navigator, Obstacle, ObstacleList, load_scenario
from drake_mpccbf.barriers import robust_dcbf_margin, robust_dcbf_margin_rates
from drake_mpccbf.control.policy import model_error
from drake_mpccbf.verification.campaign import campaign_scenario, with_controller

BURGER = load_scenario("paper-static", robot="burger")
MODEL = model_error(BURGER)


@hypothesis.settings(max_examples=60, deadline=None)
@hypothesis.given(
    pending=st.tuples(st.floats(0, 0.01), st.floats(0, 0.05)),
    in_flight=st.tuples(st.floats(-0.2, 0.2), st.floats(-2.6, 2.6)),
    command=st.tuples(st.floats(-0.2, 0.2), st.floats(-2.6, 2.6)),
)
@pytest.mark.fast
def test_the_affine_misses_are_the_bounds_of_every_change(pending, in_flight, command):
    misses = MODEL.first_step(np.array(pending), np.array(in_flight))
    exact = MODEL.bounds(np.array(pending), np.array(command) - np.array(in_flight))
    at = misses.at(np.array(command) - np.array(in_flight))
    for name in ("arrival_position", "arrival_heading", "step_position", "next_heading"):
        assert getattr(at, name) == pytest.approx(float(getattr(exact, name)), rel=1e-12, abs=1e-15)
    worst = MODEL.bounds(np.array(pending), MODEL.span)
    assert misses.worst().step_position == pytest.approx(float(worst.step_position))


@hypothesis.settings(max_examples=200, deadline=None)
@hypothesis.given(
    distance=st.floats(0.1, 3.0),
    motion=st.floats(0.0, 0.1),
    arrival=st.floats(0.0, 0.01),
    step=st.floats(0.0, 0.01),
    extra=st.floats(0.0, 0.01),
)
@pytest.mark.fast
def test_the_linear_margin_bounds_the_robust_margin(distance, motion, arrival, step, extra):
    exact = robust_dcbf_margin(distance, motion, distance + motion, 0.2, arrival_error=arrival, step_error=step)
    rate_0, rate_step = robust_dcbf_margin_rates(distance, motion, distance + motion, 0.2, step_error_max=step + extra)
    assert rate_0 * arrival + rate_step * step >= exact - 1e-15
    tight = robust_dcbf_margin_rates(distance, motion, distance + motion, 0.2, step_error_max=step)
    assert tight[0] * arrival + tight[1] * step == pytest.approx(exact, rel=1e-12)  # equal at the largest step


# Campaign mixed 14's static obstacles where the robot stood, as the LiDAR estimator had them
# [x, y, r, vx, vy, std] (given here as the estimates).
ESTIMATES = np.array(
    [
        [0.841, 0.115, 0.175, -0.006, -0.005, 0.009],
        [0.889, 0.771, 0.107, 0.008, -0.012, 0.010],
        [0.510, -0.188, 0.140, 0.001, 0.003, 0.009],
    ]
)
STOOD = np.array([-0.04, -0.079, -1.83])  # [m, m, rad], at rest


@pytest.mark.parametrize("controller", ["mpc_cbf_viability", "cbvf_qp"])
def test_a_burger_at_rest_near_an_obstacle_gets_a_plan(controller):
    scenario = with_controller(campaign_scenario("mixed", 14, "oracle", overrides=["robot_profile=burger"]), controller)
    navigator = Navigator(scenario)
    seen = tuple(
        Obstacle(p_WO=e[:2], radius=e[2], v_WO=e[3:5], position_covariance=e[5] ** 2 * np.eye(2)) for e in ESTIMATES
    )
    for k in range(3):  # held still between samples: the state does not change
        command, diagnostics = navigator.step(0.1 * k, STOOD, obstacles=ObstacleList(0.1 * k, seen))
        assert diagnostics.mode in ("mpc", "qp"), (k, diagnostics.mode, diagnostics.fallback_reason)
    assert np.any(command != 0.0)


def test_a_plan_that_misses_the_exact_first_rows_on_v_is_solved_again():
    """V's rows are linear about the plan; at the start of campaign mixed 4 (the Burger, the true obstacles) the
    solved z_1 missed them on the exact V by 5.5e-6 and 1.5e-6 m, and the check refused both commands. Solved again
    linearised about the solution, the MPC's command passes."""
    import dataclasses as dc

    from drake_mpccbf.simulation import simulate

    scenario = with_controller(
        campaign_scenario("mixed", 4, "oracle", overrides=["robot_profile=burger"]), "mpc_cbf_viability"
    )
    signals = simulate(dc.replace(scenario, time_limit_s=1.0)).signals
    refused = [str(reason) for reason in signals["reason"] if "fails the DCBF check" in str(reason)]
    assert refused == [] and list(signals["mode"][1:10]).count("mpc") == 9


def test_a_solution_on_a_binding_first_row_on_v_passes_the_check():
    """A solution IPOPT calls feasible may miss a row by its constr_viol_tol (1e-4, and through the dynamics rows
    more); the check holds the command to V's first rows within 1e-6. Untightened, at the start of campaign mixed
    36 (the Burger, the LiDAR) the check refused 11 commands by 9e-6 to 2.2e-4 m and the robot fell back instead."""
    import dataclasses as dc

    from drake_mpccbf.simulation import simulate

    scenario = with_controller(
        campaign_scenario("mixed", 36, "lidar", overrides=["robot_profile=burger"]), "mpc_cbf_viability"
    )
    signals = simulate(dc.replace(scenario, time_limit_s=3.5)).signals
    refused = [str(reason) for reason in signals["reason"] if "fails the DCBF check" in str(reason)]
    assert refused == [] and list(signals["mode"]).count("mpc") >= 20
