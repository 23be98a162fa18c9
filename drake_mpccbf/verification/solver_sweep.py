"""The solver sweep: the closed loop at every horizon N and obstacle count M of the speed benchmarks.

``sweep_scenario(N, M)`` is paper-static with M static obstacles drawn once
from a fixed seed on a field the robot crosses from (0, 0) to (5, 0): the
first sits on the straight line to the goal, the others are scattered with
enough room between keep-out circles to pass. The MPC reserves a DCBF slot
for every one of them (``max_obstacles = M``), so M sizes the program, and
every step calls the solver (``accept_feasible_reference`` is off).
The benchmarks (benchmarks/solver_speed.py) and the solver-mode tests use
these same scenarios.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf.config.loading import load_scenario
from drake_mpccbf.config.schema import ObstacleConfig, Pose, Scenario
from drake_mpccbf.config.validation import validate_scenario

HORIZONS = (8, 20, 50)
OBSTACLE_COUNTS = (1, 5, 20)
SWEEP_SEED = 7
OBSTACLE_RADIUS_M = 0.1
MIN_CENTRE_SPACING_M = 1.1  # keep-out circles are 0.4 m: their guard circles (0.55 m) do not overlap
GOAL = (5.0, 0.0, 0.0)


def sweep_obstacles(count: int) -> list[ObstacleConfig]:
    """``count`` static obstacles; the first ``m`` are the same for every count >= m."""
    if count < 1:
        raise ValueError(f"the sweep needs at least one obstacle, got {count}")
    rng = np.random.default_rng(SWEEP_SEED)
    centres = [np.array([2.0, 0.05])]
    for _ in range(100_000):
        if len(centres) == count:
            break
        candidate = rng.uniform([0.5, -3.0], [5.5, 3.0])
        far_from_ends = min(np.linalg.norm(candidate - [0.0, 0.0]), np.linalg.norm(candidate - GOAL[:2])) > 0.8
        if far_from_ends and all(np.linalg.norm(candidate - c) >= MIN_CENTRE_SPACING_M for c in centres):
            centres.append(candidate)
    if len(centres) < count:
        raise ValueError(f"cannot place {count} obstacles {MIN_CENTRE_SPACING_M} m apart on the sweep's field")
    return [ObstacleConfig([float(x), float(y)], OBSTACLE_RADIUS_M) for x, y in centres]


def sweep_scenario(horizon: int, obstacle_count: int, *, solver: str = "ipopt") -> Scenario:
    """The sweep's scenario for horizon N and M obstacles, solved by ``solver``."""
    base = load_scenario("paper-static")
    obstacles = sweep_obstacles(obstacle_count)
    scenario = dc.replace(
        base,
        description=f"solver sweep: N = {horizon}, {obstacle_count} static obstacles",
        # Every step is solved (no feasible-reference shortcut): the sweep measures and compares the solvers, on
        # the paper's program (the distance barrier; benchmarks/viability_speed.py measures the viability rows).
        controller=dc.replace(
            base.controller,
            barrier="distance",
            horizon=horizon,
            max_obstacles=obstacle_count,
            solver=solver,
            accept_feasible_reference=False,
        ),
        obstacles=obstacles,
        start=Pose(0.0, 0.0, 0.0),
        goal=Pose(*GOAL),
        workspace=dc.replace(base.workspace, x_min=-1.0, x_max=6.5, y_min=-3.5, y_max=3.5),
        perception="oracle",
        time_limit_s=60.0,
    )
    validate_scenario(scenario)
    return scenario
