"""The header of the results pages: when, at which commit, on which machine, by which command."""

import datetime
import platform
import re
import subprocess
import sys

from drake_mpccbf.runs import provenance
from drake_mpccbf.runs.provenance import results_header


def test_the_header_says_when_where_on_what_and_how():
    before = datetime.datetime.now(datetime.timezone.utc).replace(second=0, microsecond=0)
    lines = results_header(argv=["drake-mpccbf", "compare", "--out", "runs/a b"]).splitlines()
    assert [line.split(":")[0] for line in lines] == ["- date", "- commit", "- machine", "- libraries", "- command"]
    date = datetime.datetime.strptime(lines[0], "- date: %Y-%m-%d %H:%M UTC").replace(tzinfo=datetime.timezone.utc)
    assert before <= date <= datetime.datetime.now(datetime.timezone.utc)
    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=provenance.SOURCE, capture_output=True, text=True)
    head = git.stdout.strip() if git.returncode == 0 else "unknown"  # a tree exported from git has no commit
    assert re.fullmatch(rf"- commit: {head}( \+ uncommitted changes)?", lines[1])
    assert lines[2].endswith(f" cores, Python {platform.python_version()}")
    import numpy

    assert f"numpy {numpy.__version__}" in lines[3] and lines[3].startswith("- libraries: drake ")
    assert lines[4] == "- command: `drake-mpccbf compare --out 'runs/a b'`"  # quoted as a shell needs it


def test_a_script_is_named_by_its_command_line(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["benchmarks/lidar_sweep.py", "--out", "x.json"])
    assert results_header().endswith("- command: `python benchmarks/lidar_sweep.py --out x.json`\n")


def test_a_package_outside_a_checkout_has_no_commit(monkeypatch, tmp_path):
    monkeypatch.setattr(provenance, "SOURCE", tmp_path)  # site-packages: no pyproject.toml beside the package
    assert provenance.source_commit() == "unknown"
