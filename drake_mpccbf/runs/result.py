"""A finished run: its logged signals and summary, and the run folder written from them."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np

from drake_mpccbf.config.loading import dump_scenario
from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.port_values import LaserScan
from drake_mpccbf.runs.folder import write_json
from drake_mpccbf.runs.summary import RunSummary


@dc.dataclass
class RunResult:
    """A finished run: its logged signals (see ``signals``) and its summary."""

    scenario: Scenario
    signals: dict[str, np.ndarray]
    summary: RunSummary

    def scans(self) -> list[LaserScan]:
        """The sweeps of the run, rebuilt from its ``scan_*`` signals (empty without the LiDAR)."""
        s, lidar = self.signals, self.scenario.lidar
        return [
            LaserScan(
                stamp=float(stamp),
                angle_min=float(s["scan_angle_min"][i]),
                angle_increment=float(s["scan_angle_increment"][i]),
                ranges=s["scan_ranges"][i, : s["scan_beams"][i]],
                range_min=lidar.range_min,
                range_max=lidar.range_max,
                scan_time=lidar.period,
                time_increment=float(s["scan_time_increment"][i]) if "scan_time_increment" in s else 0.0,
            )
            for i, stamp in enumerate(s.get("scan_stamp", []))
        ]


def write_run_folder(result: RunResult, out_dir: Path | str, *, figures: bool = True) -> Path:
    """Write summary.json, signals.npz, scenario.yaml and, with ``figures``, the PNG figures,
    animation.gif, replay.html (Meshcat, offline) and report.html to out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", result.summary.to_json())  # strict JSON: NaN and infinities as null
    np.savez_compressed(out / "signals.npz", **result.signals)
    (out / "scenario.yaml").write_text(dump_scenario(result.scenario))
    if figures:
        from drake_mpccbf.visualization.animation import write_animation
        from drake_mpccbf.visualization.plots import save_run_figures
        from drake_mpccbf.visualization.replay import replay_frames, write_replay
        from drake_mpccbf.visualization.report import write_run_report

        frames = replay_frames(result)
        save_run_figures(result, out)
        write_animation(result, out / "animation.gif", frames=frames)
        write_replay(result, out / "replay.html", frames=frames)
        write_run_report(result.summary, out)
    return out
