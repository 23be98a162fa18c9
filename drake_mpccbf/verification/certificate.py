"""The certificate of the kernel tables: every cell's fixed-point inequality checked again, on the stored values.

The tables (viability/discrete.py) claim, for every cell C of every speed interval, that some command u of the grid,
held for one of ``spec.holds`` steps, keeps the robot at least W(C) from the obstacle's centre on the way (the
bounding box of each step's path) and ends in cells whose W is at least W(C). This module checks that claim
afresh for each cell: its own interval bounds of eq. (1) over the cell, vectorised over the grid (numpy; the
build's loops are compiled, numba), on the stored, rounded-down values. A cell is proven where the inequality
holds; otherwise it is listed with the best the commands reach. Sampling (``fallback_rollouts``, ``verify``) stays
as the check of the certificate.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import numpy as np

from drake_mpccbf.viability.kernel import KernelTables

LISTED = 1000  # unproven cells listed in full (the counts are always complete)
WIDEN = 1e-9  # [cells] successor boxes widened by this, as in the build: floating-point rounding


@dc.dataclass(frozen=True)
class UnprovenCell:
    """A cell whose inequality fails: W(C) is above the best any command guarantees."""

    table: int
    cell: tuple[int, int, int]  # (i, j, k)
    W_m: float  # the stored W [m]
    best_m: float  # the largest min(path clearance, successors' W) over the commands [m]


@dc.dataclass(frozen=True)
class TableCertificate:
    """One speed interval's count."""

    speeds_mps: tuple[float, float]
    cells: int
    proven: int
    inside_cells_R045: int  # cells with W >= 0.45 m: inside the kernel of a 0.45 m keep-out
    inside_proven_R045: int


@dc.dataclass(frozen=True)
class Certificate:
    """The check of every cell of a set of tables (module docstring)."""

    key: str
    tables: tuple[TableCertificate, ...]
    unproven: tuple[UnprovenCell, ...]  # the first ``LISTED``
    unproven_count: int
    seconds: float

    @property
    def proven_fraction(self) -> float:
        cells = sum(t.cells for t in self.tables)
        return sum(t.proven for t in self.tables) / max(cells, 1)

    def to_json(self) -> dict:
        return {**dc.asdict(self), "proven_fraction": self.proven_fraction}


def _cos_sin_bounds(lo: float, hi: float) -> tuple[float, float, float, float]:
    """(min cos, max cos, min sin, max sin) over [lo, hi] [rad], padded outward by 1e-12."""

    def reaches(angle: float) -> bool:  # angle + 2 pi n in [lo, hi] for some n
        return math.ceil((lo - angle) / (2 * math.pi)) <= math.floor((hi - angle) / (2 * math.pi))

    cos, sin = (math.cos(lo), math.cos(hi)), (math.sin(lo), math.sin(hi))
    c_min = -1.0 if reaches(math.pi) else min(cos)
    c_max = 1.0 if reaches(0.0) else max(cos)
    s_min = -1.0 if reaches(-0.5 * math.pi) else min(sin)
    s_max = 1.0 if reaches(0.5 * math.pi) else max(sin)
    return c_min - 1e-12, c_max + 1e-12, s_min - 1e-12, s_max + 1e-12


def _path_offsets(theta: tuple[float, float], v: float, omega: float, steps: int, dt: float, speeds) -> np.ndarray:
    """The cell's displacement bounds after each step 0 .. steps, shape (steps + 1, 4): x_lo, x_hi, y_lo, y_hi [m]."""
    s_lo, s_hi = speeds
    offsets = np.zeros((steps + 1, 4))
    for m in range(steps):
        low, high = offsets[m].copy(), offsets[m].copy()
        if v != 0.0:
            c_min, c_max, s_min, s_max = _cos_sin_bounds(theta[0] + m * dt * omega, theta[1] + m * dt * omega)
            xs, ys = (dt * v * c_min, dt * v * c_max), (dt * v * s_min, dt * v * s_max)
            low[0], high[1] = low[0] + min(xs), high[1] + max(xs)
            low[2], high[3] = low[2] + min(ys), high[3] + max(ys)
        offsets[m + 1] = [low[0] - dt * s_hi, high[1] - dt * s_lo, low[2], high[3]]
    return offsets


def _reach(lo: float, hi: float) -> range:
    """The relative cells met by a move of [lo, hi] cell widths (an end exactly 0 is not widened: see the build)."""
    first = 0 if lo == 0.0 else math.floor(lo - WIDEN)
    last = 0 if hi == 0.0 else math.ceil(hi + WIDEN)
    return range(first, last + 1)


def _box_distances(x_lo: np.ndarray, x_hi: np.ndarray, y_lo: np.ndarray, y_hi: np.ndarray) -> np.ndarray:
    """The least ||p|| over boxes, broadcast [m]."""
    gx = np.maximum(np.maximum(x_lo, 0.0), -x_hi)
    gy = np.maximum(np.maximum(y_lo, 0.0), -y_hi)
    return np.hypot(gx, gy)


