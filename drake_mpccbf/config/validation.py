"""Validating a scenario: ``validate_scenario`` refuses a ``Scenario`` that cannot be run, naming the key.

It checks the fields' types and numbers (finite, 64-bit), each value's range, the plant's times on its 10 ms
tick, sizes that fit in memory, and a LiDAR that confirms every obstacle before its keep-out is reached (with
``DETECTION_CONFIDENCE`` under beam dropout) and is no noisier than the estimator and the health check expect.
"""

import dataclasses as dc
import functools
import math
import numbers
import typing

import numpy as np

from drake_mpccbf.config.schema import (
    BARRIERS,
    CONTROLLER_KINDS,
    PERCEPTION_MODES,
    QP_SOLVERS,
    SUPPORTED_SOLVERS,
    LidarConfig,
    Scenario,
    check_types,
    shown,
)
from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.robot.clock import PLANT_TICK_S, PLANT_TIME_BOUNDS_S, whole_ticks
from drake_mpccbf.robot.plant_config import (
    LIDAR_DRIVERS,
    ODOMETRY_HEADINGS,
    OVER_LIMIT_RULES,
    PLANT_MODELS,
    WHEEL_SLIP_MAX,
    PlantConfig,
)


def _require(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"'{key}' {message}")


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
    _require(
        noise <= e.measurement_std,
        "lidar.noise_std",
        f"must be <= estimator.measurement_std ({e.measurement_std} m), the noise the estimator's tracks assume; "
        f"got {noise} (raise estimator.measurement_std with it; lidar.fault_injection: true simulates such a sensor "
        "on purpose)",
    )
    _require(
        _FIT_NOISE_ROOM * noise <= e.max_fit_rms,
        "lidar.noise_std",
        f"must be <= estimator.max_fit_rms / {_FIT_NOISE_ROOM:g} ({e.max_fit_rms / _FIT_NOISE_ROOM:.4g} m), or "
        f"circle fits of obstacles are dropped as bad; got {noise}",
    )
    _require(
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


def _check_plant(plant: PlantConfig, dt: float, lidar: LidarConfig) -> None:
    _require(
        plant.model in PLANT_MODELS, "plant.model", f"must be one of {', '.join(PLANT_MODELS)}, got '{plant.model}'"
    )
    _require(
        plant.model == "ideal" or (whole_ticks(dt) or 0) >= 1,
        "controller.dt",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick, got {dt}",
    )
    _require(
        plant.command_latency_s > PLANT_TIME_BOUNDS_S["command_latency_s"]  # refused below, with its bound
        or (plant.command_latency_s >= 0 and whole_ticks(plant.command_latency_s) is not None),
        "plant.command_latency_s",
        f"must be >= 0 and a multiple of the plant's {PLANT_TICK_S} s tick, got {plant.command_latency_s}",
    )
    for key, longest in PLANT_TIME_BOUNDS_S.items():
        value = getattr(plant, key)
        _require(
            0 <= value <= longest,
            f"plant.{key}",
            f"must be in [0, {longest}] s (a TurtleBot3's is tens of milliseconds; beyond this it is not a robot "
            f"that can be driven at 10 Hz), got {value}",
        )
    _require(
        plant.lidar_driver in LIDAR_DRIVERS,
        "plant.lidar_driver",
        f"must be one of {', '.join(LIDAR_DRIVERS)}, got '{plant.lidar_driver}'",
    )
    _require(
        plant.lidar_driver == "ros" or plant.model == "turtlebot3",
        "plant.lidar_driver",
        f"'{plant.lidar_driver}' is modelled by the turtlebot3 plant only: the ideal robot's scan is one instant, "
        "listed as ROS lists it (set plant.model: turtlebot3)",
    )
    _require(
        plant.scan_driver() != "ld08" or 0 <= plant.lidar_stamp_delay_s <= plant.scan_latency_s,
        "plant.lidar_stamp_delay_s",
        f"must be in [0, plant.scan_latency_s ({plant.scan_latency_s} s)]: the driver stamps a scan before it is "
        f"received; got {plant.lidar_stamp_delay_s}",
    )
    _require(
        plant.scan_timing(lidar.period) == (0.0, 0.0) or (whole_ticks(lidar.period) or 0) >= 1,
        "lidar.period",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick (its LiDAR sweeps in ticks), "
        f"got {lidar.period}",
    )
    _require(
        plant.over_limit in OVER_LIMIT_RULES,
        "plant.over_limit",
        f"must be one of {', '.join(OVER_LIMIT_RULES)}, got '{plant.over_limit}'",
    )
    _require(plant.velocity_limit > 0, "plant.velocity_limit", f"must be > 0, got {plant.velocity_limit}")
    _require(
        len(plant.wheel_slip) == 2 and all(abs(s) < WHEEL_SLIP_MAX for s in plant.wheel_slip),
        "plant.wheel_slip",
        f"must be [left, right], each in (-{WHEEL_SLIP_MAX}, {WHEEL_SLIP_MAX}), got {plant.wheel_slip}",
    )
    _require(
        plant.odometry_heading in ODOMETRY_HEADINGS,
        "plant.odometry_heading",
        f"must be one of {', '.join(ODOMETRY_HEADINGS)}, got '{plant.odometry_heading}'",
    )
    _require(
        plant.gyro_bias_rad_s == 0.0 or plant.odometry_heading == "imu",
        "plant.gyro_bias_rad_s",
        "does nothing with plant.odometry_heading: wheels (the heading does not come from the gyro); set it to 0",
    )
    _require(
        plant.model == "turtlebot3" or (not any(plant.wheel_slip) and plant.gyro_bias_rad_s == 0.0),
        "plant.wheel_slip" if any(plant.wheel_slip) else "plant.gyro_bias_rad_s",
        "is modelled by the turtlebot3 plant only: the ideal robot's odometry is its pose (set plant.model: "
        "turtlebot3)",
    )


# Sizes beyond these build arrays no machine holds (a horizon of 1600 already takes 1.7 GB and 9 s).
SIZE_BOUNDS = {"controller.horizon": 200, "controller.max_obstacles": 100, "lidar.beams": 100_000}


def validate_scenario(scenario: Scenario) -> None:
    """Check the values of a scenario; raise ScenarioError naming the key."""
    s = scenario
    if not isinstance(s, Scenario):
        raise ScenarioError(f"a Scenario is needed (load_scenario(name) makes one), got {shown(s)}")
    check_types(s, Scenario, "")
    _check_numbers(s)  # first: a NaN or an infinity is named where it is, not by a check that trips over it
    _require(s.robot.v_max > 0, "robot.v_max", f"must be > 0, got {s.robot.v_max}")
    _require(s.robot.omega_max > 0, "robot.omega_max", f"must be > 0, got {s.robot.omega_max}")
    _require(
        s.robot.wheel_speed_max > 0, "robot.wheel_speed_max", f"must be > 0 (.inf: none), got {s.robot.wheel_speed_max}"
    )
    _require(s.robot.wheel_separation > 0, "robot.wheel_separation", f"must be > 0, got {s.robot.wheel_separation}")
    c = s.controller
    _require(c.dt > 0, "controller.dt", f"must be > 0, got {c.dt}")
    _check_plant(s.plant, c.dt, s.lidar)
    for key, largest in SIZE_BOUNDS.items():
        section, name = key.split(".")
        value = getattr(getattr(s, section), name)
        _require(value <= largest, key, f"must be <= {largest} (the arrays it sizes would not fit), got {value}")
    _require(c.horizon >= 1, "controller.horizon", f"(N) must be >= 1, got {c.horizon}")
    _require(0 < c.gamma <= 1, "controller.gamma", f"must be in (0, 1], got {c.gamma}")
    _require(c.safety_margin >= 0, "controller.safety_margin", f"must be >= 0, got {c.safety_margin}")
    _require(c.max_obstacles >= 1, "controller.max_obstacles", f"must be >= 1, got {c.max_obstacles}")
    _require(c.max_solve_time_s > 0, "controller.max_solve_time_s", f"must be > 0, got {c.max_solve_time_s}")
    _require(
        c.solver in SUPPORTED_SOLVERS,
        "controller.solver",
        f"must be one of {', '.join(SUPPORTED_SOLVERS)}, got '{c.solver}'",
    )
    _require(c.sqp.iterations >= 1, "controller.sqp.iterations", f"must be >= 1, got {c.sqp.iterations}")
    _require(
        c.sqp.cold_iterations >= c.sqp.iterations,
        "controller.sqp.cold_iterations",
        f"must be >= controller.sqp.iterations ({c.sqp.iterations}), got {c.sqp.cold_iterations}",
    )
    _require(c.sqp.tolerance > 0, "controller.sqp.tolerance", f"must be > 0, got {c.sqp.tolerance}")
    _require(c.sqp.hessian_floor > 0, "controller.sqp.hessian_floor", f"must be > 0, got {c.sqp.hessian_floor}")
    _require(
        c.sqp.qp_solver in QP_SOLVERS,
        "controller.sqp.qp_solver",
        f"must be one of {', '.join(QP_SOLVERS)}, got '{c.sqp.qp_solver}'",
    )
    _require(
        c.kind in CONTROLLER_KINDS, "controller.kind", f"must be one of {', '.join(CONTROLLER_KINDS)}, got '{c.kind}'"
    )
    _require(c.barrier in BARRIERS, "controller.barrier", f"must be one of {', '.join(BARRIERS)}, got '{c.barrier}'")
    r = c.response
    _require(
        0 <= r.latency_s <= c.dt,
        "controller.response.latency_s",
        f"must be in [0, controller.dt ({c.dt} s)]: one command in flight; got {r.latency_s}",
    )
    _require(r.lag_s >= 0, "controller.response.lag_s", f"must be >= 0, got {r.lag_s}")
    _require(c.cbf_qp.lookahead >= 0, "controller.cbf_qp.lookahead", f"must be >= 0, got {c.cbf_qp.lookahead}")
    _require(
        len(c.cbf_qp.weights) == 2 and min(c.cbf_qp.weights) > 0,
        "controller.cbf_qp.weights",
        f"must be 2 entries > 0, got {c.cbf_qp.weights}",
    )
    for key, weights, size in (
        ("controller.state_weights", c.state_weights, 3),
        ("controller.input_weights", c.input_weights, 2),
        ("controller.terminal_weights", c.terminal_weights, 3),
    ):
        _require(len(weights) == size, key, f"must have {size} entries, got {len(weights)}")
        _require(all(w >= 0 for w in weights), key, f"entries must be >= 0, got {weights}")
    _require(min(c.input_weights) > 0, "controller.input_weights", "entries must be > 0 (R positive definite)")
    for key in ("k_rho", "k_alpha", "k_beta", "guard_distance"):
        gain = getattr(s.planner, key)
        _require(gain > 0, f"planner.{key}", f"must be > 0, got {gain}")
    _require(s.planner.guard_margin >= 0, "planner.guard_margin", f"must be >= 0, got {s.planner.guard_margin}")
    for key in ("guard_growth_s", "meeting_lead_max_s"):
        value = getattr(s.planner, key)
        _require(value >= 0, f"planner.{key}", f"must be >= 0, got {value}")
    w = s.workspace
    _require(w.x_min < w.x_max, "workspace.x_max", f"must be > workspace.x_min ({w.x_min}), got {w.x_max}")
    _require(w.y_min < w.y_max, "workspace.y_max", f"must be > workspace.y_min ({w.y_min}), got {w.y_max}")
    for i, o in enumerate(s.obstacles):
        _require(len(o.position) == 2, f"obstacles.{i}.position", f"must be [x, y], got {o.position}")
        _require(len(o.velocity) == 2, f"obstacles.{i}.velocity", f"must be [vx, vy], got {o.velocity}")
        _require(o.radius > 0, f"obstacles.{i}.radius", f"must be > 0, got {o.radius}")
    for key, pose in (("start", s.start), ("goal", s.goal)):
        _require(
            w.x_min <= pose.x <= w.x_max and w.y_min <= pose.y <= w.y_max,
            key,
            f"({pose.x}, {pose.y}) lies outside the workspace",
        )
    for i, o in enumerate(s.obstacles):
        keep_out = o.radius + c.safety_margin
        start_gap = math.dist((s.start.x, s.start.y), o.position)
        _require(
            start_gap > keep_out,
            "start",
            f"lies inside the keep-out circle of obstacles.{i} "
            f"(distance {start_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
        )
        if not any(o.velocity):
            goal_gap = math.dist((s.goal.x, s.goal.y), o.position)
            _require(
                goal_gap > keep_out,
                "goal",
                f"lies inside the keep-out circle of static obstacles.{i} "
                f"(distance {goal_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
            )
    _require(
        s.perception in PERCEPTION_MODES,
        "perception",
        f"must be one of {', '.join(PERCEPTION_MODES)}, got '{s.perception}'",
    )
    _require(c.uncertainty_sigmas >= 0, "controller.uncertainty_sigmas", f"must be >= 0, got {c.uncertainty_sigmas}")
    li = s.lidar
    _require(li.beams >= 8, "lidar.beams", f"must be >= 8, got {li.beams}")
    _require(li.range_min >= 0, "lidar.range_min", f"must be >= 0, got {li.range_min}")
    _require(li.range_min < li.range_max, "lidar.range_max", f"must be > lidar.range_min >= 0, got {li.range_max}")
    _require(li.period > 0, "lidar.period", f"must be > 0, got {li.period}")
    _require(li.noise_std >= 0, "lidar.noise_std", f"must be >= 0, got {li.noise_std}")
    _require(0 <= li.beam_count_spread < li.beams, "lidar.beam_count_spread", "must be in [0, lidar.beams)")
    _require(0 <= li.dropout_probability < 1, "lidar.dropout_probability", "must be in [0, 1)")
    _require(li.fail_after_s >= 0, "lidar.fail_after_s", f"must be >= 0 (.inf: never), got {li.fail_after_s}")
    _require(li.seed >= 0, "lidar.seed", f"must be >= 0 (a numpy seed), got {li.seed}")
    e = s.estimator
    for key in ("cluster_gap", "max_radius", "max_fit_rms", "gate", "acceleration_std", "measurement_std"):
        _require(getattr(e, key) > 0, f"estimator.{key}", f"must be > 0, got {getattr(e, key)}")
    for key in ("min_points", "confirm_hits", "max_misses"):
        _require(getattr(e, key) >= 1, f"estimator.{key}", f"must be >= 1, got {getattr(e, key)}")
    _require(e.min_points >= 3, "estimator.min_points", f"must be >= 3 to fit a circle, got {e.min_points}")
    for i, wall in enumerate(s.walls):
        _require(len(wall.points) >= 2, f"walls.{i}.points", "needs at least 2 points")
        _require(all(len(p) == 2 for p in wall.points), f"walls.{i}.points", "entries must be [x, y]")
    _require(s.goal_tolerance > 0, "goal_tolerance", f"must be > 0, got {s.goal_tolerance}")
    h = s.sensor_health
    _require(
        0 <= h.min_return_fraction <= 1,
        "sensor_health.min_return_fraction",
        f"must be in [0, 1], got {h.min_return_fraction}",
    )
    _require(h.min_expected_beams >= 1, "sensor_health.min_expected_beams", f"must be >= 1, got {h.min_expected_beams}")
    for key in ("range_tolerance", "max_range_noise", "max_age_s"):
        _require(getattr(h, key) > 0, f"sensor_health.{key}", f"must be > 0, got {getattr(h, key)}")
    if s.perception == "lidar":
        # A scan waits up to one period (a turning one's estimate is held at its last beam, which arrives
        # plant.scan_latency_s later), and its estimate reaches the controller a dt later.
        latency = s.plant.scan_timing(s.lidar.period)[1]
        oldest = s.lidar.period + latency + c.dt
        _require(
            h.max_age_s > oldest + 1e-9,
            "sensor_health.max_age_s",
            f"must exceed lidar.period + controller.dt{' + plant.scan_latency_s' if latency else ''} ({oldest:g} s), "
            f"the age of every estimate at its oldest, or a working LiDAR leaves the robot blind; got {h.max_age_s}",
        )
    _require(
        h.max_pose_extrapolation_s >= 0,
        "sensor_health.max_pose_extrapolation_s",
        f"must be >= 0, got {h.max_pose_extrapolation_s}",
    )
    _require(h.blind_escape_s >= 0, "sensor_health.blind_escape_s", f"must be >= 0, got {h.blind_escape_s}")
    _require(s.workspace.wall_offset > 0, "workspace.wall_offset", f"must be > 0, got {s.workspace.wall_offset}")
    _require(s.time_limit_s > 0, "time_limit_s", f"must be > 0, got {s.time_limit_s}")
    _check_lidar_noise(s)
    _check_lidar_detection(s)
