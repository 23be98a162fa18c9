"""The control barrier function of eq. (16) and its discrete condition, eq. (19).

For a robot at position p (x, y) and an obstacle centre c with keep-out
radius r = r_obs + r_s:

    h(p, c, r) = ||p - c||^2 - r^2      (> 0 outside the circle, < 0 inside)

The discrete CBF condition between steps k and k+1 (eq. 19, with the obstacle
taken where it is at each of those steps) is

    h(p_{k+1}, c_{k+1}, r) - h(p_k, c_k, r) + gamma h(p_k, c_k, r) >= 0.

Every function broadcasts over leading axes, so the controller, the fallback,
the verification suite and the run metrics all use these same lines.
"""

from __future__ import annotations

import numpy as np


def keep_out_barrier(p: np.ndarray, c: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """h(p, c, r) [m^2]. p, c: (..., 2) [m]; r: (...) [m] -> (...)."""
    d = np.asarray(p, dtype=float) - np.asarray(c, dtype=float)
    return np.sum(d * d, axis=-1) - np.square(r)


def keep_out_barrier_gradient(p: np.ndarray, c: np.ndarray) -> np.ndarray:
    """dh/dp = 2 (p - c) [m], shape (..., 2); dh/dc is its negative."""
    return 2.0 * (np.asarray(p, dtype=float) - np.asarray(c, dtype=float))


def dcbf_residual(h_now: np.ndarray, h_next: np.ndarray, gamma: float) -> np.ndarray:
    """h_{k+1} - (1 - gamma) h_k; the condition (19) holds where this is >= 0."""
    return np.asarray(h_next) - (1.0 - gamma) * np.asarray(h_now)


def dcbf_quadratic_form(gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The DCBF residual as 0.5 y' Q y + b' y, for the MPC's QuadraticConstraint.

    With y = [p_k, p_{k+1}, c_k, c_{k+1}, r^2] (shape (9,)), this equals
    ``dcbf_residual(keep_out_barrier(p_k, c_k, r), keep_out_barrier(p_{k+1}, c_{k+1}, r), gamma)``.
    Returns Q (9, 9) and b (9,).
    """
    decay = 1.0 - gamma
    distance_form = np.block([[np.eye(2), -np.eye(2)], [-np.eye(2), np.eye(2)]])  # ||a - c||^2 on [a, c]
    Q = np.zeros((9, 9))
    now, nxt = [0, 1, 4, 5], [2, 3, 6, 7]
    Q[np.ix_(nxt, nxt)] = 2.0 * distance_form
    Q[np.ix_(now, now)] = -2.0 * decay * distance_form
    b = np.zeros(9)
    b[8] = decay - 1.0
    return Q, b


def robust_dcbf_margin(
    distance_now: np.ndarray,
    relative_motion: np.ndarray,
    distance_next: np.ndarray,
    gamma: float,
    *,
    arrival_error: np.ndarray | float,
    step_error: np.ndarray | float,
) -> np.ndarray:
    """How much the predicted residual h(p_1, c_1) - (1 - gamma) h(p_0, c_0) must exceed 0 for (19) to hold for
    the true positions too, p_0 and the step p_1 - p_0 each missed by at most a bound.

    A common shift e of both positions changes the residual by 2 e . (gamma (p_0 - c_0) + (p_1 - p_0) - (c_1 -
    c_0)) + gamma |e|^2, and a miss f of the step changes ||p_1 - c_1||^2 by at least -2 ||p_1 + e - c_1|| |f|: so
    2 e_0 (gamma d_0 + m) + 2 (d_1 + e_0) e_step. Shapes broadcast.

    Args:
      distance_now: d_0 = ||p_0 - c_0|| [m], or an upper bound.
      relative_motion: m = ||(p_1 - p_0) - (c_1 - c_0)|| [m], or an upper bound.
      distance_next: d_1 = ||p_1 - c_1|| [m], or an upper bound.
      gamma: the decay rate of (19).
      arrival_error: e_0, how far p_0 may be missed [m].
      step_error: e_step, how far the step p_1 - p_0 may be missed [m].

    Returns:
      The margin [m^2], in the arguments' broadcast shape.
    """
    e0, step = np.asarray(arrival_error), np.asarray(step_error)
    return (
        2.0 * e0 * (gamma * np.asarray(distance_now) + np.asarray(relative_motion))
        + 2.0 * (np.asarray(distance_next) + e0) * step
    )


def robust_dcbf_margin_rates(
    distance_now: np.ndarray,
    relative_motion: np.ndarray,
    distance_next: np.ndarray,
    gamma: float,
    *,
    step_error_max: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """(c_0, c_step) with ``robust_dcbf_margin(..., arrival_error=e_0, step_error=e_step) <= c_0 e_0 + c_step
    e_step`` for every e_step <= ``step_error_max``: the margin linear in the misses (its one product, 2 e_0
    e_step, bounded by 2 e_0 step_error_max), for a solver whose first command sets the misses. Shapes broadcast.
    """
    c_0 = 2.0 * (gamma * np.asarray(distance_now) + np.asarray(relative_motion) + np.asarray(step_error_max))
    return c_0, 2.0 * np.asarray(distance_next)


def robust_dcbf_margin_affine(
    distance_now: np.ndarray,
    relative_motion: np.ndarray,
    distance_next: np.ndarray,
    gamma: float,
    *,
    arrival_error: tuple[float, np.ndarray],
    step_error: tuple[float, np.ndarray],
    step_error_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """An upper bound on ``robust_dcbf_margin`` affine in the first command's change |du| (2,), for misses that
    are: e_0 = a + b . |du| and e_step = c + d . |du|, given as (a, b) and (c, d), with e_step at most
    ``step_error_max`` (``robust_dcbf_margin_rates``). Distances (M,).

    Returns:
      The margin at no change (M,) [m^2] and its growth per unit |dv|, |d omega| (M, 2).
    """
    rate_0, rate_step = robust_dcbf_margin_rates(
        distance_now, relative_motion, distance_next, gamma, step_error_max=step_error_max
    )
    (arrival, arrival_rate), (step, step_rate) = arrival_error, step_error
    return rate_0 * arrival + rate_step * step, np.outer(rate_0, arrival_rate) + np.outer(rate_step, step_rate)


def clearance(p: np.ndarray, c: np.ndarray, r: np.ndarray | float) -> np.ndarray:
    """Signed distance [m] from p to the keep-out circle: ||p - c|| - r."""
    return np.linalg.norm(np.asarray(p, dtype=float) - np.asarray(c, dtype=float), axis=-1) - np.asarray(r)
