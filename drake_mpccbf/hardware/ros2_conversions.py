"""Conversions between the package's values and the TurtleBot3's ROS 2 messages."""

from __future__ import annotations

import math

import numpy as np

from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.port_values import LaserScan
from drake_mpccbf.robot.kinematics import COMMAND_RESOLUTION
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.plant_config import PlantConfig


def quantise_command(u: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """[v, omega] (2,) clipped to the limits and truncated toward zero to 0.01, as the robot does, and sent so
    that the robot's node, which casts 100 x to an integer, gets that step: k x 0.01 can land just under k (0.29 x
    100 is 28.999...: the robot would apply 0.28), so such a value is sent one floating-point step further from
    zero."""
    u = np.nan_to_num(np.asarray(u, dtype=float), nan=0.0)
    clipped = np.clip(u, [-limits.v_max, -limits.omega_max], [limits.v_max, limits.omega_max])
    steps = np.trunc(np.round(clipped / COMMAND_RESOLUTION, 9))
    sent = steps * COMMAND_RESOLUTION
    short = np.trunc(sent * 100.0) != steps  # as the node computes it: static_cast<int32_t>(x * 100)
    return np.where(short, np.nextafter(sent, np.where(steps < 0, -np.inf, np.inf)), sent)


def twist_message(
    u: np.ndarray, stamped: bool, t: float, *, frame_id: str = "base_link"
) -> msg.Twist | msg.TwistStamped:
    """A geometry_msgs/Twist (Humble) or TwistStamped (Jazzy) of [v, omega]."""
    twist = msg.Twist(linear=msg.Vector3(float(u[0]), 0.0, 0.0), angular=msg.Vector3(0.0, 0.0, float(u[1])))
    if stamped:
        return msg.TwistStamped(header=msg.Header(stamp=msg.stamp(t), frame_id=frame_id), twist=twist)
    return twist


def command_of(message: msg.Twist | msg.TwistStamped) -> np.ndarray:
    """[v, omega] (2,) of a Twist or TwistStamped."""
    twist = message.twist if isinstance(message, msg.TwistStamped) else message
    return np.array([twist.linear.x, twist.angular.z])


def yaw_of(q: msg.Quaternion) -> float:
    """Yaw [rad] of a quaternion (z-y-x convention; normalised first)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry_message(pose: np.ndarray, u: np.ndarray, t: float) -> msg.Odometry:
    """nav_msgs/Odometry: pose [x, y, theta] in odom, body velocity [v, omega], frames odom -> base_footprint."""
    half = 0.5 * float(pose[2])
    return msg.Odometry(
        header=msg.Header(stamp=msg.stamp(t), frame_id="odom"),
        child_frame_id="base_footprint",
        pose=msg.PoseWithCovariance(
            pose=msg.Pose(
                position=msg.Point(float(pose[0]), float(pose[1]), 0.0),
                orientation=msg.Quaternion(0.0, 0.0, math.sin(half), math.cos(half)),
            )
        ),
        twist=msg.TwistWithCovariance(
            twist=msg.Twist(linear=msg.Vector3(float(u[0]), 0.0, 0.0), angular=msg.Vector3(0.0, 0.0, float(u[1])))
        ),
    )


def pose_of(odometry: msg.Odometry) -> np.ndarray | None:
    """[x, y, theta] (3,) of an Odometry message; None when it is malformed (non-finite, or not a rotation)."""
    p, q = odometry.pose.pose.position, odometry.pose.pose.orientation
    values = np.array([p.x, p.y, q.x, q.y, q.z, q.w])
    if not np.all(np.isfinite(values)) or abs(np.linalg.norm(values[2:]) - 1.0) > 1e-3:
        return None
    return np.array([p.x, p.y, yaw_of(q)])


def driver_stamp(scan: LaserScan, plant: PlantConfig) -> float:
    """When the plant's LiDAR driver stamps ``scan`` [s, on the scan's clock]: ranges[0]'s time (``ros``), or
    ``lidar_stamp_delay_s`` after its last beam, when the LDS-02's driver publishes it (``ld08``)."""
    return scan.end + plant.lidar_stamp_delay_s if plant.scan_driver() == "ld08" else scan.stamp


def scan_message(scan: LaserScan, t: float, *, driver: str = "ros") -> msg.LaserScan:
    """sensor_msgs/LaserScan in frame base_scan, stamped ``t`` [s], as ``driver`` (``PlantConfig.scan_driver``)
    sends it: ``ros``, t is ranges[0]'s time; ``ld08``, the publication's, and time_increment positive whichever
    way the sensor turned (ROBOTIS' ld08_driver). NaN bins kept, as the LDS-02 sends them."""
    return msg.LaserScan(
        header=msg.Header(stamp=msg.stamp(t), frame_id="base_scan"),
        angle_min=float(scan.angle_min),
        angle_max=float(scan.angle_max),
        angle_increment=float(scan.angle_increment),
        time_increment=float(abs(scan.time_increment) if driver == "ld08" else scan.time_increment),
        scan_time=float(scan.scan_time),
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=[float(r) for r in scan.ranges],
        intensities=[],
    )


def scan_of(
    message: msg.LaserScan,
    stamp: float,
    *,
    range_min: float,
    range_max: float,
    driver: str = "ros",
    delay_s: float = 0.0,
) -> LaserScan:
    """The package's LaserScan of a /scan message.

    The message's own range_min/range_max are placeholders on the LDS-02; the real limits are passed in. A
    message whose beam count does not fit its angle_min, angle_max and angle_increment (within one beam) is refused
    (ValueError), as ``LaserScan`` refuses a malformed one.

    Args:
      message: the message.
      stamp: its header's stamp [s] on the Diagram's clock.
      range_min: the sensor's shortest valid range [m].
      range_max: its longest [m].
      driver: who sent it (``scan_message``): ``ros``, the convention; ``ld08``, the sensor turned clockwise,
        so ranges[0] was taken last, ``delay_s`` before the header, and beam i time_increment before beam i - 1.
      delay_s: with ``ld08``, the last beam -> the header's stamp [s].

    Returns:
      The scan.
    """
    count, span = len(message.ranges), float(message.angle_max) - float(message.angle_min)
    if count >= 2 and float(message.angle_increment) > 0 and math.isfinite(span):
        listed = round(span / float(message.angle_increment)) + 1
        if abs(listed - count) > 1:  # a message cut short (or padded): the missing sector would read as free
            raise ValueError(
                f"LaserScan.ranges must hold one range per beam from angle_min to angle_max: {count} ranges, but "
                f"{listed} beams of {float(message.angle_increment):.4g} rad span [{float(message.angle_min):.4g}, "
                f"{float(message.angle_max):.4g}] rad"
            )
    increment = float(message.time_increment)
    if driver == "ld08":
        stamp, increment = stamp - delay_s, -abs(increment)
    return LaserScan(
        stamp=stamp,
        angle_min=float(message.angle_min),
        angle_increment=float(message.angle_increment),
        ranges=np.asarray(message.ranges, dtype=float),
        range_min=range_min,
        range_max=range_max,
        scan_time=float(message.scan_time),
        time_increment=increment,
    )
