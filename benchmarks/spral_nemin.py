"""IPOPT's solve time against SPRAL's supernode amalgamation (``spral_nemin``), in one run.

    python benchmarks/spral_nemin.py [--values 32 16 8 4 1] [--repeats 2] [--out PAGE.md]

For each case (the solver sweep's closed loop, ``solver_sweep.sweep_scenario(N, M)``, every step solved, with
the distance or the viability barrier) the loop runs once per value of ``spral_nemin``, the values interleaved
and repeated, all in this process. Per run: the median and p95 of the per-step solve time, and the outcome
(reached, time to goal, fallback steps), so a value that changed the closed loop shows.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
from pathlib import Path

import numpy as np

from drake_mpccbf.mpc import nlp
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.simulation import simulate
from drake_mpccbf.verification.solver_sweep import sweep_scenario

CASES = ((8, 1, "distance"), (20, 1, "distance"), (50, 20, "distance"), (8, 5, "viability"), (20, 5, "viability"))


def run(horizon: int, obstacles: int, barrier: str, nemin: int) -> dict:
    """One closed loop of the sweep's scenario with ``spral_nemin`` = nemin: solve times [ms] and outcome."""
    scenario = sweep_scenario(horizon, obstacles)
    scenario = dc.replace(scenario, controller=dc.replace(scenario.controller, barrier=barrier))
    nlp.SPRAL_SETTINGS["spral_nemin"] = nemin
    summary = simulate(scenario).summary
    return {
        "median": summary.solve_time_ms.median,
        "p95": summary.solve_time_ms.p95,
        "outcome": (summary.reached, summary.time_to_goal_s, summary.fallback_steps),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--values", type=int, nargs="+", default=[32, 16, 8, 4, 1])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("docs/results/performance/spral-nemin.md"))
    args = parser.parse_args()
    shipped = nlp.SPRAL_SETTINGS["spral_nemin"]
    simulate(sweep_scenario(8, 1))  # load and compile everything once
    lines = [
        "# IPOPT's solve time against SPRAL's spral_nemin\n\n",
        results_header(),
        f"\nThe solver sweep's closed loops, every step solved; shipped value {shipped} (SPRAL's default 32). "
        f"Median over {args.repeats} interleaved repetitions of each run's median and p95 solve time [ms]; the "
        "outcome is (reached, time to goal [s], fallback steps).\n\n",
        "| N | M | barrier | " + " | ".join(f"nemin {v}" for v in args.values) + " | outcomes equal |\n",
        "|---|---|---|" + "---|" * len(args.values) + "---|\n",
    ]
    for horizon, obstacles, barrier in CASES:
        runs = {v: [] for v in args.values}
        for _ in range(args.repeats):
            for value in args.values:
                runs[value].append(run(horizon, obstacles, barrier, value))
        cells = []
        for value in args.values:
            median = float(np.median([r["median"] for r in runs[value]]))
            p95 = float(np.median([r["p95"] for r in runs[value]]))
            cells.append(f"{median:.2f} / {p95:.2f}")
        outcomes = {r["outcome"] for rs in runs.values() for r in rs}
        lines.append(f"| {horizon} | {obstacles} | {barrier} | " + " | ".join(cells) + f" | {len(outcomes) == 1} |\n")
        print(lines[-1], end="", flush=True)
    nlp.SPRAL_SETTINGS["spral_nemin"] = shipped
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
