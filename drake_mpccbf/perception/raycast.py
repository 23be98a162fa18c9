"""Ray casting against circles and wall segments: the geometry of the simulated LiDAR."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from drake_mpccbf.config.schema import WallConfig


def ray_circle_distances(
    origin: np.ndarray, directions: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """Distance along each ray to its first circle hit, inf for a miss.

    origin (2,) or one per ray (B, 2), directions (B, 2) unit, centres (M, 2), radii (M,) -> (B,) [m].
    A ray starting inside a circle hits it at distance 0.
    """
    to_centre = centres[None] - np.asarray(origin, dtype=float).reshape(-1, 1, 2)  # (1 or B, M, 2)
    along = np.einsum("bd,bmd->bm", directions, np.broadcast_to(to_centre, (len(directions),) + to_centre.shape[1:]))
    gap_squared = np.sum(to_centre**2, axis=-1) - radii**2  # (1 or B, M): > 0 outside
    discriminant = along**2 - gap_squared
    with np.errstate(invalid="ignore"):
        near = along - np.sqrt(discriminant)
    hit = (discriminant >= 0) & (along > 0) | (gap_squared <= 0)
    distance = np.where(gap_squared <= 0, 0.0, near)
    return np.where(hit, distance, np.inf).min(axis=1, initial=np.inf)


def ray_segment_distances(
    origin: np.ndarray, directions: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Distance along each ray to its first segment hit, inf for a miss.

    origin (2,) or one per ray (B, 2), directions (B, 2), starts (S, 2), ends (S, 2) -> (B,) [m].
    """
    edge = ends - starts  # (S, 2)
    offset = starts[None] - np.asarray(origin, dtype=float).reshape(-1, 1, 2)  # (1 or B, S, 2)
    cross = directions[:, None, 0] * edge[None, :, 1] - directions[:, None, 1] * edge[None, :, 0]  # (B, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = (offset[..., 0] * edge[None, :, 1] - offset[..., 1] * edge[None, :, 0]) / cross
        along_edge = (offset[..., 0] * directions[:, None, 1] - offset[..., 1] * directions[:, None, 0]) / cross
    hit = (np.abs(cross) > 1e-12) & (distance >= 0) & (along_edge >= 0) & (along_edge <= 1)
    return np.where(hit, distance, np.inf).min(axis=1, initial=np.inf)


def wall_segments(walls: Sequence[WallConfig]) -> tuple[np.ndarray, np.ndarray]:
    """Segment end points (S, 2), (S, 2) of ``WallConfig`` polylines."""
    starts, ends = [], []
    for wall in walls:
        points = np.asarray(wall.points, dtype=float)
        if wall.closed:
            points = np.vstack([points, points[:1]])
        starts.append(points[:-1])
        ends.append(points[1:])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(starts), np.vstack(ends)
