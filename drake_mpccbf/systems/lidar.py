"""The simulated LDS-02 as a periodic system."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from drake_mpccbf.perception.lidar import simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.port_values import NOT_OBSERVED, LaserScan
from drake_mpccbf.scenario import LidarConfig, WallConfig


class Lidar2d(LeafSystem):
    """A sweep every ``config.period`` from the true pose, obstacles and walls; none after ``config.fail_after_s``.

    Input ports:
      pose: true robot pose [x, y, theta], shape (3,) [m, m, rad].
      obstacles_W: true ``ObstacleList``.
    Output ports:
      scan: the latest ``LaserScan`` (held between sweeps; empty before the first; a failed sensor's last
        sweep stays on the port, as the last message of a topic does).
    """

    def __init__(self, config: LidarConfig, walls: list[WallConfig] = ()):
        super().__init__()
        self._config = config
        self._wall_starts, self._wall_ends = wall_segments(walls)
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles_W", AbstractValue.Make(NOT_OBSERVED))
        self._scan_index = self.DeclareAbstractState(AbstractValue.Make(LaserScan(stamp=float("nan"))))
        self.DeclareStateOutputPort("scan", self._scan_index)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self.UpdateScan)

    def UpdateScan(self, context: Context, state: State) -> None:
        if context.get_time() > self._config.fail_after_s:
            return
        scan = simulate_scan(
            self._pose_port.Eval(context),
            self._obstacles_port.Eval(context),
            self._wall_starts,
            self._wall_ends,
            self._config,
            context.get_time(),
        )
        state.get_mutable_abstract_state(self._scan_index).set_value(scan)
