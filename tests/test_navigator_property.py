"""Property: whatever a user builds and hands ``Navigator.step``, the outcome is one of two things.

Either a ``ValueError`` whose message names what is wrong (the class and field at the door, ``LaserScan.``,
``Obstacle.``, ``ObstacleList.``, or the step's own checks: ``pose``, ``scan stamped``, ``obstacles stamped``),
or a command: [v, omega] (2,), finite, within the robot's limits, with diagnostics whose mode is one of mpc, qp,
fallback, blind, waiting, and a proposal (mpc, qp) sent only where it passed the one-step DCBF check. Never a
``SystemExit``, never another exception: every example's body catches ``BaseException`` and fails with its repr.

Each example is a short run of a fresh Navigator (paper-static, about 10 ms to build): 1 to 3 steps at the
sample times t = k dt, k counting the steps taken; a refused step must leave the navigator where it was, so the
next one is at the same t (a navigator that moved on would refuse it as off the grid, naming no field here).

Every float a field takes is arbitrary: NaN, the infinities and the largest finite magnitudes included.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from drake_mpccbf import NO_SCAN, NOT_OBSERVED, LaserScan, Navigator, Obstacle, ObstacleList, load_scenario
from drake_mpccbf.control.safety_check import DCBF_TOLERANCE

pytestmark = [
    pytest.mark.filterwarnings("ignore::UserWarning"),  # SensorWarning, BeyondTablesWarning: shown, not raised
    pytest.mark.filterwarnings("ignore::RuntimeWarning"),  # numpy's overflow in arithmetic on huge finite values
]

SCENARIOS = {
    "lidar": load_scenario("paper-static"),
    "oracle": load_scenario("paper-static", overrides=["perception=oracle"]),
    "oracle cbf_qp": load_scenario("paper-static", overrides=["perception=oracle", "controller.kind=cbf_qp"]),
}
DT = 0.1
MODES = {"mpc", "qp", "fallback", "blind", "waiting"}
NAMED = {  # what a refusal's message must name, by where it came from
    "scan": ("LaserScan.",),
    "obstacles": ("Obstacle.", "ObstacleList."),
    "step": ("pose", "scan stamped", "obstacles stamped"),
}
SETTINGS = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# ---------------------------------------------------------------------- strategies

ANY = st.floats(allow_nan=True, allow_infinity=True)  # every float, subnormals and the extremes included
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])


def about(value: float, *, spread: float, wild: bool = True) -> st.SearchStrategy[float]:
    """Values near ``value``, or (``wild``) sometimes any float at all."""
    near = st.one_of(st.just(value), st.floats(value - spread, value + spread))
    return st.one_of(near, ANY) if wild else near


def stamps(t: float, wild: bool = True) -> st.SearchStrategy[float]:
    """Stamps around the step's time t: at it, a little before or after, or (``wild``) any float."""
    near = st.one_of(st.just(t), st.floats(t - 1.0, t + 0.3), st.sampled_from([t - DT, t - 2 * DT, t + DT]))
    return st.one_of(near, ANY) if wild else near


@st.composite
def scans(draw, t: float) -> dict:
    """The fields of a LaserScan (built in the test body), NO_SCAN, or a refusal. Half the sweeps are wild (any
    float for every field, any range), half realistic (a sensor's values: ranges >= 0, NaN or +inf)."""
    kind = draw(st.sampled_from(["sweep"] * 6 + ["no scan", "refusal"]))
    if kind == "no scan":
        return {"kind": kind}
    if kind == "refusal":
        return {"kind": kind, "stamp": draw(stamps(t)), "reason": draw(st.text(max_size=20))}
    wild = draw(st.booleans())
    beams = draw(st.one_of(st.integers(0, 720), st.sampled_from([0, 1, 2, 350, 360, 720])))
    ranges = st.one_of(st.floats(0.0, 10.0), st.sampled_from([math.nan, math.inf]), *([ANY] if wild else []))
    return {
        "kind": kind,
        "stamp": draw(stamps(t, wild=wild)),
        "angle_min": draw(about(-math.pi, spread=math.pi, wild=wild)),
        "angle_increment": draw(about(2 * math.pi / max(beams, 1), spread=0.1 / max(beams, 1), wild=wild)),
        "ranges": draw(arrays(np.float64, beams, elements=ranges, fill=ranges)),
        "range_min": draw(about(0.16, spread=0.15, wild=wild)),
        "range_max": draw(about(8.0, spread=4.0, wild=wild)),
        "scan_time": draw(about(0.2, spread=0.2, wild=wild)),
        "time_increment": draw(about(0.0, spread=0.2 / max(beams, 1), wild=wild)),
    }


