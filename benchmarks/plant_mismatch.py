"""What the gap between the ideal model and the TurtleBot3 Burger costs the controller, by ground truth.

python benchmarks/plant_mismatch.py [--out docs/results/plant/mismatch.json]

The controller as shipped (it plans for the ideal box 0.22 x 2.84 and an instant response) drives the paper
scenarios and ``crowded`` on each plant variant below, with oracle and LiDAR perception: reached, time,
final error, keep-out entries and the share of commands the Burger would not apply as sent
(``commands_outside_wheel_limits``). The variants isolate each part of the mismatch; the last ones compensate
it, one step at a time: planning within the wheel-limit polygon (``robot.wheel_speed_max``), predicting the
latency and the lag (``controller.response``), keeping the first step's condition within the derived bound of
the prediction (``controller.response.bound_error``). Also draws the input sets beside the commands of one
ideal paper-dynamic run (``input_sets.png``).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_mpccbf.config import load_scenario  # noqa: E402
from drake_mpccbf.robot import limits  # noqa: E402
from drake_mpccbf.robot.kinematics import WHEEL_SEPARATION_M  # noqa: E402
from drake_mpccbf.robot.model import wheel_limit_speed, within_wheel_limits  # noqa: E402
from drake_mpccbf.runs.provenance import results_header  # noqa: E402
from drake_mpccbf.simulation import simulate  # noqa: E402

SCENARIOS = ("paper-static", "paper-dynamic", "crowded")
ENTRY_TOLERANCE = 1e-6  # [m^2] h below -this is a keep-out entry: the solver tolerance, as in `compare`
PERCEPTION = ("oracle", "lidar")
STUDY = ["mismatch_study=true"]  # the variants that model the plant wrongly are the point
VARIANTS = {  # name -> scenario overrides
    "ideal": [],
    "turtlebot3": ["plant.model=turtlebot3"],
    "limits only": ["plant.model=turtlebot3", "plant.command_latency_s=0.0", "plant.wheel_lag_s=0.0"],
    "limits, clamped": ["plant.model=turtlebot3", "plant.over_limit=clamp"],
    "lag 0.2 s": ["plant.model=turtlebot3", "plant.over_limit=clamp", "plant.wheel_lag_s=0.2"],
    "latency 0.1 s": ["plant.model=turtlebot3", "plant.over_limit=clamp", "plant.command_latency_s=0.1"],
    # The first compensation: the controller plans within the wheel-limit polygon (robot.wheel_speed_max).
    "turtlebot3, planned in the polygon": ["plant.model=turtlebot3", "robot.wheel_speed_max=0.2097"],
    "ideal, planned in the polygon": ["robot.wheel_speed_max=0.2097"],
    # The second: it predicts the latency (halfway through the firmware's 10 ms wait) and the lag.
    "turtlebot3, polygon, predicted": [
        "plant.model=turtlebot3",
        "robot.wheel_speed_max=0.2097",
        "controller.response.lag_s=0.1",
        "controller.response.latency_s=0.055",
    ],
    # The third: it keeps the first step's condition for every pose within the derived bound of its prediction.
    "turtlebot3, polygon, predicted, bounded": ["robot_profile=burger"],
    "the same, goal tolerance 0.05": ["robot_profile=burger", "goal_tolerance=0.05"],
    "the same (tolerance 0.05), solver sqp": ["robot_profile=burger", "goal_tolerance=0.05", "controller.solver=sqp"],
}
FULL = VARIANTS["the same, goal tolerance 0.05"]
DRIFT = {  # odometry errors (assumptions: plant.wheel_slip, plant.gyro_bias_rad_s), with the full compensation
    "slip 1 % (left)": [*FULL, "plant.wheel_slip=[0.01, 0.0]"],
    "gyro bias 0.002 rad/s": [*FULL, "plant.gyro_bias_rad_s=0.002"],
    "slip 2 % (left), gyro 0.005 rad/s": [*FULL, "plant.wheel_slip=[0.02, 0.0]", "plant.gyro_bias_rad_s=0.005"],
    "slip 2 % (left), heading from the wheels": [
        *FULL,
        "plant.wheel_slip=[0.02, 0.0]",
        "plant.odometry_heading=wheels",
    ],
}
VARIANTS |= {f"drift: {k}": v for k, v in DRIFT.items()}


def one_run(job: tuple[str, str, str]) -> dict:
    """Simulate (scenario, perception, variant); the summary's ground-truth figures."""
    name, perception, variant = job
    scenario = load_scenario(name, overrides=[*STUDY, f"perception={perception}", *VARIANTS[variant]])
    summary = simulate(scenario, name=name).summary
    return {
        "scenario": name,
        "perception": perception,
        "variant": variant,
        "reached": summary.reached,
        "time_to_goal_s": summary.time_to_goal_s,
        "final_error": summary.final_error.to_json(),
        "min_h": summary.min_h,
        "entered_keep_out": summary.min_h < -ENTRY_TOLERANCE,
        "collided": summary.collided,
        "commands_outside_wheel_limits": summary.commands_outside_wheel_limits,
        "steps": summary.steps,
        "stop_reason": summary.stop_reason,
        "fallback_steps": summary.fallback_steps,
        "min_clearance_m": summary.min_clearance_m,
        "goal_tolerance": scenario.goal_tolerance,
        "odometry": summary.odometry.to_json() if summary.odometry else None,
    }


