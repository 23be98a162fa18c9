"""Figures of a run, laid out like the paper's Fig. 7/8 and 12/13."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_mpccbf.controller_values import Mode  # noqa: E402
from drake_mpccbf.robot.kinematics import pose_error  # noqa: E402
from drake_mpccbf.run_values import RunResult  # noqa: E402

_SNAPSHOTS = 5  # instants at which moving obstacles and the robot are drawn


def save_run_figures(result: RunResult, out_dir: Path) -> list[Path]:
    """trajectory.png, errors.png, inputs.png, barrier.png (and estimator.png with LiDAR) in out_dir."""
    paths = [
        _trajectory(result, out_dir / "trajectory.png"),
        _errors(result, out_dir / "errors.png"),
        _inputs(result, out_dir / "inputs.png"),
        _barrier(result, out_dir / "barrier.png"),
    ]
    if "estimates" in result.signals:
        paths.append(_estimates(result, out_dir / "estimator.png"))
    plt.close("all")
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def _trajectory(result, path: Path) -> Path:
    s, sig = result.scenario, result.signals
    pose, obstacles, t = sig["pose"], sig["obstacles_true"], sig["t"]
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.plot(pose[:, 0], pose[:, 1], "-", color="tab:blue", lw=2, label="robot path")
    ax.plot(*pose[0, :2], "o", color="tab:red", ms=8, label="start")
    ax.plot(s.goal.x, s.goal.y, "o", color="tab:green", ms=8, label="goal")
    snapshots = np.linspace(0, len(t) - 1, _SNAPSHOTS).astype(int)
    for j, config in enumerate(s.obstacles):
        moving = any(config.velocity)
        instants = snapshots if moving else [0]
        for n, k in enumerate(instants):
            centre, keep_out = obstacles[k, j, :2], obstacles[k, j, 2]
            alpha = 1.0 if not moving else 0.35 + 0.65 * n / max(len(instants) - 1, 1)
            ax.add_patch(plt.Circle(centre, config.radius, color="tab:blue", alpha=0.5 * alpha, lw=0))
            ax.add_patch(plt.Circle(centre, keep_out, fill=False, ls="--", color="tab:orange", alpha=alpha))
            if moving:
                ax.annotate(f"{t[k]:.0f} s", centre, ha="center", va="center", fontsize=7)
                ax.plot(*pose[k, :2], "s", color="tab:blue", ms=4)
                ax.annotate(f"{t[k]:.0f} s", pose[k, :2], textcoords="offset points", xytext=(4, 4), fontsize=7)
        if moving:
            ax.plot(obstacles[:, j, 0], obstacles[:, j, 1], ":", color="m", label="obstacle path")
            ax.annotate(
                "",
                obstacles[len(t) // 4, j, :2] + 0.3 * np.asarray(config.velocity) / np.linalg.norm(config.velocity),
                obstacles[len(t) // 4, j, :2],
                arrowprops=dict(arrowstyle="->", color="m"),
            )
    ax.plot([], [], "--", color="tab:orange", label="keep-out (r_obs + r_s)")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectory")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def _errors(result, path: Path) -> Path:
    sig = result.signals
    error = pose_error(sig["pose"], result.scenario.goal.as_array())
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i, (label, style) in enumerate([("e_x [m]", "--"), ("e_y [m]", "-"), ("e_theta [rad]", "-.")]):
        ax.plot(sig["t"], error[:, i], style, label=label)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t [s]", ylabel="error to goal", title="Pose error")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _inputs(result, path: Path) -> Path:
    s, sig = result.scenario, result.signals
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 4.8), sharex=True)
    for ax, i, limit, label in (
        (axes[0], 0, s.robot.v_max, "v [m/s]"),
        (axes[1], 1, s.robot.omega_max, "omega [rad/s]"),
    ):
        ax.step(sig["t"], sig["command"][:, i], where="post", color="tab:blue" if i == 0 else "tab:orange")
        for bound in (-limit, limit):
            ax.axhline(bound, ls="--", color="r", lw=0.8)
        fallback = sig["fallback"]
        if fallback.any():
            ax.plot(sig["t"][fallback], sig["command"][fallback, i], "x", color="k", label="fallback")
        _shade_blind(ax, sig)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title("Control inputs (limits dashed)")
    axes[1].set_xlabel("t [s]")
    return _save(fig, path)


def _barrier(result, path: Path) -> Path:
    sig = result.signals
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    for j in range(sig["h_true"].shape[1]):
        ax.plot(sig["t"], sig["h_true"][:, j], label=f"obstacle {j}")
    ax.axhline(0.0, color="r", ls="--", lw=0.8)
    _shade_blind(ax, sig)
    ax.set(xlabel="t [s]", ylabel="h [m^2]", title="Barrier against the true obstacles")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return _save(fig, path)


def _shade_blind(ax, sig: dict) -> None:
    """Shade the samples at which the controller was blind (it stood still or escaped on its last view)."""
    blind = sig["mode"] == Mode.BLIND
    if not blind.any():
        return
    edges = np.flatnonzero(np.diff(np.r_[0, blind.astype(int), 0]))  # starts and ends of the blind stretches
    t = np.r_[sig["t"], sig["t"][-1] + (sig["t"][-1] - sig["t"][-2] if len(sig["t"]) > 1 else 0.0)]
    for k, (first, end) in enumerate(edges.reshape(-1, 2)):
        ax.axvspan(t[first], t[end], color="tab:red", alpha=0.15, lw=0, label="blind (sensor)" if k == 0 else None)


def _estimates(result, path: Path) -> Path:
    """Published tracks against the true obstacles: x, y, radius and speed over time."""
    from drake_mpccbf.truth import true_obstacles

    s, sig = result.scenario, result.signals
    stamps, estimates = sig["estimate_stamp"], sig["estimates"]
    truth = [true_obstacles(s.obstacles, float(t)) for t in stamps]
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 7.2), sharex=True)
    labels = ["x [m]", "y [m]", "radius [m]", "speed [m/s]"]
    for j in range(len(s.obstacles)):
        centres = np.array([frame.centres()[j] for frame in truth]).reshape(-1, 2)
        speed = np.full(len(stamps), np.linalg.norm(s.obstacles[j].velocity))
        for ax, values in zip(
            axes, [centres[:, 0], centres[:, 1], np.full(len(stamps), s.obstacles[j].radius), speed], strict=True
        ):
            ax.plot(stamps, values, "-", color="k", lw=1, alpha=0.6, label="truth" if j == 0 else None)
    flat = estimates.reshape(-1, estimates.shape[-1])
    times = np.repeat(stamps, estimates.shape[1])
    confirmed = flat[:, 6] > 0.5
    flat, times = flat[confirmed], times[confirmed]
    values = [flat[:, 0], flat[:, 1], flat[:, 2], np.linalg.norm(flat[:, 3:5], axis=1)]
    for ax, value, label in zip(axes, values, labels, strict=True):
        ax.plot(times, value, ".", ms=2, color="tab:orange", label="confirmed tracks" if label == "x [m]" else None)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    e = result.summary.estimator
    position = (e.position_rmse_m if e else None) or float("nan")
    velocity = (e.velocity_rmse_mps if e else None) or float("nan")
    axes[0].set_title(
        f"LiDAR estimates vs truth: position RMSE {position:.3f} m, velocity RMSE {velocity:.3f} m/s",
        fontsize=9,
    )
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)
