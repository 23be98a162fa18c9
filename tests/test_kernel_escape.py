"""The viability kernel's claims at the states an independent check found against them.

The check rebuilt the tables with hj-reachability from its own dynamics and searched for escapes with the discrete
plant (dt 0.1 s, commands held). Its states are quoted to the digits it gave. Each test runs the package's own
fallback (``SafetyContext.fallback``, the MPC failing at every step) in closed loop on eq. (1), one obstacle at
constant velocity, for 40 s.
"""

import numpy as np
import pytest

from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import FallbackSource
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.viability.build import escape_rollouts
from drake_mpccbf.viability.kernel import BEYOND_PENALTY_S, BeyondTablesWarning, load_tables, pair_values, spec_for

BOX = RobotLimits()
POLYGON = RobotLimits(wheel_speed_max=0.2097)  # the Burger's wheels
DT = 0.1


def tables_of(limits: RobotLimits):
    return load_tables(spec_for(limits, DT))


def value(limits: RobotLimits, z, centre, velocity, radius: float) -> float:
    V, _, _ = pair_values(tables_of(limits), np.array([z]), np.array([centre]), np.array([velocity]), radius)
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


# The box (the paper's input set), 0.5 m/s: the greedy one-step choice dithered between the two sides of the ridge
# ahead of the obstacle and entered the keep-out circle 1.5 mm deep from V = 0.0561.
BOX_RIDGE = dict(
    z=(-0.484078, -0.370590, 2.043903), centre=(-1.177809, 0.428221), velocity=(0.318829, -0.385160), radius=0.41734
)
# The box at 0.3 m/s: inside the kernel, yet no command meets (19) on V: the best gives V(z1) = 0.04200 < 0.0450.
BOX_ONE_STEP = dict(
    z=(-0.790732, 1.996174, -2.342736), centre=(-0.832370, 1.530027), velocity=(0.035548, 0.297886), radius=0.290405
)
# The wheel-limit polygon at 0.25 m/s: V = 0.02005 with no escape under the hardest search (beam width 1,024).
POLYGON_DOOMED = dict(
    z=(-0.129472, -0.514935, -1.569145), centre=(0.297037, -0.562211), velocity=(-0.245615, 0.046618), radius=0.30249
)


def test_above_the_top_speed_no_state_looks_safer():
    """The quoted ridge state's obstacle moves at 0.5 m/s to six digits, a hair above the top table: V must not
    jump to the safe set's ||p|| - R (+0.64 m), and a faster obstacle costs ``BEYOND_PENALTY_S`` per m/s."""
    case = BOX_RIDGE
    direction = np.asarray(case["velocity"]) / np.linalg.norm(case["velocity"])
    top = value(BOX, case["z"], case["centre"], 0.5 * direction, case["radius"])
    with pytest.warns(BeyondTablesWarning, match="top speed"):
        hair = value(BOX, case["z"], case["centre"], case["velocity"], case["radius"])
    assert abs(hair - top) < 1e-5
    with pytest.warns(BeyondTablesWarning, match="top speed"):
        faster = value(BOX, case["z"], case["centre"], 0.6 * direction, case["radius"])
    assert faster == pytest.approx(top - BEYOND_PENALTY_S * 0.1)


def test_the_fallback_keeps_the_ridge_state_out_of_the_keep_out():
    case = dict(BOX_RIDGE)
    case["velocity"] = tuple(0.5 * np.asarray(case["velocity"]) / np.linalg.norm(case["velocity"]))  # the table's
    tables = tables_of(BOX)
    assert value(BOX, **case) >= tables.inside_margin  # inside: the claim applies
    worst, sources = fallback_closed_loop(BOX, **case)
    assert worst >= 0.0, worst
    assert FallbackSource.KERNEL_ESCAPE in sources  # the escape policy did the work


def test_where_no_command_meets_the_one_step_condition_inside_the_fallback_escapes():
    """(19) on V with gamma 0.2 is not implied by the kernel: one step loses up to 1.8 cm of V. There the
    fallback sends the escape policy's command, and the robot stays out."""
    case = BOX_ONE_STEP
    assert value(BOX, **case) >= tables_of(BOX).inside_margin
    safety = safety_at(BOX, 0.0, case["centre"], case["velocity"], case["radius"])
    choice = safety.fallback(np.asarray(case["z"]), shifted_plan=None, reference_input=np.zeros(2))
    assert choice.source == FallbackSource.KERNEL_ESCAPE  # nothing passed the check
    worst, _ = fallback_closed_loop(BOX, **case)
    assert worst >= 0.0, worst


def test_a_doomed_state_is_not_called_inside():
    case = POLYGON_DOOMED
    tables = tables_of(POLYGON)
    worst = escape_rollouts(
        tables, *(np.array([case[k]]) for k in ("z", "centre", "velocity", "radius")), duration_s=40.0
    )
    assert worst[0] < 0.0  # the escape policy cannot save it either: it is genuinely doomed
    assert value(POLYGON, **case) < tables.inside_margin


def test_dead_ahead_of_a_faster_obstacle_the_escape_policy_turns_first():
    """The Burger (0.2097 m/s) 0.31 m ahead of a 0.25 m/s obstacle's keep-out, on its path, facing away: V = 0.096
    m, 0.047 m inside. The one-step greedy choice flees straight, losing 3 mm of V a step, into the keep-out circle
    (0.57 m deep); the escape policy turns first and escapes, and so does the fallback."""
    case = dict(z=(0.919, 0.036, 0.0), centre=(0.0, 0.0), velocity=(0.25, 0.0), radius=0.613)
    tables = tables_of(POLYGON)
    assert value(POLYGON, **case) >= tables.inside_margin + 0.04
    arrays = [np.array([case[k]]) for k in ("z", "centre", "velocity", "radius")]
    assert escape_rollouts(tables, *arrays, duration_s=40.0, hold_steps=0)[0] < -0.3  # greedy: the switch off
    assert escape_rollouts(tables, *arrays, duration_s=40.0)[0] >= 0.0  # the escape policy: on
    worst, _ = fallback_closed_loop(POLYGON, **case)
    assert worst >= 0.0, worst
