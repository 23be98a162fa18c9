"""The ground truth of a scenario: where its obstacles are at a time, as the simulation and the emulator move them."""

import numpy as np

from drake_mpccbf.config.schema import ObstacleConfig
from drake_mpccbf.port_values import Obstacle, ObstacleList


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
