"""Safety and performance metrics of a logged run, against the true obstacles, and its summary."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drake_mpccbf.barriers import clearance, keep_out_barrier
from drake_mpccbf.config.schema import ObstacleConfig, Scenario
from drake_mpccbf.controller_values import Mode
from drake_mpccbf.port_values import Verdict
from drake_mpccbf.robot.kinematics import FOOTPRINT_RADIUS_M, pose_error
from drake_mpccbf.robot.model import within_wheel_limits
from drake_mpccbf.run_values import (
    EstimatorAccuracy,
    OdometrySummary,
    PoseError,
    RunSummary,
    ScanTimes,
    SensorSummary,
    SolveTimes,
    StepTimes,
)
from drake_mpccbf.truth import true_obstacles


def barrier_history(pose: np.ndarray, obstacles_true: np.ndarray) -> np.ndarray:
    """h at every sample and obstacle: pose (K, 3), obstacles_true (K, M, 3) [x, y, keep-out r] -> (K, M)."""
    return keep_out_barrier(pose[:, None, :2], obstacles_true[..., :2], obstacles_true[..., 2])


def clearance_history(pose: np.ndarray, obstacles_true: np.ndarray) -> np.ndarray:
    """Distance [m] to every keep-out circle, (K, M); negative inside."""
    return clearance(pose[:, None, :2], obstacles_true[..., :2], obstacles_true[..., 2])


def body_gap_history(pose: np.ndarray, centres: np.ndarray, obstacle_radii: np.ndarray) -> np.ndarray:
    """Gap [m] between the robot's footprint circle and every obstacle, (K, M); negative: they touch.

    pose (K, 3), centres (K, M, 2), obstacle_radii r_obs (M,) [m].
    """
    return clearance(pose[:, None, :2], centres, np.asarray(obstacle_radii) + FOOTPRINT_RADIUS_M)


def own_motion_violations(pose: np.ndarray, obstacles_true: np.ndarray, *, tolerance: float = 1e-6) -> tuple[int, int]:
    """Steps at which the robot's own motion, not the obstacles', broke a keep-out circle, by ground truth.

    At step k the obstacles are held where they are at t_k, so only the robot's move from p_k to p_{k+1}
    counts. A moving obstacle that walks into a robot standing still counts in neither number.

    Args:
        pose: (K, 3) the true poses.
        obstacles_true: (K, M, 3) [x, y, keep-out r] of each true obstacle.
        tolerance: [m^2] absorbs rounding.

    Returns:
        The keep-out entries by own motion, h(p_{k+1}) < min(0, h(p_k)) (the move ends inside, deeper than it
        began), and the moves toward an obstacle inside its keep-out, h(p_k) < 0 and the move has a component
        toward the centre.
    """
    p0, p1 = pose[:-1, None, :2], pose[1:, None, :2]
    centres, radii = obstacles_true[:-1, :, :2], obstacles_true[:-1, :, 2]
    h0, h1 = keep_out_barrier(p0, centres, radii), keep_out_barrier(p1, centres, radii)
    entries = (h1 < np.minimum(0.0, h0) - tolerance).any(axis=1)
    toward = np.einsum("kmd,kmd->km", np.broadcast_to(p1 - p0, centres.shape), centres - p0) > tolerance
    return int(entries.sum()), int(((h0 < 0) & toward).any(axis=1).sum())


def reason_counts(reasons: Iterable[str]) -> dict[str, int]:
    """How many samples each kind of reason covers: a reason's kind is its text before the first colon."""
    kinds, counts = np.unique([str(reason).split(":")[0] for reason in reasons], return_counts=True)
    return {str(kind): int(count) for kind, count in zip(kinds, counts, strict=True)}


def step_work_s(signals: dict[str, np.ndarray]) -> np.ndarray:
    """The robot computer's work in each control period [s], shape (K,): the controller's sample at t_k (the
    planner, the solve, the check, a fallback) and the estimator's updates of the estimates stamped in
    [t_k, t_k + dt). An update runs when its scan arrives, within a period of its stamp: this is what each period
    holds, to within that. NaN where the controller did not sample (the run's last row)."""
    work = np.array(signals["step_time_s"], dtype=float)
    if "estimate_stamp" in signals and len(work) > 1:
        t = signals["t"]
        period = np.searchsorted(t, signals["estimate_stamp"] + 1e-9, side="right") - 1  # t_k <= stamp < t_k+1
        inside = (period >= 0) & (period < len(work))
        np.add.at(work, period[inside], np.nan_to_num(signals["estimator_time_s"][inside]))
    return work


