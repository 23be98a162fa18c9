"""The GIF animation of a run: a top view drawn with matplotlib, written with pillow.

The static parts are drawn once; each frame restores that background and draws
only the moving artists (blitting), about 10x faster than redrawing the figure.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from drake_mpccbf.robot.kinematics import FOOTPRINT_RADIUS_M  # noqa: E402
from drake_mpccbf.run_values import RunResult  # noqa: E402
from drake_mpccbf.visualization.replay import replay_frames  # noqa: E402
from drake_mpccbf.visualization.scene import SceneFrame  # noqa: E402

PLAYBACK_FPS = 10
SIM_SECONDS_PER_FRAME = 0.4  # 4x real time at PLAYBACK_FPS


def write_animation(result: RunResult, path: Path | str, *, frames: list[SceneFrame] | None = None) -> Path:
    """Write the GIF of a ``RunResult`` to ``path``: robot, obstacles, keep-out, prediction, LiDAR, estimates.

    ``frames``: its ``replay_frames``, if already made.
    """
    scenario, s = result.scenario, result.signals
    frames = frames or replay_frames(result)
    t = s["t"]
    stride = max(1, round(SIM_SECONDS_PER_FRAME / scenario.controller.dt))
    shown = list(range(0, len(t), stride))
    if shown[-1] != len(t) - 1:
        shown.append(len(t) - 1)
    latest_points = _latest_lidar_points(frames)

    w, r_s = scenario.workspace, scenario.controller.safety_margin
    fig, ax = plt.subplots(figsize=(4.8, 4.8), dpi=72)
    ax.set(xlim=(w.x_min, w.x_max), ylim=(w.y_min, w.y_max), xlabel="x [m]", ylabel="y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.plot(scenario.goal.x, scenario.goal.y, "*", color="tab:green", ms=12)
    bodies = [ax.add_patch(plt.Circle((0, 0), o.radius, color="0.45")) for o in scenario.obstacles]
    keep_outs = [
        ax.add_patch(plt.Circle((0, 0), o.radius + r_s, fill=False, ls="--", color="tab:red"))
        for o in scenario.obstacles
    ]
    estimates = [ax.add_patch(plt.Circle((0, 0), 0.1, fill=False, color="tab:orange", lw=1.5)) for _ in range(8)]
    (path_line,) = ax.plot([], [], "-", color="tab:blue", lw=1.5, alpha=0.6)
    (prediction,) = ax.plot([], [], ".-", color="navy", ms=3, lw=1)
    (reference,) = ax.plot([], [], ".", color="tab:green", ms=3)
    (points,) = ax.plot([], [], ".", color="red", ms=2)
    robot = ax.add_patch(plt.Circle((0, 0), FOOTPRINT_RADIUS_M, color="tab:blue", alpha=0.8))
    (heading,) = ax.plot([], [], "-", color="gold", lw=2.5)
    title = ax.set_title("")

    def draw(k: int):
        f = frames[k]
        for j, centre in enumerate(f.obstacle_centres):
            bodies[j].center = keep_outs[j].center = centre
        path_line.set_data(s["pose"][: k + 1, 0], s["pose"][: k + 1, 1])
        prediction.set_data(f.predicted_states[:, 0], f.predicted_states[:, 1])
        reference.set_data(f.reference_states[:, 0], f.reference_states[:, 1])
        lidar = latest_points[k]
        points.set_data(lidar[:, 0], lidar[:, 1])
        seen = np.zeros((0, 3)) if f.estimates is None else f.estimates[np.all(np.isfinite(f.estimates), axis=1)]
        for i, circle in enumerate(estimates):
            circle.set_visible(i < len(seen))
            if i < len(seen):
                circle.center, circle.radius = seen[i, :2], seen[i, 2]
        x, y, theta = f.pose
        robot.center = (x, y)
        heading.set_data([x, x + 0.2 * np.cos(theta)], [y, y + 0.2 * np.sin(theta)])
        title.set_text(f"{result.summary.scenario or 'run'}   t = {t[k]:5.1f} s")

    moving = [*bodies, *keep_outs, *estimates, path_line, prediction, reference, points, robot, heading, title]
    for artist in moving:
        artist.set_animated(True)
    fig.tight_layout()
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for k in shown:
        canvas.restore_region(background)
        draw(k)
        for artist in moving:
            fig.draw_artist(artist)
        rgba = np.asarray(canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[..., :3]).quantize(colors=64, method=Image.Quantize.FASTOCTREE))
    plt.close(fig)
    path = Path(path)
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // PLAYBACK_FPS, loop=0)
    return path


def _latest_lidar_points(frames) -> list[np.ndarray]:
    """Per sample, the points of the latest scan so far, (P, 2) (empty before the first)."""
    latest, out = np.zeros((0, 2)), []
    for f in frames:
        if f.lidar_points is not None:
            latest = f.lidar_points
        out.append(latest)
    return out
