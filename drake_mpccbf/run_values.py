"""A finished run as typed values: its summary (``RunSummary``, summary.json) and its result (``RunResult``:
the scenario, the recorded signals and the summary).

``runs.metrics.run_summary`` judges a run by ground truth into a ``RunSummary``; ``to_json`` gives the file's
keys in its order (non-finite numbers stay; ``runs.folder.write_json`` writes them as null). ``from_json``
reads a written file back, its nulls as None (docs/guide/run-folder.md lists every key). The figures
(``visualization``), the recorder and the run folder (``runs``) all take these values, so they sit below both.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Mapping

import numpy as np

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.port_values import LaserScan


@dc.dataclass(frozen=True)
class PoseError:
    """The absolute components of a pose error: |x|, |y| [m] and |theta| [rad], the heading wrapped."""

    x: float
    y: float
    theta: float

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True)
class SolveTimes:
    """The controller's solve time per sample, wall clock [ms]: median, p95 and max (NaN without a solve)."""

    median: float
    p95: float
    max: float

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True)
class StepTimes:
    """The robot computer's work per control period, wall clock [ms]: median, p99 and max (NaN for none).

    One period's work: the controller's sample (the planner, the solve, the check, a fallback) and the estimator's
    updates until the next sample (``runs.metrics.step_work_s``)."""

    median: float
    p99: float
    max: float

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True)
class ScanTimes:
    """The estimator's time per scan, wall clock [ms]: median and p95."""

    median: float
    p95: float

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class OdometrySummary:
    """What a drifting odometry told the robot, beside the truth."""

    reached: bool  # the goal reached by the odometry
    final_error: PoseError  # the odometry's pose against the goal at the stop
    final_drift_m: float  # position of the odometry from the true pose at the stop [m]
    max_drift_m: float  # the largest of those over the run [m]
    final_heading_drift_rad: float  # heading of the odometry from the true heading at the stop [rad]

    def to_json(self) -> dict:
        return dc.asdict(self)

    @classmethod
    def from_json(cls, data: Mapping) -> OdometrySummary:
        return cls(**{**data, "final_error": PoseError(**data["final_error"])})


@dc.dataclass(frozen=True, kw_only=True)
class EstimatorAccuracy:
    """The LiDAR estimates against the true obstacles, each matched per scan to the nearest confirmed track
    within the gate, errors counted from the settling time after its first match; and the time per scan."""

    position_rmse_m: float | None  # None: no estimate matched after settling
    radius_error_m: float | None  # RMS of the estimated radius less the true one [m]
    velocity_rmse_mps: float | None
    samples: int  # matched estimates the errors are taken over
    detection_rate: float | None  # of the scans after each obstacle's first match, the share that matched it
    false_track_scans: int  # confirmed tracks that matched no true obstacle, counted per scan
    first_detection_s: tuple[float | None, ...]  # per true obstacle, when first matched [s]; None: never
    time_per_scan_ms: ScanTimes

    def to_json(self) -> dict:
        return {**dc.asdict(self), "first_detection_s": list(self.first_detection_s)}

    @classmethod
    def from_json(cls, data: Mapping) -> EstimatorAccuracy:
        return cls(
            **{
                **data,
                "first_detection_s": tuple(data["first_detection_s"]),
                "time_per_scan_ms": ScanTimes(**data["time_per_scan_ms"]),
            }
        )


@dc.dataclass(frozen=True, kw_only=True)
class SensorSummary:
    """What the LiDAR's health was over the run (docs/design/sensor-health.md)."""

    scans_judged: int
    healthy_scans: int
    unhealthy_scans: int
    unverifiable_scans: int  # nothing the sensor should have seen: neither healthy nor unhealthy
    unplaced_scans: int  # scans the pose history could not place
    last_unplaced_reason: str
    returned_fraction_median: float | None  # median share of the expected beams that returned
    range_noise_median_m: float | None  # median range noise about the walls [m]; None without walls
    warning: str  # non-empty when scans could not be judged
    max_scan_age_s: float  # the oldest scan the controller ran on [s]
    max_estimate_age_s: float  # the oldest obstacle estimate the controller ran on [s]

    def to_json(self) -> dict:
        return dc.asdict(self)

    @classmethod
    def from_json(cls, data: Mapping) -> SensorSummary:
        return cls(**data)


