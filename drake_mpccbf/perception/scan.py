"""The scan value on the ``scan`` ports, shaped like sensor_msgs/LaserScan."""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf.scenario import LidarConfig
from drake_mpccbf.values import SharedValue


@dc.dataclass(frozen=True)
class LaserScan(SharedValue):
    """One LiDAR sweep in the sensor frame (x forward, angles counter-clockwise).

    Attributes:
      stamp: acquisition time [s] (the whole sweep is taken at this instant).
      angle_min: angle of ranges[0] [rad].
      angle_increment: angle between beams [rad].
      ranges: range per beam, shape (B,) [m]; NaN where there is no return.
      range_min, range_max: the valid range interval [m].
      scan_time: time between sweeps [s].
    """

    stamp: float = 0.0
    angle_min: float = 0.0
    angle_increment: float = 0.0
    ranges: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    range_min: float = 0.16
    range_max: float = 8.0
    scan_time: float = 0.2

    @property
    def angle_max(self) -> float:
        """Angle of the last beam [rad]."""
        return self.angle_min + self.angle_increment * max(len(self.ranges) - 1, 0)

    def angles(self) -> np.ndarray:
        """Beam angles, shape (B,) [rad]."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


def scans_from_signals(signals: dict[str, np.ndarray], lidar: LidarConfig) -> list[LaserScan]:
    """The sweeps of a logged run, rebuilt from its ``scan_*`` signals (empty without the LiDAR)."""
    return [
        LaserScan(
            stamp=float(stamp),
            angle_min=float(signals["scan_angle_min"][i]),
            angle_increment=float(signals["scan_angle_increment"][i]),
            ranges=signals["scan_ranges"][i, : signals["scan_beams"][i]],
            range_min=lidar.range_min,
            range_max=lidar.range_max,
            scan_time=lidar.period,
        )
        for i, stamp in enumerate(signals.get("scan_stamp", []))
    ]
