"""The reference planner: a time-indexed reference motion toward the goal pose.

This is the paper's second contribution. Tracking the fixed goal pose with a
short horizon stalls in a nonholonomic local minimum (a lateral offset that
N steps cannot remove more cheaply than they cost). Instead, the MPC tracks a
motion that is kinematically feasible and converges to the goal from any
pose: the roll-out, over the horizon, of the Lyapunov-based go-to-pose law of
Aicardi, Casalino, Bicchi and Balestrino (IEEE RAM 1995). With e the distance
to the goal, alpha the bearing of the goal from the robot's heading and beta
the bearing of the robot's approach from the goal heading,

    v     = k_rho e cos(alpha)
    omega = k_alpha alpha + k_rho cos(alpha) sinc(alpha) (alpha + k_beta beta)

drives (e, alpha, beta) -> 0 for any k_rho, k_alpha, k_beta > 0, and may drive
backwards where the goal lies behind. Inputs are scaled jointly into the
limits so the path's curvature is kept.

Near an obstacle that lies ahead, that law alone would lead straight into the
keep-out circle, where the MPC can only brake (a deadlock). The planner then
blends in pure pursuit along a guidance flow: the straight-to-goal direction
modulated around every obstacle (Khansari-Zadeh and Billard, Auton. Robots
2012): its normal component toward an obstacle is scaled by 1 - 1/G and its
tangential one by 1 + 1/G, with G = distance / guard radius, so the flow
slides around the circle; head-on, it circulates counter-clockwise. The blend
weight rises from 0 at ``guard_distance`` outside the guard circle to 1 on
it, so the reference is continuous. Moving obstacles are taken where they are
predicted at each reference instant.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf.dynamics import unicycle_step, wrap_angle
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.scenario import PlannerConfig, RobotLimits

_AT_GOAL_M = 1e-4  # below this distance only the heading is corrected
_HEAD_ON = 0.05  # |tangential| / |flow| below which the flow is made to circulate


@dc.dataclass(frozen=True)
class ReferenceTrajectory:
    """A reference motion sampled at the controller's steps.

    Attributes:
      times: absolute times t + k dt, shape (N + 1,) [s].
      states: reference poses [x, y, theta], shape (N + 1, 3); theta is
        continuous along the trajectory (not wrapped) [m, m, rad].
      inputs: reference inputs [v, omega], shape (N, 2) [m/s, rad/s].
    """

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray


def go_to_pose_command(z: np.ndarray, goal: np.ndarray, gains: PlannerConfig, limits: RobotLimits) -> np.ndarray:
    """The go-to-pose law at pose z (3,) toward goal (3,) -> [v, omega] (2,)."""
    dx, dy = goal[0] - z[0], goal[1] - z[1]
    distance = np.hypot(dx, dy)
    if distance < _AT_GOAL_M:
        u = np.array([0.0, -gains.k_alpha * wrap_angle(z[2] - goal[2])])
    else:
        bearing = np.arctan2(dy, dx)
        alpha = wrap_angle(bearing - z[2])
        beta = wrap_angle(bearing - goal[2])
        v = gains.k_rho * distance * np.cos(alpha)
        omega = gains.k_alpha * alpha + gains.k_rho * np.cos(alpha) * np.sinc(alpha / np.pi) * (
            alpha + gains.k_beta * beta
        )
        u = np.array([v, omega])
    return _scale_into_limits(u, limits)


def _scale_into_limits(u: np.ndarray, limits: RobotLimits) -> np.ndarray:
    scale = min(1.0, limits.v_max / max(abs(u[0]), 1e-12), limits.omega_max / max(abs(u[1]), 1e-12))
    return u * scale


def guidance_flow(p: np.ndarray, goal_xy: np.ndarray, centres: np.ndarray, guard_radii: np.ndarray) -> np.ndarray:
    """Unit direction (2,) from p (2,) toward goal_xy, modulated around circles (M, 2), (M,) [m]."""
    flow = np.asarray(goal_xy, dtype=float) - p
    norm = np.linalg.norm(flow)
    if norm < _AT_GOAL_M:
        return np.zeros(2)
    flow = flow / norm
    for centre, radius in zip(centres, guard_radii, strict=True):
        offset = p - centre
        distance = max(np.linalg.norm(offset), 1e-9)
        normal = offset / distance
        tangent = np.array([-normal[1], normal[0]])
        along_normal, along_tangent = flow @ normal, flow @ tangent
        if along_normal >= 0.0:
            continue  # moving away: no modulation (no "tail" behind the obstacle)
        inverse_ratio = min(radius / distance, 1.0)  # 1/G, saturated on and inside the guard circle
        if abs(along_tangent) < _HEAD_ON:
            along_tangent = _HEAD_ON
        flow = (1.0 - inverse_ratio) * along_normal * normal + (1.0 + inverse_ratio) * along_tangent * tangent
        flow = flow / max(np.linalg.norm(flow), 1e-12)
    return flow


def _avoidance_weight(
    p: np.ndarray, goal_xy: np.ndarray, centres: np.ndarray, guard_radii: np.ndarray, guard_distance: float
) -> float:
    """0 far from every obstacle ahead, 1 on a guard circle ahead."""
    to_goal = np.asarray(goal_xy, dtype=float) - p
    weight = 0.0
    for centre, radius in zip(centres, guard_radii, strict=True):
        offset = centre - p
        ahead = offset @ to_goal > 0.0 and np.linalg.norm(offset) < np.linalg.norm(to_goal) + radius
        if ahead:
            gap = np.linalg.norm(offset) - radius
            weight = max(weight, float(np.clip(1.0 - gap / guard_distance, 0.0, 1.0)))
    return weight


def reference_command(
    z: np.ndarray,
    goal: np.ndarray,
    centres: np.ndarray,
    guard_radii: np.ndarray,
    gains: PlannerConfig,
    limits: RobotLimits,
) -> np.ndarray:
    """The planner's command [v, omega] (2,) at pose z (3,), obstacles at (M, 2) with guard radii (M,)."""
    u_goal = go_to_pose_command(z, goal, gains, limits)
    weight = _avoidance_weight(z[:2], goal[:2], centres, guard_radii, gains.guard_distance)
    if weight == 0.0:
        return u_goal
    flow = guidance_flow(z[:2], goal[:2], centres, guard_radii)
    heading_error = wrap_angle(np.arctan2(flow[1], flow[0]) - z[2])
    u_flow = _scale_into_limits(
        np.array([limits.v_max * max(np.cos(heading_error), 0.0), gains.k_alpha * heading_error]), limits
    )
    return _scale_into_limits((1.0 - weight) * u_goal + weight * u_flow, limits)


