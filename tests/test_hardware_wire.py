"""The TurtleBot3 wire conversions, QoS and domain set-up (no network)."""

import math
import time

import numpy as np
import pytest

from drake_mpccbf.config import RobotLimits
from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.hardware.dds import RELIABLE, SENSOR_DATA, domain_id, network_config
from drake_mpccbf.hardware.ros2_conversions import (
    odometry_message,
    pose_of,
    quantise_command,
    scan_message,
    scan_of,
    twist_message,
    yaw_of,
)
from drake_mpccbf.port_values import LaserScan


def test_commands_are_clipped_then_truncated_toward_zero_like_the_robot():
    limits = RobotLimits(v_max=0.22, omega_max=2.84)
    close = {"atol": 1e-12}  # some are sent one floating-point step from their 0.01 step, for the node's cast
    np.testing.assert_allclose(quantise_command([0.0199, -0.0199], limits), [0.01, -0.01], **close)
    np.testing.assert_allclose(quantise_command([0.5, -9.0], limits), [0.22, -2.84], **close)
    np.testing.assert_allclose(quantise_command([0.009, 0.03], limits), [0.0, 0.03], **close)  # 0.03 not 0.02
    np.testing.assert_allclose(quantise_command([np.nan, 0.1], limits), [0.0, 0.1], **close)


def test_the_robot_applies_the_step_the_adapter_sends():
    """The node casts 100 x to an integer (limits.node_command): 0.29 x 100 is 28.999..., so a plain 0.29 would
    be applied as 0.28 (1.16, 2.05, 2.07 and 2.32 rad/s too). Every step of the input box arrives as sent."""
    from drake_mpccbf.robot.limits import node_command

    limits = RobotLimits(v_max=0.22, omega_max=2.84)
    for k in range(-284, 285):
        intended = np.array([np.clip(k, -22, 22), k]) * 0.01
        sent = quantise_command(intended + 1e-6 * np.sign(k), limits)
        np.testing.assert_array_equal(np.round(node_command(sent) / 0.01), np.round(intended / 0.01))
        assert np.all(np.abs(sent) <= [limits.v_max, limits.omega_max])  # still within the limits


def test_yaw_survives_the_odometry_round_trip_and_bad_poses_are_rejected():
    for yaw in np.linspace(-3.1, 3.1, 13):
        message = msg.Odometry.deserialize(odometry_message(np.array([1.0, -2.0, yaw]), [0.1, 0.2], 3.5).serialize())
        np.testing.assert_allclose(pose_of(message), [1.0, -2.0, yaw], atol=1e-12)
    assert yaw_of(msg.Quaternion(0.0, 0.0, math.sin(0.25), math.cos(0.25))) == pytest.approx(0.5)
    nan = odometry_message(np.array([np.nan, 0.0, 0.0]), [0, 0], 0.0)
    assert pose_of(nan) is None
    not_a_rotation = odometry_message(np.zeros(3), [0, 0], 0.0)
    not_a_rotation.pose.pose.orientation.w = 2.0
    assert pose_of(not_a_rotation) is None


def test_twist_types_follow_the_distribution():
    assert isinstance(twist_message([0.1, 0.2], stamped=False, t=1.0), msg.Twist)
    stamped = twist_message([0.1, 0.2], stamped=True, t=1.25)
    assert isinstance(stamped, msg.TwistStamped) and msg.seconds(stamped.header.stamp) == pytest.approx(1.25)
    assert msg.Twist.__idl_typename__ == "geometry_msgs::msg::dds_::Twist_"
    assert msg.TwistStamped.__idl_typename__ == "geometry_msgs::msg::dds_::TwistStamped_"


