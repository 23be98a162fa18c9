"""drake_mpccbf: MPC with discrete-time control barrier functions for a TurtleBot3, in Drake's systems framework.

The public API (typed; units in the docstrings):

- ``Navigator``: the controller stack (LiDAR estimator with sensor health, planner, MPC-CBF or CBF-QP with
  its safety check) stepped from values by a loop you own; ``NO_SCAN``, ``NOT_OBSERVED``.
- ``build_autonomy``: the same stack as a Drake ``Diagram``, for your own block diagram.
- ``load_scenario``, ``parse_scenario``, ``Scenario``, ``ScenarioError``: configuration.
- ``simulate``: a whole closed-loop run (``RunResult``); ``write_run_folder``.
- Values on the ports: ``Obstacle``, ``ObstacleList``, ``LaserScan``, ``ReferenceTrajectory``,
  ``EstimatorDiagnostics`` (``port_values``); ``ControllerDiagnostics`` (``controller_values``).

Names load on first use, so ``import drake_mpccbf`` stays cheap.
"""

from __future__ import annotations

import importlib
import typing

_EXPORTS = {
    "Navigator": "drake_mpccbf.navigator",
    "NO_SCAN": "drake_mpccbf.navigator",
    "build_autonomy": "drake_mpccbf.navigator",
    "NOT_OBSERVED": "drake_mpccbf.port_values",
    "Obstacle": "drake_mpccbf.port_values",
    "ObstacleList": "drake_mpccbf.port_values",
    "LaserScan": "drake_mpccbf.port_values",
    "ControllerDiagnostics": "drake_mpccbf.controller_values",
    "EstimatorDiagnostics": "drake_mpccbf.port_values",
    "ReferenceTrajectory": "drake_mpccbf.port_values",
    "Scenario": "drake_mpccbf.config.schema",
    "ScenarioError": "drake_mpccbf.errors",
    "load_scenario": "drake_mpccbf.config.loading",
    "parse_scenario": "drake_mpccbf.config.loading",
    "RunResult": "drake_mpccbf.run_values",
    "simulate": "drake_mpccbf.simulation",
    "write_run_folder": "drake_mpccbf.runs.folder",
}
__all__ = [
    "ControllerDiagnostics",
    "EstimatorDiagnostics",
    "LaserScan",
    "NOT_OBSERVED",
    "NO_SCAN",
    "Navigator",
    "Obstacle",
    "ObstacleList",
    "ReferenceTrajectory",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "build_autonomy",
    "load_scenario",
    "parse_scenario",
    "simulate",
    "write_run_folder",
]

if typing.TYPE_CHECKING:
    from drake_mpccbf.config.loading import load_scenario, parse_scenario
    from drake_mpccbf.config.schema import Scenario
    from drake_mpccbf.controller_values import ControllerDiagnostics
    from drake_mpccbf.errors import ScenarioError
    from drake_mpccbf.navigator import NO_SCAN, Navigator, build_autonomy
    from drake_mpccbf.port_values import (
        NOT_OBSERVED,
        EstimatorDiagnostics,
        LaserScan,
        Obstacle,
        ObstacleList,
        ReferenceTrajectory,
    )
    from drake_mpccbf.run_values import RunResult
    from drake_mpccbf.runs.folder import write_run_folder
    from drake_mpccbf.simulation import simulate


def __getattr__(name: str) -> typing.Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'drake_mpccbf' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)


def __dir__() -> list[str]:
    return __all__
