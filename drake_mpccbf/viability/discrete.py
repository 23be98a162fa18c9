"""The viability kernel of the discrete plant, proven by construction on a grid of cells.

In the obstacle's frame (velocity s along +x) the discrete plant (eq. (1): forward Euler, the command held for dt)
moves the robot's relative state (x, y, theta) in one step to

    x + dt (v cos(theta) - s),   y + dt v sin(theta),   theta + dt omega,

exactly: the obstacle's constant-velocity step is exact in its own frame. The grid's nodes (``KernelSpec.shape``)
bound cells, half-open boxes [x_i, x_i+1) x [y_j, y_j+1) x [theta_k, theta_k+1) (theta periodic). For a cell C and
a command u of the escape grid (``kernel.input_grid``), interval arithmetic bounds every successor of every state
in C, for every obstacle speed in the table's interval [s_lo, s_hi], by a box; the cells that box meets are C's
successors under u. The value of a cell is

    W(C) = max over u of min(h_u(C), min over successors C' of W(C')),

its greatest fixed point below W0(C) = min over C of ||p||, where h_u(C) is the least ||p|| over the bounding box of C
and its successors' box (so the straight relative path between two samples counts, not only the samples). The
iteration W <- min(W, T W) decreases and takes values in a finite set, so it stops, at an exact fixed point. Then
for every radius R the cells with W >= R are invariant: from a state in such a cell some command of the grid
keeps every successor in a cell with W >= W(C) >= R, and the robot out of the keep-out circle, for every speed in
the interval, forever (pairwise: one obstacle; sample times and the straight path between them).

Outside the grid's box: behind the obstacle (x < -box) standing still (v = 0, in every input set here) keeps ||p||
from falling (the obstacle moves away), and beside it (|y| > box) keeps |y|, so a cell out there counts as its
least ||p||, or |y|; ahead of it (x > box) nothing is known, and such cells count as -inf (no cell may rely on
them).
"""

from __future__ import annotations

import math

import numpy as np

from drake_mpccbf import cache

ROUNDING = 1e-9  # [cells] the successor box is widened by this, for floating-point rounding in the plant's step


def cos_sin_ranges(lo: float, hi: float) -> tuple[float, float, float, float]:
    """The ranges (cos_min, cos_max, sin_min, sin_max) of cos and sin over [lo, hi] [rad], hi - lo < 2 pi."""
    return _cos_sin_ranges(lo, hi)


@cache.compiled
def _contains_turn(lo, hi, angle):
    """Whether angle + 2 pi n lies in [lo, hi] for some integer n."""
    return math.ceil((lo - angle) / (2 * math.pi)) <= math.floor((hi - angle) / (2 * math.pi))


@cache.compiled
def _cos_sin_ranges(lo, hi):
    c = (math.cos(lo), math.cos(hi))
    s = (math.sin(lo), math.sin(hi))
    c_min, c_max, s_min, s_max = min(c), max(c), min(s), max(s)
    # An extremum inside: cos is 1 at 2 pi n, -1 at pi + 2 pi n; sin is 1 at pi/2 + 2 pi n, -1 at -pi/2 + 2 pi n.
    if _contains_turn(lo, hi, 0.0):
        c_max = 1.0
    if _contains_turn(lo, hi, math.pi):
        c_min = -1.0
    if _contains_turn(lo, hi, 0.5 * math.pi):
        s_max = 1.0
    if _contains_turn(lo, hi, -0.5 * math.pi):
        s_min = -1.0
    pad = 1e-12
    return c_min - pad, c_max + pad, s_min - pad, s_max + pad


@cache.compiled
def _cell_range(lo, hi):
    """The cells (relative first, last) a cell's successors meet when it moves by [lo, hi] cell widths. An end
    that is exactly 0 (the robot standing still, or not turning) needs no widening: adding 0, or subtracting the
    obstacle's step, never moves a coordinate past it in floating point."""
    first = 0 if lo == 0.0 else int(math.floor(lo - ROUNDING))
    last = 0 if hi == 0.0 else int(math.ceil(hi + ROUNDING))
    return first, last


