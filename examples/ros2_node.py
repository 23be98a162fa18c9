"""A ROS 2 node (rclpy) that runs the controller stack on a TurtleBot3: /odom and /scan in, /cmd_vel out.

    source /opt/ros/humble/setup.bash     # a ROS 2 install provides rclpy
    python examples/ros2_node.py --scenario paper-static-walled     # --robot burger, the default

The node samples at controller.dt (10 Hz) on its own clock: the newest odometry pose, the newest sweep if
one arrived since the last sample (stamped on arrival, as ``hil`` does), one ``Navigator.step``, one Twist.
It drives the Burger profile unless told otherwise: the controller plans within the wheel limits and predicts the
robot's lag, and /scan is read as the LDS-02's driver (``ld08``) sends it.
Malformed odometry is dropped; a malformed /scan is refused (``LaserScan.refusal``): the robot stands still,
blind, with the reason in ``diagnostics.fallback_reason``, and the node keeps running.
``drake-mpccbf hil`` does the same without ROS 2 installed (Cyclone DDS), with a watchdog and a bag.

rclpy cannot be installed where this package is tested, so ``NavigatorNode`` takes the node as an argument:
tests/test_examples.py drives it with a stand-in node and rosidl-shaped message classes, up to rclpy itself.
"""

from __future__ import annotations

import argparse

from drake_mpccbf import NO_SCAN, LaserScan, Navigator, load_scenario
from drake_mpccbf.hardware import ros2_messages as wire
from drake_mpccbf.hardware.rclpy_transport import from_ros, ros_class, to_ros
from drake_mpccbf.hardware.ros2_conversions import pose_of, quantise_command, scan_of, twist_message


class NavigatorNode:
    """The controller on ``node`` (an rclpy Node): subscriptions, a publisher and a timer at controller.dt."""

    def __init__(self, node, scenario, sensor_qos=10):
        self.scenario, self.navigator = scenario, Navigator(scenario)
        self.dt = scenario.controller.dt
        self.pose, self.sweep, self.samples, self.refused_scans = None, None, 0, 0
        node.create_subscription(ros_class(wire.Odometry), "/odom", self.on_odometry, 10)
        node.create_subscription(ros_class(wire.LaserScan), "/scan", self.on_scan, sensor_qos)  # best effort
        self.publisher = node.create_publisher(ros_class(wire.Twist), "/cmd_vel", 10)
        node.create_timer(self.dt, self.on_sample)

    def on_odometry(self, message) -> None:
        pose = pose_of(from_ros(message, wire.Odometry))
        if pose is not None:  # malformed odometry is dropped
            self.pose = pose

    def on_scan(self, message) -> None:
        self.sweep = from_ros(message, wire.LaserScan)

    def on_sample(self) -> None:
        if self.pose is None:
            return  # no odometry yet: nothing is sent, the robot stays still
        t = self.samples * self.dt
        scan, lidar, plant = NO_SCAN, self.scenario.lidar, self.scenario.plant
        if self.sweep is not None:
            try:
                scan = scan_of(
                    self.sweep,
                    t,
                    range_min=lidar.range_min,
                    range_max=lidar.range_max,
                    driver=plant.scan_driver(),
                    delay_s=plant.lidar_stamp_delay_s,
                )
            except ValueError as error:  # a malformed /scan: the robot goes blind and says why; the node lives on
                scan = LaserScan.refusal(t, str(error))
                self.refused_scans += 1
            self.sweep = None
        command, diagnostics = self.navigator.step(t, self.pose, scan=scan)
        self.samples += 1
        self.publisher.publish(to_ros(twist_message(quantise_command(command, self.scenario.robot), False, t)))


def arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-static-walled", help="a shipped scenario name or a YAML path")
    parser.add_argument("--robot", default="burger", help="the robot profile: burger (default) or ideal")
    return parser.parse_args(argv)


def main() -> None:
    args = arguments()
    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node("drake_mpccbf_navigator")
    navigator = NavigatorNode(node, load_scenario(args.scenario, robot=args.robot), sensor_qos=qos_profile_sensor_data)
    try:
        rclpy.spin(node)
    finally:
        navigator.publisher.publish(to_ros(wire.Twist()))  # a zero twist: the robot keeps its last command
        rclpy.shutdown()


if __name__ == "__main__":
    main()
