"""What the figures, animation, replay and report cost: `simulate` with them against without.

Runs the paper-dynamic scenario (LiDAR) `--repeats` times each way, interleaved, in one process, and prints
the median wall-clock times, their ratio and the replay's size. Usage: python benchmarks/run_outputs.py
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from drake_mpccbf.config import load_scenario
from drake_mpccbf.runs.folder import write_run_folder
from drake_mpccbf.simulation import simulate


def timed_run(name: str, figures: bool, out: Path) -> float:
    start = time.perf_counter()
    write_run_folder(simulate(load_scenario(name), name=name), out, figures=figures)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-dynamic")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    times = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for figures in (False, True):
                times[figures].append(timed_run(args.scenario, figures, Path(tmp) / f"{figures}-{i}"))
        replay_mb = (Path(tmp) / "True-0" / "replay.html").stat().st_size / 1e6
        gif_mb = (Path(tmp) / "True-0" / "animation.gif").stat().st_size / 1e6
    without, with_ = statistics.median(times[False]), statistics.median(times[True])
    print(
        f"{args.scenario}: median of {args.repeats}: without outputs {without:.2f} s, with {with_:.2f} s, "
        f"ratio {with_ / without:.2f} (target <= 2); replay.html {replay_mb:.1f} MB (target <= 20), "
        f"animation.gif {gif_mb:.2f} MB"
    )


if __name__ == "__main__":
    main()
