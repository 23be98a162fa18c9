"""The LiDAR dies mid-run: does the blind robot keep out of every keep-out circle, by ground truth?

    python benchmarks/dead_lidar.py [--out docs/results/sensor-faults] [--workers 2]

paper-dynamic and crowded, in the open and in their rooms, with the LiDAR dead at 1, 2, 4 and 8 s
(``lidar.fail_after_s``), for 60 s (crowded: 90 s). Three variants, each beside the others:

- *shipped*: the estimates' keep-out grows with their age, and the blind escape is on;
- *keep-out at the stamp*: the keep-out held at the estimate's stamp (no growth with age);
- *escape off*: ``sensor_health.blind_escape_s: 0``, the blind robot never moves.

``min h`` and the body gap are against the true obstacles, so a mover walking into a standing robot counts.
Writes ``dead_lidar.json`` and ``dead_lidar.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drake_mpccbf.runs.provenance import results_header

SCENARIOS = ("paper-dynamic", "crowded", "paper-dynamic-walled", "crowded-walled")
FAILS_S = (1.0, 2.0, 4.0, 8.0)
VARIANTS = {"shipped": [], "keep-out at the stamp": [], "escape off": ["sensor_health.blind_escape_s=0"]}


@contextlib.contextmanager
def keep_out_at_the_stamp():
    """Every keep-out radius (the controller's, the planner's, the blind escape's) taken at each estimate's stamp,
    not grown with its age."""
    from drake_mpccbf.port_values import ObstacleList

    grown = ObstacleList.keep_out_radii

    def at_the_stamp(self, safety_margin, uncertainty_sigmas=0.0, *, at):
        return grown(self, safety_margin, uncertainty_sigmas, at=np.minimum(at, self.stamp))

    ObstacleList.keep_out_radii = at_the_stamp
    try:
        yield
    finally:
        ObstacleList.keep_out_radii = grown


def run(case: tuple[str, float, str]) -> dict:
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.simulation import simulate

    name, fail, variant = case
    warnings.simplefilter("ignore")
    limit = 90.0 if name.startswith("crowded") else 60.0
    scenario = load_scenario(
        name, overrides=[f"lidar.fail_after_s={fail}", f"time_limit_s={limit}", *VARIANTS[variant]]
    )
    start = time.perf_counter()
    with keep_out_at_the_stamp() if variant == "keep-out at the stamp" else contextlib.nullcontext():
        result = simulate(scenario, name=name)
    s, mode = result.summary, result.signals["mode"]
    return {
        "scenario": name,
        "dead_at_s": fail,
        "variant": variant,
        "min_h": s.min_h,
        "min_body_gap_m": s.min_body_gap_m,
        "collided": s.collided,
        "entered": bool(s.min_h < 0),
        "own_motion_entries": s.keep_out_entries_by_own_motion,
        "blind_steps": s.blind_steps,
        "moving_blind_steps": int(((mode == "blind") & (abs(result.signals["command"][:, 0]) > 0)).sum()),
        "wall_s": round(time.perf_counter() - start, 1),
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| scenario | dead at | variant | min h [m²] | body gap [m] | keep-out entered | blind steps (moving) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        entered = "**yes**" if r["entered"] else "no"
        lines.append(
            f"| {r['scenario']} | {r['dead_at_s']:g} s | {r['variant']} | {r['min_h']:.3f} | "
            f"{r['min_body_gap_m']:.3f} | {entered} | {r['blind_steps']} ({r['moving_blind_steps']}) |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/sensor-faults"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    cases = [(name, fail, variant) for variant in VARIANTS for name in SCENARIOS for fail in FAILS_S]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = []
        for k, row in enumerate(pool.map(run, cases), 1):
            rows.append(row)
            print(
                f"[{k}/{len(cases)}] {row['scenario']} dead at {row['dead_at_s']:g} s, {row['variant']}: "
                f"min h {row['min_h']:.3f}",
                flush=True,
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "dead_lidar.json").write_text(json.dumps(rows, indent=1))
    entered = {v: sum(r["entered"] for r in rows if r["variant"] == v) for v in VARIANTS}
    summary = ", ".join(f"{v}: {n} of {len(SCENARIOS) * len(FAILS_S)}" for v, n in entered.items())
    page = (
        f"# The LiDAR dead mid-run\n\n{results_header()}- wall time: {time.perf_counter() - start:.0f} s\n\n"
        f"Runs that entered a keep-out circle (ground truth): {summary}.\n\n{table(rows)}\n"
    )
    (args.out / "dead_lidar.md").write_text(page)
    print(page)


if __name__ == "__main__":
    main()
