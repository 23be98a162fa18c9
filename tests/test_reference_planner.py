import hypothesis
import numpy as np
import pytest

from drake_mpccbf.planning.reference import guidance_flow, meeting_centres
from drake_mpccbf.verification.campaign import run_spec
from drake_mpccbf.verification.campaign_results import RunSpec

GOAL = np.array([3.0, 0.0])
CENTRE = np.array([[1.0, 0.0]])
GUARD = np.array([0.5])


@pytest.mark.parametrize("offset_y, heading", [(-0.02, 0.3), (0.02, -0.3), (0.0, 0.3), (0.0, -0.3)])
def test_head_on_side_follows_the_heading_not_the_side_of_the_line(offset_y, heading):
    flow = guidance_flow(np.array([0.0, offset_y]), GOAL, CENTRE, GUARD, heading=heading)
    assert np.sign(flow[1]) == np.sign(heading)
    assert np.linalg.norm(flow) == pytest.approx(1.0)


def test_off_line_obstacle_is_passed_on_the_near_side_whatever_the_heading():
    flow = guidance_flow(np.array([0.0, 0.4]), GOAL, CENTRE, GUARD, heading=-0.3)
    assert flow[1] > 0.0


def test_meeting_centres_lead_an_oncoming_obstacle_and_leave_static_ones():
    centres = np.array([[2.0, 0.0], [2.0, 1.0], [40.0, 0.0]])
    velocities = np.array([[-0.1, 0.0], [0.0, 0.0], [-0.1, 0.0]])
    guard = np.full(3, 0.5)
    met = meeting_centres(np.zeros(2), centres, velocities, guard, robot_speed=0.2, max_lead_s=10.0)
    lead = (2.0 - 0.5) / (0.2 + 0.1)  # gap / closing speed [s]
    np.testing.assert_allclose(met[0], [2.0 - 0.1 * lead, 0.0])
    np.testing.assert_allclose(met[1], centres[1])
    np.testing.assert_allclose(met[2], [40.0 - 0.1 * 10.0, 0.0])  # capped lead


def test_oncoming_obstacle_is_passed_not_backed_away_from():
    # Campaign head_on #7: without the heading hysteresis and the meeting lead, the robot would back away in front
    # of this obstacle until the time limit.
    row = run_spec(RunSpec("head_on", 7, "oracle", "mpc_cbf"))
    assert row.success and row.fallback_steps == 0


def test_chasing_obstacle_seen_by_lidar_is_kept_at_a_distance():
    # With a guard circle that does not grow with the obstacle's speed, the robot flees just outside the keep-out
    # of this crossing obstacle until it can no longer keep the DCBF (25 fallbacks, keep-out entered).
    row = run_spec(RunSpec("crossing", 45, "lidar", "mpc_cbf"))
    assert row.success  # reached with h >= 0 throughout (18 fallback steps remain, each safe)


def test_goal_in_a_guard_band_is_reached_without_heading_chatter():
    # Campaign static #13, LiDAR: the goal lies on a static obstacle's guard circle. The guard ends short of the
    # goal: guarded there, the flow would keep the robot, at the goal position, turning back and forth at +-pi
    # until the time limit.
    assert run_spec(RunSpec("static", 13, "lidar", "mpc_cbf")).success


def test_the_scalar_planner_functions_give_their_frozen_outputs_bit_for_bit():
    """guidance_flow, _avoidance_weight, meeting_centres and unicycle_step are scalar arithmetic, for speed; their
    outputs on 1,600 seeded inputs are pinned bit for bit (hex floats in tests/data/planner_reference.json), so any
    change of that arithmetic, even of the order of its operations, shows here."""
    import json
    from pathlib import Path

    from planner_cases import cases

    from drake_mpccbf.planning.reference import _avoidance_weight
    from drake_mpccbf.robot.kinematics import unicycle_step

    frozen = json.loads((Path(__file__).parent / "data" / "planner_reference.json").read_text())
    functions = {
        "flow": lambda p, goal, c, r, heading: guidance_flow(p, goal, c, r, heading=heading),
        "weight": lambda *args: np.array([_avoidance_weight(*args)]),
        "meeting": lambda p, c, v, r, speed, lead: meeting_centres(p, c, v, r, robot_speed=speed, max_lead_s=lead),
        "step": unicycle_step,
    }
    for (kind, args), expected in zip(cases(), frozen, strict=True):
        got = [float(x).hex() for x in np.ravel(functions[kind](*args))]
        assert got == expected, (kind, args)


