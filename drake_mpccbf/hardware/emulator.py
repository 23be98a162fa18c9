"""A TurtleBot3 Burger on the wire: what ``drake-mpccbf turtlebot3-emulator`` runs, as a separate process.

It subscribes to ``/cmd_vel`` (Twist, or TwistStamped in Jazzy mode) and drives the scenario's plant
(``drake_mpccbf.robot.plant``, the code ``simulate`` runs: ``ideal``, or ``turtlebot3`` with its firmware, motors and
latency) one ``PLANT_TICK_S`` (10 ms) of wall-clock time at a time. Like the robot, it keeps driving with the
last command it received: stopping is the sender's job.

It publishes ``/odom`` at 20 Hz, the plant's odometry (``plant.odometry_of``: the pose, unless its wheels slip
or its gyro drifts), and ``/scan`` at about 5 Hz, shaped like the LDS-02 (NaN bins, a varying beam count) and
cast from the true pose against the scenario's obstacles and walls, with the TurtleBot3's QoS. The turtlebot3
plant's LiDAR sweeps (``plant.lidar_sweep``): each beam is cast from where the robot is when it is taken, the
scan is sent ``plant.scan_latency_s`` after its last beam, stamped with its first beam's time and carrying its
``time_increment``; with ``plant.lidar_driver: ld08``, as the LDS-02's driver sends it (the sensor turning
clockwise, stamped when sent). Stamps are ROS time (this computer's clock, as a synchronised robot's).

It also answers the HIL's pings (``/drake_mpccbf/ping``), so the transport round trip can be measured. And it
starts the scenario's clock (the obstacles' motion, the faults) when a HIL run says its own starts
(``/drake_mpccbf/start``, again for each run), so the run is judged against the obstacles the emulated LiDAR
saw. A real robot does neither.
"""

from __future__ import annotations

import dataclasses as dc
import math
import signal
import time

import numpy as np

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.hardware.dds import RELIABLE, SENSOR_DATA, Latest, Ros2Participant
from drake_mpccbf.hardware.hil import PING_TOPIC, PONG_TOPIC, START_TOPIC
from drake_mpccbf.hardware.ros2_conversions import command_of, driver_stamp, odometry_message, scan_message
from drake_mpccbf.perception.lidar import TurningLidar
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.robot import plant
from drake_mpccbf.robot.clock import ODOM_PERIOD_S, PLANT_TICK_S
from drake_mpccbf.truth import true_obstacles


