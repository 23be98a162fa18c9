import dataclasses as dc

import cvxpy as cp
import numpy as np
import pytest

from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.cbf_qp import CbfQpProblem, linearised_dcbf_rows
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.control.safety_check import SafetyContext, lookahead_point
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.port_values import Obstacle, ObstacleList


@pytest.fixture
def scenario():
    # as cvxpy's
    return load_scenario("paper-dynamic", overrides=["controller.kind=cbf_qp", "controller.barrier=distance"])


def qp_context(scenario, obstacles, radii, t=0.0):
    """The step at time t [s] as the CBF-QP judges it: the scenario's dt, gamma, input set and look-ahead."""
    c = scenario.controller
    return SafetyContext(
        obstacles=obstacles,
        radii=radii,
        t=t,
        dt=c.dt,
        gamma=c.gamma,
        limits=scenario.robot,
        lookahead=c.cbf_qp.lookahead,
    )


def cvxpy_reference(z, u_nom, context, scenario):
    A, b = linearised_dcbf_rows(context, z)
    c = scenario.controller
    u = cp.Variable(2)
    W = np.diag(c.cbf_qp.weights)
    limits = np.array([scenario.robot.v_max, scenario.robot.omega_max])
    G, g = scenario.robot.wheel_rows()  # the wheel limit, if any
    constraints = [A @ u >= b, cp.abs(u) <= limits] + ([G @ u <= g] if len(g) else [])
    problem = cp.Problem(cp.Minimize(cp.quad_form(u - u_nom, W)), constraints)
    problem.solve(solver=cp.CLARABEL)
    return u.value, problem.status


@pytest.mark.parametrize("wheel_speed_max", [".inf", "0.2097"])  # the box; the Burger's wheel-limit polygon
@pytest.mark.parametrize("seed", range(20))
def test_osqp_solution_matches_cvxpy(scenario, seed, wheel_speed_max):
    scenario = dc.replace(
        scenario, robot=load_scenario("paper-dynamic", overrides=[f"robot.wheel_speed_max={wheel_speed_max}"]).robot
    )
    rng = np.random.default_rng(seed)
    problem = CbfQpProblem(scenario.controller, scenario.robot)
    z = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
    obstacles = ObstacleList(
        0.0,
        tuple(
            Obstacle(rng.uniform(0.6, 1.2) * np.array([np.cos(a), np.sin(a)]), 0.15, rng.normal(0, 0.1, 2))
            for a in rng.uniform(-np.pi, np.pi, 2)
        ),
    )
    radii = obstacles.keep_out_radii(0.3, at=obstacles.stamp)
    u_nom = np.array([0.22, rng.uniform(-1, 1)])
    context = qp_context(scenario, obstacles, radii)
    solution = problem.solve(context, z, u_nom)
    expected, status = cvxpy_reference(z, u_nom, context, scenario)
    assert status == "optimal" and solution.success
    np.testing.assert_allclose(solution.command, expected, atol=1e-4)


def test_lookahead_lets_the_filter_steer(scenario):
    # Head-on: at the centre (l = 0) omega does not enter the constraint, with l > 0 it does.
    z = np.array([0.0, 0.0, 0.0])
    ahead = ObstacleList(0.0, (Obstacle(np.array([1.0, 0.0]), 0.15, np.zeros(2)),))
    at_centre = SafetyContext(obstacles=ahead, radii=np.array([0.45]), t=0.0, dt=0.1, gamma=0.2, limits=scenario.robot)
    A0, _ = linearised_dcbf_rows(at_centre, z)
    A1, _ = linearised_dcbf_rows(dc.replace(at_centre, lookahead=0.1), z + [0, 0.01, 0])
    assert A0[0, 1] == 0.0 and A1[0, 1] != 0.0


def test_lookahead_barrier_implies_centre_safety():
    rng = np.random.default_rng(0)
    z = np.column_stack([rng.uniform(-1, 1, (500, 2)), rng.uniform(-np.pi, np.pi, 500)])
    lookahead, r = 0.1, 0.45
    h_l = np.sum((lookahead_point(z, lookahead) - 0.0) ** 2, axis=1) - (r + lookahead) ** 2
    h = np.sum(z[:, :2] ** 2, axis=1) - r**2
    assert np.all(h[h_l >= 0] >= 0)


def test_baseline_command_is_checked_with_its_own_barrier(scenario):
    policy = make_policy(scenario)
    z = np.array([1.0, 1.0, np.pi / 4])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.6, 1.6]), 0.15, np.array([-0.07, -0.07])),))
    from drake_mpccbf.planning.reference import scenario_reference

    # a reference that ignores the obstacle, on purpose
    reference = scenario_reference(scenario, z, 0.0, ObstacleList(0.0), np.zeros(0))
    d, _ = policy.step(0.0, z, reference, obstacles, memory=ControllerMemory())
    assert d.mode in ("qp", "fallback")
    radii = obstacles.keep_out_radii(0.3, uncertainty_sigmas=3.0, at=obstacles.stamp)
    margin = qp_context(scenario, obstacles, radii).check(z, d.command[None]).residuals.min()
    assert margin >= -1e-6


@pytest.mark.parametrize("name", ["paper-static", "paper-dynamic"])
def test_baseline_closed_loop(run_scenario, name):
    s = run_scenario(name, "controller.kind=cbf_qp").summary
    assert s.reached and s.min_h >= 0
    assert s.solve_time_ms.median < 5.0
