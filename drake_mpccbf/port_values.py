"""The values that flow on the systems' abstract ports, and the immutability they share.

Every value here is a frozen dataclass built on ``SharedValue``:

- ``ObstacleList`` (of ``Obstacle``): the ``obstacles_W`` ports, from ground truth or the estimator;
- ``LaserScan``: the ``scan`` ports, shaped like sensor_msgs/LaserScan;
- ``ReferenceTrajectory``: the planner's ``reference`` port;
- ``ControllerDiagnostics``: the controller's ``diagnostics`` port;
- ``EstimatorDiagnostics`` (with its ``ScanHealth``): the estimator's ``diagnostics`` port.

pydrake clones a Python object held in a ``Value`` with ``copy.deepcopy``,
and Drake clones state often: every discrete or unrestricted update copies
the state it writes. For these values that deep copy is pure overhead, a
third of a closed-loop step's Python time. ``SharedValue`` makes copies
share the object instead, and makes its array fields read-only (copying any
that someone else could still write), so that sharing is safe: writing into
one raises at once.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np


class SharedValue:
    """Mixin for a frozen dataclass whose fields are never changed after construction."""

    def __post_init__(self) -> None:
        for field in dc.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, np.ndarray) and value.flags.writeable:
                value = value.copy()
                value.flags.writeable = False
                object.__setattr__(self, field.name, value)

    def __copy__(self) -> SharedValue:
        return self

    def __deepcopy__(self, memo: dict) -> SharedValue:
        return self


@dc.dataclass(frozen=True)
class Obstacle(SharedValue):
    """A circular obstacle in the world frame W, moving at constant velocity.

    Attributes:
      p_WO: centre at the list's stamp, shape (2,) [m].
      radius: r_obs, the radius of a circle enclosing the obstacle [m].
      v_WO: velocity, shape (2,) [m/s]; zero for a static obstacle.
      position_covariance: covariance of p_WO, shape (2, 2) [m^2]; zero for truth.
      track_id: a stable identifier (index in the scenario, or the tracker's id).
      confirmed: False for a track the estimator has not confirmed yet; the
        controller avoids it all the same.
    """

    p_WO: np.ndarray
    radius: float
    v_WO: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    position_covariance: np.ndarray = dc.field(default_factory=lambda: np.zeros((2, 2)))
    track_id: int = -1
    confirmed: bool = True

    def position_std(self) -> float:
        """The largest standard deviation of the centre estimate [m]."""
        (a, b), (_, c) = self.position_covariance
        largest_eigenvalue = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)  # of the symmetric 2 x 2 covariance
        return math.sqrt(max(largest_eigenvalue, 0.0))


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

    def keep_out_radii(self, safety_margin: float, uncertainty_sigmas: float = 0.0) -> np.ndarray:
        """Keep-out radius r_obs + r_s + k sigma of every obstacle, shape (M,) [m].

        sigma is the largest standard deviation of the centre estimate (zero for
        ground truth), k = ``uncertainty_sigmas``: the robust margin.
        """
        sigma = np.array([o.position_std() for o in self.obstacles], dtype=float)
        return self.radii() + safety_margin + uncertainty_sigmas * sigma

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


NOT_OBSERVED = ObstacleList(stamp=float("nan"))  # nothing observed yet: the obstacles are unknown, not absent


@dc.dataclass(frozen=True)
class LaserScan(SharedValue):
    """One LiDAR sweep in the sensor frame (x forward, angles counter-clockwise).

    Attributes:
      stamp: acquisition time of ranges[0] [s] (sensor_msgs/LaserScan's convention: the first beam).
      angle_min: angle of ranges[0] [rad].
      angle_increment: angle between beams [rad].
      ranges: range per beam, shape (B,) [m]; NaN where there is no return.
      range_min, range_max: the valid range interval [m].
      scan_time: time between sweeps [s].
      time_increment: time between beams [s]: beam i is taken at stamp + i time_increment (0: all at once;
        negative for a sensor that turns clockwise while its beams are listed counter-clockwise, ranges[0] last).
    """

    stamp: float = 0.0
    angle_min: float = 0.0
    angle_increment: float = 0.0
    ranges: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    range_min: float = 0.16
    range_max: float = 8.0
    scan_time: float = 0.2
    time_increment: float = 0.0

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


HEALTHY, UNHEALTHY, UNVERIFIABLE = "healthy", "unhealthy", "unverifiable"


@dc.dataclass(frozen=True)
class ScanHealth(SharedValue):
    """The verdict on one scan (see module docstring).

    Attributes:
      stamp: the scan's stamp [s].
      verdict: "healthy", "unhealthy" or "unverifiable".
      reason: why, in words ("" when healthy).
      expected_beams: beams that should return (walls and confirmed tracks in range).
      returned_beams: of those, the ones that did.
      range_noise_m: robust std of wall returns about their expected range [m]; NaN when not judged.
      valid_returns: readings inside [range_min, range_max] anywhere in the scan: a sign of life.
    """

    stamp: float = float("nan")
    verdict: str = UNVERIFIABLE
    reason: str = ""
    expected_beams: int = 0
    returned_beams: int = 0
    range_noise_m: float = float("nan")
    valid_returns: int = 0

    @property
    def healthy(self) -> bool:
        """False only when the scan is known to be bad (unverifiable scans are taken at their word)."""
        return self.verdict != UNHEALTHY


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
class ControllerDiagnostics(SharedValue):
    """What the controller decided at one sample, and why.

    Attributes:
      time: sample time t_k [s]; NaN before the first sample.
      pose: the pose the decision was made for, shape (3,).
      command: the command sent, [v, omega] (2,) [m/s, rad/s].
      mode: "mpc" (the MPC's first input), "qp" (the CBF-QP baseline's command),
        "fallback", "waiting" (standing still: no obstacle estimate yet), "blind"
        (standing still: the sensor is unhealthy or the estimate too old, see
        ``blind_reason``), or "idle" (no sample yet).
      solver_status: the solver's result code.
      solve_time_s: wall-clock time of the solve [s].
      cost: optimal MPC cost (NaN when the solve failed).
      predicted_states: the MPC's predicted poses, shape (N + 1, 3).
      reference_states: the planner's reference poses it tracked, shape (N + 1, 3).
      planned_inputs: the inputs still planned from this sample on, shape (N', 2):
        the MPC's plan, or what is left of the last MPC plan after a fallback.
      h: barrier value per obstacle seen, at ``pose``, shape (M,) [m^2].
      dcbf_margin: worst DCBF residual of the command sent [m^2; m with the viability barrier] (>= 0 is safe).
      fallback_source: which fallback was sent ("" when mode is "mpc").
      fallback_reason: why the MPC's command was not sent (in mode "blind": why the robot is blind).
      arrival_velocity: the body velocity [v, omega] (2,) [m/s, rad/s] predicted for when ``command`` takes
        over (``controller.response``; zero without a response model): the next sample starts from it.
      pending_error: the bound on the velocity error's integral [m, rad] (2,) that the changes of command so far
        may still cause after the next sample (``ErrorModel.pending_next``; zero without ``bound_error``).
    """

    time: float = float("nan")
    pose: np.ndarray = dc.field(default_factory=lambda: np.full(3, np.nan))
    command: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    mode: str = "idle"
    solver_status: str = ""
    solve_time_s: float = float("nan")
    cost: float = float("nan")
    predicted_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    reference_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    planned_inputs: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    h: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    dcbf_margin: float = float("inf")
    fallback_source: str = ""
    fallback_reason: str = ""
    arrival_velocity: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    pending_error: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))

    @property
    def is_fallback(self) -> bool:
        return self.mode == "fallback"

    @property
    def is_blind(self) -> bool:
        return self.mode == "blind"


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
    blind_reason: str = ""
