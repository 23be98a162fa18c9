"""Run a scenario's closed loop with Drake's Simulator, recorded by ``runs.recorder.LoopRecorder``.

The run stops when ||z_k - z_f|| < goal_tolerance (heading error wrapped), as in Algorithm 1, or at the
time limit; the last sample's command is zero (the robot stops there). A run in which an obstacle was beyond the
viability kernel's tables warns once (``BeyondTablesWarning``), with the count of such steps.
"""

from __future__ import annotations

import warnings

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.control.policy import SafePolicy
from drake_mpccbf.diagram import build_closed_loop
from drake_mpccbf.heap import frozen_heap
from drake_mpccbf.robot.kinematics import pose_error
from drake_mpccbf.run_values import RunResult
from drake_mpccbf.runs.recorder import LoopRecorder
from drake_mpccbf.viability.kernel import BeyondTablesWarning


def simulate(
    scenario: Scenario,
    *,
    name: str = "",
    progress: bool = False,
    policy: SafePolicy | None = None,
    meshcat: Meshcat | None = None,
) -> RunResult:
    """Simulate ``scenario`` until the goal is reached or the time limit.

    ``policy``: see build_closed_loop. ``meshcat``: draw the loop there live, paced to wall-clock time. Warns
    ``BeyondTablesWarning`` once if an obstacle was beyond the kernel tables (summary: ``beyond_tables_steps``).
    """
    loop = build_closed_loop(scenario, policy=policy, meshcat=meshcat)
    simulator = Simulator(loop.diagram)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    scan = None if loop.lidar is None else loop.lidar.GetOutputPort("scan")
    robot = loop.robot
    odometry = robot.GetOutputPort("odometry") if scenario.plant.odometry_drifts() else None
    # The turtlebot3's wheel speeds are recorded as /odom's twist; the ideal robot's twist is its command.
    velocity = robot.GetOutputPort("velocity") if scenario.plant.model == "turtlebot3" else None
    recorder = LoopRecorder(
        scenario,
        robot.GetOutputPort("pose"),
        loop.controller,
        scan=scan,
        estimator=loop.estimator,
        odometry=odometry,
        velocity=velocity,
    )
    goal = scenario.goal.as_array()
    reported = [0.0]

    def monitor(context):
        t = context.get_time()
        sampled = recorder.record(context)
        if sampled is None:  # between the controller's samples (the plant's and the LiDAR's ticks)
            return EventStatus.Succeeded()
        pose, _ = sampled  # the odometry: the robot stops where it believes the goal is
        if progress and t - reported[0] >= 5.0:
            reported[0] = t
            print(f"  t = {t:5.1f} s  distance to goal {np.linalg.norm(pose_error(pose, goal)):.3f}", flush=True)
        if np.linalg.norm(pose_error(pose, goal)) < scenario.goal_tolerance:
            return EventStatus.ReachedTermination(loop.diagram, "goal reached")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    with recorder.counting_beyond_tables(), frozen_heap():
        simulator.Initialize()
        simulator.AdvanceTo(scenario.time_limit_s)
    message = recorder.beyond_tables_warning(name=name)
    if message:
        warnings.warn(message, BeyondTablesWarning, stacklevel=2)
    return recorder.result(name=name)
