"""Red team: what a hostile but realistic user hands the package, and what must come of it.

Every value from outside is checked at one door: the port values'
constructors (``LaserScan``, ``Obstacle``, ``ObstacleList``), ``Navigator.step`` (time, pose, sensor input and
its stamps), ``validate_scenario`` (through ``load_scenario`` and every command's ``--set``) and the command
line's own checks. Each case below is one line of a table and asserts its outcome exactly:

- refused: a ``ValueError`` whose message names the field or key, or, on the command line, exit code 2 with ONE
  line on stderr, ``drake-mpccbf COMMAND: error: ...``, naming the option or key, and no traceback;
- accepted: a valid edge value (a NaN range meaning no return, a 1-beam scan, a clockwise sensor, ...) that
  builds and runs, giving a finite command within the robot's limits.

A case given ``bug=`` is a package bug the suite has found and not yet fixed (a strict xfail: it turns into a
failure the moment the package is fixed, so the mark is removed with the fix).
Closed-loop runs ("valid inputs must not end inside a keep-out circle") are under ``@pytest.mark.slow``.
"""

import contextlib
import copy
import dataclasses as dc
import functools
import math
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from drake_mpccbf import NO_SCAN, NOT_OBSERVED, LaserScan, Navigator, Obstacle, ObstacleList, load_scenario
from drake_mpccbf.cli import check_arguments
from drake_mpccbf.config import ScenarioError
from drake_mpccbf.control.policy import make_policy
from drake_mpccbf.control.safety_check import DCBF_TOLERANCE
from drake_mpccbf.controller_values import ControllerMemory
from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.port_values import ReferenceTrajectory
from drake_mpccbf.robot.kinematics import pose_error, unicycle_step
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.viability import kernel

pytestmark = [
    pytest.mark.filterwarnings("ignore::drake_mpccbf.navigator.SensorWarning"),  # a dead-looking LiDAR, said once
    pytest.mark.filterwarnings("ignore::drake_mpccbf.viability.kernel.BeyondTablesWarning"),  # the fast obstacles
    pytest.mark.filterwarnings("ignore::RuntimeWarning"),  # numpy's overflow on the huge finite values
]

NAN, INF = math.nan, math.inf
TURN = 2.0 * math.pi
B = 360  # beams of a good sweep
INC = TURN / B
OMIT = object()  # a field left out of the constructor call
ZERO_POSE = np.zeros(3)
USERS_SCENARIO = """\
# The paper's static obstacle, as a user writes it: a delta on the defaults.
description: "Paper Sec. 3.3, my copy."
controller: {max_obstacles: 3}  # the paper's: one obstacle
obstacles:
  - {position: [1.5, 1.5], radius: 0.15}
start: {x: 0.0, y: 0.0, theta: 0.0}
goal: {x: 3.0, y: 3.0, theta: 0.0}
"""


def case(name, *values, bug=None):
    """One table row: ``pytest.param(*values, id=name)``; ``bug``: why the package is wrong here (strict xfail)."""
    marks = [pytest.mark.xfail(strict=True, reason=bug)] if bug else []
    return pytest.param(*values, id=name, marks=marks)


def scan(**fields) -> LaserScan:
    """A good 360-beam sweep at t = 0 (every beam 2 m), with ``fields`` replaced (``OMIT``: left out)."""
    base = dict(stamp=0.0, angle_min=-math.pi, angle_increment=INC, ranges=np.full(B, 2.0))
    return LaserScan(**{k: v for k, v in {**base, **fields}.items() if v is not OMIT})


def obstacle(**fields) -> Obstacle:
    """A good static obstacle at (1.5, 1.5), radius 0.15 m, with ``fields`` replaced (``OMIT``: left out)."""
    base = dict(p_WO=[1.5, 1.5], radius=0.15, v_WO=[0.0, 0.0])
    return Obstacle(**{k: v for k, v in {**base, **fields}.items() if v is not OMIT})


def psd(*diagonal, off=0.0):
    return np.array([[diagonal[0], off], [off, diagonal[1]]])


@functools.cache
def scenario(perception: str, *overrides: str):
    """paper-static with ``perception`` (lidar or oracle) and ``overrides``, loaded once."""
    return load_scenario("paper-static", overrides=[f"perception={perception}", *overrides])


def assert_runs(command, diagnostics, perception="oracle"):
    """A finite command (2,) within the robot's limits, a mode the controller documents, and a proposal sent only
    where it passed the one-step DCBF check (its residual >= -DCBF_TOLERANCE, the solver's tolerance)."""
    limits = scenario(perception).robot
    assert command.shape == (2,) and np.isfinite(command).all(), command
    assert abs(command[0]) <= limits.v_max + 1e-9 and abs(command[1]) <= limits.omega_max + 1e-9, command
    assert diagnostics.mode in {"mpc", "qp", "fallback", "blind", "waiting"}, diagnostics.mode
    if diagnostics.mode in {"mpc", "qp"}:
        assert diagnostics.dcbf_margin >= -DCBF_TOLERANCE, diagnostics


# ====================================================================== 1. LaserScan: the scan door

SCAN_REFUSED = [  # (id, fields, field named)
    case("increment NaN", dict(angle_increment=NAN), "LaserScan.angle_increment"),
    case("increment +inf", dict(angle_increment=INF), "LaserScan.angle_increment"),
    case("increment -inf", dict(angle_increment=-INF), "LaserScan.angle_increment"),
    case("increment negative", dict(angle_increment=-INC), "LaserScan.angle_increment"),
    case("increment zero", dict(angle_increment=0.0), "LaserScan.angle_increment"),
    case("increment in degrees, 360 beams", dict(angle_increment=1.0), "LaserScan.angle_increment"),
    case("increment in degrees, 720", dict(angle_increment=0.5, ranges=np.ones(720)), "LaserScan.angle_increment"),
    case("increment over one turn", dict(angle_increment=TURN * (1 + 1e-5) / (B - 1)), "LaserScan.angle_increment"),
    case("increment huge", dict(angle_increment=1e300), "LaserScan.angle_increment"),
    case("increment missing", dict(angle_increment=OMIT), "LaserScan.angle_increment"),
    case("increment a string", dict(angle_increment="0.0175"), "LaserScan.angle_increment"),
    case("increment None", dict(angle_increment=None), "LaserScan.angle_increment"),
    case("increment a bool", dict(angle_increment=True), "LaserScan.angle_increment"),
    case("angle_min missing", dict(angle_min=OMIT), "LaserScan.angle_min"),
    case("angle_min NaN", dict(angle_min=NAN), "LaserScan.angle_min"),
    case("angle_min +inf", dict(angle_min=INF), "LaserScan.angle_min"),
    case("angle_min -inf", dict(angle_min=-INF), "LaserScan.angle_min"),
    case("angle_min a string", dict(angle_min="0"), "LaserScan.angle_min"),
    case("angle_min None", dict(angle_min=None), "LaserScan.angle_min"),
    case("1 beam, angle_min NaN", dict(angle_min=NAN, ranges=[1.0]), "LaserScan.angle_min"),
    case("1 beam, no increment", dict(angle_increment=OMIT, ranges=[1.0]), "LaserScan.angle_increment"),
    case("1 beam, increment NaN", dict(angle_increment=NAN, ranges=[1.0]), "LaserScan.angle_increment"),
    case("1 beam, increment 0", dict(angle_increment=0.0, ranges=[1.0]), "LaserScan.angle_increment"),
    case("angle_min in degrees", dict(angle_min=-180.0), "LaserScan.angle_min"),
    case("angle_min 1e300", dict(angle_min=1e300), "LaserScan.angle_min"),
    case("ranges -inf", dict(ranges=[-INF, 1.0]), "LaserScan.ranges"),
    case("ranges one negative", dict(ranges=np.r_[np.full(B - 1, 2.0), -0.01]), "LaserScan.ranges"),
    case("ranges all negative", dict(ranges=np.full(B, -1.0)), "LaserScan.ranges"),
    case("ranges tiny negative", dict(ranges=[1.0, -1e-300]), "LaserScan.ranges"),
    case("ranges a string", dict(ranges="2.0 2.0 2.0"), "LaserScan.ranges"),
    case("ranges strings", dict(ranges=["a", "b"]), "LaserScan.ranges"),
    case("ranges 2-D", dict(ranges=np.ones((2, 180))), "LaserScan.ranges"),
    case("ranges a column", dict(ranges=np.ones((B, 1))), "LaserScan.ranges"),
    case("ranges a scalar", dict(ranges=2.0), "LaserScan.ranges"),
    case("ranges None", dict(ranges=None), "LaserScan.ranges"),
    case("ranges a dict", dict(ranges={0: 1.0}), "LaserScan.ranges"),
    case("ranges complex", dict(ranges=[1 + 2j, 1.0]), "LaserScan.ranges"),
    case("ranges ragged", dict(ranges=[[1.0, 2.0], [3.0]]), "LaserScan.ranges"),
    case("ranges an object", dict(ranges=object()), "LaserScan.ranges"),
    case("range_min NaN", dict(range_min=NAN), "LaserScan.range_min"),
    case("range_min negative", dict(range_min=-0.1), "LaserScan.range_min"),
    case("range_min +inf", dict(range_min=INF), "LaserScan.range_min"),
    case("range_min a string", dict(range_min="0.16"), "LaserScan.range_min"),
    case("range_max NaN", dict(range_max=NAN), "LaserScan.range_max"),
    case("range_max +inf", dict(range_max=INF), "LaserScan.range_max"),
    case("range_min > range_max", dict(range_min=5.0, range_max=1.0), "LaserScan.range_max"),
    case("range_min == range_max", dict(range_min=1.0, range_max=1.0), "LaserScan.range_max"),
    case("scan_time NaN", dict(scan_time=NAN), "LaserScan.scan_time"),
    case("scan_time negative", dict(scan_time=-0.2), "LaserScan.scan_time"),
    case("scan_time +inf", dict(scan_time=INF), "LaserScan.scan_time"),
    case("time_increment NaN", dict(time_increment=NAN), "LaserScan.time_increment"),
    case("time_increment +inf", dict(time_increment=INF), "LaserScan.time_increment"),
    case("time_increment -inf", dict(time_increment=-INF), "LaserScan.time_increment"),
    case("time_increment 1 s per beam", dict(time_increment=1.0), "LaserScan.time_increment"),
    case("time_increment -1 s per beam", dict(time_increment=-1.0), "LaserScan.time_increment"),
    case("time_increment in ms", dict(time_increment=0.2 / B * 1000), "LaserScan.time_increment"),
    case("time_increment 1e300", dict(time_increment=1e300), "LaserScan.time_increment"),
    case("time_increment a string", dict(time_increment="0"), "LaserScan.time_increment"),
    case("stamp NaN with ranges", dict(stamp=NAN), "LaserScan.stamp"),
    case("stamp +inf", dict(stamp=INF), "LaserScan.stamp"),
    case("stamp -inf", dict(stamp=-INF), "LaserScan.stamp"),
    case("stamp a string", dict(stamp="0.0"), "LaserScan.stamp"),
    case("stamp None", dict(stamp=None), "LaserScan.stamp"),
    case("stamp a bool", dict(stamp=True), "LaserScan.stamp"),
    case("refused with beams", dict(refused="bad CRC"), "LaserScan.refused"),
]