@cache.compiled
def _stencils(theta_edges, commands, holds, dt, s_lo, s_hi, dx, dy, dtheta):
    """Per theta cell k, command c and hold h (``holds[h]`` steps): the cell's offsets after each step m of the
    hold, [x_lo, x_hi, y_lo, y_hi] [m] (shape (nt, C, H, max hold + 1, 4), step 0 zero), and the cells its
    successors meet (i_lo, i_hi, j_lo, j_hi, k_lo, k_hi), relative."""
    nt, C, H = len(theta_edges) - 1, len(commands), len(holds)
    offsets = np.zeros((nt, C, H, holds.max() + 1, 4))
    cells = np.empty((nt, C, H, 6), dtype=np.int64)
    for k in range(nt):
        for c in range(C):
            v, omega = commands[c, 0], commands[c, 1]
            for h in range(H):
                x_lo = x_hi = y_lo = y_hi = 0.0
                for m in range(holds[h]):
                    if v != 0.0:
                        turned = m * dt * omega
                        c_min, c_max, s_min, s_max = _cos_sin_ranges(
                            theta_edges[k] + turned, theta_edges[k + 1] + turned
                        )
                        if v > 0:
                            x_lo, x_hi = x_lo + dt * v * c_min, x_hi + dt * v * c_max
                            y_lo, y_hi = y_lo + dt * v * s_min, y_hi + dt * v * s_max
                        else:
                            x_lo, x_hi = x_lo + dt * v * c_max, x_hi + dt * v * c_min
                            y_lo, y_hi = y_lo + dt * v * s_max, y_hi + dt * v * s_min
                    x_lo, x_hi = x_lo - dt * s_hi, x_hi - dt * s_lo
                    offsets[k, c, h, m + 1, 0], offsets[k, c, h, m + 1, 1] = x_lo, x_hi
                    offsets[k, c, h, m + 1, 2], offsets[k, c, h, m + 1, 3] = y_lo, y_hi
                cells[k, c, h, 0], cells[k, c, h, 1] = _cell_range(x_lo / dx, x_hi / dx)
                cells[k, c, h, 2], cells[k, c, h, 3] = _cell_range(y_lo / dy, y_hi / dy)
                turn = holds[h] * dt * omega / dtheta
                cells[k, c, h, 4], cells[k, c, h, 5] = _cell_range(turn, turn)
    return offsets, cells


@cache.compiled
def _box_distance(x_lo, x_hi, y_lo, y_hi):
    """The least ||p|| over a box [m]."""
    gx = max(x_lo, 0.0, -x_hi)
    gy = max(y_lo, 0.0, -y_hi)
    return math.hypot(gx, gy)


@cache.compiled
def _ghost_value(x_edges, y_edges, a, b):
    """W of the cell (a, b) outside the grid, behind (a < 0) or beside (b outside) the obstacle: standing still
    keeps ||p|| behind it (the obstacle moves away) and |y| beside it, so their least over the cell."""
    dx, dy = x_edges[1] - x_edges[0], y_edges[1] - y_edges[0]
    y_lo, y_hi = y_edges[0] + b * dy, y_edges[0] + (b + 1) * dy
    if a < 0:
        return _box_distance(x_edges[0] + a * dx, x_edges[0] + (a + 1) * dx, y_lo, y_hi)
    return max(y_lo, 0.0, -y_hi)


@cache.compiled
def _successor_value(W, x_edges, y_edges, i, j, k, cell):
    """min W over the successor cells of (i, j, k), ghosts outside the grid; -inf past the +x edge."""
    nx, ny, nt = W.shape
    worst = np.inf
    for di in range(cell[0], cell[1] + 1):
        a = i + di
        for dj in range(cell[2], cell[3] + 1):
            b = j + dj
            if a < 0 or b < 0 or b >= ny:
                worst = min(worst, _ghost_value(x_edges, y_edges, a, b))
                continue
            if a >= nx:
                return -np.inf  # ahead of the obstacle, outside the grid: unknown
            for dk in range(cell[4], cell[5] + 1):
                worst = min(worst, W[a, b, (k + dk) % nt])
    return worst


