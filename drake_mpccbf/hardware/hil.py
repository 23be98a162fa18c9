"""Hardware in the loop: the controller Diagram against a TurtleBot3 (real or emulated) over ROS 2 DDS.

``run_hil`` waits for the robot (discovery of /cmd_vel's subscriber, then the first /odom and /scan), saying
what it waits for and timing out with a message; runs the Diagram (adapter in place of the simulated robot
and LiDAR) paced to wall-clock time; stops at the goal, at the time limit, when the robot is lost (data
stale for ``lost_after_s``) or on SIGTERM/SIGINT; and always sends zero velocity last. With ``perception: oracle``
the planner and the controller are given the scenario's obstacles on the Diagram's clock (known to the emulator, or
a mapped static set-up; a real robot's moving obstacles are not where a scenario says). It is recorded by the
same ``runs.recorder.LoopRecorder`` as a simulated run. Its run folder holds ``run.mcap`` (/cmd_vel, /odom,
/scan and the controller's diagnostics), ``signals.npz`` and ``scenario.yaml`` as ``simulate`` writes them,
and ``summary.json``: the run summary of ``simulate`` (judged against the scenario's obstacles, moved on the
Diagram's clock: with the emulator, the truth) and the HIL fields (control-loop timing jitter, transport round
trip where the robot answers pings: the emulator does). As the Diagram's clock starts, ``/drake_mpccbf/start`` says
so: the emulator starts its scenario's obstacles then, so that both clocks agree (to its 10 ms tick).
"""

from __future__ import annotations

import dataclasses as dc
import signal
import time
import warnings
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.controller_values import Mode
from drake_mpccbf.diagram import add_autonomy, add_live_view
from drake_mpccbf.hardware import ros2_messages as msg
from drake_mpccbf.hardware.adapter import TurtleBot3Adapter
from drake_mpccbf.hardware.bag import BagRecorder
from drake_mpccbf.hardware.dds import RELIABLE, Ros2Participant, acknowledged
from drake_mpccbf.heap import frozen_heap
from drake_mpccbf.navigator import Navigator
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.robot.clock import ODOM_PERIOD_S
from drake_mpccbf.robot.kinematics import pose_error
from drake_mpccbf.run_values import RunSummary
from drake_mpccbf.runs.folder import to_strict_json, write_json, write_run_folder
from drake_mpccbf.runs.metrics import percentiles_ms
from drake_mpccbf.runs.recorder import LoopRecorder
from drake_mpccbf.systems import ObstacleField
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.viability.kernel import BeyondTablesWarning

PING_TOPIC, PONG_TOPIC = "/drake_mpccbf/ping", "/drake_mpccbf/pong"
START_TOPIC = "/drake_mpccbf/start"
WARM_UP_S = 1.0  # [s] of samples a throwaway Navigator decides before the run (LiDAR tracks confirm within it)
START_MATCH_TIMEOUT_S = 2.0  # [s] the emulator takes /drake_mpccbf/start; a real robot never does: do not wait long
START_ACK_TIMEOUT_S = 0.2  # [s] for the emulator to acknowledge /drake_mpccbf/start
START_LEAD_S = 0.015  # [s] the Diagram's clock starts after the emulator's: one 10 ms tick and the message's way


class HilError(RuntimeError):
    """A HIL run could not start or lost the robot; the message says why."""


@dc.dataclass
class HilOptions:
    """How to reach the robot. ``stamped``: Jazzy's TwistStamped on /cmd_vel (Humble: Twist)."""

    stamped: bool = False
    dds_config: str | None = None  # Cyclone XML; None: CYCLONEDDS_URI / Cyclone's default
    discovery_timeout_s: float = 15.0
    first_data_timeout_s: float = 10.0
    lost_after_s: float = 2.0
    meshcat: object | None = None  # a pydrake Meshcat: draw the run live there (obstacles as the scenario says)
    transport: str = "cyclonedds"  # or "rclpy" (a ROS 2 install; untested here, see rclpy_transport.py)