def test_scan_keeps_nan_bins_and_takes_the_real_range_limits():
    scan = LaserScan(stamp=2.0, angle_min=0.0, angle_increment=2 * np.pi / 4, ranges=np.array([1.0, np.nan, 0.5, 7.0]))
    message = msg.LaserScan.deserialize(scan_message(scan, 2.0).serialize())
    back = scan_of(message, stamp=2.0, range_min=0.16, range_max=8.0)
    np.testing.assert_allclose(back.ranges, scan.ranges, rtol=1e-6)
    assert (back.range_min, back.range_max) == (0.16, 8.0) and back.angle_increment == pytest.approx(np.pi / 2)


def test_qos_matches_the_turtlebot3():
    from cyclonedds.qos import Policy

    assert Policy.Reliability.BestEffort in SENSOR_DATA and Policy.History.KeepLast(5) in SENSOR_DATA
    assert any(isinstance(p, Policy.Reliability.Reliable) for p in RELIABLE) and Policy.History.KeepLast(10) in RELIABLE


def test_domain_id_is_read_from_ros_domain_id(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "30")
    assert domain_id() == 30
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer in 0..232"):
        domain_id()


def test_network_config_names_the_interface_and_peers():
    xml = network_config("wlan0", ["192.168.1.20"])
    assert '<NetworkInterface name="wlan0"/>' in xml and '<Peer address="192.168.1.20"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml


def test_simulate_records_a_ros2_bag_on_the_simulated_clock(tmp_path):
    from drake_mpccbf.cli import main
    from drake_mpccbf.hardware.bag import read_bag

    out = tmp_path / "run"
    args = ["simulate", "--scenario", "paper-static", "--out", str(out), "--quiet", "--no-figures", "--bag"]
    main(args + ["--set", "time_limit_s=3"])
    signals = np.load(out / "signals.npz")
    topics = read_bag(out / "run.mcap")
    assert len(topics["/odom"]) == len(topics["/cmd_vel"]) == len(signals["t"])
    assert len(topics["/scan"]) == len(signals["scan_stamp"])
    t, odom = topics["/odom"][-1]
    assert t == pytest.approx(signals["t"][-1]) and odom.pose.pose.position.x == pytest.approx(signals["pose"][-1, 0])


def test_rclpy_conversion_round_trips_every_field(rosidl_stand_ins):
    from drake_mpccbf.hardware.rclpy_transport import from_ros, to_ros

    odometry = odometry_message(np.array([1.0, 2.0, 0.3]), [0.1, -0.2], 5.5)
    ros = to_ros(odometry)
    assert type(ros).__name__ == "Odometry" and type(ros.pose.pose.orientation).__name__ == "Quaternion"
    assert ros.header.frame_id == "odom" and ros.pose.pose.position.y == 2.0
    assert from_ros(ros, msg.Odometry) == odometry
    scan = scan_message(LaserScan(angle_min=0.0, angle_increment=0.5, ranges=np.array([1.0, 2.0])), 1.0)
    assert from_ros(to_ros(scan), msg.LaserScan).ranges == [1.0, 2.0]
    stamped = twist_message([0.1, 0.2], stamped=True, t=2.0)
    assert from_ros(to_ros(stamped), msg.TwistStamped) == stamped


def test_hil_says_when_rclpy_is_missing(tmp_path, capsys):
    from drake_mpccbf.cli import main

    try:
        import rclpy  # noqa: F401

        pytest.skip("rclpy is installed here")
    except ImportError:
        pass
    assert main(["hil", "--scenario", "paper-static", "--out", str(tmp_path), "--transport", "rclpy"]) == 2
    assert "rclpy is not importable" in capsys.readouterr().err


class _RecordingParticipant:
    """The adapter's side of a DDS participant, recording what it writes (the transport itself is tested over
    real DDS in tests/test_hil.py)."""

    def __init__(self):
        self.written = []

    def writer(self, topic, message_type, qos):
        participant = self

        class Writer:
            def write(self, message):
                participant.written.append(message)

            def get_matched_subscriptions(self):
                return []

        return Writer()

    def reader(self, topic, message_type, qos, on_sample=None):
        return None


