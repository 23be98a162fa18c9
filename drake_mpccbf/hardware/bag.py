"""ROS 2 bags (MCAP, ``ros2`` profile, CDR) written without ROS: ``ros2 bag`` and Foxglove open them."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

from drake_mpccbf.hardware.ros2_messages import msg_definition
from drake_mpccbf.run_values import RunResult

TOPICS = {
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/odom": "nav_msgs/msg/Odometry",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/drake_mpccbf/diagnostics": "std_msgs/msg/String",  # one JSON object per controller sample
}
MCAP_MAGIC = b"\x89MCAP0\r\n"  # an MCAP file starts and ends with it
_FOOTER_SIZE = 29  # the footer record before the closing magic: opcode, length, three fields [bytes]


class BagError(ValueError):
    """A file that is no complete, readable ROS 2 MCAP bag; the message names the file and says what is wrong."""


class BagRecorder:
    """Writes messages of ``TOPICS`` to ``path`` as they come (thread-safe); ``close()`` finishes the file.

    ``stamped``: /cmd_vel carries geometry_msgs/msg/TwistStamped (Jazzy).
    """

    def __init__(self, path: Path | str, *, stamped: bool = False):
        self.path = Path(path)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file)
        self._lock = threading.Lock()
        topics = dict(TOPICS, **({"/cmd_vel": "geometry_msgs/msg/TwistStamped"} if stamped else {}))
        self._schemas = {topic: self._writer.register_msgdef(t, msg_definition(t)) for topic, t in topics.items()}
        self.counts = dict.fromkeys(topics, 0)
        self._closed = False

    def write(self, topic: str, message: object, *, log_time_s: float | None = None) -> None:
        """Record ``message``, logged now (or at ``log_time_s`` [s], e.g. simulated time)."""
        log_time = time.time_ns() if log_time_s is None else int(round(log_time_s * 1e9))
        with self._lock:
            if self._closed:
                return
            self._writer.write_message(topic, self._schemas[topic], message, log_time=log_time)
            self.counts[topic] += 1

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.finish()
                self._file.close()


def write_run_bag(result: RunResult, path: Path | str) -> Path:
    """The bag of a simulated run (``RunResult``), on the simulation's clock: /cmd_vel, /odom at every
    controller sample (the odometry, and the turtlebot3 plant's wheel speeds as its twist), /scan per sweep (with
    the LiDAR); what a HIL run would have recorded."""
    from drake_mpccbf.hardware import ros2_messages as msg
    from drake_mpccbf.hardware.ros2_conversions import driver_stamp, odometry_message, scan_message, twist_message
    from drake_mpccbf.runs.folder import to_strict_json

    s = result.signals
    reported = s.get("odometry", s["pose"])  # /odom says what the robot believes, not the truth
    twist = s.get("velocity", s["command"])  # the wheels' speeds (turtlebot3), or the ideal robot's command
    recorder = BagRecorder(path)
    try:
        for k, t in enumerate(s["t"]):
            recorder.write("/odom", odometry_message(reported[k], twist[k], t), log_time_s=t)
            recorder.write("/cmd_vel", twist_message(s["command"][k], False, t), log_time_s=t)
            record = {
                "time": float(t),
                "mode": str(s["mode"][k]),
                "fallback": bool(s["fallback"][k]),
                "dcbf_margin": float(s["dcbf_margin"][k]),
                "reason": str(s["reason"][k]),
            }
            recorder.write("/drake_mpccbf/diagnostics", msg.String(to_strict_json(record)), log_time_s=t)
        arrivals = s.get("scan_arrival_s", s.get("scan_stamp", []))
        plant = result.scenario.plant
        for scan, arrival in zip(result.scans(), arrivals, strict=True):  # logged when it reached the estimator
            recorder.write(
                "/scan",
                scan_message(scan, driver_stamp(scan, plant), driver=plant.scan_driver()),
                log_time_s=float(arrival),
            )
    finally:
        recorder.close()
    return Path(path)


def check_bag(path: Path | str) -> None:
    """Raise BagError unless ``path`` is a whole MCAP file: a file, not empty, with MCAP's magic bytes at its start
    and, after the footer, at its end (a recording that stopped before writing its footer is truncated)."""
    where = repr(os.fspath(path))
    if os.path.isdir(path):
        raise BagError(f"{where} is a folder, not an MCAP file (a ros2 bag folder holds one: give its .mcap)")
    if not os.path.exists(path):
        raise BagError(f"{where} not found")
    size = os.path.getsize(path)
    if size == 0:
        raise BagError(f"{where} is empty")
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        f.seek(max(0, size - len(MCAP_MAGIC)))
        tail = f.read()
    if head != MCAP_MAGIC:
        raise BagError(f"{where} is not an MCAP file (it does not start with MCAP's magic bytes)")
    if size < 2 * len(MCAP_MAGIC) + _FOOTER_SIZE or tail != MCAP_MAGIC:
        raise BagError(f"{where} is truncated: it ends before MCAP's footer (a recording that was not stopped cleanly)")


def read_bag(path: Path | str) -> dict[str, list[tuple[float, object]]]:
    """Every message of a ROS 2 MCAP bag, decoded: {topic: [(log time [s], message), ...]}.

    Raises BagError for a file that is not a whole MCAP file (``check_bag``) or whose records or messages cannot
    be read (a damaged chunk fails its CRC, a message that is not ROS 2 CDR its decoding)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    check_bag(path)
    topics: dict[str, list] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages():
                topics.setdefault(channel.topic, []).append((message.log_time * 1e-9, decoded))
    except Exception as error:  # a damaged file fails in the reader, the decompressor or the CDR decoder alike
        raise BagError(f"{os.fspath(path)!r} cannot be read as a ROS 2 bag: {type(error).__name__}: {error}") from error
    return topics


def odometry_track(path: Path | str, *, clock_start_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The bag's valid /odom poses by their header stamps: times [s] (n,) on a clock started at ``clock_start_s``
    of the stamps' (the emulator's ``clock_zero_s + run_start_s``), and poses [x, y, theta] (n, 3), in stamp order."""
    from drake_mpccbf.hardware.ros2_conversions import pose_of

    times, poses = [], []
    for _, message in read_bag(path).get("/odom", []):
        pose = pose_of(message)
        if pose is not None:
            times.append(message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec - clock_start_s)
            poses.append(pose)
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], np.asarray(poses).reshape(-1, 3)[order]
