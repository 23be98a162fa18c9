"""Run the closed-loop target matrix and print a Markdown table.

python benchmarks/closed_loop_targets.py [--workers 2] [--out targets.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.verification.target_matrix import default_matrix, run_matrix


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="targets.json")
    args = parser.parse_args()
    results = run_matrix(default_matrix(), workers=args.workers)
    print(f"# Closed-loop target matrix\n\n{results_header()}")
    columns = ["scenario", "N", "theta0 [rad]", "reached", "t_goal [s]", "e_x [m]", "e_y [m]", "e_theta [rad]"]
    columns += ["min h", "fallbacks", "solve median/p95/max [ms]", "failures"]
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for r in results:
        c, s, e, st = r.case, r.summary, r.summary.final_error, r.summary.solve_time_ms
        t_goal = s.time_to_goal_s or float("nan")
        print(
            f"| {c.scenario} | {c.horizon} | {c.heading:+.3f} | {s.reached} | {t_goal:.1f} | "
            f"{e.x:.4f} | {e.y:.4f} | {e.theta:.4f} | {s.min_h:.4f} | {s.fallback_steps} | "
            f"{st.median:.1f}/{st.p95:.1f}/{st.max:.1f} | {'; '.join(r.failures) or '-'} |"
        )
    failed = sum(bool(r.failures) for r in results)
    for n in (8, 20):
        med = [r.summary.solve_time_ms.median for r in results if r.case.horizon == n]
        print(f"N = {n}: median of per-run median solve times {np.median(med):.1f} ms")
    print(f"{len(results) - failed}/{len(results)} cases meet every target")
    with open(args.out, "w") as f:
        json.dump([r.to_json() for r in results], f, indent=2)


if __name__ == "__main__":
    main()
