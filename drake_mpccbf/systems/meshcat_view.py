"""The live Meshcat view of the closed loop (the scene itself is in visualization/scene.py)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.controller_values import ControllerDiagnostics
from drake_mpccbf.perception.pose_history import PoseHistory
from drake_mpccbf.port_values import NOT_OBSERVED, LaserScan
from drake_mpccbf.visualization.scene import LiveSink, Scene, SceneFrame, lidar_points, top_view


class MeshcatLiveView(LeafSystem):
    """Draws the robot, obstacles, prediction, reference, LiDAR points and estimates on ``meshcat``.

    Input ports:
      pose: [x, y, theta] (3,) [m, m, rad].
      obstacles_true: ``ObstacleList``, the ground truth.
      diagnostics: ``ControllerDiagnostics`` (prediction and reference).
      scan: ``LaserScan`` and obstacles_seen: ``ObstacleList`` (the estimates), with LiDAR only.

    A periodic publish at the controller's dt; no state, no outputs. It keeps the poses it drew for a second, to
    place each scan with the pose when it was taken (each beam's, for a turning sensor): only drawing uses them.
    """

    def __init__(self, scenario: Scenario, meshcat: Meshcat):
        super().__init__()
        self._lidar = scenario.perception == "lidar"
        self._scene = Scene(meshcat, scenario, lidar=self._lidar)
        self._sink = LiveSink(meshcat)
        self._last_scan = float("nan")
        self._drawn = PoseHistory()
        top_view(meshcat, scenario)
        self._pose = self.DeclareVectorInputPort("pose", 3)
        self._truth = self.DeclareAbstractInputPort("obstacles_true", AbstractValue.Make(NOT_OBSERVED))
        self._diagnostics = self.DeclareAbstractInputPort("diagnostics", AbstractValue.Make(ControllerDiagnostics()))
        if self._lidar:
            self._scan = self.DeclareAbstractInputPort("scan", AbstractValue.Make(LaserScan()))
            self._seen = self.DeclareAbstractInputPort("obstacles_seen", AbstractValue.Make(NOT_OBSERVED))
        self.DeclarePeriodicPublishEvent(scenario.controller.dt, 0.0, self._draw)

    def _draw(self, context: Context) -> EventStatus:
        pose = self._pose.Eval(context)
        self._drawn = self._drawn.appended(context.get_time(), pose, 1.0)
        diagnostics = self._diagnostics.Eval(context)
        frame = SceneFrame(
            pose=pose,
            obstacle_centres=self._truth.Eval(context).centres(),
            predicted_states=diagnostics.predicted_states,
            reference_states=diagnostics.reference_states,
        )
        if self._lidar:
            scan = self._scan.Eval(context)
            if np.isfinite(scan.stamp) and scan.stamp != self._last_scan:
                self._last_scan = scan.stamp
                placed, _ = self._drawn.placed_sweep(scan, 0.1)
                frame.lidar_points = lidar_points(scan, pose if placed is None else placed)
            seen = self._seen.Eval(context)
            frame.estimates = np.column_stack([seen.centres(), seen.radii()]) if len(seen) else np.zeros((0, 3))
        self._scene.place(frame, self._sink)
        return EventStatus.Succeeded()
