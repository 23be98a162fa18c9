"""The Meshcat scene of a run, drawn live during a simulation or recorded into an offline replay.

One ``Scene`` creates the objects (workspace, goal, robot with footprint and
heading, obstacles with their keep-out circles, the MPC's prediction, the
planner's reference, LiDAR points and estimated obstacles) and places them
for one ``SceneFrame``. Where it places them is a sink: ``LiveSink`` sets
them on the Meshcat server now; ``AnimationSink`` records them into a
``MeshcatAnimation`` frame. Meshcat animations hold transforms and
properties only, so every object exists from the start and is moved, scaled
or hidden, never created, per frame.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatAnimation, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.perception.tracker import scan_points
from drake_mpccbf.port_values import LaserScan
from drake_mpccbf.robot.kinematics import FOOTPRINT_RADIUS_M

ROBOT_HEIGHT_M = 0.19
LIDAR_POINTS = 90  # beams drawn per scan (evenly spaced)
TRACK_SLOTS = 6  # estimated obstacles drawn
_PATH_POINT_M = 0.012  # radius of the spheres marking the prediction and the reference


@dc.dataclass
class SceneFrame:
    """What the scene shows at one instant.

    Attributes:
      pose: robot [x, y, theta] (3,) [m, m, rad].
      obstacle_centres: true obstacle centres (M, 2) [m].
      predicted_states: the MPC's prediction (N + 1, 3), or (0, 3) (none, or the baseline).
      reference_states: the planner's reference (N + 1, 3), or (0, 3).
      lidar_points: world points of the latest scan (P, 2) [m] (NaN: no return); None: keep the last.
      estimates: estimated obstacles [x, y, radius] (T, 3) [m], NaN rows unused; None: none seen.
    """

    pose: np.ndarray
    obstacle_centres: np.ndarray
    predicted_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    reference_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    lidar_points: np.ndarray | None = None
    estimates: np.ndarray | None = None


class LiveSink:
    """Places objects on the Meshcat server now."""

    def __init__(self, meshcat: Meshcat):
        self.meshcat = meshcat

    def transform(self, path: str, X: RigidTransform) -> None:
        self.meshcat.SetTransform(path, X)

    def property(self, path: str, name: str, value: object) -> None:
        self.meshcat.SetProperty(path, name, value)


class AnimationSink:
    """Records placements into one frame of a ``MeshcatAnimation``."""

    def __init__(self, animation: MeshcatAnimation, frame: int):
        self.animation, self.frame = animation, frame

    def transform(self, path: str, X: RigidTransform) -> None:
        self.animation.SetTransform(self.frame, path, X)

    def property(self, path: str, name: str, value: object) -> None:
        self.animation.SetProperty(self.frame, path, name, value)


class Scene:
    """The objects of one scenario's run on ``meshcat``, under the path ``/drake_mpccbf``."""

    ROOT = "/drake_mpccbf"

    def __init__(self, meshcat: Meshcat, scenario: Scenario, lidar: bool):
        self.meshcat, self.scenario, self.lidar = meshcat, scenario, lidar
        self.horizon = scenario.controller.horizon
        self._shown: dict[str, bool] = {}
        r_s = scenario.controller.safety_margin
        w = scenario.workspace
        meshcat.Delete(self.ROOT)
        meshcat.SetProperty("/Grid", "visible", False)
        meshcat.SetProperty("/Axes", "visible", False)
        floor = Box(w.x_max - w.x_min, w.y_max - w.y_min, 0.002)
        meshcat.SetObject(self._path("workspace"), floor, Rgba(0.93, 0.93, 0.9, 1.0))
        meshcat.SetTransform(
            self._path("workspace"), RigidTransform([(w.x_min + w.x_max) / 2, (w.y_min + w.y_max) / 2, -0.002])
        )
        goal = scenario.goal
        meshcat.SetObject(self._path("goal"), Cylinder(scenario.goal_tolerance, 0.004), Rgba(0.1, 0.7, 0.2, 0.5))
        meshcat.SetTransform(self._path("goal"), RigidTransform([goal.x, goal.y, 0.002]))
        meshcat.SetObject(
            self._path("robot/footprint"), Cylinder(FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M), Rgba(0.2, 0.35, 0.8, 0.9)
        )
        meshcat.SetTransform(self._path("robot/footprint"), RigidTransform([0, 0, ROBOT_HEIGHT_M / 2]))
        meshcat.SetObject(self._path("robot/heading"), Box(0.14, 0.03, 0.03), Rgba(0.95, 0.95, 0.2, 1.0))
        meshcat.SetTransform(self._path("robot/heading"), RigidTransform([0.07, 0, ROBOT_HEIGHT_M + 0.02]))
        for j, o in enumerate(scenario.obstacles):
            meshcat.SetObject(self._path(f"obstacles/{j}/body"), Cylinder(o.radius, 0.3), Rgba(0.45, 0.45, 0.45, 1.0))
            meshcat.SetTransform(self._path(f"obstacles/{j}/body"), RigidTransform([0, 0, 0.15]))
            meshcat.SetObject(
                self._path(f"obstacles/{j}/keep_out"), Cylinder(o.radius + r_s, 0.004), Rgba(0.9, 0.2, 0.2, 0.3)
            )
        for name, colour in (("prediction", Rgba(0.1, 0.3, 1.0, 1.0)), ("reference", Rgba(0.1, 0.75, 0.2, 1.0))):
            for k in range(self.horizon + 1):
                meshcat.SetObject(self._path(f"{name}/{k}"), Sphere(_PATH_POINT_M), colour)
        if lidar:
            for i in range(LIDAR_POINTS):
                meshcat.SetObject(self._path(f"lidar/{i}"), Sphere(0.015), Rgba(1.0, 0.1, 0.1, 1.0))
            for i in range(TRACK_SLOTS):  # unit radius, scaled to the estimate's
                meshcat.SetObject(self._path(f"estimates/{i}"), Cylinder(1.0, 0.02), Rgba(1.0, 0.55, 0.0, 0.6))

    def _path(self, name: str) -> str:
        return f"{self.ROOT}/{name}"

    def _show(self, sink, path: str, visible: bool) -> None:
        # An animation needs the value at every frame where it changes; live, only changes are sent.
        if isinstance(sink, AnimationSink) or self._shown.get(path) != visible:
            sink.property(path, "visible", visible)
            self._shown[path] = visible

    def place(self, frame: SceneFrame, sink: LiveSink | AnimationSink) -> None:
        """Place every object for ``frame`` through ``sink`` (``LiveSink`` or ``AnimationSink``)."""
        x, y, theta = frame.pose
        sink.transform(self._path("robot"), RigidTransform(RotationMatrix.MakeZRotation(theta), [x, y, 0.0]))
        for j, (cx, cy) in enumerate(frame.obstacle_centres):
            sink.transform(self._path(f"obstacles/{j}"), RigidTransform([cx, cy, 0.0]))
        for name, states in (("prediction", frame.predicted_states), ("reference", frame.reference_states)):
            for k in range(self.horizon + 1):
                shown = k < len(states) and np.all(np.isfinite(states[k]))
                if shown:
                    sink.transform(self._path(f"{name}/{k}"), RigidTransform([states[k, 0], states[k, 1], 0.03]))
                self._show(sink, self._path(f"{name}/{k}"), bool(shown))
        if not self.lidar:
            return
        if frame.lidar_points is not None:
            for i in range(LIDAR_POINTS):
                point = frame.lidar_points[i] if i < len(frame.lidar_points) else np.full(2, np.nan)
                shown = bool(np.all(np.isfinite(point)))
                if shown:
                    sink.transform(self._path(f"lidar/{i}"), RigidTransform([point[0], point[1], 0.15]))
                self._show(sink, self._path(f"lidar/{i}"), shown)
        estimates = np.zeros((0, 3)) if frame.estimates is None else frame.estimates
        for i in range(TRACK_SLOTS):
            shown = i < len(estimates) and bool(np.all(np.isfinite(estimates[i])))
            if shown:
                ex, ey, er = estimates[i]
                sink.transform(self._path(f"estimates/{i}"), RigidTransform([ex, ey, 0.32]))
                sink.property(self._path(f"estimates/{i}"), "scale", [er, er, 1.0])
            self._show(sink, self._path(f"estimates/{i}"), shown)


def lidar_points(scan: LaserScan, pose: np.ndarray) -> np.ndarray:
    """Up to LIDAR_POINTS world points (P, 2) [m] of a scan's returns from ``pose``, evenly chosen."""
    points, _, _ = scan_points(scan, pose)
    if len(points) > LIDAR_POINTS:
        points = points[np.linspace(0, len(points) - 1, LIDAR_POINTS).round().astype(int)]
    return points


def top_view(meshcat: Meshcat, scenario: Scenario) -> None:
    """An orthographic view from above onto the workspace."""
    w = scenario.workspace
    meshcat.Set2dRenderMode(RigidTransform([0, 0, 5]), w.x_min, w.x_max, w.y_min, w.y_max)
