"""Output folders and JSON files of the commands: checked before any work starts, never mixing two runs.

``prepare_output_folder`` creates the folder (and its parents), checks that it is a folder one can write to
(by creating and deleting a probe file: permission bits say nothing when running as root) and that it holds
no artefact of an earlier run; with ``force`` it deletes those artefacts (only the files the command writes,
never others) so that no old one survives beside the new run's. ``write_json`` writes strict JSON: non-finite
numbers become null, as strict parsers reject NaN and Infinity. ``write_run_folder`` writes a run's folder.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drake_mpccbf.config.loading import dump_scenario
from drake_mpccbf.run_values import RunResult

# What each command writes into its output folder (so what a previous run may have left there).
RUN_ARTEFACTS = (  # simulate: write_run_folder, visualization.plots.save_run_figures, --bag
    "summary.json",
    "signals.npz",
    "scenario.yaml",
    "trajectory.png",
    "errors.png",
    "inputs.png",
    "barrier.png",
    "estimator.png",
    "animation.gif",
    "replay.html",
    "report.html",
    "run.mcap",
)
VERIFY_ARTEFACTS = ("invariance.json", "counterexamples.json", "certificate.json")  # cli verify
COMPARE_ARTEFACTS = (  # campaign.write_comparison, and campaign.JOURNAL as the runs finish
    "runs.jsonl",
    "comparison.csv",
    "comparison.md",
    "success_vs_speed.png",
    "clearance.png",
    "report.html",
)
HIL_ARTEFACTS = ("run.mcap", "summary.json", "signals.npz", "scenario.yaml")  # hil.run_hil
KERNEL_ARTEFACTS = ("kernels.json", "kernel_slices.png", "certificate.json")  # cli kernels


class OutputFolderError(ValueError):
    """An output folder (or file) that cannot be used; the message names the option and the path."""


def prepare_output_folder(
    path: str | os.PathLike, artefacts: Sequence[str], force: bool, *, option: str = "--out"
) -> Path:
    """Create the folder ``path`` and check it can take a new run; return it.

    Raises OutputFolderError when ``path`` is empty, is (or lies under) a file, cannot be created or written,
    or already holds any of ``artefacts`` (unless ``force``: then those files are deleted, and only those).
    """
    text = os.fspath(path)
    if not text.strip():
        raise OutputFolderError(f"{option} is empty; give a folder to write to")
    out = Path(text)
    where = f"{option} {text!r}"
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{where} is an existing file, not a folder")
    _writable_folder(out, where)
    present = [name for name in artefacts if (out / name).exists() or (out / name).is_symlink()]
    folders = [name for name in present if (out / name).is_dir() and not (out / name).is_symlink()]
    if folders:
        raise OutputFolderError(f"{where} holds a folder named like an output ({', '.join(folders)}); remove it")
    if present and not force:
        raise OutputFolderError(f"{where} holds a previous run ({', '.join(present)}); pass --force to replace it")
    for name in present:
        try:
            (out / name).unlink()
        except OSError as error:
            raise OutputFolderError(f"{where}: cannot delete the previous {name}: {_reason(error)}") from error
    return out


def prepare_output_file(path: str | os.PathLike, option: str) -> Path:
    """Check that a file can be written at ``path`` (creating its folder); return it. An existing file is
    replaced later, by the command; a folder is an error."""
    text = os.fspath(path)
    if not text.strip():
        raise OutputFolderError(f"{option} is empty; give a file to write to")
    target = Path(text)
    where = f"{option} {text!r}"
    if target.is_dir():
        raise OutputFolderError(f"{where} is a folder, not a file")
    if target.parent.exists() and not target.parent.is_dir():
        raise OutputFolderError(f"{where} lies under a file, {str(target.parent)!r}")
    _writable_folder(target.parent, where)
    return target


def _writable_folder(folder: Path, where: str) -> None:
    """Create ``folder`` (and its parents), then create and delete a file in it: the only writability check
    that also holds for root."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as error:
        raise OutputFolderError(f"{where}: cannot create the folder: {_reason(error)}") from error
    try:
        handle, name = tempfile.mkstemp(prefix=".drake-mpccbf-probe-", dir=folder)
        os.close(handle)
        os.unlink(name)
    except OSError as error:
        raise OutputFolderError(f"{where}: the folder is not writable: {_reason(error)}") from error


def _reason(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return str(error)


def strict(data: object) -> object:
    """``data`` with every non-finite float (Python or numpy, also inside arrays, lists and dicts) as None and
    numpy scalars and arrays as Python numbers and lists."""
    if isinstance(data, dict):
        return {key: strict(value) for key, value in data.items()}
    if isinstance(data, (list, tuple)):
        return [strict(value) for value in data]
    if isinstance(data, np.ndarray):
        return strict(data.tolist())
    if isinstance(data, (bool, np.bool_)):
        return bool(data)
    if isinstance(data, (int, np.integer)):
        return int(data)
    if isinstance(data, (float, np.floating)):
        value = float(data)
        return value if math.isfinite(value) else None
    return data


def to_strict_json(data: object, *, indent: int | None = None) -> str:
    """JSON text of ``data`` without NaN or Infinity (they become null); see ``strict``."""
    return json.dumps(strict(data), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike, data: object, *, indent: int | None = 2) -> Path:
    """Write ``data`` as strict JSON (see ``to_strict_json``) and a newline to ``path``."""
    target = Path(path)
    target.write_text(to_strict_json(data, indent=indent) + "\n")
    return target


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
