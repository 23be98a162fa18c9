"""The targeted search along the ridge dead ahead of a moving obstacle: does the fallback keep inside states safe?

    python benchmarks/kernel_ridge.py [--states 10000] [--out docs/results/viability/ridge.md]

For each shipped table set (the ideal box and the Burger's wheel-limit polygon) and each speed interval's ends and
middle above 0, ``--states`` states inside the proven kernel (V in [0, 0.05] m) on the ridge ahead of the obstacle
(``viability.build.ridge_states``) are rolled out for 40 s on the discrete plant (eq. (1), dt = 0.1 s, commands
held) under the kernel's escape policy, the fallback's (``viability.build.fallback_rollouts``). Each row counts the
rollouts that entered the keep-out circle and the deepest entry. The proof says none may; this is its check by
sampling. Writes the page and a JSON of the same numbers beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.viability.build import fallback_rollouts, ridge_states
from drake_mpccbf.viability.kernel import KernelTables, load_tables, spec_for

TABLE_SETS = {"box (ideal)": RobotLimits(), "polygon (Burger)": RobotLimits(wheel_speed_max=0.2097)}  # dt 0.1 s
DURATION_S = 40.0
BAND_M = 0.05


def search(tables: KernelTables, speed: float, *, states: int, seed: int) -> dict:
    """Entries into the keep-out circle under the fallback from ``states`` inside ridge states at one speed [m/s]."""
    ridge = ridge_states(tables, samples=states, seed=seed, speeds=np.array([speed]), band=(0.0, BAND_M))
    z, radii = ridge[:, :3], ridge[:, 3]
    velocity = np.column_stack([ridge[:, 4], np.zeros(len(ridge))])
    worst = fallback_rollouts(tables, z, velocity, radii, duration_s=DURATION_S)
    return {
        "speed_mps": speed,
        "states": len(ridge),
        "entries": int(np.sum(worst < 0.0)),
        "deepest_m": float(min(0.0, worst.min(initial=0.0))),
        "closest_m": float(worst.min(initial=np.inf)),
    }


def speeds_of(tables: KernelTables) -> list[float]:
    """Each speed interval's ends and middle, above 0 [m/s]."""
    edges = tables.spec.speeds
    middles = [0.5 * (a + b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return sorted(s for s in {*edges, *middles} if s > 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=10_000, help="inside ridge states per speed and table set")
    parser.add_argument("--out", default="docs/results/viability/ridge.md")
    args = parser.parse_args()
    out = Path(args.out)
    results = {}
    for label, limits in TABLE_SETS.items():
        tables = load_tables(spec_for(limits, 0.1))
        rows = []
        for i, speed in enumerate(speeds_of(tables)):
            started = time.perf_counter()
            rows.append(search(tables, speed, states=args.states, seed=i))
            print(f"{label} {speed:.2f} m/s: {rows[-1]} ({time.perf_counter() - started:.0f} s)", flush=True)
        results[label] = {"key": tables.spec.key(), "rows": rows}
    lines = [
        "# The ridge ahead of a moving obstacle: entries into the keep-out circle from inside the kernel",
        "",
        results_header(),
        f"Per table set and speed, up to {args.states} states inside the proven kernel (V in [0, {BAND_M}] m), 0-1 m "
        "ahead of the obstacle's keep-out circle and near its path, any heading, R in [0.25, 0.8] m; rolled out "
        f"{DURATION_S:.0f} s on eq. (1) (dt 0.1 s, commands held) under the kernel's escape policy (the fallback's), "
        "or until the obstacle has passed. *closest*: the smallest distance to the keep-out circle over all of them.",
        "",
        "| table set | speed [m/s] | states | entries | deepest [m] | closest [m] |",
        "|---|---|---|---|---|---|",
    ]
    for label, result in results.items():
        for row in result["rows"]:
            lines.append(
                f"| {label} | {row['speed_mps']:.3f} | {row['states']} | {row['entries']} "
                f"| {row['deepest_m']:.4f} | {row['closest_m']:.4f} |"
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