def test_the_flow_never_leads_into_the_guard_circle_the_robot_is_on():
    # crowded, oracle, within the wheel limits, at (0.62, 1.70) on the guard circle of the obstacle at (0.6, 2.2):
    # modulated by the farther circles ahead after this one, the flow would point 62 degrees into it and the robot
    # would stand there for good. The nearest circle is modulated last.
    centres = np.array([[1.2, 0.9], [0.6, 2.2], [2.3, 2.0], [2.8, 0.7], [1.9, 3.4], [3.4, 3.0], [3.5, 1.6]])
    guard = np.array([0.6, 0.65, 0.65, 0.6, 0.6, 0.6, 0.8])
    p = np.array([0.616, 1.696])
    flow = guidance_flow(p, np.array([2.211, 2.862]), centres, guard, heading=1.086)
    outward = (p - centres[1]) / np.linalg.norm(p - centres[1])
    assert flow @ outward >= -1e-9


@hypothesis.settings(max_examples=300, deadline=None)
@hypothesis.given(seed=hypothesis.strategies.integers(0, 2**32 - 1), count=hypothesis.strategies.integers(1, 6))
def test_on_the_nearest_guard_circle_the_flow_is_tangent_or_outward(seed, count):
    rng = np.random.default_rng(seed)
    centres, guard = rng.uniform(-2, 2, (count, 2)), rng.uniform(0.2, 0.8, count)
    angle = rng.uniform(-np.pi, np.pi)
    p = centres[0] + guard[0] * np.array([np.cos(angle), np.sin(angle)])
    gaps = np.linalg.norm(centres - p, axis=1) - guard
    hypothesis.assume(np.all(gaps[1:] > 1e-6))  # circle 0 is the nearest, and the robot is on it
    flow = guidance_flow(p, rng.uniform(-3, 3, 2), centres, guard, heading=float(rng.uniform(-np.pi, np.pi)))
    assert flow @ (p - centres[0]) / guard[0] >= -1e-9


def test_a_command_the_burger_would_truncate_to_nothing_turns_to_the_goal_heading_instead():
    # Campaign head_on #6 on the turtlebot3 plant: 2 cm from the goal, 1.68 rad off its heading, the law's
    # (0.0095 m/s, -0.0009 rad/s) is truncated to zero by the ROS 2 node: sent, it would leave the robot standing
    # there for good.
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import go_to_pose_command

    u = go_to_pose_command(
        np.array([2.4958, 0.0196, -1.6795]),
        np.array([2.5, 0.0, 0.0]),
        PlannerConfig(),
        RobotLimits(wheel_speed_max=0.2097),
    )
    assert u[0] == 0.0 and u[1] > 1.0  # turns toward the goal heading


def test_within_half_the_goal_tolerance_the_law_only_turns_to_the_goal_heading():
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import go_to_pose_command, turn_in_place_radius

    near, goal = np.array([2.44, -0.06, 1.03]), np.array([2.5, 0.0, 0.0])  # 8.5 cm off, 1.03 rad off its heading
    limits = RobotLimits(wheel_speed_max=0.2097)
    law = go_to_pose_command(near, goal, PlannerConfig(), limits)
    assert law[0] > 0.0  # the law alone creeps on, curling in
    turning = PlannerConfig(turn_in_place=True)
    assert turn_in_place_radius(turning, 0.15) == pytest.approx(0.075)
    assert turn_in_place_radius(turning, 0.05) == pytest.approx(0.025)
    assert turn_in_place_radius(PlannerConfig(), 0.15) == 0.0  # the paper's law alone
    turned = go_to_pose_command(near, goal, PlannerConfig(), limits, turn_within=0.09)
    assert turned[0] == 0.0 and turned[1] < -1.0  # turns toward heading 0 at once
    assert np.array_equal(go_to_pose_command(near, goal, PlannerConfig(), limits, turn_within=0.08), law)


