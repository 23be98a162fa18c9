"""What the proven kernel's grid buys: the share of states it calls inside, per grid, speed interval and holds.

    python benchmarks/kernel_resolution.py [--samples 200000] [--out docs/results/viability/resolution.md]

Builds one table (``viability.discrete.discrete_kernel``, the ideal robot's input box, dt = 0.1 s) per variant
of the shipped spec (``kernel.spec_for``) and reads its cell values at the same random states: the robot 0-1 m
outside a keep-out circle of radius R in [0.25, 0.8] m, any heading. *inside*: the share with W(cell) >= R. A
proof that gave nothing away would reach the share of viable states; the rows show how fast each knob gets there,
and what it costs in build time (the stored file grows with the cells). Writes the page and a JSON beside it.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import time
from pathlib import Path

import numpy as np

from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.viability.build import theta_edges
from drake_mpccbf.viability.discrete import discrete_kernel
from drake_mpccbf.viability.kernel import KernelSpec, input_grid, spec_for

SHIPPED = spec_for(RobotLimits(), 0.1)
VARIANTS = {  # name: the spec's fields changed
    "shipped (5 cm, 5 deg, holds 1/4/8)": {},
    "box 2 m (5 cm)": {"box": 2.0, "shape": (81, 81, 72)},
    "cells 2.5 cm (box 2 m)": {"box": 2.0, "shape": (161, 161, 72)},
    "cells 2 cm (box 2 m)": {"box": 2.0, "shape": (201, 201, 72)},
    "cells 1.25 cm (box 2 m)": {"box": 2.0, "shape": (321, 321, 72)},
    "headings 2.5 deg": {"shape": (121, 121, 144)},
    "commands 9 x 17": {"input_grid": (9, 17)},
    "holds 1/4/8/16": {"holds": (1, 4, 8, 16)},
    "cells 2.5 cm, holds 1/4/8/16": {"box": 2.0, "shape": (161, 161, 72), "holds": (1, 4, 8, 16)},
}
INTERVALS = ((0.2, 0.25), (0.2, 0.225), (0.45, 0.5))  # [m/s]: a shipped table's, half of it, the top one's


def states(samples: int, *, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Relative states (samples, 3) in the obstacle's frame, 0-1 m outside keep-out radii (samples,) [m]."""
    rng = np.random.default_rng(seed)
    R = rng.uniform(0.25, 0.8, samples)
    distance, bearing = R + rng.uniform(0.0, 1.0, samples), rng.uniform(-np.pi, np.pi, samples)
    z = np.column_stack([distance * np.cos(bearing), distance * np.sin(bearing), rng.uniform(0, 2 * np.pi, samples)])
    return z, R


def inside_share(spec: KernelSpec, interval: tuple[float, float], z: np.ndarray, R: np.ndarray) -> tuple[float, float]:
    """The share of states whose cell's W >= R, and the build's seconds."""
    nx, ny, nt = spec.shape
    x, y = np.linspace(-spec.box, spec.box, nx), np.linspace(-spec.box, spec.box, ny)
    started = time.perf_counter()
    W, _, _ = discrete_kernel(
        x, y, theta_edges(spec), input_grid(spec), holds=spec.holds, dt=spec.dt, speed_range=interval
    )
    seconds = time.perf_counter() - started
    i = np.floor((z[:, 0] - x[0]) / (x[1] - x[0])).astype(int)
    j = np.floor((z[:, 1] - y[0]) / (y[1] - y[0])).astype(int)
    k = np.floor(z[:, 2] / (2 * np.pi / nt)).astype(int) % nt
    return float(np.mean(W[i, j, k] >= R)), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200_000)
    parser.add_argument("--out", default="docs/results/viability/resolution.md")
    args = parser.parse_args()
    z, R = states(args.samples)
    rows = []
    for name, change in VARIANTS.items():
        spec = dc.replace(SHIPPED, **change)
        cells = (spec.shape[0] - 1) * (spec.shape[1] - 1) * spec.shape[2]
        row = {"variant": name, "cells_per_table": cells, "inside": [], "build_s": []}
        for interval in INTERVALS:
            share, seconds = inside_share(spec, interval, z, R)
            row["inside"].append(share)
            row["build_s"].append(seconds)
        print(row, flush=True)
        rows.append(row)
    out = Path(args.out)
    lines = [
        "# What the proven kernel's grid buys",
        "",
        results_header(),
        f"One table per variant of the shipped spec (ideal input box, dt 0.1 s), read at {args.samples:,} states 0-1 m "
        "outside a keep-out circle of radius R in [0.25, 0.8] m, any heading: the share with W(cell) >= R "
        "(inside the proven kernel), per speed interval, and the table's build time.",
        "",
        "| variant | cells per table | "
        + " | ".join(f"inside, s in [{lo}, {hi}] m/s" for lo, hi in INTERVALS)
        + " | build [s] |",
        "|---|---|" + "---|" * len(INTERVALS) + "---|",
    ]
    for row in rows:
        shares = " | ".join(f"{s:.4f}" for s in row["inside"])
        build = "/".join(f"{s:.0f}" for s in row["build_s"])
        lines.append(f"| {row['variant']} | {row['cells_per_table']:,} | {shares} | {build} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps({"intervals": INTERVALS, "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
