import numpy as np

from drake_mpccbf.config import RobotLimits, load_scenario
from drake_mpccbf.control.policy import MpcCbfPolicy
from drake_mpccbf.control.safety_check import choose_fallback, dcbf_margins, escape_penetration, worst_margin
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.mpc.problem import MpcSolution
from drake_mpccbf.planning.reference import plan_reference
from drake_mpccbf.port_values import Obstacle, ObstacleList

LIMITS = RobotLimits()


def test_brake_is_the_fallback_in_front_of_a_static_obstacle():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.5, 0.0]), 0.01, np.zeros(2)),))
    choice = choose_fallback(z, None, np.array([0.22, 0.0]), obstacles, np.array([0.46]), 0.0, 0.1, 0.2, LIMITS)
    # Driving on would violate the DCBF; braking keeps h constant.
    assert worst_margin(dcbf_margins(z, np.array([[0.22, 0.0]]), obstacles, np.array([0.46]), 0.0, 0.1, 0.2))[0] < 0
    assert choice.source == "brake" and choice.margin >= 0
    np.testing.assert_allclose(choice.command, [0.0, 0.0])


def test_fallback_flees_a_charging_obstacle_when_braking_is_unsafe():
    z = np.array([0.0, 0.0, 0.0])
    # Obstacle ahead, charging at 0.2 m/s, right at the keep-out boundary.
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.46, 0.0]), 0.01, np.array([-0.2, 0.0])),))
    radii = np.array([0.45])
    brake = worst_margin(dcbf_margins(z, np.zeros((1, 2)), obstacles, radii, 0.0, 0.1, 0.2))[0]
    assert brake < 0
    choice = choose_fallback(z, None, np.zeros(2), obstacles, radii, 0.0, 0.1, 0.2, LIMITS)
    assert choice.source == "grid" and choice.margin >= 0 and choice.command[0] < 0  # reverses


def test_least_unsafe_is_flagged_when_nothing_is_safe():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.3, 0.0]), 0.01, np.array([-2.0, 0.0])),))
    choice = choose_fallback(z, None, np.zeros(2), obstacles, np.array([0.45]), 0.0, 0.1, 0.2, LIMITS)
    assert choice.source == "least_unsafe" and choice.margin < 0


def test_policy_never_sends_an_unchecked_command_when_the_solver_fails():
    scenario = load_scenario("paper-static")
    policy = MpcCbfPolicy(scenario)
    z = np.array([1.0, 1.0, np.pi / 4])  # 0.56 m from the obstacle centre, heading at it
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    reference = plan_reference(  # a reference that ignores the obstacle, on purpose
        z,
        scenario.goal.as_array(),
        0.0,
        ObstacleList(0.0),
        np.zeros(0),
        dt=0.1,
        horizon=8,
        gains=scenario.planner,
        limits=scenario.robot,
    )

    def failing_solve(z0, reference, obstacles, radii, *, warm_start=None, velocity=None, error=None):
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
    assert worst_margin(dcbf_margins(z, diagnostics.command[None], obstacles, radii, 0.0, 0.1, 0.2))[0] >= 0


def test_fallback_prefers_the_shifted_previous_plan_and_keeps_shifting_it():
    scenario = load_scenario("paper-static")
    policy = MpcCbfPolicy(scenario)
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    reference = plan_reference(  # a reference that ignores the obstacle, on purpose
        z,
        scenario.goal.as_array(),
        0.0,
        ObstacleList(0.0),
        np.zeros(0),
        dt=0.1,
        horizon=8,
        gains=scenario.planner,
        limits=scenario.robot,
    )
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
    # Regression: a spurious track engulfing the robot cannot be satisfied; the fallback used to
    # maximise the worst margin and drove away from it, straight into the real obstacle ahead.
    z = np.array([0.0, 0.0, 0.0])
    ghost = Obstacle(np.array([-0.05, -0.35]), 0.37, np.zeros(2))  # the robot is inside its keep-out circle
    real = Obstacle(np.array([0.47, 0.0]), 0.01, np.zeros(2))  # just ahead, at the keep-out boundary
    obstacles = ObstacleList(0.0, (ghost, real))
    radii = np.array([0.67, 0.45])
    choice = choose_fallback(z, None, np.array([0.22, 0.0]), obstacles, radii, 0.0, 0.1, 0.2, LIMITS)
    assert choice.source == "least_unsafe"
    per_obstacle = dcbf_margins(z, choice.command[None], obstacles, radii, 0.0, 0.1, 0.2)[0]
    assert per_obstacle[1] >= 0  # the real obstacle's condition still holds


def test_least_unsafe_turns_away_from_an_obstacle_it_can_still_outrun():
    # Regression (campaign crossing #84, LiDAR, t = 7.2 s): the robot runs ahead of an obstacle that moves
    # the same way, on its keep-out boundary, and no command is safe for one step. The least one-step
    # violation was the previous plan's right turn, across the obstacle's path: held, it led into the
    # keep-out circle. Judged over ESCAPE_STEPS, the fallback turns left, away, and outruns it.
    z = np.array([0.7193, 1.1259, 0.6778])
    obstacle = Obstacle(np.array([0.8003, 0.5971]), 0.1818, np.array([-0.0246, 0.1334]))
    obstacles, radii, t = ObstacleList(7.0, (obstacle,)), np.array([0.5054]), 7.2
    right_turn = np.array([0.22, -0.434])
    choice = choose_fallback(z, right_turn, np.array([0.19, -0.79]), obstacles, radii, t, 0.1, 0.2, LIMITS)
    assert choice.source == "least_unsafe" and choice.margin < 0
    assert choice.command[1] > 0
    depths = escape_penetration(z, np.array([choice.command, right_turn]), obstacles, radii, t, 0.1)
    assert depths[0] < 0.5 * depths[1]


def test_escape_penetration_is_the_deepest_keep_out_depth_of_a_held_command():
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([0.5, 0.0]), 0.01, np.zeros(2)),))
    commands = np.array([[0.2, 0.0], [-0.2, 0.0]])
    depth = escape_penetration(z, commands, obstacles, np.array([0.45]), 0.0, 0.1, steps=5)
    # Straight on for 0.5 s at 0.2 m/s ends 0.4 m from the centre: -h = 0.45^2 - 0.4^2; reversing never enters.
    np.testing.assert_allclose(depth, [0.45**2 - 0.4**2, 0.0])