def test_a_burger_near_the_goal_with_its_heading_off_turns_in_place_and_arrives_in_time():
    # Campaign mixed #112 on the Burger with the oracle: within 0.15 m of the goal position at 35.8 s, the law's
    # speed k_rho e faded while the heading was 0.7-1.4 rad off; it curled in for the last 4 s and timed out 2.7 cm
    # from the goal position, 0.67 rad off its heading. Turning in place within 7.5 cm it arrives at 38.4 s.
    row = run_spec(RunSpec("mixed", 112, "oracle", "mpc_cbf_viability", overrides=("robot_profile=burger",)))
    assert row.success and row.time_to_goal_s < 40.0


def test_the_approach_speed_floor_keeps_the_laws_path_and_drives_it_sooner():
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import go_to_pose_command

    limits, goal = RobotLimits(wheel_speed_max=0.2097), np.array([2.5, 0.0, 0.0])
    near, far = np.array([2.44, -0.03, 0.5]), np.array([1.5, -0.4, 0.5])  # 6.7 cm and 1.08 m from the goal
    floored = PlannerConfig(approach_speed_min=0.05)
    law, sooner = (
        go_to_pose_command(near, goal, PlannerConfig(), limits),
        go_to_pose_command(near, goal, floored, limits),
    )
    assert law[0] < 0.05 and sooner[0] == pytest.approx(0.05 * np.cos(np.arctan2(0.03, 0.06) - 0.5))
    assert sooner[1] / sooner[0] == pytest.approx(law[1] / law[0])  # the same curvature: the same path
    assert np.array_equal(
        go_to_pose_command(far, goal, floored, limits), go_to_pose_command(far, goal, PlannerConfig(), limits)
    )


@pytest.mark.parametrize("off", [np.pi - 0.3, np.pi - 0.05, -np.pi + 0.05, -np.pi + 0.3])
def test_a_heading_about_pi_off_is_turned_one_way_on_both_sides_of_pi(off):
    # Campaign head_on #10 and #39 on the Burger, oracle: at the goal position facing away, the wrapped heading
    # error flipped sign across pi, the lagging robot overshot it each step and was sent back: a 2-cycle that
    # deadlocked 2 cm from the goal.
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import go_to_pose_command

    goal = np.array([2.5, 0.0, 0.4])
    z = np.array([2.5, 0.0, 0.4 + off])
    u = go_to_pose_command(z, goal, PlannerConfig(), RobotLimits(wheel_speed_max=0.2097), turn_within=0.075)
    assert u[0] == 0.0 and u[1] > 1.0  # counter-clockwise, at speed


@pytest.mark.parametrize("off", [np.pi - 0.3, np.pi - 0.05, -np.pi + 0.05, -np.pi + 0.3])
def test_a_robot_turning_clockwise_about_pi_off_keeps_turning_clockwise(off):
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import go_to_pose_command

    goal = np.array([2.5, 0.0, 0.4])
    z = np.array([2.5, 0.0, 0.4 + off])
    u = go_to_pose_command(
        z, goal, PlannerConfig(), RobotLimits(wheel_speed_max=0.2097), turn_within=0.075, turning=-0.5
    )
    assert u[0] == 0.0 and u[1] < -1.0


def test_a_flow_behind_the_robot_is_turned_to_the_way_it_already_turns():
    # Campaign mixed #95 on the Burger, LiDAR: with its waypoint about pi behind it, the flow's wrapped heading
    # error flipped sign every step or two, and the robot spun back and forth in place for seconds.
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import reference_command

    z = np.array([0.0, 0.0, 0.0])
    goal = np.array([-2.0, 0.05, 0.0])  # behind the robot, 1.5 deg off pi
    centres, guards = np.array([[-0.9, 0.0]]), np.array([0.5])  # ahead of it on the way: the flow counts
    clockwise, counter_clockwise = (
        reference_command(
            z, goal, centres, guards, gains=PlannerConfig(), limits=RobotLimits(wheel_speed_max=0.2097), turning=turning
        )[1]
        for turning in (-2.0, 2.0)
    )
    assert clockwise < 0.0 < counter_clockwise and counter_clockwise - clockwise > 1.0


