"""Validating a scenario: ``validate_scenario`` refuses a ``Scenario`` that cannot be run, naming the key.

It checks the fields' types and numbers (finite, 64-bit) over the whole tree, then has each section check its
own values (each config dataclass's ``check``, beside its fields: ranges, sizes that fit in memory, the names a
key takes), and then the rules that tie sections together, which live here: the plant's times on its 10 ms tick
with the controller's period and the LiDAR's, the start and goal against the workspace and the obstacles, the
estimates' age against the LiDAR, and a LiDAR that confirms every obstacle before its keep-out is reached (with
``DETECTION_CONFIDENCE`` under beam dropout) and is no noisier than the estimator and the health check expect.
"""

import dataclasses as dc
import functools
import math
import numbers
import typing

import numpy as np

from drake_mpccbf.config.robots import check_robot_matches
from drake_mpccbf.config.schema import (
    PERCEPTION_MODES,
    Scenario,
    check_types,
    shown,
)
from drake_mpccbf.errors import ScenarioError, require
from drake_mpccbf.robot.clock import PLANT_TICK_S, whole_ticks

# Floats that may be +inf; every other float must be finite.
_INFINITY_ALLOWED = {"lidar.fail_after_s": "or .inf (never)", "robot.wheel_speed_max": "or .inf (no wheel limit)"}
_INT64 = 2**63


def _check_numbers(node: typing.Any, path: str = "") -> None:
    """Raise ScenarioError naming the first field of the dataclass tree ``node`` holding a NaN, an infinity
    (only the keys of ``_INFINITY_ALLOWED`` may be +inf) or an integer beyond 64 bits.

    A list of numbers (``obstacles.0.position``, ``walls.0.points``) is named by its field key; a list of
    dataclasses (``obstacles``) by each entry's index.
    """
    for field in dc.fields(node):
        key = f"{path}{field.name}"
        value = getattr(node, field.name)
        if dc.is_dataclass(value):
            _check_numbers(value, f"{key}.")
        elif isinstance(value, list) and value and all(dc.is_dataclass(item) for item in value):
            for index, item in enumerate(value):
                _check_numbers(item, f"{key}.{index}.")
        elif (problem := _number_problem(value, key in _INFINITY_ALLOWED)) is not None:
            suffix = f" {_INFINITY_ALLOWED[key]}" if key in _INFINITY_ALLOWED and problem == "must be finite" else ""
            raise ScenarioError(f"'{key}' {problem}{suffix}, got {shown(value)}")