def _successors_min(W: np.ndarray, k: int, di: range, dj: range, dk: range, ghosts: np.ndarray, pad: int) -> np.ndarray:
    """min W over the successors (i + di, j + dj, k + dk) of every cell (i, j) of theta slice k, shape (nx, ny);
    W (nx, ny, nt); outside the grid the values of ``ghosts`` (nx + 2 pad, ny + 2 pad), ``_ghosts``."""
    nx, ny, nt = W.shape
    if max(abs(di.start), abs(di.stop - 1), abs(dj.start), abs(dj.stop - 1)) > pad:
        raise ValueError(f"a successor {di}, {dj} reaches past the ghost cells' {pad}")
    padded = ghosts.copy()
    padded[pad : pad + nx, pad : pad + ny] = np.min([W[:, :, (k + c) % nt] for c in dk], axis=0)
    worst = np.full((nx, ny), np.inf)
    for a in di:
        for b in dj:
            np.minimum(worst, padded[pad + a : pad + a + nx, pad + b : pad + b + ny], out=worst)
    return worst


def _ghosts(x: np.ndarray, y: np.ndarray, pad: int) -> np.ndarray:
    """The W of the cells ``pad`` deep around the grid (nodes x, y): behind the obstacle (x < x[0]) their least
    ||p|| (standing still keeps it from falling), beside it (y outside) their least |y| (standing still keeps y),
    ahead of it (x > x[-1]) -inf: nothing is known there."""
    dx, dy = x[1] - x[0], y[1] - y[0]
    xs = x[0] + dx * np.arange(-pad, len(x) - 1 + pad + 1)  # the padded cells' edges
    ys = y[0] + dy * np.arange(-pad, len(y) - 1 + pad + 1)
    x_lo, x_hi, y_lo, y_hi = xs[:-1, None], xs[1:, None], ys[None, :-1], ys[None, 1:]
    beside = np.broadcast_to(np.maximum(np.maximum(y_lo, 0.0), -y_hi), (len(xs) - 1, len(ys) - 1))
    ghosts = np.where(x_hi <= x[0] + 1e-12, _box_distances(x_lo, x_hi, y_lo, y_hi), beside)
    ghosts = np.where((x_lo >= x[-1] - 1e-12) & (y_lo >= y[0] - 1e-12) & (y_hi <= y[-1] + 1e-12), -np.inf, ghosts)
    return ghosts


def certify(tables: KernelTables, *, progress: bool = False) -> Certificate:
    """Check every cell of ``tables`` (module docstring); returns the counts and the unproven cells."""
    started = time.perf_counter()
    spec = tables.spec
    x, y = tables.x, tables.y
    dx, dy = x[1] - x[0], y[1] - y[0]
    nt = tables.cells.shape[3]
    dtheta = 2.0 * np.pi / nt
    edges = -np.pi + dtheta * np.arange(nt + 1)
    commands = tables.commands
    pad = 1 + math.ceil(
        max(spec.holds) * spec.dt * (float(np.abs(commands[:, 0]).max()) + spec.speeds[-1]) / min(dx, dy)
    )
    ghosts = _ghosts(x, y, pad)
    results, unproven, count = [], [], 0
    for t in range(len(spec.speeds)):
        W = tables.cells[t]
        speeds = tables.speed_interval(t)
        best = np.full(W.shape, -np.inf)
        for k in range(nt):
            for v, omega in commands:
                for hold in spec.holds:
                    if np.all(best[:, :, k] >= W[:, :, k]):
                        break
                    offsets = _path_offsets((edges[k], edges[k + 1]), v, omega, hold, spec.dt, speeds)
                    clear = np.full(W.shape[:2], np.inf)
                    for m in range(1, hold + 1):
                        lo, hi = np.minimum(offsets[m - 1], offsets[m]), np.maximum(offsets[m - 1], offsets[m])
                        clear = np.minimum(
                            clear,
                            _box_distances(
                                (x[:-1] + lo[0])[:, None],
                                (x[1:] + hi[1])[:, None],
                                (y[:-1] + lo[2])[None],
                                (y[1:] + hi[3])[None],
                            ),
                        )
                    turn = hold * spec.dt * omega / dtheta
                    successors = _successors_min(
                        W,
                        k,
                        _reach(offsets[-1, 0] / dx, offsets[-1, 1] / dx),
                        _reach(offsets[-1, 2] / dy, offsets[-1, 3] / dy),
                        _reach(turn, turn),
                        ghosts,
                        pad,
                    )
                    np.maximum(best[:, :, k], np.minimum(clear, successors), out=best[:, :, k])
        proven = W <= best
        inside = W >= 0.45
        results.append(
            TableCertificate(
                speeds_mps=speeds,
                cells=int(W.size),
                proven=int(proven.sum()),
                inside_cells_R045=int(inside.sum()),
                inside_proven_R045=int((inside & proven).sum()),
            )
        )
        for i, j, k in np.argwhere(~proven):
            count += 1
            if len(unproven) < LISTED:
                unproven.append(UnprovenCell(t, (int(i), int(j), int(k)), float(W[i, j, k]), float(best[i, j, k])))
        if progress:
            print(
                f"certificate: table {t} ({speeds[0]:.2f}-{speeds[1]:.2f} m/s): {results[-1].proven} of {W.size} "
                "cells proven",
                flush=True,
            )
    return Certificate(tables.spec.key(), tuple(results), tuple(unproven), count, time.perf_counter() - started)