def test_the_plan_turns_the_way_of_the_command_in_flight():
    from drake_mpccbf.config import PlannerConfig, RobotLimits
    from drake_mpccbf.planning.reference import plan_reference
    from drake_mpccbf.port_values import ObstacleList

    goal = np.array([2.5, 0.0, 0.4])
    z0 = np.array([2.5, 0.0, 0.4 + np.pi - 0.1])
    headings = {
        turning: plan_reference(
            z0,
            goal,
            0.0,
            ObstacleList(0.0),
            np.zeros(0),
            dt=0.1,
            horizon=8,
            gains=PlannerConfig(turn_in_place=True),
            limits=RobotLimits(wheel_speed_max=0.2097),
            turn_within=0.075,
            turning=turning,
        ).states[:, 2]
        for turning in (-1.0, 1.0)
    }
    assert np.all(np.diff(headings[-1.0]) < 0.0) and np.all(np.diff(headings[1.0]) > 0.0)


def test_a_burger_facing_away_at_the_goal_turns_round_and_arrives():
    row = run_spec(RunSpec("head_on", 10, "oracle", "mpc_cbf_viability", overrides=("robot_profile=burger",)))
    assert row.success and row.time_to_goal_s < 40.0


MOVER_CENTRE, MOVER_GUARD, MOVER_UP = np.array([[0.0, 0.0]]), np.array([0.6]), np.array([[0.0, 0.18]])


@pytest.mark.parametrize("p, heading", [((-0.3, 0.6), 1.1), ((-0.35, 0.52), 1.1), ((0.3, 0.6), -2.0)])
def test_a_mover_coming_at_the_robot_is_passed_behind_not_fled_ahead_of(p, heading):
    # Campaign mixed #34, #53 and #124 on the Burger: a mover at 0.18 m/s comes up at the robot, the goal beyond
    # it. Modulated where it is, its guard circle's tangent takes the robot across its front, up with it, and the
    # robot ran ahead of it out of the workspace (to y = 3.4-3.7 m) until the time limit. Relative to it, and
    # behind it, the flow steps off its path and against its motion.
    p = np.array(p)
    goal = np.array([1.5 if p[0] < 0 else -1.5, -2.5])
    where_it_is = guidance_flow(p, goal, MOVER_CENTRE, MOVER_GUARD, heading=heading)
    relative = guidance_flow(
        p, goal, MOVER_CENTRE, MOVER_GUARD, heading=heading, velocities=MOVER_UP, speed=_burger_top_speed()
    )
    assert relative @ MOVER_UP[0] < 0.0  # not along its path
    assert where_it_is @ MOVER_UP[0] > 0.0 or where_it_is[0] * p[0] < 0.0  # ahead of it, or across its front
    assert relative[0] * p[0] > 0.0  # stays on its own side of the mover's path
    assert np.linalg.norm(relative) == pytest.approx(1.0)


def _burger_top_speed() -> float:
    """The Burger's top speed in its wheel-limit polygon [m/s]."""
    from drake_mpccbf.config import RobotLimits

    return RobotLimits(wheel_speed_max=0.2097).speed_max()


def test_a_fast_mover_far_off_does_not_turn_the_flow_round():
    # Campaign mixed #42 on the Burger, LiDAR, N = 20, at 5.5 s: a mover at 0.28 m/s (faster than the Burger) on a
    # path 2 m to the robot's side, 1.2 m outside its guard circle. Its velocity counted in full, the flow pointed
    # back (-2.78 rad against 1.29 without velocities, the slow mover then passed behind too) and the robot spun in
    # place for 5 s.
    p, waypoint = np.array([0.09, 0.39]), np.array([0.93, 0.72])
    centres = np.array([[0.71, -0.25], [1.28, 0.12], [0.24, -0.42], [2.2, -0.01], [1.74, -0.04]])
    guard = np.array([0.65, 0.68, 0.61, 0.94, 0.94])
    velocities = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-0.001, 0.282], [0.0, 0.036]])
    speed = _burger_top_speed()
    plain = guidance_flow(p, waypoint, centres, guard, heading=1.82)
    kwargs = {"heading": 1.82, "velocities": velocities, "speed": speed}
    reached = guidance_flow(p, waypoint, centres, guard, **kwargs, velocity_reach=0.6)
    everywhere = guidance_flow(p, waypoint, centres, guard, **kwargs)
    assert abs(np.arctan2(reached[1], reached[0]) - np.arctan2(plain[1], plain[0])) < 0.1
    angle = np.arctan2(plain[1], plain[0])
    assert abs(np.arctan2(everywhere[1], everywhere[0]) - angle) > 0.2  # the velocity at any distance bends it

    def alone(j, q, **reach):
        return guidance_flow(
            q, waypoint, centres[j : j + 1], guard[j : j + 1], velocities=velocities[j : j + 1], speed=speed, **reach
        )

    near = np.array([1.5, -0.01])  # inside the fast mover's guard circle: its velocity in full
    assert np.array_equal(alone(3, near, velocity_reach=0.6), alone(3, near))
    assert np.array_equal(alone(4, p, velocity_reach=0.6), alone(4, p))  # a mover slower than the robot: in full
    assert not np.array_equal(alone(3, p, velocity_reach=0.6), alone(3, p))