def input_sets_figure(path: Path) -> None:
    """The ideal box, the firmware's box and the wheel-limit polygon, with one ideal run's commands."""
    scenario = load_scenario("paper-dynamic")
    commands = simulate(scenario).signals["command"]
    inside = within_wheel_limits(commands, scenario.plant)
    r, c = scenario.robot, wheel_limit_speed(scenario.plant)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    box = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]])
    ax.plot(*(box * [r.omega_max, r.v_max]).T, "k--", label=f"ideal box ({r.v_max}, {r.omega_max})")
    ax.plot(*(box * [limits.FIRMWARE_OMEGA_MAX, limits.FIRMWARE_V_MAX]).T, "b:", label="firmware clamp (0.2108, 2.635)")
    diamond = np.array([[0, c], [c / (WHEEL_SEPARATION_M / 2), 0], [0, -c], [-c / (WHEEL_SEPARATION_M / 2), 0]])
    ax.fill(
        diamond[:, 0], diamond[:, 1], color="tab:green", alpha=0.25, label="applied as sent: |v| + 0.08 |ω| ≤ 0.2097"
    )
    ax.scatter(commands[inside, 1], commands[inside, 0], s=6, color="tab:green", label="commands inside")
    ax.scatter(
        commands[~inside, 1],
        commands[~inside, 0],
        s=6,
        color="tab:red",
        label=f"commands outside ({(~inside).sum()} of {len(commands)})",
    )
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("v [m/s]")
    ax.set_title("paper-dynamic, the shipped controller: what a Burger applies")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


MISMATCH_COLUMNS = ("ideal", "turtlebot3", "limits only", "limits, clamped", "lag 0.2 s", "latency 0.1 s")
COMPENSATION_COLUMNS = (
    "ideal",
    "turtlebot3",
    "turtlebot3, planned in the polygon",
    "turtlebot3, polygon, predicted",
    "turtlebot3, polygon, predicted, bounded",
    "the same, goal tolerance 0.05",
    "the same (tolerance 0.05), solver sqp",
)


def cell(row: dict, errors: bool = False) -> str:
    """One run as a table cell: reached and when, min h, entries, the share of commands outside the wheel limits."""
    share = f"{100 * row['commands_outside_wheel_limits'] / (row['steps'] + 1):.0f} %"
    text = f"{row['time_to_goal_s']:.1f} s" if row["reached"] else "**not reached**"
    h = row["min_h"]
    parts = [text, f"min h {h:.3f}" if abs(h) >= 0.001 else f"min h {h:.1e}".replace("e-0", "e-")]
    if row["entered_keep_out"]:
        parts.append("**entered**")
    if row["collided"]:
        parts.append("**collided**")
    parts.append(f"{share} outside")
    if errors and row["reached"]:
        e = row["final_error"]
        parts.append(f"error ({e['x']:.3f}, {e['y']:.3f}, {e['theta']:.3f})")
    return ", ".join(parts)


def markdown(rows: list[dict]) -> str:
    """The two tables of docs/design/robot.md: what the mismatch costs, and what each compensation buys."""
    by = {(r["scenario"], r["perception"], r["variant"]): r for r in rows}
    out = []
    for title, columns, errors in (
        ("The cost of the mismatch (the shipped controller)", MISMATCH_COLUMNS, False),
        ("The compensations, one at a time (final error by ground truth: x, y, theta)", COMPENSATION_COLUMNS, True),
    ):
        out += [
            f"### {title}",
            "",
            "| scenario | perception | " + " | ".join(columns) + " |",
            "|---|---|" + "---|" * len(columns),
        ]
        for name in SCENARIOS:
            for perception in PERCEPTION:
                cells = [cell(by[(name, perception, v)], errors) for v in columns]
                out.append(f"| {name} | {perception} | " + " | ".join(cells) + " |")
        out.append("")
    out += [
        "### Odometry drift (full compensation, goal tolerance 0.05): the final error by ground truth, and by the "
        "odometry the robot stops on",
        "",
        "The paper's real robot: [0.1286, 0.0626] m, 0.021 rad.",
        "",
        "| scenario | perception | drift | stop | final error, truth (x, y, theta) | final error, odometry | "
        "odometry drift [m] | min h (truth) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for perception in PERCEPTION:
            for drift in DRIFT:
                r = by[(name, perception, f"drift: {drift}")]
                e, odometry = r["final_error"], r["odometry"]
                o = odometry["final_error"]
                stop = "reached" if r["reached"] else ("by odometry" if odometry["reached"] else "**not reached**")
                out.append(
                    f"| {name} | {perception} | {drift} | {stop} | ({e['x']:.3f}, {e['y']:.3f}, {e['theta']:.3f}) | "
                    f"({o['x']:.3f}, {o['y']:.3f}, {o['theta']:.3f}) | {odometry['final_drift_m']:.3f} | "
                    f"{r['min_h']:.3f}{' **entered**' if r['entered_keep_out'] else ''} |"
                )
    out.append("")
    return "\n".join(out)


def main() -> None:
    """Every scenario x perception x variant on 2 processes; the report and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/plant/mismatch.json"))
    args = parser.parse_args()
    jobs = [(s, p, v) for s in SCENARIOS for p in PERCEPTION for v in VARIANTS]
    started = time.perf_counter()
    with ProcessPoolExecutor(2) as pool:
        rows = []
        for row in pool.map(one_run, jobs):
            rows.append(row)
            print(
                f"{row['scenario']:14s} {row['perception']:6s} {row['variant']:40s} reached {row['reached']!s:5s} "
                f"t {row['time_to_goal_s']}  min h {row['min_h']:.3f}  outside {row['commands_outside_wheel_limits']}"
                f"/{row['steps'] + 1}",
                flush=True,
            )
    report = {"variants": VARIANTS, "runs": rows, "wall_time_s": time.perf_counter() - started}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    title = "# The Burger: the cost of the mismatch and what each compensation buys"
    args.out.with_suffix(".md").write_text(f"{title}\n\n{results_header()}\n{markdown(rows)}")
    input_sets_figure(args.out.parent / "input_sets.png")


if __name__ == "__main__":
    main()
