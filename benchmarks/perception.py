"""Safety and estimator accuracy with perception, with and without the robust margin.

    python benchmarks/perception.py [--workers 2]

Runs each scenario at LiDAR noise 0.01 and 0.03 m, with uncertainty_sigmas 0 (no robust
margin) and 3 (the default), and with oracle perception, and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

from drake_mpccbf.config import load_scenario
from drake_mpccbf.run_values import RunSummary
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.simulation import simulate

SCENARIOS = ("paper-static", "paper-dynamic", "crowded")


def run(case: tuple[str, tuple[str, ...]]) -> tuple[str, tuple[str, ...], RunSummary]:
    name, overrides = case
    return name, overrides, simulate(load_scenario(name, overrides=overrides), name=name).summary


def cases() -> list[tuple[str, tuple[str, ...]]]:
    out = []
    for name in SCENARIOS:
        out.append((name, ("perception=oracle",)))
        for noise in (0.01, 0.03):
            for sigmas in (0.0, 3.0):
                out.append((name, (f"lidar.noise_std={noise}", f"controller.uncertainty_sigmas={sigmas}")))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    todo = cases()
    results = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, result in enumerate(pool.map(run, todo), start=1):
            results.append(result)
            print(f"[{i}/{len(todo)}] {result[0]} {', '.join(result[1])}", file=sys.stderr, flush=True)
    print(f"# Perception: safety and estimator accuracy\n\n{results_header()}")
    print(
        "| scenario | settings | reached | t_goal [s] | min h [m^2] | min clearance [m] | fallbacks | "
        "pos RMSE [m] | radius err [m] | vel RMSE [m/s] | scan median/p95 [ms] |"
    )
    print("|" + "---|" * 11)
    for name, overrides, s in results:
        e = s.estimator

        def f(value: float | None) -> str:
            return "-" if value is None else f"{value:.4f}"

        timing = "-" if e is None else f"{e.time_per_scan_ms.median:.2f}/{e.time_per_scan_ms.p95:.2f}"
        errors = (
            "- | - | -" if e is None else " | ".join(map(f, (e.position_rmse_m, e.radius_error_m, e.velocity_rmse_mps)))
        )
        t_goal = s.time_to_goal_s or float("nan")
        print(
            f"| {name} | {', '.join(overrides)} | {s.reached} | {t_goal:.1f} | {s.min_h:.4f} | "
            f"{s.min_clearance_m:.4f} | {s.fallback_steps} | {errors} | {timing} |"
        )


if __name__ == "__main__":
    main()
