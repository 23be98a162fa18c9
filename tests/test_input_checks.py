"""Every value from outside is checked where it enters: the port values' constructors, Navigator.step, the
adapter and the ROS 2 example; bad ones are clear errors or a blind robot that says why, never motion."""

import importlib.util
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from drake_mpccbf.config import EstimatorConfig, ScenarioError, load_scenario
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.hardware.ros2_conversions import scan_message
from drake_mpccbf.navigator import NO_SCAN, Navigator, SensorWarning
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.perception.tracker import ObstacleTracker
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import LaserScan, Obstacle, ObstacleList
from drake_mpccbf.truth import true_obstacles

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RING = 2 * np.pi / 360


def ring(ranges, **fields) -> LaserScan:
    fields = {"stamp": 0.0, "angle_min": 0.0, "angle_increment": RING} | fields
    return LaserScan(ranges=np.asarray(ranges, dtype=float), **fields)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: ring(np.full(360, 2.0), angle_increment=math.nan), "LaserScan.angle_increment"),
        (lambda: ring(np.full(360, -1.0)), "LaserScan.ranges must be >= 0"),
        (lambda: LaserScan(stamp=0.0, ranges=np.full(360, 2.0)), "LaserScan.angle_min is required"),
        (lambda: LaserScan(stamp=0.0, angle_min=0.0, ranges=np.full(360, 2.0)), "LaserScan.angle_increment is req"),
        (lambda: ring(np.full(360, 2.0), angle_increment=1.0), "LaserScan.angle_increment must be in radians"),
        (lambda: ring(np.full(360, 2.0), angle_increment=0.0), "LaserScan.angle_increment"),
        (lambda: ring(np.full(360, 2.0), time_increment=0.01), "LaserScan.time_increment"),
        (lambda: ring(np.full(360, 2.0), range_min=3.0, range_max=2.0), "LaserScan.range_max"),
        (lambda: LaserScan(stamp=math.inf, angle_min=0.0, angle_increment=RING, ranges=np.ones(3)), "LaserScan.stamp"),
    ],
)
def test_a_malformed_scan_cannot_be_made(make, field):
    with pytest.raises(ValueError, match=field.replace("(", r"\(")):
        make()


