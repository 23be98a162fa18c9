"""The planner's reference for a scenario at a pose, as the unit tests ask for it: ``scenario_reference`` around the
given obstacles with the controller's keep-out radii (the loop's planner, ``systems/planner.py``, adds the command
in flight)."""

import numpy as np

from drake_mpccbf.control.policy import keep_out_radii
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory


def reference_at(
    scenario, z: np.ndarray, obstacles: ObstacleList, *, t: float = 0.0
) -> tuple[ReferenceTrajectory, np.ndarray]:
    """The reference from pose z (3,) at t [s], and the obstacles' keep-out radii (M,) [m] it was planned around."""
    radii = keep_out_radii(obstacles, scenario.controller, obstacles.stamp)
    return scenario_reference(scenario, z, t, obstacles, radii), radii
