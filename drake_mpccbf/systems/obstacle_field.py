"""The true obstacles of a scenario."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from drake_mpccbf.config.schema import ObstacleConfig
from drake_mpccbf.port_values import NOT_OBSERVED
from drake_mpccbf.truth import true_obstacles


class ObstacleField(LeafSystem):
    """Ground-truth obstacles, static or moving at constant velocity.

    Output ports:
      obstacles_W: ``ObstacleList`` stamped with the context time; centres
        [m], radii r_obs [m], velocities [m/s], zero covariance.
    """

    def __init__(self, configs: list[ObstacleConfig]):
        super().__init__()
        self._configs = list(configs)
        self.DeclareAbstractOutputPort(
            "obstacles_W",
            lambda: AbstractValue.Make(NOT_OBSERVED),
            self.CalcObstacles,
            prerequisites_of_calc={self.time_ticket()},
        )

    def CalcObstacles(self, context: Context, output: AbstractValue) -> None:
        output.set_value(true_obstacles(self._configs, context.get_time()))
