"""The header every results page carries: when, at which commit, on which machine and libraries, by which command."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[2]  # the checkout holding the package, when it is one


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one) and its core count."""
    cpuinfo = Path("/proc/cpuinfo")
    model = platform.processor() or platform.machine()
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} cores"


def source_commit() -> str:
    """The package's commit (short hash, with "+ uncommitted changes" when its tracked files differ from it), or
    "unknown" where the package is not in a git checkout of its own (installed from a wheel)."""
    if not (SOURCE / "pyproject.toml").is_file():
        return "unknown"

    def git(*args: str) -> str:
        try:
            done = subprocess.run(["git", *args], cwd=SOURCE, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return ""
        return done.stdout.strip() if done.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    if git("status", "--porcelain", "--untracked-files=no"):
        commit += " + uncommitted changes"
    return commit


# The libraries whose versions a result can hang on: the solvers, the compiled kernels, the numerics.
_LIBRARIES = ("drake", "numpy", "scipy", "numba", "osqp")


def library_versions() -> str:
    """``drake 1.51.1, numpy 2.4.6, ...`` for the libraries in ``_LIBRARIES`` ("not installed" where absent)."""

    def version(name: str) -> str:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return "not installed"

    return ", ".join(f"{name} {version(name)}" for name in _LIBRARIES)


def results_header(*, argv: Sequence[str] | None = None) -> str:
    """A Markdown list: date (UTC), commit, machine, libraries, command; each line ends with a newline.

    Args:
        argv: the command's words, as a reader would type them (default: ``python`` and this process's
            ``sys.argv``, a benchmark script's command line); quoted as a shell would need them.
    """
    command = shlex.join(argv if argv is not None else ["python", *sys.argv])
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"- date: {now}\n- commit: {source_commit()}\n"
        f"- machine: {cpu_name()}, Python {platform.python_version()}\n- libraries: {library_versions()}\n"
        f"- command: `{command}`\n"
    )