def after_first_solve(signals: dict[str, np.ndarray]) -> int:
    """The row after the first that solved (the first with a solve time: it pays for what is compiled or loaded on
    first use); the number of rows if none did."""
    solved = np.flatnonzero(np.isfinite(signals["solve_time_s"]))
    return int(solved[0]) + 1 if len(solved) else len(signals["solve_time_s"])


def step_times(signals: dict[str, np.ndarray]) -> tuple[StepTimes, StepTimes]:
    """``StepTimes`` of ``step_work_s`` over every period, and over those ``after_first_solve``."""
    work = step_work_s(signals)
    after = work[after_first_solve(signals) :]
    return StepTimes(*percentiles_ms(work, tail=99)), StepTimes(*percentiles_ms(after, tail=99))


def percentiles_ms(seconds: np.ndarray, *, tail: int = 95) -> tuple[float, float, float]:
    """The median, p``tail`` and max [ms] of durations (n,) [s], non-finite ones left out; NaN for none."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return float("nan"), float("nan"), float("nan")
    return float(np.median(ms)), float(np.percentile(ms, tail)), float(ms.max())


ESTIMATE_FIELDS = ("x", "y", "radius", "vx", "vy", "position_std", "confirmed")  # last axis of ``estimates``


def path_deviation(t: np.ndarray, xy: np.ndarray, t_reference: np.ndarray, xy_reference: np.ndarray) -> np.ndarray:
    """The distance [m] (n,) of each position ``xy`` (n, 2) at times ``t`` (n,) [s] from the reference path's
    position at the same time, linear between its samples ``xy_reference`` (m, 2) at ``t_reference`` (m,),
    ascending. Raises ValueError for a time outside the reference's span."""
    t, t_reference = np.asarray(t, dtype=float), np.asarray(t_reference, dtype=float)
    if len(t) and (t.min() < t_reference[0] - 1e-9 or t.max() > t_reference[-1] + 1e-9):
        raise ValueError(
            f"times [{t.min():.3f}, {t.max():.3f}] s leave the reference's "
            f"[{t_reference[0]:.3f}, {t_reference[-1]:.3f}] s"
        )
    reference = np.stack([np.interp(t, t_reference, np.asarray(xy_reference)[:, i]) for i in range(2)], axis=-1)
    return np.linalg.norm(np.asarray(xy, dtype=float)[:, :2] - reference, axis=-1)


def estimator_accuracy(
    stamps: np.ndarray,
    estimates: np.ndarray,
    configs: list[ObstacleConfig],
    processing_s: np.ndarray,
    *,
    settle_s: float = 1.0,
    gate_m: float = 0.5,
) -> EstimatorAccuracy:
    """The estimates against the true obstacles, and the estimator's time per scan.

    Each true obstacle is matched, per scan, to the nearest confirmed track within ``gate_m``; errors count
    from ``settle_s`` after its first match.

    Args:
        stamps: (E,) the estimates' stamps [s].
        estimates: (E, T, 7) tracks per estimate, ``ESTIMATE_FIELDS`` on the last axis, NaN-padded.
        configs: the scenario's obstacles (the truth).
        processing_s: (E,) the estimator's time for each [s].
        settle_s: [s] after an obstacle's first match, before its errors count.
        gate_m: [m] the farthest a track matches a true obstacle.

    Returns:
        RMS errors, the detection rate after the first match, the confirmed track-scans matched to no true
        obstacle, and the time per scan.
    """
    position, radius, velocity = [], [], []
    first_match = np.full(len(configs), np.nan)
    expected = np.zeros(len(configs))
    matched = np.zeros(len(configs))
    false_tracks = 0
    for stamp, frame in zip(stamps, estimates, strict=True):
        tracks = frame[np.isfinite(frame[:, 0]) & (frame[:, 6] > 0.5)]
        truth = true_obstacles(configs, float(stamp))
        used = np.zeros(len(tracks), dtype=bool)
        for j, obstacle in enumerate(truth.obstacles):
            if len(tracks) == 0:
                distance = np.zeros(0)
            else:
                distance = np.linalg.norm(tracks[:, :2] - obstacle.p_WO, axis=1)
            if np.isfinite(first_match[j]):
                expected[j] += 1
            if distance.size == 0 or distance.min() > gate_m:
                continue
            best = int(np.argmin(distance))
            used[best] = True
            if np.isnan(first_match[j]):
                first_match[j] = stamp
                expected[j] += 1
            matched[j] += 1
            if stamp - first_match[j] >= settle_s:
                position.append(distance[best])
                radius.append(tracks[best, 2] - obstacle.radius)
                velocity.append(np.linalg.norm(tracks[best, 3:5] - obstacle.v_WO))
        false_tracks += int((~used).sum())

    def rms(values):
        return float(np.sqrt(np.mean(np.square(values)))) if values else None

    median, p95, _ = percentiles_ms(processing_s)
    return EstimatorAccuracy(
        position_rmse_m=rms(position),
        radius_error_m=rms(radius),
        velocity_rmse_mps=rms(velocity),
        samples=len(position),
        detection_rate=float(matched.sum() / expected.sum()) if expected.sum() else None,
        false_track_scans=false_tracks,
        first_detection_s=tuple(None if np.isnan(t) else float(t) for t in first_match),
        time_per_scan_ms=ScanTimes(median=median, p95=p95),
    )


