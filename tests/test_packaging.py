"""The package's own files are never ignored by git (a pattern for an output folder once matched drake_mpccbf/runs/)."""

import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_no_package_file_matches_an_ignore_rule():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = [str(p.relative_to(ROOT)) for p in (ROOT / "drake_mpccbf").rglob("*") if p.is_file()]
    files = [f for f in files if "__pycache__" not in f]
    # --no-index: judge the rules themselves, also for files that are tracked already
    result = subprocess.run(
        ["git", "check-ignore", "--no-index", "--verbose", "--stdin"],
        cwd=ROOT, input="\n".join(files), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 1 and not result.stdout, f"ignored package files:\n{result.stdout}"
