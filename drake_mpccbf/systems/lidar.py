"""The simulated LDS-02 as a periodic system."""

from __future__ import annotations

import copy
import typing

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from drake_mpccbf.config.schema import LidarConfig, WallConfig
from drake_mpccbf.perception.lidar import TurningLidar, simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.port_values import NOT_OBSERVED, LaserScan
from drake_mpccbf.robot.clock import PLANT_TICK_S, tick_offsets, whole_ticks


class Lidar2d(LeafSystem):
    """A sweep every ``config.period`` from the true pose, obstacles and walls; none after ``config.fail_after_s``.

    With ``sweep_s`` and ``latency_s`` 0 (the ideal plant's) each scan is taken at one instant and is on the
    port at once. Otherwise the sensor turns (``perception.lidar.TurningLidar``, which the emulator runs too):
    every PLANT_TICK_S it takes the beams due by then (beam i of a sweep at its stamp + i ``sweep_s`` / B), each
    from the pose interpolated between the last tick's and this one's, against the obstacles then. A scan reaches
    the port at the first tick ``latency_s`` or more after its last beam, stamped with its first beam's time; a
    sensor that fails loses the sweep it is taking.

    Input ports:
      pose: true robot pose [x, y, theta], shape (3,) [m, m, rad].
      obstacles_W: true ``ObstacleList``.
    Output ports:
      scan: the latest ``LaserScan`` (held between sweeps; empty before the first; a failed sensor's last
        sweep stays on the port, as the last message of a topic does).
    """

    def __init__(
        self,
        config: LidarConfig,
        *,
        walls: typing.Sequence[WallConfig] = (),
        sweep_s: float = 0.0,
        latency_s: float = 0.0,
        sample_s: float = 0.1,
        clockwise: bool = False,
    ):
        """``sample_s`` [s]: the period of the ticks' events (``clock.tick_offsets``), the robot's dt, so the
        LiDAR ticks at the robot's own tick times; ``config.period`` is a multiple of PLANT_TICK_S. ``clockwise``:
        the sensor takes its beams from the last listed to the first (``perception.lidar.Sweep``)."""
        super().__init__()
        self._config, self._sweep_s, self._latency_s = config, sweep_s, latency_s
        self._walls = wall_segments(walls)
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles_W", AbstractValue.Make(NOT_OBSERVED))
        self._scan_index = self.DeclareAbstractState(AbstractValue.Make(LaserScan(stamp=float("nan"))))
        self.DeclareStateOutputPort("scan", self._scan_index)
        if sweep_s == 0.0 and latency_s == 0.0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self.UpdateScan)
        else:
            self._turning_index = self.DeclareAbstractState(
                AbstractValue.Make(TurningLidar(config, sweep_s, latency_s, clockwise=clockwise))
            )
            self._ticks_per_sweep = whole_ticks(config.period) or 0
            if self._ticks_per_sweep < 1:
                raise ValueError(f"a turning LiDAR's period must be whole {PLANT_TICK_S} s ticks, got {config.period}")
            for offset in tick_offsets(sample_s):
                self.DeclarePeriodicUnrestrictedUpdateEvent(sample_s, offset, self.UpdateSweep)

    def UpdateScan(self, context: Context, state: State) -> None:
        if context.get_time() > self._config.fail_after_s:
            return
        scan = simulate_scan(
            self._pose_port.Eval(context),
            self._obstacles_port.Eval(context),
            self._walls,
            config=self._config,
            stamp=context.get_time(),
        )
        state.get_mutable_abstract_state(self._scan_index).set_value(scan)

    def UpdateSweep(self, context: Context, state: State) -> None:
        t = context.get_time()
        lidar = copy.deepcopy(context.get_abstract_state(self._turning_index).get_value())
        starts = round(t / PLANT_TICK_S) % self._ticks_per_sweep == 0
        alive = t <= self._config.fail_after_s + 1e-9
        pose, obstacles = self._pose_port.Eval(context), self._obstacles_port.Eval(context)
        arrived = lidar.tick(t, pose, obstacles, self._walls, starts=starts, alive=alive)
        if arrived:
            state.get_mutable_abstract_state(self._scan_index).set_value(arrived[-1])
        state.get_mutable_abstract_state(self._turning_index).set_value(lidar)
