import dataclasses as dc

import numpy as np
import pytest

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier
from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.policy import keep_out_radii
from drake_mpccbf.mpc.nlp import MpcCbfProblem
from drake_mpccbf.mpc.problem import REFERENCE_FEASIBLE
from drake_mpccbf.mpc.sqp import MpcCbfSqpProblem
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step


@pytest.fixture
def scenario():
    # These tests are about the paper's NLP (the distance barrier), so it is solved even where the reference is
    # already its optimum.
    overrides = [
        "controller.max_obstacles=2",
        "controller.accept_feasible_reference=false",
        "controller.barrier=distance",
    ]
    return load_scenario("paper-dynamic", overrides=overrides)


def _solve(problem, scenario, z, obstacles, t=0.0):
    # a reference that ignores the obstacles, on purpose
    reference = scenario_reference(scenario, z, t, ObstacleList(0.0), np.zeros(0))
    return problem.solve(
        z, reference, obstacles, keep_out_radii(obstacles, scenario.controller, obstacles.stamp)
    ), reference


def test_solution_satisfies_dynamics_bounds_and_dcbf_with_moving_obstacles(scenario):
    problem = MpcCbfProblem(scenario.controller, scenario.robot, scenario.workspace)
    z = np.array([0.8, 0.8, np.pi / 4])
    # One obstacle charging head-on, one static beside the path.
    obstacles = ObstacleList(
        1.0,
        (
            Obstacle(np.array([1.6, 1.6]), 0.15, np.array([-0.1, -0.1])),
            Obstacle(np.array([0.9, 1.6]), 0.1, np.zeros(2)),
        ),
    )
    solution, reference = _solve(problem, scenario, z, obstacles, t=1.0)
    assert solution.success, solution.status
    Z, U = solution.states, solution.inputs
    np.testing.assert_allclose(Z[0], z, atol=1e-9)
    np.testing.assert_allclose(Z[1:], unicycle_step(Z[:-1], U, 0.1), atol=1e-6)
    assert np.all(np.abs(U[:, 0]) <= 0.22 + 1e-6) and np.all(np.abs(U[:, 1]) <= 2.84 + 1e-6)
    centres = obstacles.predicted_centres(reference.times)  # (N + 1, 2, 2)
    radii = obstacles.radii() + scenario.controller.safety_margin
    h = keep_out_barrier(Z[:, None, :2], centres, radii)
    assert np.all(dcbf_residual(h[:-1], h[1:], scenario.controller.gamma) >= -1e-6)
    # The obstacle's motion matters: with it frozen, the same rows would not be the ones enforced.
    frozen = keep_out_barrier(Z[:, None, :2], centres[:1], radii)
    assert not np.allclose(frozen, h)


def test_unconstrained_solution_tracks_the_reference(scenario):
    problem = MpcCbfProblem(scenario.controller, scenario.robot, scenario.workspace)
    solution, reference = _solve(problem, scenario, np.zeros(3), ObstacleList(0.0))
    assert solution.success
    np.testing.assert_allclose(solution.inputs, reference.inputs, atol=1e-3)
    assert solution.cost == pytest.approx(0.0, abs=1e-4)


def test_program_is_built_once(scenario):
    problem = MpcCbfProblem(scenario.controller, scenario.robot, scenario.workspace)
    prog = problem._prog
    counts = (prog.num_vars(), len(prog.GetAllConstraints()), len(prog.GetAllCosts()))
    z = np.zeros(3)
    for k in range(5):
        obstacles = ObstacleList(0.1 * k, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
        solution, _ = _solve(problem, scenario, z, obstacles, t=0.1 * k)
        z = unicycle_step(z, solution.inputs[0], 0.1)
        # The one obstacle keeps one slot's N rows; the empty slot's rows are out of the program, not rebuilt.
        empty_slots = scenario.controller.max_obstacles - len(solution.obstacle_slots)
        expected = (counts[0], counts[1] - empty_slots * scenario.controller.horizon, counts[2])
        assert (prog.num_vars(), len(prog.GetAllConstraints()), len(prog.GetAllCosts())) == expected


def test_only_the_nearest_obstacles_fill_the_slots(scenario):
    keep_all = dc.replace(scenario.controller, drop_inactive_obstacles=False)
    problem = MpcCbfProblem(keep_all, scenario.robot, scenario.workspace)
    far, near, mid = (Obstacle(np.array(p), 0.1, np.zeros(2)) for p in ([3.5, 3.5], [0.8, 0.0], [0.0, 1.5]))
    obstacles = ObstacleList(0.0, (far, near, mid))
    solution, _ = _solve(problem, scenario, np.zeros(3), obstacles)
    assert solution.obstacle_slots.tolist() == [1, 2]
    # With dropping (the default) none is constrained: N = 8 steps reach 0.18 m, the nearest keep-out is 0.4 m off.
    dropping = MpcCbfProblem(scenario.controller, scenario.robot, scenario.workspace)
    assert _solve(dropping, scenario, np.zeros(3), obstacles)[0].obstacle_slots.tolist() == []


@pytest.mark.parametrize("problem_type", [MpcCbfProblem, MpcCbfSqpProblem])
def test_a_feasible_reference_is_the_optimum_and_is_sent_without_a_solve(scenario, problem_type):
    accepting = dc.replace(scenario.controller, accept_feasible_reference=True)
    shortcut = problem_type(accepting, scenario.robot, scenario.workspace)
    solved = problem_type(scenario.controller, scenario.robot, scenario.workspace)
    z = np.array([0.3, 0.1, 0.2])
    beside = ObstacleList(0.0, (Obstacle(np.array([0.75, -0.3]), 0.1, np.zeros(2)),))  # its DCBF rows are in, and hold
    sent, reference = _solve(shortcut, scenario, z, beside)
    assert sent.status == REFERENCE_FEASIBLE and sent.success and sent.cost == 0.0
    assert sent.obstacle_slots.tolist() == [0]
    np.testing.assert_array_equal(sent.inputs, reference.inputs)
    optimum, _ = _solve(solved, scenario, z, beside)
    assert optimum.success and optimum.status != REFERENCE_FEASIBLE
    np.testing.assert_allclose(optimum.inputs, sent.inputs, atol=2e-3)
    np.testing.assert_allclose(optimum.states, sent.states, atol=1e-4)


@pytest.mark.parametrize("problem_type", [MpcCbfProblem, MpcCbfSqpProblem])
def test_a_reference_that_breaks_a_dcbf_row_is_solved(scenario, problem_type):
    accepting = dc.replace(scenario.controller, accept_feasible_reference=True)
    problem = problem_type(accepting, scenario.robot, scenario.workspace)
    z = np.array([0.8, 0.8, np.pi / 4])
    charging = ObstacleList(1.0, (Obstacle(np.array([1.2, 1.2]), 0.15, np.array([-0.1, -0.1])),))
    solution, reference = _solve(problem, scenario, z, charging, t=1.0)
    assert solution.success and solution.status != REFERENCE_FEASIBLE
    radii = charging.radii() + scenario.controller.safety_margin
    h_reference = keep_out_barrier(reference.states[:, None, :2], charging.predicted_centres(reference.times), radii)
    assert np.any(dcbf_residual(h_reference[:-1], h_reference[1:], scenario.controller.gamma) < 0)
    assert not np.allclose(solution.inputs, reference.inputs, atol=1e-3)
