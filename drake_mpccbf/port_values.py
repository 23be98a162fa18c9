"""The values that flow on the systems' abstract ports, the immutability they share, and their labels.

Every value here is a frozen dataclass built on ``SharedValue``:

- ``ObstacleList`` (of ``Obstacle``): the ``obstacles_W`` ports, from ground truth or the estimator;
- ``LaserScan``: the ``scan`` ports, shaped like sensor_msgs/LaserScan;
- ``ReferenceTrajectory``: the planner's ``reference`` port;
- ``EstimatorDiagnostics`` (with its ``ScanHealth``): the estimator's ``diagnostics`` port.

The controller's own values (its ``diagnostics`` port) are in ``controller_values``, built on the same
``SharedValue``.

pydrake clones a Python object held in a ``Value`` with ``copy.deepcopy``,
and Drake clones state often: every discrete or unrestricted update copies
the state it writes. For these values that deep copy is pure overhead, a
third of a closed-loop step's Python time. ``SharedValue`` makes copies
share the object instead, and makes its array fields read-only (copying any
that someone else could still write), so that sharing is safe: writing into
one raises at once.

Labels among the fields (a scan's ``Verdict``; the controller's ``Mode`` and ``FallbackSource``) are
``Label`` enums: each member is its text, so comparisons, f-strings, JSON and numpy arrays see the same
string as ``.value``.

Over 500 lines: each value's checks at the door (what a field accepts, and the error naming it) sit beside the
field, so that one module holds what may cross a port.
"""

from __future__ import annotations

import dataclasses as dc
import enum
import functools
import math
import numbers
import typing

import numpy as np


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(field.name for field in dc.fields(cls))


class Label(str, enum.Enum):
    """An enum of names: each member is a ``str`` equal to its value, and prints and stores as it."""

    def __str__(self) -> str:
        return self.value


class SharedValue:
    """Mixin for a frozen dataclass whose fields are never changed after construction."""

    def __post_init__(self) -> None:
        for name in _field_names(type(self)):
            value = getattr(self, name)
            # A read-only view of someone's writeable buffer could still change under us: copy it too.
            if isinstance(value, np.ndarray) and (value.flags.writeable or value.base is not None):
                value = value.copy()
                value.flags.writeable = False
                object.__setattr__(self, name, value)

    def __copy__(self) -> SharedValue:
        return self

    def __deepcopy__(self, memo: dict) -> SharedValue:
        return self


