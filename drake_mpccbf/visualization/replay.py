"""The offline replay of a run: a self-contained HTML page of Meshcat's scene, animated."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatAnimation

from drake_mpccbf.perception.pose_history import PoseHistory
from drake_mpccbf.run_values import RunResult
from drake_mpccbf.visualization.scene import AnimationSink, Scene, SceneFrame, lidar_points, top_view


def replay_frames(result: RunResult) -> list[SceneFrame]:
    """One ``SceneFrame`` per sample of a ``RunResult`` (LiDAR points only on the sample of a new scan)."""
    s, dt = result.signals, result.scenario.controller.dt
    t = s["t"]
    frames = [
        SceneFrame(
            pose=s["pose"][k],
            obstacle_centres=s["obstacles_true"][k, :, :2],
            predicted_states=s["predicted_states"][k],
            reference_states=s["reference_states"][k],
        )
        for k in range(len(t))
    ]
    scans = result.scans()
    if not scans:
        return frames
    history = PoseHistory(t, s["pose"])  # the true poses: each beam drawn from where it was taken
    arrivals = s.get("scan_arrival_s", s["scan_stamp"])
    for scan, arrival in zip(scans, arrivals, strict=True):
        k = int(np.clip(round(arrival / dt), 0, len(t) - 1))  # drawn when it reached the estimator
        poses, _ = history.placed_sweep(scan, dt)
        frames[k].lidar_points = lidar_points(scan, s["pose"][k] if poses is None else poses)
    latest = np.searchsorted(s["estimate_stamp"], t + 1e-9, side="right") - 1
    for k, e in enumerate(latest):
        if e >= 0:
            frames[k].estimates = s["estimates"][e, :, :3]
    return frames


def write_replay(result: RunResult, path: Path | str, *, frames: list[SceneFrame] | None = None) -> Path:
    """Write the replay of a ``RunResult`` to ``path`` (HTML; opens offline, plays at real time).

    ``frames``: its ``replay_frames``, if already made.
    """
    scenario = result.scenario
    quiet = logging.getLogger("drake")
    level = quiet.level
    quiet.setLevel(logging.WARNING)  # no "Meshcat listening" line: this server only assembles the page
    try:
        meshcat = Meshcat()
    finally:
        quiet.setLevel(level)
    scene = Scene(meshcat, scenario, lidar="scan_stamp" in result.signals)
    top_view(meshcat, scenario)
    animation = MeshcatAnimation(1.0 / scenario.controller.dt)
    animation.set_autoplay(True)
    for k, frame in enumerate(frames or replay_frames(result)):
        scene.place(frame, AnimationSink(animation, k))
    meshcat.SetAnimation(animation)
    path = Path(path)
    path.write_text(meshcat.StaticHtml())
    return path