def sensor_summary(signals: dict, reports: dict, ages: dict) -> SensorSummary:
    """What the LiDAR's health was over the run (see perception/health.py).

    Args:
        signals: the run's signals with its ``health_*`` ones (``runs.recorder``).
        reports: the estimator's diagnostics by scan stamp [s].
        ages: "scan" and "estimate": the ages [s] of the scans and estimates the controller ran on.
    """
    verdicts = signals.get("health_verdict", np.zeros(0, dtype=str))
    expected = signals.get("health_expected_beams", np.zeros(0))
    judged = expected > 0
    fraction = signals["health_returned_beams"][judged] / expected[judged] if judged.any() else np.zeros(0)
    last = reports[max(reports)] if reports else None
    unverifiable = int(np.sum(verdicts == Verdict.UNVERIFIABLE))
    noise = signals.get("health_range_noise_m", np.zeros(0))
    return SensorSummary(
        scans_judged=len(verdicts),
        healthy_scans=int(np.sum(verdicts == Verdict.HEALTHY)),
        unhealthy_scans=int(np.sum(verdicts == Verdict.UNHEALTHY)),
        unverifiable_scans=unverifiable,
        unplaced_scans=last.unplaced_scans if last else 0,
        last_unplaced_reason=last.unplaced_reason if last else "",
        returned_fraction_median=float(np.median(fraction)) if fraction.size else None,
        range_noise_median_m=float(np.nanmedian(noise)) if np.isfinite(noise).any() else None,
        warning=(
            f"{unverifiable} of {len(verdicts)} scans could not be judged: nothing the "
            "sensor should see (no walls in range, nothing confirmed), so a dead LiDAR would look like this "
            "empty world (docs/design/sensor-health.md)"
            if unverifiable
            else ""
        ),
        max_scan_age_s=float(np.nanmax(ages["scan"])),
        max_estimate_age_s=float(np.nanmax(ages["estimate"])),
    )


