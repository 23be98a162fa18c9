"""What the Burger's turning LiDAR costs the estimator and the closed loop, and what undistortion buys back.

python benchmarks/lidar_sweep.py [--out docs/results/plant/lidar_sweep.json]

The LDS-02 takes one scan over 0.2 s while the robot drives and turns (up to 2.6 rad/s on the Burger: a third
of a turn within one scan). The turtlebot3 plant models it (``plant.lidar_sweep``, ``plant.scan_latency_s``);
the estimator places each beam with the pose its history gives for that beam's time (``estimator.undistort``).
Every run is the Burger profile (``robot_profile=burger``: the controller's full compensation) and LiDAR
perception, on the paper scenarios and ``crowded``, in the open and in a room (whose walls the sensor-health check
expects); the figures are by ground truth: the estimates' centre and
velocity RMSE against the true obstacles at the estimates' stamps, false tracks, the closed loop's outcome. Also
draws one scan taken while the robot turns in place at full rate (``lidar_sweep.png``).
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
from drake_mpccbf.perception.lidar import Sweep  # noqa: E402
from drake_mpccbf.perception.pose_history import PoseHistory  # noqa: E402
from drake_mpccbf.perception.raycast import wall_segments  # noqa: E402
from drake_mpccbf.perception.tracker import scan_points  # noqa: E402
from drake_mpccbf.robot.clock import ODOM_PERIOD_S, PLANT_TICK_S  # noqa: E402
from drake_mpccbf.robot.kinematics import WHEEL_SEPARATION_M  # noqa: E402
from drake_mpccbf.robot.model import wheel_limit_speed  # noqa: E402
from drake_mpccbf.runs.provenance import results_header  # noqa: E402
from drake_mpccbf.simulation import simulate  # noqa: E402
from drake_mpccbf.truth import true_obstacles  # noqa: E402

SCENARIOS = ("paper-static", "paper-dynamic", "crowded", "paper-static-walled", "crowded-walled")
ENTRY_TOLERANCE = 1e-6  # [m^2] as in `compare`
VARIANTS = {  # name -> overrides on top of the compensated Burger
    "scan at one instant": ["plant.lidar_sweep=false", "plant.scan_latency_s=0.0"],
    "sweep, not undistorted": ["estimator.undistort=false"],
    "sweep, undistorted (default)": [],
    "sweep, not undistorted, latency 0.1 s": ["estimator.undistort=false", "plant.scan_latency_s=0.1"],
    "sweep, undistorted, latency 0.1 s": ["plant.scan_latency_s=0.1"],
    # The LDS-02 as its driver has it (plant.lidar_driver: ld08): turning clockwise, ranges listed against the turn.
    "LDS-02 driver (clockwise), not undistorted": ["plant.lidar_driver=ld08", "estimator.undistort=false"],
    "LDS-02 driver (clockwise), undistorted": ["plant.lidar_driver=ld08"],
}


def one_run(job: tuple[str, str]) -> dict:
    """Simulate (scenario, variant) with the LiDAR; the ground-truth figures."""
    name, variant = job
    scenario = load_scenario(name, overrides=["robot_profile=burger", "perception=lidar", *VARIANTS[variant]])
    started = time.perf_counter()
    summary = simulate(scenario, name=name).summary
    return {
        "scenario": name,
        "variant": variant,
        "reached": summary.reached,
        "time_to_goal_s": summary.time_to_goal_s,
        "min_h": summary.min_h,
        "entered_keep_out": summary.min_h < -ENTRY_TOLERANCE,
        "collided": summary.collided,
        "fallback_steps": summary.fallback_steps,
        "blind_steps": summary.blind_steps,
        "final_error": summary.final_error.to_json(),
        "estimator": summary.estimator.to_json(),
        "unhealthy_scans": summary.sensor.unhealthy_scans,
        "wall_s": time.perf_counter() - started,
    }


def markdown(rows: list[dict]) -> str:
    """One table: per scenario and variant, the estimates' errors and the closed loop's outcome."""
    lines = [
        "| scenario | LiDAR | centre RMSE [cm] | velocity RMSE [cm/s] | false-track scans | unhealthy scans | "
        "outcome | min h | fallback steps | blind steps |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        e = r["estimator"]
        outcome = f"{r['time_to_goal_s']:.1f} s" if r["reached"] else "**not reached**"
        if r["entered_keep_out"]:
            outcome += ", **entered**"
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {100 * e['position_rmse_m']:.2f} | "
            f"{100 * e['velocity_rmse_mps']:.2f} | {e['false_track_scans']} | {r['unhealthy_scans']} | {outcome} | "
            f"{r['min_h']:.3f} | {r['fallback_steps']} | {r['blind_steps']} |"
        )
    return "\n".join(lines) + "\n"


def sweep_figure(path: Path) -> None:
    """crowded in a room, the robot turning in place at its start at the Burger's top rate: one scan's points
    placed with the first beam's pose, and undistorted with a 20 Hz pose history, over the true obstacles."""
    scenario = load_scenario("crowded", overrides=["lidar.noise_std=0.0", "workspace.walled=true"])
    rate = wheel_limit_speed(scenario.plant) / (WHEEL_SEPARATION_M / 2)  # [rad/s] one wheel each way
    start = scenario.start.as_array()

    def pose(t: float) -> np.ndarray:
        return start + [0.0, 0.0, rate * t]

    walls, obstacles = wall_segments(scenario.all_walls()), true_obstacles(scenario.obstacles, 0.0)
    sweep, previous = Sweep(scenario.lidar, 0.0, duration_s=scenario.lidar.period), None
    for k in range(round(scenario.lidar.period / PLANT_TICK_S) + 1):
        t = k * PLANT_TICK_S
        sweep.cast(pose(t), obstacles, walls, until=t, previous=previous)
        previous = (t, pose(t))
    scan = sweep.scan()
    history = PoseHistory()
    for t in np.arange(-0.2, 0.45, ODOM_PERIOD_S):
        history = history.appended(t, pose(t), 2.0)
    poses, _ = history.placed_sweep(scan, 0.1)
    fig, ax = plt.subplots(figsize=(6, 6))
    for o in scenario.obstacles:
        ax.add_patch(plt.Circle(o.position, o.radius, fill=False, color="k", lw=1.5))
    distorted, _, _ = scan_points(scan, pose(0.0))
    undistorted, _, _ = scan_points(scan, poses)
    ax.scatter(*distorted.T, s=5, color="tab:red", label="placed with the first beam's pose")
    ax.scatter(*undistorted.T, s=5, color="tab:green", label="undistorted (pose history, 20 Hz)")
    ax.plot(*start[:2], "b^", ms=9, label=f"robot, turning at {rate:.2f} rad/s")
    ax.set_aspect("equal")
    for a, b in zip(*walls, strict=True):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="0.5", lw=1)
    ax.set_title(f"one LDS-02 sweep (0.2 s): the robot turns {rate * 0.2:.2f} rad during it", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    """Every scenario x variant on 2 processes; the report and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/plant/lidar_sweep.json"))
    args = parser.parse_args()
    jobs = [(s, v) for s in SCENARIOS for v in VARIANTS]
    started = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(2) as pool:
        for row in pool.map(one_run, jobs):
            rows.append(row)
            e = row["estimator"]
            print(
                f"{row['scenario']:14s} {row['variant']:40s} centre RMSE {100 * e['position_rmse_m']:.2f} cm, "
                f"reached {row['reached']}, min h {row['min_h']:.3f}",
                flush=True,
            )
    report = {"variants": VARIANTS, "runs": rows, "wall_time_s": time.perf_counter() - started}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    title = "# The LiDAR's sweep and undistortion on the compensated Burger"
    args.out.with_suffix(".md").write_text(f"{title}\n\n{results_header()}\n{markdown(rows)}")
    sweep_figure(args.out.with_suffix(".png"))
    print(markdown(rows))


if __name__ == "__main__":
    main()
