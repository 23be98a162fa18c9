"""The package as a library: the controller stack driven from values, by a loop the package does not own.

``Navigator`` runs what ``simulate`` and ``hil`` run on the robot's computer (the autonomy subsystem of
``build_autonomy``: LiDAR obstacle estimator with its sensor-health check, reference planner, MPC-CBF or
CBF-QP with its safety check and fallback) and hides what makes that easy to get wrong: the Drake stepping
(the events at t are processed at t, so the command answers the pose given at t) and the state handed back
between samples (the controller's memory: command in flight, warm start, shifted-plan fallback; the
estimator's tracks and pose history)::

    navigator = Navigator(load_scenario("paper-static"))
    command, diagnostics = navigator.step(t, pose, scan=scan)        # perception: lidar
    command, diagnostics = navigator.step(t, pose, obstacles=seen)   # perception: oracle

``build_autonomy`` is the same subsystem as a Drake ``Diagram``, for users who wire their own.
"""

from __future__ import annotations

import math
import numbers
import warnings

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import PassThrough

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.controller_values import ControllerDiagnostics
from drake_mpccbf.diagram import add_autonomy
from drake_mpccbf.heap import freeze_heap
from drake_mpccbf.port_values import (
    NOT_OBSERVED,
    EstimatorDiagnostics,
    LaserScan,
    ObstacleList,
    finite_array,
)

NO_SCAN = LaserScan(stamp=float("nan"))  # no new sweep arrived this step: the estimator keeps what it has


class SensorWarning(UserWarning):
    """The LiDAR's scans could not be judged, or one was refused (``Navigator`` shows it once)."""


def build_autonomy(scenario: Scenario) -> Diagram:
    """What runs on the robot's computer, as one Diagram (``diagram.add_autonomy`` inside).

    Input ports:
      pose: [x, y, theta], shape (3,) [m, m, rad], the robot's pose (odometry frame).
      scan: ``LaserScan`` (with ``perception: lidar``); NaN stamp: none yet. Or
      obstacles_W: ``ObstacleList`` (with ``perception: oracle``); ``NOT_OBSERVED`` until known.
    Output ports:
      command: [v, omega], shape (2,) [m/s, rad/s], held between the controller's samples (every
        ``controller.dt``, from t = 0).
      diagnostics: ``ControllerDiagnostics`` of the latest sample (mode, reason, prediction, solver status).
      obstacles_seen: the ``ObstacleList`` the controller works from (the estimator's, or the input).
      estimator_diagnostics (LiDAR only): ``EstimatorDiagnostics`` (the latest scan's health, ages, counts).
    """
    builder = DiagramBuilder()
    pose = builder.AddNamedSystem("pose", PassThrough(3))
    builder.ExportInput(pose.get_input_port(), "pose")
    lidar = scenario.perception == "lidar"
    model = AbstractValue.Make(NO_SCAN if lidar else NOT_OBSERVED)
    sensed = builder.AddNamedSystem("scan" if lidar else "obstacles_W", PassThrough(model))
    builder.ExportInput(sensed.get_input_port(), "scan" if lidar else "obstacles_W")
    _, controller, estimator, seen = add_autonomy(
        builder,
        scenario,
        pose.get_output_port(),
        sensed.get_output_port() if lidar else None,
        None if lidar else sensed.get_output_port(),
    )
    builder.ExportOutput(controller.GetOutputPort("command"), "command")
    builder.ExportOutput(controller.GetOutputPort("diagnostics"), "diagnostics")
    builder.ExportOutput(seen, "obstacles_seen")
    if estimator is not None:
        builder.ExportOutput(estimator.GetOutputPort("diagnostics"), "estimator_diagnostics")
    diagram = builder.Build()
    diagram.set_name("autonomy")
    return diagram


def _pose_of(pose: object) -> np.ndarray:
    """[x, y, theta] (3,) of finite real numbers, or a ValueError naming the pose."""
    try:
        return finite_array(pose, (3,), "pose")
    except ValueError:
        raise ValueError(f"pose must be [x, y, theta] of 3 finite numbers, got {pose!r:.80}") from None