@cache.compiled
def _path_distance(x_edges, y_edges, i, j, offsets, steps):
    """The least ||p|| over the bounding boxes of each step of the cell's path [m]."""
    worst = np.inf
    for m in range(1, steps + 1):
        worst = min(
            worst,
            _box_distance(
                x_edges[i] + min(offsets[m - 1, 0], offsets[m, 0]),
                x_edges[i + 1] + max(offsets[m - 1, 1], offsets[m, 1]),
                y_edges[j] + min(offsets[m - 1, 2], offsets[m, 2]),
                y_edges[j + 1] + max(offsets[m - 1, 3], offsets[m, 3]),
            ),
        )
    return worst


@cache.compiled
def _fixed_point(W, x_edges, y_edges, holds, offsets, cells, max_sweeps):
    """Iterate W <- min(W, T W) in place until nothing changes; returns (sweeps, the action index per cell,
    c * H + h)."""
    nx, ny, nt = W.shape
    C, H = cells.shape[1], cells.shape[2]
    best_action = np.zeros((nx, ny, nt), dtype=np.int64)
    sweeps = 0
    changed = True
    while changed and sweeps < max_sweeps:
        changed = False
        sweeps += 1
        for row in range(nx):
            i = row if sweeps % 2 == 1 else nx - 1 - row  # both ways along x: the obstacle's drift is along it
            for j in range(ny):
                for k in range(nt):
                    current = W[i, j, k]
                    best = -np.inf
                    first = best_action[i, j, k]
                    for n in range(C * H):
                        a = (first + n) % (C * H)
                        c, h = a // H, a % H
                        value = _path_distance(x_edges, y_edges, i, j, offsets[k, c, h], holds[h])
                        if value > best:
                            value = min(value, _successor_value(W, x_edges, y_edges, i, j, k, cells[k, c, h]))
                        if value > best:
                            best = value
                            best_action[i, j, k] = a
                        if best >= current:
                            break
                    if best < current:
                        W[i, j, k] = best
                        changed = True
    return sweeps, best_action


def cell_distances(x_edges: np.ndarray, y_edges: np.ndarray, nt: int) -> np.ndarray:
    """W0: the least ||p|| over each cell, shape (nx - 1, ny - 1, nt) [m]."""
    gx = np.maximum.reduce([x_edges[:-1], np.zeros(len(x_edges) - 1), -x_edges[1:]])
    gy = np.maximum.reduce([y_edges[:-1], np.zeros(len(y_edges) - 1), -y_edges[1:]])
    return np.broadcast_to(np.hypot(gx[:, None], gy[None, :])[..., None], (len(gx), len(gy), nt)).copy()


def discrete_kernel(
    x_edges: np.ndarray,
    y_edges: np.ndarray,
    theta_edges: np.ndarray,
    commands: np.ndarray,
    *,
    holds: tuple[int, ...] = (1,),
    dt: float,
    speed_range: tuple[float, float],
    max_sweeps: int = 10_000,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The cells' values W (nx - 1, ny - 1, nt) [m] at the fixed point, the command index per cell that attains
    it, and the sweeps it took. Edges: x (nx,), y (ny,) [m], theta (nt + 1,) [rad]; commands (C, 2)."""
    dx, dy, dtheta = x_edges[1] - x_edges[0], y_edges[1] - y_edges[0], theta_edges[1] - theta_edges[0]
    holds = np.asarray(holds, dtype=np.int64)
    offsets, cells = _stencils(
        np.ascontiguousarray(theta_edges, float),
        np.ascontiguousarray(commands, float),
        holds,
        dt,
        *speed_range,
        dx,
        dy,
        dtheta,
    )
    W = cell_distances(x_edges, y_edges, len(theta_edges) - 1)
    sweeps, best = _fixed_point(W, x_edges, y_edges, holds, offsets, cells, max_sweeps)
    return W, best, sweeps