def run_summary(
    scenario: Scenario,
    name: str,
    signals: dict[str, np.ndarray],
    *,
    sensor: SensorSummary | None = None,
    beyond_tables_steps: int = 0,
    time_capped_steps: int = 0,
) -> RunSummary:
    """The summary of a run from its signals (``runs.recorder``), judged by ground truth.

    Args:
        scenario: the scenario that ran.
        name: the run's name.
        signals: the run's signals.
        sensor: the LiDAR's health over the run (``sensor_summary``); None without the LiDAR.
        beyond_tables_steps: steps at which an obstacle was beyond the viability kernel's tables.
        time_capped_steps: steps whose solve IPOPT stopped at its CPU cap (``mpc.problem.CPU_TIME_CAP``).
    """
    t, pose, command = signals["t"], signals["pose"], signals["command"]
    error = pose_error(pose[-1], scenario.goal.as_array())
    reached = bool(np.linalg.norm(error) < scenario.goal_tolerance)
    h = signals["h_true"]
    gaps = clearance_history(pose, signals["obstacles_true"])
    body_gap = body_gap_history(pose, signals["obstacles_true"][..., :2], [o.radius for o in scenario.obstacles])
    odometry = odometry_summary(scenario, signals) if "odometry" in signals else None
    entries, toward = own_motion_violations(pose, signals["obstacles_true"])
    estimator = None
    if "estimates" in signals:
        estimator = estimator_accuracy(
            signals["estimate_stamp"], signals["estimates"], scenario.obstacles, signals["estimator_time_s"]
        )
    step_time, step_time_after_first = step_times(signals)
    return RunSummary(
        scenario=name,
        perception=scenario.perception,
        lidar_fault_injection=scenario.perception == "lidar" and scenario.lidar.fault_injection,
        reached=reached,
        time_to_goal_s=float(t[-1]) if reached else None,
        final_error=_error_components(error),
        final_error_norm=float(np.linalg.norm(error)),
        goal_tolerance=scenario.goal_tolerance,
        min_h=float(h.min()) if h.size else None,
        min_clearance_m=float(gaps.min()) if gaps.size else None,
        min_body_gap_m=float(body_gap.min()) if body_gap.size else None,
        collided=bool(body_gap.size and body_gap.min() < 0),
        keep_out_entries_by_own_motion=entries,
        moves_toward_obstacle_inside_keep_out=toward,
        stop_reason=stop_reason(scenario, signals, reached, odometry=odometry),
        fallback_steps=int(signals["fallback"].sum()),
        blind_steps=int(np.sum(signals["mode"] == Mode.BLIND)),
        blind_reasons=reason_counts(signals["reason"][signals["mode"] == Mode.BLIND]),
        steps=int(len(t) - 1),
        max_abs_v=float(np.abs(command[:, 0]).max()),
        max_abs_omega=float(np.abs(command[:, 1]).max()),
        plant=scenario.plant.model,
        robot_profile=scenario.robot_profile,
        mismatch_study=scenario.mismatch_study,
        # What the real Burger would not apply as sent (model.within_wheel_limits), whatever the plant simulated.
        commands_outside_wheel_limits=int(np.sum(~within_wheel_limits(command, scenario.plant))),
        min_dcbf_margin=float(np.nanmin(signals["dcbf_margin"])) if len(t) > 1 else None,
        solve_time_ms=SolveTimes(*percentiles_ms(signals["solve_time_s"])),
        step_time_ms=step_time,
        step_time_after_first_ms=step_time_after_first,
        solver=scenario.controller.solver,
        horizon=scenario.controller.horizon,
        odometry=odometry,
        estimator=estimator,
        sensor=sensor,
        beyond_tables_steps=beyond_tables_steps,
        time_capped_steps=time_capped_steps,
    )


def _error_components(error: np.ndarray) -> PoseError:
    return PoseError(float(abs(error[0])), float(abs(error[1])), float(abs(error[2])))


def odometry_summary(scenario: Scenario, signals: dict[str, np.ndarray]) -> OdometrySummary:
    """What the robot believed (its odometry) beside the truth: the final error by odometry, whether it believed
    it reached the goal, and how far the odometry had drifted from the true pose (position [m], heading [rad])."""
    odometry, pose = signals["odometry"], signals["pose"]
    error = pose_error(odometry[-1], scenario.goal.as_array())
    drift = np.linalg.norm(odometry[:, :2] - pose[:, :2], axis=1)
    heading = np.abs(np.angle(np.exp(1j * (odometry[:, 2] - pose[:, 2]))))
    return OdometrySummary(
        reached=bool(np.linalg.norm(error) < scenario.goal_tolerance),
        final_error=_error_components(error),
        final_drift_m=float(drift[-1]),
        max_drift_m=float(drift.max()),
        final_heading_drift_rad=float(heading[-1]),
    )


def stop_reason(
    scenario: Scenario, signals: dict[str, np.ndarray], reached: bool, *, odometry: OdometrySummary | None = None
) -> str:
    """Why the run ended: the goal, the goal by the robot's odometry (``odometry_summary``; the truth missed it),
    or the time limit and what the robot was doing then."""
    if reached:
        return "goal reached"
    if odometry is not None and odometry.reached:
        truth = pose_error(signals["pose"][-1], scenario.goal.as_array())
        return f"goal reached by odometry ({np.hypot(*truth[:2]):.3f} m from the goal by ground truth)"
    mode, reason, t = signals["mode"], signals["reason"], signals["t"]
    why = f"time limit ({scenario.time_limit_s:g} s)"
    last = int(np.flatnonzero(mode != "")[-1]) if (mode != "").any() else None
    if last is None:
        return why
    if mode[last] in (Mode.BLIND, Mode.WAITING):
        since = last
        while since > 0 and mode[since - 1] == mode[last]:
            since -= 1
        what = "blind" if mode[last] == Mode.BLIND else "waiting for a first obstacle estimate"
        why += f": {what} since {t[since]:.1f} s"
        if reason[last]:
            why += f" ({reason[last]})"
    return why
