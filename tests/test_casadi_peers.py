"""The CasADi peers of the speed benchmark solve the very problem the package solves: the benchmark's own
check (``python benchmarks/casadi_mpc.py --check``), run as its users run it."""

import dataclasses as dc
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


@pytest.mark.parametrize("peer", ["opti_ipopt_defaults", "rti_hpipm"])
def test_a_peer_drives_the_closed_loop_as_the_speed_benchmark_runs_it(peer):
    """benchmarks/solver_speed.py plugs each peer into MpcCbfPolicy: the policy's keywords must be the peers'."""
    sys.path.insert(0, str(CHECK.parent))
    from casadi_mpc import PEERS

    from drake_mpccbf.control.policy import make_policy
    from drake_mpccbf.simulation import simulate
    from drake_mpccbf.verification.solver_sweep import sweep_scenario

    scenario = dc.replace(sweep_scenario(8, 1), time_limit_s=2.0)
    problem = PEERS[peer](scenario.controller, scenario.robot, scenario.workspace)
    result = simulate(scenario, policy=make_policy(scenario, problem=problem))
    assert result.summary.fallback_steps == 0 and len(result.signals["t"]) > 15
