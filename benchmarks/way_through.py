"""Classify the failed runs of comparison.csv files: had their scenario a way through?

python benchmarks/way_through.py FOLDER [FOLDER ...] --out docs/results/plant/way-through.md [--workers 2]

For a campaign written before ``run_campaign`` searched its failures (``compare`` does it now): each failed
run's scenario is searched once (``campaign.way_through_of``). Writes the table per family, perception and
controller (success, no way through, controller failures, success and deadlocks among the passable runs) and
the scenarios found to have no way, beside their search's settings, to ``--out``.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses as dc
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.verification.campaign import scenario_of, way_through_of
from drake_mpccbf.verification.campaign_results import RunSpec


def _scenario_spec(row: dict) -> RunSpec:
    """The scenario's spec of a comparison.csv row (``campaign.scenario_of``)."""
    spec = RunSpec(row["family"], int(row["index"]), row["perception"], row["controller"], int(row["seed"]))
    return scenario_of(dc.replace(spec, overrides=ast.literal_eval(row["overrides"])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="compare output folders (comparison.csv)")
    parser.add_argument("--out", type=Path, required=True, help="the table to write (markdown)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    rows = [row for folder in args.folders for row in csv.DictReader(open(folder / "comparison.csv"))]
    failed = sorted({_scenario_spec(r) for r in rows if r["success"] != "True"}, key=str)
    with ProcessPoolExecutor(args.workers) as pool:
        searched = tqdm(pool.map(way_through_of, failed), total=len(failed), desc="way through")
        found = dict(zip(failed, searched, strict=True))
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["family"], row["perception"], row["controller"]), []).append(row)
    lines = [
        "| family | perception | controller | runs | success | collisions | no way through | controller failures "
        "| success among passable | deadlocks among passable |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (family, perception, controller), group in sorted(groups.items()):
        passable = [r for r in group if r["success"] == "True" or found[_scenario_spec(r)].found]
        failures = sum(r["success"] != "True" for r in passable)
        lines.append(
            f"| {family} | {perception} | {controller} | {len(group)} "
            f"| {sum(r['success'] == 'True' for r in group) / len(group):.3f} "
            f"| {sum(r['collision'] == 'True' for r in group)} | {len(group) - len(passable)} | {failures} "
            f"| {(len(passable) - failures) / len(passable) if passable else float('nan'):.3f} "
            f"| {sum(r['deadlock'] == 'True' for r in passable)} |"
        )
    blocked = [
        f"| {spec.family} | {spec.index} | {verdict.ended} | {verdict.peak_states} |"
        for spec, verdict in found.items()
        if not verdict.found
    ]
    arrivals = sorted(v.arrival_s for v in found.values() if v.found)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        f"# Which failed runs had a way through\n\n{results_header()}\n"
        f"{len(rows)} runs from {', '.join(str(f) for f in args.folders)}; {len(failed)} scenarios with a failed "
        f"run searched (`verification/way_through.py`), {len(blocked)} with no way found.\n\n"
        + "\n".join(lines)
        + "\n\n## Scenarios with no way found (after the coarse and the fine search)\n\n"
        + "| family | index | search ended | most states in a layer |\n|---|---|---|---|\n"
        + ("\n".join(blocked) if blocked else "| none | | | |")
        + "\n\n"
        + (
            f"Where a way was found it reached the goal after {arrivals[0]:.1f}-{arrivals[-1]:.1f} s "
            f"(median {arrivals[len(arrivals) // 2]:.1f} s) of the 40 s limit.\n"
            if arrivals
            else ""
        )
    )
    print(args.out.read_text())


if __name__ == "__main__":
    main()
