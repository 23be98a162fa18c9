"""DDS transport in ROS 2 conventions (Cyclone DDS from PyPI): topics, QoS as on the TurtleBot3, domain set-up.

QoS, from the TurtleBot3's nodes: ``/cmd_vel`` and ``/odom`` reliable, keep-last 10; ``/scan`` sensor data
(best effort, keep-last 5), so a reliable reader of ``/scan`` would never match. The DDS domain is
``ROS_DOMAIN_ID`` (default 0). Without an explicit network set-up Cyclone reads ``CYCLONEDDS_URI`` as usual;
``network_config`` writes one for a robot on a LAN (interface, unicast peers) or for loopback only.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from importlib import resources

from cyclonedds.core import Listener
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from drake_mpccbf.hardware.ros2_messages import topic_name

RELIABLE = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10), Policy.Durability.Volatile
)
SENSOR_DATA = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)


def domain_id() -> int:
    """``ROS_DOMAIN_ID`` (0 if unset); ROS 2 allows 0-232."""
    text = os.environ.get("ROS_DOMAIN_ID", "0").strip() or "0"
    if not text.isdigit() or not 0 <= int(text) <= 232:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer in 0..232, got '{text}'")
    return int(text)


def loopback_config() -> str:
    """The shipped Cyclone configuration: loopback only, no multicast, unicast peer 127.0.0.1 (for tests)."""
    return resources.files("drake_mpccbf.hardware").joinpath("cyclonedds-loopback.xml").read_text()


def network_config(interface: str, peers: list[str]) -> str:
    """A Cyclone configuration on one network interface, discovering the given unicast peers (no multicast
    when peers are given)."""
    peer_lines = "".join(f'<Peer address="{p}"/>' for p in peers)
    multicast = "false" if peers else "true"
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain id="any"><General><Interfaces>'
        f'<NetworkInterface name="{interface}"/></Interfaces><AllowMulticast>{multicast}</AllowMulticast>'
        f"</General><Discovery><ParticipantIndex>auto</ParticipantIndex><Peers>{peer_lines}</Peers>"
        "</Discovery></Domain></CycloneDDS>"
    )


class Latest:
    """The newest sample of a topic and when it arrived (wall clock, time.monotonic()), thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self._sample, self._arrival, self.count = None, float("-inf"), 0

    def put(self, sample: object) -> None:
        with self._lock:
            self._sample, self._arrival = sample, time.monotonic()
            self.count += 1

    def get(self) -> tuple[object | None, float]:
        """(sample or None, its age [s])."""
        with self._lock:
            return self._sample, time.monotonic() - self._arrival


def acknowledged(writer: DataWriter, timeout_s: float) -> bool | None:
    """Whether every matched reliable reader acknowledged what ``writer`` wrote, waiting up to ``timeout_s``; None
    where the transport cannot tell (rclpy's). A reader that went away mid-wait is a timeout, not an error."""
    if not hasattr(writer, "wait_for_acks"):
        return None
    try:
        return bool(writer.wait_for_acks(duration(seconds=timeout_s)))
    except AttributeError:  # cyclonedds-python's DataWriter.wait_for_acks names a missing constant on a timeout
        return False


class Ros2Participant:
    """One DDS participant speaking ROS 2 topics, on ``ROS_DOMAIN_ID`` unless ``domain`` is given.

    ``config``: a Cyclone XML configuration (``loopback_config()``, ``network_config(...)``); None: Cyclone's
    own (``CYCLONEDDS_URI``).
    """

    def __init__(self, *, config: str | None = None, domain: int | None = None):
        self.domain_id = domain_id() if domain is None else domain
        self._domain = Domain(self.domain_id, config) if config else None  # must outlive the participant
        self.participant = DomainParticipant(self.domain_id)
        self._entities: list = []  # Cyclone deletes an entity when its Python object is collected: keep them

    def _keep(self, entity):
        self._entities.append(entity)
        return entity

    def close(self) -> None:
        """Delete the readers, writers and participant now (idempotent). Left to the interpreter's exit, a reader's
        listener thread can block on the GIL while the deletion waits for it: the process then never ends."""
        for entity in reversed(self._entities):
            entity.__del__()
        self._entities.clear()
        self.participant.__del__()

    def writer(self, ros_topic: str, message_type: type, qos: Qos) -> DataWriter:
        topic = self._keep(Topic(self.participant, topic_name(ros_topic), message_type))
        return self._keep(DataWriter(self.participant, topic, qos=qos))

    def reader(
        self, ros_topic: str, message_type: type, qos: Qos, *, on_sample: Callable[[object], None] | None = None
    ) -> DataReader:
        """A reader; ``on_sample(sample)`` is called from Cyclone's thread for every valid sample."""
        topic = self._keep(Topic(self.participant, topic_name(ros_topic), message_type))
        listener = None
        if on_sample is not None:

            def on_data_available(reader):
                for sample in reader.take(N=16):
                    if isinstance(sample, message_type):  # not the InvalidSample of a writer that left
                        on_sample(sample)

            listener = Listener(on_data_available=on_data_available)
        return self._keep(DataReader(self.participant, topic, qos=qos, listener=listener))
