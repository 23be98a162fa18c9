"""An offline search for a joint escape: could any held commands have kept the robot out of every keep-out?

The viability kernel is pairwise (one obstacle at a time), so a keep-out entry among several obstacles is
not explained by it. This search looks at the whole configuration: from the robot's pose at the last sample
before the entry, over the true (constant-velocity) obstacle paths, it tries sequences of commands, each held
for ``segment_s``, from the fallback's grid over the input set (a beam search: the ``beam`` sequences with the
largest worst clearance so far go on). An escape is a sequence that keeps the distance to every keep-out
circle >= 0 at every sample for ``horizon_s``. Found: the entry was avoidable. Not found: no escape among those
searched, which is evidence, not proof, that none exists.
"""

from __future__ import annotations

import numpy as np

from drake_mpccbf.control.safety_check import SafetyContext, input_grid
from drake_mpccbf.robot.kinematics import unicycle_step


def joint_escape_exists(
    truth: SafetyContext, z: np.ndarray, *, horizon_s: float = 6.0, segment_s: float = 0.5, beam: int = 300
) -> bool:
    """Whether some held-command sequence from pose z stays out of every keep-out.

    Args:
      truth: the true obstacles (predicted at constant velocity), their keep-out radii, the time of z, the
        step and the input set; the barrier and the response play no part.
      z: the robot's pose at ``truth.t``, shape (3,).
      horizon_s: how long the sequence must stay out [s].
      segment_s: how long each command of it is held [s].
      beam: how many sequences go on after each segment.

    Returns:
      Whether such a sequence was found.
    """
    commands = input_grid(truth.limits)
    dt = truth.dt
    per_segment = max(1, round(segment_s / dt))
    states = np.asarray(z, dtype=float)[None]
    worst = np.full(1, np.inf)
    clock = truth.t
    for _ in range(max(1, round(horizon_s / segment_s))):
        states = np.repeat(states, len(commands), axis=0)
        held = np.tile(commands, (len(worst), 1))
        worst = np.repeat(worst, len(commands))
        for _ in range(per_segment):
            clock += dt
            states = unicycle_step(states, held, dt)
            centres = truth.obstacles.predicted_centres(np.array([clock]))[0]  # (M, 2)
            gaps = np.linalg.norm(states[:, None, :2] - centres[None], axis=2) - truth.radii[None]
            worst = np.minimum(worst, gaps.min(axis=1, initial=np.inf))
        alive = worst >= 0.0
        if not alive.any():
            return False
        keep = np.flatnonzero(alive)
        keep = keep[np.argsort(-worst[keep], kind="stable")[:beam]]
        states, worst = states[keep], worst[keep]
    return True