@dc.dataclass(frozen=True, kw_only=True)
class LoopTiming:
    """Durations of a HIL run [ms]: how many, their median, p99 and max (NaN for none)."""

    samples: int
    median: float
    p99: float
    max: float

    @classmethod
    def of(cls, seconds: np.ndarray) -> LoopTiming:
        """The timing of durations (n,) [s]."""
        median, p99, top = percentiles_ms(seconds, tail=99)
        return cls(samples=len(seconds), median=median, p99=p99, max=top)

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class HilSummary:
    """A HIL run's summary.json: the run summary of ``simulate`` (judged against the scenario's obstacles on the
    Diagram's clock) and what the link to the robot did."""

    run: RunSummary
    domain_id: int  # ROS_DOMAIN_ID
    stamped: bool  # /cmd_vel as TwistStamped (Jazzy)
    lost: str  # why the robot was lost ("" if it was not)
    warm_up_s: float  # [s] wall time of the controller's warm-up
    start_acknowledged: bool  # the emulator acknowledged /drake_mpccbf/start
    time_s: float  # [s] on the Diagram's clock at the last sample
    final_pose: tuple[float, float, float]  # [m, m, rad] by the adapter's odometry
    last_blind_reason: str
    loop_interval_ms: LoopTiming  # between the controller's samples, wall clock
    loop_jitter_ms: LoopTiming  # |interval - dt|
    round_trip_ms: LoopTiming  # of /drake_mpccbf/ping, where the robot answers it
    odometry_rejected: int
    scans_refused: dict[str, int]  # by the field at fault: the robot was blind after each
    scans_stamped_by_arrival: int  # headers the clock cannot have made
    odometry_taken_as_it_came: int
    zero_commands: dict[str, int]  # zero velocity sent, by cause
    bag_path: str
    bag_messages: dict[str, int]  # by topic

    def to_json(self) -> dict:
        """The summary.json mapping: the run's keys after ``scenario``, ``domain_id`` and ``stamped``, then the
        link's (``min_h_static``: the run's ``min_h``)."""
        run = self.run.to_json()
        return {
            "scenario": run["scenario"],
            "domain_id": self.domain_id,
            "stamped": self.stamped,
            **run,
            "lost": self.lost,
            "warm_up_s": self.warm_up_s,
            "start_acknowledged": self.start_acknowledged,
            "time_s": self.time_s,
            "final_pose": list(self.final_pose),
            "min_h_static": self.run.min_h,
            "last_blind_reason": self.last_blind_reason,
            "loop_interval_ms": self.loop_interval_ms.to_json(),
            "loop_jitter_ms": self.loop_jitter_ms.to_json(),
            "round_trip_ms": self.round_trip_ms.to_json(),
            "odometry_rejected": self.odometry_rejected,
            "scans_refused": dict(self.scans_refused),
            "scans_stamped_by_arrival": self.scans_stamped_by_arrival,
            "odometry_taken_as_it_came": self.odometry_taken_as_it_came,
            "zero_commands": dict(self.zero_commands),
            "bag": {"path": self.bag_path, "messages": dict(self.bag_messages)},
        }

    @classmethod
    def from_json(cls, data: dict) -> HilSummary:
        """The summary of a HIL run's summary.json mapping (its nulls as None)."""
        timing = ("loop_interval_ms", "loop_jitter_ms", "round_trip_ms")
        plain = ("domain_id", "stamped", "lost", "warm_up_s", "start_acknowledged", "time_s", "last_blind_reason")
        plain += ("odometry_rejected", "scans_refused", "scans_stamped_by_arrival", "odometry_taken_as_it_came")
        return cls(
            run=RunSummary.from_json(data),
            final_pose=tuple(data["final_pose"]),
            zero_commands=data["zero_commands"],
            bag_path=data["bag"]["path"],
            bag_messages=data["bag"]["messages"],
            **{name: data[name] for name in plain},
            **{name: LoopTiming(**data[name]) for name in timing},
        )


def _wait(condition, timeout_s: float, what: str, hint: str = "") -> None:
    print(f"waiting for {what} ...", flush=True)
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise HilError(f"timed out after {timeout_s:.0f} s waiting for {what}" + (f"; {hint}" if hint else ""))
        time.sleep(0.02)


def run_hil(scenario: Scenario, out_dir: Path | str, *, options: HilOptions | None = None) -> HilSummary:
    """Run ``scenario``'s controller against the robot; write the run folder; return the summary."""
    options = options or HilOptions()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    participant = _participant(options)
    try:
        return _run_with(participant, scenario, out, options)
    finally:
        participant.close()  # last: after the final zero, and with the signal handlers restored