@pytest.mark.parametrize("mode", ["fallback", "blind"])
def test_hil_sends_the_checked_command_simulate_sends(mode):
    """On a fallback or blind sample the adapter sends the checked fallback command, as simulate applies it, not
    zero: next to an approaching obstacle that command (reversing, here) is the safe one."""
    from pydrake.systems.analysis import Simulator

    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.controller_values import ControllerDiagnostics
    from drake_mpccbf.hardware.adapter import TurtleBot3Adapter

    participant = _RecordingParticipant()
    adapter = TurtleBot3Adapter(load_scenario("paper-static"), participant)
    try:
        adapter.odometry.put(np.zeros(3))
        adapter.scans.put(
            scan_message(LaserScan(stamp=0.0, angle_min=0.0, angle_increment=np.pi / 2, ranges=np.full(4, np.nan)), 0.0)
        )
        context = adapter.CreateDefaultContext()
        command = np.array([-0.11, 0.71])
        adapter.GetInputPort("command").FixValue(context, command)
        adapter.GetInputPort("diagnostics").FixValue(
            context, ControllerDiagnostics(time=0.0, command=command, mode=mode)
        )
        Simulator(adapter, context).Initialize()  # the periodic publish at t = 0 sends /cmd_vel
    finally:
        adapter.stop()
    sent = participant.written[-2]  # the last is stop()'s zero
    assert (sent.linear.x, sent.angular.z) == pytest.approx((-0.11, 0.71))


class _Wire:
    """A participant without DDS: writers record by topic, readers' callbacks are kept to deliver by hand."""

    def __init__(self):
        self.sent: dict[str, list] = {}
        self.sent_at: dict[str, list[float]] = {}  # when each was written (this computer's clock, ROS time)
        self.deliver: dict[str, object] = {}

    def writer(self, topic, *args):
        wire = self

        class Writer:
            def write(self, message):
                wire.sent.setdefault(topic, []).append(message)
                wire.sent_at.setdefault(topic, []).append(time.time())

        return Writer()

    def reader(self, topic, message_type, qos, on_sample=None):
        self.deliver[topic] = on_sample


def _stamp(message) -> float:
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def test_the_emulator_starts_its_clock_with_the_run_and_reports_the_pose_before_the_tick():
    """Before a run starts the emulator's clock runs from its own start and no fault fires; at the start message
    it restarts at that tick: /odom and /scan at the run clock's multiples, the obstacles at their t = 0 places,
    the faults counted from there. Each /odom is the pose at its stamp, before that tick's command moves it."""
    import threading

    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.emulator import TurtleBot3Emulator
    from drake_mpccbf.hardware.hil import START_TOPIC
    from drake_mpccbf.perception.lidar import simulate_scan
    from drake_mpccbf.perception.raycast import wall_segments
    from drake_mpccbf.truth import true_obstacles

    scenario = load_scenario("paper-dynamic", overrides=["lidar.dropout_probability=0"])
    wire = _Wire()
    emulator = TurtleBot3Emulator(scenario, wire, nan_odometry_after_s=0.1)
    wire.deliver["/cmd_vel"](msg.Twist(linear=msg.Vector3(0.2, 0.0, 0.0)))  # driving from the first tick
    threading.Timer(0.137, lambda: wire.deliver[START_TOPIC](msg.String("start"))).start()
    emulator.run(duration_s=0.8)
    start = emulator.run_start_s + emulator.clock_zero_s  # on the stamps' clock (ROS time)
    assert 0.13 < emulator.run_start_s < 0.6  # the tick after it arrived (0.14 on an idle machine)
    odometry = wire.sent["/odom"]
    assert odometry[0].pose.pose.position.x == 0.0  # the pose at t = 0, not after the first tick's command
    after = [m for m in odometry if _stamp(m) >= start - 1e-6]  # ROS time: microseconds apart at most
    assert after and all(abs(((_stamp(m) - start) / 0.05) - round((_stamp(m) - start) / 0.05)) < 1e-4 for m in after)
    assert math.isfinite(after[0].pose.pose.position.x)  # the fault counts from the run's start: 0.1 s later
    assert math.isnan(after[-1].pose.pose.position.x) and all(
        math.isfinite(m.pose.pose.position.x) for m in odometry if _stamp(m) < start
    )  # before the run started no fault fired, though the emulator's own clock passed 0.1 s
    scans = [m for m in wire.sent["/scan"] if _stamp(m) >= start - 1e-6]
    assert abs(_stamp(scans[0]) - start) < 1e-6  # a sweep at the run's t = 0
    x = after[0].pose.pose.position.x
    pose = np.array([x, after[0].pose.pose.position.y, 0.0])
    expected = simulate_scan(
        pose,
        true_obstacles(scenario.obstacles, 0.0),
        wall_segments(scenario.all_walls()),
        config=scenario.lidar,
        stamp=0.0,
    )
    np.testing.assert_allclose(np.asarray(scans[0].ranges, dtype=float), expected.ranges, atol=1e-5)


