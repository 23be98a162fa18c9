"""The closed-loop target matrix of the paper scenarios.

Runs each paper scenario from several start headings and horizons at a goal
tolerance, without retuning, and checks the targets: reached within the time
limit, h >= 0 at every sample, inputs within the limits, and every final error
component below the paper's simulation errors.
"""

from __future__ import annotations

import dataclasses as dc
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from drake_mpccbf.config.loading import load_scenario
from drake_mpccbf.run_values import RunSummary
from drake_mpccbf.simulation import simulate

PAPER_SIMULATION_ERRORS = {"x": 0.0824, "y": 0.0698, "theta": 0.0883}  # [m, m, rad], paper abstract
LIMIT_SLACK = 1e-9  # absolute slack on the input limits (floating point)


@dc.dataclass(frozen=True)
class TargetCase:
    """One run of the matrix."""

    scenario: str
    heading: float = 0.0  # start heading [rad]
    horizon: int = 8
    goal_tolerance: float = 0.05
    time_limit_s: float = 60.0

    def overrides(self) -> list[str]:
        return [
            f"start.theta={self.heading!r}",
            f"controller.horizon={self.horizon}",
            f"goal_tolerance={self.goal_tolerance}",
            f"time_limit_s={self.time_limit_s}",
        ]


@dc.dataclass(frozen=True)
class TargetResult:
    """One case's run: its summary and the targets it misses (none: every target met)."""

    case: TargetCase
    summary: RunSummary
    failures: tuple[str, ...]

    def to_json(self) -> dict:
        """The summary's mapping with ``case`` and ``failures`` after it."""
        return {**self.summary.to_json(), "case": dc.asdict(self.case), "failures": list(self.failures)}


def target_failures(
    summary: RunSummary, scenario_name: str, v_max: float, omega_max: float, *, tight: bool
) -> list[str]:
    """The targets a run's summary misses (empty when all are met).

    Args:
        summary: the run's summary.
        scenario_name: the scenario that ran; paper-static allows no fallback.
        v_max: [m/s] the speed limit.
        omega_max: [rad/s] the turn-rate limit.
        tight: also hold each final error component below the paper's simulation errors.
    """
    failures = []
    if not summary.reached:
        failures.append(f"goal not reached (final error norm {summary.final_error_norm:.3f})")
    if summary.min_h is not None and summary.min_h < 0:
        failures.append(f"min_h = {summary.min_h:.3g} < 0")
    if summary.max_abs_v > v_max + LIMIT_SLACK or summary.max_abs_omega > omega_max + LIMIT_SLACK:
        failures.append("input limits exceeded")
    if scenario_name == "paper-static" and summary.fallback_steps:
        failures.append(f"{summary.fallback_steps} fallback steps in the static scenario")
    if tight:
        for key, bound in PAPER_SIMULATION_ERRORS.items():
            error = getattr(summary.final_error, key)
            if error >= bound:
                failures.append(f"final error {key} = {error:.4f} >= paper's {bound}")
    return failures


def run_case(case: TargetCase) -> TargetResult:
    """Simulate one case; its summary and the targets it misses."""
    scenario = load_scenario(case.scenario, overrides=case.overrides())
    summary = simulate(scenario, name=case.scenario).summary
    tight = case.goal_tolerance <= 0.05
    failures = target_failures(summary, case.scenario, scenario.robot.v_max, scenario.robot.omega_max, tight=tight)
    return TargetResult(case, summary, tuple(failures))


def default_matrix() -> list[TargetCase]:
    """Both paper scenarios x 8 headings over [-pi, pi) x N in {8, 20}, tolerance 0.05."""
    headings = -np.pi + 2 * np.pi * np.arange(8) / 8
    return [
        TargetCase(name, float(heading), horizon)
        for name in ("paper-static", "paper-dynamic")
        for horizon in (8, 20)
        for heading in headings
    ]


def run_matrix(cases: list[TargetCase], *, workers: int = 2, progress: bool = True) -> list[TargetResult]:
    """Run cases in parallel processes; results in case order, a progress line per case on stderr."""
    results = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, result in enumerate(pool.map(run_case, cases), start=1):
            results.append(result)
            if progress:
                c = result.case
                verdict = "ok" if not result.failures else "; ".join(result.failures)
                print(
                    f"[{i}/{len(cases)}] {c.scenario} N={c.horizon} theta0={c.heading:+.2f}: {verdict}",
                    file=sys.stderr,
                    flush=True,
                )
    return results
