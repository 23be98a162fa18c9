"""What the robot's computer does in each control period on the Burger profile, by part, on the shipped scenarios.

    python benchmarks/step_time.py [--out docs/results/step-time.md] [--repeats 3]

Each repetition simulates paper-static, paper-dynamic and crowded on the Burger profile with the LiDAR
(``simulate``: the closed loop with the Burger's plant and sweeping sensor) and pools every control period after the
first that solved. A period's work is the controller's sample (the planner, the solve, the check and any fallback)
and the estimator's updates in it (``runs.metrics.step_work_s``). Drake's own part, the framework's event handling
and port evaluation for those systems, is measured apart: the same scenarios driven through ``Navigator`` from an
outside loop (the ideal robot's plant and sensor, a sweep every ``lidar.period``), each step's wall time less the
controller's sample and the estimator's update in it. Every figure is the median over the repetitions of that
repetition's percentile. Each repetition also runs the closed loops without the first-rows certificate
(``mpc/first_step.py``: every step IPOPT alone), back to back.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

from drake_mpccbf import Navigator, load_scenario
from drake_mpccbf.mpc.first_step import FirstRowsCertificate
from drake_mpccbf.navigator import NO_SCAN
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.runs.metrics import after_first_solve, step_work_s
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.simulation import simulate
from drake_mpccbf.truth import true_obstacles

SCENARIOS = ("paper-static", "paper-dynamic", "crowded")
OVERRIDES = ["perception=lidar"]
PERCENTILES = (50, 99, 99.9, 100)


def closed_loop_parts(name: str) -> dict[str, np.ndarray]:
    """One Burger run's periods after the first solving one: each part's time per period [s]."""
    signals = simulate(load_scenario(name, robot="burger", overrides=OVERRIDES)).signals
    after = slice(after_first_solve(signals), len(signals["t"]) - 1)  # the last row decides nothing
    step, plan, solve = (signals[key][after] for key in ("step_time_s", "plan_time_s", "solve_time_s"))
    whole = step_work_s(signals)[after]
    return {
        "whole period": whole,
        "controller's sample": step,
        "planner": plan,
        "solve": solve,
        "check, fallback, the rest of the policy": step - plan - solve,
        "estimator": whole - step,
    }


def framework_overhead(name: str) -> np.ndarray:
    """Per ``Navigator`` step after the first solving one [s]: its wall time less the controller's sample and the
    estimator's update of a scan handed over in it. The ideal robot's profile: the outside loop's plant is eq. (1)
    and its sweeps are the ideal sensor's; the framework's share does not depend on the profile."""
    scenario = load_scenario(name, overrides=OVERRIDES)
    navigator, walls, dt = Navigator(scenario), wall_segments(scenario.all_walls()), scenario.controller.dt
    every = round(scenario.lidar.period / dt)
    z, scan, overhead, solved = scenario.start.as_array(), NO_SCAN, [], False
    for k in range(round(scenario.time_limit_s / dt)):
        t = k * dt
        tick = time.perf_counter()
        command, d = navigator.step(t, z, scan=scan)
        wall = time.perf_counter() - tick
        estimated = navigator.estimator_diagnostics.processing_time_s if np.isfinite(scan.stamp) else 0.0
        if solved:
            overhead.append(wall - d.step_time_s - estimated)
        solved = solved or bool(np.isfinite(d.solve_time_s))
        # A sweep taken now is handed over at the next sample, as inside the Diagram.
        truth = true_obstacles(scenario.obstacles, t)
        scan = simulate_scan(z, truth, walls, config=scenario.lidar, stamp=t) if k % every == 0 else NO_SCAN
        z = unicycle_step(z, command, dt)
        if np.hypot(*(z[:2] - scenario.goal.as_array()[:2])) < scenario.goal_tolerance / 2:
            break
    return np.array(overhead)


@contextlib.contextmanager
def certificate(on: bool):
    """The first-rows certificate as shipped, or (``on`` False) proving nothing: every step solved by IPOPT."""
    if on:
        yield
        return
    proven = FirstRowsCertificate.excludes_every_command
    FirstRowsCertificate.excludes_every_command = lambda *args: False
    try:
        yield
    finally:
        FirstRowsCertificate.excludes_every_command = proven


def percentiles_ms(seconds: np.ndarray) -> list[float]:
    return [float(1e3 * np.percentile(seconds, q)) for q in PERCENTILES]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/step-time.md"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # the runs' sensor warnings: not what is measured here
    variants = {"shipped": True, "without the first-rows certificate": False}
    by_part: dict[str, dict[str, list[list[float]]]] = {variant: {} for variant in variants}
    overheads, periods = [], 0
    for repeat in range(args.repeats):
        for variant, on in variants.items():
            pooled: dict[str, list[np.ndarray]] = {}
            for name in SCENARIOS:
                print(f"repetition {repeat + 1} of {args.repeats}: {name}, closed loop, {variant}", flush=True)
                with certificate(on):
                    for part, values in closed_loop_parts(name).items():
                        pooled.setdefault(part, []).append(values)
            for part, values in pooled.items():
                by_part[variant].setdefault(part, []).append(percentiles_ms(np.concatenate(values)))
            periods = len(np.concatenate(pooled["whole period"]))
        print(f"repetition {repeat + 1} of {args.repeats}: Navigator", flush=True)
        overheads.append(percentiles_ms(np.concatenate([framework_overhead(name) for name in SCENARIOS])))
    by_part["shipped"]["Drake's framework (Navigator)"] = overheads

    lines = [
        "# The whole control step on the Burger profile",
        "",
        results_header(),
        f"{', '.join(SCENARIOS)} on the Burger profile with the LiDAR: the {periods} control periods of a repetition",
        "after the first that solved, pooled. Each figure is the median over "
        f"{args.repeats} repetitions of that repetition's percentile [ms].",
    ]
    for variant, parts in by_part.items():
        lines += ["", f"**{variant}**", "", "| part | p50 | p99 | p99.9 | max |", "|---|---|---|---|---|"]
        for part, rows in parts.items():
            medians = [statistics.median(row[i] for row in rows) for i in range(len(PERCENTILES))]
            lines.append(f"| {part} | " + " | ".join(f"{value:.2f}" for value in medians) + " |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
