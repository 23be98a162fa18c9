"""The viability kernel's claims at the states an independent check found against an earlier, sampled kernel.

The check rebuilt the tables with hj-reachability from its own dynamics and searched for escapes with the discrete
plant (dt 0.1 s, commands held). Its states are quoted to the digits it gave. Each test runs the package's own
fallback (``SafetyContext.fallback``, the MPC failing at every step) in closed loop on eq. (1), one obstacle at
constant velocity, for 40 s. The kernel is proven now (viability/discrete.py): these are its checks by sampling.
"""

from dataclasses import replace as dc_replace

import numpy as np
import pytest

from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import FallbackSource
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.viability.build import fallback_rollouts
from drake_mpccbf.viability.kernel import (
    BEYOND_PENALTY_S,
    BeyondTablesWarning,
    escape_scores,
    load_tables,
    proven_pair_values,
    proven_values,
    spec_for,
)

BOX = RobotLimits()
POLYGON = RobotLimits(wheel_speed_max=0.2097)  # the Burger's wheels
DT = 0.1


def tables_of(limits: RobotLimits):
    return load_tables(spec_for(limits, DT))


def value(limits: RobotLimits, z, centre, velocity, radius: float) -> float:
    """The proven V [m]: >= 0 is inside the kernel."""
    V = proven_pair_values(tables_of(limits), np.array([z]), np.array([centre]), np.array([velocity]), radius)
    return float(V[0])


def safety_at(limits: RobotLimits, t: float, centre, velocity, radius: float) -> SafetyContext:
    """The step at time t [s] against one obstacle that was at ``centre`` at t = 0, moving at ``velocity``."""
    centre, velocity = np.asarray(centre, dtype=float), np.asarray(velocity, dtype=float)
    obstacles = ObstacleList(t, (Obstacle(centre + velocity * t, 0.01, velocity),))
    return SafetyContext(
        obstacles=obstacles,
        radii=np.array([radius]),
        t=t,
        dt=DT,
        gamma=0.2,
        limits=limits,
        kernel=tables_of(limits),
    )


def fallback_closed_loop(limits: RobotLimits, z, centre, velocity, radius: float, *, seconds: float = 40.0):
    """The fallback's commands sent every step from pose z: (the smallest ||p - c|| - R after a step [m], the
    fallback sources used)."""
    z, worst, sources = np.asarray(z, dtype=float), np.inf, set()
    for k in range(round(seconds / DT)):
        choice = safety_at(limits, k * DT, centre, velocity, radius).fallback(
            z, shifted_plan=None, reference_input=np.zeros(2)
        )
        sources.add(choice.source)
        z = unicycle_step(z, choice.command, DT)
        here = np.asarray(centre) + np.asarray(velocity) * (k + 1) * DT
        worst = min(worst, float(np.linalg.norm(z[:2] - here)) - radius)
    return worst, sources


# The box (the paper's input set), 0.5 m/s: the greedy one-step choice of the sampled kernel dithered between the
# two sides of the ridge ahead of the obstacle and entered the keep-out circle 1.5 mm deep from its V = 0.0561.
BOX_RIDGE = dict(
    z=(-0.484078, -0.370590, 2.043903), centre=(-1.177809, 0.428221), velocity=(0.318829, -0.385160), radius=0.41734
)
# The box at 0.3 m/s: inside the sampled kernel, yet no command met (19) on its V: the best gave 0.04200 < 0.0450.
BOX_ONE_STEP = dict(
    z=(-0.790732, 1.996174, -2.342736), centre=(-0.832370, 1.530027), velocity=(0.035548, 0.297886), radius=0.290405
)
# The wheel-limit polygon at 0.25 m/s: the sampled kernel's V = 0.02005 (delta 0.02 called it viable), with no
# escape under the hardest search (beam width 1,024).
POLYGON_DOOMED = dict(
    z=(-0.129472, -0.514935, -1.569145), centre=(0.297037, -0.562211), velocity=(-0.245615, 0.046618), radius=0.30249
)


