"""HIL against simulation: `hil` against the emulator and `simulate`, on the same scenario and plant.

sudo python benchmarks/hil_vs_sim.py [--out docs/results/plant/hil_vs_sim.json] [--plant burger|ideal|both]

Each case runs `simulate` in this process, then the emulator and `hil` as two processes over Cyclone DDS on
loopback inside a private network namespace (`unshare -n`: root), as tests/test_hil.py does. The HIL run's clock
and the emulator's scenario clock start together (`/drake_mpccbf/start`); the HIL run's path is the emulator's
ground truth, its /odom poses (20 Hz) by their stamps on that clock, and each is compared with the simulated path
at the same time (linear between the simulation's 0.1 s samples: within 1 mm). Reported per case: the deviation's
maximum, median and p95 up to the earlier of the two ends, when the maximum happened, both runs' outcomes, and the
HIL loop's timing. Every case is one run of each; the HIL side is paced to wall-clock time, so run nothing beside.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import drake_mpccbf.hardware
from drake_mpccbf.config import load_scenario
from drake_mpccbf.hardware.bag import odometry_track
from drake_mpccbf.hardware.hil import HilSummary
from drake_mpccbf.run_values import RunSummary
from drake_mpccbf.runs.metrics import path_deviation
from drake_mpccbf.runs.provenance import results_header
from drake_mpccbf.simulation import simulate

LOOPBACK = Path(drake_mpccbf.hardware.__file__).with_name("cyclonedds-loopback.xml")
CLI = f"{sys.executable} -m drake_mpccbf.cli"
# Named on both sides: `simulate` defaults to the ideal robot, `hil` and the emulator to the Burger.
PLANTS = {"burger": ["robot_profile=burger"], "ideal": ["robot_profile=ideal"]}
SCENARIOS = ("paper-static", "paper-dynamic")
PERCEPTION = ("oracle", "lidar")
TARGET_M = 0.05


def run_hil(name: str, overrides: list[str], folder: Path) -> tuple[HilSummary, dict]:
    """One HIL run against the emulator in a private network namespace: (the HIL summary, the emulator report)."""
    sets = " ".join(f"--set {o}" for o in [*overrides])
    script = folder / "run.sh"
    script.write_text(
        f"""ip link set lo up
export CYCLONEDDS_URI=file://{LOOPBACK}
{CLI} turtlebot3-emulator --scenario {name} {sets} --report {folder}/emulator.json > {folder}/emulator.log 2>&1 &
EMU=$!
{CLI} hil --scenario {name} {sets} --out {folder}/run --force > {folder}/hil.log 2> {folder}/hil.err
kill -TERM $EMU; wait $EMU
"""
    )
    subprocess.run(["unshare", "-n", "sh", str(script)], check=True, timeout=300)
    summary_path = folder / "run" / "summary.json"
    if not summary_path.exists():
        raise RuntimeError(f"hil wrote no summary: {(folder / 'hil.err').read_text()[-2000:]}")
    summary = HilSummary.from_json(json.loads(summary_path.read_text()))
    return summary, json.loads((folder / "emulator.json").read_text())


def one_case(name: str, perception: str, plant: str, folder: Path) -> dict:
    overrides = [*PLANTS[plant], f"perception={perception}"]
    sim = simulate(load_scenario(name, overrides=overrides), name=name)
    started = time.perf_counter()
    summary, emulator = run_hil(name, overrides, folder)
    if emulator["run_start_s"] is None or not summary.start_acknowledged:
        raise RuntimeError(f"the emulator did not hear the run start: {emulator}, {summary.start_acknowledged}")
    t, poses = odometry_track(
        folder / "run" / "run.mcap", clock_start_s=emulator["clock_zero_s"] + emulator["run_start_s"]
    )
    t_sim = sim.signals["t"]
    end = min(float(t_sim[-1]), float(summary.time_s))
    keep = (t >= 0.0) & (t <= end)
    reported = sim.signals.get("odometry", sim.signals["pose"])  # /odom is the odometry, as the emulator's
    deviation = path_deviation(t[keep], poses[keep], t_sim, reported)
    worst = int(np.argmax(deviation))
    s, hil = sim.summary, summary.run
    return {
        "scenario": name,
        "perception": perception,
        "plant": plant,
        "overrides": overrides,
        "samples": int(keep.sum()),
        "compared_until_s": end,
        "deviation_max_m": float(deviation.max()),
        "deviation_median_m": float(np.median(deviation)),
        "deviation_p95_m": float(np.percentile(deviation, 95)),
        "deviation_max_at_s": float(t[keep][worst]),
        "within_target": bool(deviation.max() <= TARGET_M),
        "simulate": _outcome(s) | {"time_s": float(t_sim[-1]), "estimator_rmse_m": _estimator_rmse(s)},
        "hil": _outcome(hil)
        | {"time_s": summary.time_s}
        | {"loop_jitter_ms": summary.loop_jitter_ms.to_json(), "round_trip_ms": summary.round_trip_ms.to_json()}
        | {"estimator_rmse_m": _estimator_rmse(hil)},
        "run_start_on_emulator_clock_s": emulator["run_start_s"],
        "warm_up_s": summary.warm_up_s,
        "wall_s": time.perf_counter() - started,
    }


def _outcome(summary: RunSummary) -> dict:
    """A run's outcome by ground truth, for the report."""
    return {
        "reached": summary.reached,
        "min_h": summary.min_h,
        "fallback_steps": summary.fallback_steps,
        "blind_steps": summary.blind_steps,
    }


