"""The hardware adapter: a LeafSystem with the simulated robot's and LiDAR's ports, speaking to a TurtleBot3.

Ports (as ``DifferentialDriveRobot`` and ``Lidar2d``):
  command (input): [v, omega] (2,) [m/s, rad/s], sent on ``/cmd_vel`` at every controller sample.
  diagnostics (input, optional): ``ControllerDiagnostics``; before the controller's first sample ("idle") zero
    is sent. Otherwise the command is sent as the controller chose it, fallbacks included: the checked fallback
    is the safe command, the same one ``simulate`` applies (next to an approaching obstacle stopping is not).
  pose (output): [x, y, theta] (3,) from ``/odom``, yaw from the quaternion, moved on with the message's twist
    from its header's time to now when that is at most ``MAX_POSE_LEAD_S``: /odom comes every 50 ms, and a pose
    that old would be placed, by the estimator's history, where the robot was up to 50 ms earlier. An older
    pose, or one whose header is in the future, is taken as it came (counted: ``odometry_taken_as_it_came``).
  scan (output): ``LaserScan`` from ``/scan``, stamped on the Diagram's clock with its header's time, the first
    beam's (sensor_msgs/LaserScan's convention), and its ``time_increment``: the estimator places each beam with
    the pose when it was taken. With ``plant.lidar_driver: ld08`` (the LDS-02's driver, which stamps when it
    publishes and lists the beams against the clockwise turn) ranges[0] is taken ``plant.lidar_stamp_delay_s``
    before the header, and each next beam a ``time_increment`` earlier (``ros2_conversions.scan_of``). The header is on
    the robot's clock, which must be synchronised with this computer's (chrony or NTP, as any ROS 2 system with
    more than one computer needs). A header that says the
    scan came more than ``stale_after_s`` before it arrived, or after it (beyond ``CLOCK_TOLERANCE_S``), is not
    believed: that scan is stamped by its arrival, and counted (``scans_stamped_by_arrival``).

Safety: commands are clipped and truncated to 0.01 as the robot does. A watchdog thread, independent of the
Diagram, sends zero whenever odometry or scans are older than ``stale_after_s`` (0.5 s) or the Diagram has
sent nothing for that long (a stalled loop); ``stop()`` sends zero (call it on Ctrl-C, SIGTERM and exit).
Malformed or NaN odometry is dropped (and counted): the pose goes stale, so the watchdog stops the robot.
A /scan message that ``LaserScan`` refuses (NaN or missing angles, an increment in degrees, negative ranges, a
beam count that does not fit its angles, ...) becomes ``LaserScan.refusal``, counted by the field at fault in
``refused_scans``: the estimator goes blind with the reason (the controller's ``fallback_reason`` names it), and
the robot stands still until a healthy scan.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, EventStatus, LeafSystem

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.controller_values import ControllerDiagnostics, Mode
from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.hardware.bag import BagRecorder
from drake_mpccbf.hardware.dds import RELIABLE, SENSOR_DATA, Latest, Ros2Participant, acknowledged
from drake_mpccbf.hardware.ros2_conversions import pose_of, quantise_command, scan_of, twist_message
from drake_mpccbf.port_values import LaserScan
from drake_mpccbf.robot.kinematics import unicycle_step, wrap_angle

STALE_AFTER_S = 0.5
MAX_POSE_LEAD_S = 0.1  # [s] the odometry is moved on by its twist only when at most this old
CLOCK_TOLERANCE_S = 0.02  # [s] a header this far in the future is still believed (synchronised clocks differ)


class TurtleBot3Adapter(LeafSystem):
    """The robot and LiDAR of the Diagram, on a real or emulated TurtleBot3 (see module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        participant: Ros2Participant,
        *,
        stamped: bool = False,
        stale_after_s: float = STALE_AFTER_S,
        recorder: BagRecorder | None = None,
    ):
        super().__init__()
        self._scenario, self._stamped, self._stale_after = scenario, stamped, stale_after_s
        self._recorder = recorder
        self.odometry, self.scans = Latest(), Latest()  # odometry holds the decoded pose (3,)
        self._motion: tuple[np.ndarray, np.ndarray, float] | None = None  # the latest pose, its twist and stamp
        self.rejected_odometry = 0
        self.refused_scans: dict[str, int] = {}  # /scan messages refused at the door, counted by the field at fault
        self.scans_stamped_by_arrival = 0
        self.odometry_taken_as_it_came = 0  # poses not moved on: too old, or their header unbelievable
        self._judged_motion = None
        self._stamped_scan: tuple[object, LaserScan] | None = None  # the latest message and its LaserScan
        self._writer = participant.writer("/cmd_vel", msg.TwistStamped if stamped else msg.Twist, RELIABLE)
        participant.reader("/odom", msg.Odometry, RELIABLE, on_sample=self._on_odometry)
        participant.reader("/scan", msg.LaserScan, SENSOR_DATA, on_sample=self._on_scan)
        self._send_lock = threading.Lock()
        self._last_send = time.monotonic()
        self.zero_reasons: dict[str, int] = {}  # why zero was sent, counted by cause
        self._stop = threading.Event()
        self._signal_senders: list[threading.Thread] = []
        self._epoch = time.monotonic()

        self._command_port = self.DeclareVectorInputPort("command", 2)
        self._diagnostics_port = self.DeclareAbstractInputPort(
            "diagnostics", AbstractValue.Make(ControllerDiagnostics())
        )
        self.DeclareVectorOutputPort("pose", 3, self._calc_pose)
        self.DeclareAbstractOutputPort(
            "scan", lambda: AbstractValue.Make(LaserScan(stamp=float("nan"))), self._calc_scan
        )
        self.DeclarePeriodicPublishEvent(scenario.controller.dt, 0.0, self._send)
        self._watchdog = threading.Thread(target=self._watch, name="turtlebot3-watchdog", daemon=True)
        self._watchdog.start()

    def command_subscribers(self) -> list[int]:
        """Handles of the /cmd_vel readers matched so far (discovery)."""
        return list(self._writer.get_matched_subscriptions())

    # Receiving (Cyclone's threads).
    def _on_odometry(self, message: msg.Odometry) -> None:
        if self._recorder:
            self._recorder.write("/odom", message)
        pose = pose_of(message)
        if pose is None:
            self.rejected_odometry += 1
            return
        twist = np.nan_to_num(np.array([message.twist.twist.linear.x, message.twist.twist.angular.z]))
        self._motion = (pose, twist, msg.seconds(message.header.stamp))
        self.odometry.put(pose)

    def _on_scan(self, message: msg.LaserScan) -> None:
        if self._recorder:
            self._recorder.write("/scan", message)
        self.scans.put(message)

    # Outputs.
    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        pose, _ = self.odometry.get()
        if pose is None:
            output.SetFromVector(self._scenario.start.as_array())
            return
        motion = self._motion
        if motion is not None and motion[0] is pose:
            lead = time.time() - motion[2]
            if -CLOCK_TOLERANCE_S <= lead <= MAX_POSE_LEAD_S:
                pose = unicycle_step(pose, motion[1], max(lead, 0.0))
                pose[2] = wrap_angle(pose[2])
            elif motion is not self._judged_motion:
                self.odometry_taken_as_it_came += 1  # older than MAX_POSE_LEAD_S, or a header from another clock
            self._judged_motion = motion
        output.SetFromVector(pose)

    def _calc_scan(self, context: Context, output: AbstractValue) -> None:
        message, age = self.scans.get()
        if message is None:
            output.set_value(LaserScan(stamp=float("nan")))
            return
        if self._stamped_scan is None or self._stamped_scan[0] is not message:
            # Stamped once, when the Diagram first sees it: on its clock, its header's age back from now. The
            # header is believed when it came before the message did, by less than stale_after_s.
            header_age = time.time() - msg.seconds(message.header.stamp)
            if not -CLOCK_TOLERANCE_S <= header_age - age <= self._stale_after:
                header_age = age  # an unsynchronised clock (or no stamp): the arrival is the best there is
                self.scans_stamped_by_arrival += 1
            lidar = self._scenario.lidar
            stamp = max(context.get_time() - header_age, 0.0)
            plant_config = self._scenario.plant
            driver, delay = plant_config.scan_driver(), plant_config.lidar_stamp_delay_s
            try:
                scan = scan_of(
                    message, stamp, range_min=lidar.range_min, range_max=lidar.range_max, driver=driver, delay_s=delay
                )
            except ValueError as error:  # the door: a malformed message never reaches the estimator as a scan
                scan = LaserScan.refusal(stamp, str(error))
                field = str(error).split(" ", 1)[0]  # "LaserScan.ranges": one count per field, not per message
                self.refused_scans[field] = self.refused_scans.get(field, 0) + 1
            self._stamped_scan = (message, scan)
        output.set_value(self._stamped_scan[1])

    # Sending.
    def stale(self) -> str:
        """Why the data is stale ("" when it is fresh)."""
        for name, latest in (("odometry", self.odometry), ("scan", self.scans)):
            sample, age = latest.get()
            if sample is None:
                return f"no {name} yet"
            if age > self._stale_after:
                return f"{name} is {age:.2f} s old"
        return ""

    def send(self, u: np.ndarray, *, reason: str = "") -> np.ndarray:
        """Publish [v, omega] (clipped, truncated); zero when ``reason`` says why."""
        command = np.zeros(2) if reason else quantise_command(u, self._scenario.robot)
        t = time.monotonic()
        message = twist_message(command, self._stamped, t - self._epoch)
        with self._send_lock:
            self._writer.write(message)
            self._last_send = t
            if reason:
                key = reason.split(" is ")[0]  # "odometry is 0.62 s old" -> "odometry"
                self.zero_reasons[key] = self.zero_reasons.get(key, 0) + 1
        if self._recorder:
            self._recorder.write("/cmd_vel", message)
        return command

    def send_zero_from_signal(self, reason: str) -> None:
        """Send zero from a signal handler. On a thread of its own: the handler runs on the main thread, maybe
        inside ``send`` with its locks held, where a send of its own would wait for ever."""
        sender = threading.Thread(target=self.send, args=(np.zeros(2),), kwargs={"reason": reason}, daemon=True)
        self._signal_senders.append(sender)
        sender.start()

    def _send(self, context: Context) -> EventStatus:
        if self._stop.is_set():
            return EventStatus.Succeeded()
        reason = self.stale()
        if not reason and self._diagnostics_port.HasValue(context):
            if self._diagnostics_port.Eval(context).mode == Mode.IDLE:
                reason = "controller idle"
        self.send(self._command_port.Eval(context), reason=reason)
        return EventStatus.Succeeded()

    def _watch(self) -> None:
        while not self._stop.wait(0.05):
            with self._send_lock:
                quiet = time.monotonic() - self._last_send
            reason = self.stale()
            if reason and quiet > 0.1:
                self.send(np.zeros(2), reason=reason)
            elif quiet > self._stale_after:
                self.send(np.zeros(2), reason=f"control loop is {quiet:.2f} s silent")

    def stop(self) -> None:
        """Stop the watchdog and send zero (idempotent)."""
        if not self._stop.is_set():
            self._stop.set()
            self._watchdog.join(timeout=1.0)
            for sender in self._signal_senders:
                sender.join(timeout=1.0)
            self.send(np.zeros(2), reason="stopped")
            acknowledged(self._writer, STALE_AFTER_S)  # the last zero is delivered before the writer goes