def test_above_the_top_speed_no_state_looks_safer():
    """The quoted ridge state's obstacle moves at 0.5 m/s to six digits, a hair above the top table: V must not
    jump to the safe set's ||p|| - R (+0.64 m), and a faster obstacle costs at least ``BEYOND_PENALTY_S`` per m/s
    (its path is judged at its own speed too)."""
    case = BOX_RIDGE
    direction = np.asarray(case["velocity"]) / np.linalg.norm(case["velocity"])
    top = value(BOX, case["z"], case["centre"], 0.5 * direction, case["radius"])
    with pytest.warns(BeyondTablesWarning, match="top speed"):
        hair = value(BOX, case["z"], case["centre"], case["velocity"], case["radius"])
    assert abs(hair - top) < 1e-5
    with pytest.warns(BeyondTablesWarning, match="top speed"):
        faster = value(BOX, case["z"], case["centre"], 0.6 * direction, case["radius"])
    assert faster <= top - BEYOND_PENALTY_S * 0.1 + 1e-12


def test_the_fallback_keeps_the_ridge_state_out_of_the_keep_out():
    case = dict(BOX_RIDGE)
    case["velocity"] = tuple(0.5 * np.asarray(case["velocity"]) / np.linalg.norm(case["velocity"]))  # the table's
    start = value(BOX, **case)  # -0.034 m: the proven kernel does not claim it (the proof's grid is coarser)
    worst, sources = fallback_closed_loop(BOX, **case)
    assert worst >= 0.0, (start, worst)  # yet the fallback keeps it out, without dithering across the ridge
    assert FallbackSource.KERNEL_ESCAPE in sources  # the escape policy did the work


@pytest.mark.parametrize("limits", [BOX, POLYGON], ids=["box", "polygon"])
def test_inside_the_kernel_a_command_meets_the_one_step_condition_on_V(limits):
    """(19) on the proven V, with any gamma, is implied by the kernel: its witness's first command does not lower V.
    The quoted state (where no command met (19) on the sampled kernel's V) is just outside the proven kernel, so the
    claim is checked at the inside states around it, near the kernel's edge: each has a command of the kernel's
    grid that keeps V, and the check passes one."""
    case = BOX_ONE_STEP
    tables = tables_of(limits)
    rng = np.random.default_rng(0)
    poses = np.asarray(case["z"]) + rng.uniform(-1, 1, (3000, 3)) * [0.3, 0.3, np.pi]
    centre, velocity = np.array([case["centre"]]), np.array([case["velocity"]])
    V0 = proven_values(tables, poses, centre, velocity, case["radius"])[:, 0]
    edge = poses[(V0 >= 0.0) & (V0 < 0.05)]
    assert len(edge) >= 100
    commands = tables.commands
    safety = safety_at(limits, 0.0, case["centre"], case["velocity"], case["radius"])
    for z in edge[:100]:
        z1 = unicycle_step(np.broadcast_to(z, commands.shape[:1] + (3,)), commands, DT)
        V1 = proven_values(tables, z1, centre + DT * velocity, velocity, case["radius"])[:, 0]
        V = proven_values(tables, z[None], centre, velocity, case["radius"])[0, 0]
        assert np.max(V1) >= V - 1e-12, (z, V, np.max(V1))  # gamma 0: some command keeps V (up to rounding)
        assert np.any(safety.check(z, commands).passes), z


def test_a_doomed_state_is_not_called_inside():
    case = POLYGON_DOOMED
    tables = tables_of(POLYGON)
    z = np.array([case["z"]]) - np.r_[case["centre"], 0.0]  # the obstacle at the origin
    worst = fallback_rollouts(tables, z, np.array([case["velocity"]]), np.array([case["radius"]]), duration_s=40.0)
    assert worst[0] < 0.0  # the escape policy cannot save it either: it is genuinely doomed
    assert value(POLYGON, **case) < 0.0


