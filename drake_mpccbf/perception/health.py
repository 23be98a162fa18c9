"""Sensor health: is a scan what the LiDAR should see from where the robot is?

A scan is judged against the surfaces the robot knows must be there: the
scenario's walls (a room's) and the obstacles it has confirmed. Every beam
that should hit one of them inside the sensor's range is *expected*; it has
*returned* when it reads a finite range no more than ``range_tolerance``
beyond that surface (a shorter return is something in front, which is fine).

- healthy: at least ``min_return_fraction`` of the expected beams returned (a
  reading below range_min is no return), at most half the wall returns lie
  more than 3 ``range_tolerance`` off the wall (something in front of it), and
  the rest scatter about their expected range by at most ``max_range_noise``
  (a robust standard deviation, so occluders do not count).
- unhealthy: either test failed. The controller then stands still
  (``control.policy.SafePolicy``): space the sensor cannot see is unknown, not free.
- unverifiable: fewer than ``min_expected_beams`` beams should return, so there
  is nothing to judge the scan by. After an unhealthy scan the estimator stays
  blind through unverifiable ones until a scan is healthy, or shows a working
  sensor (at least ``min_expected_beams`` valid readings anywhere): a sensor
  that dies in front of a tracked obstacle stays caught after the tracker has
  dropped that obstacle's track. In an open world with nothing tracked, an
  empty world and a dead sensor give the same scan; the package then takes the
  scan at its word (docs/design/sensor-health.md says so plainly).
"""

from __future__ import annotations

import numpy as np

from drake_mpccbf.config.schema import SensorHealthConfig
from drake_mpccbf.perception.raycast import ray_circle_distances, ray_segment_distances
from drake_mpccbf.perception.tracker import beam_poses
from drake_mpccbf.port_values import LaserScan, ObstacleList, ScanHealth, Verdict

_NOISE_WINDOW = 3.0  # wall residuals within this many range tolerances enter the noise estimate
_MIN_NOISE_SAMPLES = 20  # fewer wall returns: the noise is not judged
_MAD_TO_STD = 1.4826  # standard deviation of a Gaussian per median absolute deviation
_MAX_OFF_WALL_FRACTION = 0.5  # more wall returns than this off the walls: the scan does not show the room


def judge_scan(
    scan: LaserScan,
    pose: np.ndarray,
    walls: tuple[np.ndarray, np.ndarray],
    confirmed: ObstacleList,
    *,
    config: SensorHealthConfig,
) -> ScanHealth:
    """Judge a scan against the walls and the confirmed tracks: did the beams that should return?

    ``confirmed``'s obstacles are predicted to the scan's last beam. A track's beams
    are those through its *core*: the disc midway between where it was
    estimated and where it is predicted, shrunk by ``range_tolerance`` and half
    the predicted move, so it lies inside the obstacle at either place. An
    estimate a little off, or a wrong velocity (a partly hidden static
    obstacle's fit can jump), then still expects only beams that must hit it.

    Args:
      scan: the scan.
      pose: the sensor's pose (3,), or one per beam (B, 3) [m, m, rad].
      walls: the walls' segments, starts (S, 2) and ends (S, 2) [m] (``raycast.wall_segments``).
      confirmed: the confirmed tracks.
      config: what a healthy scan must show.

    Returns:
      The verdict, with the counts and the range noise it rests on.
    """
    ranges = np.asarray(scan.ranges, dtype=float)
    if len(ranges) == 0:
        return ScanHealth(scan.stamp, Verdict.UNHEALTHY, "the scan has no beams")
    tol = config.range_tolerance
    poses = beam_poses(scan, pose)
    angles = poses[:, 2] + scan.angles()
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    origin = poses[:, :2]
    wall = ray_segment_distances(origin, directions, *walls)
    track = np.full(len(ranges), np.inf)
    if len(confirmed):
        was, now = confirmed.centres(), confirmed.predicted_centres(np.array([scan.end]))[0]
        radii = confirmed.radii()
        half_move = 0.5 * np.linalg.norm(now - was, axis=1)
        # The farther surface of the two places: a return from either one counts.
        surface = np.maximum.reduce([ray_circle_distances(origin, directions, c, radii) for c in (was, now)])
        core = ray_circle_distances(origin, directions, 0.5 * (was + now), np.maximum(radii - tol - half_move, 0.0))
        track = np.where(np.isfinite(core), surface, np.inf)
    expected = np.minimum(wall, track)
    should_return = (expected >= scan.range_min + tol) & (expected <= scan.range_max - tol)
    with np.errstate(invalid="ignore"):
        # A reading below range_min is no return (drivers write 0 for "none"): the estimator drops it too.
        valid = np.isfinite(ranges) & (ranges >= scan.range_min) & (ranges <= scan.range_max)
        returned = should_return & valid & (ranges <= expected + tol)
    count, hits, alive = int(should_return.sum()), int(returned.sum()), int(valid.sum())
    on_wall = should_return & valid & (wall <= track)  # valid readings where a wall should be hit
    wall_readings = int(on_wall.sum())
    noise, off_wall = _wall_noise(ranges, wall, on_wall, tol)
    if count < config.min_expected_beams:
        reason = f"only {count} beams should return (fewer than {config.min_expected_beams}): nothing to judge by"
        return ScanHealth(scan.stamp, Verdict.UNVERIFIABLE, reason, count, hits, noise, alive)
    if hits < config.min_return_fraction * count:
        reason = (
            f"{hits} of {count} beams that should return did ({hits / count:.0%} < {config.min_return_fraction:.0%})"
        )
        return ScanHealth(scan.stamp, Verdict.UNHEALTHY, reason, count, hits, noise, alive)
    if wall_readings >= _MIN_NOISE_SAMPLES and off_wall > _MAX_OFF_WALL_FRACTION * wall_readings:
        reason = (
            f"{off_wall} of {wall_readings} wall returns are more than {_NOISE_WINDOW * tol:.2f} m off the "
            "walls (a faulty sensor, or a pose that does not match the room)"
        )
        return ScanHealth(scan.stamp, Verdict.UNHEALTHY, reason, count, hits, noise, alive)
    if noise > config.max_range_noise:
        reason = f"range noise {noise:.3f} m > {config.max_range_noise:.3f} m about the walls"
        return ScanHealth(scan.stamp, Verdict.UNHEALTHY, reason, count, hits, noise, alive)
    return ScanHealth(scan.stamp, Verdict.HEALTHY, "", count, hits, noise, alive)


def _wall_noise(ranges: np.ndarray, wall: np.ndarray, on_wall: np.ndarray, tol: float) -> tuple[float, int]:
    """Robust std [m] of the wall readings about the walls they should hit (NaN with too few), and how many of
    them lie outside the noise window (shorter: something in front of the wall; longer: a fault)."""
    residual = ranges[on_wall] - wall[on_wall]
    inside = np.abs(residual) <= _NOISE_WINDOW * tol
    off_wall = int((~inside).sum())
    residual = residual[inside]
    if len(residual) < _MIN_NOISE_SAMPLES:
        return float("nan"), off_wall
    return float(_MAD_TO_STD * np.median(np.abs(residual - np.median(residual)))), off_wall
