"""The turning LiDAR: a sweep taken over 0.2 s from a moving robot, stamped at its first beam, sent late, and
undistorted by the estimator with its pose history."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_mpccbf.config import EstimatorConfig, LidarConfig, ScenarioError, load_scenario
from drake_mpccbf.perception.lidar import Sweep, simulate_scan
from drake_mpccbf.perception.pose_history import PoseHistory
from drake_mpccbf.perception.raycast import ray_circle_distances, ray_segment_distances
from drake_mpccbf.perception.tracker import ObstacleTracker, Track, detect_circles
from drake_mpccbf.port_values import LaserScan, Obstacle, ObstacleList
from drake_mpccbf.systems import Lidar2d, ObstacleField

EXACT = LidarConfig(noise_std=0.0, vary_beam_count=False)
NO_WALLS = (np.zeros((0, 2)), np.zeros((0, 2)))
DISC = ObstacleList(0.0, (Obstacle(np.array([1.0, 0.5]), 0.2, np.zeros(2)),))


def turning(t: float) -> np.ndarray:
    """A robot driving and turning at a varying rate, up to 4.5 rad/s: pose (3,) at t [s]."""
    return np.array([0.2 * t, 0.05 * t * t, 1.5 * t + 0.5 * np.sin(6 * t)])


def swept(start: float = 1.0, tick: float = 0.01, clockwise: bool = False) -> LaserScan:
    """One 0.2 s sweep from ``turning``, taken tick by tick as the Lidar2d system takes it."""
    sweep, previous = Sweep(EXACT, start, duration_s=0.2, clockwise=clockwise), None
    for k in range(21):
        t = start + k * tick
        sweep.cast(turning(t), DISC, NO_WALLS, until=t, previous=previous)
        previous = (t, turning(t))
    assert sweep.done
    return sweep.scan()


def test_raycasting_takes_one_origin_per_ray():
    origins = np.array([[0.0, 0.0], [0.0, 1.0]])
    east = np.array([[1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(
        ray_circle_distances(origins, east, np.array([[2.0, 1.0]]), np.array([0.5])), [np.inf, 1.5]
    )
    starts, ends = np.array([[1.0, 0.5]]), np.array([[1.0, 2.0]])
    np.testing.assert_allclose(ray_segment_distances(origins, east, starts, ends), [np.inf, 1.0])


def test_a_sweep_takes_each_beam_at_its_own_time():
    scan = swept()
    assert scan.stamp == 1.0 and scan.time_increment == pytest.approx(0.2 / 360)
    np.testing.assert_allclose(scan.beam_times()[[0, -1]], [1.0, 1.0 + 0.2 * 359 / 360])
    assert scan.end == pytest.approx(1.0 + 0.2 * 359 / 360)
    # Each beam's range is what that beam sees from where the robot is when it is taken.
    times = scan.beam_times()
    poses = np.array([turning(t) for t in times])
    for i in np.flatnonzero(np.isfinite(scan.ranges))[::7]:
        ray = np.array([[math.cos(poses[i, 2] + scan.angles()[i]), math.sin(poses[i, 2] + scan.angles()[i])]])
        exact = ray_circle_distances(poses[i, :2], ray, DISC.centres(), DISC.radii())[0]
        assert scan.ranges[i] == pytest.approx(exact, abs=2e-3)  # the pose between ticks is interpolated


def test_a_clockwise_sweep_lists_its_beams_against_the_turn_and_is_undistorted_all_the_same():
    """The LDS-02 turns clockwise and its driver lists the beams counter-clockwise: ranges[0] is taken last and
    stamps the scan, beam i a time_increment before beam i - 1 (docs/design/robot.md)."""
    scan = swept(clockwise=True)
    last = 1.0 + 0.2 * 359 / 360
    assert scan.stamp == pytest.approx(last) and scan.time_increment == pytest.approx(-0.2 / 360)
    assert scan.start == pytest.approx(1.0) and scan.end == pytest.approx(last)
    np.testing.assert_allclose(scan.beam_times()[[0, -1]], [last, 1.0])
    times = scan.beam_times()
    poses = np.array([turning(t) for t in times])
    checked = np.flatnonzero(np.isfinite(scan.ranges))[::7]
    for i in checked:
        ray = np.array([[math.cos(poses[i, 2] + scan.angles()[i]), math.sin(poses[i, 2] + scan.angles()[i])]])
        exact = ray_circle_distances(poses[i, :2], ray, DISC.centres(), DISC.radii())[0]
        assert scan.ranges[i] == pytest.approx(exact, abs=2e-3)
    assert len(checked) > 3
    history = PoseHistory()
    for t in np.arange(0.0, 1.3, 0.05):
        history = history.appended(t, turning(t), 2.0)
    placed, why = history.placed_sweep(scan, 0.1)
    assert why == "" and np.abs(placed - poses).max() < 0.005
    (undistorted,) = detect_circles(scan, placed, EstimatorConfig())
    assert np.linalg.norm(undistorted.centre - [1.0, 0.5]) < 0.02
    # Taken for a counter-clockwise sweep (the convention), the same ranges land elsewhere.
    misread = LaserScan(1.0, scan.angle_min, scan.angle_increment, scan.ranges, time_increment=0.2 / 360)
    wrong, _ = history.placed_sweep(misread, 0.1)
    assert all(np.linalg.norm(d.centre - [1.0, 0.5]) > 0.1 for d in detect_circles(misread, wrong, EstimatorConfig()))


def test_the_ld08_drivers_message_is_read_back_to_each_beams_time():
    """ROBOTIS' ld08_driver stamps a scan when it publishes it and sends a positive time_increment: the adapter
    maps it back (ranges[0] taken plant.lidar_stamp_delay_s before the header); read as the convention, every beam
    is up to 0.2 s off."""
    from drake_mpccbf.hardware.ros2_conversions import scan_message, scan_of

    scan, delay = swept(clockwise=True), 0.005
    published = scan.end + delay
    message = scan_message(scan, published, driver="ld08")
    assert message.time_increment > 0 and message.header.stamp.sec + message.header.stamp.nanosec * 1e-9 == (
        pytest.approx(published)
    )
    back = scan_of(message, published, range_min=scan.range_min, range_max=scan.range_max, driver="ld08", delay_s=delay)
    np.testing.assert_allclose(back.beam_times(), scan.beam_times(), atol=1e-6)
    np.testing.assert_array_equal(back.ranges, scan.ranges)
    misread = scan_of(message, published, range_min=scan.range_min, range_max=scan.range_max)
    assert np.max(np.abs(misread.beam_times() - scan.beam_times())) > 0.2


def test_a_zero_length_sweep_is_the_instant_scan():
    sweep = Sweep(LidarConfig(), 0.4)
    sweep.cast(np.array([0.1, 0.2, 0.3]), DISC, NO_WALLS)
    at_once = simulate_scan(np.array([0.1, 0.2, 0.3]), DISC, NO_WALLS, config=LidarConfig(), stamp=0.4)
    np.testing.assert_array_equal(sweep.scan().ranges, at_once.ranges)
    assert at_once.time_increment == 0.0 and at_once.end == 0.4


def test_the_pose_history_undistorts_a_sweep_on_a_turning_robot():
    """Placed with the first beam's pose, the disc of a sweep taken while the robot turns is 0.6 m off; each beam
    placed with the pose the history gives for its time (20 Hz odometry, interpolated) finds it within 2 cm."""
    scan = swept()
    history = PoseHistory()
    for t in np.arange(0.0, 1.3, 0.05):
        history = history.appended(t, turning(t), 2.0)
    poses, why = history.placed_sweep(scan, 0.1)
    assert why == "" and poses.shape == (360, 3)
    exact = np.array([turning(t) for t in scan.beam_times()])
    assert np.abs(poses - exact).max() < 0.005  # [m, m, rad]
    (undistorted,) = detect_circles(scan, poses, EstimatorConfig())
    distorted = detect_circles(scan, turning(1.0), EstimatorConfig())
    assert np.linalg.norm(undistorted.centre - [1.0, 0.5]) < 0.02
    assert all(np.linalg.norm(d.centre - [1.0, 0.5]) > 0.3 for d in distorted)


def test_a_sweep_newer_than_the_history_is_not_placed():
    history = PoseHistory().appended(0.0, np.zeros(3), 2.0).appended(0.05, np.zeros(3), 2.0)
    poses, why = history.placed_sweep(swept(start=0.0), 0.1)
    assert poses is None and "newer than the newest pose" in why


def test_a_detection_is_a_measurement_at_its_own_time():
    """A mover at 0.4 m/s seen 0.15 s before the sweep's end is not taken for where it is at the end: the track
    (held at the end) is corrected with the measurement model p + lead v."""
    track = Track(0, np.array([1.0, 0.0, 0.4, 0.0]), np.diag([1e-4, 1e-4, 1e-6, 1e-6]), stamp=2.0)
    track.correct(np.array([1.0 - 0.4 * 0.15, 0.0]), 0.01, lead_s=-0.15)  # where it was 0.15 s earlier
    np.testing.assert_allclose(track.state, [1.0, 0.0, 0.4, 0.0], atol=1e-9)
    naive = Track(0, np.array([1.0, 0.0, 0.4, 0.0]), np.diag([1e-4, 1e-4, 1e-6, 1e-6]), stamp=2.0)
    naive.correct(np.array([1.0 - 0.4 * 0.15, 0.0]), 0.01)
    assert naive.state[0] < 0.98  # pulled back toward the early sighting


def test_the_tracker_holds_its_tracks_at_the_last_beam():
    tracker = ObstacleTracker(EstimatorConfig())
    estimates = tracker.update(swept(), np.array([turning(t) for t in swept().beam_times()]))
    assert estimates.stamp == pytest.approx(1.0 + 0.2 * 359 / 360) == tracker.stamp


def _lidar_diagram(sweep_s: float, latency_s: float, fail_after_s: float = math.inf):
    builder = DiagramBuilder()
    scenario = load_scenario("paper-static")
    config = LidarConfig(fail_after_s=fail_after_s)
    lidar = builder.AddSystem(
        Lidar2d(config, walls=scenario.all_walls(), sweep_s=sweep_s, latency_s=latency_s, sample_s=0.1)
    )
    field = builder.AddSystem(ObstacleField(scenario.obstacles))
    builder.Connect(field.GetOutputPort("obstacles_W"), lidar.GetInputPort("obstacles_W"))
    builder.ExportInput(lidar.GetInputPort("pose"), "pose")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, [0.0, 0.0, 0.0])
    return diagram, lidar, Simulator(diagram, context)


def test_the_lidar_system_sends_a_sweep_after_it_ends_and_its_latency():
    diagram, lidar, simulator = _lidar_diagram(sweep_s=0.2, latency_s=0.03)
    scans = {}
    for end in np.arange(0.005, 0.75, 0.01):
        simulator.AdvanceTo(end)
        scan = lidar.GetOutputPort("scan").Eval(lidar.GetMyContextFromRoot(simulator.get_context()))
        scans[round(end - 0.005, 2)] = scan.stamp
    # On the port from the first tick at or after the end of its sweep (0.2 s) plus the latency (0.03 s).
    assert np.isnan(scans[0.22]) and scans[0.23] == 0.0 and scans[0.42] == 0.0 and scans[0.43] == pytest.approx(0.2)
    assert scans[0.63] == pytest.approx(0.4)


@pytest.mark.parametrize(("fail_after_s", "last_stamp"), [(0.3, 0.0), (0.6, 0.4)])
def test_a_failing_sensor_loses_the_sweep_it_is_taking(fail_after_s, last_stamp):
    """At 0.3 s the sweep from 0.2 s is lost. At 0.6 s the sweep from 0.4 s has just ended: it arrives (the tick
    at 6 x 0.1 = 0.6000000000000001 s is not after the failure at 0.6 s)."""
    diagram, lidar, simulator = _lidar_diagram(sweep_s=0.2, latency_s=0.0, fail_after_s=fail_after_s)
    simulator.AdvanceTo(1.5)
    scan = lidar.GetOutputPort("scan").Eval(lidar.GetMyContextFromRoot(simulator.get_context()))
    assert scan.stamp == pytest.approx(last_stamp)


ROS_DRIVEN_BURGER = ["robot_profile=burger", "plant.lidar_driver=ros"]  # its scans in sensor_msgs' convention


def test_the_sweep_settings_are_checked():
    with pytest.raises(ScenarioError, match="plant.scan_latency_s.*must be in \\[0, 1.0\\]"):
        load_scenario("paper-static", overrides=[*ROS_DRIVEN_BURGER, "plant.scan_latency_s=-0.01"])
    with pytest.raises(ScenarioError, match="lidar.period.*multiple of the turtlebot3 plant's 0.01 s tick"):
        load_scenario("paper-static", overrides=[*ROS_DRIVEN_BURGER, "lidar.period=0.205"])
    load_scenario("paper-static", overrides=["lidar.period=0.205"])  # the ideal plant's scan is taken at once
    with pytest.raises(ScenarioError, match=r"max_age_s.*\+ plant.scan_latency_s \(0.5 s\)"):
        # blind every scan
        load_scenario("paper-static", overrides=[*ROS_DRIVEN_BURGER, "plant.scan_latency_s=0.2"])
    instant = [*ROS_DRIVEN_BURGER, "plant.lidar_sweep=false", "plant.scan_latency_s=0", "lidar.period=0.205"]
    load_scenario("paper-static", overrides=instant)  # nor the Burger's, when it neither sweeps nor arrives late
    with pytest.raises(ScenarioError, match=r"lidar_stamp_delay_s.*\[0, plant.scan_latency_s \(0.03 s\)\]"):
        load_scenario(
            "paper-static",
            overrides=["robot_profile=burger", "plant.lidar_stamp_delay_s=0.05"],
        )


BURGER = ["robot_profile=burger"]


def test_undistortion_halves_the_estimators_error_on_the_burger():
    """paper-dynamic on the Burger with its sweeping LiDAR, by ground truth: the estimates are about as good as
    an instant scan's with undistortion, and several times worse without (docs/design/robot.md has the table)."""
    from drake_mpccbf.simulation import simulate

    def rmse(*extra: str) -> float:
        summary = simulate(load_scenario("paper-dynamic", overrides=["perception=lidar", *BURGER, *extra])).summary
        assert summary.reached and summary.min_h > 0
        return summary.estimator.position_rmse_m

    undistorted, distorted = rmse(), rmse("estimator.undistort=false")
    assert undistorted < 0.012 and distorted > 2 * undistorted, (undistorted, distorted)


