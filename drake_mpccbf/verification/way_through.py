"""An offline search for a way through: could any robot with this input set have reached the goal in time,
staying out of every keep-out circle of the true obstacle paths?

It tells a campaign's failed runs apart: where it finds a way, the failure is the controller's; where it finds
none, the scenario had no way through (as far as the search can tell).

The search:

- **Model.** Eq. (1) at the controller's dt (``unicycle_step``'s operations, compiled), from the start at t = 0;
  each command is held for ``segment_s``. The Burger's lag and latency are left out: its velocity is always a
  mix of commands of the same convex input set, so leaving them out only adds motions, and the search can
  only call more runs passable.
- **Inputs.** The fallback's grid over the input set (``safety_check.input_grid``: 45 commands in the box,
  73 in the Burger's wheel-limit polygon).
- **Safety.** At every dt sample: the distance to every keep-out circle of the true, constant-velocity
  obstacles >= 0, and the position inside the workspace box (the MPC plans inside it).
- **Goal.** ||z - z_goal|| < goal_tolerance (heading wrapped) at some sample before the time limit: the
  simulation's own stop.
- **Breadth.** Exhaustive over time layers, one state kept per cell: after each segment the survivors are
  merged per cell of ``cell_m`` x ``cell_m`` x 2 pi / ``headings``, the one nearest the goal pose kept.
  Nothing else is pruned, so states that wait, back off or go round stay in.

A way found is a real trajectory of the model (each kept state carries its own exact history). No way found
is evidence, not proof: the merge per cell can drop the one state that had a way. ``way_through`` therefore
searches a second time, finer, before it says there is none.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf import cache
from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.control.policy import keep_out_radii
from drake_mpccbf.control.safety_check import input_grid
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.viability.kernel import _euler_step


@dc.dataclass(frozen=True, kw_only=True)
class SearchSettings:
    """How finely ``search_way_through`` looks."""

    segment_s: float  # each command is held this long [s]
    cell_m: float  # the merge cell's side in x and y [m]
    headings: int  # the merge cells per turn of heading


COARSE = SearchSettings(segment_s=0.5, cell_m=0.1, headings=16)
FINE = SearchSettings(segment_s=0.3, cell_m=0.05, headings=24)


@dc.dataclass(frozen=True, kw_only=True)
class WayThrough:
    """What the search found."""

    found: bool
    arrival_s: float | None  # when the way found reaches the goal [s]; None: none found
    ended: str  # "reached", "boxed in" (every state entered a keep-out) or "out of time"
    settings: SearchSettings  # the last search's
    peak_states: int  # the most states kept after a merge

    def to_json(self) -> dict:
        return dc.asdict(self)


def way_through(scenario: Scenario) -> WayThrough:
    """Whether a way to the goal existed in the scenario (module docstring): the coarse search, then, if it
    found none, the fine one."""
    coarse = search_way_through(scenario, settings=COARSE)
    return coarse if coarse.found else search_way_through(scenario, settings=FINE)


def search_way_through(scenario: Scenario, *, settings: SearchSettings) -> WayThrough:
    """One search of the module docstring, at ``settings``."""
    truth = true_obstacles(scenario.obstacles, 0.0)
    radii = keep_out_radii(truth, scenario.controller, 0.0)
    commands = np.ascontiguousarray(input_grid(scenario.robot), dtype=float)
    dt = scenario.controller.dt
    per_segment = max(1, round(settings.segment_s / dt))
    steps = int(np.floor(scenario.time_limit_s / dt + 1e-9))
    centres = np.ascontiguousarray(truth.predicted_centres(dt * np.arange(steps + 1)))  # (steps + 1, M, 2)
    w = scenario.workspace
    lower, cell = np.array([w.x_min, w.y_min]), settings.cell_m
    shape = (*np.ceil((np.array([w.x_max, w.y_max]) - lower) / cell).astype(int) + 1, settings.headings)
    occupied = np.full(shape, -1, dtype=np.int64)  # see _next_layer
    bounds = np.array([w.x_min, w.y_min, w.x_max, w.y_max])
    goal, tolerance = scenario.goal.as_array(), scenario.goal_tolerance
    states = scenario.start.as_array()[None].copy()
    step, layer, peak = 0, 0, 1
    while step < steps:
        held = min(per_segment, steps - step)
        states, arrived = _next_layer(
            states, commands, centres, radii, bounds, goal, tolerance, step, held, dt, occupied, layer, cell
        )
        if arrived >= 0:
            return WayThrough(found=True, arrival_s=arrived * dt, ended="reached", settings=settings, peak_states=peak)
        if not len(states):
            return WayThrough(found=False, arrival_s=None, ended="boxed in", settings=settings, peak_states=peak)
        step, layer, peak = step + held, layer + 1, max(peak, len(states))
    return WayThrough(found=False, arrival_s=None, ended="out of time", settings=settings, peak_states=peak)


@cache.compiled
def _next_layer(states, commands, centres, radii, bounds, goal, tolerance, step, held, dt, occupied, layer, cell):
    """Every state (K, 3) under every command (C, 2) held for ``held`` steps from ``step``: the survivors, the one
    nearest the goal per cell, and the step at which one reached the goal (-1: none). ``occupied`` holds, per
    cell, layer * (its number of cells) + the survivor's slot, for the layer that last took it."""
    K, C, M = states.shape[0], commands.shape[0], radii.shape[0]
    headings = occupied.shape[2]
    kept = np.empty((min(K * C, occupied.size), 4))  # x, y, theta, distance to the goal
    stamp = layer * occupied.size
    count = 0
    for k in range(K):
        for c in range(C):
            x, y, theta = states[k, 0], states[k, 1], states[k, 2]
            safe, distance = True, np.inf
            for j in range(1, held + 1):
                x, y, theta = _euler_step(x, y, theta, commands[c, 0], commands[c, 1], dt)
                if x < bounds[0] or y < bounds[1] or x > bounds[2] or y > bounds[3]:
                    safe = False
                    break
                for m in range(M):
                    if np.hypot(x - centres[step + j, m, 0], y - centres[step + j, m, 1]) < radii[m]:
                        safe = False
                        break
                if not safe:
                    break
                heading_error = (theta - goal[2] + np.pi) % (2 * np.pi) - np.pi
                distance = np.sqrt((x - goal[0]) ** 2 + (y - goal[1]) ** 2 + heading_error**2)  # to the goal pose
                if distance < tolerance:
                    return kept[:count, :3], step + j
            if not safe:
                continue
            i = int((x - bounds[0]) // cell)
            n = int((y - bounds[1]) // cell)
            h = int((theta % (2 * np.pi)) // (2 * np.pi / headings)) % headings
            slot = occupied[i, n, h] - stamp
            if slot < 0:  # the cell's first survivor in this layer
                slot = count
                occupied[i, n, h] = stamp + slot
                count += 1
            elif distance >= kept[slot, 3]:
                continue
            kept[slot, 0], kept[slot, 1], kept[slot, 2], kept[slot, 3] = x, y, theta, distance
    return kept[:count, :3], -1
