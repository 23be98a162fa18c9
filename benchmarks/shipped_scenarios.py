"""The Burger profile against the ideal robot on the shipped scenarios, at two goal tolerances.

python benchmarks/shipped_scenarios.py [--out docs/results/plant/shipped-scenarios.md]

Each run is ``simulate(load_scenario(NAME, robot=R, overrides=[f"perception={P}", f"goal_tolerance={T}"]))``, the
same run as ``drake-mpccbf simulate --scenario NAME --robot R --set perception=P --set goal_tolerance=T``. Judged
by ground truth: time to goal, keep-out entries (min h < 0), commands outside the wheel-limit polygon and
fallback steps of the Burger's run.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from drake_mpccbf.config.loading import load_scenario
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.simulation import simulate
from drake_mpccbf.viability.kernel import BeyondTablesWarning

SCENARIOS = ("paper-static", "paper-dynamic", "crowded")
TOLERANCES = (0.05, 0.15)


def _seconds(value: float | None) -> str:
    return "not reached" if value is None else f"{value:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/plant/shipped-scenarios.md"))
    args = parser.parse_args()
    warnings.simplefilter("ignore", BeyondTablesWarning)
    lines = []
    for name in SCENARIOS:
        for perception in ("oracle", "lidar"):
            times, burger = {}, None
            for tolerance in TOLERANCES:
                for robot in ("ideal", "burger"):
                    overrides = [f"perception={perception}", f"goal_tolerance={tolerance}"]
                    summary = simulate(load_scenario(name, robot=robot, overrides=overrides), name=name).summary
                    times[tolerance, robot] = summary.time_to_goal_s
                    if robot == "burger" and tolerance == TOLERANCES[0]:
                        burger = summary
                    print(name, perception, tolerance, robot, summary.reached, summary.time_to_goal_s, flush=True)
            cells = []
            for tolerance in TOLERANCES:
                ideal, slow = times[tolerance, "ideal"], times[tolerance, "burger"]
                ratio = f"{100 * (slow / ideal - 1):+.1f}%" if ideal and slow else "not reached"
                cells.append(f"{_seconds(ideal)} | {_seconds(slow)} | {ratio}")
            entries = int(burger.min_h is not None and burger.min_h < 0)
            lines.append(
                f"| {name} | {perception} | {' | '.join(cells)} | {entries}, "
                f"{burger.commands_outside_wheel_limits}, {burger.fallback_steps} |"
            )
    head = " | ".join(f"ideal, {t} [s] | Burger, {t} [s] | Burger / ideal" for t in TOLERANCES)
    args.out.write_text(
        "# The Burger profile on the shipped scenarios\n\n"
        + results_header()
        + "\nTime to goal by ground truth at goal tolerances 0.05 and 0.15 (the shipped one). The Burger profile turns"
        " in place within half the tolerance of the goal (`planner.turn_in_place`), keeps its approach speed at"
        " 0.05 m/s or more near the goal (`planner.approach_speed_min`) and passes movers behind"
        " (`planner.pass_behind_movers`); the ideal robot keeps the paper's law and the flow around obstacles where"
        " they are.\n\n"
        + f"| scenario | perception | {head} | Burger at 0.05: keep-out entries, commands outside the wheel limits, "
        "fallback steps |\n|---|---|---|---|---|---|---|---|---|\n" + "\n".join(lines) + "\n"
    )
    print(args.out.read_text())


if __name__ == "__main__":
    main()
