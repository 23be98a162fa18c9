"""The obstacle list that flows on the ``obstacles_W`` ports.

Ground truth (``ObstacleField``) and the LiDAR estimator produce the same
``ObstacleList``, so the controller does not know which one it is fed.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_mpccbf.scenario import ObstacleConfig
from drake_mpccbf.values import SharedValue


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


def true_obstacles(configs: list[ObstacleConfig], t: float) -> ObstacleList:
    """A scenario's obstacles at time t [s], moving at constant velocity; ids are list indices."""
    return ObstacleList(
        stamp=t,
        obstacles=tuple(
            Obstacle(
                p_WO=np.asarray(o.position, dtype=float) + t * np.asarray(o.velocity, dtype=float),
                radius=o.radius,
                v_WO=np.asarray(o.velocity, dtype=float),
                track_id=i,
            )
            for i, o in enumerate(configs)
        ),
    )