def test_the_burger_with_the_lds02_driver_is_undistorted_as_well():
    """The LDS-02's clockwise sweep (``plant.lidar_driver: ld08``), in simulate: the estimates are as good as with
    the convention's counter-clockwise one."""
    from drake_mpccbf.simulation import simulate

    summary = simulate(
        load_scenario("paper-dynamic", overrides=["perception=lidar", *BURGER, "plant.lidar_driver=ld08"])
    ).summary
    assert summary.reached and summary.min_h > 0
    assert summary.estimator.position_rmse_m < 0.012


def test_the_estimator_samples_the_pose_before_the_robot_ticks_on():
    """Under a sweep the estimator samples the pose every 0.05 s. Declared with period 0.05, some of its samples
    fell one floating-point step after the robot's tick at the same instant (2.0500000000000003 against 2.05),
    so its history held the pose 10 ms later than its time: 5 of the first 32 mid-sample poses."""
    from drake_mpccbf.diagram import build_closed_loop

    loop = build_closed_loop(load_scenario("paper-dynamic", overrides=[*BURGER, "perception=lidar"]))
    simulator = Simulator(loop.diagram)
    robot = loop.robot.GetMyContextFromRoot(simulator.get_context())
    truth = {0: loop.robot.GetOutputPort("odometry").Eval(robot).copy()}
    for k in range(321):  # the pose at each tick, read between the ticks
        simulator.AdvanceTo(k * 0.01 + 0.005)
        truth[k + 1] = loop.robot.GetOutputPort("odometry").Eval(robot).copy()
    estimator = loop.estimator.GetMyContextFromRoot(simulator.get_context())
    history = estimator.get_abstract_state(loop.estimator._history_index).get_value()
    assert len(history.times) > 30
    for t, pose in zip(history.times, history.poses, strict=True):
        np.testing.assert_array_equal(pose, truth[round(t / 0.01)], err_msg=f"the pose sampled at {t!r}")


def test_a_run_records_each_scan_with_its_timing_and_its_bag_logs_it_on_arrival(tmp_path):
    """A run records each sweep with its timing, not as a scan taken at once, and the simulated bag logs it when it
    arrives, not at its first beam, 0.23 s before it could have arrived."""
    from drake_mpccbf.hardware.bag import read_bag, write_run_bag
    from drake_mpccbf.simulation import simulate

    for plant, robot, lag in (("turtlebot3", ROS_DRIVEN_BURGER, 0.23), ("ideal", [], 0.0)):
        result = simulate(load_scenario("paper-static", overrides=[*robot, "time_limit_s=2"]))
        s = result.signals
        np.testing.assert_allclose(s["scan_arrival_s"] - s["scan_stamp"], lag, atol=1e-9)
        scans = result.scans()
        expected = 0.2 / np.array([len(scan.ranges) for scan in scans]) if lag else 0.0
        np.testing.assert_allclose([scan.time_increment for scan in scans], expected)
        logged = [t for t, _ in read_bag(write_run_bag(result, tmp_path / f"{plant}.mcap"))["/scan"]]
        np.testing.assert_allclose(logged, s["scan_arrival_s"], atol=1e-6)
