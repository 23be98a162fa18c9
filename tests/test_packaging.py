"""Packaging: no package file is ignored by git, each runtime dependency is used, each extra is named when missing."""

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
        cwd=ROOT,
        input="\n".join(files),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1 and not result.stdout, f"ignored package files:\n{result.stdout}"


def _project() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


IMPORT_NAMES = {  # distribution -> the module the package imports
    "drake": "pydrake",
    "pyyaml": "yaml",
    "pillow": "PIL",
    "mcap-ros2-support": "mcap_ros2",
    "hj-reachability": "hj_reachability",
}


def _imported_modules() -> set[str]:
    import ast

    names = set()
    for path in (ROOT / "drake_mpccbf").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_every_runtime_dependency_is_imported_by_the_package():
    import re

    imported = _imported_modules()
    for requirement in _project()["dependencies"]:
        dist = re.split(r"[<>=!~ \[]", requirement, maxsplit=1)[0].lower()
        assert IMPORT_NAMES.get(dist, dist) in imported, f"{dist} is a runtime dependency the package never imports"
    assert "cvxpy" not in imported  # the tests' reference solver only: it lives in the test extra


@pytest.mark.parametrize(
    ("argv", "extra"),
    [
        (["hil", "--scenario", "paper-static", "--out", "{out}"], "hardware"),
        (["turtlebot3-emulator", "--scenario", "paper-static"], "hardware"),
        (["fit-plant", "run.mcap"], "hardware"),
        (["simulate", "--scenario", "paper-static", "--out", "{out}", "--bag"], "hardware"),
        (["compare", "--out", "{out}", "--scheduler", "tcp://127.0.0.1:8786"], "cluster"),
    ],
)
def test_a_command_without_its_extra_names_the_extra_before_any_work(argv, extra, tmp_path, monkeypatch, capsys):
    import importlib.util

    from drake_mpccbf.cli import main
    from drake_mpccbf.cli.checks import EXTRAS

    real = importlib.util.find_spec
    missing = set(EXTRAS[extra])
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in missing else real(name, *a))
    out = tmp_path / "out"
    assert main([arg.replace("{out}", str(out)) for arg in argv]) == 2
    error = capsys.readouterr().err
    assert f"needs the '{extra}' extra" in error and f"pip install '.[{extra}]'" in error, error
    assert not out.exists()
    assert extra in _project()["optional-dependencies"]


def test_the_main_job_runs_without_any_extra(tmp_path):
    import sys

    blocked = ["cyclonedds", "mcap", "mcap_ros2", "distributed", "dask", "hj_reachability", "jax", "cvxpy", "casadi"]
    code = (
        f"import sys\nfor name in {blocked!r}: sys.modules[name] = None\n"
        "from drake_mpccbf.cli import main\n"
        f"sys.exit(main(['simulate', '--scenario', 'paper-static', '--out', {str(tmp_path / 'run')!r}, "
        "'--no-figures', '--quiet', '--set', 'time_limit_s=2']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stderr  # 1: a 2 s run does not reach the goal; it ran
    assert (tmp_path / "run" / "summary.json").exists()