class TurtleBot3Emulator:
    """The emulated robot of ``scenario`` on ``participant``; ``run()`` until the duration or a signal."""

    def __init__(
        self,
        scenario: Scenario,
        participant: Ros2Participant,
        *,
        stamped: bool = False,
        scan_drop: float = 0.0,
        nan_odometry_after_s: float = float("inf"),
        beam_drop: float = 0.0,
    ):
        """Fault injection: ``scan_drop``, the probability that a sweep is not sent; ``beam_drop``, that a beam
        with a hit reads NaN (per-beam dropout, as ``lidar.dropout_probability``, which it overrides when
        larger); ``nan_odometry_after_s``, from then on /odom carries NaN. The scenario's ``lidar.fail_after_s``
        holds too: no sweep after it."""
        self.scenario, self.scan_drop, self.nan_odometry_after_s = scenario, scan_drop, nan_odometry_after_s
        lidar = scenario.lidar
        self._lidar = dc.replace(lidar, dropout_probability=max(lidar.dropout_probability, beam_drop))
        self.pose = scenario.start.as_array()  # where the robot is; /odom says self.odometry
        self.odometry = self.pose.copy()
        self.velocity = np.zeros(2)
        self._state = plant.initial_state(scenario.plant, self.pose)  # the turtlebot3 plant's
        self.command = Latest()
        participant.reader("/cmd_vel", msg.TwistStamped if stamped else msg.Twist, RELIABLE, on_sample=self.command.put)
        self._odom = participant.writer("/odom", msg.Odometry, RELIABLE)
        self._scan = participant.writer("/scan", msg.LaserScan, SENSOR_DATA)
        pong = participant.writer(PONG_TOPIC, msg.String, RELIABLE)
        participant.reader(PING_TOPIC, msg.String, RELIABLE, on_sample=pong.write)  # answer the HIL's pings at once
        self.run_start = Latest()  # when a HIL run's clock started: the scenario's t = 0 from then on
        participant.reader(START_TOPIC, msg.String, RELIABLE, on_sample=self.run_start.put)
        self.run_start_s: float | None = None  # [s] on the emulator's clock, of the latest run that said it starts
        self._starts_seen = 0
        self._walls = wall_segments(scenario.all_walls())
        self.clock_zero_s = time.time()  # [s] ROS time at the emulator's t = 0 (reset by run())
        self._rng = np.random.default_rng(scenario.lidar.seed)
        self._stop = False

    def stop(self, *_: object) -> None:  # also a signal handler: (signal number, frame)
        self._stop = True

    def run(self, *, duration_s: float = float("inf")) -> None:
        """Step in wall-clock time; SIGTERM/SIGINT end the loop (main thread only)."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self.stop)
        start = time.monotonic()
        self.clock_zero_s = time.time()  # the stamps are ROS time, as a robot's: this clock, from here
        plant_config = self.scenario.plant
        lidar = TurningLidar(
            self._lidar, *plant_config.scan_timing(self._lidar.period), clockwise=plant_config.lidar_turns_clockwise()
        )
        next_odom = next_scan = 0.0
        step = 0
        while not self._stop:
            t = step * PLANT_TICK_S
            if t > duration_s:
                break
            if self.run_start.count > self._starts_seen:
                # To the tick: the obstacles start over with the run, and /odom and /scan at its clock's multiples.
                self._starts_seen, self.run_start_s = self.run_start.count, t
                next_odom = next_scan = t
                # The LiDAR starts its sweep over too.
                lidar = TurningLidar(lidar.config, lidar.sweep_s, lidar.latency_s, clockwise=lidar.clockwise)
            # The scenario's clock: the run's, or the emulator's before any run; faults count from a run's start.
            scenario_t = t if self.run_start_s is None else t - self.run_start_s
            run_t = -math.inf if self.run_start_s is None else scenario_t
            if t >= next_odom - 1e-9:  # the pose at t, before this tick's command moves it
                next_odom += ODOM_PERIOD_S
                pose = self.odometry if run_t < self.nan_odometry_after_s else np.full(3, np.nan)
                self._odom.write(odometry_message(pose, self.velocity, self.clock_zero_s + t))
            starts = t >= next_scan - 1e-9
            if starts:
                next_scan += self._lidar.period
            obstacles = true_obstacles(self.scenario.obstacles, scenario_t)
            alive = run_t <= self._lidar.fail_after_s + 1e-9
            for scan in lidar.tick(scenario_t, self.pose, obstacles, self._walls, starts=starts, alive=alive):
                if self._rng.random() >= self.scan_drop:
                    header = self.clock_zero_s + driver_stamp(scan, plant_config) + (t - scenario_t)  # its clock
                    self._scan.write(scan_message(scan, header, driver=plant_config.scan_driver()))
            sample, _ = self.command.get()
            self._tick(np.zeros(2) if sample is None else command_of(sample))
            step += 1
            time.sleep(max(0.0, start + step * PLANT_TICK_S - time.monotonic()))

    def _tick(self, command: np.ndarray) -> None:
        """One PLANT_TICK_S of the scenario's plant under the last command received."""
        if self.scenario.plant.model == "ideal":
            self.velocity = plant.ideal_velocity(command, self.scenario.robot)
            self.pose = self.odometry = plant.ideal_step(self.pose, command, self.scenario.robot, PLANT_TICK_S)
        else:
            self._state = plant.turtlebot3_tick(self._state, command, self.scenario.plant)
            self.pose, self.velocity = plant.pose_of(self._state), plant.body_velocity_of(self._state)
            self.odometry = plant.odometry_of(self._state)

    def report(self) -> dict:
        """What the robot saw: commands received, the last one, its final pose (the truth) and odometry, when the
        latest run's clock started on its own (None if no run said so), and its own t = 0 on the stamps' clock
        (ROS time): a run's t = 0 is stamped ``clock_zero_s + run_start_s``."""
        last, _ = self.command.get()
        return {
            "commands_received": self.command.count,
            "last_command": None if last is None else [float(v) for v in command_of(last)],
            "final_pose": [float(v) for v in self.pose],
            "final_odometry": [float(v) for v in self.odometry],
            "run_start_s": self.run_start_s,
            "clock_zero_s": self.clock_zero_s,
        }
