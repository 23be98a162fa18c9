"""How much the proven kernel gives away: of the states it calls outside, how many have an escape?

    python benchmarks/kernel_conservatism.py [--states 100] [--out docs/results/viability/conservatism.md]

For each shipped table set (the ideal box and the Burger's wheel-limit polygon) and each speed (table ends, and
0.225 m/s between two of them), ``--states`` states just outside the proven kernel (V in [-0.05, 0) m, R in
[0.25, 0.8] m, 0-1 m outside the keep-out circle, any heading, any obstacle heading) are searched for an escape on
the discrete plant: a beam search over the fallback's command grid, each command held 0.5 s, the ``BEAM`` sequences
with the largest clearance going on, for ``HORIZON_S`` (``verification.escape.joint_escape_exists``). An escape found
is a sequence that stays out that long: the state was viable, and the kernel's verdict conservative. Writes the page
and a JSON of the same numbers beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.verification.escape import joint_escape_exists
from drake_mpccbf.viability.kernel import KernelTables, load_tables, proven_pair_values, spec_for

TABLE_SETS = {"box (ideal)": RobotLimits(), "polygon (Burger)": RobotLimits(wheel_speed_max=0.2097)}  # dt 0.1 s
SPEEDS = (0.1, 0.2, 0.225, 0.25, 0.3, 0.4, 0.5)  # [m/s]
BAND_M = (-0.05, 0.0)
HORIZON_S, BEAM = 15.0, 150


def outside_states(tables: KernelTables, speed: float, *, states: int, seed: int) -> np.ndarray:
    """Up to ``states`` states (x, y, theta, R, obstacle heading) with the proven V in ``BAND_M``, the obstacle at
    the origin moving at ``speed`` [m/s]."""
    rng = np.random.default_rng(seed)
    found = [np.zeros((0, 5))]
    for _ in range(50):
        n = 20 * states
        R = rng.uniform(0.25, 0.8, n)
        distance, bearing = R + rng.uniform(0.0, 1.0, n), rng.uniform(-np.pi, np.pi, n)
        z = np.column_stack([distance * np.cos(bearing), distance * np.sin(bearing), rng.uniform(-np.pi, np.pi, n)])
        heading = rng.uniform(-np.pi, np.pi, n)
        velocity = speed * np.column_stack([np.cos(heading), np.sin(heading)])
        V = proven_pair_values(tables, z, np.zeros((n, 2)), velocity, R)
        keep = (V >= BAND_M[0]) & (V < BAND_M[1])
        found.append(np.column_stack([z, R, heading])[keep])
        if sum(len(f) for f in found) >= states:
            break
    return np.vstack(found)[:states]


def escapes(limits: RobotLimits, speed: float, cases: np.ndarray) -> int:
    """How many of the cases have an escape (``joint_escape_exists``)."""
    count = 0
    for x, y, theta, R, heading in cases:
        velocity = speed * np.array([np.cos(heading), np.sin(heading)])
        truth = SafetyContext(
            obstacles=ObstacleList(0.0, (Obstacle(np.zeros(2), 0.01, velocity),)),
            radii=np.array([R]),
            t=0.0,
            dt=0.1,
            gamma=0.2,
            limits=limits,
        )
        count += joint_escape_exists(truth, np.array([x, y, theta]), horizon_s=HORIZON_S, beam=BEAM)
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=100, help="outside states per speed and table set")
    parser.add_argument("--out", default="docs/results/viability/conservatism.md")
    args = parser.parse_args()
    out = Path(args.out)
    results = {}
    for label, limits in TABLE_SETS.items():
        tables = load_tables(spec_for(limits, 0.1))
        rows = []
        for i, speed in enumerate(SPEEDS):
            started = time.perf_counter()
            cases = outside_states(tables, speed, states=args.states, seed=i)
            rows.append({"speed_mps": speed, "states": len(cases), "escapes": escapes(limits, speed, cases)})
            print(f"{label} {speed:.3f} m/s: {rows[-1]} ({time.perf_counter() - started:.0f} s)", flush=True)
        results[label] = {"key": tables.spec.key(), "rows": rows}
    lines = [
        "# Conservatism of the proven kernel: states it calls outside that have an escape",
        "",
        results_header(),
        f"Per table set and speed, up to {args.states} states with the proven V in [{BAND_M[0]}, {BAND_M[1]}) m (just "
        "outside the kernel), R in [0.25, 0.8] m, 0-1 m outside the keep-out circle, any heading; searched for an "
        f"escape: a beam search ({BEAM} sequences, commands of the fallback's grid held 0.5 s) that stays out for "
        f"{HORIZON_S:.0f} s on eq. (1), dt 0.1 s. *escapes*: such a sequence was found (the state was viable).",
        "",
        "| table set | speed [m/s] | states | escapes | share |",
        "|---|---|---|---|---|",
    ]
    for label, result in results.items():
        for row in result["rows"]:
            share = row["escapes"] / max(row["states"], 1)
            lines.append(f"| {label} | {row['speed_mps']:.3f} | {row['states']} | {row['escapes']} | {share:.2f} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
