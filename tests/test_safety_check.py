import re

import numpy as np
import pytest

from drake_mpccbf.config import RobotLimits, load_scenario
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.mpc.problem import MpcSolution
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import Obstacle, ObstacleList

LIMITS = RobotLimits()


def context(obstacles: ObstacleList, radii, t: float = 0.0) -> SafetyContext:
    """The step judged at time t [s] against ``obstacles`` with keep-out ``radii`` [m]: dt 0.1 s, gamma 0.2, the
    default input set, the distance barrier at the robot's centre, an exact model."""
    return SafetyContext(
        obstacles=obstacles, radii=np.asarray(radii, dtype=float), t=t, dt=0.1, gamma=0.2, limits=LIMITS
    )


def test_brake_is_the_fallback_in_front_of_a_static_obstacle():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.5, 0.0]), 0.01, np.zeros(2)),))
    safety = context(obstacles, [0.46])
    choice = safety.fallback(z, shifted_plan=None, reference_input=np.array([0.22, 0.0]))
    # Driving on would violate the DCBF; braking keeps h constant.
    assert safety.check(z, np.array([[0.22, 0.0]])).residuals[0, 0] < 0
    assert choice.source == "brake" and choice.margin >= 0
    np.testing.assert_allclose(choice.command, [0.0, 0.0])


def test_fallback_flees_a_charging_obstacle_when_braking_is_unsafe():
    z = np.array([0.0, 0.0, 0.0])
    # Obstacle ahead, charging at 0.2 m/s, right at the keep-out boundary.
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.46, 0.0]), 0.01, np.array([-0.2, 0.0])),))
    safety = context(obstacles, [0.45])
    assert safety.check(z, np.zeros((1, 2))).residuals[0, 0] < 0  # braking
    choice = safety.fallback(z, shifted_plan=None, reference_input=np.zeros(2))
    assert choice.source == "grid" and choice.margin >= 0 and choice.command[0] < 0  # reverses


def test_least_unsafe_is_flagged_when_nothing_is_safe():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.3, 0.0]), 0.01, np.array([-2.0, 0.0])),))
    choice = context(obstacles, [0.45]).fallback(z, shifted_plan=None, reference_input=np.zeros(2))
    assert choice.source == "least_unsafe" and choice.margin < 0


def test_policy_never_sends_an_unchecked_command_when_the_solver_fails():
    scenario = load_scenario("paper-static")
    policy = make_policy(scenario)
    z = np.array([1.0, 1.0, np.pi / 4])  # 0.56 m from the obstacle centre, heading at it
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    # a reference that ignores the obstacle, on purpose
    reference = scenario_reference(scenario, z, 0.0, ObstacleList(0.0), np.zeros(0))

    def failing_solve(z0, reference, obstacles, radii, *, warm_start=None, velocity=None, misses=None):
        return MpcSolution(
            False,
            "kInfeasibleConstraints",
            np.zeros((9, 3)),
            np.tile([0.22, 0.0], (8, 1)),
            np.nan,
            1e-3,
            np.zeros(1, int),
        )

    policy.problem.solve = failing_solve
    diagnostics, _ = policy.step(0.0, z, reference, obstacles, memory=ControllerMemory())
    assert diagnostics.mode == "fallback" and diagnostics.is_fallback
    assert "kInfeasibleConstraints" in diagnostics.fallback_reason
    assert diagnostics.dcbf_margin >= 0
    radii = obstacles.radii() + scenario.controller.safety_margin
    assert context(obstacles, radii).check(z, diagnostics.command[None]).margins[0] >= 0


def test_fallback_prefers_the_shifted_previous_plan_and_keeps_shifting_it():
    scenario = load_scenario("paper-static")
    policy = make_policy(scenario)
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    # a reference that ignores the obstacle, on purpose
    reference = scenario_reference(scenario, z, 0.0, ObstacleList(0.0), np.zeros(0))
    first, memory = policy.step(0.0, z, reference, obstacles, memory=ControllerMemory())
    plan = memory.planned_inputs
    assert first.mode == memory.plan_mode == "mpc" and plan.shape == (8, 2)

    policy.problem.solve = lambda *args, **kwargs: MpcSolution(
        False, "kIterationLimit", np.zeros((9, 3)), np.zeros((8, 2)), np.nan, 1e-3, np.zeros(1, int)
    )
    second, memory = policy.step(0.1, z, reference, obstacles, memory=memory)
    assert second.fallback_source == "shifted_plan"
    np.testing.assert_allclose(second.command, plan[1])
    np.testing.assert_allclose(memory.command, plan[1])  # in flight
    third, memory = policy.step(0.2, z, reference, obstacles, memory=memory)
    np.testing.assert_allclose(third.command, plan[2])
    np.testing.assert_array_equal(memory.planned_inputs, plan[2:])