def matrices(wild: bool = True) -> st.SearchStrategy[np.ndarray]:
    """2 x 2 covariances: none, positive semi-definite ones (L L^T), or (``wild``) any four numbers."""
    small = st.floats(-0.3, 0.3)
    psd = st.lists(small, min_size=4, max_size=4).map(lambda v: np.reshape(v, (2, 2)) @ np.reshape(v, (2, 2)).T)
    if not wild:
        return st.one_of(st.just(np.zeros((2, 2))), psd)
    return st.one_of(st.just(np.zeros((2, 2))), psd, arrays(np.float64, (2, 2), elements=ANY))


@st.composite
def obstacles(draw) -> dict:
    """The fields of an Obstacle (built in the test body): wild (any float for every field, arbitrary matrices)
    or realistic (an estimate's values: a small positive radius, a PSD covariance)."""
    wild = draw(st.booleans())
    radius = st.floats(0.01, 0.5)
    fields = {
        "p_WO": draw(st.lists(about(1.5, spread=2.5, wild=wild), min_size=2, max_size=2)),
        "radius": draw(st.one_of(radius, ANY) if wild else radius),
        "v_WO": draw(st.lists(about(0.0, spread=0.5, wild=wild), min_size=2, max_size=2)),
    }
    if draw(st.booleans()):
        matrix = matrices(wild)
        fields["position_covariance"] = draw(matrix)
        fields["velocity_covariance"] = draw(matrix)
        fields["position_velocity_covariance"] = draw(
            st.one_of(st.just(np.zeros((2, 2))), matrix) if wild else st.just(np.zeros((2, 2)))
        )
        accelerations = st.floats(0.0, 1.0)
        fields["acceleration_std"] = draw(st.one_of(accelerations, ANY) if wild else accelerations)
    return fields


@st.composite
def obstacle_lists(draw, t: float) -> dict:
    """A stamp and 0 to 4 obstacles' fields, or NOT_OBSERVED."""
    if draw(st.integers(0, 9)) == 0:
        return {"kind": "not observed"}
    stamp = draw(stamps(t))
    return {"kind": "list", "stamp": stamp, "obstacles": draw(st.lists(obstacles(), max_size=4))}


def poses() -> st.SearchStrategy:
    """[x, y, theta]: mostly in the workspace, any floats, or the wrong number of them."""
    good = st.lists(st.floats(-1.0, 4.0), min_size=3, max_size=3)
    wild = st.lists(about(0.0, spread=4.0), min_size=3, max_size=3)
    wrong = st.lists(st.floats(-1.0, 4.0), min_size=0, max_size=5)
    return st.one_of(good, good, wild, wrong)


# ---------------------------------------------------------------------- the property


def build_scan(fields: dict) -> LaserScan:
    if fields["kind"] == "no scan":
        return NO_SCAN
    if fields["kind"] == "refusal":
        return LaserScan.refusal(fields["stamp"], fields["reason"])
    return LaserScan(**{k: v for k, v in fields.items() if k != "kind"})


def build_obstacles(fields: dict) -> ObstacleList:
    if fields["kind"] == "not observed":
        return NOT_OBSERVED
    return ObstacleList(fields["stamp"], tuple(Obstacle(**o) for o in fields["obstacles"]))


def assert_refused_naming(error: BaseException, where: str) -> None:
    assert isinstance(error, ValueError), f"{where}: not a ValueError: {error!r}"
    assert any(name in str(error) for name in NAMED[where]), f"{where}: the message names no field: {error!r}"


def assert_safe(scenario, t: float, command, diagnostics) -> None:
    limits = scenario.robot
    assert isinstance(command, np.ndarray) and command.shape == (2,), command
    assert np.isfinite(command).all(), command
    assert abs(command[0]) <= limits.v_max + 1e-9 and abs(command[1]) <= limits.omega_max + 1e-9, command
    assert limits.contains(command), command
    assert diagnostics.mode in MODES, diagnostics.mode
    assert math.isclose(diagnostics.time, t, abs_tol=1e-9), (diagnostics.time, t)
    if diagnostics.mode in ("mpc", "qp"):  # a proposal is sent only when it passed the check (its tolerance)
        assert diagnostics.dcbf_margin >= -DCBF_TOLERANCE, diagnostics