@pytest.mark.parametrize("fields, field", SCAN_REFUSED)
def test_a_malformed_scan_cannot_be_made(fields, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        scan(**fields)


@pytest.mark.parametrize(
    "make, field",
    [
        case("refusal stamped +inf", lambda: LaserScan.refusal(INF, "bad CRC"), "LaserScan.stamp"),
        case("refusal stamped NaN", lambda: LaserScan.refusal(NAN, "bad CRC"), "LaserScan.stamp"),
        case("refusal stamped a string", lambda: LaserScan.refusal("now", "bad CRC"), "LaserScan.stamp"),
    ],
)
def test_a_malformed_refusal_cannot_be_made(make, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        make()


SCAN_ACCEPTED = [  # (id, fields): valid edge values of a sweep
    case("every range NaN (no return)", dict(ranges=np.full(B, NAN))),
    case("every range +inf (no return)", dict(ranges=np.full(B, INF))),
    case("NaN, +inf and returns mixed", dict(ranges=np.tile([NAN, INF, 2.0, 0.5], B // 4))),
    case("1 beam", dict(ranges=[1.0])),
    case("no beams", dict(ranges=[])),
    case("zero time_increment", dict(time_increment=0.0)),
    case("negative time_increment (clockwise sensor)", dict(time_increment=-0.2 / B)),
    case("positive time_increment, sweep 0.2 s", dict(time_increment=0.2 / B)),
    case("sweep of exactly 1 s", dict(time_increment=1.0 / (B - 1))),
    case("span of exactly one turn", dict(angle_increment=TURN / (B - 1))),
    case("720 beams, half a degree", dict(angle_increment=TURN / 720, ranges=np.full(720, 3.0))),
    case("angle_min 0 (0..2 pi)", dict(angle_min=0.0)),
    case("ranges 0 with range_min 0", dict(ranges=np.zeros(B), range_min=0.0)),
    case("ranges beyond range_max", dict(ranges=np.full(B, 1e300))),
    case("ranges below range_min", dict(ranges=np.full(B, 0.05))),
    case("ranges -0.0", dict(ranges=np.full(B, -0.0))),
    case("ranges float32", dict(ranges=np.full(B, 2.0, dtype=np.float32))),
    case("ranges ints", dict(ranges=[2] * B)),
    case("stamp before the start", dict(stamp=-5.0)),
    case("numpy float stamp", dict(stamp=np.float64(0.0))),
    case("scan_time 0", dict(scan_time=0.0)),
]


@pytest.mark.parametrize("fields", SCAN_ACCEPTED)
def test_a_valid_edge_scan_is_made_and_runs(fields):
    made = scan(**fields)
    assert made.ranges.ndim == 1 and made.ranges.dtype == float and not made.ranges.flags.writeable
    command, diagnostics = Navigator(scenario("lidar")).step(0.0, ZERO_POSE, scan=made)
    assert_runs(command, diagnostics, "lidar")


@pytest.mark.parametrize(
    "sensor_input, mode",
    [
        case("NO_SCAN waits", NO_SCAN, "waiting"),
        case("a refused message leaves it blind", LaserScan.refusal(0.0, "bad CRC"), "blind"),
        case("an empty refusal reason", LaserScan.refusal(0.0, ""), "blind"),
    ],
)
def test_no_scan_and_a_refusal_run(sensor_input, mode):
    navigator = Navigator(scenario("lidar"))
    with pytest.warns(UserWarning) if sensor_input.refused else contextlib.nullcontext():
        command, diagnostics = navigator.step(0.0, ZERO_POSE, scan=sensor_input)
    for k in range(1, 3):  # the estimate reaches the controller a sample later
        command, diagnostics = navigator.step(0.1 * k, ZERO_POSE, scan=NO_SCAN)
    assert_runs(command, diagnostics, "lidar")
    assert diagnostics.mode == mode and not command.any()


# ====================================================================== 2. Obstacle and ObstacleList

OBSTACLE_REFUSED = [  # (id, fields, field named)
    case("p_WO NaN", dict(p_WO=[NAN, 1.5]), "Obstacle.p_WO"),
    case("p_WO +inf", dict(p_WO=[1.5, INF]), "Obstacle.p_WO"),
    case("p_WO -inf", dict(p_WO=[-INF, -INF]), "Obstacle.p_WO"),
    case("p_WO 3-D", dict(p_WO=[1.5, 1.5, 0.0]), "Obstacle.p_WO"),
    case("p_WO a row", dict(p_WO=[[1.5, 1.5]]), "Obstacle.p_WO"),
    case("p_WO a scalar", dict(p_WO=1.5), "Obstacle.p_WO"),
    case("p_WO None", dict(p_WO=None), "Obstacle.p_WO"),
    case("p_WO a string", dict(p_WO="ab"), "Obstacle.p_WO"),
    case("p_WO strings", dict(p_WO=["x", "y"]), "Obstacle.p_WO"),
    case("p_WO a dict", dict(p_WO={"x": 1.5, "y": 1.5}), "Obstacle.p_WO"),
    case("v_WO NaN", dict(v_WO=[NAN, 0.0]), "Obstacle.v_WO"),
    case("v_WO +inf", dict(v_WO=[INF, 0.0]), "Obstacle.v_WO"),
    case("v_WO None (not given as static)", dict(v_WO=None), "Obstacle.v_WO"),
    case("v_WO 3-D", dict(v_WO=[0.0, 0.0, 0.0]), "Obstacle.v_WO"),
    case("v_WO a scalar speed", dict(v_WO=0.1), "Obstacle.v_WO"),
    case("v_WO a string", dict(v_WO="still"), "Obstacle.v_WO"),
    case("radius NaN", dict(radius=NAN), "Obstacle.radius"),
    case("radius +inf", dict(radius=INF), "Obstacle.radius"),
    case("radius -inf", dict(radius=-INF), "Obstacle.radius"),
    case("radius zero", dict(radius=0.0), "Obstacle.radius"),
    case("radius -0.0", dict(radius=-0.0), "Obstacle.radius"),
    case("radius negative", dict(radius=-0.15), "Obstacle.radius"),
    case("radius a string", dict(radius="0.15"), "Obstacle.radius"),
    case("radius None", dict(radius=None), "Obstacle.radius"),
    case("radius a bool", dict(radius=True), "Obstacle.radius"),
    case("radius an array", dict(radius=np.array([0.15])), "Obstacle.radius"),
    case("position covariance NaN", dict(position_covariance=psd(NAN, 1.0)), "Obstacle.position_covariance"),
    case("position covariance +inf", dict(position_covariance=psd(INF, 1.0)), "Obstacle.position_covariance"),
    case("position covariance negative", dict(position_covariance=psd(1.0, -1.0)), "Obstacle.position_covariance"),
    case(
        "position covariance asymmetric",
        dict(position_covariance=np.array([[1.0, 0.5], [0.0, 1.0]])),
        "Obstacle.position_covariance",
    ),
    case(
        "position covariance indefinite",
        dict(position_covariance=psd(1.0, 1.0, off=2.0)),
        "Obstacle.position_covariance",
    ),
    case("position covariance 3 x 3", dict(position_covariance=np.eye(3)), "Obstacle.position_covariance"),
    case("position covariance a vector", dict(position_covariance=[1.0, 1.0]), "Obstacle.position_covariance"),
    case("position covariance a string", dict(position_covariance="I"), "Obstacle.position_covariance"),
    case("velocity covariance NaN", dict(velocity_covariance=psd(NAN, NAN)), "Obstacle.velocity_covariance"),
    case("velocity covariance -inf", dict(velocity_covariance=psd(-INF, 1.0)), "Obstacle.velocity_covariance"),
    case("velocity covariance negative", dict(velocity_covariance=psd(-1e-3, 1e-3)), "velocity_covariance"),
    case(
        "cross covariance +inf",
        dict(position_velocity_covariance=psd(INF, 0.0)),
        "Obstacle.position_velocity_covariance",
    ),
    case(
        "cross covariance without variances",
        dict(position_velocity_covariance=psd(0.1, 0.1)),
        "Obstacle.position_covariance",
    ),
    case(
        "cross covariance too large",
        dict(position_covariance=np.eye(2), velocity_covariance=np.eye(2), position_velocity_covariance=10 * np.eye(2)),
        "Obstacle.position_covariance",
    ),
    case("acceleration_std NaN", dict(acceleration_std=NAN), "Obstacle.acceleration_std"),
    case("acceleration_std negative", dict(acceleration_std=-0.05), "Obstacle.acceleration_std"),
    case("acceleration_std +inf", dict(acceleration_std=INF), "Obstacle.acceleration_std"),
    case("acceleration_std a string", dict(acceleration_std="0.05"), "Obstacle.acceleration_std"),
    case("position covariance 1e308", dict(position_covariance=np.eye(2) * 1e308), "Obstacle.position_covariance"),
]


@pytest.mark.parametrize("fields, field", OBSTACLE_REFUSED)
def test_a_malformed_obstacle_cannot_be_made(fields, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        obstacle(**fields)


def test_an_obstacle_without_its_velocity_cannot_be_made():
    """v_WO is required (a moving obstacle taken as static is avoided where it was). Leaving it out is Python's
    call error, a TypeError naming it, not a ValueError: the door's ValueErrors are for values given."""
    with pytest.raises(TypeError, match="v_WO"):
        obstacle(v_WO=OMIT)


GOOD = obstacle()

OBSTACLE_LIST_REFUSED = [  # (id, make, field named)
    case("stamp +inf", lambda: ObstacleList(INF), "ObstacleList.stamp"),
    case("stamp -inf", lambda: ObstacleList(-INF, (GOOD,)), "ObstacleList.stamp"),
    case("stamp a string", lambda: ObstacleList("0.0"), "ObstacleList.stamp"),
    case("stamp None", lambda: ObstacleList(None), "ObstacleList.stamp"),
    case("stamp a bool", lambda: ObstacleList(True), "ObstacleList.stamp"),
    case("stamp NaN with obstacles", lambda: ObstacleList(NAN, (GOOD,)), "ObstacleList.stamp"),
    case("obstacles a list", lambda: ObstacleList(0.0, [GOOD]), "ObstacleList.obstacles"),
    case("obstacles one Obstacle", lambda: ObstacleList(0.0, GOOD), "ObstacleList.obstacles"),
    case("obstacles None", lambda: ObstacleList(0.0, None), "ObstacleList.obstacles"),
    case("obstacles a generator", lambda: ObstacleList(0.0, (o for o in [GOOD])), "ObstacleList.obstacles"),
    case(
        "obstacles holding a dict",
        lambda: ObstacleList(0.0, ({"p_WO": [1.5, 1.5], "radius": 0.15},)),
        "ObstacleList.obstacles",
    ),
    case("obstacles holding a string", lambda: ObstacleList(0.0, (GOOD, "chair")), "ObstacleList.obstacles"),
    case(
        "obstacles holding an array", lambda: ObstacleList(0.0, (np.array([1.5, 1.5, 0.15]),)), "ObstacleList.obstacles"
    ),
    case("blind_reason None", lambda: ObstacleList(0.0, (), blind_reason=None), "ObstacleList.blind_reason"),
    case("blind_reason a bool", lambda: ObstacleList(0.0, (), blind_reason=True), "ObstacleList.blind_reason"),
]


@pytest.mark.parametrize("make, field", OBSTACLE_LIST_REFUSED)
def test_a_malformed_obstacle_list_cannot_be_made(make, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        make()


OBSTACLE_ACCEPTED = [  # (id, fields): valid edge values of an obstacle, run through an oracle step
    case("radius tiny but > 0", dict(radius=1e-9)),
    case("radius the smallest float", dict(radius=5e-324)),
    case("radius an int", dict(radius=1)),
    case("radius a numpy float", dict(radius=np.float32(0.15))),
    case("tuples for arrays", dict(p_WO=(1.5, 1.5), v_WO=(0, 0))),
    case("moving", dict(v_WO=[-0.1, -0.1])),
    case("fast", dict(v_WO=[-2.0, 0.0])),
    case("position covariance", dict(position_covariance=psd(0.01, 0.02, off=0.005))),
    case(
        "full covariance",
        dict(
            position_covariance=psd(0.01, 0.01),
            velocity_covariance=psd(0.04, 0.04),
            position_velocity_covariance=psd(0.01, 0.01),
        ),
    ),
    case("singular covariance", dict(position_covariance=psd(0.01, 0.0))),
    case("acceleration_std", dict(acceleration_std=0.5)),
    case("unconfirmed track", dict(confirmed=False, track_id=7)),
    case("far away", dict(p_WO=[1e6, -1e6])),
]


@pytest.mark.parametrize("fields", OBSTACLE_ACCEPTED)
def test_a_valid_edge_obstacle_is_made_and_runs(fields):
    made = obstacle(**fields)
    command, diagnostics = Navigator(scenario("oracle")).step(0.0, ZERO_POSE, obstacles=ObstacleList(0.0, (made,)))
    assert_runs(command, diagnostics)


@pytest.mark.parametrize(
    "obstacles, mode",
    [
        case("NOT_OBSERVED waits", NOT_OBSERVED, {"waiting"}),
        case("a NaN-stamped empty list is NOT_OBSERVED", ObstacleList(NAN), {"waiting"}),
        case("looked and nothing there", ObstacleList(0.0), {"mpc"}),
        case("an int stamp", ObstacleList(0), {"mpc"}),
        case("a float32 stamp", ObstacleList(np.float32(0.0)), {"mpc"}),
        case("an old list leaves it blind", ObstacleList(-100.0, (GOOD,)), {"blind"}),
        case("a blind reason leaves it blind", ObstacleList(0.0, (GOOD,), blind_reason="lens covered"), {"blind"}),
        case("the obstacle on the robot", ObstacleList(0.0, (obstacle(p_WO=[0.0, 0.0]),)), {"fallback", "blind"}),
        case("many obstacles", ObstacleList(0.0, tuple(obstacle(p_WO=[i, 2.0]) for i in range(20))), {"mpc"}),
    ],
)
def test_valid_obstacle_lists_run(obstacles, mode):
    command, diagnostics = Navigator(scenario("oracle")).step(0.0, ZERO_POSE, obstacles=obstacles)
    assert_runs(command, diagnostics)
    assert diagnostics.mode in mode


def _read_only_view(array):
    view = np.asarray(array, dtype=float).view()
    view.flags.writeable = False
    return view


VIEW_BUG = (
    "a value made from a read-only view of an array its owner still writes keeps the view (SharedValue copies "
    "writeable arrays only): the owner's later writes reach the value after the door (a negative range, a NaN centre)"
)


@pytest.mark.parametrize(
    "make, read, bad",
    [
        case("a scan's ranges, written after", lambda a: scan(ranges=a), lambda v: v.ranges, -5.0),
        case("an obstacle's centre, written after", lambda a: obstacle(p_WO=a[:2]), lambda v: v.p_WO, NAN),
        case(
            "a read-only view of a scan's ranges", lambda a: scan(ranges=_read_only_view(a)), lambda v: v.ranges, -5.0
        ),
        case(
            "a read-only view of an obstacle's centre",
            lambda a: obstacle(p_WO=_read_only_view(a[:2])),
            lambda v: v.p_WO,
            NAN,
        ),
        case(
            "a read-only view of a covariance",
            lambda a: obstacle(position_covariance=_read_only_view(a[:4].reshape(2, 2))),
            lambda v: v.position_covariance,
            NAN,
        ),
    ],
)
def test_a_value_cannot_be_changed_after_the_door(make, read, bad):
    """What passed the checks stays as checked: writing into the caller's array, or into the value's own, does not
    reach it."""
    owner = np.full(B, 2.0)
    made = make(owner)
    kept = read(made).copy()
    owner[:] = bad  # the caller reuses its buffer
    np.testing.assert_array_equal(read(made), kept)
    with pytest.raises(ValueError, match="read-only"):
        read(made)[0] = bad


# ====================================================================== 3. Navigator.step: time, pose, input


class RefusingNavigators:
    """One Navigator per perception, shared by the cases whose first step is refused: a refused step leaves the
    navigator as it was (test_a_refused_step_leaves_the_navigator_as_it_was). One that took a step is dropped."""

    def __init__(self):
        self._held: dict[str, Navigator] = {}

    def refusal(self, perception: str, t, pose, inputs: dict) -> ValueError:
        if perception not in self._held:
            self._held[perception] = Navigator(scenario(perception))
        navigator = self._held[perception]
        try:
            navigator.step(t, pose, **inputs)
        except ValueError as error:
            return error
        except BaseException as error:  # noqa: BLE001 - the case fails with what came instead
            self._held.pop(perception)
            pytest.fail(f"not a ValueError: {error!r}")
        self._held.pop(perception)
        pytest.fail("the step was accepted")


@pytest.fixture(scope="module")
def navigators():
    return RefusingNavigators()


SENSOR_MSGS_LIKE = types.SimpleNamespace(
    angle_min=-math.pi,
    angle_increment=INC,
    ranges=[2.0] * B,
    range_min=0.16,
    range_max=8.0,
    time_increment=0.0,
    scan_time=0.2,
)
SCAN0 = {"scan": NO_SCAN}
SEEN0 = {"obstacles": ObstacleList(0.0)}
NAMES_T = re.compile(r"\bt\b")  # the word t: the step's time
T_TYPE_BUG = "t that is not a number raises TypeError 'must be real number, not ...' from math.isclose, naming no t"
POSE_TYPE_BUG = "a pose that is not numbers raises numpy's own error (TypeError, or ValueError naming no pose)"

STEP_REFUSED = [  # (id, perception, t, pose, inputs, message)
    case("t off grid", "lidar", 0.05, ZERO_POSE, SCAN0, "step 0 must be at t = 0"),
    case("t one step ahead", "oracle", 0.1, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t negative", "oracle", -0.1, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t NaN", "lidar", NAN, ZERO_POSE, SCAN0, "step 0 must be at t = 0"),
    case("t +inf", "oracle", INF, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t -inf", "oracle", -INF, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t in ms", "oracle", 100.0, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t True", "oracle", True, ZERO_POSE, SEEN0, "step 0 must be at t = 0"),
    case("t a string", "oracle", "0", ZERO_POSE, SEEN0, NAMES_T),
    case("t None", "lidar", None, ZERO_POSE, SCAN0, NAMES_T),
    case("t a list", "oracle", [0.0], ZERO_POSE, SEEN0, NAMES_T),
    case("pose x NaN", "oracle", 0.0, [NAN, 0.0, 0.0], SEEN0, "pose"),
    case("pose y NaN", "lidar", 0.0, [0.0, NAN, 0.0], SCAN0, "pose"),
    case("pose theta NaN", "oracle", 0.0, [0.0, 0.0, NAN], SEEN0, "pose"),
    case("pose x +inf", "oracle", 0.0, [INF, 0.0, 0.0], SEEN0, "pose"),
    case("pose y -inf", "lidar", 0.0, [0.0, -INF, 0.0], SCAN0, "pose"),
    case("pose theta +inf", "oracle", 0.0, [0.0, 0.0, INF], SEEN0, "pose"),
    case("pose all NaN", "oracle", 0.0, np.full(3, NAN), SEEN0, "pose"),
    case("pose 2 numbers", "oracle", 0.0, [0.0, 0.0], SEEN0, "pose"),
    case("pose 4 numbers", "lidar", 0.0, [0.0, 0.0, 0.0, 1.0], SCAN0, "pose"),
    case("pose a column", "oracle", 0.0, np.zeros((3, 1)), SEEN0, "pose"),
    case("pose a row", "oracle", 0.0, np.zeros((1, 3)), SEEN0, "pose"),
    case("pose a 4 x 4 transform", "oracle", 0.0, np.eye(4), SEEN0, "pose"),
    case("pose a scalar", "oracle", 0.0, 0.0, SEEN0, "pose"),
    case("pose None", "lidar", 0.0, None, SCAN0, "pose"),
    case("pose empty", "oracle", 0.0, [], SEEN0, "pose"),
    case("pose a string", "oracle", 0.0, "0 0 0", SEEN0, "pose"),
    case("pose strings", "oracle", 0.0, ["x", "y", "theta"], SEEN0, "pose"),
    case("pose a dict", "oracle", 0.0, {"x": 0.0, "y": 0.0, "theta": 0.0}, SEEN0, "pose"),
    case("pose ragged", "oracle", 0.0, [0.0, [0.0, 0.0]], SEEN0, "pose"),
    case("pose complex", "oracle", 0.0, [1j, 0.0, 0.0], SEEN0, "pose"),
    case("scan from the future", "lidar", 0.0, ZERO_POSE, {"scan": scan(stamp=0.5)}, "scan stamped"),
    case("scan a microsecond ahead", "lidar", 0.0, ZERO_POSE, {"scan": scan(stamp=1e-6)}, "scan stamped"),
    case("scan stamped in ms", "lidar", 0.0, ZERO_POSE, {"scan": scan(stamp=1000.0)}, "scan stamped"),
    case("refusal from the future", "lidar", 0.0, ZERO_POSE, {"scan": LaserScan.refusal(0.5, "x")}, "scan stamped"),
    case("scan a list", "lidar", 0.0, ZERO_POSE, {"scan": [2.0] * B}, "scan must be a LaserScan"),
    case("scan an array", "lidar", 0.0, ZERO_POSE, {"scan": np.full(B, 2.0)}, "scan must be a LaserScan"),
    case("scan a dict", "lidar", 0.0, ZERO_POSE, {"scan": {"ranges": [2.0] * B}}, "scan must be a LaserScan"),
    case("scan a string", "lidar", 0.0, ZERO_POSE, {"scan": "scan.bin"}, "scan must be a LaserScan"),
    case("scan an int", "lidar", 0.0, ZERO_POSE, {"scan": 0}, "scan must be a LaserScan"),
    case("scan the class", "lidar", 0.0, ZERO_POSE, {"scan": LaserScan}, "scan must be a LaserScan"),
    case("scan a sensor_msgs-like", "lidar", 0.0, ZERO_POSE, {"scan": SENSOR_MSGS_LIKE}, "scan must be a LaserScan"),
    case("scan an ObstacleList", "lidar", 0.0, ZERO_POSE, {"scan": ObstacleList(0.0)}, "scan must be a LaserScan"),
    case("lidar without scan", "lidar", 0.0, ZERO_POSE, {}, "perception: lidar: pass scan="),
    case("lidar scan None", "lidar", 0.0, ZERO_POSE, {"scan": None}, "perception: lidar: pass scan="),
    case("lidar given obstacles", "lidar", 0.0, ZERO_POSE, SEEN0, "perception: lidar: pass scan="),
    case("lidar given both", "lidar", 0.0, ZERO_POSE, {**SCAN0, **SEEN0}, "perception: lidar: pass scan="),
    case("oracle without obstacles", "oracle", 0.0, ZERO_POSE, {}, "perception: oracle: pass obstacles="),
    case("oracle given a scan", "oracle", 0.0, ZERO_POSE, SCAN0, "perception: oracle: pass obstacles="),
    case("oracle given both", "oracle", 0.0, ZERO_POSE, {**SCAN0, **SEEN0}, "perception: oracle: pass obstacles="),
    case("obstacles a tuple", "oracle", 0.0, ZERO_POSE, {"obstacles": (GOOD,)}, "obstacles must be an ObstacleList"),
    case("obstacles a list", "oracle", 0.0, ZERO_POSE, {"obstacles": [GOOD]}, "obstacles must be an ObstacleList"),
    case("obstacles one Obstacle", "oracle", 0.0, ZERO_POSE, {"obstacles": GOOD}, "obstacles must be an ObstacleList"),
    case(
        "obstacles a dict", "oracle", 0.0, ZERO_POSE, {"obstacles": {"stamp": 0.0}}, "obstacles must be an ObstacleList"
    ),
    case(
        "obstacles a LaserScan", "oracle", 0.0, ZERO_POSE, {"obstacles": NO_SCAN}, "obstacles must be an ObstacleList"
    ),
    case(
        "obstacles an array",
        "oracle",
        0.0,
        ZERO_POSE,
        {"obstacles": np.array([[1.5, 1.5, 0.15]])},
        "obstacles must be an ObstacleList",
    ),
    case("list from the future", "oracle", 0.0, ZERO_POSE, {"obstacles": ObstacleList(0.5)}, "obstacles stamped"),
    case(
        "list from the future, with obstacles",
        "oracle",
        0.0,
        ZERO_POSE,
        {"obstacles": ObstacleList(0.5, (GOOD,))},
        "obstacles stamped",
    ),
    case(
        "list a microsecond ahead",
        "oracle",
        0.0,
        ZERO_POSE,
        {"obstacles": ObstacleList(1e-6, (GOOD,))},
        "obstacles stamped",
    ),
    case(
        "list stamped in ms", "oracle", 0.0, ZERO_POSE, {"obstacles": ObstacleList(100.0, (GOOD,))}, "obstacles stamped"
    ),
]


@pytest.mark.parametrize("perception, t, pose, inputs, message", STEP_REFUSED)
def test_a_bad_step_is_refused_naming_what(navigators, perception, t, pose, inputs, message):
    error = navigators.refusal(perception, t, pose, inputs)
    assert message.search(str(error)) if isinstance(message, re.Pattern) else message in str(error), error


SEQUENCE_REFUSED = [  # (id, perception, inputs of the steps at t = 0, dt, ..., message of the last one's refusal)
    case("the same scan twice", "lidar", [scan(stamp=0.0), scan(stamp=0.0)], "scan stamped"),
    case("a scan older than the last", "lidar", [scan(stamp=0.0), scan(stamp=-0.05)], "scan stamped"),
    case("an older scan after NO_SCAN", "lidar", [scan(stamp=0.1 - 0.1), NO_SCAN, scan(stamp=-0.2)], "scan stamped"),
    case("the newest then a late one", "lidar", [NO_SCAN, scan(stamp=0.1), scan(stamp=0.05)], "scan stamped"),
    case("a refusal older than the last", "lidar", [scan(stamp=0.0), LaserScan.refusal(-1.0, "x")], "scan stamped"),
    case("a scan ahead of the second step", "lidar", [NO_SCAN, scan(stamp=0.15)], "scan stamped"),
    case(
        "a list ahead of the second step",
        "oracle",
        [ObstacleList(0.0), ObstacleList(0.15, (GOOD,))],
        "obstacles stamped",
    ),
]


@pytest.mark.parametrize("perception, inputs, message", SEQUENCE_REFUSED)
def test_scans_and_lists_out_of_order_are_refused(perception, inputs, message):
    navigator, key, dt = Navigator(scenario(perception)), "scan" if perception == "lidar" else "obstacles", 0.1
    for k, given in enumerate(inputs[:-1]):
        navigator.step(k * dt, ZERO_POSE, **{key: given})
    with pytest.raises(ValueError, match=re.escape(message)):
        navigator.step((len(inputs) - 1) * dt, ZERO_POSE, **{key: inputs[-1]})


REFUSED_THEN_TAKEN = [  # (id, perception, refused step: (late [s], pose, inputs), the input taken at t = 0 then)
    case("t off grid", "lidar", (0.05, ZERO_POSE, SCAN0), NO_SCAN),
    case("NaN pose", "oracle", (0.0, [NAN, 0.0, 0.0], SEEN0), ObstacleList(0.0)),
    case("a future scan, then the scan of t", "lidar", (0.0, ZERO_POSE, {"scan": scan(stamp=0.5)}), scan()),
    case(
        "a future list, then the list of t",
        "oracle",
        (0.0, ZERO_POSE, {"obstacles": ObstacleList(0.5)}),
        ObstacleList(0.0),
    ),
    case("the wrong input", "lidar", (0.0, ZERO_POSE, SEEN0), NO_SCAN),
]


@pytest.mark.parametrize("perception, refused, taken", REFUSED_THEN_TAKEN)
def test_a_refused_step_leaves_the_navigator_as_it_was(perception, refused, taken):
    """After a refusal the same sample is taken (the sample counter did not move; a refused scan's stamp did not
    become the newest), and so is the next sample after another refusal."""
    navigator, key = Navigator(scenario(perception)), "scan" if perception == "lidar" else "obstacles"
    late, pose, inputs = refused
    for k, given in enumerate([taken, NO_SCAN if key == "scan" else ObstacleList(0.1)]):
        with pytest.raises(ValueError):
            navigator.step(0.1 * k + late, pose, **inputs)
        command, diagnostics = navigator.step(0.1 * k, ZERO_POSE, **{key: given})
        assert diagnostics.time == pytest.approx(0.1 * k)
        assert_runs(command, diagnostics, perception)


# ====================================================================== 4. SafePolicy: non-finite inputs


def _reference(scenario_, nan_at=None):
    N = scenario_.controller.horizon
    times = 0.1 * np.arange(N + 1)
    states = np.column_stack([0.022 * np.arange(N + 1), np.zeros(N + 1), np.zeros(N + 1)])
    inputs = np.tile([0.22, 0.0], (N, 1))
    if nan_at == "states":
        states[3, 1] = NAN
    if nan_at == "inputs":
        inputs[0, 0] = INF
    return ReferenceTrajectory(times, states, inputs)


@pytest.mark.parametrize(
    "t, pose, nan_at, reason",
    [
        case("pose NaN", 0.0, [NAN, 0.0, 0.0], None, "bad input: pose"),
        case("pose +inf", 0.0, [0.0, 0.0, INF], None, "bad input: pose"),
        case("pose 2 numbers", 0.0, [0.0, 0.0], None, "bad input: pose"),
        case("time NaN", NAN, [0.0, 0.0, 0.0], None, "bad input: time"),
        case("reference states NaN", 0.0, [0.0, 0.0, 0.0], "states", "bad input: the planner's reference"),
        case("reference inputs +inf", 0.0, [0.0, 0.0, 0.0], "inputs", "bad input: the planner's reference"),
    ],
)
def test_the_policy_stands_still_on_non_finite_inputs(t, pose, nan_at, reason):
    s = scenario("oracle")
    decision, _ = make_policy(s).step(
        t, np.array(pose), _reference(s, nan_at), ObstacleList(0.0, (GOOD,)), memory=ControllerMemory()
    )
    assert decision.mode == "blind" and not decision.command.any()
    assert decision.fallback_reason.startswith(reason), decision.fallback_reason


# ====================================================================== 5. Navigator: finite but absurd values


def test_an_obstacle_the_size_of_the_universe_is_refused_or_stops_the_robot():
    """A radius whose square overflows: refused at the door, or a finite command, never a dead process."""
    try:
        big = obstacle(radius=1e155)
    except ValueError as error:
        assert "Obstacle.radius" in str(error)
        return
    try:
        command, diagnostics = Navigator(scenario("oracle")).step(0.0, ZERO_POSE, obstacles=ObstacleList(0.0, (big,)))
    except BaseException as error:  # noqa: BLE001
        pytest.fail(f"the step raised {error!r}")
    assert_runs(command, diagnostics)


@pytest.mark.parametrize(
    "stamp, fields",
    [
        case("acceleration_std 1e300, list 0.1 s old", -0.1, dict(acceleration_std=1e300)),
        case("a true obstacle, list stamped -1e103 s", -1e103, {}),
        case("a true obstacle, list stamped -1e155 s", -1e155, {}),
    ],
)
def test_an_absurdly_old_or_uncertain_list_is_refused_or_stops_the_robot(stamp, fields):
    try:
        seen = ObstacleList(stamp, (obstacle(**fields),))
    except ValueError as error:
        assert "ObstacleList.stamp" in str(error) or "Obstacle.acceleration_std" in str(error)
        return
    try:
        command, diagnostics = Navigator(scenario("oracle")).step(0.0, ZERO_POSE, obstacles=seen)
    except BaseException as error:  # noqa: BLE001
        pytest.fail(f"the step raised {error!r}")
    assert_runs(command, diagnostics)
    if -stamp > scenario("oracle").sensor_health.max_age_s:  # a stale view: the robot is blind
        assert diagnostics.mode == "blind"


@pytest.mark.parametrize(
    "fields",
    [
        case("centre 1e300", dict(p_WO=[1e300, -1e300])),
        case("velocity 1e300", dict(v_WO=[1e300, 0.0])),
        case("velocity covariance 1e300", dict(velocity_covariance=np.eye(2) * 1e300)),
        case("radius 1e10", dict(radius=1e10)),
        case("position covariance 1e300", dict(position_covariance=np.eye(2) * 1e300)),
    ],
)
def test_huge_but_finite_obstacles_are_refused_at_the_door_or_give_a_finite_command(fields):
    try:
        huge = obstacle(**fields)
    except ValueError as error:  # beyond the door's physical bounds, named
        assert f"Obstacle.{next(iter(fields))}" in str(error), error
        return
    command, diagnostics = Navigator(scenario("oracle")).step(0.0, ZERO_POSE, obstacles=ObstacleList(-0.1, (huge,)))
    assert_runs(command, diagnostics)


# ====================================================================== 6. Scenario values: load_scenario and --set

LATENCY = "plant.command_latency_s"
SCENARIO_REFUSED = [  # (id, overrides, key named)
    case("v_max NaN", ["robot.v_max=.nan"], "robot.v_max"),
    case("v_max +inf", ["robot.v_max=.inf"], "robot.v_max"),
    case("v_max negative", ["robot.v_max=-0.22"], "robot.v_max"),
    case("v_max text", ["robot.v_max=fast"], "robot.v_max"),
    case("v_max 'nan' is text", ["robot.v_max=nan"], "robot.v_max"),
    case("v_max a list", ["robot.v_max=[0.22]"], "robot.v_max"),
    case("v_max a mapping", ["robot.v_max={a: 1}"], "robot.v_max"),
    case("v_max a bool", ["robot.v_max=true"], "robot.v_max"),
    case("v_max 1e400", ["robot.v_max=1.0e+400"], "robot.v_max"),
    case("v_max 1e9 is text in YAML", ["robot.v_max=1e9"], "robot.v_max"),
    case("omega_max zero", ["robot.omega_max=0.0"], "robot.omega_max"),
    case("omega_max -inf", ["robot.omega_max=-.inf"], "robot.omega_max"),
    case("wheel_speed_max negative", ["robot.wheel_speed_max=-1.0"], "robot.wheel_speed_max"),
    case("wheel_separation zero", ["robot.wheel_separation=0.0"], "robot.wheel_separation"),
    case("dt NaN", ["controller.dt=.nan"], "controller.dt"),
    case("dt negative", ["controller.dt=-0.1"], "controller.dt"),
    case("dt off the plant's tick", ["plant.model=turtlebot3", "controller.dt=0.105"], "controller.dt"),
    case("horizon zero", ["controller.horizon=0"], "controller.horizon"),
    case("horizon a float", ["controller.horizon=8.5"], "controller.horizon"),
    case("horizon text", ["controller.horizon=eight"], "controller.horizon"),
    case("horizon 1e9 text", ["controller.horizon=1e9"], "controller.horizon"),
    case("horizon beyond 64 bits", ["controller.horizon=99999999999999999999999"], "controller.horizon"),
    case("horizon 10^8", ["controller.horizon=100000000"], "controller.horizon"),
    case("max_obstacles 10^9", ["controller.max_obstacles=1000000000"], "controller.max_obstacles"),
    case("gamma zero", ["controller.gamma=0.0"], "controller.gamma"),
    case("gamma above 1", ["controller.gamma=1.5"], "controller.gamma"),
    case("safety_margin +inf", ["controller.safety_margin=.inf"], "controller.safety_margin"),
    case("safety_margin negative", ["controller.safety_margin=-0.1"], "controller.safety_margin"),
    case("uncertainty_sigmas NaN", ["controller.uncertainty_sigmas=.nan"], "controller.uncertainty_sigmas"),
    case("state_weights 2 entries", ["controller.state_weights=[1.0, 2.0]"], "controller.state_weights"),
    case("state_weights negative", ["controller.state_weights=[-1.0, 1.0, 1.0]"], "controller.state_weights"),
    case("input_weights zero", ["controller.input_weights=[0.0, 1.0]"], "controller.input_weights"),
    case("solver unknown", ["controller.solver=gurobi"], "controller.solver"),
    case("kind unknown", ["controller.kind=pid"], "controller.kind"),
    case("barrier unknown", ["controller.barrier=magic"], "controller.barrier"),
    case("response latency above dt", ["controller.response.latency_s=0.2"], "controller.response.latency_s"),
    case("response lag negative", ["controller.response.lag_s=-0.1"], "controller.response.lag_s"),
    case("max_solve_time zero", ["controller.max_solve_time_s=0.0"], "controller.max_solve_time_s"),
    case("command_latency huge", [f"{LATENCY}=1.0e+6"], LATENCY),
    case("command_latency 1e6 text", [f"{LATENCY}=1e6"], LATENCY),
    case("command_latency negative", [f"{LATENCY}=-0.01"], LATENCY),
    case("command_latency off the tick", [f"{LATENCY}=0.055"], LATENCY),
    case("command_latency just past 1 s", [f"{LATENCY}=1.01"], LATENCY),
    case("command_latency NaN", [f"{LATENCY}=.nan"], LATENCY),
    case("wheel_lag negative", ["plant.wheel_lag_s=-0.1"], "plant.wheel_lag_s"),
    case("wheel_lag huge", ["plant.wheel_lag_s=1.0e+9"], "plant.wheel_lag_s"),
    case("wheel_lag +inf", ["plant.wheel_lag_s=.inf"], "plant.wheel_lag_s"),
    case("scan_latency huge", ["plant.scan_latency_s=1.0e+3"], "plant.scan_latency_s"),
    case("scan_latency negative", ["plant.scan_latency_s=-0.01"], "plant.scan_latency_s"),
    case("plant model unknown", ["plant.model=tank"], "plant.model"),
    case("wheel slip 60 %", ["plant.model=turtlebot3", "plant.wheel_slip=[0.6, 0.0]"], "plant.wheel_slip"),
    case("wheel slip on the ideal plant", ["plant.wheel_slip=[0.1, 0.0]"], "plant.wheel_slip"),
    case("gyro bias on the ideal plant", ["plant.gyro_bias_rad_s=0.01"], "plant.gyro_bias_rad_s"),
    case("velocity_limit zero", ["plant.velocity_limit=0"], "plant.velocity_limit"),
    case("lidar noise above the estimator's", ["lidar.noise_std=0.02"], "lidar.noise_std"),
    case("lidar noise a bit above", ["lidar.noise_std=0.0101"], "lidar.noise_std"),
    case(
        "lidar noise above the fit's room",
        ["lidar.noise_std=0.05", "estimator.measurement_std=0.05"],
        "lidar.noise_std",
    ),
    case("lidar noise negative", ["lidar.noise_std=-0.01"], "lidar.noise_std"),
    case("lidar noise NaN", ["lidar.noise_std=.nan"], "lidar.noise_std"),
    case("dropout 0.97", ["lidar.dropout_probability=0.97"], "lidar.dropout_probability"),
    case("dropout 0.999", ["lidar.dropout_probability=0.999"], "lidar.dropout_probability"),
    case("dropout 1.0", ["lidar.dropout_probability=1.0"], "lidar.dropout_probability"),
    case("dropout above 1", ["lidar.dropout_probability=1.5"], "lidar.dropout_probability"),
    case("dropout negative", ["lidar.dropout_probability=-0.1"], "lidar.dropout_probability"),
    case("lidar beams 4", ["lidar.beams=4"], "lidar.beams"),
    case("lidar beams too few to confirm", ["lidar.beams=40"], "lidar.beams"),
    case("lidar beams 10^12", ["lidar.beams=1000000000000"], "lidar.beams"),
    case("lidar range_max below range_min", ["lidar.range_max=0.1"], "lidar.range_max"),
    case("lidar range_min negative", ["lidar.range_min=-0.1"], "lidar.range_min"),
    case("lidar period zero", ["lidar.period=0.0"], "lidar.period"),
    case("lidar fail_after NaN", ["lidar.fail_after_s=.nan"], "lidar.fail_after_s"),
    case("lidar fail_after -inf", ["lidar.fail_after_s=-.inf"], "lidar.fail_after_s"),
    case("lidar seed negative", ["lidar.seed=-1"], "lidar.seed"),
    case("lidar spread negative", ["lidar.beam_count_spread=-1"], "lidar.beam_count_spread"),
    case("confirm_hits too many to confirm in time", ["estimator.confirm_hits=100"], "estimator.confirm_hits"),
    case("min_points 2", ["estimator.min_points=2"], "estimator.min_points"),
    case("measurement_std zero", ["estimator.measurement_std=0.0"], "estimator.measurement_std"),
    case("max_age below a period", ["sensor_health.max_age_s=0.3"], "sensor_health.max_age_s"),
    case("min_return_fraction above 1", ["sensor_health.min_return_fraction=1.5"], "sensor_health.min_return_fraction"),
    case("obstacle radius zero", ["obstacles.0.radius=0"], "obstacles.0.radius"),
    case("obstacle radius negative", ["obstacles.0.radius=-0.15"], "obstacles.0.radius"),
    case("obstacle radius NaN", ["obstacles.0.radius=.nan"], "obstacles.0.radius"),
    case("obstacle position NaN", ["obstacles.0.position=[.nan, 1.5]"], "obstacles.0.position"),
    case("obstacle position 1 number", ["obstacles.0.position=[1.5]"], "obstacles.0.position"),
    case("obstacle position 3 numbers", ["obstacles.0.position=[1.5, 1.5, 0.0]"], "obstacles.0.position"),
    case("obstacle position a scalar", ["obstacles.0.position=1.5"], "obstacles.0.position"),
    case("obstacle velocity +inf", ["obstacles.0.velocity=[.inf, 0.0]"], "obstacles.0.velocity"),
    case("obstacle on the start", ["obstacles.0.position=[0.1, 0.0]"], "start"),
    case("goal inside a static obstacle", ["goal.x=1.5", "goal.y=1.5"], "goal"),
    case("obstacles a number", ["obstacles=5"], "obstacles"),
    case("start outside the workspace", ["start.x=10.0"], "start"),
    case("start x +inf", ["start.x=.inf"], "start.x"),
    case("goal theta NaN", ["goal.theta=.nan"], "goal.theta"),
    case("workspace inverted", ["workspace.x_max=-2.0"], "workspace.x_max"),
    case("workspace +inf", ["workspace.x_max=.inf"], "workspace.x_max"),
    case("perception unknown", ["perception=sonar"], "perception"),
    case("goal_tolerance zero", ["goal_tolerance=0.0"], "goal_tolerance"),
    case("time_limit negative", ["time_limit_s=-1.0"], "time_limit_s"),
    case("lidar null", ["lidar=null"], "lidar"),
    case("unknown key", ["robot.vmax=0.2"], "robot.vmax"),
    case("unknown section", ["nonsense.key=1"], "nonsense"),
    case("unknown leaf", ["lidar.noise=0.01"], "lidar.noise"),
    case("a key under a number", ["robot.v_max.x=1"], "robot.v_max"),
    case("obstacle index out of range", ["obstacles.5.radius=0.2"], "obstacles.5"),
    case("obstacle index not a number", ["obstacles.x.radius=0.2"], "obstacles.x"),
    case("no =", ["robot.v_max"], "robot.v_max"),
    case("no key", ["=0.2"], "=0.2"),
    case("value not YAML", ["robot.v_max=["], "robot.v_max"),
]


@pytest.mark.parametrize("overrides, key", SCENARIO_REFUSED)
def test_a_bad_scenario_value_is_refused_naming_the_key(overrides, key):
    with pytest.raises(ScenarioError, match=re.escape(key)):
        load_scenario("paper-static", overrides=overrides)


@pytest.mark.parametrize("overrides, key", SCENARIO_REFUSED)
def test_a_bad_set_is_one_line_naming_the_key(tmp_path, capsys, overrides, key):
    argv = ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run")]
    refused(capsys, argv + [a for o in overrides for a in ("--set", o)], "--set", key)
    assert not (tmp_path / "run" / "summary.json").exists()


SCENARIO_ACCEPTED = [  # (id, overrides, (key, value) applied)
    case("dropout 0.1", ["lidar.dropout_probability=0.1"], ("lidar.dropout_probability", 0.1)),
    case("dropout 0.5", ["lidar.dropout_probability=0.5"], ("lidar.dropout_probability", 0.5)),
    case("noise equal to the estimator's", ["lidar.noise_std=0.01"], ("lidar.noise_std", 0.01)),
    case("noise zero", ["lidar.noise_std=0.0"], ("lidar.noise_std", 0.0)),
    case(
        "noisy LiDAR, noisier estimator",
        ["lidar.noise_std=0.015", "estimator.measurement_std=0.015"],
        ("lidar.noise_std", 0.015),
    ),
    case("noise irrelevant with oracle", ["perception=oracle", "lidar.noise_std=0.05"], ("lidar.noise_std", 0.05)),
    case(
        "dropout irrelevant with oracle",
        ["perception=oracle", "lidar.dropout_probability=0.99"],
        ("lidar.dropout_probability", 0.99),
    ),
    case("wheel_lag zero", ["plant.wheel_lag_s=0.0"], ("plant.wheel_lag_s", 0.0)),
    case("wheel_lag at its bound", ["plant.wheel_lag_s=2.0"], ("plant.wheel_lag_s", 2.0)),
    case(
        "command_latency at its bound",
        ["mismatch_study=true", "plant.model=turtlebot3", f"{LATENCY}=1.0"],
        (LATENCY, 1.0),
    ),
    case("command_latency zero", [f"{LATENCY}=0.0"], (LATENCY, 0.0)),
    case("fail_after +inf", ["lidar.fail_after_s=.inf"], ("lidar.fail_after_s", INF)),
    case("no wheel limit", ["robot.wheel_speed_max=.inf"], ("robot.wheel_speed_max", INF)),
    case("radius tiny, oracle", ["perception=oracle", "obstacles.0.radius=1.0e-6"], ("obstacles.0.radius", 1e-6)),
    case("horizon 1", ["controller.horizon=1"], ("controller.horizon", 1)),
    case("gamma 1", ["controller.gamma=1.0"], ("controller.gamma", 1.0)),
    case("an int for a float", ["robot.v_max=1"], ("robot.v_max", 1.0)),
]


def _value(scenario_, dotted):
    node = scenario_
    for part in dotted.split("."):
        node = node[int(part)] if part.isdigit() else getattr(node, part)
    return node


@pytest.mark.parametrize("overrides, applied", SCENARIO_ACCEPTED)
def test_a_valid_edge_scenario_value_is_accepted(overrides, applied):
    assert _value(load_scenario("paper-static", overrides=overrides), applied[0]) == applied[1]


SCENARIO_TYPE_BUG = (
    "validate_scenario (Navigator's door for a Scenario built or changed in Python) checks no types: a field of "
    "the wrong type raises TypeError/AttributeError/numpy's ValueError from a comparison or from pydrake, naming no key"
)


def _set(path, value):
    """A change to a Scenario object: ``path`` dotted, list entries by index."""

    def change(s):
        *parents, last = path.split(".")
        node = s
        for part in parents:
            node = node[int(part)] if part.isdigit() else getattr(node, part)
        setattr(node, last, value)

    return change


SCENARIO_OBJECT_REFUSED = [  # (id, change to a loaded paper-static, key named)
    case("v_max NaN", _set("robot.v_max", NAN), "robot.v_max"),
    case("noise above the estimator's", _set("lidar.noise_std", 0.05), "lidar.noise_std"),
    case("dropout 0.99", _set("lidar.dropout_probability", 0.99), "lidar.dropout_probability"),
    case("radius zero", _set("obstacles.0.radius", 0.0), "obstacles.0.radius"),
    case("position a string", _set("obstacles.0.position", "here"), "obstacles.0.position"),
    case("weights NaN", _set("controller.state_weights", [1.0, NAN, 1.0]), "controller.state_weights"),
    case("start NaN", _set("start.x", NAN), "start.x"),
    case("solver None", _set("controller.solver", None), "controller.solver"),
    case("perception unknown", _set("perception", "sonar"), "perception"),
    case("LiDAR faster than the controller", _set("lidar.period", 0.05), "lidar.period"),
    case("v_max a string", _set("robot.v_max", "fast"), "robot.v_max"),
    case("v_max None", _set("robot.v_max", None), "robot.v_max"),
    case("v_max an array", _set("robot.v_max", np.array([0.22])), "robot.v_max"),
    case("horizon a float", _set("controller.horizon", 8.5), "controller.horizon"),
    case("horizon a string", _set("controller.horizon", "8"), "controller.horizon"),
    case("beams a float", _set("lidar.beams", 360.5), "lidar.beams"),
    case("seed a string", _set("lidar.seed", "abc"), "lidar.seed"),
    case("obstacles None", _set("obstacles", None), "obstacles"),
    case("lidar None", _set("lidar", None), "lidar"),
]


@pytest.mark.parametrize("change, key", SCENARIO_OBJECT_REFUSED)
def test_a_scenario_changed_in_python_is_refused_by_the_navigator_naming_the_key(change, key):
    changed = copy.deepcopy(load_scenario("paper-static"))
    change(changed)
    with pytest.raises(ValueError, match=re.escape(key)):
        Navigator(changed)


@pytest.mark.parametrize("given", [case("a name", "paper-static"), case("None", None), case("a dict", {})])
def test_a_navigator_of_something_else_than_a_scenario_says_so(given):
    with pytest.raises((TypeError, ValueError), match="Scenario|load_scenario"):
        Navigator(given)


# ====================================================================== 7. The command line's own options


def exit_code(argv) -> int:
    try:
        return check_arguments(argv)
    except SystemExit as stop:  # argparse's errors
        return stop.code


def refused(capsys, argv, *needles) -> str:
    """The checks of ``argv`` exit 2 with one line on stderr, ``drake-mpccbf ...``, holding every needle."""
    code = exit_code(argv)
    captured = capsys.readouterr()
    assert code == 2, (code, captured.err)
    lines = captured.err.splitlines()
    assert len(lines) == 1 and captured.err.endswith("\n"), captured.err
    assert lines[0].startswith("drake-mpccbf") and ": error: " in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out, captured
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def files(tmp_path):
    """Hostile input files: {tmp}/NAME in an argument list is this folder's file NAME."""
    text = USERS_SCENARIO
    contents = {
        "binary.yaml": b"\x89PNG\r\n\x1a\n\x00\x00\xff",
        "cut-in-the-goal.yaml": text[: text.index("\ngoal:") + 12].encode(),  # inside goal: {x: ...}
        "cut-mid-line.yaml": text[: text.index(": [") + 4].encode(),  # inside the first [x, y, ...]
        "cut-before-goal.yaml": text[: text.index("\ngoal:") + 1].encode(),
        "cut-in-a-comment.yaml": text[: text.index("#", text.index("\ncontroller:")) + 3].encode(),
        "empty.yaml": b"",
        "comments.yaml": b"# nothing but a comment\n",
        "list.yaml": b"- 1\n- 2\n",
        "scalar.yaml": b"paper-static\n",
        "tabs.yaml": b"robot:\n\tv_max: 0.2\n",
        "unknown.yaml": b"colour: red\n",
        "a-file": b"not a folder\n",
        "counterexamples.json": b"{not json",
        "bag.mcap": b"not an mcap",
    }
    for name, content in contents.items():
        (tmp_path / name).write_bytes(content)
    (tmp_path / "folder.yaml").mkdir()
    return tmp_path


SIM = ["simulate", "--scenario", "paper-static", "--out", "{tmp}/run"]
VERIFY = ["verify", "--scenario", "paper-static", "--out", "{tmp}/run"]
COMPARE = ["compare", "--out", "{tmp}/run"]
KERNELS = ["kernels", "--out", "{tmp}/run"]
TRUNCATED_BUG = (
    "a scenario file cut at a line (a half-copied file) is valid YAML: every key it lost takes its default, "
    "goal = start = (0, 0, 0), and the run 'arrives' at once; nothing requires start and goal to be written"
)
OPTIONS_REFUSED = [  # (id, argv, needles)
    case("samples 0", [*VERIFY, "--samples", "0"], ["--samples"]),
    case("samples negative", [*VERIFY, "--samples=-1"], ["--samples"]),
    case("samples text", [*VERIFY, "--samples", "many"], ["--samples"]),
    case("samples a float", [*VERIFY, "--samples", "1.5"], ["--samples"]),
    case("samples NaN", [*VERIFY, "--samples", "nan"], ["--samples"]),
    case("samples 1e9 notation", [*VERIFY, "--samples", "1e9"], ["--samples"]),
    case("samples above the bound", [*VERIFY, "--samples", "10000001"], ["--samples"]),
    case("rollouts negative", [*VERIFY, "--rollouts=-1"], ["--rollouts"]),
    case("rollouts above the bound", [*VERIFY, "--rollouts", "100001"], ["--rollouts"]),
    case("rollout-s inf", [*VERIFY, "--rollout-s", "inf"], ["--rollout-s"]),
    case("rollout-s a day", [*VERIFY, "--rollout-s", "86400"], ["--rollout-s"]),
    case("workers 0", [*VERIFY, "--workers", "0"], ["--workers"]),
    case("workers 10000", [*VERIFY, "--workers", "10000"], ["--workers"]),
    case("seed negative", [*VERIFY, "--seed=-1"], ["--seed"]),
    case("verify bad --set", [*VERIFY, "--set", "lidar.noise_std=0.05"], ["--set", "lidar.noise_std"]),
    case("scenarios-per-family 0", [*COMPARE, "--scenarios-per-family", "0"], ["--scenarios-per-family"]),
    case("scenarios-per-family negative", [*COMPARE, "--scenarios-per-family=-3"], ["--scenarios-per-family"]),
    case("scenarios-per-family text", [*COMPARE, "--scenarios-per-family", "x"], ["--scenarios-per-family"]),
    case("scenarios-per-family a float", [*COMPARE, "--scenarios-per-family", "2.5"], ["--scenarios-per-family"]),
    case("scenarios-per-family huge", [*COMPARE, "--scenarios-per-family", "10001"], ["--scenarios-per-family"]),
    case("unknown family", [*COMPARE, "--family", "diagonal"], ["--family", "diagonal"]),
    case("unknown family after a good one", [*COMPARE, "--family", "static", "--family", "zigzag"], ["--family"]),
    case("unknown controller", [*COMPARE, "--controller", "pid"], ["--controller", "pid"]),
    case("empty controller", [*COMPARE, "--controller", ""], ["--controller"]),
    case("unknown perception", [*COMPARE, "--perception", "sonar"], ["--perception"]),
    case(
        "compare bad --set",
        [*COMPARE, "--family", "static", "--set", "plant.wheel_lag_s=-1.0"],
        ["--set", "plant.wheel_lag_s"],
    ),
    case("empty scheduler", [*COMPARE, "--scheduler", ""], ["--scheduler"]),
    case("shape too coarse", [*KERNELS, "--shape", "1", "2", "3"], ["--shape"]),
    case("shape one axis too coarse", [*KERNELS, "--shape", "61", "61", "4"], ["--shape"]),
    case("shape text", [*KERNELS, "--shape", "a", "b", "c"], ["--shape"]),
    case("shape two numbers", [*KERNELS, "--shape", "61", "61"], ["--shape"]),
    case("shape negative", [*KERNELS, "--shape", "61", "-61", "41"], ["--shape"]),
    case("shape floats", [*KERNELS, "--shape", "61.5", "61", "41"], ["--shape"]),
    case("shape beyond memory", [*KERNELS, "--shape", "100000", "100000", "1000"], ["--shape", "GiB"]),
    case("kernel rollouts too few", [*KERNELS, "--rollouts", "5"], ["--rollouts"]),
    case("kernels bad --set", [*KERNELS, "--set", "robot.v_max=.nan"], ["--set", "robot.v_max"]),
    case(
        "missing scenario file",
        ["simulate", "--scenario", "{tmp}/missing.yaml", "--out", "{tmp}/run"],
        ["--scenario", "not found"],
    ),
    case("scenario a folder", ["simulate", "--scenario", "{tmp}/folder.yaml", "--out", "{tmp}/run"], ["--scenario"]),
    case("scenario not text", ["simulate", "--scenario", "{tmp}/binary.yaml", "--out", "{tmp}/run"], ["--scenario"]),
    case(
        "scenario cut in its goal",
        ["simulate", "--scenario", "{tmp}/cut-in-the-goal.yaml", "--out", "{tmp}/run"],
        ["--scenario", "not valid YAML"],
    ),
    case(
        "scenario cut mid-line",
        ["simulate", "--scenario", "{tmp}/cut-mid-line.yaml", "--out", "{tmp}/run"],
        ["--scenario", "not valid YAML"],
    ),
    case(
        "scenario cut before its goal",
        ["simulate", "--scenario", "{tmp}/cut-before-goal.yaml", "--out", "{tmp}/run"],
        ["--scenario", "goal"],
    ),
    case(
        "scenario cut in a comment",
        ["simulate", "--scenario", "{tmp}/cut-in-a-comment.yaml", "--out", "{tmp}/run"],
        ["--scenario", "goal"],
    ),
    case("scenario empty", ["simulate", "--scenario", "{tmp}/empty.yaml", "--out", "{tmp}/run"], ["--scenario"]),
    case(
        "scenario only comments",
        ["simulate", "--scenario", "{tmp}/comments.yaml", "--out", "{tmp}/run"],
        ["--scenario"],
    ),
    case("scenario a list", ["simulate", "--scenario", "{tmp}/list.yaml", "--out", "{tmp}/run"], ["--scenario"]),
    case("scenario a scalar", ["simulate", "--scenario", "{tmp}/scalar.yaml", "--out", "{tmp}/run"], ["--scenario"]),
    case(
        "scenario with tabs",
        ["simulate", "--scenario", "{tmp}/tabs.yaml", "--out", "{tmp}/run"],
        ["--scenario", "not valid YAML"],
    ),
    case(
        "scenario unknown key",
        ["simulate", "--scenario", "{tmp}/unknown.yaml", "--out", "{tmp}/run"],
        ["--scenario", "colour"],
    ),
    case("scenario unknown name", ["simulate", "--scenario", "paper-statik", "--out", "{tmp}/run"], ["--scenario"]),
    case("scenario empty name", ["simulate", "--scenario", "", "--out", "{tmp}/run"], ["--scenario"]),
    case("scenario missing", ["simulate", "--out", "{tmp}/run"], ["--scenario"]),
    case("out a file", ["simulate", "--scenario", "paper-static", "--out", "{tmp}/a-file"], ["--out"]),
    case("out under a file", ["simulate", "--scenario", "paper-static", "--out", "{tmp}/a-file/run"], ["--out"]),
    case("out empty", ["simulate", "--scenario", "paper-static", "--out", ""], ["--out"]),
    case("verify out a file", ["verify", "--scenario", "paper-static", "--out", "{tmp}/a-file"], ["--out"]),
    case("compare out a file", ["compare", "--family", "static", "--out", "{tmp}/a-file"], ["--out"]),
    case("kernels out a file", ["kernels", "--out", "{tmp}/a-file"], ["--out"]),
    case("meshcat port privileged", [*SIM, "--meshcat", "--meshcat-port", "80"], ["--meshcat-port"]),
    case("show-scenario bad --set", ["show-scenario", "paper-static", "--set", "goal.theta=.nan"], ["goal.theta"]),
    case("show-scenario missing file", ["show-scenario", "{tmp}/missing.yaml"], ["scenario", "not found"]),
    case("replay missing file", ["replay", "{tmp}/missing.json"], ["counterexamples"]),
    case("replay not JSON", ["replay", "{tmp}/counterexamples.json"], ["counterexamples"]),
    case("replay index negative", ["replay", "{tmp}/counterexamples.json", "--index=-1"], ["--index"]),
    case("fit-plant missing bag", ["fit-plant", "{tmp}/missing.mcap"], ["bag"]),
    case("fit-plant not a bag", ["fit-plant", "{tmp}/bag.mcap"], ["bag"]),
    case(
        "emulator drop-scans 1.5",
        ["turtlebot3-emulator", "--scenario", "paper-static", "--drop-scans", "1.5"],
        ["--drop-scans"],
    ),
    case(
        "emulator bad --set",
        ["turtlebot3-emulator", "--scenario", "paper-static", "--set", "lidar.dropout_probability=1.0"],
        ["--set", "lidar.dropout_probability"],
    ),
    case(
        "hil discovery-timeout NaN",
        ["hil", "--scenario", "paper-static", "--out", "{tmp}/run", "--discovery-timeout", "nan"],
        ["--discovery-timeout"],
    ),
    case("unknown command", ["drive"], ["drake-mpccbf: error:"]),
    case("unknown option", [*SIM, "--speed", "fast"], ["--speed"]),
]


@pytest.mark.parametrize("argv, needles", OPTIONS_REFUSED)
def test_a_bad_option_is_one_line_naming_it(files, capsys, argv, needles):
    refused(capsys, [a.replace("{tmp}", str(files)) for a in argv], *needles)
    assert not (files / "run" / "summary.json").exists()
    assert (files / "a-file").read_bytes() == b"not a folder\n"


@pytest.mark.parametrize(
    "argv",
    [
        case("simulate", SIM),
        case("simulate with accepted --set", [*SIM, "--set", "lidar.dropout_probability=0.1"]),
        case("verify", [*VERIFY, "--samples", "1", "--rollouts", "0"]),
        case("compare", [*COMPARE, "--family", "static", "--controller", "cbf_qp", "--scenarios-per-family", "1"]),
        case("show-scenario", ["show-scenario", "paper-static-walled"]),
    ],
)
def test_good_arguments_pass_the_checks(files, capsys, argv):
    assert exit_code([a.replace("{tmp}", str(files)) for a in argv]) == 0, capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, needle",
    [
        case("bad --set", [*SIM, "--set", "lidar.noise_std=0.05"], "lidar.noise_std"),
        case("bad option", [*VERIFY, "--samples", "0"], "--samples"),
        case(
            "truncated scenario",
            ["simulate", "--scenario", "{tmp}/cut-mid-line.yaml", "--out", "{tmp}/run"],
            "--scenario",
        ),
    ],
)
def test_the_installed_command_exits_2_with_one_line(files, argv, needle):
    """The real process, as a user runs it: no traceback from anything the checks raise."""
    script = shutil.which("drake-mpccbf", path=str(Path(sys.executable).parent))
    command = [script] if script else [sys.executable, "-m", "drake_mpccbf.cli"]
    done = subprocess.run(
        command + [a.replace("{tmp}", str(files)) for a in argv], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2, done
    assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith("drake-mpccbf"), done.stderr
    assert needle in done.stderr and "Traceback" not in done.stderr + done.stdout


# ====================================================================== 8. Kernel tables: damaged, missing, foreign

SLOW_ROBOT = "robot.v_max=0.2"  # no shipped tables for its input box: they are looked up in the cache


@pytest.fixture
def kernel_cache(tmp_path, monkeypatch):
    """An empty cache folder ($DRAKE_MPCCBF_CACHE) and no tables remembered from earlier loads."""
    monkeypatch.setenv("DRAKE_MPCCBF_CACHE", str(tmp_path / "cache"))
    kernel.load_tables.cache_clear()
    yield tmp_path / "cache" / "kernels"
    kernel.load_tables.cache_clear()


def _shipped_table() -> bytes:
    return min(kernel.SHIPPED.glob("*.npz")).read_bytes()


def _npz_without_checksum() -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, W=np.zeros(3))
    return buffer.getvalue()


TABLE_FILES = [  # (id, content of the cached table file or None for none, needles)
    case("no tables", None, ["controller.barrier", "no viability kernel tables", "drake-mpccbf kernels"]),
    case("garbage", lambda: b"garbage", ["controller.barrier", "not an .npz archive"]),
    case("empty file", lambda: b"", ["controller.barrier", "not an .npz archive"]),
    case("truncated", lambda: _shipped_table()[: len(_shipped_table()) // 2], ["controller.barrier", "kernel tables"]),
    case("another spec's tables", _shipped_table, ["controller.barrier", "another spec"]),
    case("an npz that is no table", _npz_without_checksum, ["controller.barrier", "no checksum"]),
]


@pytest.mark.parametrize("content, needles", TABLE_FILES)
def test_missing_or_damaged_kernel_tables_are_one_line(kernel_cache, tmp_path, capsys, content, needles):
    if content is not None:
        spec = kernel.spec_for(load_scenario("paper-static", overrides=[SLOW_ROBOT]).robot, 0.1)
        kernel_cache.mkdir(parents=True)
        (kernel_cache / f"{spec.key()}.npz").write_bytes(content())
    refused(
        capsys,
        ["simulate", "--scenario", "paper-static", "--out", str(tmp_path / "run"), "--set", SLOW_ROBOT],
        "--set",
        *needles,
    )


@pytest.mark.parametrize("content", [case(p.id, p.values[0]) for p in TABLE_FILES[1:]])
def test_a_damaged_kernel_table_file_is_a_value_error_naming_the_file(kernel_cache, content):
    spec = kernel.spec_for(load_scenario("paper-static", overrides=[SLOW_ROBOT]).robot, 0.1)
    kernel_cache.mkdir(parents=True)
    path = kernel_cache / f"{spec.key()}.npz"
    path.write_bytes(content())
    with pytest.raises(ValueError, match=re.escape(str(path))):
        kernel.load_tables(spec)


def test_a_cache_folder_that_cannot_be_written_is_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "a-file").write_text("x")
    monkeypatch.setenv("DRAKE_MPCCBF_CACHE", str(tmp_path / "a-file"))
    refused(capsys, ["kernels", "--out", str(tmp_path / "run")], "cannot be written", "DRAKE_MPCCBF_CACHE")


# ====================================================================== 9. Valid inputs must not end in a keep-out


def _closed_loop(scenario_, sensor, steps=None):
    """Drive scenario_'s Navigator with a unicycle; ``sensor(k, t, pose)`` gives each step's inputs. Returns the
    poses at the samples and whether the goal was reached."""
    navigator, dt = Navigator(scenario_), scenario_.controller.dt
    pose, poses = scenario_.start.as_array(), []
    for k in range(steps or int(scenario_.time_limit_s / dt)):
        t = k * dt
        poses.append(pose)
        command, diagnostics = navigator.step(t, pose, **sensor(k, t, pose))
        assert_runs(command, diagnostics, scenario_.perception)
        pose = unicycle_step(pose, command, dt)
        if np.linalg.norm(pose_error(pose, scenario_.goal.as_array())) < scenario_.goal_tolerance:
            return np.array(poses + [pose]), True
    return np.array(poses), False


def _assert_outside_every_keep_out(scenario_, poses):
    dt, margin = scenario_.controller.dt, scenario_.controller.safety_margin
    for k, pose in enumerate(poses):
        for i, o in enumerate(true_obstacles(scenario_.obstacles, k * dt).obstacles):
            gap = np.linalg.norm(pose[:2] - o.p_WO) - (o.radius + margin)
            assert gap >= -1e-9, f"step {k}: inside the keep-out circle of obstacles.{i} by {-gap:.4f} m"


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, age_steps",
    [
        case("paper-dynamic, the list of t", "paper-dynamic", 0),
        case("paper-dynamic, a list one sample old", "paper-dynamic", 1),
        case("crowded, the list of t", "crowded", 0),
        case("paper-static, a list one sample old", "paper-static", 1),
        case("paper-dynamic, a list three samples old", "paper-dynamic", 3),
        case("crowded, a list three samples old", "crowded", 3),
    ],
)
def test_oracle_obstacles_given_with_their_velocity_are_never_entered(name, age_steps):
    s = load_scenario(name, overrides=["perception=oracle"])
    dt = s.controller.dt

    def sensor(k, t, pose):
        return {"obstacles": true_obstacles(s.obstacles, max(k - age_steps, 0) * dt)}

    poses, reached = _closed_loop(s, sensor)
    _assert_outside_every_keep_out(s, poses)
    assert reached


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, overrides",
    [
        case("paper-static in a room", "paper-static-walled", []),
        case("paper-dynamic in a room", "paper-dynamic-walled", []),
        case("paper-static, open world", "paper-static", []),
        case("paper-static, 10 % dropout", "paper-static-walled", ["lidar.dropout_probability=0.1"]),
        case("paper-static, sensor as noisy as allowed", "paper-static-walled", ["lidar.noise_std=0.01"]),
    ],
)
def test_lidar_sweeps_from_a_users_loop_are_never_entered(name, overrides):
    """Sweeps made as examples/lidar_loop.py makes them (5 Hz, handed over at the next sample)."""
    s = load_scenario(name, overrides=overrides)
    walls, held = wall_segments(s.all_walls()), {}

    def sensor(k, t, pose):
        handed = held.pop("scan", NO_SCAN)
        if k % 2 == 0:
            held["scan"] = simulate_scan(pose, true_obstacles(s.obstacles, t), walls, config=s.lidar, stamp=t)
        return {"scan": handed}

    poses, reached = _closed_loop(s, sensor)
    _assert_outside_every_keep_out(s, poses)
    assert reached


@pytest.mark.slow
def test_a_clockwise_sweep_listed_against_the_turn_is_never_entered():
    """Each sweep's ranges as a clockwise sensor lists them: the same beams, time_increment negative, stamped at
    ranges[0] (taken last). Accepted at the door, and the robot stays out of every keep-out circle."""
    s = load_scenario("paper-static-walled")
    walls, held = wall_segments(s.all_walls()), {}

    def sensor(k, t, pose):
        handed = held.pop("scan", NO_SCAN)
        if k % 2 == 0:
            instant = simulate_scan(pose, true_obstacles(s.obstacles, t), walls, config=s.lidar, stamp=t)
            held["scan"] = dc.replace(instant, time_increment=-1e-6)
        return {"scan": handed}

    poses, reached = _closed_loop(s, sensor)
    _assert_outside_every_keep_out(s, poses)
    assert reached
