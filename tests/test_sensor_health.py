"""Never blind, never silent: scans judged against what the sensor should see, blindness, stale estimates."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpccbf.config import EstimatorConfig, LidarConfig, RobotLimits, SensorHealthConfig, Workspace, load_scenario
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.perception.health import judge_scan
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.port_values import LaserScan, Obstacle, ObstacleList, ReferenceTrajectory, Verdict
from drake_mpccbf.simulation import simulate
from drake_mpccbf.systems import Lidar2d, LidarObstacleEstimator

ROOM = wall_segments(Workspace(walled=True).room_walls())
NO_WALLS = (np.zeros((0, 2)), np.zeros((0, 2)))
HEALTH = SensorHealthConfig()
POSE = np.array([0.5, 0.2, 0.3])
EMPTY = ObstacleList(0.0)


def sweep(obstacles=EMPTY, walls=ROOM, pose=POSE, stamp=0.0, **lidar):
    return simulate_scan(pose, obstacles, walls, config=LidarConfig(**lidar), stamp=stamp)


def one(x, y, r=0.15, v=(0.0, 0.0), stamp=0.0):
    return ObstacleList(stamp, (Obstacle(np.array([x, y]), r, np.array(v)),))


def test_a_good_scan_in_a_room_is_healthy_with_its_noise_measured():
    health = judge_scan(sweep(noise_std=0.01), POSE, ROOM, EMPTY, config=HEALTH)
    assert health.verdict == Verdict.HEALTHY and health.reason == ""
    assert health.expected_beams >= 340 and health.returned_beams == health.expected_beams
    assert health.range_noise_m == pytest.approx(0.01, rel=0.25)


def test_an_unknown_obstacle_in_front_of_a_wall_is_no_fault():
    health = judge_scan(sweep(one(1.2, 0.4, 0.4)), POSE, ROOM, EMPTY, config=HEALTH)
    assert health.verdict == Verdict.HEALTHY


@pytest.mark.parametrize("dropout", [0.9, 0.99, 0.999])
def test_dropout_in_a_room_is_unhealthy(dropout):
    health = judge_scan(sweep(dropout_probability=dropout), POSE, ROOM, EMPTY, config=HEALTH)
    assert health.verdict == Verdict.UNHEALTHY
    assert "beams that should return did" in health.reason and health.returned_beams < 0.2 * health.expected_beams


def test_noisy_ranges_in_a_room_are_unhealthy():
    health = judge_scan(sweep(noise_std=0.1), POSE, ROOM, EMPTY, config=HEALTH)
    assert health.verdict == Verdict.UNHEALTHY and "range noise 0.1" in health.reason


def test_an_open_world_with_nothing_tracked_cannot_be_judged():
    dead = judge_scan(
        sweep(one(2.0, 0.5), walls=NO_WALLS, dropout_probability=0.999), POSE, NO_WALLS, EMPTY, config=HEALTH
    )
    assert dead.verdict == Verdict.UNVERIFIABLE and dead.healthy  # taken at its word: the documented limit


def test_a_confirmed_track_that_goes_dark_makes_an_open_world_scan_unhealthy():
    obstacle = one(1.5, 0.5, 0.3)
    seen = judge_scan(sweep(obstacle, walls=NO_WALLS), POSE, NO_WALLS, obstacle, config=HEALTH)
    dark = judge_scan(
        sweep(obstacle, walls=NO_WALLS, dropout_probability=0.99), POSE, NO_WALLS, obstacle, config=HEALTH
    )
    assert seen.verdict == Verdict.HEALTHY and seen.expected_beams >= HEALTH.min_expected_beams
    assert dark.verdict == Verdict.UNHEALTHY


def open_world_reasons(first, later, steps=7, **lidar):
    """blind_reason after each of ``steps`` scans of ``later`` (``lidar`` settings), once ``first`` has been
    tracked (open world)."""
    estimator = LidarObstacleEstimator(EstimatorConfig(confirm_hits=1, max_misses=3), 0.1)
    context = estimator.CreateDefaultContext()
    estimator.GetInputPort("pose").FixValue(context, POSE)
    simulator = Simulator(estimator, context)
    estimator.GetInputPort("scan").FixValue(context, sweep(first, walls=NO_WALLS, stamp=0.0))
    simulator.AdvanceTo(0.05)
    reasons = []
    for k in range(1, steps + 1):
        estimator.GetInputPort("scan").FixValue(context, sweep(later, walls=NO_WALLS, stamp=0.1 * k, **lidar))
        simulator.AdvanceTo(0.1 * k + 0.05)
        reasons.append(estimator.GetOutputPort("obstacles_W").Eval(context).blind_reason)
    return reasons


def test_a_lidar_that_goes_dark_in_front_of_a_tracked_obstacle_stays_caught():
    """The tracker drops the dark track after max_misses scans and the scans become unverifiable: without the
    latch they would be believed again, and the robot would drive on in an empty world."""
    obstacle = one(1.5, 0.5, 0.3)
    reasons = open_world_reasons(obstacle, obstacle, dropout_probability=0.999)
    assert all(r.startswith("LiDAR unhealthy") for r in reasons)


def test_a_false_track_does_not_blind_a_working_lidar_for_good():
    # The first sweep shows an obstacle that is then gone; another one, further out, still returns.
    reasons = open_world_reasons(one(1.5, 0.5, 0.3), one(-2.0, -1.0, 0.4))
    assert reasons[0].startswith("LiDAR unhealthy") and reasons[-1] == ""


def test_zero_readings_are_no_returns():
    """Drivers write 0 for "no return": a scan of zeros in a room must not be judged healthy."""
    scan = sweep()
    zeros = dc.replace(scan, ranges=np.zeros(len(scan.ranges)))
    assert judge_scan(zeros, POSE, ROOM, EMPTY, config=HEALTH).verdict == Verdict.UNHEALTHY


def test_readings_that_do_not_show_the_room_are_unhealthy():
    scan = sweep()
    constant = dc.replace(scan, ranges=np.full(len(scan.ranges), 1.0))  # a stuck sensor, every beam at 1 m
    health = judge_scan(constant, POSE, ROOM, EMPTY, config=HEALTH)
    assert health.verdict == Verdict.UNHEALTHY and "off the walls" in health.reason


def test_a_scan_without_beams_is_unhealthy():
    scan = LaserScan(stamp=0.0, angle_increment=0.1, ranges=np.zeros(0))
    assert judge_scan(scan, POSE, ROOM, EMPTY, config=HEALTH).verdict == Verdict.UNHEALTHY


def estimator_in_room(**health):
    walls = Workspace(walled=True).room_walls()
    estimator = LidarObstacleEstimator(
        EstimatorConfig(confirm_hits=1), 0.1, health=SensorHealthConfig(**health), walls=walls
    )
    context = estimator.CreateDefaultContext()
    estimator.GetInputPort("pose").FixValue(context, POSE)
    return estimator, context, Simulator(estimator, context)


def test_an_unhealthy_scan_keeps_the_last_healthy_view_and_says_why():
    estimator, context, simulator = estimator_in_room()
    obstacle = one(1.5, 0.5)
    estimator.GetInputPort("scan").FixValue(context, sweep(obstacle, stamp=0.0))
    simulator.AdvanceTo(0.05)
    seen = estimator.GetOutputPort("obstacles_W").Eval(context)
    assert len(seen) == 1 and seen.blind_reason == ""
    estimator.GetInputPort("scan").FixValue(context, sweep(obstacle, stamp=0.1, dropout_probability=0.99))
    simulator.AdvanceTo(0.15)
    blind = estimator.GetOutputPort("obstacles_W").Eval(context)
    report = estimator.GetOutputPort("diagnostics").Eval(context)
    assert blind.blind_reason.startswith("LiDAR unhealthy") and len(blind) == 1 and blind.stamp == 0.0
    assert report.health.verdict == Verdict.UNHEALTHY and report.unhealthy_scans == 1


def test_stepping_to_exactly_the_scan_time_loses_no_scan():
    """An outside loop that fixes the scan stamped t_k and advances to exactly t_k: the estimator's update at t_k
    runs only at the next advance, after the pose history's newest entry. No scan is lost: dropped silently,
    they would leave the estimate frozen at t = 0."""
    estimator, context, simulator = estimator_in_room()
    stamps = []
    for k in range(6):
        t = 0.1 * k
        estimator.GetInputPort("scan").FixValue(context, sweep(one(1.5, 0.5), stamp=t))
        simulator.AdvanceTo(t)
        stamps.append(estimator.GetOutputPort("obstacles_W").Eval(context).stamp)
    report = estimator.GetOutputPort("diagnostics").Eval(context)
    # Each scan is placed at the next advance, at most 0.1 s past the newest pose (a bounded extrapolation).
    assert stamps[-1] >= 0.4 - 1e-9 and report.unplaced_scans == 0


def test_a_scan_far_ahead_of_the_poses_is_counted_with_its_reason():
    estimator, context, simulator = estimator_in_room()
    estimator.GetInputPort("scan").FixValue(context, sweep(stamp=5.0))
    simulator.AdvanceTo(0.05)
    report = estimator.GetOutputPort("diagnostics").Eval(context)
    assert report.unplaced_scans == 1 and "newer than the newest pose" in report.unplaced_reason
    assert not estimator.GetOutputPort("obstacles_W").Eval(context).observed


def test_a_failed_lidar_sends_no_sweep_after_its_failure_time():
    lidar = Lidar2d(LidarConfig(fail_after_s=0.3))
    context = lidar.CreateDefaultContext()
    lidar.GetInputPort("pose").FixValue(context, POSE)
    lidar.GetInputPort("obstacles_W").FixValue(context, EMPTY)
    simulator = Simulator(lidar, context)
    simulator.AdvanceTo(1.0)
    assert lidar.GetOutputPort("scan").Eval(context).stamp == pytest.approx(0.2)


REFERENCE = ReferenceTrajectory(np.zeros(9), np.tile([0.0, 0.0, 0.0], (9, 1)), np.tile([0.22, 0.0], (8, 1)))


@pytest.fixture(scope="module")
def policy():
    return make_policy(load_scenario("paper-static"))


def test_a_blind_controller_stands_still(policy):
    view = dc.replace(one(2.0, 0.0), blind_reason="LiDAR unhealthy: 3 of 300 beams")
    d, _ = policy.step(0.0, np.zeros(3), REFERENCE, view, memory=ControllerMemory())
    assert d.mode == "blind" and d.fallback_source == "stand_still" and d.fallback_reason == view.blind_reason
    np.testing.assert_array_equal(d.command, [0.0, 0.0])


def test_estimates_age_with_the_controller_clock(policy):
    d, _ = policy.step(3.0, np.zeros(3), REFERENCE, one(2.0, 0.0, stamp=2.0), memory=ControllerMemory())
    assert d.mode == "blind" and "1.00 s old" in d.fallback_reason
    fresh, _ = policy.step(3.0, np.zeros(3), REFERENCE, one(2.0, 0.0, stamp=2.8), memory=ControllerMemory())
    assert fresh.mode == "mpc"


def test_a_blind_robot_escapes_an_obstacle_its_last_view_sees_coming():
    def last_view(view: ObstacleList) -> SafetyContext:  # its keep-out 0.45 m, held; dt 0.1 s
        return SafetyContext(obstacles=view, radii=np.array([0.45]), t=0.0, dt=0.1, gamma=0.2, limits=RobotLimits())

    charging = last_view(one(0.7, 0.0, 0.15, v=(-0.1, 0.0)))  # reaches the stopped robot in 2.5 s
    choice = charging.blind_command(np.zeros(3), steps=30, plan_s=0.0, workspace=None)
    assert choice.source == "blind_escape" and choice.command[0] < 0  # backs away, along its heading
    far = last_view(one(3.0, 0.0, 0.15, v=(-0.1, 0.0)))
    assert far.blind_command(np.zeros(3), steps=30, plan_s=0.0, workspace=None).source == "stand_still"
    never = charging.blind_command(np.zeros(3), steps=0, plan_s=0.0, workspace=None)
    assert never.source == "stand_still"  # sensor_health.blind_escape_s: 0


def test_a_blind_start_in_a_room_never_moves_and_says_why():
    s = simulate(
        load_scenario(
            "paper-static-walled",
            overrides=["lidar.dropout_probability=0.9", "lidar.fault_injection=true", "time_limit_s=5"],
        )
    ).summary
    assert not s.reached and s.max_abs_v == 0.0 and s.blind_steps >= 45
    assert s.stop_reason.startswith("time limit (5 s): blind since 0.") and "LiDAR unhealthy" in s.stop_reason
    assert s.sensor.unhealthy_scans == s.sensor.scans_judged > 0
    assert s.blind_reasons == {"LiDAR unhealthy": s.blind_steps}


def test_a_lidar_that_dies_mid_run_leaves_the_robot_out_of_the_keep_out():
    s = simulate(load_scenario("paper-dynamic-walled", overrides=["lidar.fail_after_s=8", "time_limit_s=30"])).summary
    assert s.min_h > 0 and s.keep_out_entries_by_own_motion == 0
    assert "stale estimate" in s.stop_reason and s.sensor.max_estimate_age_s > 20


def test_an_open_world_dead_lidar_is_reported_not_hidden():
    """The documented limit: with no walls and nothing tracked, a dead LiDAR looks like an empty world."""
    s = simulate(
        load_scenario("paper-static", overrides=["lidar.dropout_probability=0.99", "lidar.fault_injection=true"])
    ).summary
    assert s.sensor.unverifiable_scans == s.sensor.scans_judged
    assert "could not be judged" in s.sensor.warning
    assert s.collided and s.min_body_gap_m < 0  # and the summary says so, beside "reached"


def test_more_obstacles_than_controller_slots_run_safely():
    scenario = load_scenario(
        "paper-static",
        overrides=[
            "perception=oracle",
            "controller.max_obstacles=1",
            "obstacles=[{position: [1.5, 1.5], radius: 0.15}, {position: [0.5, 2.5], radius: 0.15}, "
            "{position: [2.5, 0.5], radius: 0.15}]",
        ],
    )
    s = simulate(scenario).summary
    assert s.reached and s.min_h >= 0


def test_a_partly_hidden_static_obstacle_with_a_wrong_velocity_is_no_sensor_fault():
    """Campaign static #98: an obstacle half behind another is fitted too large (0.27 m for 0.18 m) with a
    spurious 0.37 m/s. Judged only where that velocity predicts it, its beams would "miss", a false alarm that
    stops the robot; a track's core lies inside the obstacle both where it was and where it is predicted."""
    from drake_mpccbf.verification.campaign import campaign_scenario

    s = simulate(campaign_scenario("static", 98, "lidar", seed=0)).summary
    assert s.sensor.unhealthy_scans == 0 and s.blind_steps == 0 and s.reached


def test_the_run_report_says_why_the_goal_was_not_reached_and_shades_blindness(tmp_path):
    from drake_mpccbf.runs.folder import write_run_folder

    result = simulate(
        load_scenario(
            "paper-static-walled",
            overrides=["lidar.dropout_probability=0.99", "lidar.fault_injection=true", "time_limit_s=3"],
        )
    )
    write_run_folder(result, tmp_path)
    page = (tmp_path / "report.html").read_text()
    assert "did not reach the goal: time limit (3 s): blind since 0.2 s (LiDAR unhealthy" in page
    assert ", 28 blind." in page
    assert np.all(result.signals["mode"][2:-1] == "blind")  # the shaded stretch of barrier.png and inputs.png