@dc.dataclass(frozen=True, kw_only=True)
class RunSummary:
    """A run judged by ground truth: the true pose against the true obstacles (``runs.metrics.run_summary``)."""

    scenario: str  # the run's name
    perception: str  # "oracle" or "lidar"
    lidar_fault_injection: bool  # a sensor worse than the checks accept, simulated on purpose
    reached: bool  # ||z - z_goal|| < goal_tolerance at the stop, by ground truth
    time_to_goal_s: float | None  # None: not reached
    final_error: PoseError
    final_error_norm: float
    goal_tolerance: float
    min_h: float | None  # the smallest h over every sample and obstacle [m^2]; None without obstacles
    min_clearance_m: float | None  # the smallest distance to a keep-out circle [m], negative inside
    min_body_gap_m: float | None  # the smallest gap between the footprint circle and an obstacle [m]
    collided: bool  # min_body_gap_m < 0
    keep_out_entries_by_own_motion: int  # steps whose own move ended deeper inside (runs.metrics.own_motion_violations)
    moves_toward_obstacle_inside_keep_out: int
    stop_reason: str
    fallback_steps: int
    blind_steps: int
    blind_reasons: Mapping[str, int]  # blind samples by the kind of reason (its text before the first colon)
    steps: int  # controller samples
    max_abs_v: float  # [m/s]
    max_abs_omega: float  # [rad/s]
    plant: str  # the simulated plant's model
    robot_profile: str  # the robot the scenario drives (config/robots.yaml): ideal or burger
    mismatch_study: bool  # the controller was let model another robot than the plant
    commands_outside_wheel_limits: int  # commands a real Burger would not apply as sent
    min_dcbf_margin: float | None  # the smallest DCBF residual of a command sent; None for a run of one sample
    solve_time_ms: SolveTimes
    step_time_ms: StepTimes  # every period
    step_time_after_first_ms: StepTimes  # every period after the first solving one, which pays for first use
    solver: str
    horizon: int
    odometry: OdometrySummary | None  # only when the plant's odometry drifts
    estimator: EstimatorAccuracy | None  # only with the LiDAR
    sensor: SensorSummary | None  # only with the LiDAR
    beyond_tables_steps: int  # steps with an obstacle faster than the viability kernel tables' top speed
    # Steps whose solve IPOPT stopped at its CPU cap (controller.max_solve_time_s): from the first one on, the run
    # depends on the machine's speed, not on its inputs alone.
    time_capped_steps: int

    @property
    def arrived(self) -> bool:
        """Whether the robot reached the goal as far as it can know: by its odometry when that drifts, else by
        ground truth (``reached``)."""
        return self.odometry.reached if self.odometry is not None else self.reached

    def to_json(self) -> dict:
        """The summary.json mapping: every key in the file's order, a block that is None left out."""
        data = {}
        for field in dc.fields(self):
            value = getattr(self, field.name)
            if value is None and field.name in _BLOCKS:
                continue
            data[field.name] = value.to_json() if hasattr(value, "to_json") else value
        data["blind_reasons"] = dict(self.blind_reasons)
        return data

    @classmethod
    def from_json(cls, data: Mapping) -> RunSummary:
        """The summary of a summary.json mapping (its nulls as None); keys beyond the summary's are ignored."""
        fields = {field.name: data[field.name] for field in dc.fields(cls) if field.name not in _BLOCKS}
        fields["final_error"] = PoseError(**data["final_error"])
        fields["solve_time_ms"] = SolveTimes(**data["solve_time_ms"])
        for name in ("step_time_ms", "step_time_after_first_ms"):
            fields[name] = StepTimes(**data[name])
        for name, block in _BLOCKS.items():
            fields[name] = block.from_json(data[name]) if name in data else None
        return cls(**fields)


# The blocks left out of summary.json when absent.
_BLOCKS = {"odometry": OdometrySummary, "estimator": EstimatorAccuracy, "sensor": SensorSummary}


@dc.dataclass
class RunResult:
    """A finished run: its logged signals (see ``signals``) and its summary."""

    scenario: Scenario
    signals: dict[str, np.ndarray]
    summary: RunSummary

    def scans(self) -> list[LaserScan]:
        """The sweeps of the run, rebuilt from its ``scan_*`` signals (empty without the LiDAR)."""
        s, lidar = self.signals, self.scenario.lidar
        return [
            LaserScan(
                stamp=float(stamp),
                angle_min=float(s["scan_angle_min"][i]),
                angle_increment=float(s["scan_angle_increment"][i]),
                ranges=s["scan_ranges"][i, : s["scan_beams"][i]],
                range_min=lidar.range_min,
                range_max=lidar.range_max,
                scan_time=lidar.period,
                time_increment=float(s["scan_time_increment"][i]) if "scan_time_increment" in s else 0.0,
            )
            for i, stamp in enumerate(s.get("scan_stamp", []))
        ]
