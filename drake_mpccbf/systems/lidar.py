"""The simulated LDS-02 as a periodic system."""

from __future__ import annotations

import copy
import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from drake_mpccbf.perception.lidar import Sweep, simulate_scan
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.port_values import NOT_OBSERVED, LaserScan
from drake_mpccbf.scenario import PLANT_TICK_S, LidarConfig, WallConfig, tick_offsets


@dc.dataclass
class _SweepsInFlight:
    """The sweep being taken, and the finished ones on their way: (when they arrive [s], scan)."""

    sweep: Sweep | None = None
    in_flight: list[tuple[float, LaserScan]] = dc.field(default_factory=list)
    previous: tuple[float, np.ndarray] | None = None  # the last tick's time [s] and pose (3,)

    def __deepcopy__(self, memo: dict) -> _SweepsInFlight:
        return _SweepsInFlight(copy.deepcopy(self.sweep), list(self.in_flight), self.previous)  # shared, not written


class Lidar2d(LeafSystem):
    """A sweep every ``config.period`` from the true pose, obstacles and walls; none after ``config.fail_after_s``.

    With ``sweep_s`` and ``latency_s`` 0 (the ideal plant's) each scan is taken at one instant and is on the
    port at once. Otherwise the sensor turns: every PLANT_TICK_S it takes the beams due by then (beam i of a sweep
    at its stamp + i ``sweep_s`` / B), each from the pose interpolated between the last tick's and this one's,
    against the obstacles then. A scan reaches the port ``latency_s`` after its sweep ends, stamped with its
    first beam's time; a sensor that fails drops the sweep it is taking.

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
        walls: list[WallConfig] = (),
        sweep_s: float = 0.0,
        latency_s: float = 0.0,
        sample_s: float = 0.1,
    ):
        """``sample_s`` [s]: the period of the ticks' events (``scenario.tick_offsets``), the robot's dt, so the
        LiDAR ticks at the robot's own tick times; ``config.period`` is a multiple of PLANT_TICK_S."""
        super().__init__()
        self._config, self._sweep_s, self._latency_s = config, sweep_s, latency_s
        self._wall_starts, self._wall_ends = wall_segments(walls)
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._obstacles_port = self.DeclareAbstractInputPort("obstacles_W", AbstractValue.Make(NOT_OBSERVED))
        self._scan_index = self.DeclareAbstractState(AbstractValue.Make(LaserScan(stamp=float("nan"))))
        self.DeclareStateOutputPort("scan", self._scan_index)
        if sweep_s == 0.0 and latency_s == 0.0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self.UpdateScan)
        else:
            self._flight_index = self.DeclareAbstractState(AbstractValue.Make(_SweepsInFlight()))
            self._ticks_per_sweep = round(config.period / PLANT_TICK_S)
            for offset in tick_offsets(sample_s):
                self.DeclarePeriodicUnrestrictedUpdateEvent(sample_s, offset, self.UpdateSweep)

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

    def UpdateSweep(self, context: Context, state: State) -> None:
        t, config = context.get_time(), self._config
        flight = copy.deepcopy(context.get_abstract_state(self._flight_index).get_value())
        starts = round(t / PLANT_TICK_S) % self._ticks_per_sweep == 0 and t <= config.fail_after_s
        if t > config.fail_after_s:
            flight.sweep = None
        pose = self._pose_port.Eval(context).copy()
        if flight.sweep is not None or starts:
            obstacles = self._obstacles_port.Eval(context)
            if flight.sweep is not None:
                self._take(flight, pose, obstacles, t)  # it ends as the next one starts
            if starts:
                flight.sweep = Sweep(config, t, self._sweep_s)
                self._take(flight, pose, obstacles, t)
        flight.previous = (t, pose)
        while flight.in_flight and flight.in_flight[0][0] <= t + 1e-9:
            state.get_mutable_abstract_state(self._scan_index).set_value(flight.in_flight.pop(0)[1])
        state.get_mutable_abstract_state(self._flight_index).set_value(flight)

    def _take(self, flight: _SweepsInFlight, pose, obstacles, t: float) -> None:
        """The beams due by t, each from the pose interpolated between the last tick's and this one's (the plant
        moves in ticks too); a finished sweep sets off."""
        flight.sweep.cast(pose, obstacles, self._wall_starts, self._wall_ends, t, flight.previous)
        if flight.sweep.done:
            flight.in_flight.append((flight.sweep.stamp + self._sweep_s + self._latency_s, flight.sweep.scan()))
            flight.sweep = None
