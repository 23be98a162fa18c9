"""The LiDAR obstacle estimator as a periodic system."""

from __future__ import annotations

import copy
import dataclasses as dc
import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from drake_mpccbf.config.schema import EstimatorConfig, SensorHealthConfig, WallConfig
from drake_mpccbf.perception.health import judge_scan
from drake_mpccbf.perception.pose_history import PoseHistory
from drake_mpccbf.perception.raycast import wall_segments
from drake_mpccbf.perception.tracker import ObstacleTracker
from drake_mpccbf.port_values import EstimatorDiagnostics, LaserScan, ObstacleList, Verdict
from drake_mpccbf.robot.clock import tick_offsets, whole_ticks


class LidarObstacleEstimator(LeafSystem):
    """World-frame obstacle estimates from scans (see perception/tracker.py), with the sensor's health.

    Input ports:
      scan: ``LaserScan`` (simulated or from the robot).
      pose: robot pose [x, y, theta], shape (3,) [m, m, rad].
    Output ports:
      obstacles_W: ``ObstacleList`` of the tracks (tentative ones flagged),
        stamped with their scan's last beam (consumers predict forward with the
        estimated velocity), each with its centre covariance; the stamp is
        NaN until the first scan has been processed. After an unhealthy scan
        it is the last healthy view with ``blind_reason`` set.
      diagnostics: ``EstimatorDiagnostics``.

    Runs every ``period`` (the pose sample period, at most the scan period):
    it records the pose, and when a new scan has arrived it places it with the
    pose at the scan's stamp, or each beam of a sweep taken over time with the
    pose at its own time (``config.undistort``; interpolated in the recorded history, as a tf
    lookup would on the robot, or extrapolated at most
    ``health.max_pose_extrapolation_s`` ahead; a scan it cannot place is
    counted in the diagnostics, never dropped silently), judges it against the
    ``walls`` and the confirmed tracks (perception/health.py), and folds it
    in. After an unhealthy scan it publishes the last healthy view, flagged
    blind. The tracker and the pose history live in abstract state, so each
    context tracks on its own.
    """

    def __init__(
        self,
        config: EstimatorConfig,
        period: float,
        *,
        health: SensorHealthConfig | None = None,
        walls: typing.Sequence[WallConfig] = (),
        history_s: float = 2.0,
        sample_s: float | None = None,
    ):
        """``sample_s``: the controller's dt; when ``period`` is whole ticks of it, the events are declared as the
        robot's ticks are (``clock.tick_offsets``), so a pose is sampled at the very time the robot ticks,
        before it moves on (k x 0.05 is not always 0.05 + j x 0.1 in floating point)."""
        super().__init__()
        self._history_s = history_s
        self._config = config
        self._health = health or SensorHealthConfig()
        self._walls = wall_segments(walls)
        self._scan_port = self.DeclareAbstractInputPort("scan", AbstractValue.Make(LaserScan(stamp=float("nan"))))
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._tracker_index = self.DeclareAbstractState(AbstractValue.Make(ObstacleTracker(config)))
        # A NaN stamp until the first scan: "not observed yet", which the controller waits out.
        self._estimates_index = self.DeclareAbstractState(AbstractValue.Make(ObstacleList(stamp=float("nan"))))
        self._diagnostics_index = self.DeclareAbstractState(AbstractValue.Make(EstimatorDiagnostics()))
        self._history_index = self.DeclareAbstractState(AbstractValue.Make(PoseHistory()))
        self.DeclareStateOutputPort("obstacles_W", self._estimates_index)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics_index)
        ticks, samples = whole_ticks(period), (sample_s or period) / period
        if sample_s and ticks and abs(samples - round(samples)) < 1e-9:
            for offset in tick_offsets(sample_s)[::ticks]:
                self.DeclarePeriodicUnrestrictedUpdateEvent(sample_s, offset, self.UpdateEstimates)
        else:
            self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.UpdateEstimates)

    def UpdateEstimates(self, context: Context, state: State) -> None:
        t = context.get_time()
        history = context.get_abstract_state(self._history_index).get_value()
        history = history.appended(t, self._pose_port.Eval(context), self._history_s)
        state.get_mutable_abstract_state(self._history_index).set_value(history)
        scan = self._scan_port.Eval(context)
        last = context.get_abstract_state(self._diagnostics_index).get_value()
        report = dc.replace(last, scan_age_s=t - last.seen_stamp)
        if not np.isfinite(scan.stamp) or scan.stamp == last.seen_stamp:
            state.get_mutable_abstract_state(self._diagnostics_index).set_value(report)
            return
        report = dc.replace(report, seen_stamp=scan.stamp, scan_age_s=t - scan.start)  # from its first beam
        if scan.refused:
            # The sensor sent something the door refused: it cannot vouch for anything now, as after an unhealthy
            # scan; the tracker is not touched, and the last trusted view is kept, flagged blind.
            blind = f"scan refused: {scan.refused}"
            report = dc.replace(report, refused_scans=last.refused_scans + 1, blind_reason=blind)
            state.get_mutable_abstract_state(self._estimates_index).set_value(self._last_view(context, blind))
            state.get_mutable_abstract_state(self._diagnostics_index).set_value(report)
            return
        if self._config.undistort and scan.time_increment != 0:
            pose, why = history.placed_sweep(scan, self._health.max_pose_extrapolation_s)  # one per beam
        else:
            pose, why = history.placed(scan.stamp, self._health.max_pose_extrapolation_s)
        if pose is None:
            report = dc.replace(report, unplaced_scans=last.unplaced_scans + 1, unplaced_reason=why)
            state.get_mutable_abstract_state(self._diagnostics_index).set_value(report)
            return
        tracker = copy.deepcopy(context.get_abstract_state(self._tracker_index).get_value())
        tracks = tracker.published()
        confirmed = ObstacleList(tracks.stamp, tuple(o for o in tracks.obstacles if o.confirmed))
        health = judge_scan(scan, pose, self._walls, confirmed, config=self._health)
        start = time.perf_counter()
        estimates = tracker.update(scan, pose, measured_noise=health.range_noise_m)
        if health.verdict == Verdict.UNHEALTHY:
            blind = f"LiDAR unhealthy: {health.reason}"
        elif health.verdict == Verdict.HEALTHY or health.valid_returns >= self._health.min_expected_beams:
            blind = ""
        else:
            blind = last.blind_reason  # nothing to judge by: a sensor caught failing stays caught
        report = dc.replace(
            report,
            scan_stamp=scan.stamp,
            health=health,
            blind_reason=blind,
            processing_time_s=time.perf_counter() - start,
            tracks=len(tracker.tracks),
            measurement_std_m=tracker.measurement_std,
            unhealthy_scans=last.unhealthy_scans + (health.verdict == Verdict.UNHEALTHY),
            unverifiable_scans=last.unverifiable_scans + (health.verdict == Verdict.UNVERIFIABLE),
        )
        state.get_mutable_abstract_state(self._tracker_index).set_value(tracker)
        if blind:
            # The tracker folds the scan in all the same, so a track that went dark (a false one too) is deleted in
            # time; the controller keeps the last trusted view meanwhile.
            estimates = self._last_view(context, blind)
        state.get_mutable_abstract_state(self._estimates_index).set_value(estimates)
        state.get_mutable_abstract_state(self._diagnostics_index).set_value(report)

    def _last_view(self, context: Context, blind_reason: str) -> ObstacleList:
        """The last trusted obstacle view, flagged with why the sensor cannot vouch for more now."""
        previous = context.get_abstract_state(self._estimates_index).get_value()
        return dc.replace(previous, blind_reason=blind_reason)
