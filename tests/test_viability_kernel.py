"""The viability kernel: the build against cases solvable by hand and the continuous kernel, the queries, the files."""

import dataclasses as dc
import hashlib
import json
import os
import subprocess
import sys

import hypothesis
import hypothesis.strategies as st
import numpy as np
import pytest

from drake_mpccbf.cli import check_arguments, main
from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse
from drake_mpccbf.verification.certificate import certify
from drake_mpccbf.verification.invariance import kernel_class, one_step_feasible
from drake_mpccbf.verification.invariance_report import INSIDE, OUTSIDE
from drake_mpccbf.viability.build import build_tables, fallback_rollouts
from drake_mpccbf.viability.discrete import cell_distances
from drake_mpccbf.viability.kernel import (
    BEYOND_PENALTY_S,
    SHIPPED,
    W_RESOLUTION,
    BeyondTablesWarning,
    KernelSpec,
    KernelTables,
    KernelTablesMissing,
    input_grid,
    load_tables,
    pair_values,
    proven_pair_values,
    proven_values,
    spec_for,
    viability_values,
)

LIMITS = load_scenario("paper-static").robot


def _box_spec(v_max: float, omega_max: float) -> KernelSpec:
    """The tables' spec for the input box |v| <= v_max, |omega| <= omega_max at dt 0.1 s."""
    return spec_for(RobotLimits(v_max=v_max, omega_max=omega_max), 0.1)


CONTINUOUS = """
import dataclasses as dc
import sys
import numpy as np
from drake_mpccbf.viability.build import continuous_avoid_value
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.viability.kernel import spec_for
spec = dc.replace(spec_for(RobotLimits(), 0.1), box=2.0, shape=(41, 41, 36))
axes, W, residual, _ = continuous_avoid_value(spec, 0.4)
np.savez(sys.argv[1], x=axes[0], y=axes[1], theta=axes[2], W=W, residual=residual)
"""


