"""The same participant interface as ``dds.Ros2Participant``, on rclpy, for users who have ROS 2 installed.

``hil --transport rclpy`` picks it. rclpy is not installable on the machines this package is tested on, so
this module is tested only up to rclpy itself: the conversion between the package's wire dataclasses
(``ros2_messages``) and ROS 2 message classes, against stand-in classes shaped like rosidl's.
"""

from __future__ import annotations

import dataclasses as dc
import importlib
import threading
import typing
from collections.abc import Callable

from drake_mpccbf.hardware.dds import RELIABLE, domain_id

if typing.TYPE_CHECKING:
    from cyclonedds.qos import Qos


def ros_class(message_type: type) -> type:
    """The rclpy message class of a wire dataclass: ``geometry_msgs::msg::dds_::Twist_`` -> geometry_msgs.msg.Twist."""
    package, _, _, name = message_type.__idl_typename__.split("::")
    return getattr(importlib.import_module(f"{package}.msg"), name.rstrip("_"))


def to_ros(value: object, *, ros_type: type | None = None) -> object:
    """A wire dataclass as an rclpy message (recursively); other values unchanged (sequences as lists)."""
    if not dc.is_dataclass(value):
        return list(value) if isinstance(value, tuple | list) else value
    message = (ros_type or ros_class(type(value)))()
    for f in dc.fields(value):
        nested = _dataclass_of(f)
        setattr(message, f.name, to_ros(getattr(value, f.name), ros_type=ros_class(nested) if nested else None))
    return message


def from_ros(message: object, message_type: type) -> object:
    """An rclpy message as the wire dataclass ``message_type`` (recursively)."""
    values = {}
    for f in dc.fields(message_type):
        value, nested = getattr(message, f.name), _dataclass_of(f)
        if nested:
            values[f.name] = from_ros(value, nested)
        elif isinstance(value, str) or not hasattr(value, "__len__"):
            values[f.name] = value
        else:
            values[f.name] = [float(v) for v in value]  # rosidl arrays: numpy or array.array
    return message_type(**values)


def _dataclass_of(f: dc.Field) -> type | None:
    """The wire dataclass of a nested field (from its default), or None for a plain value."""
    default = f.default_factory() if f.default_factory is not dc.MISSING else f.default
    return type(default) if dc.is_dataclass(default) else None


class RclpyParticipant:
    """Writers and readers on an rclpy node, spun in a background thread (``Ros2Participant``'s interface)."""

    def __init__(self, *, node_name: str = "drake_mpccbf"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        if not rclpy.ok():
            rclpy.init()
        self._node = rclpy.create_node(node_name)
        self.domain_id = domain_id()  # rclpy reads ROS_DOMAIN_ID itself
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self._node)
        threading.Thread(target=self._executor.spin, name="rclpy-spin", daemon=True).start()

    def close(self) -> None:
        """Stop spinning and destroy the node (idempotent)."""
        if self._node is not None:
            self._executor.shutdown()
            self._node.destroy_node()
            self._node = None

    def writer(self, ros_topic: str, message_type: type, qos: Qos) -> _Writer:
        publisher = self._node.create_publisher(ros_class(message_type), ros_topic, _ros_qos(qos))
        return _Writer(publisher)

    def reader(
        self, ros_topic: str, message_type: type, qos: Qos, *, on_sample: Callable[[object], None] | None = None
    ) -> object:
        def callback(message):
            if on_sample is not None:
                on_sample(from_ros(message, message_type))

        return self._node.create_subscription(ros_class(message_type), ros_topic, callback, _ros_qos(qos))


class _Writer:
    def __init__(self, publisher):
        self._publisher = publisher

    def write(self, message) -> None:
        self._publisher.publish(to_ros(message))

    def get_matched_subscriptions(self) -> list[int]:
        return list(range(self._publisher.get_subscription_count()))


def _ros_qos(qos):
    from rclpy.qos import QoSProfile, qos_profile_sensor_data

    return QoSProfile(depth=10) if qos is RELIABLE else qos_profile_sensor_data
