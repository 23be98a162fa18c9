"""The planner's reference for a scenario at a pose, as the unit tests ask for it: the scenario's goal, tuning and
limits, around the given obstacles with their keep-out radii (the loop's planner, ``systems/planner.py``, adds the
turn-in-place band and the command in flight)."""

import numpy as np

from drake_mpccbf.control.policy import keep_out_radii
from drake_mpccbf.planning.reference import plan_reference
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory


def reference_at(
    scenario, z: np.ndarray, obstacles: ObstacleList, *, t: float = 0.0
) -> tuple[ReferenceTrajectory, np.ndarray]:
    """The reference from pose z (3,) at t [s], and the obstacles' keep-out radii (M,) [m] it was planned around."""
    c = scenario.controller
    radii = keep_out_radii(obstacles, c, obstacles.stamp)
    reference = plan_reference(
        z,
        scenario.goal.as_array(),
        t,
        obstacles,
        radii,
        dt=c.dt,
        horizon=c.horizon,
        gains=scenario.planner,
        limits=scenario.robot,
    )
    return reference, radii
