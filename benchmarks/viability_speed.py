"""What the viability barrier costs per control step, against the distance barrier, in one run.

python benchmarks/viability_speed.py [--scenarios 20] [--out docs/results/viability/speed.json]

1. The kernel query alone: V and dV/dz of one obstacle over a whole horizon (N + 1 poses), vectorised.
2. The closed loop: ``fast`` campaign scenarios (oracle), the MPC-CBF with each barrier, the solver forced to
   run every step (``accept_feasible_reference: false``, so every step is a step where the solver runs):
   the solver's own time and the whole control step (``SafePolicy.step``: radii, proposal, safety check,
   fallback), medians and p95 over all steps, and their ratios. Each barrier drives its own closed loop, so
   the two sets of steps differ (the viability barrier's runs are shorter and meet the obstacles earlier).
3. The same states: the viability barrier's closed-loop poses (the states its controller meets), solved by both
   programs in turn, each warm-started from its own previous plan as in closed loop: the ratio of the solver's
   time on identical inputs.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import time
from pathlib import Path

import numpy as np

from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.policy import keep_out_radii, make_mpc_problem, make_policy
from drake_mpccbf.mpc.problem import shifted_plan
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.simulation import simulate
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.campaign import campaign_scenario
from drake_mpccbf.viability.kernel import load_tables, spec_for, viability_values


def query_us(horizon: int, calls: int = 5000) -> float:
    """Median time of one horizon's query [us]."""
    scenario = load_scenario("paper-dynamic")
    tables = load_tables(spec_for(scenario.robot, scenario.controller.dt))
    rng = np.random.default_rng(0)
    z = np.column_stack([rng.uniform(0, 1, horizon + 1), rng.uniform(0, 1, horizon + 1), np.zeros(horizon + 1)])
    centres = np.tile([[1.5, 1.5]], (horizon + 1, 1, 1)) + 0.01 * np.arange(horizon + 1)[:, None, None]
    velocities, radii = np.array([[-0.07, -0.07]]), np.array([0.45])
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        viability_values(tables, z, centres, velocities, radii)
        times.append(time.perf_counter() - start)
    return float(1e6 * np.median(times))


def timed_policy(scenario, step_times: list[float]):
    policy = make_policy(scenario)
    step = policy.step

    def timed(*args, **kwargs):
        start = time.perf_counter()
        decision = step(*args, **kwargs)
        step_times.append(time.perf_counter() - start)
        return decision

    policy.step = timed
    return policy


def closed_loop(scenarios: int) -> dict:
    rows = {}
    for barrier in ("distance", "viability"):
        solve, step, outcomes = [], [], []
        for index in range(scenarios):
            scenario = campaign_scenario("fast", index, "oracle")
            controller = dc.replace(scenario.controller, barrier=barrier, accept_feasible_reference=False)
            scenario = dc.replace(scenario, controller=controller)
            result = simulate(scenario, policy=timed_policy(scenario, step))
            solve.extend(result.signals["solve_time_s"][np.isfinite(result.signals["solve_time_s"])])
            outcomes.append(result.summary.min_h >= 0)
        rows[barrier] = {
            "solver_ms": {"median": 1e3 * float(np.median(solve)), "p95": 1e3 * float(np.percentile(solve, 95))},
            "control_step_ms": {"median": 1e3 * float(np.median(step)), "p95": 1e3 * float(np.percentile(step, 95))},
            "steps": len(step),
            "runs_without_keep_out_entry": int(sum(outcomes)),
        }
    d, v = rows["distance"], rows["viability"]
    rows["ratio_viability_to_distance"] = {
        f"{what}_{stat}": v[what][stat] / d[what][stat]
        for what in ("solver_ms", "control_step_ms")
        for stat in ("median", "p95")
    }
    return rows


def same_states(scenarios: int) -> dict:
    """Solver times of both programs at the viability barrier's closed-loop poses (oracle obstacles)."""
    times = {"distance": [], "viability": []}
    for index in range(scenarios):
        scenario = campaign_scenario("fast", index, "oracle")
        controller = dc.replace(scenario.controller, barrier="viability", accept_feasible_reference=False)
        scenario = dc.replace(scenario, controller=controller)
        c = scenario.controller
        poses, stamps = (simulate(scenario).signals[key] for key in ("pose", "t"))
        for barrier in times:
            problem = make_mpc_problem(dc.replace(scenario, controller=dc.replace(c, barrier=barrier)))
            warm = None
            for z, t in zip(poses[:-1], stamps[:-1], strict=True):
                obstacles = true_obstacles(scenario.obstacles, t)
                radii = keep_out_radii(obstacles, c, obstacles.stamp)
                reference = scenario_reference(scenario, z, t, obstacles, radii)
                solution = problem.solve(z, reference, obstacles, radii, warm_start=warm)
                times[barrier].append(solution.solve_time_s)
                warm = shifted_plan(solution.states, solution.inputs, c.dt) if solution.success else None
    d, v = np.array(times["distance"]), np.array(times["viability"])
    return {
        "steps": len(d),
        "distance_ms": {"median": 1e3 * float(np.median(d)), "p95": 1e3 * float(np.percentile(d, 95))},
        "viability_ms": {"median": 1e3 * float(np.median(v)), "p95": 1e3 * float(np.percentile(v, 95))},
        "ratio_median": float(np.median(v) / np.median(d)),
        "ratio_p95": float(np.percentile(v, 95) / np.percentile(d, 95)),
        "median_of_per_step_ratios": float(np.median(v / d)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("docs/results/viability/speed.json"))
    args = parser.parse_args()
    report = {
        "query_us": {"N=8": query_us(8), "N=20": query_us(20)},
        "closed_loop": closed_loop(args.scenarios),
        "same_states": same_states(args.scenarios),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
