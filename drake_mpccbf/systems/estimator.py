"""The LiDAR obstacle estimator as a periodic system."""

from __future__ import annotations

import copy
import dataclasses as dc
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from drake_mpccbf.dynamics import wrap_angle
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.perception.estimator import ObstacleTracker
from drake_mpccbf.perception.scan import LaserScan
from drake_mpccbf.scenario import EstimatorConfig
from drake_mpccbf.values import SharedValue


@dc.dataclass(frozen=True)
class EstimatorDiagnostics(SharedValue):
    """The estimator's latest scan: its stamp [s], processing time [s], track count."""

    scan_stamp: float = float("nan")
    processing_time_s: float = float("nan")
    tracks: int = 0


@dc.dataclass(frozen=True)
class PoseHistory(SharedValue):
    """Time-stamped poses: times (H,) [s], poses (H, 3)."""

    times: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    poses: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))

    def appended(self, t: float, pose: np.ndarray, keep_s: float) -> PoseHistory:
        keep = self.times >= t - keep_s
        return PoseHistory(np.append(self.times[keep], t), np.vstack([self.poses[keep], pose]))

    def pose_at(self, t: float, tolerance_s: float = 1e-9) -> np.ndarray | None:
        """The pose at time t, linearly interpolated (heading along the short arc); None outside."""
        if len(self.times) == 0 or t < self.times[0] - tolerance_s or t > self.times[-1] + tolerance_s:
            return None
        i = int(np.clip(np.searchsorted(self.times, t), 1, max(len(self.times) - 1, 1)))
        if len(self.times) == 1 or abs(self.times[i - 1] - t) <= tolerance_s:
            return self.poses[i - 1 if len(self.times) > 1 else 0].copy()
        t0, t1 = self.times[i - 1], self.times[i]
        w = (t - t0) / (t1 - t0)
        z0, z1 = self.poses[i - 1], self.poses[i]
        pose = z0 + w * (z1 - z0)
        pose[2] = z0[2] + w * wrap_angle(z1[2] - z0[2])
        return pose


class LidarObstacleEstimator(LeafSystem):
    """World-frame obstacle estimates from scans (see perception/estimator.py).

    Input ports:
      scan: ``LaserScan`` (simulated or from the robot).
      pose: robot pose [x, y, theta], shape (3,) [m, m, rad].
    Output ports:
      obstacles_W: ``ObstacleList`` of the tracks (tentative ones flagged),
        stamped with their scan's time (consumers predict forward with the
        estimated velocity), each with its centre covariance; the stamp is
        NaN until the first scan has been processed.
      diagnostics: ``EstimatorDiagnostics``.

    Runs every ``period`` (the pose sample period, at most the scan period):
    it records the pose, and folds in the scan when a new one has arrived,
    seen from the pose at the scan's stamp (interpolated in the recorded
    history, as a tf lookup would on the robot). The tracker and the pose
    history live in abstract state, so each context tracks on its own.
    """

    def __init__(self, config: EstimatorConfig, period: float, history_s: float = 2.0):
        super().__init__()
        self._history_s = history_s
        self._config = config
        self._scan_port = self.DeclareAbstractInputPort("scan", AbstractValue.Make(LaserScan(stamp=float("nan"))))
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._tracker_index = self.DeclareAbstractState(AbstractValue.Make(ObstacleTracker(config)))
        # A NaN stamp until the first scan: "not observed yet", which the controller waits out.
        self._estimates_index = self.DeclareAbstractState(AbstractValue.Make(ObstacleList(stamp=float("nan"))))
        self._diagnostics_index = self.DeclareAbstractState(AbstractValue.Make(EstimatorDiagnostics()))
        self._history_index = self.DeclareAbstractState(AbstractValue.Make(PoseHistory()))
        self.DeclareStateOutputPort("obstacles_W", self._estimates_index)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics_index)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.UpdateEstimates)

    def UpdateEstimates(self, context: Context, state: State) -> None:
        history = context.get_abstract_state(self._history_index).get_value()
        history = history.appended(context.get_time(), self._pose_port.Eval(context), self._history_s)
        state.get_mutable_abstract_state(self._history_index).set_value(history)
        scan = self._scan_port.Eval(context)
        last = context.get_abstract_state(self._diagnostics_index).get_value()
        if not np.isfinite(scan.stamp) or scan.stamp == last.scan_stamp:
            return
        pose = history.pose_at(scan.stamp)
        if pose is None:
            return  # the scan is older than the history: skip it rather than misplace it
        tracker = copy.deepcopy(context.get_abstract_state(self._tracker_index).get_value())
        start = time.perf_counter()
        estimates = tracker.update(scan, pose)
        elapsed = time.perf_counter() - start
        state.get_mutable_abstract_state(self._tracker_index).set_value(tracker)
        state.get_mutable_abstract_state(self._estimates_index).set_value(estimates)
        state.get_mutable_abstract_state(self._diagnostics_index).set_value(
            EstimatorDiagnostics(scan.stamp, elapsed, len(tracker.tracks))
        )