def _in_a_subprocess(code: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run JAX in its own process: JAX is multithreaded, and the tests fork worker pools afterwards."""
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    return result


COARSE = dc.replace(spec_for(LIMITS, 0.1), speeds=(0.0, 0.4), box=2.0, shape=(41, 41, 36))


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """Tables built on a coarse grid, saved and loaded: a static obstacle and every speed up to 0.4 m/s, faster
    than the robot."""
    tables, _ = build_tables(COARSE, progress=False)
    path = tables.save(tmp_path_factory.mktemp("coarse") / "tables.npz")
    return KernelTables.load(path, spec=COARSE)


@pytest.fixture(scope="module")
def shipped():
    return load_tables(spec_for(LIMITS, 0.1))


def _cell_distances(tables: KernelTables) -> np.ndarray:
    return cell_distances(tables.x, tables.y, 1)


def test_static_obstacle_kernel_is_the_safe_set(coarse):
    """Standing still is always admissible against a static obstacle: each cell keeps its least distance, at
    once."""
    np.testing.assert_allclose(
        coarse.cells[0], np.broadcast_to(_cell_distances(coarse), coarse.cells[0].shape), atol=W_RESOLUTION
    )
    assert coarse.sweeps[0] == 1
    assert np.all(coarse.cells <= _cell_distances(coarse) + 1e-12)  # the kernel lies inside the safe set


def test_fast_head_on_obstacle_has_a_non_viable_band_in_front_only(coarse):
    """At 0.4 m/s, faster than the robot's 0.22, states just ahead of the obstacle cannot escape; behind it
    the obstacle runs away, so there V = ||p|| - R."""
    R, theta = 0.45, np.linspace(-np.pi, np.pi, 24, endpoint=False)
    ahead = np.column_stack([np.full(24, R + 0.05), np.zeros(24), theta])  # 5 cm outside, on its path
    behind = ahead * [-1, 1, 1]
    velocity = np.tile([0.4, 0.0], (24, 1))
    V_ahead = proven_pair_values(coarse, ahead, np.zeros((24, 2)), velocity, R)
    V_behind = proven_pair_values(coarse, behind, np.zeros((24, 2)), velocity, R)
    assert np.all(V_ahead < 0)  # in the safe set, yet doomed whatever the heading
    assert np.all((V_behind <= 0.05) & (V_behind > 0.0))  # at most the distance, and inside: it runs away


def test_the_kernel_lies_inside_the_continuous_time_kernel(coarse, tmp_path):
    """The discrete plant holds each command for dt, where the continuous plant may change it at any time: the
    proven W can be no larger than hj-reachability's continuous W (up to the level-set solve's own error), at the
    grid's nodes, the speed at the interval's top."""
    path = tmp_path / "continuous.npz"
    _in_a_subprocess(CONTINUOUS, str(path))
    with np.load(path) as data:
        W = data["W"]
        assert float(data["residual"]) < 1e-4
    rng = np.random.default_rng(0)
    nodes = rng.integers([0, 0, 0], W.shape, (3000, 3))
    z = np.column_stack([coarse.x[nodes[:, 0]], coarse.y[nodes[:, 1]], coarse.theta[nodes[:, 2]]])
    near = np.hypot(z[:, 0], z[:, 1]) < 1.5
    proven = proven_pair_values(coarse, z, np.zeros((3000, 2)), np.tile([0.4, 0.0], (3000, 1)), 0.0)
    continuous = W[nodes[:, 0], nodes[:, 1], nodes[:, 2]]
    assert np.all(proven[near] <= continuous[near] + 0.02)
    assert np.mean(proven[near] >= continuous[near] - 0.2) > 0.9  # and not far below it, mostly (one wide interval)


def test_shipped_tables_lie_inside_the_safe_set_and_are_exact_for_a_static_obstacle(shipped):
    assert shipped.spec == spec_for(LIMITS, 0.1)
    distance = _cell_distances(shipped)
    assert np.all(shipped.cells <= distance + 1e-12)
    np.testing.assert_allclose(shipped.cells[0], np.broadcast_to(distance, shipped.cells[0].shape), atol=W_RESOLUTION)


def test_the_smooth_value_is_the_proven_one_at_the_nodes_and_follows_it_between(shipped):
    rng = np.random.default_rng(2)
    nodes = rng.integers([0, 0, 0], shipped.nodes.shape[1:], (500, 3))
    z = np.column_stack([shipped.x[nodes[:, 0]], shipped.y[nodes[:, 1]], shipped.theta[nodes[:, 2]]])
    velocity = np.tile([0.2, 0.0], (500, 1))  # table 4's top speed: its nodes' own
    inside = np.abs(z[:, 0]) < shipped.spec.box
    smooth, _, _ = pair_values(shipped, z, np.zeros((500, 2)), velocity, 0.45)
    proven = proven_pair_values(shipped, z, np.zeros((500, 2)), velocity, 0.45)
    np.testing.assert_allclose(smooth[inside], proven[inside], atol=W_RESOLUTION + 1e-9)
    z = np.column_stack([rng.uniform(-2, 2, 3000), rng.uniform(-2, 2, 3000), rng.uniform(-4, 4, 3000)])
    velocities = rng.uniform(-0.35, 0.35, (3000, 2))
    smooth, _, _ = pair_values(shipped, z, np.zeros((3000, 2)), velocities, 0.45)
    proven = proven_pair_values(shipped, z, np.zeros((3000, 2)), velocities, 0.45)
    assert np.median(np.abs(smooth - proven)) < 0.01
    assert abs(np.mean(smooth >= 0) - np.mean(proven >= 0)) < 0.02


def test_V_is_W_minus_R_for_every_radius(shipped):
    rng = np.random.default_rng(0)
    z = np.column_stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)])
    centres, velocities = np.zeros((200, 2)), np.tile([0.0, 0.3], (200, 1))
    small, g_small, _ = pair_values(shipped, z, centres, velocities, np.full(200, 0.3))
    large, g_large, _ = pair_values(shipped, z, centres, velocities, np.full(200, 0.6))
    np.testing.assert_allclose(small - large, 0.3, atol=1e-12)
    np.testing.assert_array_equal(g_small, g_large)
    small = proven_pair_values(shipped, z, centres, velocities, np.full(200, 0.3))
    large = proven_pair_values(shipped, z, centres, velocities, np.full(200, 0.6))
    np.testing.assert_allclose(small - large, 0.3, atol=1e-12)


def test_query_gradient_matches_finite_differences_away_from_kinks(shipped):
    rng = np.random.default_rng(1)
    z = np.column_stack([rng.uniform(-1.5, 1.5, 300), rng.uniform(-1.5, 1.5, 300), rng.uniform(-3, 3, 300)])
    centres, velocities, radii = np.zeros((300, 2)), np.tile([0.25, -0.1], (300, 1)), np.full(300, 0.45)
    _, gradient, _ = pair_values(shipped, z, centres, velocities, radii)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = 1e-7
        plus = pair_values(shipped, z + step, centres, velocities, radii)[0]
        minus = pair_values(shipped, z - step, centres, velocities, radii)[0]
        fd = (plus - minus) / 2e-7
        smooth = np.abs(fd - gradient[:, axis]) < 1e-3  # a cell face between the two points is a kink
        assert smooth.mean() > 0.95
        np.testing.assert_allclose(fd[smooth], gradient[smooth, axis], atol=1e-5)


def test_world_frame_query_rotates_with_the_obstacle(shipped):
    """The same relative situation, rotated by 90 degrees in the world, has the same V."""
    z = np.array([[0.6, 0.1, 0.4]])
    V = viability_values(shipped, z, np.zeros((1, 2)), np.array([[0.3, 0.0]]), np.array([0.45])).V
    turned = np.array([[-0.1, 0.6, 0.4 + np.pi / 2]])
    V_turned = viability_values(shipped, turned, np.zeros((1, 2)), np.array([[0.0, 0.3]]), np.array([0.45])).V
    np.testing.assert_allclose(V, V_turned, atol=1e-9)
    proven = proven_values(shipped, z, np.zeros((1, 2)), np.array([[0.3, 0.0]]), np.array([0.45]))
    turned = proven_values(shipped, turned, np.zeros((1, 2)), np.array([[0.0, 0.3]]), np.array([0.45]))
    np.testing.assert_allclose(proven, turned, atol=1e-9)


def test_each_table_serves_its_speed_interval_and_above_the_top_the_top_table_less_a_penalty(shipped):
    """A table covers every speed in (speeds[t - 1], speeds[t]]: one table from 0.3 exclusive to 0.35, the next
    from there; above the top speed the top table less the penalty, never safer."""
    z = np.array([[0.7, 0.0, np.pi]])

    def smooth(s: float) -> float:
        return pair_values(shipped, z, np.zeros((1, 2)), np.array([[s, 0.0]]), np.array([0.45]))[0][0]

    assert smooth(0.301) == smooth(0.325) == smooth(0.35) != smooth(0.30)
    with pytest.warns(BeyondTablesWarning, match="faster than the kernel tables' top speed"):
        V, _, beyond = pair_values(shipped, z, np.zeros((1, 2)), np.array([[0.9, 0.0]]), np.array([0.45]))
    assert beyond[0] and V[0] == pytest.approx(smooth(0.5) - BEYOND_PENALTY_S * 0.4)
    top = proven_pair_values(shipped, z, np.zeros((1, 2)), np.array([[0.5, 0.0]]), 0.45)[0]
    with pytest.warns(BeyondTablesWarning):
        above = proven_pair_values(shipped, z, np.zeros((1, 2)), np.array([[0.5 + 1e-7, 0.0]]), 0.45)[0]
    assert above <= top + 1e-9  # no jump at the top speed


def test_V_is_continuous_at_the_edge_of_the_grid(shipped):
    """Outside the box W is taken at the box's nearest point: V = ||p|| - R there would be 1.7 m above the table
    3 m ahead of a 0.5 m/s obstacle, and every command would fail the condition on V at the edge."""
    z = np.array([[2.999, 0.0, 0.0], [3.001, 0.0, 0.0], [3.5, 0.0, 0.0]])
    V, gradient, _ = pair_values(shipped, z, np.zeros((3, 2)), np.tile([0.5, 0.0], (3, 1)), np.full(3, 0.5))
    assert abs(V[0] - V[1]) < 0.01 and V[2] == pytest.approx(V[1])
    assert gradient[1, 0] == 0.0  # no gradient across the edge


def test_missing_tables_say_how_to_build_them():
    spec = _box_spec(0.21, 2.6)
    with pytest.raises(KernelTablesMissing, match="drake-mpccbf kernels"):
        load_tables(spec)


def test_the_escape_policy_keeps_every_inside_state_out_and_the_check_is_not_vacuous(coarse):
    """Rollouts of the discrete plant under the kernel's escape policy for 20 s: none started inside enters the
    keep-out circle; started outside, some do."""
    rng = np.random.default_rng(4)
    n = 400
    R = rng.uniform(0.25, 0.8, n)
    distance, bearing = R + rng.uniform(0.0, 0.6, n), rng.uniform(-np.pi, np.pi, n)
    z = np.column_stack([distance * np.cos(bearing), distance * np.sin(bearing), rng.uniform(-np.pi, np.pi, n)])
    speed = rng.choice([0.0, 0.1, 0.25, 0.4], n)
    heading = rng.uniform(-np.pi, np.pi, n)
    velocities = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    V = proven_pair_values(coarse, z, np.zeros((n, 2)), velocities, R)
    worst = fallback_rollouts(coarse, z, velocities, R, duration_s=20.0)
    inside = V >= 0
    assert inside.sum() > 100 and not np.any(worst[inside] < 0)
    assert np.any(worst[~inside] < 0)


def test_certificate_proves_every_cell_of_built_tables_and_lists_a_cell_built_to_be_unprovable(coarse):
    certificate = certify(coarse)
    assert certificate.unproven_count == 0 and certificate.proven_fraction == 1.0
    assert all(t.cells == t.proven for t in certificate.tables)
    cells = coarse.cells.copy()
    cells[1, 30, 20, 5] = cells[1, 30, 20, 5] + 0.1  # more than any command can keep from there
    tampered = certify(dc.replace(coarse, cells=cells))
    assert tampered.unproven_count == 1
    (cell,) = tampered.unproven
    assert (cell.table, cell.cell) == (1, (30, 20, 5)) and cell.best_m < cell.W_m


def test_input_grid_keeps_a_polygon_inside_itself():
    spec = KernelSpec(input_vertices=((0.21, 0.0), (0.0, 2.6), (-0.21, 0.0), (0.0, -2.6)))  # |v| + 0.08|w| <= 0.21
    inputs = input_grid(spec)
    assert np.all(np.abs(inputs[:, 0]) / 0.21 + np.abs(inputs[:, 1]) / 2.6 <= 1 + 1e-9)
    assert len(inputs) > 4


def test_one_step_infeasibility_is_decided_in_closed_form():
    def truth(velocity) -> SafetyContext:  # an obstacle at the origin, its keep-out 0.45 m; the robot at 0.22 m/s
        obstacles = ObstacleList(0.0, (Obstacle(np.zeros(2), 0.15, np.array(velocity)),))
        return SafetyContext(
            obstacles=obstacles, radii=np.array([0.45]), t=0.0, dt=0.1, gamma=0.2, limits=RobotLimits()
        )

    z = np.array([0.46, 0.0, 0.0])  # 1 cm outside the keep-out circle, facing away from the obstacle
    assert one_step_feasible(truth([0.0, 0.0]), z)  # braking keeps h
    charging = truth([0.5, 0.0])  # it moves 5 cm toward the robot in one step; the robot 2.2 cm
    assert not one_step_feasible(charging, z)
    side = np.array([0.0, 0.46, 0.0])  # the robot facing across the obstacle's path cannot gain distance
    assert not one_step_feasible(truth([0.0, 0.5]), side)
    # Facing the obstacle 1 cm out, braking keeps h; with a 0.2 s lag from 0.22 m/s forward the step's mean speed
    # is at least 0.126 m/s whatever the command, and no command keeps it.
    facing = np.array([0.46, 0.0, np.pi])
    assert one_step_feasible(truth([0.0, 0.0]), facing)
    lagged = dc.replace(truth([0.0, 0.0]), response=CommandResponse(np.array([0.22, 0.0]), 0.2))
    assert not one_step_feasible(lagged, facing)


def test_kernel_class_of_states(shipped):
    far = ObstacleList(0.0, (Obstacle(np.array([3.0, 0.0]), 0.15, np.zeros(2)),))
    assert kernel_class(shipped, np.zeros(3), far, np.array([0.45]))[0] == INSIDE
    charging = ObstacleList(0.0, (Obstacle(np.array([0.5, 0.0]), 0.15, np.array([-0.45, 0.0])),))
    assert kernel_class(shipped, np.zeros(3), charging, np.array([0.45]))[0] == OUTSIDE


def test_kernels_command_builds_caches_certifies_and_reports(tmp_path):
    env = dict(os.environ, DRAKE_MPCCBF_CACHE=str(tmp_path / "cache"))
    out = tmp_path / "out"
    cli = "import sys; from drake_mpccbf.cli import main; sys.exit(main(sys.argv[1:]))"
    argv = ["kernels", "--out", str(out), "--shape", "17", "17", "12", "--quiet"]
    run = _in_a_subprocess(cli, *argv, env=env)
    report = json.loads((out / "kernels.json").read_text())
    spec = dc.replace(spec_for(LIMITS, 0.1), shape=(17, 17, 12))
    assert report["key"] == spec.key() and (tmp_path / "cache" / "kernels" / f"{spec.key()}.npz").exists()
    assert len(report["tables"]) == 11 and all(t["sweeps"] >= 1 for t in report["tables"])
    assert (out / "kernel_slices.png").stat().st_size > 10_000
    certificate = json.loads((out / "certificate.json").read_text())
    assert certificate["key"] == spec.key() and certificate["unproven_count"] == 0
    tables = KernelTables.load(tmp_path / "cache" / "kernels" / f"{spec.key()}.npz", spec=spec)
    assert tables.cells.shape == (11, 16, 16, 12) and tables.build == report["build"]
    assert "0 of 33792 cells unproven" in run.stdout


def test_no_jax_in_the_controllers_path():
    """Simulating with the viability barrier never imports JAX (the query is numpy and numba)."""
    code = (
        "import sys; from drake_mpccbf.config import load_scenario; from drake_mpccbf.simulation import simulate;"
        "simulate(load_scenario('paper-static', overrides=['controller.barrier=viability', 'time_limit_s=1']));"
        "assert 'jax' not in sys.modules and 'hj_reachability' not in sys.modules, 'JAX imported'"
    )
    _in_a_subprocess(code)


def test_poses_against_obstacles_and_pairs_give_the_same_values(shipped):
    """viability_values' broadcast (one velocity and radius per obstacle, centres per pose or shared) against
    pair_values on the same (pose, obstacle) pairs listed one by one."""
    rng = np.random.default_rng(3)
    z = rng.uniform(-2, 2, (7, 3))
    centres = rng.uniform(-2, 2, (7, 4, 2))
    velocities = np.array([[0.0, 0.0], [0.12, -0.05], [-0.3, 0.2], [0.0, 0.45]])
    radii = np.array([0.3, 0.45, 0.5, 0.6])
    values = viability_values(shipped, z, centres, velocities, radii)
    V, gradient, _ = pair_values(
        shipped, np.repeat(z, 4, axis=0), centres.reshape(-1, 2), np.tile(velocities, (7, 1)), np.tile(radii, 7)
    )
    np.testing.assert_array_equal(values.V, V.reshape(7, 4))
    np.testing.assert_array_equal(values.gradient, gradient.reshape(7, 4, 3))
    shared = viability_values(shipped, z, centres[0], velocities, radii)  # centres (M, 2) serve every pose
    np.testing.assert_array_equal(
        shared.V, viability_values(shipped, z, np.broadcast_to(centres[0], (7, 4, 2)), velocities, radii).V
    )


def test_no_obstacle_gives_empty_values(shipped):
    """No obstacle (the MPC's step with an empty view) gives empty values, not a failed reshape in the compiled
    query."""
    for centres in (np.zeros((0, 2)), np.zeros((5, 0, 2))):
        values = viability_values(shipped, np.zeros((5, 3)), centres, np.zeros((0, 2)), np.zeros(0))
        assert values.V.shape == (5, 0) and values.gradient.shape == (5, 0, 3) and values.beyond_tables.shape == (0,)


def test_inconsistent_shapes_are_refused_and_bad_numbers_give_nan(shipped):
    """The compiled loop does not check bounds: the wrappers refuse shapes it would read past, and a NaN pose
    or centre gives NaN, never a value read at an arbitrary table index."""
    z = np.zeros((2, 3))
    with pytest.raises(ValueError, match="centres must be"):
        viability_values(shipped, z, np.ones((2, 3, 2)), np.zeros((2, 2)), np.full(2, 0.3))  # 3 obstacles' centres
    with pytest.raises(ValueError, match="centres must be"):
        viability_values(shipped, z, np.ones((3, 2, 2)), np.zeros((2, 2)), np.full(2, 0.3))  # 3 poses' centres
    with pytest.raises(ValueError):
        pair_values(shipped, np.zeros((4, 3)), np.ones((3, 2)), np.zeros((4, 2)), np.full(4, 0.3))
    V, _, _ = pair_values(shipped, np.zeros((3, 3)), np.ones((3, 2)), np.zeros((1, 2)), np.array([0.2, 0.3, 0.4]))
    np.testing.assert_allclose(np.diff(V), [-0.1, -0.1])  # one radius per pair, not the first for all
    values = viability_values(shipped, np.array([[np.nan, 0.0, 0.0], [0.5, 0.5, 0.0]]), [[1.0, 1.0]], [[0.1, 0.0]], 0.3)
    assert np.isnan(values.V[0, 0]) and np.all(np.isnan(values.gradient[0, 0])) and np.isfinite(values.V[1, 0])


# ---------------------------------------------------------------- table files: they prove what they are

SHIPPED_SHA256 = {  # of the cells as stored (uint16) in the shipped files, as built
    "4e46ad114ab8e98b": "0a7c9f2af2493035d37fec5f7f5217d9646d7c5b74085c1c47bd3a5ea28658a8",
    "545dcf1b9547d887": "e5ec8327a9ff4f02c4fb3abaa6287a39f1a290cac7afbc4e0be9553abf10986f",
}


def test_shipped_tables_carry_their_spec_build_settings_and_a_checksum_that_verifies():
    files = sorted(SHIPPED.glob("*.npz"))
    assert sorted(f.stem for f in files) == sorted(SHIPPED_SHA256)
    for path in files:
        with np.load(path) as data:
            assert {"spec", "build", "sha256"} <= set(data.files)
            assert hashlib.sha256(data["cells"].tobytes()).hexdigest() == SHIPPED_SHA256[path.stem]  # unchanged
        tables = KernelTables.load(path)  # checks the checksum
        assert tables.spec.key() == path.stem and load_tables(tables.spec).spec == tables.spec
        assert tables.build["rounding"] == "down" and "fixed point" in tables.build["method"]


def _cached_table(monkeypatch, tmp_path, spec: KernelSpec, content: bytes):
    """``content`` written in a cache folder as the table file of ``spec``; its path."""
    monkeypatch.setenv("DRAKE_MPCCBF_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "cache" / "kernels" / f"{spec.key()}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content)
    return path


def _one_clear_error(path, spec: KernelSpec, what: str) -> str:
    with pytest.raises(ValueError) as raised:
        load_tables(spec)
    message = str(raised.value)
    assert isinstance(raised.value, KernelTablesMissing) and "\n" not in message
    assert str(path) in message and what in message and "drake-mpccbf kernels" in message, message
    return message


def test_a_table_copied_under_a_slower_robots_key_is_refused(tmp_path, monkeypatch):
    """The Burger's box table (0.22 m/s) named as a 0.15 m/s robot's: a larger kernel than that robot has."""
    slower = _box_spec(0.15, 2.0)
    path = _cached_table(monkeypatch, tmp_path, slower, (SHIPPED / "4e46ad114ab8e98b.npz").read_bytes())
    _one_clear_error(path, slower, "built for another spec")


def test_a_damaged_table_file_is_one_clear_error(tmp_path, monkeypatch):
    shipped = (SHIPPED / "4e46ad114ab8e98b.npz").read_bytes()
    flipped = bytearray(shipped)
    flipped[len(shipped) // 2] ^= 0xFF
    cases = {
        "truncated": shipped[: len(shipped) // 2],
        "random": np.random.default_rng(0).bytes(5000),
        "one byte flipped": bytes(flipped),
    }
    for k, (case, content) in enumerate(cases.items()):
        spec = _box_spec(0.15, 2.0 + 0.1 * k)
        path = _cached_table(monkeypatch, tmp_path, spec, content)
        assert "damaged" in _one_clear_error(path, spec, ""), case


def test_an_edited_table_is_caught_by_its_checksum(tmp_path, monkeypatch):
    """A well-formed file whose cells were changed after it was written: only the checksum can tell."""
    spec = _box_spec(0.15, 1.9)
    with np.load(SHIPPED / "4e46ad114ab8e98b.npz") as data:
        entries = {name: data[name] for name in data.files}
    entries["cells"] = entries["cells"] + np.uint16(500)  # 5 cm more kernel everywhere
    entries["spec"] = np.asarray(json.dumps(dc.asdict(spec)))  # and the name's spec
    path = _cached_table(monkeypatch, tmp_path, spec, b"")
    np.savez_compressed(path, **entries)
    _one_clear_error(path, spec, "sha256")


def test_simulate_with_a_damaged_table_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    scenario = load_scenario("paper-static", overrides=["robot.v_max=0.2"])
    spec = spec_for(scenario.robot, scenario.controller.dt)
    path = _cached_table(monkeypatch, tmp_path, spec, (SHIPPED / "4e46ad114ab8e98b.npz").read_bytes()[:1000])
    argv = ["simulate", "--scenario", "paper-static", "--set", "robot.v_max=0.2", "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("drake-mpccbf simulate: error:") and str(path) in error, error


def test_kernels_refuses_a_grid_too_large_for_the_machine_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    assert check_arguments(["kernels", "--out", str(out), "--shape", "100000", "100000", "100000"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--shape 100000 100000 100000" in error and "GiB" in error, error
    assert not out.exists()  # refused before the output folder was made


@hypothesis.settings(max_examples=300, deadline=None)
@hypothesis.given(lo=st.floats(-10.0, 10.0), width=st.floats(0.0, 3.0))
def test_the_interval_bounds_of_cos_and_sin_hold_and_are_tight(lo, width):
    """The build's and the certificate's bounds of cos and sin over [lo, lo + width] (their own code each)
    contain every value there and reach its extremes."""
    from drake_mpccbf.verification.certificate import _cos_sin_bounds
    from drake_mpccbf.viability.discrete import cos_sin_ranges

    angles = np.linspace(lo, lo + width, 2001)
    for bounds in (cos_sin_ranges(lo, lo + width), _cos_sin_bounds(lo, lo + width)):
        c_min, c_max, s_min, s_max = bounds
        assert c_min <= np.cos(angles).min() and np.cos(angles).max() <= c_max
        assert s_min <= np.sin(angles).min() and np.sin(angles).max() <= s_max
        assert np.cos(angles).min() - c_min < 1e-5 and c_max - np.cos(angles).max() < 1e-5
        assert np.sin(angles).min() - s_min < 1e-5 and s_max - np.sin(angles).max() < 1e-5