def plan_reference(
    z0: np.ndarray,
    goal: np.ndarray,
    t0: float,
    dt: float,
    horizon: int,
    gains: PlannerConfig,
    limits: RobotLimits,
    obstacles: ObstacleList | None = None,
    keep_out_radii: np.ndarray | None = None,
) -> ReferenceTrajectory:
    """Roll the planner out for ``horizon`` steps of dt from pose z0 at time t0.

    ``keep_out_radii`` (M,) [m] are the controller's keep-out radii of
    ``obstacles``; the planner's guard circles add ``gains.guard_margin``.
    """
    obstacles = ObstacleList() if obstacles is None else obstacles
    keep_out_radii = np.zeros(len(obstacles)) if keep_out_radii is None else keep_out_radii
    times = t0 + dt * np.arange(horizon + 1)
    centres = obstacles.predicted_centres(times)
    guard_radii = np.asarray(keep_out_radii, dtype=float) + gains.guard_margin
    states = np.empty((horizon + 1, 3))
    inputs = np.empty((horizon, 2))
    states[0] = z0
    for k in range(horizon):
        inputs[k] = reference_command(states[k], goal, centres[k], guard_radii, gains, limits)
        states[k + 1] = unicycle_step(states[k], inputs[k], dt)
    return ReferenceTrajectory(times=times, states=states, inputs=inputs)