def _run_with(participant, scenario: Scenario, out: Path, options: HilOptions) -> HilSummary:
    recorder = BagRecorder(out / "run.mcap", stamped=options.stamped)
    adapter = TurtleBot3Adapter(scenario, participant, stamped=options.stamped, recorder=recorder)
    pongs: list[float] = []
    ping = participant.writer(PING_TOPIC, msg.String, RELIABLE)
    start = participant.writer(START_TOPIC, msg.String, RELIABLE)
    participant.reader(
        PONG_TOPIC, msg.String, RELIABLE, on_sample=lambda m: pongs.append(time.monotonic() - float(m.data))
    )
    interrupted: list[int] = []

    def on_signal(number, _frame):
        interrupted.append(number)
        adapter.send_zero_from_signal(f"signal {signal.Signals(number).name}")

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        cmd_type = "geometry_msgs/msg/TwistStamped" if options.stamped else "geometry_msgs/msg/Twist"
        _wait(
            lambda: bool(adapter.command_subscribers()) or interrupted,
            options.discovery_timeout_s,
            f"a subscriber of /cmd_vel ({cmd_type}) on ROS_DOMAIN_ID {participant.domain_id} (discovery)",
            "is the robot on, on this domain and network? A Humble robot takes Twist, a Jazzy one TwistStamped "
            "(--jazzy); a type mismatch never matches",
        )
        _wait(lambda: adapter.odometry.count > 0 or interrupted, options.first_data_timeout_s, "the first /odom")
        _wait(lambda: adapter.scans.count > 0 or interrupted, options.first_data_timeout_s, "the first /scan")
        deadline = time.monotonic() + START_MATCH_TIMEOUT_S
        while not start.get_matched_subscriptions() and time.monotonic() < deadline:
            time.sleep(0.02)
        if interrupted:  # before the robot's first data: no run to record
            raise KeyboardInterrupt(
                f"stopped by {signal.Signals(interrupted[0]).name} before the run started; zero velocity sent"
            )
        loop = _run_loop(
            scenario, adapter, recorder, writers=(ping, start), options=options, interrupted=interrupted, out=out
        )
    finally:
        adapter.stop()
        recorder.close()
        for s, handler in previous.items():  # before run_hil closes the participant the handlers write on
            signal.signal(s, handler)
    summary = HilSummary(
        **loop,
        domain_id=participant.domain_id,
        stamped=options.stamped,
        round_trip_ms=LoopTiming.of(pongs),
        odometry_rejected=adapter.rejected_odometry,
        scans_refused=dict(adapter.refused_scans),
        scans_stamped_by_arrival=adapter.scans_stamped_by_arrival,
        odometry_taken_as_it_came=adapter.odometry_taken_as_it_came,
        zero_commands=adapter.zero_reasons,
        bag_path=str(out / "run.mcap"),
        bag_messages=recorder.counts,
    )
    write_json(out / "summary.json", summary.to_json())  # strict JSON: NaN and infinities as null
    if interrupted:
        raise KeyboardInterrupt(f"stopped by {signal.Signals(interrupted[0]).name}; zero velocity sent")
    if summary.lost:
        raise HilError(summary.lost + "; zero velocity sent")
    return summary


def warm_up(scenario: Scenario, pose: np.ndarray) -> float:
    """Run a throwaway ``Navigator`` of ``scenario`` for ``WARM_UP_S`` of samples at ``pose`` (3,), the scenario's
    obstacles at t = 0 (simulated scans with the LiDAR), so that the run's first samples do not pay the process's
    one-time costs (the solver's and the estimator's first calls: 0.3-0.6 s measured, five samples late).
    Returns its wall time [s]. The run's own controller starts from nothing: a policy keeps no state."""
    started = time.perf_counter()
    # A Navigator takes one sweep per sample at most; the code paths are the same with a slower LiDAR.
    lidar = dc.replace(scenario.lidar, period=max(scenario.lidar.period, scenario.controller.dt))
    scenario = dc.replace(scenario, lidar=lidar)
    navigator = Navigator(scenario)
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    walls, dt = wall_segments(scenario.all_walls()), scenario.controller.dt
    for k in range(round(WARM_UP_S / dt) + 1):
        if scenario.perception == "lidar":
            navigator.step(
                k * dt, pose, scan=simulate_scan(pose, obstacles, walls, config=scenario.lidar, stamp=k * dt)
            )
        else:
            navigator.step(k * dt, pose, obstacles=obstacles)
    return time.perf_counter() - started


def _participant(options: HilOptions):
    if options.transport == "cyclonedds":
        return Ros2Participant(config=options.dds_config)
    if options.transport != "rclpy":
        raise HilError(f"unknown transport '{options.transport}'; transports: cyclonedds, rclpy")
    try:
        from drake_mpccbf.hardware.rclpy_transport import RclpyParticipant

        return RclpyParticipant()
    except ImportError as error:
        raise HilError(
            f"rclpy is not importable ({error}): source ROS 2 (e.g. /opt/ros/jazzy/setup.bash) or use the default "
            "transport, cyclonedds"
        ) from error


