"""Snapshot the package's behaviour, and compare two snapshots with timing fields left out.

For a change that must not change behaviour (a move of files, a refactor): snapshot before and after, then
compare. A snapshot holds the summaries and signals of the shipped paper scenarios and crowded (LiDAR and
oracle, with and without a room, on the ideal plant and on the Burger profile, ``--robot burger``), the
closed-loop target matrix, ``verify`` at its defaults and a small ``compare`` campaign; about 4 minutes on
2 cores. To snapshot an older commit, check it out with
``git worktree add /tmp/base REV`` and run this file with ``PYTHONPATH=/tmp/base``.

python benchmarks/behaviour_snapshot.py snapshot OUT
python benchmarks/behaviour_snapshot.py compare BEFORE AFTER     # exit 1 on any difference
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from drake_mpccbf.cli import main as cli
from drake_mpccbf.verification.target_matrix import default_matrix, run_matrix

SCENARIOS = ("paper-static", "paper-dynamic", "crowded", "paper-dynamic-walled")
BURGER_SCENARIOS = ("paper-static", "paper-dynamic", "crowded")  # with --robot burger
TIMING = ("time_ms", "time_per_scan", "solve_time", "estimator_time")  # wall-clock fields differ


def snapshot(out: Path) -> None:
    for name in SCENARIOS:
        for perception in ("lidar", "oracle"):
            print(f"simulate {name} ({perception})", flush=True)
            cli(
                ["simulate", "--scenario", name, "--set", f"perception={perception}", "--no-figures", "--quiet"]
                + ["--out", str(out / f"sim-{name}-{perception}")]
            )
    burger = ["--robot", "burger"]
    for name in BURGER_SCENARIOS:
        for perception in ("lidar", "oracle"):
            print(f"simulate {name} ({perception}, Burger compensated)", flush=True)
            cli(
                ["simulate", "--scenario", name, "--set", f"perception={perception}", *burger, "--no-figures"]
                + ["--quiet", "--out", str(out / f"burger-{name}-{perception}")]
            )
    print("compare (6 runs per family and perception mode)", flush=True)
    cli(["compare", "--out", str(out / "compare"), "--scenarios-per-family", "6", "--quiet"])
    print("target matrix", flush=True)
    targets = [_as_json(result) for result in run_matrix(default_matrix(), workers=2)]
    (out / "targets.json").write_text(json.dumps(targets, indent=1))
    print("verify", flush=True)
    cli(["verify", "--out", str(out / "verify"), "--quiet"])


def _as_json(result) -> dict:
    """A target result as JSON data: its ``to_json()``; an older checkout's is a dict already."""
    return result.to_json() if hasattr(result, "to_json") else result


def _untimed(value):
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if not any(s in k for s in TIMING)}
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def compare(before: Path, after: Path) -> list[str]:
    """What differs between two snapshots, timing fields left out (empty: identical)."""
    differences = []
    for path in sorted(before.rglob("*.json")):
        other = after / path.relative_to(before)
        if _untimed(json.loads(path.read_text())) != _untimed(json.loads(other.read_text())):
            differences.append(str(path.relative_to(before)))
    for path in sorted(before.rglob("signals.npz")):
        a, b = np.load(path), np.load(after / path.relative_to(before))
        for key in set(a) | set(b):
            same = key in a and key in b and np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f")
            if not same and not any(s in key for s in TIMING):
                differences.append(f"{path.relative_to(before)}: {key}")
    rows = [
        [_untimed(row) for row in csv.DictReader((root / "compare" / "comparison.csv").open())]
        for root in (before, after)
    ]
    if rows[0] != rows[1]:
        differences.append("compare/comparison.csv")
    return differences


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True)
    verbs.add_parser("snapshot").add_argument("out", type=Path)
    pair = verbs.add_parser("compare")
    pair.add_argument("before", type=Path)
    pair.add_argument("after", type=Path)
    args = parser.parse_args()
    if args.verb == "snapshot":
        snapshot(args.out)
        return 0
    differences = compare(args.before, args.after)
    print("\n".join(differences) or "identical, timing fields left out")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
