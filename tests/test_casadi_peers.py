"""The CasADi peers of the speed benchmark solve the very problem the package solves: the benchmark's own
check (``python benchmarks/casadi_mpc.py --check``), run as its users run it."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("casadi")

CHECK = Path(__file__).parents[1] / "benchmarks" / "casadi_mpc.py"


def test_the_peers_dynamics_rows_and_optima_match_the_package():
    result = subprocess.run([sys.executable, str(CHECK), "--check"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "solve the package's problem" in result.stdout
