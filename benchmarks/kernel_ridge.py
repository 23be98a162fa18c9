"""The targeted search along the ridge dead ahead of a moving obstacle: does the fallback keep inside states safe?

    python benchmarks/kernel_ridge.py [--states 10000] [--out docs/results/viability/ridge.md]

For each shipped table set (the ideal box and the Burger's wheel-limit polygon) and each tabulated speed above 0,
``--states`` states inside the kernel (V in [eps + delta, eps + delta + 0.05] m) on the ridge ahead of the obstacle
(``viability.build.ridge_states``) are rolled out for 40 s on the discrete plant (eq. (1), dt = 0.1 s, commands
held) under two policies: the kernel's escape policy (the fallback's, one command held 0.5 s after the first) and
the one-step greedy policy (the largest V one step later). Each row counts the rollouts that entered the keep-out
circle and the deepest entry. Writes the page and a JSON of the same numbers beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.viability.build import escape_rollouts, ridge_states
from drake_mpccbf.viability.kernel import ESCAPE_HOLD_STEPS, KernelTables, load_tables, spec_for

TABLE_SETS = {"box (ideal)": RobotLimits(), "polygon (Burger)": RobotLimits(wheel_speed_max=0.2097)}  # dt 0.1 s
POLICIES = {"escape": ESCAPE_HOLD_STEPS, "greedy": 0}
DURATION_S = 40.0
BAND_M = 0.05


def search(tables: KernelTables, speed: float, *, states: int, seed: int) -> dict:
    """Entries into the keep-out circle per policy from ``states`` inside ridge states at one speed [m/s]."""
    inside = tables.inside_margin
    ridge = ridge_states(tables, samples=states, seed=seed, speeds=np.array([speed]), band=(inside, inside + BAND_M))
    z, radii = ridge[:, :3], ridge[:, 3]
    velocity = np.column_stack([ridge[:, 4], np.zeros(len(ridge))])
    row = {"speed_mps": speed, "states": len(ridge)}
    for name, hold in POLICIES.items():
        worst = escape_rollouts(
            tables, z, np.zeros((len(z), 2)), velocity, radii, duration_s=DURATION_S, hold_steps=hold
        )
        row[name] = {"entries": int(np.sum(worst < 0.0)), "deepest_m": float(min(0.0, worst.min()))}
    return row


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
        for i, speed in enumerate(s for s in tables.spec.speeds if s > 0):
            started = time.perf_counter()
            rows.append(search(tables, speed, states=args.states, seed=i))
            print(f"{label} {speed:.2f} m/s: {rows[-1]} ({time.perf_counter() - started:.0f} s)", flush=True)
        results[label] = {"inside_margin_m": tables.inside_margin, "rows": rows}
    lines = [
        "# The ridge ahead of a moving obstacle: entries into the keep-out circle from inside the kernel",
        "",
        results_header(),
        f"Per table set and speed, {args.states} states inside the kernel (V in [eps + delta, eps + delta + "
        f"{BAND_M}] m), 0-1 m ahead of the obstacle's keep-out circle and near its path, any heading, R in "
        f"[0.25, 0.8] m; rolled out {DURATION_S:.0f} s on eq. (1) (dt 0.1 s, commands held), or until the obstacle "
        "has passed. *escape*: the kernel's escape policy, the fallback's; *greedy*: the largest V one step later.",
        "",
        "| table set | eps + delta [m] | speed [m/s] | states | escape: entries | escape: deepest [m] "
        "| greedy: entries | greedy: deepest [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, result in results.items():
        for row in result["rows"]:
            lines.append(
                f"| {label} | {result['inside_margin_m']:.4f} | {row['speed_mps']:.2f} | {row['states']} "
                f"| {row['escape']['entries']} | {row['escape']['deepest_m']:.4f} "
                f"| {row['greedy']['entries']} | {row['greedy']['deepest_m']:.4f} |"
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
