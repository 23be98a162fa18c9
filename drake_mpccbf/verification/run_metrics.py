"""Safety and performance metrics of a logged run, against the true obstacles."""

from __future__ import annotations

import numpy as np

from drake_mpccbf.barriers import clearance, keep_out_barrier


def barrier_history(pose: np.ndarray, obstacles_true: np.ndarray) -> np.ndarray:
    """h at every sample and obstacle: pose (K, 3), obstacles_true (K, M, 3) [x, y, keep-out r] -> (K, M)."""
    return keep_out_barrier(pose[:, None, :2], obstacles_true[..., :2], obstacles_true[..., 2])


def clearance_history(pose: np.ndarray, obstacles_true: np.ndarray) -> np.ndarray:
    """Distance [m] to every keep-out circle, (K, M); negative inside."""
    return clearance(pose[:, None, :2], obstacles_true[..., :2], obstacles_true[..., 2])


def percentiles_ms(seconds: np.ndarray) -> dict[str, float]:
    """Median, p95 and max of durations given in seconds, in milliseconds."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)), "max": float(ms.max())}