def _estimator_rmse(summary: RunSummary) -> float | None:
    """The LiDAR estimates' centre RMSE [m] by ground truth (None with the oracle)."""
    return summary.estimator.position_rmse_m if summary.estimator else None


def _cm(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def markdown(rows: list[dict]) -> str:
    lines = [
        "| plant | scenario | perception | max deviation [cm] | median | p95 | max at [s] | sim: reached, time, "
        "min h | HIL: reached, time, min h | estimates' RMSE sim / HIL [cm] | HIL jitter p99 [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sim, hil = r["simulate"], r["hil"]
        lines.append(
            f"| {r['plant']} | {r['scenario']} | {r['perception']} | **{100 * r['deviation_max_m']:.1f}** | "
            f"{100 * r['deviation_median_m']:.1f} | {100 * r['deviation_p95_m']:.1f} | {r['deviation_max_at_s']:.1f} "
            f"| {sim['reached']}, {sim['time_s']:.1f} s, {sim['min_h']:.3f} | {hil['reached']}, {hil['time_s']:.1f} "
            f"s, {hil['min_h']:.3f} | {_cm(sim['estimator_rmse_m'])} / {_cm(hil['estimator_rmse_m'])} "
            f"| {hil['loop_jitter_ms']['p99']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/results/plant/hil_vs_sim.json")
    parser.add_argument("--plant", choices=[*PLANTS, "both"], default="both")
    parser.add_argument("--scenario", choices=SCENARIOS, action="append", help="default: both paper scenarios")
    parser.add_argument("--keep", help="keep the run folders under this folder")
    args = parser.parse_args()
    plants = list(PLANTS) if args.plant == "both" else [args.plant]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep or tmp)
        for plant in plants:
            for name in args.scenario or SCENARIOS:
                for perception in PERCEPTION:
                    folder = root / f"{plant}-{name}-{perception}"
                    folder.mkdir(parents=True, exist_ok=True)
                    print(f"{plant} {name} {perception} ...", flush=True)
                    rows.append(one_case(name, perception, plant, folder))
                    r = rows[-1]
                    print(
                        f"  max deviation {100 * r['deviation_max_m']:.1f} cm at {r['deviation_max_at_s']:.1f} s, "
                        f"median {100 * r['deviation_median_m']:.1f} cm",
                        flush=True,
                    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2) + "\n")
    out.with_suffix(".md").write_text(f"# HIL against the simulation\n\n{results_header()}\n{markdown(rows)}")
    print(markdown(rows))


if __name__ == "__main__":
    main()
