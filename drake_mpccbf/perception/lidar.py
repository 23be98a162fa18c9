"""A simulated 2-D LiDAR like the LDS-02 (pure functions; the system is in systems/lidar.py)."""

from __future__ import annotations

import numpy as np

from drake_mpccbf.perception.raycast import ray_circle_distances, ray_segment_distances
from drake_mpccbf.port_values import LaserScan, ObstacleList
from drake_mpccbf.scenario import LidarConfig


def scan_rng(config: LidarConfig, stamp: float) -> np.random.Generator:
    """The noise generator of the sweep at ``stamp``: seeded by (seed, sweep index), so runs repeat."""
    return np.random.default_rng([config.seed, int(round(stamp / config.period))])


def simulate_scan(
    pose: np.ndarray,
    obstacles: ObstacleList,
    wall_starts: np.ndarray,
    wall_ends: np.ndarray,
    config: LidarConfig,
    stamp: float,
) -> LaserScan:
    """One sweep from the sensor at pose (3,): nearest hit per beam, noise, range limits.

    Beams without a return within [range_min, range_max] read NaN; so does a
    surface closer than range_min, as on the LDS-02.
    """
    rng = scan_rng(config, stamp)
    beams = config.beams
    if config.vary_beam_count and config.beam_count_spread:
        beams = int(rng.integers(config.beams - config.beam_count_spread, config.beams + 1))
    increment = 2 * np.pi / beams
    angles = increment * np.arange(beams)
    world = pose[2] + angles
    directions = np.column_stack([np.cos(world), np.sin(world)])
    origin = np.asarray(pose[:2], dtype=float)
    distances = np.minimum(
        ray_circle_distances(origin, directions, obstacles.centres(), obstacles.radii()),
        ray_segment_distances(origin, directions, wall_starts, wall_ends),
    )
    ranges = distances + config.noise_std * rng.standard_normal(beams)
    invalid = ~np.isfinite(distances) | (ranges < config.range_min) | (ranges > config.range_max)
    invalid |= rng.random(beams) < config.dropout_probability
    ranges[invalid] = np.nan
    return LaserScan(
        stamp=stamp,
        angle_min=0.0,
        angle_increment=increment,
        ranges=ranges,
        range_min=config.range_min,
        range_max=config.range_max,
        scan_time=config.period,
    )