def _run_loop(scenario, adapter, recorder, *, writers, options, interrupted, out: Path) -> dict:
    """Run the Diagram against the robot; the fields of its ``HilSummary`` the loop measures (``run`` and on)."""
    ping, start = writers
    builder = DiagramBuilder()
    builder.AddNamedSystem("turtlebot3", adapter)
    pose, scan = adapter.GetOutputPort("pose"), adapter.GetOutputPort("scan")
    field = builder.AddNamedSystem("scenario_obstacles", ObstacleField(scenario.obstacles))
    oracle = scenario.perception == "oracle"
    obstacles = field.GetOutputPort("obstacles_W")
    # A real LDS-02 sweeps whatever the scenario's plant: its scans are undistorted with /odom's every pose.
    _, controller, estimator, seen = add_autonomy(
        builder, scenario, pose, None if oracle else scan, obstacles, pose_period=ODOM_PERIOD_S
    )
    builder.Connect(controller.GetOutputPort("command"), adapter.GetInputPort("command"))
    builder.Connect(controller.GetOutputPort("diagnostics"), adapter.GetInputPort("diagnostics"))
    if options.meshcat is not None:  # the obstacles drawn as "true" are where the scenario says
        add_live_view(
            builder,
            scenario,
            options.meshcat,
            pose=pose,
            true_obstacles=obstacles,
            controller=controller,
            scan=None if oracle else scan,
            seen=seen,
        )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    loop = LoopRecorder(scenario, pose, controller, scan=None if oracle else scan, estimator=estimator)
    goal, dt = scenario.goal.as_array(), scenario.controller.dt
    sample_wall: list[float] = []
    outcome: dict = {}
    last_logged = [float("nan")]

    def monitor(context):
        sampled = loop.record(context)  # first: a run stopped at its first sample still has that sample
        if interrupted:
            return EventStatus.ReachedTermination(diagram, "signal")
        if sampled is None:  # between the controller's samples (the estimator's pose samples)
            return EventStatus.Succeeded()
        pose, d = sampled
        if d.time == d.time and d.time != last_logged[0]:  # a new controller sample
            last_logged[0] = d.time
            sample_wall.append(time.monotonic())
            recorder.write("/drake_mpccbf/diagnostics", msg.String(to_strict_json(_diagnostics_record(d))))
            if len(sample_wall) % round(1.0 / dt) == 0:
                ping.write(msg.String(repr(time.monotonic())))
        for name, latest in (("odometry", adapter.odometry), ("scan", adapter.scans)):
            if latest.get()[1] > options.lost_after_s:
                outcome["lost"] = f"robot lost: no valid {name} for {latest.get()[1]:.1f} s"
                return EventStatus.ReachedTermination(diagram, outcome["lost"])
        if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance:
            return EventStatus.ReachedTermination(diagram, "goal reached")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    print(f"running {scenario.description} against the robot, paced to wall-clock time", flush=True)
    print("warming up the controller ...", flush=True)
    with warnings.catch_warnings():  # a throwaway Navigator's queries: not the run's
        warnings.simplefilter("ignore", BeyondTablesWarning)
        outcome["warm_up_s"] = warm_up(scenario, adapter.odometry.get()[0])
    start.write(msg.String(repr(time.monotonic())))
    sent = time.monotonic()
    # False with a real robot (no reader matched, nothing to acknowledge), None where the transport cannot tell.
    matched = not hasattr(start, "get_matched_subscriptions") or bool(start.get_matched_subscriptions())
    outcome["start_acknowledged"] = acknowledged(start, START_ACK_TIMEOUT_S) if matched else False
    # The emulator starts its clock at its next 10 ms tick: start the Diagram's after it, so that the /odom of
    # time t_k (every 50 ms on its clock) has arrived when the controller samples at t_k, not 50 ms before.
    time.sleep(max(0.0, sent + START_LEAD_S - time.monotonic()))  # the acknowledgement's wait included
    with loop.counting_beyond_tables(), frozen_heap():
        simulator.Initialize()  # the realtime pacing starts here
        simulator.AdvanceTo(scenario.time_limit_s)
    if message := loop.beyond_tables_warning(name=scenario.description):
        warnings.warn(message, BeyondTablesWarning, stacklevel=4)  # at run_hil's caller
    result = loop.result(name=scenario.description)
    write_run_folder(result, out, figures=False)  # signals.npz and scenario.yaml beside the bag
    intervals = np.diff(sample_wall)
    blind = result.signals["reason"][result.signals["mode"] == Mode.BLIND]
    return {
        "run": result.summary,
        "lost": outcome.get("lost", ""),
        "warm_up_s": outcome["warm_up_s"],
        "start_acknowledged": outcome["start_acknowledged"],
        "time_s": float(result.signals["t"][-1]),
        "final_pose": tuple(float(v) for v in result.signals["pose"][-1]),
        "last_blind_reason": str(blind[-1]) if len(blind) else "",
        "loop_interval_ms": LoopTiming.of(intervals),
        "loop_jitter_ms": LoopTiming.of(np.abs(intervals - dt)),
    }


def _diagnostics_record(d) -> dict:
    return {
        "time": d.time,
        "mode": d.mode.value,
        "command": [float(v) for v in d.command],
        "solver_status": d.solver_status,
        "solve_time_ms": 1e3 * d.solve_time_s,
        "step_time_ms": 1e3 * d.step_time_s,
        "dcbf_margin": d.dcbf_margin,
        "fallback_reason": d.fallback_reason,
        "fallback_source": d.fallback_source.value,
    }
