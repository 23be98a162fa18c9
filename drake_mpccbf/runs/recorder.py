"""One recorder of a running closed loop, shared by ``simulate`` and ``hil``.

A Simulator monitor calls ``LoopRecorder.record`` after every step. Steps
end at every event time, before that instant's updates: at the samples t_k,
where the recorder takes the pose z_k and the diagnostics of t_{k-1}
(commands are matched to samples by the diagnostics' own time stamps), and
between them where the turtlebot3 plant, a sweeping LiDAR or the estimator
tick, where it takes only the scans and the estimator's reports. The true obstacles are the scenario's, moved on the
Diagram's clock (in a HIL run against the emulator, that is the truth).
``LoopRecorder.result`` turns the samples into the run's signals and its
summary (``runs.metrics.run_summary``). While the loop runs inside
``LoopRecorder.counting_beyond_tables``, the viability kernel's
``BeyondTablesWarning`` is not shown at every query but counted per sample
(the summary's ``beyond_tables_steps``), for the run to say once.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator

import numpy as np
from pydrake.systems.framework import Context, LeafSystem, OutputPort

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.controller_values import ControllerDiagnostics, Mode
from drake_mpccbf.mpc.problem import CPU_TIME_CAP
from drake_mpccbf.port_values import ObstacleList
from drake_mpccbf.run_values import RunResult
from drake_mpccbf.runs.metrics import ESTIMATE_FIELDS, barrier_history, run_summary, sensor_summary
from drake_mpccbf.truth import true_obstacles


class LoopRecorder:
    """Samples the pose, the controller's decisions and (with a scan) scans, estimates and sensor health.

    ``pose`` is the port the run is judged by (the robot's true pose; the hardware adapter's odometry in a HIL
    run), ``odometry`` (optional) the pose the autonomy reads when that differs (a simulated robot's odometry),
    ``velocity`` (optional) the robot's body velocity (a simulated turtlebot3's wheel speeds: /odom's twist),
    ``scan`` the scan it reads; ``controller`` and ``estimator`` the systems ``diagram.add_autonomy`` added
    (``estimator`` None without a scan).
    """

    def __init__(
        self,
        scenario: Scenario,
        pose: OutputPort,
        controller: LeafSystem,
        *,
        scan: OutputPort | None = None,
        estimator: LeafSystem | None = None,
        odometry: OutputPort | None = None,
        velocity: OutputPort | None = None,
    ):
        self.scenario = scenario
        self._ports = {"pose": pose, "diagnostics": controller.GetOutputPort("diagnostics")}
        for name, port in (("odometry", odometry), ("velocity", velocity)):
            if port is not None:
                self._ports[name] = port
        self._by_sample: dict[str, dict[int, np.ndarray]] = {"odometry": {}, "velocity": {}}
        if scan is not None:
            self._ports |= {
                "scan": scan,
                "report": estimator.GetOutputPort("diagnostics"),
                "estimate": estimator.GetOutputPort("obstacles_W"),
            }
        self._contexts: dict[str, Context] = {}
        self._samples: list[tuple[float, np.ndarray, ObstacleList]] = []
        self._diagnostics: dict[int, ControllerDiagnostics] = {}
        self._scans: dict[float, tuple[object, float]] = {}  # stamp -> (scan, when it came onto the port)
        self._previous_t: float | None = None
        self._estimates: dict[float, tuple[object, object]] = {}
        self._reports: dict[float, object] = {}  # the estimator's diagnostics after each judged scan
        self._ages = {"scan": [0.0], "estimate": [0.0]}  # the oldest scan and estimate the loop ran on [s]
        self._step = 0  # the sample whose updates run now: the last one recorded
        self._beyond_tables: set[int] = set()  # samples at which an obstacle was beyond the kernel tables
        self._beyond_tables_text = ""  # the kernel's first warning

    def _eval(self, name: str, root: Context):
        if name not in self._contexts:
            self._contexts[name] = self._ports[name].get_system().GetMyContextFromRoot(root)
        return self._ports[name].Eval(self._contexts[name])

    def record(self, root: Context) -> tuple[np.ndarray, ControllerDiagnostics] | None:
        """Record the loop at the root context's time: the scans and the estimator's reports at every call, the
        pose, the signals and the decision at the controller's samples. At a sample, returns the pose (3,) the
        robot knows (the odometry, when recorded) and the latest decision; between samples, None."""
        t, dt = root.get_time(), self.scenario.controller.dt
        # A step ends before its instant's updates: a scan first seen now came at the previous call's updates.
        previous, self._previous_t = self._previous_t, t
        if "scan" in self._ports:
            scan = self._eval("scan", root)
            if np.isfinite(scan.stamp):
                self._scans.setdefault(scan.stamp, (scan, t if previous is None else previous))
            report, estimate = self._eval("report", root), self._eval("estimate", root)
            if np.isfinite(report.scan_stamp):
                self._reports[report.scan_stamp] = report
                if not report.blind_reason:  # a fresh view, not the last trusted one held while blind
                    self._estimates[report.scan_stamp] = (estimate, report)
        if abs(t / dt - round(t / dt)) > 1e-9:
            return None
        self._step = round(t / dt)
        pose = np.array(self._eval("pose", root), dtype=float)
        self._samples.append((t, pose, true_obstacles(self.scenario.obstacles, t)))
        for name, samples in self._by_sample.items():
            if name in self._ports:
                samples[round(t / dt)] = np.array(self._eval(name, root), dtype=float)
        known = self._by_sample["odometry"].get(round(t / dt), pose)
        latest = self._eval("diagnostics", root)
        if latest.mode != Mode.IDLE:
            self._diagnostics[round(latest.time / dt)] = latest
        if "scan" in self._ports and np.isfinite(report.scan_stamp):  # what the controller ran on
            self._ages["scan"].append(report.scan_age_s)
            self._ages["estimate"].append(t - estimate.stamp)
        return known, latest

    def result(self, *, name: str = "") -> RunResult:
        """The run so far: its signals and summary."""
        signals = _signals(self.scenario, self._samples, self._diagnostics)
        for signal, samples in self._by_sample.items():
            if samples:
                signals[signal] = np.array([samples[round(t / self.scenario.controller.dt)] for t in signals["t"]])
        signals.update(_perception_signals(self._scans, self._estimates))
        signals.update(_health_signals(self._reports))
        sensor = sensor_summary(signals, self._reports, self._ages) if "scan" in self._ports else None
        capped = sum(d.solver_status == CPU_TIME_CAP for d in self._diagnostics.values())
        summary = run_summary(
            self.scenario,
            name,
            signals,
            sensor=sensor,
            beyond_tables_steps=len(self._beyond_tables),
            time_capped_steps=capped,
        )
        return RunResult(self.scenario, signals, summary)

    @contextlib.contextmanager
    def counting_beyond_tables(self) -> Iterator[None]:
        """Run the loop inside this: a ``BeyondTablesWarning`` is then not shown but counts the sample being
        decided (the summary's ``beyond_tables_steps``); ``beyond_tables_warning`` is the run's one line for it.
        Other warnings are shown as usual."""
        from drake_mpccbf.viability.kernel import BeyondTablesWarning

        with warnings.catch_warnings():
            warnings.simplefilter("always", BeyondTablesWarning)  # each one reaches the hook, not one per place
            show = warnings.showwarning

            def count(message, category, *where):  # where: showwarning's filename, lineno, file and line
                if issubclass(category, BeyondTablesWarning):
                    self._beyond_tables.add(self._step)
                    self._beyond_tables_text = self._beyond_tables_text or str(message)
                else:
                    show(message, category, *where)

            warnings.showwarning = count
            yield

    def beyond_tables_warning(self, *, name: str = "") -> str:
        """The run's one line about the samples at which an obstacle was beyond the kernel tables; '' if none."""
        if not self._beyond_tables:
            return ""
        steps = len({round(t / self.scenario.controller.dt) for t, _, _ in self._samples}) - 1  # as the summary's
        return (
            f"{name or self.scenario.description}: an obstacle was beyond the kernel tables at "
            f"{len(self._beyond_tables)} of {steps} steps (summary.json: beyond_tables_steps): "
            f"{self._beyond_tables_text}"
        )


def _health_signals(reports: dict) -> dict[str, np.ndarray]:
    """Per judged scan (H,): its stamp, verdict, beams that should return and did, wall range noise [m]."""
    if not reports:
        return {}
    ordered = [reports[k] for k in sorted(reports)]
    return {
        "health_stamp": np.array([r.scan_stamp for r in ordered]),
        "health_verdict": np.array([r.health.verdict.value for r in ordered]),
        "health_expected_beams": np.array([r.health.expected_beams for r in ordered]),
        "health_returned_beams": np.array([r.health.returned_beams for r in ordered]),
        "health_range_noise_m": np.array([r.health.range_noise_m for r in ordered]),
    }


def _perception_signals(scans: dict, estimates: dict) -> dict[str, np.ndarray]:
    """Scans (S, B_max) NaN-padded with their timing, and estimates (E, T_max, 7) NaN-padded; empty without LiDAR.

    ``scans``: {stamp: (LaserScan, when it was first on the port [s])}."""
    if not scans:
        return {}
    scan_list = [scans[k][0] for k in sorted(scans)]
    width = max(len(scan.ranges) for scan in scan_list)
    ranges = np.full((len(scan_list), width), np.nan)
    for i, scan in enumerate(scan_list):
        ranges[i, : len(scan.ranges)] = scan.ranges
    frames = [estimates[k] for k in sorted(estimates)]
    tracks = max([len(estimate) for estimate, _ in frames] + [1])
    table = np.full((len(frames), tracks, len(ESTIMATE_FIELDS)), np.nan)
    ids = np.full((len(frames), tracks), -1, dtype=int)
    for i, (estimate, _) in enumerate(frames):
        for j, o in enumerate(estimate.obstacles):
            table[i, j] = [*o.p_WO, o.radius, *o.v_WO, o.position_std(), float(o.confirmed)]
            ids[i, j] = o.track_id
    return {
        "scan_stamp": np.array([scan.stamp for scan in scan_list]),
        "scan_ranges": ranges,
        "scan_beams": np.array([len(scan.ranges) for scan in scan_list]),
        "scan_angle_min": np.array([scan.angle_min for scan in scan_list]),
        "scan_angle_increment": np.array([scan.angle_increment for scan in scan_list]),
        "scan_time_increment": np.array([scan.time_increment for scan in scan_list]),
        "scan_arrival_s": np.array([scans[k][1] for k in sorted(scans)]),
        "estimate_stamp": np.array([estimate.stamp for estimate, _ in frames]),
        "estimates": table,
        "estimate_ids": ids,
        "estimator_time_s": np.array([report.processing_time_s for _, report in frames]),
    }


def _signals(scenario: Scenario, samples, diagnostics) -> dict[str, np.ndarray]:
    dt = scenario.controller.dt
    N = scenario.controller.horizon
    # Keep one record per sample instant (the monitor may run twice at t=0).
    by_index = {round(t / dt): (t, pose, obstacles) for t, pose, obstacles in samples}
    indices = sorted(by_index)
    K, M = len(indices), len(scenario.obstacles)
    signals = {
        "t": np.array([by_index[i][0] for i in indices]),
        "pose": np.array([by_index[i][1] for i in indices]).reshape(K, 3),
        "command": np.zeros((K, 2)),
        "obstacles_true": np.zeros((K, M, 3)),
        "fallback": np.zeros(K, dtype=bool),
        "mode": np.full(K, "", dtype="<U8"),
        "reason": np.full(K, "", dtype="<U200"),
        "solve_time_s": np.full(K, np.nan),
        "plan_time_s": np.full(K, np.nan),
        "step_time_s": np.full(K, np.nan),
        "dcbf_margin": np.full(K, np.nan),
        "predicted_states": np.full((K, N + 1, 3), np.nan),
        "reference_states": np.full((K, N + 1, 3), np.nan),
    }
    for row, i in enumerate(indices):
        obstacles = by_index[i][2]
        signals["obstacles_true"][row, :, :2] = obstacles.centres()
        signals["obstacles_true"][row, :, 2] = obstacles.keep_out_radii(
            scenario.controller.safety_margin, at=obstacles.stamp
        )
        d = diagnostics.get(i)
        if d is None or row == K - 1:
            continue
        signals["command"][row] = d.command
        signals["fallback"][row] = d.is_fallback
        signals["mode"][row] = d.mode.value
        signals["reason"][row] = d.fallback_reason
        signals["solve_time_s"][row] = d.solve_time_s
        signals["plan_time_s"][row] = d.plan_time_s
        signals["step_time_s"][row] = d.step_time_s
        signals["dcbf_margin"][row] = d.dcbf_margin
        if d.predicted_states.shape == (N + 1, 3):
            signals["predicted_states"][row] = d.predicted_states
        if d.reference_states.shape == (N + 1, 3):
            signals["reference_states"][row] = d.reference_states
    signals["h_true"] = barrier_history(signals["pose"], signals["obstacles_true"])
    return signals