def test_an_acknowledgement_that_times_out_is_false_not_an_error():
    """cyclonedds-python's DataWriter.wait_for_acks raises AttributeError on a timeout (it names a constant that
    does not exist): a HIL run whose robot died mid-run ended with that traceback in its final zero."""
    from drake_mpccbf.hardware.dds import acknowledged

    class TimingOut:
        def wait_for_acks(self, timeout):
            return Exception.DDS_RETCODE_TIMEOUT  # what the library does on a timeout

    class Acknowledging:
        def wait_for_acks(self, timeout):
            return True

    assert acknowledged(TimingOut(), 0.1) is False
    assert acknowledged(Acknowledging(), 0.1) is True
    assert acknowledged(object(), 0.1) is None  # rclpy's writer cannot tell


def test_the_adapter_stamps_a_scan_with_its_header_not_its_arrival():
    """sensor_msgs/LaserScan's stamp is its first beam's time: a sweep that took 0.2 s and arrived 0.03 s after
    its last beam was taken 0.23 s before it arrived: stamped by its arrival it would be placed 0.23 s late. A header
    the clock cannot have made (in the future: an unsynchronised robot) falls back to the arrival, counted."""
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.adapter import TurtleBot3Adapter

    adapter = TurtleBot3Adapter(load_scenario("paper-static"), _RecordingParticipant())
    try:
        context = adapter.CreateDefaultContext()
        context.SetTime(5.0)
        sweep = LaserScan(
            angle_min=0.0, ranges=np.full(360, 2.0), angle_increment=2 * np.pi / 360, time_increment=0.2 / 360
        )
        adapter.scans.put(scan_message(sweep, time.time() - 0.23))
        scan = adapter.GetOutputPort("scan").Eval(context)
        assert scan.stamp == pytest.approx(5.0 - 0.23, abs=0.01) and scan.time_increment == pytest.approx(0.2 / 360)
        context.SetTime(5.05)
        assert adapter.GetOutputPort("scan").Eval(context).stamp == scan.stamp  # one stamp per message
        adapter.scans.put(scan_message(sweep, time.time() + 3.0))
        context.SetTime(5.1)
        assert adapter.GetOutputPort("scan").Eval(context).stamp == pytest.approx(5.1, abs=0.01)
        assert adapter.scans_stamped_by_arrival == 1
    finally:
        adapter.stop()


def test_the_emulated_burger_sends_each_sweep_after_it_ends_stamped_at_its_first_beam():
    """The turtlebot3 plant's LDS-02 turns: a scan carries its time_increment, is stamped (ROS time) at its first
    beam and sent plant.scan_latency_s after its last; the ideal plant's is taken and sent at once."""
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.emulator import TurtleBot3Emulator

    for model, robot in (("turtlebot3", ["robot_profile=burger", "plant.lidar_driver=ros"]), ("ideal", [])):
        wire = _Wire()
        scenario = load_scenario("paper-static", overrides=[*robot, "lidar.vary_beam_count=false"])
        emulator = TurtleBot3Emulator(scenario, wire)
        emulator.run(duration_s=0.75)
        scans = wire.sent["/scan"]
        assert [round(_stamp(m) - emulator.clock_zero_s, 3) for m in scans][:3] == [0.0, 0.2, 0.4]
        lag = np.median([at - _stamp(m) for m, at in zip(scans, wire.sent_at["/scan"], strict=True)])
        if model == "turtlebot3":
            assert scans[0].time_increment == pytest.approx(0.2 / 360) and 0.2 < lag < 0.29, lag
        else:
            assert scans[0].time_increment == 0.0 and lag < 0.05, lag


