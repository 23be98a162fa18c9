"""The viability kernel drawn: slices of the proven V at several relative headings and obstacle speeds."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_mpccbf.viability.kernel import KernelTables, proven_pair_values  # noqa: E402

HEADINGS = (0.0, np.pi / 2, np.pi)  # robot heading relative to the obstacle's velocity [rad]


def plot_kernel_slices(
    tables: KernelTables, path: Path, *, radius: float = 0.45, speeds: tuple[float, ...] = (0.0, 0.2, 0.3, 0.4)
) -> Path:
    """kernel_slices.png: the proven V on the (x, y) plane of the obstacle's frame (obstacle at the origin,
    moving along +x), one panel per speed and heading; V = 0 (the kernel's edge) in black, the distance
    barrier's zero level (the keep-out circle, radius R [m]) dashed."""
    speeds = [s for s in speeds if s <= tables.top_speed]
    half = min(2.0, tables.spec.box)
    x, y = np.meshgrid(np.linspace(-half, half, 161), np.linspace(-half, half, 161), indexing="ij")
    p = np.column_stack([x.ravel(), y.ravel()])
    fig, axes = plt.subplots(
        len(speeds), len(HEADINGS), figsize=(3.2 * len(HEADINGS) + 1.2, 3.0 * len(speeds)), layout="constrained"
    )
    axes = np.atleast_2d(axes)
    levels = np.linspace(-radius, 1.0, 15)
    for row, speed in enumerate(speeds):
        for col, heading in enumerate(HEADINGS):
            ax = axes[row, col]
            z = np.column_stack([p, np.full(len(p), heading)])
            velocity = np.tile([speed, 0.0], (len(p), 1))
            V = proven_pair_values(tables, z, np.zeros_like(p), velocity, np.full(len(p), radius))
            V = V.reshape(x.shape)
            filled = ax.contourf(x, y, np.clip(V, levels[0], levels[-1]), levels=levels, cmap="RdYlGn")
            ax.contour(x, y, V, levels=[0.0], colors="k", linewidths=1.5)
            ax.add_patch(plt.Circle((0, 0), radius, fill=False, ls="--", color="k", lw=1.0))
            corner = np.array([-half + 0.5, half - 0.5])
            ax.arrow(*corner, *(0.3 * np.array([np.cos(heading), np.sin(heading)])), width=0.05, color="tab:blue")
            ax.set(xlim=(-half, half), ylim=(-half, half), aspect="equal")
            ax.set_title(f"s = {speed:.2f} m/s, heading {np.degrees(heading):.0f}°", fontsize=9)
            if row == len(speeds) - 1:
                ax.set_xlabel("x [m] (obstacle moves +x)")
            if col == 0:
                ax.set_ylabel("y [m]")
    fig.colorbar(filled, ax=axes, shrink=0.6, label="proven V [m]")
    fig.suptitle(
        f"Proven viability kernel (V = 0, solid), keep-out circle (R = {radius} m, dashed); robot heading: blue arrow",
        fontsize=10,
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
