"""The user's cache folder (drake_mpccbf/cache.py): compiled code lands there, never in the package, and a cache
that cannot be written costs a recompile and one warning, never a failure."""

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import drake_mpccbf.viability
from drake_mpccbf.cli import check_arguments

PACKAGE_VIABILITY = Path(drake_mpccbf.viability.__file__).parent
NOBODY = 65534  # uid and gid of "nobody" on Debian
WARNING = "cannot write the cache folder"  # the CacheWarning's text (the CLI shows warnings as one line)

QUERY = """
import json
import numpy as np
from drake_mpccbf.config import load_scenario
from drake_mpccbf.viability import kernel
tables = kernel.load_tables(kernel.spec_for(load_scenario("paper-static").robot, 0.1))
kernel.pair_values(tables, np.zeros((1, 3)), np.ones((1, 2)), np.zeros((1, 2)), np.full(1, 0.3))
kernel.proven_values(tables, np.zeros((1, 3)), np.ones((1, 2)), np.zeros((1, 2)), np.full(1, 0.3))
tables.w_and_gradient(np.ones((1, 2)), np.zeros(1), np.zeros(1, dtype=int))
inner = (kernel._trilinear, kernel._pair_value, kernel._table_of, kernel._speed_table, kernel._obstacle_frame,
    kernel._proven_pair, kernel._proven_w, kernel._cell_w, kernel._segment_distance)
functions = inner + (kernel._w_and_gradient, kernel._pair_loop, kernel._proven_loop)
print(json.dumps([[f.stats.cache_path, sum(f.stats.cache_hits.values())] for f in functions]))
"""


def _environment(**values: str) -> dict:
    """This process's environment without any cache setting, then ``values``."""
    env = {k: v for k, v in os.environ.items() if k not in ("DRAKE_MPCCBF_CACHE", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR")}
    return env | values


def _run(args: list[str], env: dict, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from drake_mpccbf.cli import main; sys.exit(main(sys.argv[1:]))", *args]


def _one_second_run(out: Path) -> list[str]:
    """The command line simulating paper-static for 1 s into ``out``, quietly and without figures."""
    settings = ["--set", "time_limit_s=1", "--no-figures", "--quiet"]
    return _cli("simulate", "--scenario", "paper-static", "--out", str(out), *settings)


def _compiled_files_in_package() -> dict[Path, tuple[int, int]]:
    return {
        p: (p.stat().st_mtime_ns, p.stat().st_size)
        for ext in ("nbi", "nbc")
        for p in PACKAGE_VIABILITY.rglob(f"*.{ext}")
    }


def test_compiled_code_is_cached_in_the_cache_folder_never_in_the_package(tmp_path):
    before = _compiled_files_in_package()
    env = _environment(DRAKE_MPCCBF_CACHE=str(tmp_path / "cache"))
    for _ in range(2):  # the second process loads what the first one compiled
        result = _run([sys.executable, "-c", QUERY], env)
        assert result.returncode == 0 and WARNING not in result.stderr, result.stderr[-2000:]
        stats = json.loads(result.stdout.splitlines()[-1])
        for path, _ in stats:
            assert path is not None and Path(path).is_relative_to(tmp_path / "cache" / "numba"), path
    assert all(hits > 0 for _, hits in stats[-3:])  # those called from Python (the others are compiled into them)
    assert len(list((tmp_path / "cache" / "numba").rglob("*.nbi"))) == len(stats)
    assert len(list((tmp_path / "cache" / "numba").rglob("*.nbc"))) >= len(stats)
    assert _compiled_files_in_package() == before  # nothing written beside the module


def test_an_unwritable_cache_compiles_in_memory_with_one_warning(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    folder = blocker / "cache"  # a folder under a file cannot be made, not even by root
    env = _environment(DRAKE_MPCCBF_CACHE=str(folder))
    show = _run(_cli("show-scenario", "paper-static"), env)
    assert show.returncode == 0 and "barrier: viability" in show.stdout, show.stderr[-2000:]
    run = _run(_one_second_run(tmp_path / "run"), env)
    assert run.returncode in (0, 1) and "Traceback" not in run.stderr, run.stderr[-2000:]
    assert (tmp_path / "run" / "summary.json").exists()
    for result in (show, run):
        assert result.stderr.count(WARNING) == 1, result.stderr[-2000:]
        assert str(folder / "numba") in result.stderr and "DRAKE_MPCCBF_CACHE" in result.stderr


def _unreachable_by_others(path: Path) -> Path | None:
    """The first folder on ``path``'s chain that another user cannot enter (no o+x), or None."""
    for folder in [*reversed(Path(os.path.realpath(path)).parents)]:
        if not folder.stat().st_mode & 0o001:
            return folder
    return None


def test_a_user_who_can_write_neither_home_nor_the_package_can_simulate():
    """A non-root user of a root install with a read-only HOME: nowhere to cache, the run still goes."""
    if os.geteuid() != 0:
        pytest.skip("needs root, to run the simulation as another user (uid 65534)")
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("needs setpriv (util-linux) to run as another user")
    for needed in (Path(sys.executable), PACKAGE_VIABILITY):
        blocked = _unreachable_by_others(needed)
        if blocked is not None:
            pytest.skip(f"uid {NOBODY} cannot reach {needed}: {blocked} is mode {blocked.stat().st_mode & 0o777:o}")
    with tempfile.TemporaryDirectory(prefix="drake-mpccbf-nobody-") as top:
        top = Path(top)
        top.chmod(0o755)
        home, out = top / "home", top / "out"
        home.mkdir(mode=0o555)  # root's: read-only to uid 65534
        out.mkdir()
        os.chown(out, NOBODY, NOBODY)
        as_nobody = [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
        env = _environment(HOME=str(home))
        probe = _run([*as_nobody, sys.executable, "-c", "import drake_mpccbf.config"], env, cwd=top)
        if probe.returncode != 0:
            pytest.skip(f"uid {NOBODY} cannot import drake_mpccbf here: {probe.stderr.strip().splitlines()[-1:]}")
        run = _run([*as_nobody, *_one_second_run(out / "run")], env, cwd=top)
        assert run.returncode in (0, 1) and "Traceback" not in run.stderr, run.stderr[-2000:]
        assert (out / "run" / "summary.json").exists()
        assert run.stderr.count(WARNING) == 1 and str(home / ".cache" / "drake_mpccbf") in run.stderr, run.stderr
        assert not list(home.iterdir())


def test_kernels_refuses_an_unwritable_cache_before_any_work(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("DRAKE_MPCCBF_CACHE", str(blocker / "cache"))
    out = tmp_path / "out"
    assert check_arguments(["kernels", "--out", str(out), "--shape", "17", "17", "12"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "drake-mpccbf kernels: error:" in error, error
    assert str(blocker / "cache" / "kernels") in error and "DRAKE_MPCCBF_CACHE" in error
    assert not out.exists()  # refused before the output folder was made