@dc.dataclass(frozen=True)
class Obstacle(SharedValue):
    """A circular obstacle in the world frame W, moving at constant velocity, and what is known of it.

    Every field is checked when the value is made (``ValueError`` naming the field): no obstacle with a NaN, an
    infinity, a radius <= 0 or a covariance that is not one exists.

    Attributes:
      p_WO: centre at the list's stamp, shape (2,) [m].
      radius: r_obs > 0, the radius of a circle enclosing the obstacle [m].
      v_WO: velocity, shape (2,) [m/s]; required (zero for a static obstacle): a moving obstacle taken as
        static would be avoided where it was, not where it goes.
      position_covariance: covariance of p_WO, shape (2, 2) [m^2]; zero for truth.
      velocity_covariance: covariance of v_WO, shape (2, 2) [m^2/s^2]; zero for truth.
      position_velocity_covariance: E[dp dv^T] of the two errors, shape (2, 2) [m^2/s].
      acceleration_std: white-noise acceleration of the motion model [m/s^2] (0 for truth): with it, the
        covariance of the centre predicted ``age`` seconds on is ``position_covariance_at(age)``.
      track_id: a stable identifier (index in the scenario, or the tracker's id).
      confirmed: False for a track the estimator has not confirmed yet; the
        controller avoids it all the same.
    """

    p_WO: np.ndarray
    radius: float
    v_WO: np.ndarray
    position_covariance: np.ndarray = dc.field(default_factory=lambda: _NO_COVARIANCE)
    velocity_covariance: np.ndarray = dc.field(default_factory=lambda: _NO_COVARIANCE)
    position_velocity_covariance: np.ndarray = dc.field(default_factory=lambda: _NO_COVARIANCE)
    acceleration_std: float = 0.0
    track_id: int = -1
    confirmed: bool = True

    def __post_init__(self) -> None:
        truth = all(getattr(self, name) is _NO_COVARIANCE for name in _COVARIANCES)  # the common case: cheap
        for name, (shape, largest, unit) in _OBSTACLE_ARRAYS.items():
            if truth and name in _COVARIANCES:
                continue
            array = getattr(self, name)
            if not (isinstance(array, np.ndarray) and array.dtype == np.float64 and array.shape == shape):
                array = finite_array(array, shape, f"Obstacle.{name}")
                object.__setattr__(self, name, array)
            if not np.abs(array).max() <= largest:  # false for NaN too
                finite_array(array, shape, f"Obstacle.{name}")  # names a NaN or an infinity
                raise ValueError(f"Obstacle.{name} must be at most {largest:g} {unit} in size, got {array.tolist()}")
        _require_number(
            self.radius,
            "Obstacle.radius",
            f"must be finite, > 0 and <= {_LARGEST_RADIUS_M:g} [m]",
            lambda r: 0 < r <= _LARGEST_RADIUS_M,
        )
        _require_number(
            self.acceleration_std,
            "Obstacle.acceleration_std",
            f"must be finite, >= 0 and <= {_LARGEST_ACCELERATION:g} [m/s^2]",
            lambda a: 0 <= a <= _LARGEST_ACCELERATION,
        )
        if not isinstance(self.track_id, numbers.Integral) or not isinstance(self.confirmed, (bool, np.bool_)):
            raise ValueError(
                f"Obstacle.track_id must be an int and confirmed a bool, got {self.track_id!r}, {self.confirmed!r}"
            )
        if not truth:
            _check_covariance(self.position_covariance, self.velocity_covariance, self.position_velocity_covariance)
        super().__post_init__()

    def position_covariance_at(self, age: float | np.ndarray) -> np.ndarray:
        """The centre's covariance predicted ``age`` seconds past the stamp (earlier: the stamp's), shape (2, 2)
        [m^2], or (..., 2, 2) for ages of any shape.

        The constant-velocity model with white-noise acceleration q = ``acceleration_std``^2, as a Kalman
        prediction: P + age (C + C^T) + age^2 P_v + q age^3 / 3 I.
        """
        ages = np.maximum(np.asarray(age, dtype=float), 0.0)[..., None, None]
        P, C, Pv = self.position_covariance, self.position_velocity_covariance, self.velocity_covariance
        growth = self.acceleration_std**2 * ages**3 / 3.0
        return P + ages * (C + C.T) + ages**2 * Pv + growth * np.eye(2)

    def position_std_at(self, ages: np.ndarray) -> np.ndarray:
        """The largest standard deviation of the centre estimate at each of ``ages`` (any shape) [s] past the
        stamp, vectorised: the same shape [m]."""
        covariance = self.position_covariance_at(ages)
        a, b, c = covariance[..., 0, 0], covariance[..., 0, 1], covariance[..., 1, 1]
        largest_eigenvalue = 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)  # of the symmetric 2 x 2 covariance
        return np.sqrt(np.maximum(largest_eigenvalue, 0.0))

    def position_std(self, *, age: float = 0.0) -> float:
        """The largest standard deviation of the centre estimate, ``age`` seconds past the stamp [m]."""
        return float(self.position_std_at(age))


# Physical bounds far beyond any robot's world, so that no arithmetic on a value that passed overflows (a radius
# of 1e155 m squares to inf inside the solver; a covariance grown over 1e100 s overflows).
_LARGEST_RADIUS_M = 1.0e3
_LARGEST_ACCELERATION = 1.0e3  # [m/s^2]
_LARGEST_STAMP_S = 1.0e10  # about 300 years
_OBSTACLE_ARRAYS = {  # name: (shape, largest |entry|, unit)
    "p_WO": ((2,), 1.0e6, "m"),
    "v_WO": ((2,), 1.0e3, "m/s"),
    "position_covariance": ((2, 2), 1.0e6, "m^2"),
    "velocity_covariance": ((2, 2), 1.0e6, "m^2/s^2"),
    "position_velocity_covariance": ((2, 2), 1.0e6, "m^2/s"),
}


