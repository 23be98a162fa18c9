"""The one-step check on the TurtleBot3 Burger's plant, without and with each compensation.

python benchmarks/burger_verify.py [--samples 10000] [--out docs/results/plant/verify.json]

``verify``'s one-step check (no rollouts) of the paper scenarios for: the ideal plant (the reference); the
turtlebot3 plant under the shipped controller, then planning in the wheel-limit polygon, then predicting the
latency and the lag, then keeping the first step within the derived bound. On the turtlebot3 plant each sample
also draws the plant's hidden state (``invariance.sample_hidden_states``). Writes the reports and a table
(verify.md beside verify.json).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from drake_mpccbf.runs.folder import write_json
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.verification.invariance import verify_configuration
from drake_mpccbf.verification.invariance_report import KernelReport

POLYGON = ["robot.wheel_speed_max=0.2097"]
PREDICTED = ["controller.response.lag_s=0.1", "controller.response.latency_s=0.055"]
CONFIGURATIONS = {
    "ideal plant": [],
    "turtlebot3, shipped controller": ["plant.model=turtlebot3"],
    "turtlebot3, polygon": ["plant.model=turtlebot3", *POLYGON],
    "turtlebot3, polygon, predicted": ["plant.model=turtlebot3", *POLYGON, *PREDICTED],
    "turtlebot3, polygon, predicted, bounded": [
        "plant.model=turtlebot3",
        *POLYGON,
        *PREDICTED,
        "controller.response.bound_error=true",
    ],
    "the same, solver sqp": [
        "plant.model=turtlebot3",
        *POLYGON,
        *PREDICTED,
        "controller.response.bound_error=true",
        "controller.solver=sqp",
    ],
    "the same, wheels slipping 2 % (the bound knows it)": [
        "plant.model=turtlebot3",
        *POLYGON,
        *PREDICTED,
        "controller.response.bound_error=true",
        "plant.wheel_slip=[0.02, -0.02]",
    ],
}
SCENARIOS = ("paper-static", "paper-dynamic")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--out", type=Path, default=Path("docs/results/plant/verify.json"))
    args = parser.parse_args()
    reports, lines = {}, []
    lines += [
        "| configuration | scenario | samples | fallbacks | violations | when feasible | of which on V only |"
        " one-step infeasible | min margin on h [m²] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, overrides in CONFIGURATIONS.items():
        for scenario in SCENARIOS:
            started = time.perf_counter()
            r = verify_configuration(
                scenario,
                ["mismatch_study=true", *overrides],  # the configurations that model the plant wrongly are the point
                samples=args.samples,
                rollouts=0,
                rollout_s=1.0,
                seed=0,
                workers=2,
                progress=False,
            )
            reports[f"{name} / {scenario}"] = r.to_json()
            infeasible = r.kernel.one_step_infeasible_samples if isinstance(r.kernel, KernelReport) else "-"
            lines.append(
                f"| {name} | {scenario} | {r.samples} | {r.fallbacks} | {r.violations} | "
                f"{r.violations_when_feasible} | {r.violations - r.distance_violations} | {infeasible} | "
                f"{r.min_margin:.4f} |"
            )
            print(lines[-1], f"({time.perf_counter() - started:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, reports)
    title = "# `verify` on the Burger: the one-step check with the plant's hidden state"
    args.out.with_suffix(".md").write_text(f"{title}\n\n{results_header()}\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