def test_the_adapter_moves_the_odometry_on_to_now_with_its_twist():
    """/odom comes every 50 ms: left as it came, the pose the Diagram reads would be up to 50 ms old, and the
    estimator's pose history would place it that much too late (a sweeping scan undistorted with the wrong poses).
    A header the clock cannot have made leaves the pose as it came."""
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.adapter import TurtleBot3Adapter

    adapter = TurtleBot3Adapter(load_scenario("paper-static"), _RecordingParticipant())
    try:
        context = adapter.CreateDefaultContext()
        adapter._on_odometry(odometry_message(np.array([1.0, 2.0, np.pi - 0.01]), [0.2, 1.0], time.time() - 0.04))
        pose = adapter.GetOutputPort("pose").Eval(context)
        assert pose[0] == pytest.approx(1.0 - 0.2 * 0.04, abs=1e-3) and pose[1] == pytest.approx(2.0, abs=1e-3)
        assert pose[2] == pytest.approx(-np.pi + 0.03, abs=2e-3)  # turned 0.04 rad on, wrapped
        adapter._on_odometry(odometry_message(np.array([1.0, 2.0, 0.0]), [0.2, 1.0], time.time() + 5.0))
        context.SetTime(0.1)
        np.testing.assert_allclose(adapter.GetOutputPort("pose").Eval(context), [1.0, 2.0, 0.0], atol=1e-6)
        assert adapter.odometry_taken_as_it_came == 1
    finally:
        adapter.stop()


def test_a_signal_during_a_send_sends_zero_without_deadlock():
    """hil's SIGTERM handler runs on the main thread between two bytecodes, maybe inside the adapter's send with
    its lock held: a send of its own there waited for ever (a hung run, the robot left on its last command)."""
    import threading

    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.hardware.adapter import TurtleBot3Adapter

    class SignalledMidWrite(_RecordingParticipant):
        def writer(self, topic, message_type, qos):
            inner = super().writer(topic, message_type, qos)
            participant = self

            class Writer:
                def write(self, message):
                    inner.write(message)
                    if len(participant.written) == 1:  # the signal comes while the first command is written
                        adapter.send_zero_from_signal("signal SIGTERM")

                def get_matched_subscriptions(self):
                    return []

            return Writer()

    participant = SignalledMidWrite()
    adapter = TurtleBot3Adapter(load_scenario("paper-static"), participant)
    sending = threading.Thread(target=adapter.send, args=(np.array([0.1, 0.5]),), daemon=True)
    try:
        adapter.odometry.put(np.zeros(3))  # fresh data: the watchdog sends nothing of its own
        adapter.scans.put(
            scan_message(LaserScan(stamp=0.0, angle_min=0.0, angle_increment=0.1, ranges=np.ones(4)), 0.0)
        )
        sending.start()
        sending.join(timeout=3.0)
        assert not sending.is_alive(), "the handler's send waited for the lock its own thread held"
        deadline = time.monotonic() + 3.0
        while len(participant.written) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        first, zero = participant.written[:2]
        assert (first.linear.x, first.angular.z) == pytest.approx((0.1, 0.5))
        assert (zero.linear.x, zero.angular.z) == (0.0, 0.0) and adapter.zero_reasons == {"signal SIGTERM": 1}
    finally:
        if not sending.is_alive():  # a deadlocked send holds the lock stop() takes
            adapter.stop()