_COVARIANCES = ("position_covariance", "velocity_covariance", "position_velocity_covariance")
_NO_COVARIANCE = np.zeros((2, 2))  # the one default, read-only and tested by identity: truth needs no checks
_NO_COVARIANCE.flags.writeable = False


def _check_covariance(P: np.ndarray, Pv: np.ndarray, C: np.ndarray) -> None:
    """A ValueError unless (P, Pv, C) form a symmetric positive semi-definite covariance of (p_WO, v_WO)."""
    joint = np.empty((4, 4))
    joint[:2, :2], joint[:2, 2:], joint[2:, :2], joint[2:, 2:] = P, C, C.T, Pv
    scale = max(np.abs(joint).max(), 1e-12)
    if (
        (np.diag(joint) < 0).any()
        or np.abs(joint - joint.T).max() > 1e-12 + 1e-9 * scale
        or np.linalg.eigvalsh(joint).min() < -1e-9 * scale  # eigvalsh reads one triangle: symmetric was checked
    ):
        raise ValueError(
            "Obstacle.position_covariance, velocity_covariance and position_velocity_covariance must form a "
            "symmetric positive semi-definite covariance of (p_WO, v_WO)"
        )


def real_numbers(value: object, name: str) -> np.ndarray:
    """``value`` as a float array, or a ValueError naming the field: real numbers only (no text, no None, no
    bool, no complex), in any shape."""
    raw = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    if raw.dtype.kind not in "iuf" and not all(
        isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) for x in raw.reshape(-1)
    ):
        raise ValueError(f"{name} must be real numbers, got {value!r:.80}")
    try:
        return np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be real numbers, got {value!r:.80}") from None


