"""Sensor faults against ground truth: each shipped scenario, in its room and in the open, under LiDAR faults.

    python benchmarks/sensor_faults.py [--out docs/results/sensor-faults] [--workers 2]

For every run it reports whether the goal was reached and why not, min h against the true obstacles, the
keep-out entries the robot's own motion caused and its moves toward an obstacle while inside a keep-out
(runs.metrics.own_motion_violations), collisions of the footprint, and the sensor's verdicts. Writes
``sensor_faults.json``, ``sensor_faults.md`` (the table in docs/design/sensor-health.md) and ``timeline.png``
(what the controller did at every sample of every run).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drake_mpccbf.runs.provenance import results_header

SCENARIOS = ("paper-static", "paper-dynamic", "crowded")
FAULTS = {
    "none": [],
    "dropout 0.9": ["lidar.dropout_probability=0.9", "lidar.fault_injection=true"],
    "dropout 0.99": ["lidar.dropout_probability=0.99", "lidar.fault_injection=true"],
    "dropout 0.999": ["lidar.dropout_probability=0.999", "lidar.fault_injection=true"],
    "noise 0.1 m": ["lidar.noise_std=0.1", "lidar.fault_injection=true"],
    "dead at 8 s": ["lidar.fail_after_s=8"],
}
# Each switch off beside on, in the rooms and under the faults: the health check's thresholds passing every
# scan and every estimate age, and the blind robot never moving.
VARIANTS = {
    "as shipped": [],
    "health off": [
        "sensor_health.min_return_fraction=0",
        "sensor_health.max_range_noise=1.0e+9",
        "sensor_health.max_age_s=1.0e+9",
    ],
    "escape off": ["sensor_health.blind_escape_s=0"],
}
MODES = ("mpc", "fallback", "blind", "waiting")  # timeline colours, in this order; "" (no sample) is white


def run_case(case: tuple[str, bool, str, str]) -> dict:
    """One run: (scenario, walled, fault, variant) -> its row, with the per-sample modes and h for the timeline."""
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.simulation import simulate

    name, walled, fault, variant = case
    start = time.perf_counter()
    result = simulate(load_scenario(name + ("-walled" if walled else ""), overrides=FAULTS[fault] + VARIANTS[variant]))
    s = result.summary
    sensor = s.sensor
    return {
        "scenario": name,
        "room": walled,
        "fault": fault,
        "variant": variant,
        "reached": s.reached,
        "stop_reason": s.stop_reason,
        "min_h": s.min_h,
        "own_motion_entries": s.keep_out_entries_by_own_motion,
        "moves_toward_inside": s.moves_toward_obstacle_inside_keep_out,
        "collided": s.collided,
        "min_body_gap_m": s.min_body_gap_m,
        "blind_steps": s.blind_steps,
        "steps": s.steps,
        "healthy_scans": sensor.healthy_scans,
        "unhealthy_scans": sensor.unhealthy_scans,
        "unverifiable_scans": sensor.unverifiable_scans,
        "wall_s": time.perf_counter() - start,
        "t": result.signals["t"].tolist(),
        "mode": result.signals["mode"].tolist(),
        "h_min": result.signals["h_true"].min(axis=1, initial=np.inf).tolist(),
    }


def table(rows: list[dict]) -> str:
    """The markdown table of the runs."""
    lines = [
        "| scenario | room | fault | variant | reached | min h [m²] | own-motion entries | toward, inside | collided | "
        "blind / steps | scans healthy / unhealthy / unverifiable | why not reached |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        why = "" if r["reached"] else r["stop_reason"].replace("|", "/")
        lines.append(
            f"| {r['scenario']} | {'walls' if r['room'] else 'open'} | {r['fault']} | {r['variant']} | "
            f"{'yes' if r['reached'] else 'no'} | {r['min_h']:.3f} | {r['own_motion_entries']} | "
            f"{r['moves_toward_inside']} | "
            f"{'**yes**' if r['collided'] else 'no'} | {r['blind_steps']} / {r['steps']} | "
            f"{r['healthy_scans']} / {r['unhealthy_scans']} / {r['unverifiable_scans']} | {why[:110]} |"
        )
    return "\n".join(lines) + "\n"


def _label(row: dict) -> str:
    variant = "" if row["variant"] == "as shipped" else f", {row['variant']}"
    return f"{row['scenario']} {'walls' if row['room'] else 'open'} {row['fault']}{variant}"


def timeline(rows: list[dict], path: Path) -> None:
    """One row per run: what the controller did at each sample, and where h < 0 (black)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    horizon = max(len(r["mode"]) for r in rows)
    codes = np.full((len(rows), horizon), np.nan)
    for i, r in enumerate(rows):
        codes[i, : len(r["mode"])] = [MODES.index(m) if m in MODES else np.nan for m in r["mode"]]
    dt = rows[0]["t"][1] - rows[0]["t"][0]
    fig, ax = plt.subplots(figsize=(11, 0.22 * len(rows) + 1.5))
    colours = ["#4c78a8", "#f58518", "#e45756", "#bab0ac"]
    ax.imshow(
        codes,
        aspect="auto",
        interpolation="nearest",
        cmap=ListedColormap(colours),
        vmin=-0.5,
        vmax=3.5,
        extent=(0, horizon * dt, len(rows) - 0.5, -0.5),
    )
    for i, r in enumerate(rows):
        inside = np.flatnonzero(np.asarray(r["h_min"]) < 0)
        ax.plot(np.asarray(r["t"])[inside], np.full(len(inside), i), "k.", markersize=2)
    ax.set_yticks(range(len(rows)), [_label(r) for r in rows])
    ax.tick_params(axis="y", labelsize=7)
    ax.set_xlabel("t [s]")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours] + [
        plt.Line2D([], [], color="k", ls="", marker=".")
    ]
    ax.legend(
        handles, [*MODES, "inside a keep-out"], loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=8, ncol=5
    )
    ax.set_title("What the controller did, per run (white: run over)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/results/sensor-faults")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    cases = [(name, walled, fault, "as shipped") for walled in (True, False) for name in SCENARIOS for fault in FAULTS]
    cases += [
        (name, True, fault, variant)
        for variant in VARIANTS
        if variant != "as shipped"
        for name in SCENARIOS
        for fault in FAULTS
        if fault != "none"
    ]
    start = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, row in enumerate(pool.map(run_case, cases), 1):
            rows.append(row)
            print(
                f"[{i}/{len(cases)}] {_label(row)}: "
                f"reached {row['reached']}, min h {row['min_h']:.3f}, own-motion entries {row['own_motion_entries']}",
                flush=True,
            )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = [{k: v for k, v in r.items() if k not in ("t", "mode", "h_min")} for r in rows]
    (out / "sensor_faults.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "sensor_faults.md").write_text(f"# Sensor faults against ground truth\n\n{results_header()}\n{table(rows)}")
    timeline([r for r in rows if r["variant"] == "as shipped"], out / "timeline.png")
    print(table(rows))
    print(f"{len(rows)} runs in {time.perf_counter() - start:.0f} s; written to {out}")


if __name__ == "__main__":
    main()