def test_least_unsafe_does_not_trade_one_obstacle_for_another():
    # A spurious track engulfing the robot cannot be satisfied: a fallback that maximised the worst margin
    # would drive away from it, straight into the real obstacle ahead, whose condition must keep holding.
    z = np.array([0.0, 0.0, 0.0])
    ghost = Obstacle(np.array([-0.05, -0.35]), 0.37, np.zeros(2))  # the robot is inside its keep-out circle
    real = Obstacle(np.array([0.47, 0.0]), 0.01, np.zeros(2))  # just ahead, at the keep-out boundary
    obstacles = ObstacleList(0.0, (ghost, real))
    safety = context(obstacles, [0.67, 0.45])
    choice = safety.fallback(z, shifted_plan=None, reference_input=np.array([0.22, 0.0]))
    assert choice.source == "least_unsafe"
    ghost_residual, real_residual = safety.check(z, choice.command[None]).residuals[0]
    assert ghost_residual < 0 <= real_residual  # the real obstacle's condition still holds


def test_least_unsafe_turns_away_from_an_obstacle_it_can_still_outrun():
    # Campaign crossing #84, LiDAR, t = 7.2 s: the robot runs ahead of an obstacle that moves the same way,
    # on its keep-out boundary, and no command is safe for one step. The least one-step violation is the
    # previous plan's right turn, across the obstacle's path, which held leads into the keep-out circle.
    # Judged over ESCAPE_STEPS, the fallback turns left, away, and outruns it.
    z = np.array([0.7193, 1.1259, 0.6778])
    obstacle = Obstacle(np.array([0.8003, 0.5971]), 0.1818, np.array([-0.0246, 0.1334]))
    safety = context(ObstacleList(7.0, (obstacle,)), [0.5054], t=7.2)
    right_turn = np.array([0.22, -0.434])
    choice = safety.fallback(z, shifted_plan=right_turn, reference_input=np.array([0.19, -0.79]))
    assert choice.source == "least_unsafe" and choice.margin < 0
    assert choice.command[1] > 0
    depths = safety.escape_penetration(z, np.array([choice.command, right_turn]))
    assert depths[0] < 0.5 * depths[1]


def test_escape_penetration_is_the_deepest_keep_out_depth_of_a_held_command():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.5, 0.0]), 0.01, np.zeros(2)),))
    commands = np.array([[0.2, 0.0], [-0.2, 0.0]])
    depth = context(obstacles, [0.45]).escape_penetration(z, commands, steps=5)
    # Straight on for 0.5 s at 0.2 m/s ends 0.4 m from the centre: -h = 0.45^2 - 0.4^2; reversing never enters.
    np.testing.assert_allclose(depth, [0.45**2 - 0.4**2, 0.0])


def test_barriers_held_are_h_along_each_held_command_with_the_obstacles_predicted():
    z = np.array([0.0, 0.0, 0.0])
    charging = ObstacleList(0.0, (Obstacle(np.array([1.0, 0.0]), 0.01, np.array([-0.5, 0.0])),))
    h = context(charging, [0.45]).barriers_held(z, np.array([[0.2, 0.0], [0.0, 0.0]]), steps=2)
    assert h.shape == (3, 2, 1)
    # After k steps of 0.1 s the robot is 0.02 k m on (or still), the obstacle 0.05 k m nearer.
    gaps = np.array([[1.0, 1.0], [0.93, 0.95], [0.86, 0.9]])
    np.testing.assert_allclose(h[..., 0], gaps**2 - 0.45**2)


def test_a_context_keeps_only_the_nearest_keep_outs_in_order():
    near, far, middle = (Obstacle(np.array([x, 0.0]), 0.1, np.zeros(2)) for x in (1.0, 3.0, 2.0))
    safety = context(ObstacleList(0.0, (near, far, middle)), [0.4, 0.4, 1.5])  # middle's keep-out is nearest
    kept = safety.nearest(np.zeros(3), 2)
    np.testing.assert_array_equal(kept.obstacles.centres()[:, 0], [2.0, 1.0])
    np.testing.assert_array_equal(kept.radii, [1.5, 0.4])
    assert kept.t == safety.t and kept.gamma == safety.gamma


def test_a_context_refuses_radii_that_do_not_match_its_obstacles():
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.0, 0.0]), 0.1, np.zeros(2)),))
    with pytest.raises(ValueError, match=re.escape("SafetyContext.radii has shape (2,) for 1 obstacles")):
        context(obstacles, [0.4, 0.4])