def run(scenario, steps: list) -> None:
    """Hand ``steps`` [(pose, make(t) the sensor input, where its refusal comes from)] to a fresh Navigator."""
    navigator, taken = Navigator(scenario), 0
    key = "scan" if scenario.perception == "lidar" else "obstacles"
    for pose, make, where in steps:
        t = taken * DT
        try:
            given_input = make(t)
        except BaseException as error:  # noqa: BLE001 - a refusal at the door, or a bug
            assert_refused_naming(error, where)
            event(f"refused at the door: {str(error).split(' ')[0]}")
            continue
        try:
            command, diagnostics = navigator.step(t, pose, **{key: given_input})
        except BaseException as error:  # noqa: BLE001
            assert_refused_naming(error, "step")
            event(f"refused by the step: {' '.join(str(error).split(' ')[:2])}")
            continue
        assert_safe(scenario, t, command, diagnostics)
        event(f"step taken: {diagnostics.mode}")
        taken += 1


def checked(scenario, steps: list) -> None:
    """``run``, with anything but a failed assertion (SystemExit from a solver, an OverflowError, ...) a failure
    that shows its repr."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            run(scenario, steps)
        except (AssertionError, KeyboardInterrupt):
            raise
        except BaseException as error:  # noqa: BLE001
            pytest.fail(f"Navigator.step raised {error!r}")


@st.composite
def runs(draw, sensor, first: int = 0):
    """1 to 3 (pose, sensor input fields) draws, the k-th one's stamps drawn around (first + k) dt (its time if
    every step before it was taken)."""
    return [(draw(poses()), draw(sensor((first + k) * DT))) for k in range(draw(st.integers(1, 3)))]


@settings(max_examples=220, **SETTINGS)
@given(drawn=runs(scans))
def test_any_scan_is_refused_naming_its_field_or_gives_a_safe_command(drawn):
    checked(SCENARIOS["lidar"], [(pose, lambda t, f=fields: build_scan(f), "scan") for pose, fields in drawn])


@settings(max_examples=200, **SETTINGS)
@given(drawn=runs(obstacle_lists))
def test_any_obstacle_list_is_refused_naming_its_field_or_gives_a_safe_command(drawn):
    checked(
        SCENARIOS["oracle"], [(pose, lambda t, f=fields: build_obstacles(f), "obstacles") for pose, fields in drawn]
    )


@settings(max_examples=80, **SETTINGS)
@given(drawn=runs(obstacle_lists))
def test_any_obstacle_list_to_the_cbf_qp_baseline_is_refused_naming_its_field_or_gives_a_safe_command(drawn):
    checked(
        SCENARIOS["oracle cbf_qp"],
        [(pose, lambda t, f=fields: build_obstacles(f), "obstacles") for pose, fields in drawn],
    )


SEEN = Obstacle(p_WO=[1.5, 1.5], radius=0.15, v_WO=[0.0, 0.0])


@settings(max_examples=60, **SETTINGS)
@given(perception=st.sampled_from(["lidar", "oracle"]), drawn=st.lists(poses(), min_size=1, max_size=4))
def test_any_pose_is_refused_naming_it_or_gives_a_safe_command(perception, drawn):
    """Poses alone (finite or not, of any length), with a sensor input that is always good: NO_SCAN, or the true
    obstacle seen at t."""
    if perception == "lidar":
        steps = [(pose, lambda t: NO_SCAN, "scan") for pose in drawn]
    else:
        steps = [(pose, lambda t: ObstacleList(t, (SEEN,)), "obstacles") for pose in drawn]
    checked(SCENARIOS[perception], steps)


def _sweeps_of_a_room() -> list[LaserScan]:
    """Six real sweeps of paper-static-walled, 0.2 s apart, from its start: the estimator confirms its obstacle."""
    from drake_mpccbf.perception.lidar import simulate_scan
    from drake_mpccbf.perception.raycast import wall_segments
    from drake_mpccbf.truth import true_obstacles

    room = load_scenario("paper-static-walled")
    walls, pose = wall_segments(room.all_walls()), room.start.as_array()
    return [
        simulate_scan(pose, true_obstacles(room.obstacles, 2 * k * DT), walls, config=room.lidar, stamp=2 * k * DT)
        for k in range(6)
    ]


ROOM, ROOM_SWEEPS = load_scenario("paper-static-walled"), _sweeps_of_a_room()


@settings(max_examples=60, **SETTINGS)
@given(drawn=runs(scans, first=12))
def test_any_scan_after_a_confirmed_track_is_refused_naming_its_field_or_gives_a_safe_command(drawn):
    """As above, on a navigator that has tracked a room for 1.1 s first: the drawn scans meet confirmed tracks,
    the health check's walls and the track bearings (where a one-beam scan once ended the step)."""
    start = ROOM.start.as_array()
    warm = [(start, lambda t, k=k: ROOM_SWEEPS[k // 2] if k % 2 == 0 else NO_SCAN, "scan") for k in range(12)]
    checked(ROOM, warm + [(pose, lambda t, f=fields: build_scan(f), "scan") for pose, fields in drawn])
