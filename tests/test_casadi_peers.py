"""The CasADi peers of the speed benchmark solve the very problem the package solves."""

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from drake_mpccbf.barriers import dcbf_quadratic_form, dcbf_residual, keep_out_barrier
from drake_mpccbf.config import load_scenario
from drake_mpccbf.mpc.nlp import MpcCbfProblem
from drake_mpccbf.planning.reference import plan_reference
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from casadi_mpc import PEERS, dcbf_row_casadi, unicycle_step_casadi  # noqa: E402


def test_casadi_dynamics_and_dcbf_rows_match_the_package():
    rng = np.random.default_rng(0)
    z, u = ca.SX.sym("z", 3), ca.SX.sym("u", 2)
    step = ca.Function("step", [z, u], [unicycle_step_casadi(z, u, 0.1)])
    Q, b = dcbf_quadratic_form(0.2)
    y = ca.SX.sym("y", 9)
    row = ca.Function("row", [y], [dcbf_row_casadi(Q, b, y)])
    for _ in range(20):
        zk, uk = rng.normal(size=3), rng.normal(size=2)
        np.testing.assert_allclose(np.asarray(step(zk, uk)).ravel(), unicycle_step(zk, uk, 0.1), atol=1e-12)
        p, p_next, c, c_next, r = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2), rng.normal(size=2), 0.4
        expected = dcbf_residual(keep_out_barrier(p, c, r), keep_out_barrier(p_next, c_next, r), 0.2)
        assert float(row(np.r_[p, p_next, c, c_next, r * r])) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("peer", sorted(PEERS))
def test_each_peer_finds_the_packages_solution(peer):
    scenario = load_scenario("paper-dynamic", ["controller.max_obstacles=2", "controller.barrier=distance"])  # theirs
    c = scenario.controller
    z = np.array([0.8, 0.8, np.pi / 4])
    obstacles = ObstacleList(
        1.0,
        (
            Obstacle(np.array([1.3, 1.3]), 0.15, np.array([-0.1, -0.1])),
            Obstacle(np.array([0.9, 1.4]), 0.1, np.zeros(2)),
        ),
    )
    radii = obstacles.keep_out_radii(c.safety_margin, c.uncertainty_sigmas, at=obstacles.stamp)
    reference = plan_reference(
        z,
        scenario.goal.as_array(),
        1.0,
        obstacles,
        radii,
        dt=c.dt,
        horizon=c.horizon,
        gains=scenario.planner,
        limits=scenario.robot,
    )
    ours = MpcCbfProblem(c, scenario.robot, scenario.workspace).solve(z, reference, obstacles, radii)
    problem = PEERS[peer](c, scenario.robot, scenario.workspace)
    theirs = problem.solve(z, reference, obstacles, radii)
    if peer == "rti_hpipm":  # one QP from the reference: iterate it to convergence on the shifted-free guess
        for _ in range(15):
            theirs = problem.solve(z, reference, obstacles, radii, warm_start=(theirs.states, theirs.inputs))
    assert ours.success and theirs.success, theirs.status
    np.testing.assert_allclose(theirs.inputs, ours.inputs, atol=5e-3)
    assert theirs.cost == pytest.approx(ours.cost, rel=5e-3, abs=1e-6)
