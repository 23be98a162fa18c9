"""A short history of time-stamped poses: the pose at a scan's time, or at each beam of a sweep (a tf lookup's
role on the robot), for the estimator, the live view and the replay."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf.port_values import LaserScan, SharedValue
from drake_mpccbf.robot.kinematics import wrap_angle


@dc.dataclass(frozen=True)
class PoseHistory(SharedValue):
    """Time-stamped poses: times (H,) [s], poses (H, 3)."""

    times: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    poses: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))

    def appended(self, t: float, pose: np.ndarray, keep_s: float) -> PoseHistory:
        keep = self.times >= t - keep_s
        return PoseHistory(np.append(self.times[keep], t), np.vstack([self.poses[keep], pose]))

    def placed(self, t: float, max_extrapolation_s: float) -> tuple[np.ndarray | None, str]:
        """The pose at t, extrapolated at most ``max_extrapolation_s`` past the newest sample; else None and why."""
        pose = self.pose_at(t)
        if pose is not None:
            return pose, ""
        if len(self.times) == 0:
            return None, "no pose recorded yet"
        if t < self.times[0]:
            return None, f"scan at {t:.3f} s is older than the pose history (from {self.times[0]:.3f} s)"
        lead = t - self.times[-1]
        if lead > max_extrapolation_s + 1e-9:  # sample times are sums of float periods
            return None, f"scan at {t:.3f} s is {lead:.3f} s newer than the newest pose (> {max_extrapolation_s} s)"
        if len(self.times) == 1:
            return self.poses[-1].copy(), ""
        z0, z1 = self.poses[-2], self.poses[-1]
        rate = (z1 - z0) / (self.times[-1] - self.times[-2])
        rate[2] = wrap_angle(z1[2] - z0[2]) / (self.times[-1] - self.times[-2])
        return z1 + lead * rate, ""

    def placed_sweep(self, scan: LaserScan, max_extrapolation_s: float) -> tuple[np.ndarray | None, str]:
        """The pose at each beam of ``scan`` (B, 3), interpolated as ``placed`` places its first and last beam;
        else None and why."""
        first, why = self.placed(scan.start, max_extrapolation_s)
        last, why_last = self.placed(scan.end, max_extrapolation_s)
        if first is None or last is None:
            return None, why or why_last
        times, poses = self.times, self.poses
        if scan.end > times[-1]:
            times, poses = np.append(times, scan.end), np.vstack([poses, last])
        heading = np.unwrap(poses[:, 2])
        beams = scan.beam_times()
        return np.column_stack(
            [np.interp(beams, times, poses[:, i]) for i in (0, 1)] + [np.interp(beams, times, heading)]
        ), ""

    def pose_at(self, t: float, *, tolerance_s: float = 1e-9) -> np.ndarray | None:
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
