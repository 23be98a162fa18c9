"""Discrete unicycle kinematics of the differential-drive robot, eq. (1)-(3).

    z_{k+1} = z_k + dt * f(z_k) u_k,   f(z) = [[cos th, 0], [sin th, 0], [0, 1]]

with z = [x, y, theta] ([m, m, rad]) and u = [v, omega] ([m/s, rad/s]). The
paper writes eq. (1) with the sample period folded into u; here dt is explicit.
"""

from __future__ import annotations

import math

import numpy as np

FOOTPRINT_RADIUS_M = 0.105  # TurtleBot3 Burger: half the diagonal of its 138 x 178 mm footprint
WHEEL_SEPARATION_M = 0.160  # TurtleBot3 Burger: L, the OpenCR firmware's burger_info.wheel_separation
COMMAND_RESOLUTION = 0.01  # [m/s], [rad/s]: the TurtleBot3 truncates commands to this


def unicycle_step(z: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One step of eq. (1). z: (..., 3), u: (..., 2) -> (..., 3).

    Works on float arrays and on arrays of pydrake symbolic expressions (the
    MPC's dynamics constraint is built from this very function).
    """
    z = np.asarray(z)
    u = np.asarray(u)
    if z.shape == (3,) and u.shape == (2,) and z.dtype == np.float64 and u.dtype == np.float64 and math.isfinite(z[2]):
        # One float pose (the planner's roll-out, N times a step): scalar math, the same operations bit for bit
        # (tests/test_reference_planner.py pins them); an infinite heading takes numpy's path, which gives NaN.
        (x, y, theta), (v, omega), dt = z.tolist(), u.tolist(), float(dt)
        return np.array([x + dt * (v * math.cos(theta)), y + dt * (v * math.sin(theta)), theta + dt * omega])
    theta, v, omega = z[..., 2], u[..., 0], u[..., 1]
    return z + dt * np.stack([v * np.cos(theta), v * np.sin(theta), omega], axis=-1)


def unicycle_step_jacobians(z: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``unicycle_step``: A = dz+/dz (..., 3, 3), B = dz+/du (..., 3, 2)."""
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    theta, v = z[..., 2], u[..., 0]
    c, s = np.cos(theta), np.sin(theta)
    A = np.broadcast_to(np.eye(3), z.shape[:-1] + (3, 3)).copy()
    A[..., 0, 2] = -dt * v * s
    A[..., 1, 2] = dt * v * c
    B = np.zeros(z.shape[:-1] + (3, 2))
    B[..., 0, 0] = dt * c
    B[..., 1, 0] = dt * s
    B[..., 2, 1] = dt
    return A, B


def rollout(z0: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """States z_0..z_N from z0 (3,) under inputs (N, 2) -> (N + 1, 3)."""
    states = [np.asarray(z0, dtype=float)]
    for u in inputs:
        states.append(unicycle_step(states[-1], u, dt))
    return np.array(states)


def saturate(u: np.ndarray, v_max: float, omega_max: float) -> np.ndarray:
    """Clip [v, omega] (..., 2) to |v| <= v_max, |omega| <= omega_max."""
    u = np.asarray(u, dtype=float)
    return np.stack([np.clip(u[..., 0], -v_max, v_max), np.clip(u[..., 1], -omega_max, omega_max)], axis=-1)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles [rad] to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def pose_error(z: np.ndarray, z_goal: np.ndarray) -> np.ndarray:
    """z - z_goal with the heading error wrapped, shape (..., 3) [m, m, rad]."""
    error = np.asarray(z, dtype=float) - np.asarray(z_goal, dtype=float)
    error[..., 2] = wrap_angle(error[..., 2])
    return error
