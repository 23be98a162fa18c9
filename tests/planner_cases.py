"""Inputs of the planner's scalar functions, drawn from a fixed seed (test_reference_planner.py pins their outputs)."""

import numpy as np


def cases(count: int = 400) -> list[tuple[str, tuple]]:
    """(kind, arguments) pairs: guidance_flow, _avoidance_weight, meeting_centres and unicycle_step inputs, with
    near head-on obstacles, obstacles on the robot and empty obstacle lists among them."""
    rng = np.random.default_rng(20261218)
    out = []
    for i in range(count):
        m = int(rng.integers(0, 5))
        p, goal = rng.uniform(-2, 3, 2), rng.uniform(-2, 3, 2)
        centres = rng.uniform(-2, 3, (m, 2))
        if i % 3 == 0 and m:
            centres[0] = p + (goal - p) * rng.uniform(0.2, 0.8) + rng.normal(scale=0.02, size=2)
        if i % 7 == 0 and m:
            centres[-1] = p
        radii = rng.uniform(0.1, 0.8, m)
        velocities = rng.normal(scale=0.3, size=(m, 2)) * (rng.uniform(size=(m, 1)) > 0.3)
        heading = float(rng.uniform(-4, 4)) if i % 2 else None
        out += [
            ("flow", (p, goal, centres, radii, heading)),
            ("weight", (p, goal, centres, radii, 0.4)),
            ("meeting", (p, centres, velocities, radii, 0.22, 2.0)),
            ("step", (rng.uniform(-7, 7, 3), rng.uniform(-3, 3, 2), 0.1)),
        ]
    return out