def finite_array(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` and finite, or a ValueError naming the field (``real_numbers``)."""
    array = real_numbers(value, name)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def _require_number(value: object, name: str, rule: str, test: typing.Callable[[float], bool]) -> None:
    """A ValueError naming the field unless ``value`` is a finite real number that passes ``test``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or not test(value):
        raise ValueError(f"{name} {rule}, got {value!r}")


@dc.dataclass(frozen=True)
class ObstacleList(SharedValue):
    """Obstacles observed at time ``stamp`` [s].

    Three different things, never to be confused: ``ObstacleList(t, (...))``, these obstacles were seen at t;
    ``ObstacleList(t)``, the sensor looked at t and saw nothing; ``NOT_OBSERVED`` (a NaN stamp), nothing has
    been observed yet, so the obstacles are unknown and the controller waits. The stamp has no default.

    ``blind_reason`` is non-empty when the sensor cannot vouch that the space it
    did not report is free (an unhealthy scan, see perception/health.py): the
    list is then the last healthy view, and the controller stands still.
    """

    stamp: float
    obstacles: tuple[Obstacle, ...] = ()
    blind_reason: str = ""

    def __post_init__(self) -> None:
        if not _is_nan(self.stamp):
            _require_number(
                self.stamp,
                "ObstacleList.stamp",
                f"must be a finite time within +-{_LARGEST_STAMP_S:g} s (NaN: NOT_OBSERVED)",
                lambda t: abs(t) <= _LARGEST_STAMP_S,
            )
        if not isinstance(self.obstacles, tuple) or not all(isinstance(o, Obstacle) for o in self.obstacles):
            raise ValueError(f"ObstacleList.obstacles must be a tuple of Obstacle, got {self.obstacles!r}")
        if _is_nan(self.stamp) and self.obstacles:
            raise ValueError("ObstacleList.stamp must be finite for a list that holds obstacles (NaN: NOT_OBSERVED)")
        if not isinstance(self.blind_reason, str):
            raise ValueError(f"ObstacleList.blind_reason must be a str, got {self.blind_reason!r}")
        super().__post_init__()

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def observed(self) -> bool:
        """False until a sensor has looked (then the obstacles are unknown, not absent)."""
        return bool(np.isfinite(self.stamp))

    def centres(self) -> np.ndarray:
        """Centres at the stamp, shape (M, 2) [m]."""
        return np.array([o.p_WO for o in self.obstacles], dtype=float).reshape(-1, 2)

    def radii(self) -> np.ndarray:
        """Radii r_obs, shape (M,) [m]."""
        return np.array([o.radius for o in self.obstacles], dtype=float)

    def keep_out_radii(
        self, safety_margin: float, *, uncertainty_sigmas: float = 0.0, at: float | np.ndarray
    ) -> np.ndarray:
        """Keep-out radius r_obs + r_s + k sigma of every obstacle at time(s) ``at`` [s]: shape (M,) for one time,
        (T, M) for times (T,) [m].

        sigma is the largest standard deviation of the centre estimate predicted to ``at`` (the stamp's when
        ``at`` is earlier: an estimate's uncertainty grows with its age, ``Obstacle.position_covariance_at``; zero
        for ground truth), k = ``uncertainty_sigmas``: the robust margin.
        """
        times = np.asarray(at, dtype=float)
        ages = np.maximum(times - self.stamp, 0.0) if np.isfinite(self.stamp) else np.zeros_like(times)
        radii = self.radii() + safety_margin
        if not len(self.obstacles):
            return np.broadcast_to(radii, (*times.shape, 0)).copy()
        sigma = np.stack([o.position_std_at(ages) for o in self.obstacles], axis=-1)  # (..., M)
        return radii + uncertainty_sigmas * sigma

    def nearest(self, point: np.ndarray, keep_out_radii: np.ndarray, count: int) -> np.ndarray:
        """Indices of the ``count`` obstacles whose keep-out circles are nearest to point (2,), nearest first."""
        gaps = np.linalg.norm(self.centres() - np.asarray(point)[:2], axis=1) - keep_out_radii
        return np.argsort(gaps, kind="stable")[:count]

    def velocities(self) -> np.ndarray:
        """Velocities, shape (M, 2) [m/s]."""
        return np.array([o.v_WO for o in self.obstacles], dtype=float).reshape(-1, 2)

    def predicted_centres(self, times: np.ndarray) -> np.ndarray:
        """Constant-velocity prediction at absolute times (K,) [s] -> (K, M, 2) [m]."""
        lead = np.asarray(times, dtype=float)[:, None, None] - self.stamp
        return self.centres()[None] + lead * self.velocities()[None]


def _is_nan(value: object) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _any(_: float) -> bool:
    return True


NOT_OBSERVED = ObstacleList(stamp=float("nan"))  # nothing observed yet: the obstacles are unknown, not absent


@dc.dataclass(frozen=True)
class LaserScan(SharedValue):
    """One LiDAR sweep in the sensor frame (x forward, angles counter-clockwise), shaped like sensor_msgs/LaserScan.

    Checked when made (``ValueError`` naming the field), the door every scan passes, from the simulated sensor,
    the robot's driver or a user's loop: the angles are required, finite and in radians (the beams span at most
    one turn); ranges are finite, NaN or +inf (no return, REP 117), never negative; the limits and times finite.
    ``NO_SCAN`` (a NaN stamp, no beams) means no sweep.

    Attributes:
      stamp: acquisition time of ranges[0] [s] (sensor_msgs/LaserScan's convention: the first beam).
      angle_min: angle of ranges[0] [rad]; required when there are beams.
      angle_increment: angle between beams [rad], > 0; required when there is more than one beam.
      ranges: range per beam, shape (B,) [m]; NaN or +inf where there is no return.
      range_min, range_max: the valid range interval [m].
      scan_time: time between sweeps [s].
      time_increment: time between beams [s]: beam i is taken at stamp + i time_increment (0: all at once;
        negative for a sensor that turns clockwise while its beams are listed counter-clockwise, ranges[0] last).
      refused: why the sensor's message at ``stamp`` was refused at the door ("" for a scan): such a scan has no
        beams, and the estimator treats it as a failed sensor (the robot goes blind, the reason named).
    """

    stamp: float = 0.0
    angle_min: float = math.nan
    angle_increment: float = math.nan
    ranges: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    range_min: float = 0.16
    range_max: float = 8.0
    scan_time: float = 0.2
    time_increment: float = 0.0
    refused: str = ""

    def __post_init__(self) -> None:
        ranges = real_numbers(self.ranges, "LaserScan.ranges")  # NaN or +inf: no return
        if ranges.ndim != 1:
            raise ValueError(f"LaserScan.ranges must be one range per beam, shape (B,), got shape {ranges.shape}")
        object.__setattr__(self, "ranges", ranges)
        beams = len(ranges)
        if not isinstance(self.refused, str):
            raise ValueError(f"LaserScan.refused must be a str (why the message was refused), got {self.refused!r}")
        if _is_nan(self.stamp):
            if beams or self.refused:
                raise ValueError("LaserScan.stamp must be finite for a scan with beams or a refusal (NaN: NO_SCAN)")
            super().__post_init__()
            return
        _require_number(
            self.stamp,
            "LaserScan.stamp",
            f"must be a finite time within +-{_LARGEST_STAMP_S:g} s",
            lambda t: abs(t) <= _LARGEST_STAMP_S,
        )
        if self.refused and beams:
            raise ValueError("LaserScan.refused: a refused scan has no beams")
        _require_number(self.range_min, "LaserScan.range_min", "must be finite and >= 0 [m]", lambda r: r >= 0)
        _require_number(
            self.range_max,
            "LaserScan.range_max",
            f"must be finite and > range_min ({self.range_min}) [m]",
            lambda r: r > self.range_min,
        )
        _require_number(self.scan_time, "LaserScan.scan_time", "must be finite and >= 0 [s]", lambda t: t >= 0)
        _require_number(self.time_increment, "LaserScan.time_increment", "must be finite [s]", _any)
        if beams >= 1:
            _require_number(
                self.angle_min,
                "LaserScan.angle_min",
                "is required: the first beam's angle, in radians within one turn of 0 [rad]",
                lambda a: abs(a) <= 2.0 * math.pi * (1.0 + 1e-6),
            )
        if beams >= 1:  # a single beam's increment is used too (the estimator's bearing to a track)
            _require_number(
                self.angle_increment,
                "LaserScan.angle_increment",
                "is required: the angle between beams, finite and > 0 [rad]",
                lambda a: a > 0,
            )
        if beams >= 2:
            span = self.angle_increment * (beams - 1)
            if span > 2.0 * math.pi * (1.0 + 1e-6):
                raise ValueError(
                    f"LaserScan.angle_increment must be in radians: {self.angle_increment!r} x {beams - 1} beam "
                    f"gaps spans {span:.4g} rad, more than one turn (2 pi)"
                )
            sweep = abs(self.time_increment) * (beams - 1)
            if sweep > _LONGEST_SWEEP_S:
                raise ValueError(
                    f"LaserScan.time_increment must be the time between beams [s]: {self.time_increment!r} x "
                    f"{beams - 1} gaps is a sweep of {sweep:.4g} s (> {_LONGEST_SWEEP_S} s)"
                )
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(ranges < 0) if beams else ()
        if len(bad):
            raise ValueError(
                f"LaserScan.ranges must be >= 0 (NaN or +inf: no return), got {float(ranges[bad[0]])} at beam {bad[0]}"
                f" ({len(bad)} of {beams} beams negative)"
            )
        super().__post_init__()

    @staticmethod
    def refusal(stamp: float, reason: str) -> LaserScan:
        """The scan that stands for a sensor message refused at the door at time ``stamp`` [s], and why."""
        return LaserScan(stamp=stamp, refused=reason or "refused")

    @property
    def angle_max(self) -> float:
        """Angle of the last beam [rad]."""
        return self.angle_min + self.angle_increment * max(len(self.ranges) - 1, 0)

    def angles(self) -> np.ndarray:
        """Beam angles, shape (B,) [rad]."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def beam_times(self) -> np.ndarray:
        """When each beam was taken, shape (B,) [s]."""
        return self.stamp + self.time_increment * np.arange(len(self.ranges))

    @property
    def start(self) -> float:
        """When the first beam was taken [s] (the stamp, unless the beams are listed against the turn)."""
        return min(self.stamp, self._last_listed())

    @property
    def end(self) -> float:
        """When the last beam was taken [s] (the stamp, for a scan taken at once)."""
        return max(self.stamp, self._last_listed())

    def _last_listed(self) -> float:
        return self.stamp + self.time_increment * max(len(self.ranges) - 1, 0)


_LONGEST_SWEEP_S = 1.0  # [s] a 2-D LiDAR turns at 1 Hz or faster (the LDS-02: 5 Hz)


class Verdict(Label):
    """The health check's verdict on a scan (perception/health.py)."""

    HEALTHY = "healthy"  # the scan shows what the sensor should see: folded in
    UNHEALTHY = "unhealthy"  # it does not: the robot is blind
    UNVERIFIABLE = "unverifiable"  # too little should return to judge it by: taken at its word


@dc.dataclass(frozen=True)
class ScanHealth(SharedValue):
    """The verdict on one scan (perception/health.py).

    Attributes:
      stamp: the scan's stamp [s].
      verdict: ``Verdict.HEALTHY``, ``UNHEALTHY`` or ``UNVERIFIABLE``.
      reason: why, in words ("" when healthy).
      expected_beams: beams that should return (walls and confirmed tracks in range).
      returned_beams: of those, the ones that did.
      range_noise_m: robust std of wall returns about their expected range [m]; NaN when not judged.
      valid_returns: readings inside [range_min, range_max] anywhere in the scan: a sign of life.
    """

    stamp: float = float("nan")
    verdict: Verdict = Verdict.UNVERIFIABLE
    reason: str = ""
    expected_beams: int = 0
    returned_beams: int = 0
    range_noise_m: float = float("nan")
    valid_returns: int = 0

    @property
    def healthy(self) -> bool:
        """False only when the scan is known to be bad (unverifiable scans are taken at their word)."""
        return self.verdict != Verdict.UNHEALTHY


@dc.dataclass(frozen=True)
class ReferenceTrajectory(SharedValue):
    """A reference motion sampled at the controller's steps.

    Attributes:
      times: absolute times t + k dt, shape (N + 1,) [s].
      states: reference poses [x, y, theta], shape (N + 1, 3); theta is
        continuous along the trajectory (not wrapped) [m, m, rad].
      inputs: reference inputs [v, omega], shape (N, 2) [m/s, rad/s].
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray


@dc.dataclass(frozen=True)
class EstimatorDiagnostics(SharedValue):
    """The estimator's latest tick.

    Attributes:
      scan_stamp: stamp of the latest scan placed and judged [s] (NaN before the first).
      processing_time_s: wall-clock time of its tracker update [s].
      tracks: tracks held.
      health: the verdict on that scan (perception/health.py).
      scan_age_s: time since the newest scan's first beam at this tick [s] (NaN before the first).
      seen_stamp: stamp of the newest scan on the input, placed or not [s].
      unhealthy_scans, unverifiable_scans: counts so far.
      unplaced_scans: scans the pose history could not place (too old, or too far ahead), counted, not folded in.
      unplaced_reason: why the last of those was not placed.
      refused_scans: sensor messages refused at the door (``LaserScan.refused``), counted, never folded in.
      measurement_std_m: the centre measurement std the tracker uses now [m]: ``estimator.measurement_std``,
        or the range noise measured about the walls where that is larger.
      blind_reason: why the sensor is not trusted now ("" when it is): set by an unhealthy scan, held through
        unverifiable ones until a scan is healthy or shows a working sensor (perception/health.py).
    """

    scan_stamp: float = float("nan")
    processing_time_s: float = float("nan")
    tracks: int = 0
    health: ScanHealth = dc.field(default_factory=ScanHealth)
    scan_age_s: float = float("nan")
    seen_stamp: float = float("nan")
    unhealthy_scans: int = 0
    unverifiable_scans: int = 0
    unplaced_scans: int = 0
    unplaced_reason: str = ""
    refused_scans: int = 0
    measurement_std_m: float = float("nan")
    blind_reason: str = ""