def test_a_static_circle_given_zero_velocity_bends_the_flow_as_without_velocities():
    rng = np.random.default_rng(3)
    for _ in range(200):
        p, goal = rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2)
        centres, guard = rng.uniform(-2, 2, (3, 2)), rng.uniform(0.2, 0.8, 3)
        heading = float(rng.uniform(-np.pi, np.pi))
        plain = guidance_flow(p, goal, centres, guard, heading=heading)
        still = guidance_flow(p, goal, centres, guard, heading=heading, velocities=np.zeros((3, 2)), speed=0.21)
        assert np.array_equal(plain, still)


def test_a_burger_meeting_a_mover_from_ahead_passes_behind_it_and_arrives():
    # Campaign mixed #34 on the Burger with the LiDAR, N = 20: planning around the mover where it is, the robot ran
    # ahead of it under the fallback, out of the workspace to y = 3.36 m, and timed out.
    row = run_spec(RunSpec("mixed", 34, "lidar", "mpc_cbf_viability_n20", overrides=("robot_profile=burger",)))
    assert row.success and row.time_to_goal_s < 40.0


def test_lidar_velocity_noise_does_not_choose_the_side_of_a_static_circle():
    # Campaign mixed #42 on the Burger, LiDAR, at 17.1 s: on the guard circle of a static obstacle (index 1) whose
    # track had 1.7 mm/s of velocity noise, that noise passed it "behind" and turned the flow round (-2.47 rad),
    # while at 17.0 s, the same place, it did not: the robot spun in place between the two for 10 s.
    p, heading, waypoint = np.array([0.8774, 0.6431]), 1.5538, np.array([1.2845, 0.8026])
    centres = np.array([[0.7084, -0.2518], [1.2845, 0.1068], [0.2783, -0.4227], [2.1721, 3.0533], [1.7463, 0.5635]])
    guard = np.array([0.6461, 0.6715, 0.619, 0.9331, 0.7316])
    noisy = np.array([[0.0029, 0.0031], [-0.0006, 0.0016], [0.0092, -0.0021], [-0.0027, 0.2682], [-0.0047, 0.0524]])
    still = noisy.copy()
    still[:3] = 0.0
    kwargs = {"heading": heading, "speed": _burger_top_speed()}
    flow = guidance_flow(p, waypoint, centres, guard, velocities=noisy, **kwargs)
    clean = guidance_flow(p, waypoint, centres, guard, velocities=still, **kwargs)
    assert flow @ clean > np.cos(0.1)
    assert flow @ (waypoint - p) > 0.0  # toward the route's waypoint, not round


@pytest.mark.parametrize("heading", [0.3, -0.3])
def test_a_slow_mover_head_on_is_passed_on_the_side_ahead_a_fast_one_behind(heading):
    # A mover crossing upward head-on: below half the robot's speed its side follows the heading, as a static
    # circle's (passing behind it meant waiting for it: campaign mixed #10, #97 on the Burger); faster, behind it.
    speed = _burger_top_speed()
    for mover_speed, behind in ((0.05, False), (0.6 * speed, True)):
        velocity = np.array([[0.0, mover_speed]])
        flow = guidance_flow(np.zeros(2), GOAL, CENTRE, GUARD, heading=heading, velocities=velocity, speed=speed)
        expected = -1.0 if behind else np.sign(heading)  # behind an upward mover is below it
        assert np.sign(flow[1]) == expected, (mover_speed, flow)