def _number_problem(value: typing.Any, infinity_allowed: bool) -> str | None:
    """What is wrong with the numbers in ``value`` (a number or a nested list of them), or None."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return next((p for item in value if (p := _number_problem(item, False)) is not None), None)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    if isinstance(value, numbers.Integral):
        return None if -_INT64 <= int(value) < _INT64 else "must be a 64-bit integer"
    if math.isfinite(value) or (infinity_allowed and value == math.inf):
        return None
    return "must be finite"


def _check_lidar_detection(s: Scenario) -> None:
    """Reject a LiDAR that may confirm some obstacle only inside its keep-out circle (plus one step's travel).

    At least ``beams`` = lidar.beams (less lidar.beam_count_spread when the count varies) hit the turn,
    ``spacing`` = 2 pi / beams apart; an obstacle of radius r at centre distance d gets at least
    n(d) = floor(2 asin(r / d) / spacing) of them while its surface is within lidar.range_max. A scan detects it
    when estimator.min_points of those return, each lost with lidar.dropout_probability p (independently): with
    chance P(Binomial(n(d), 1 - p) >= min_points). Scans come every lidar.period, the gap closing by
    (v_max + |velocity|) lidar.period between two, from the farthest distance d_det at which n(d) >= min_points.
    A track is confirmed at estimator.confirm_hits detections and a tentative one dies at its second scan in a row
    without one (``_confirmation_probability``). A confirmation counts if it comes while the gap, one more scan's
    closing later, still leaves the keep-out radius r + safety_margin plus the stopping distance v_max dt. The
    chance of that must be at least ``DETECTION_CONFIDENCE``. With p = 0 this is the deterministic rule:
    confirmed at d_det - (v_max + |velocity|) confirm_hits period. Range noise is bounded by ``_check_lidar_noise``.
    """
    if s.perception != "lidar":
        return
    li, e, c, v_max = s.lidar, s.estimator, s.controller, s.robot.v_max
    beams = li.beams - (li.beam_count_spread if li.vary_beam_count else 0)
    spacing = 2.0 * math.pi / beams
    half_angle = e.min_points * math.pi / beams  # half the angle min_points beams span
    confirm_s = e.confirm_hits * li.period
    stopping = v_max * c.dt
    fewest = "lidar.beams - lidar.beam_count_spread" if li.vary_beam_count else "lidar.beams"
    sources = (
        f"from {fewest} = {beams} beams, lidar.range_max, estimator.min_points, "
        "estimator.confirm_hits x lidar.period, robot.v_max, controller.safety_margin, controller.dt"
    )
    returns = 1.0 - li.dropout_probability
    for i, o in enumerate(s.obstacles):
        r, speed = o.radius, math.hypot(*o.velocity)
        if half_angle >= math.pi / 2:
            raise ScenarioError(
                f"'lidar.beams' is too few for obstacles.{i}: no distance puts estimator.min_points "
                f"({e.min_points}) of {beams} beams on it, it is never detected ({sources}, obstacles.{i})"
            )
        by_beams, by_range = r / math.sin(half_angle), li.range_max + r
        detected = min(by_beams, by_range)
        closing = (v_max + speed) * li.period
        keep_out = r + c.safety_margin
        confirmed = detected - (v_max + speed) * confirm_s
        if not confirmed >= keep_out + stopping:
            key, what = ("lidar.range_max", "too short") if by_range < by_beams else ("lidar.beams", "too few")
            raise ScenarioError(
                f"'{key}' is {what} for obstacles.{i}: it is first confirmed at {confirmed:.2f} m "
                f"(detected at {detected:.2f} m, less ({v_max:.2f} + {speed:.2f} m/s) x {confirm_s:.2f} s "
                f"confirmation), inside its keep-out {keep_out:.2f} m + stopping {stopping:.3f} m "
                f"({sources}, obstacles.{i})"
            )
        if returns == 1.0 or li.fault_injection:
            continue
        chances: list[float] = []
        gap = detected
        while gap - closing >= keep_out + stopping - 1e-12 and len(chances) < _MOST_SCANS:
            n = min(beams, math.floor(2.0 * math.asin(min(r / gap, 1.0)) / spacing + 1e-9))
            chances.append(_detection_chance(n, e.min_points, returns) if gap - r <= li.range_max else 0.0)
            gap -= closing
        probability = _confirmation_probability(chances, e.confirm_hits)
        if probability < DETECTION_CONFIDENCE:
            raise ScenarioError(
                f"'lidar.dropout_probability' ({li.dropout_probability}) is too high for obstacles.{i}: it is "
                f"confirmed before its keep-out {keep_out:.2f} m + stopping {stopping:.3f} m with probability "
                f"{probability:.4f} < {DETECTION_CONFIDENCE} ({len(chances)} scans from {detected:.2f} m, each "
                f"detecting it when estimator.min_points ({e.min_points}) of its beams return; {sources}, "
                f"obstacles.{i}; lidar.fault_injection: true simulates such a sensor on purpose)"
            )


DETECTION_CONFIDENCE = 0.999  # the chance, per obstacle, that the LiDAR confirms it before its keep-out is reached
_FIT_NOISE_ROOM = 1.5  # a circle fit's RMS is about the range noise: max_fit_rms must leave 50 % of room
_WALL_NOISE_ROOM = 1.5  # the measured wall noise scatters about noise_std: max_range_noise must leave 50 % of room


def _check_lidar_noise(s: Scenario) -> None:
    """Refuse a simulated LiDAR noisier than the estimator and the health check are set for.

    The estimator takes ``estimator.measurement_std`` as the floor on a detection's centre std: a noisier
    sensor would make a confident wrong track. A circle fit worse than ``estimator.max_fit_rms`` is dropped: a
    noise near it loses detections. The health check calls a room's scan unhealthy when its wall noise exceeds
    ``sensor_health.max_range_noise``: a sensor that noisy would leave the robot blind for ever.
    """
    if s.perception != "lidar" or s.lidar.fault_injection:
        return
    noise, e, h = s.lidar.noise_std, s.estimator, s.sensor_health
    require(
        noise <= e.measurement_std,
        "lidar.noise_std",
        f"must be <= estimator.measurement_std ({e.measurement_std} m), the noise the estimator's tracks assume; "
        f"got {noise} (raise estimator.measurement_std with it; lidar.fault_injection: true simulates such a sensor "
        "on purpose)",
    )
    require(
        _FIT_NOISE_ROOM * noise <= e.max_fit_rms,
        "lidar.noise_std",
        f"must be <= estimator.max_fit_rms / {_FIT_NOISE_ROOM:g} ({e.max_fit_rms / _FIT_NOISE_ROOM:.4g} m), or "
        f"circle fits of obstacles are dropped as bad; got {noise}",
    )
    require(
        not s.all_walls() or _WALL_NOISE_ROOM * noise <= h.max_range_noise,
        "lidar.noise_std",
        f"must be <= sensor_health.max_range_noise / {_WALL_NOISE_ROOM:g} "
        f"({h.max_range_noise / _WALL_NOISE_ROOM:.4g} m) in a room, or its scans read as unhealthy and the robot "
        f"never moves; got {noise}",
    )


def _confirmation_probability(detections: list[float], confirm_hits: int) -> float:
    """The chance that a track is confirmed within the scans whose detection chances are ``detections``.

    A track starts at a detection, is confirmed at ``confirm_hits`` detections, and dies (a tentative track, as
    perception/tracker.py) at its second scan in a row without one; with no track, a scan without a detection
    only waits. A Markov chain over (hits, misses in a row).
    """
    alive = {(0, 0): 1.0}  # (hits, misses in a row) -> probability
    confirmed = 0.0
    for q in detections:
        step: dict[tuple[int, int], float] = {}
        for (hits, misses), p in alive.items():
            seen = (hits + 1, 0)
            if seen[0] >= confirm_hits:
                confirmed += p * q
            else:
                step[seen] = step.get(seen, 0.0) + p * q
            unseen = (0, 0) if hits == 0 or misses + 1 >= 2 else (hits, misses + 1)
            step[unseen] = step.get(unseen, 0.0) + p * (1.0 - q)
        alive = step
    return confirmed


_MOST_SCANS = 2000  # scans judged per approach: fewer only lowers the chance (so the check stays conservative)


@functools.cache
def _detection_chance(n: int, k: int, p: float) -> float:
    """P(Binomial(n, p) >= k): a scan with n beams on the obstacle, each returning with chance p, detects it."""
    return sum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k, n + 1)) if n >= k else 0.0


def validate_scenario(scenario: Scenario) -> None:
    """Check the values of a scenario; raise ScenarioError naming the key.

    Each section checks its own fields (its ``check``, beside them in the schema); the rules here tie sections
    together: the plant's tick with the controller's period and the LiDAR's, the start and goal with the
    workspace and the obstacles, the estimates' age with the LiDAR, the controller's model of the robot with the
    plant, and a LiDAR that detects every obstacle in time.
    """
    s = scenario
    if not isinstance(s, Scenario):
        raise ScenarioError(f"a Scenario is needed (load_scenario(name) makes one), got {shown(s)}")
    check_types(s, Scenario, "")
    _check_numbers(s)  # first: a NaN or an infinity is named where it is, not by a check that trips over it
    s.robot.check("robot")
    c = s.controller
    c.check("controller")
    s.plant.check("plant")
    require(
        s.plant.model == "ideal" or (whole_ticks(c.dt) or 0) >= 1,
        "controller.dt",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick, got {c.dt}",
    )
    require(
        s.plant.scan_timing(s.lidar.period) == (0.0, 0.0) or (whole_ticks(s.lidar.period) or 0) >= 1,
        "lidar.period",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick (its LiDAR sweeps in ticks), "
        f"got {s.lidar.period}",
    )
    s.planner.check("planner")
    w = s.workspace
    w.check("workspace")
    for i, o in enumerate(s.obstacles):
        o.check(f"obstacles.{i}")
    for key, pose in (("start", s.start), ("goal", s.goal)):
        require(
            w.x_min <= pose.x <= w.x_max and w.y_min <= pose.y <= w.y_max,
            key,
            f"({pose.x}, {pose.y}) lies outside the workspace",
        )
    for i, o in enumerate(s.obstacles):
        keep_out = o.radius + c.safety_margin
        start_gap = math.dist((s.start.x, s.start.y), o.position)
        require(
            start_gap > keep_out,
            "start",
            f"lies inside the keep-out circle of obstacles.{i} "
            f"(distance {start_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
        )
        if not any(o.velocity):
            goal_gap = math.dist((s.goal.x, s.goal.y), o.position)
            require(
                goal_gap > keep_out,
                "goal",
                f"lies inside the keep-out circle of static obstacles.{i} "
                f"(distance {goal_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
            )
    require(
        s.perception in PERCEPTION_MODES,
        "perception",
        f"must be one of {', '.join(PERCEPTION_MODES)}, got '{s.perception}'",
    )
    s.lidar.check("lidar")
    s.estimator.check("estimator")
    for i, wall in enumerate(s.walls):
        wall.check(f"walls.{i}")
    require(s.goal_tolerance > 0, "goal_tolerance", f"must be > 0, got {s.goal_tolerance}")
    h = s.sensor_health
    h.check("sensor_health")
    if s.perception == "lidar":
        # A scan waits up to one period (a turning one's estimate is held at its last beam, which arrives
        # plant.scan_latency_s later), and its estimate reaches the controller a dt later.
        latency = s.plant.scan_timing(s.lidar.period)[1]
        oldest = s.lidar.period + latency + c.dt
        require(
            h.max_age_s > oldest + 1e-9,
            "sensor_health.max_age_s",
            f"must exceed lidar.period + controller.dt{' + plant.scan_latency_s' if latency else ''} ({oldest:g} s), "
            f"the age of every estimate at its oldest, or a working LiDAR leaves the robot blind; got {h.max_age_s}",
        )
    require(s.time_limit_s > 0, "time_limit_s", f"must be > 0, got {s.time_limit_s}")
    check_robot_matches(s)
    _check_lidar_noise(s)
    _check_lidar_detection(s)