class Navigator:
    """The controller stack of ``scenario``, stepped from values (see the module docstring).

    Call ``step`` once per controller sample, t = 0, dt, 2 dt, ... (``controller.dt``), with the pose at t.
    The scenario's ``perception`` says what else each step takes: ``scan=`` (``lidar``) or ``obstacles=``
    (``oracle``). The goal, limits, tuning and sensor-health settings all come from the scenario.
    """

    def __init__(self, scenario: Scenario):
        if not isinstance(scenario, Scenario):
            raise TypeError(
                f"Navigator needs a Scenario (load_scenario('paper-static') makes one), got {type(scenario).__name__}"
            )
        validate_scenario(scenario)
        if scenario.perception == "lidar" and scenario.lidar.period < scenario.controller.dt:
            # The estimator would tick between two steps, on inputs that belong to the next one.
            raise ValueError(
                f"Navigator needs lidar.period >= controller.dt ({scenario.controller.dt}), got {scenario.lidar.period}"
            )
        self.scenario = scenario
        self.dt = scenario.controller.dt
        self.diagram = build_autonomy(scenario)
        self._simulator = Simulator(self.diagram)
        self._context = self._simulator.get_mutable_context()
        self._sensor = "scan" if scenario.perception == "lidar" else "obstacles_W"
        self.diagram.GetInputPort("pose").FixValue(self._context, scenario.start.as_array())
        self.diagram.GetInputPort(self._sensor).FixValue(
            self._context, NO_SCAN if self._sensor == "scan" else NOT_OBSERVED
        )
        self._samples = 0
        self._newest_scan = -math.inf
        self._warned: set[str] = set()  # the kinds of SensorWarning shown
        freeze_heap()  # a full collection of what is alive now took 85 ms: never inside a step (heap.py)

    def step(
        self,
        t: float,
        pose: np.ndarray,
        *,
        scan: LaserScan | None = None,
        obstacles: ObstacleList | None = None,
    ) -> tuple[np.ndarray, ControllerDiagnostics]:
        """The command to apply from t until t + dt, and why.

        Args:
          t: this sample's time [s]: k dt for the k-th call (k = 0, 1, ...).
          pose: [x, y, theta] at t, shape (3,) [m, m, rad].
          scan: with ``perception: lidar``, required: the newest sweep (its ``stamp`` <= t, newer than the
            last one given), or ``NO_SCAN`` when none arrived since the last step. A sweep taken over time (its
            ``time_increment`` not 0; ``LaserScan``) is undistorted with the poses given at the steps,
            linear between them: 0.1 s apart, coarser than a robot's odometry (docs/design/robot.md measures it).
          obstacles: with ``perception: oracle``, required: what is known at t: ``ObstacleList(stamp, (...))``,
            ``ObstacleList(stamp)`` (looked, nothing there) or ``NOT_OBSERVED`` (not known yet: the robot waits).
        Returns:
          command: [v, omega], shape (2,) [m/s, rad/s], checked (see ``control.policy.SafePolicy``).
          diagnostics: ``ControllerDiagnostics``: mode ("mpc", "qp", "fallback", "blind", "waiting"), reason,
            the MPC's prediction.
        Raises:
          ValueError: t off the controller's sample grid, a non-finite pose, a scan from the future or older
            than the last one, obstacles stamped after t, or the input the scenario's perception does not take.
            (A malformed scan or obstacle cannot be made: ``LaserScan`` and ``Obstacle`` check every field.)
        """
        expected = self._samples * self.dt
        number = not isinstance(t, bool) and isinstance(t, numbers.Real)
        if not number or not math.isclose(t, expected, rel_tol=0.0, abs_tol=1e-9 + 1e-9 * abs(expected)):
            raise ValueError(f"step {self._samples} must be at t = {expected:.6g} s (every controller.dt), got {t!r}")
        pose = _pose_of(pose)
        self._check_sensor_input(t, scan, obstacles)
        if self._samples == 0:
            self._simulator.Initialize()
        else:
            # To the grid time itself (a t a hair below it would leave its events undone), on the inputs of the
            # previous step: they hold until t, as a zero-order hold.
            self._simulator.AdvanceTo(expected)
        self.diagram.GetInputPort("pose").FixValue(self._context, pose)
        if scan is not None and np.isfinite(scan.stamp):
            self.diagram.GetInputPort("scan").FixValue(self._context, scan)
            self._newest_scan = scan.stamp
        if obstacles is not None:
            self.diagram.GetInputPort("obstacles_W").FixValue(self._context, obstacles)
        # The events due at t are still pending: they run now, on the inputs of t, or the command would answer the
        # previous pose.
        self._simulator.AdvancePendingEvents()
        self._samples += 1
        self._warn_about_the_sensor()
        diagnostics = self.diagram.GetOutputPort("diagnostics").Eval(self._context)
        if not math.isclose(diagnostics.time, expected, rel_tol=0.0, abs_tol=1e-9 + 1e-9 * abs(expected)):
            raise RuntimeError(f"the controller sampled at {diagnostics.time} s, not at t = {expected} s")
        return np.array(self.diagram.GetOutputPort("command").Eval(self._context)), diagnostics

    @property
    def obstacles_seen(self) -> ObstacleList:
        """The obstacle list the controller works from (the LiDAR estimator's, or the one given)."""
        return self.diagram.GetOutputPort("obstacles_seen").Eval(self._context)

    @property
    def estimator_diagnostics(self) -> EstimatorDiagnostics | None:
        """The LiDAR estimator's latest ``EstimatorDiagnostics`` (the scan's health, ages, counts); None with
        ``perception: oracle``."""
        if self._sensor != "scan":
            return None
        return self.diagram.GetOutputPort("estimator_diagnostics").Eval(self._context)

    def _warn_about_the_sensor(self) -> None:
        """Warn once per kind (``SensorWarning``) when a scan could not be judged or one was refused, as
        ``simulate``'s summary does: a dead LiDAR looks like an empty world where nothing should be seen."""
        if self._sensor != "scan" or len(self._warned) == 2:
            return
        report = self.estimator_diagnostics
        if report.refused_scans and "refused" not in self._warned:
            self._warned.add("refused")
            warnings.warn(
                f"a scan was refused at the door ({report.blind_reason}): the robot is blind until a healthy scan",
                SensorWarning,
                stacklevel=3,
            )
        if report.unverifiable_scans and "unverifiable" not in self._warned:
            self._warned.add("unverifiable")
            warnings.warn(
                f"a scan could not be judged ({report.health.reason or 'nothing the sensor should see'}): with "
                "no walls in range and nothing confirmed, a dead LiDAR looks like this empty world "
                "(docs/design/sensor-health.md)",
                SensorWarning,
                stacklevel=3,
            )

    def _check_sensor_input(self, t: float, scan: LaserScan | None, obstacles: ObstacleList | None) -> None:
        if self._sensor == "scan":
            if obstacles is not None or scan is None:
                raise ValueError(
                    "this scenario has perception: lidar: pass scan= (a LaserScan, or NO_SCAN when no sweep "
                    "arrived since the last step), not obstacles="
                )
            if not isinstance(scan, LaserScan):
                raise ValueError(f"scan must be a LaserScan (or NO_SCAN), got {type(scan).__name__}")
            if np.isfinite(scan.stamp) and not (self._newest_scan < scan.stamp <= t + 1e-9):
                raise ValueError(
                    f"scan stamped {scan.stamp} s must be newer than the last one ({self._newest_scan} s) and "
                    f"not after t = {t} s"
                )
            return
        if scan is not None or obstacles is None:
            raise ValueError(
                "this scenario has perception: oracle: pass obstacles= (an ObstacleList; ObstacleList(t) when "
                "none are there, NOT_OBSERVED when they are not known yet), not scan="
            )
        if not isinstance(obstacles, ObstacleList):
            raise ValueError(f"obstacles must be an ObstacleList, got {type(obstacles).__name__}")
        if obstacles.observed and obstacles.stamp > t + 1e-9:
            raise ValueError(f"obstacles stamped {obstacles.stamp} s must not be after t = {t} s (ObstacleList.stamp)")
