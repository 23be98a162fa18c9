"""A simulated 2-D LiDAR like the LDS-02, without Drake (the system is in systems/lidar.py).

``Sweep``: one sweep's beams, each taken from the pose of its own time; ``TurningLidar``: the turning sensor tick
by tick, sweeps and their latency (simulate and the emulator); ``simulate_scan``: a scan taken at one instant.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from drake_mpccbf.config.schema import LidarConfig
from drake_mpccbf.perception.raycast import ray_circle_distances, ray_segment_distances
from drake_mpccbf.port_values import LaserScan, ObstacleList
from drake_mpccbf.robot.kinematics import wrap_angle


def scan_rng(config: LidarConfig, stamp: float) -> np.random.Generator:
    """The noise generator of the sweep at ``stamp``: seeded by (seed, sweep index), so runs repeat."""
    return np.random.default_rng([config.seed, int(round(stamp / config.period))])


class Sweep:
    """One sweep being taken: beam i (angle i 2 pi / B in the sensor frame) at ``stamp + i duration_s / B``.

    A turning sensor on a moving robot takes each beam from where the robot is then: ``cast`` takes the beams
    due before a time from one pose, ``scan`` gives the finished ``LaserScan``. With ``duration_s`` 0 every beam
    is taken at ``stamp`` (``simulate_scan``). The beam count, noise and dropouts are drawn at the start, from
    ``scan_rng``.
    """

    def __init__(self, config: LidarConfig, stamp: float, *, duration_s: float = 0.0, clockwise: bool = False):
        """``stamp`` [s]: when the sweep starts; ``clockwise``: the sensor turns clockwise, taking the beams from
        the last listed to the first (the LDS-02), so the scan's stamp, its first listed beam's, is its end."""
        rng = scan_rng(config, stamp)
        beams = config.beams
        if config.vary_beam_count and config.beam_count_spread:
            beams = int(rng.integers(config.beams - config.beam_count_spread, config.beams + 1))
        self.config, self.stamp = config, stamp
        self.angle_increment = 2 * np.pi / beams
        self.time_increment = duration_s / beams  # between beams, in the order they are taken
        self.clockwise = clockwise
        self._noise = config.noise_std * rng.standard_normal(beams)
        self._dropped = rng.random(beams) < config.dropout_probability
        self._distances = np.full(beams, np.inf)
        self._cast = 0  # beams taken so far

    def __deepcopy__(self, memo: dict) -> Sweep:
        """A copy with beams of its own (Drake clones the sweep with its state at every tick); the config and the
        draws are shared, never written."""
        copied = copy.copy(self)
        copied._distances = self._distances.copy()
        return copied

    @property
    def done(self) -> bool:
        """Whether every beam has been taken."""
        return self._cast == len(self._distances)

    def cast(
        self,
        pose: np.ndarray,
        obstacles: ObstacleList,
        walls: tuple[np.ndarray, np.ndarray],
        *,
        until: float = math.inf,
        previous: tuple[float, np.ndarray] | None = None,
    ) -> None:
        """Take the beams due by ``until`` against the obstacles and walls as they are.

        Args:
          pose: the sensor's pose [x, y, theta] (3,) [m, m, rad] at ``until``.
          obstacles: the obstacles as they are.
          walls: the walls' segments, starts (S, 2) and ends (S, 2) [m] (``raycast.wall_segments``).
          until: the time [s] up to which beams are due; inf: every beam.
          previous: (its time [s], pose (3,)) of the last cast: each beam is then taken from the pose
            interpolated between it and ``pose``.
        """
        beams = len(self._distances)
        due = beams
        if self.time_increment > 0 and until < math.inf:
            due = min(beams, max(self._cast, math.floor((until - self.stamp) / self.time_increment + 1e-9) + 1))
        taken = np.arange(self._cast, due)  # in the order the sensor takes them
        if len(taken) == 0:
            return
        index = beams - 1 - taken if self.clockwise else taken
        poses = np.asarray(pose, dtype=float)[None]
        if previous is not None and self.time_increment > 0 and until > previous[0]:
            (t0, pose0), times = previous, self.stamp + self.time_increment * taken
            w = np.clip((times - t0) / (until - t0), 0.0, 1.0)[:, None]
            target = np.r_[pose[:2], pose0[2] + wrap_angle(pose[2] - pose0[2])]  # the short way round
            poses = pose0 + w * (target - pose0)
        world = poses[:, 2] + self.angle_increment * index
        directions = np.column_stack([np.cos(world), np.sin(world)])
        origins = poses[:, :2]
        self._distances[index] = np.minimum(
            ray_circle_distances(origins, directions, obstacles.centres(), obstacles.radii()),
            ray_segment_distances(origins, directions, *walls),
        )
        self._cast = due

    def scan(self) -> LaserScan:
        """The sweep as the sensor reports it: noise, range limits and dropouts applied (beams not cast read NaN).

        Beams without a return within [range_min, range_max] read NaN; so does a surface closer than range_min,
        as on the LDS-02.
        """
        config = self.config
        ranges = self._distances + self._noise
        invalid = ~np.isfinite(self._distances) | (ranges < config.range_min) | (ranges > config.range_max)
        invalid |= self._dropped
        ranges[invalid] = np.nan
        last = self.stamp + self.time_increment * (len(ranges) - 1)
        return LaserScan(
            stamp=last if self.clockwise else self.stamp,
            angle_min=0.0,
            angle_increment=self.angle_increment,
            ranges=ranges,
            range_min=config.range_min,
            range_max=config.range_max,
            scan_time=config.period,
            time_increment=-self.time_increment if self.clockwise else self.time_increment,
        )


def simulate_scan(
    pose: np.ndarray,
    obstacles: ObstacleList,
    walls: tuple[np.ndarray, np.ndarray],
    *,
    config: LidarConfig,
    stamp: float,
) -> LaserScan:
    """One sweep taken at one instant: the nearest hit per beam, with noise, range limits and dropouts.

    Args:
      pose: the sensor's pose [x, y, theta] (3,) [m, m, rad].
      obstacles: the obstacles at ``stamp``.
      walls: the walls' segments, starts (S, 2) and ends (S, 2) [m] (``raycast.wall_segments``).
      config: the sensor.
      stamp: the sweep's time [s]; it also seeds the sweep's noise.

    Returns:
      The scan, as the sensor reports it.
    """
    sweep = Sweep(config, stamp)
    sweep.cast(pose, obstacles, walls)
    return sweep.scan()


class TurningLidar:
    """The LDS-02 as it turns, tick by tick: ``Lidar2d`` (simulate) and the emulator run this one piece.

    Each ``tick`` takes the beams of the sweep in progress due by then (each from the pose interpolated between
    the last tick's and this one's), starts a sweep when told, and returns the scans that arrive by then:
    ``latency_s`` after their last beam, stamped with ranges[0]'s time (its first beam, or with ``clockwise`` its
    last). A failed sensor takes no beam:
    the sweep it was taking is lost.
    """

    def __init__(self, config: LidarConfig, sweep_s: float, latency_s: float, *, clockwise: bool = False):
        """``sweep_s`` [s]: how long a sweep takes, at most ``config.period`` (0: at one instant); ``clockwise``:
        see ``Sweep``."""
        if not 0.0 <= sweep_s <= config.period + 1e-12:
            raise ValueError(f"a sweep of {sweep_s} s does not fit in the LiDAR's {config.period} s period")
        self.config, self.sweep_s, self.latency_s, self.clockwise = config, sweep_s, latency_s, clockwise
        self.sweep: Sweep | None = None
        self.in_flight: list[tuple[float, LaserScan]] = []  # (when it arrives [s], scan), in that order
        self.previous: tuple[float, np.ndarray] | None = None  # the last tick's time [s] and pose (3,)

    def __deepcopy__(self, memo: dict) -> TurningLidar:
        """A copy with a sweep and a queue of its own (Drake clones it with its state); the scans are shared."""
        copied = copy.copy(self)
        copied.sweep, copied.in_flight = copy.deepcopy(self.sweep), list(self.in_flight)
        return copied

    def tick(
        self,
        t: float,
        pose: np.ndarray,
        obstacles: ObstacleList,
        walls: tuple[np.ndarray, np.ndarray],
        *,
        starts: bool,
        alive: bool = True,
    ) -> list[LaserScan]:
        """One tick of the turning sensor.

        Args:
          t: the tick's time [s].
          pose: the sensor's pose [x, y, theta] (3,) [m, m, rad] at ``t``.
          obstacles: the obstacles at ``t``.
          walls: the walls' segments, starts (S, 2) and ends (S, 2) [m] (``raycast.wall_segments``).
          starts: a sweep begins now.
          alive: false once the sensor has failed: it takes no beam, and loses the sweep it was taking.

        Returns:
          The scans that arrive by ``t``, oldest first.
        """
        pose = np.array(pose, dtype=float)
        if not alive:
            self.sweep = None
        elif self.sweep is not None:
            self._take(t, pose, obstacles, walls)  # it ends as the next one starts
        if starts and alive:
            self.sweep = Sweep(self.config, t, duration_s=self.sweep_s, clockwise=self.clockwise)
            self._take(t, pose, obstacles, walls)
        self.previous = (t, pose)
        arrived = [scan for when, scan in self.in_flight if when <= t + 1e-9]
        self.in_flight = self.in_flight[len(arrived) :]
        return arrived

    def _take(self, t: float, pose: np.ndarray, obstacles: ObstacleList, walls) -> None:
        self.sweep.cast(pose, obstacles, walls, until=t, previous=self.previous)
        if self.sweep.done:
            scan = self.sweep.scan()
            self.in_flight.append((scan.end + self.latency_s, scan))
            self.sweep = None