def test_no_return_is_nan_or_inf_and_a_clockwise_sweep_is_a_scan():
    scan = ring(np.r_[np.full(180, np.nan), np.full(180, np.inf)], time_increment=-0.2 / 360)
    assert len(scan.ranges) == 360 and scan.end == 0.0


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Obstacle(np.array([1.5, 1.5]), math.nan, np.zeros(2)), "Obstacle.radius"),
        (lambda: Obstacle(np.array([1.5, 1.5]), -0.1, np.zeros(2)), "Obstacle.radius"),
        (lambda: Obstacle(np.array([1.5, 1.5]), 0.0, np.zeros(2)), "Obstacle.radius"),
        (lambda: Obstacle(np.array([math.inf, 1.5]), 0.15, np.zeros(2)), "Obstacle.p_WO"),
        (lambda: Obstacle(np.array([1.5, 1.5]), 0.15, np.array([math.nan, 0.0])), "Obstacle.v_WO"),
        (lambda: Obstacle(np.array([1.5, 1.5, 0.0]), 0.15, np.zeros(2)), "Obstacle.p_WO"),
        (lambda: Obstacle(np.ones(2), 0.15, np.zeros(2), np.array([[1.0, 0.0], [0.0, -1.0]])), "covariance"),
        (lambda: Obstacle(np.ones(2), 0.15, np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]])), "covariance"),
        (lambda: ObstacleList(math.inf), "ObstacleList.stamp"),
        (lambda: ObstacleList(math.nan, (Obstacle(np.ones(2), 0.1, np.zeros(2)),)), "ObstacleList.stamp"),
        (lambda: ObstacleList(0.0, [Obstacle(np.ones(2), 0.1, np.zeros(2))]), "ObstacleList.obstacles"),
    ],
)
def test_a_malformed_obstacle_cannot_be_made(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_an_obstacle_has_no_silent_static_default():
    with pytest.raises(TypeError, match="v_WO"):
        Obstacle(p_WO=np.array([1.5, 1.5]), radius=0.15)


@pytest.fixture(scope="module")
def oracle_navigator():
    return Navigator(load_scenario("paper-static", overrides=["perception=oracle"]))


def test_obstacles_from_the_future_are_refused_and_leave_the_navigator_as_it_was(oracle_navigator):
    future = ObstacleList(0.5, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    with pytest.raises(ValueError, match="obstacles stamped 0.5 s must not be after t = 0.0 s"):
        oracle_navigator.step(0.0, np.zeros(3), obstacles=future)
    command, diagnostics = oracle_navigator.step(0.0, np.zeros(3), obstacles=ObstacleList(0.0))  # still step 0
    assert diagnostics.mode == "mpc" and np.isfinite(command).all()


def test_a_policy_stands_still_on_a_non_finite_pose_and_never_solves():
    scenario = load_scenario("paper-static", overrides=["perception=oracle"])
    policy = make_policy(scenario)
    policy.propose = lambda *args: pytest.fail("a non-finite pose reached the solver")
    c = scenario.controller
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    reference = scenario_reference(
        scenario, np.zeros(3), 0.0, obstacles, obstacles.keep_out_radii(c.safety_margin, at=0.0)
    )
    decision, _ = policy.step(0.0, np.array([0.0, math.nan, 0.0]), reference, obstacles, memory=ControllerMemory())
    assert decision.mode == "blind" and not decision.command.any()
    assert decision.fallback_reason.startswith("bad input: pose")


def test_a_refused_scan_leaves_the_robot_blind_with_the_reason_until_a_healthy_one():
    scenario = load_scenario("paper-static-walled")
    navigator, walls = Navigator(scenario), wall_segments(scenario.all_walls())
    pose = scenario.start.as_array()

    def sweep(t):
        return simulate_scan(pose, true_obstacles(scenario.obstacles, t), walls, config=scenario.lidar, stamp=t)

    modes = []
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        for k in range(12):
            t = 0.1 * k
            scan = NO_SCAN if k % 2 else sweep(t)
            if k == 6:
                scan = LaserScan.refusal(t, "LaserScan.angle_increment must be finite, got nan")
            command, diagnostics = navigator.step(t, pose, scan=scan)
            modes.append((diagnostics.mode, diagnostics.fallback_reason))
    assert modes[7][0] == "blind" and "scan refused: LaserScan.angle_increment" in modes[7][1]
    assert modes[-1][0] == "mpc"  # the next healthy scan gives the robot its sight back
    assert navigator.estimator_diagnostics.refused_scans == 1
    assert [w.category for w in shown].count(SensorWarning) == 1  # once, not per step


def test_the_ros2_node_survives_a_malformed_scan_and_stands_still(rosidl_stand_ins):
    from drake_mpccbf.hardware.rclpy_transport import from_ros, to_ros
    from drake_mpccbf.hardware.ros2_conversions import odometry_message

    spec = importlib.util.spec_from_file_location("ros2_node", EXAMPLES / "ros2_node.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)

    class Node:
        def create_subscription(self, message_class, topic, callback, qos):
            setattr(self, topic.strip("/"), callback)

        def create_publisher(self, message_class, topic, qos):
            self.published = []
            return type("Publisher", (), {"publish": lambda _, message: self.published.append(message)})()

        def create_timer(self, period, callback):
            self.timer = callback

    scenario = load_scenario("paper-static-walled")
    node, pose = Node(), scenario.start.as_array()
    navigator_node = example.NavigatorNode(node, scenario)
    walls = wall_segments(scenario.all_walls())
    for k in range(10):
        node.odom(to_ros(odometry_message(pose, np.zeros(2), 0.1 * k)))
        sweep = simulate_scan(
            pose, true_obstacles(scenario.obstacles, 0.1 * k), walls, config=scenario.lidar, stamp=0.1 * k
        )
        message = scan_message(sweep, 0.1 * k)
        if k >= 5:
            message.angle_increment = math.nan  # the driver goes bad
        node.scan(to_ros(message))
        node.timer()
    last = from_ros(node.published[-1], msg.Twist)
    assert (last.linear.x, last.angular.z) == (0.0, 0.0) and navigator_node.refused_scans == 5
    assert "scan refused: LaserScan.angle_increment" in navigator_node.navigator.estimator_diagnostics.blind_reason


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["lidar.dropout_probability=0.97"], "lidar.dropout_probability"),
        (["lidar.dropout_probability=0.999"], "lidar.dropout_probability"),
        (["lidar.noise_std=0.03"], "lidar.noise_std"),
        (["lidar.noise_std=0.03", "estimator.measurement_std=0.03"], "lidar.noise_std"),  # fits would be dropped
        (["plant.command_latency_s=1.0e+6"], "plant.command_latency_s"),
        (["plant.wheel_lag_s=30.0"], "plant.wheel_lag_s"),
        (["plant.scan_latency_s=5.0"], "plant.scan_latency_s"),
        (["obstacles.0.radius=0.0"], "obstacles.0.radius"),
    ],
)
def test_a_sensor_or_plant_that_cannot_work_is_refused_before_work(overrides, key):
    with pytest.raises(ScenarioError, match=f"'{key}'"):
        load_scenario("paper-dynamic-walled", overrides=overrides)


def test_a_noisy_lidar_is_accepted_once_the_estimator_and_the_room_are_set_for_it():
    scenario = load_scenario(
        "paper-dynamic",
        overrides=["lidar.noise_std=0.03", "estimator.measurement_std=0.03", "estimator.max_fit_rms=0.045"],
    )
    assert scenario.lidar.noise_std == 0.03
    with pytest.raises(ScenarioError, match="sensor_health.max_range_noise"):  # a room would read as unhealthy
        load_scenario(
            "paper-dynamic-walled",
            overrides=["lidar.noise_std=0.03", "estimator.measurement_std=0.03", "estimator.max_fit_rms=0.045"],
        )


