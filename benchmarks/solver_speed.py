"""Per-step solve time of every MPC-CBF solver mode beside its CasADi peers, in one run.

    pip install -e '.[bench]'
    python benchmarks/solver_speed.py [--horizons 8 20 50] [--obstacles 1 5 20] [--out docs/results/performance]

For every horizon N and obstacle count M, the closed loop of
``solver_sweep.sweep_scenario(N, M)`` runs once per implementation, all in
this process, one after the other (so machine noise hits them alike): the
package's modes (ipopt, snopt, sqp) and the CasADi peers of casadi_mpc.py,
each plugged into the same ``MpcCbfPolicy``, planner, check and fallback.
Per run: the cold first solve, the median, p95, p99 and max of the other
steps, and the outcome (reached, min h, fallbacks, worst DCBF margin). A run
is *safe* when it reaches the goal with h >= 0 at every sample and no
fallback (every proposed command passed the one-step DCBF check).

Also: how many times faster than real time the paper scenarios simulate
per mode (median of 3 runs; the sweep solves every step, the paper runs use
the scenario defaults, so the feasible-reference shortcut too, and IPOPT
once more with every step solved), and the cost of one CBF-QP baseline step. Writes solver_speed.json,
solver_speed.csv, tables.md and time_vs_horizon.png to --out.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses as dc
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from casadi_mpc import PEERS  # noqa: E402

from drake_mpccbf.config import load_scenario  # noqa: E402
from drake_mpccbf.control.policy import make_policy  # noqa: E402
from drake_mpccbf.control.safety_check import DCBF_TOLERANCE  # noqa: E402
from drake_mpccbf.runs.provenance import results_header  # noqa: E402
from drake_mpccbf.simulation import simulate  # noqa: E402
from drake_mpccbf.verification.solver_sweep import HORIZONS, OBSTACLE_COUNTS, sweep_scenario  # noqa: E402

DRAKE_MODES = ("ipopt", "snopt", "sqp")
IMPLEMENTATIONS = tuple(f"drake {m}" for m in DRAKE_MODES) + tuple(f"casadi {p}" for p in PEERS)


def run_closed_loop(scenario, implementation: str) -> dict:
    """One closed-loop run; timing statistics [ms] and outcome."""
    if implementation.startswith("drake "):
        mode = implementation.split()[1]
        scenario = dc.replace(scenario, controller=dc.replace(scenario.controller, solver=mode))
        policy = None
    else:
        peer = PEERS[implementation.split()[1]](scenario.controller, scenario.robot, scenario.workspace)
        policy = make_policy(scenario, problem=peer)
    start = time.perf_counter()
    result = simulate(scenario, policy=policy)
    wall = time.perf_counter() - start
    s = result.summary
    times = np.asarray(result.signals["solve_time_s"], dtype=float) * 1e3
    times = times[np.isfinite(times)]
    warm = times[1:]
    return {
        "implementation": implementation,
        "cold_ms": float(times[0]),
        "median_ms": float(np.median(warm)),
        "p95_ms": float(np.percentile(warm, 95)),
        "p99_ms": float(np.percentile(warm, 99)),
        "max_ms": float(np.max(warm)),
        "steps": s.steps,
        "reached": s.reached,
        "time_to_goal_s": s.time_to_goal_s,
        "min_h": float(s.min_h),
        "fallback_steps": s.fallback_steps,
        "min_dcbf_margin": float(s.min_dcbf_margin),
        "safe": bool(s.reached and s.min_h >= 0 and s.fallback_steps == 0 and s.min_dcbf_margin >= -DCBF_TOLERANCE),
        "wall_s": wall,
        "real_time_factor": float(s.steps * scenario.controller.dt / wall),
    }


def ratios(rows: list[dict]) -> list[dict]:
    """Per (N, M): drake ipopt / Opti + IPOPT, and fastest safe drake mode / fastest safe CasADi set-up."""
    out = []
    for key in sorted({(r["N"], r["M"]) for r in rows}):
        group = {r["implementation"]: r for r in rows if (r["N"], r["M"]) == key}

        def fastest(prefix, group=group):
            safe = [r for name, r in group.items() if name.startswith(prefix) and r["safe"]]
            return min(safe, key=lambda r: r["median_ms"]) if safe else None

        ours, peer = fastest("drake"), fastest("casadi")
        ipopt, opti = group.get("drake ipopt"), group.get("casadi opti_ipopt")
        out.append(
            {
                "N": key[0],
                "M": key[1],
                "ipopt_over_opti": ipopt["median_ms"] / opti["median_ms"] if ipopt and opti else float("nan"),
                "fastest_drake": ours["implementation"] if ours else "none safe",
                "fastest_casadi": peer["implementation"] if peer else "none safe",
                "fastest_ratio": ours["median_ms"] / peer["median_ms"] if ours and peer else float("nan"),
                "fastest_drake_p99_ms": ours["p99_ms"] if ours else float("nan"),
            }
        )
    return out


def _with_controller(scenario, **changes):
    return dc.replace(scenario, controller=dc.replace(scenario.controller, **changes))


def paper_runs(repeats: int = 3) -> list[dict]:
    """Real-time factor (median of ``repeats`` runs) of the paper scenarios per mode, with their default
    perception (LiDAR) and the feasible-reference shortcut; IPOPT also with every step solved; the CBF-QP step."""
    out = []
    for name in ("paper-static", "paper-dynamic"):
        base = load_scenario(name, overrides=["controller.barrier=distance"])  # the program the CasADi peers implement
        variants = [(f"drake {m}", _with_controller(base, solver=m)) for m in DRAKE_MODES]
        variants += [
            ("drake ipopt, every step solved", _with_controller(base, solver="ipopt", accept_feasible_reference=False)),
            ("cbf_qp baseline", _with_controller(base, kind="cbf_qp")),
        ]
        for label, scenario in variants:
            runs = [run_closed_loop(scenario, "drake " + scenario.controller.solver) for _ in range(repeats)]
            row = dict(runs[0], real_time_factor=float(np.median([r["real_time_factor"] for r in runs])))
            row.update(scenario=name, implementation=label)
            out.append(row)
    return out


def table(rows: list[dict], columns: list[str]) -> str:
    def cell(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r[c]) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted({r["M"] for r in rows})
    fig, axes = plt.subplots(1, len(counts), figsize=(4.2 * len(counts), 3.6), sharey=True, squeeze=False)
    for ax, m in zip(axes[0], counts, strict=True):
        for name in IMPLEMENTATIONS:
            pts = sorted(
                (r["N"], r["median_ms"], r["safe"]) for r in rows if r["M"] == m and r["implementation"] == name
            )
            if not pts:
                continue
            style = "-" if name.startswith("drake") else "--"
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker="o", label=name)
            unsafe = [p for p in pts if not p[2]]
            ax.plot([p[0] for p in unsafe], [p[1] for p in unsafe], "kx", markersize=10)
        ax.set_title(f"M = {m} obstacles")
        ax.set_xlabel("horizon N")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("median solve time per step [ms]")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("Closed-loop per-step solve time (x: run not safe)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=list(HORIZONS))
    parser.add_argument("--obstacles", type=int, nargs="+", default=list(OBSTACLE_COUNTS))
    parser.add_argument("--implementations", nargs="+", default=list(IMPLEMENTATIONS), choices=IMPLEMENTATIONS)
    parser.add_argument("--skip-paper", action="store_true", help="skip the real-time factor runs")
    parser.add_argument("--out", type=Path, default=Path("docs/results/performance"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    from tqdm import tqdm

    cases = [(n, m, impl) for n in args.horizons for m in args.obstacles for impl in args.implementations]
    rows = []
    for n, m, impl in tqdm(cases, desc="solver sweep", unit="run"):
        row = run_closed_loop(sweep_scenario(n, m), impl)
        row.update(N=n, M=m)
        rows.append(row)
        tqdm.write(f"N={n:2d} M={m:2d} {impl:22s} median {row['median_ms']:8.2f} ms  safe {row['safe']}")
    paper = [] if args.skip_paper else paper_runs()
    summary = ratios(rows)

    (args.out / "solver_speed.json").write_text(
        json.dumps({"sweep": rows, "ratios": summary, "paper": paper}, indent=1)
    )
    with open(args.out / "solver_speed.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    columns = [
        "N",
        "M",
        "implementation",
        "cold_ms",
        "median_ms",
        "p95_ms",
        "p99_ms",
        "max_ms",
        "safe",
        "fallback_steps",
        "min_h",
        "time_to_goal_s",
    ]
    text = "## Sweep\n\n" + table(rows, columns) + "\n\n## Ratios (medians)\n\n" + table(summary, list(summary[0]))
    if paper:
        text += "\n\n## Paper scenarios (LiDAR perception)\n\n" + table(
            paper,
            [
                "scenario",
                "implementation",
                "median_ms",
                "p99_ms",
                "real_time_factor",
                "reached",
                "min_h",
                "fallback_steps",
            ],
        )
    title = "# Solver speed: the tables of the solver benchmark"
    (args.out / "tables.md").write_text(f"{title}\n\n{results_header()}\n{text}\n")
    plot(rows, args.out / "time_vs_horizon.png")
    print(text)


if __name__ == "__main__":
    main()
