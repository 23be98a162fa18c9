"""How long the first control step takes that calls the solver, in a fresh process, after ``Navigator``'s build.

    python benchmarks/first_step.py [--out docs/results/first-step.md] [--repeats 3]

Each case runs in a new Python process: import the package, build a ``Navigator`` (timed: everything loaded or
compiled on first use belongs here), then step it from the scenario's start on the ideal plant (eq. (1)) with the
true obstacles (with the LiDAR: a simulated sweep per step, not timed) until the first step whose controller
called its solver (not a ``waiting`` step, not the feasible-reference shortcut), and time that step and every one
before it. Two caches: *warm* (the user's cache folder as it is) and *fresh install* (an empty
``$DRAKE_MPCCBF_CACHE``: the compiled kernel query is compiled again). The medians of ``--repeats`` processes are
written, with the results header.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from drake_mpccbf.runs.provenance import results_header

SOLVING = ["controller.accept_feasible_reference=false"]  # every step solves: the first step is a solving one
CASES = {
    "paper-static, IPOPT, viability": ("paper-static", SOLVING),
    "paper-static, sqp, viability": ("paper-static", [*SOLVING, "controller.solver=sqp"]),
    "paper-static, CBVF-QP": ("paper-static", [*SOLVING, "controller.kind=cbf_qp"]),
    "paper-static, Burger compensated": ("paper-static", [*SOLVING, "robot_profile=burger"]),
    "crowded, shipped (shortcut on)": ("crowded", []),
    "paper-static, LiDAR, Burger compensated": ("paper-static", ["perception=lidar", *SOLVING, "robot_profile=burger"]),
}

ONE_PROCESS = """
import json, sys, time
started = time.perf_counter()
from drake_mpccbf import Navigator, load_scenario
from drake_mpccbf.mpc.problem import REFERENCE_FEASIBLE
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.truth import true_obstacles
imported = time.perf_counter()
scenario = load_scenario(sys.argv[1], overrides=["perception=oracle", *sys.argv[2:]])
navigator = Navigator(scenario)
built = time.perf_counter()
z, dt, before = scenario.start.as_array(), scenario.controller.dt, [0.0]
walls, lidar = wall_segments(scenario.all_walls()), scenario.perception == "lidar"
for k in range(round(scenario.time_limit_s / dt)):
    truth = true_obstacles(scenario.obstacles, k * dt)
    seen = {"scan": simulate_scan(z, truth, walls, config=scenario.lidar, stamp=k * dt)} if lidar else {}
    tick = time.perf_counter()
    command, d = navigator.step(k * dt, z, **(seen or {"obstacles": truth}))
    step = time.perf_counter() - tick
    if d.mode in ("mpc", "qp") and d.solver_status not in ("", REFERENCE_FEASIBLE):
        break
    before.append(step)
    z = unicycle_step(z, command, dt)
print(json.dumps({"import_s": imported - started, "build_s": built - imported, "step": k, "step_s": step,
                  "solve_s": d.solve_time_s, "before_max_s": max(before)}))
"""


def one_process(name: str, overrides: list[str], *, cache: str | None) -> dict:
    """The timings of one fresh process (``ONE_PROCESS``); ``cache`` replaces the user's cache folder."""
    env = None if cache is None else {**os.environ, "DRAKE_MPCCBF_CACHE": cache}
    done = subprocess.run(
        [sys.executable, "-c", ONE_PROCESS, name, *overrides], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(done.stdout.splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/first-step.md"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for label, (name, overrides) in CASES.items():
        for cache in ("warm", "fresh install"):
            runs = []
            for repeat in range(args.repeats):
                print(f"{label}, {cache} cache, process {repeat + 1} of {args.repeats}", flush=True)
                with tempfile.TemporaryDirectory() as empty:
                    runs.append(one_process(name, overrides, cache=empty if cache == "fresh install" else None))
            median = {key: statistics.median(run[key] for run in runs) for key in runs[0]}
            rows.append((label, cache, median))
    lines = [
        "# The first solving step",
        "",
        results_header(),
        "Fresh processes, medians of "
        f"{args.repeats}. Build: `Navigator(scenario)` after the imports. First solving step: the first step whose",
        "controller called its solver (k: its sample), and its solve alone; before it: the slowest earlier step.",
        "",
        "| case | cache | import [s] | build [s] | first solving step k | its wall time [ms] | its solve [ms] | "
        "slowest step before it [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, cache, m in rows:
        lines.append(
            f"| {label} | {cache} | {m['import_s']:.2f} | {m['build_s']:.2f} | {m['step']:.0f} | "
            f"{1e3 * m['step_s']:.1f} | {1e3 * m['solve_s']:.1f} | {1e3 * m['before_max_s']:.1f} |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