def test_an_estimates_uncertainty_grows_with_its_age_as_a_kalman_prediction():
    P, C, Pv, q = np.diag([1e-4, 2e-4]), np.array([[1e-4, 0.0], [0.0, 5e-5]]), np.diag([4e-3, 1e-3]), 0.05
    obstacle = Obstacle(np.zeros(2), 0.15, np.array([0.1, 0.0]), P, Pv, C, acceleration_std=q)
    age = 1.5
    F = np.block([[np.eye(2), age * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
    G = np.array([[age**3 / 3, age**2 / 2], [age**2 / 2, age]]) * q**2
    predicted = F @ np.block([[P, C], [C.T, Pv]]) @ F.T + np.kron(G, np.eye(2))
    np.testing.assert_allclose(obstacle.position_covariance_at(age), predicted[:2, :2], rtol=1e-12)
    stds = [obstacle.position_std(age=a) for a in (0.0, 0.5, 1.0, 2.0)]
    assert stds == sorted(stds) and stds[0] == pytest.approx(np.sqrt(2e-4))
    seen = ObstacleList(10.0, (obstacle,))
    radii = [seen.keep_out_radii(0.3, uncertainty_sigmas=3.0, at=t)[0] for t in (9.0, 10.0, 11.0, 12.0)]
    assert radii[0] == radii[1] < radii[2] < radii[3]  # never shrinks below its stamp's
    assert radii[3] == pytest.approx(0.15 + 0.3 + 3.0 * obstacle.position_std(age=2.0))


def test_tracks_carry_their_velocity_uncertainty_and_a_measured_noise_raises_it():
    scenario = load_scenario("paper-static")
    truth = ObstacleList(0.0, (Obstacle(np.array([1.5, 0.3]), 0.15, np.zeros(2)),))
    quiet, noisy = ObstacleTracker(EstimatorConfig()), ObstacleTracker(EstimatorConfig())
    for k in range(5):
        scan = simulate_scan(np.zeros(3), truth, wall_segments([]), config=scenario.lidar, stamp=0.2 * k)
        calm = quiet.update(scan, np.zeros(3))
        loud = noisy.update(scan, np.zeros(3), measured_noise=0.03)
    assert noisy.measurement_std == 0.03 and quiet.measurement_std == 0.01
    assert loud.obstacles[0].position_std() > 2 * calm.obstacles[0].position_std()
    track = calm.obstacles[0]
    assert track.velocity_covariance[0, 0] > 0 and track.acceleration_std == EstimatorConfig().acceleration_std
    assert track.position_std(age=1.0) > track.position_std()


def test_the_adapter_refuses_a_malformed_scan_message_and_counts_it():
    from drake_mpccbf.hardware.adapter import TurtleBot3Adapter

    class Participant:  # the adapter's side of DDS, without DDS (tests/test_hil.py runs the real transport)
        def writer(self, topic, message_type, qos):
            return type("Writer", (), {"write": lambda self, m: None, "get_matched_subscriptions": lambda self: []})()

        def reader(self, topic, message_type, qos, on_sample=None):
            return None

    adapter = TurtleBot3Adapter(load_scenario("paper-static-walled"), Participant())
    try:
        message = scan_message(ring(np.full(360, 2.0)), 0.0)
        message.ranges = [-1.0] * 360  # a driver writing -1 for "no return"
        adapter.scans.put(message)
        scan = adapter.GetOutputPort("scan").Eval(adapter.CreateDefaultContext())
    finally:
        adapter.stop()
    assert len(scan.ranges) == 0 and scan.refused.startswith("LaserScan.ranges must be >= 0")
    assert adapter.refused_scans == {"LaserScan.ranges": 1}


def test_a_scan_message_cut_short_is_refused_not_read_as_free_space():
    from drake_mpccbf.hardware.ros2_conversions import scan_of

    message = scan_message(ring(np.full(360, 2.0)), 0.0)
    assert len(scan_of(message, 0.0, range_min=0.16, range_max=8.0).ranges) == 360
    message.ranges = message.ranges[:180]  # half the turn lost on the way
    with pytest.raises(ValueError, match="LaserScan.ranges must hold one range per beam .* 180 ranges, but 360"):
        scan_of(message, 0.0, range_min=0.16, range_max=8.0)


def test_a_one_beam_scan_needs_its_increment_too():
    """The estimator takes a bearing to each track from the increment: NaN there ended a step with a traceback."""
    with pytest.raises(ValueError, match="LaserScan.angle_increment is required"):
        LaserScan(stamp=0.0, angle_min=0.0, ranges=np.array([1.0]))