def test_dead_ahead_of_a_faster_obstacle_the_escape_policy_turns_first():
    """The Burger (0.2097 m/s) 0.31 m ahead of a 0.25 m/s obstacle's keep-out, on its path, facing away: fleeing
    straight loses distance every step, and only turning first escapes. The proven kernel leaves it just outside
    (V = -0.015 m: its grid of cells and commands is coarser than the continuous kernel's 0.096 m); the escape
    policy, which needs no proof to act, turns first and escapes."""
    case = dict(z=(0.919, 0.036, 0.0), centre=(0.0, 0.0), velocity=(0.25, 0.0), radius=0.613)
    arrays = [np.array([case[k]]) for k in ("z", "velocity", "radius")]
    assert fallback_rollouts(tables_of(POLYGON), *arrays, duration_s=40.0)[0] >= 0.0
    worst, _ = fallback_closed_loop(POLYGON, **case)
    assert worst >= 0.0, worst


def test_the_escape_score_is_the_proven_value_with_one_obstacle_and_one_continuation_for_several():
    tables = tables_of(BOX)
    rng = np.random.default_rng(5)
    firsts = rng.uniform(-1, 1, (45, 3))
    centres, velocities, radii = np.array([[0.3, 0.2], [-0.4, 0.5]]), np.array([[0.25, -0.1], [0.0, 0.12]]), 0.45
    alone = [escape_scores(tables, firsts, centres[m : m + 1], velocities[m : m + 1], radii) for m in range(2)]
    for m in range(2):
        proven = proven_values(tables, firsts, centres[m : m + 1], velocities[m : m + 1], radii)[:, 0]
        np.testing.assert_allclose(alone[m], proven, atol=1e-12)
    together = escape_scores(tables, firsts, centres, velocities, np.full(2, radii))
    assert np.all(together <= np.minimum(*alone) + 1e-12)  # one continuation must serve both


def test_between_two_movers_the_escape_keeps_one_continuation_for_both():
    """Campaign mixed #12 on the ideal robot with the LiDAR: two movers close in on the robot together. Scored one
    obstacle at a time (the best next V of each, then the worst), the escape entered both keep-out circles 0.11 m
    deep; scored with one continuation for both it stays out."""
    from drake_mpccbf.verification.campaign import RunSpec, run_spec

    row = run_spec(RunSpec("mixed", 12, "lidar", "mpc_cbf_viability"))
    assert not row.violation and row.min_clearance_m > 0.0, row.min_clearance_m


def test_the_error_bound_margin_on_v_is_each_obstacles_own_and_none_without_obstacles():
    """The Burger's error bound widens (19) on V by each obstacle's table's slopes; with nothing in view the
    check still judges (the margins are empty), where stacking no obstacle's margin raised."""
    from drake_mpccbf.robot.model import ModelError

    error = ModelError(0.004, 0.01, 0.006, 0.02)
    tables = tables_of(POLYGON)
    empty = SafetyContext(
        obstacles=ObstacleList(0.0, ()),
        radii=np.zeros(0),
        t=0.0,
        dt=DT,
        gamma=0.2,
        limits=POLYGON,
        kernel=tables,
        error_of=lambda commands: error,
    )
    assert np.all(empty.check(np.zeros(3), np.zeros((3, 2))).passes)
    slow, fast = np.array([0.04, 0.0]), np.array([0.48, 0.0])
    obstacles = ObstacleList(
        0.0, (Obstacle(np.array([1.5, 0.0]), 0.1, slow), Obstacle(np.array([0.0, 1.5]), 0.1, fast))
    )
    two = dc_replace(empty, obstacles=obstacles, radii=np.full(2, 0.3))
    margins = two._robust_margins(np.zeros((2, 3, 3)), np.zeros((2, 2, 2)), error, tables)
    expected = [error.viability_margin(tuple(s), 0.2) for s in tables.slopes_for(np.array([slow, fast]))]
    np.testing.assert_allclose(margins, np.tile(expected, (3, 1)))
    assert expected[1] > expected[0]  # the fast obstacle's table is steeper in heading
