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
slides around the circle. The circles modulate it in turn, the nearest last, so
that on a guard circle the flow never points into it. Near head-on (the goal within ``_HEAD_ON`` of
straight behind the obstacle) the side is the one of the point
``_SIDE_LOOKAHEAD_M`` ahead of the robot, where it will be in a moment: this
gives the choice hysteresis. Without it, a robot meeting an oncoming obstacle
has its reference flip sides each step as the geometry crosses the symmetric
line, and it backs away in front of the obstacle instead of passing it. The blend
weight rises from 0 at ``guard_distance`` outside the guard circle to 1 on
it, so the reference is continuous. Moving obstacles are taken where they are
predicted where the robot would meet them: at each reference instant, an
obstacle's centre is predicted a further lead time ahead, the time to close
the gap to its guard circle at the robot's top speed plus the obstacle's
approach speed (capped at ``meeting_lead_max_s``). Without the lead, an
oncoming obstacle is avoided where it is, too late to pass it.

With ``pass_behind_movers`` a moving circle modulates the flow relative to it
(the robot's top speed along the flow, less the circle's velocity; its
velocity added back after), and near head-on one at least half the robot's
speed is passed behind, against its motion. Modulated where it is, a mover
nearly as fast as the robot that comes at it from the goal's side has its guard
circle's tangent lead the robot across its front and ahead of it, for as long
as it keeps coming.

The flow heads for the goal only where the way there is free of static guard
circles; otherwise for the first waypoint of the shortest route around them
(routing.py), computed once per plan from the point ``_SIDE_LOOKAHEAD_M``
ahead of the robot (from the robot itself, the route flips between two
near-equal ways step after step, and the robot spins where they part). Among overlapping
circles the local flow alone has saddles where the robot stalls.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from drake_mpccbf.config.schema import PlannerConfig, Scenario
from drake_mpccbf.planning.routing import first_waypoint
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.robot.kinematics import COMMAND_RESOLUTION, unicycle_step, wrap_angle
from drake_mpccbf.robot.limits import RobotLimits

_STATIC_SPEED = 0.03  # [m/s] obstacles slower than this are routed around (routing.py); above LiDAR velocity noise
_HEAD_ON = 0.35  # |tangential| / |flow| (about sin 20 deg) below which the side is chosen from ahead
_SIDE_LOOKAHEAD_M = 0.2  # [m] ahead of the robot along its heading
_BEHIND = 0.2  # near head-on, a moving circle is passed behind once this much of its velocity crosses the tangent
# A circle slower than this fraction of the robot's top speed is not passed behind: its side is chosen as a static
# one's. Passing behind a slow mover means waiting seconds for it, and the side switches where the head-on band
# ends (the natural side is often its front): the robot dithered on the line for 10-15 s (campaign mixed #10,
# #42, #97 on the Burger, LiDAR: movers at 0.055-0.081 m/s, and a static obstacle whose 3 mm/s of LiDAR velocity
# noise chose its side).
_BEHIND_SPEED_FRACTION = 0.5
_GOAL_CLEARANCE_M = 0.05  # [m] a guard circle ends at least this short of the goal
_GUARD_GROWTH_MAX_M = 0.3  # [m] cap on the guard's growth: a fast obstacle's huge guard circle only diverts the robot
# [rad] A heading about pi off is turned the way the robot already turns within this band of pi (counter-clockwise
# from rest): the wrapped error flips sign across pi, and a robot with a lagging response (the Burger's 0.155 s)
# that overshoots it is sent back each step, a 2-cycle that never turns (campaign head_on #10 and #39 on the Burger,
# oracle: deadlocked at the goal position; mixed #95, LiDAR: spun in place 10 s with its waypoint behind it).
_TURN_SIDE_BAND = 0.5
TURN_IN_PLACE_FRACTION = 0.5  # of the goal tolerance: within it of the goal position, the law only turns


def turn_in_place_radius(gains: PlannerConfig, goal_tolerance: float) -> float:
    """How near the goal position [m] the planner stops driving and only turns to the goal heading, with
    ``gains.turn_in_place`` (else 0: the paper's law alone). The final pose error is then at most this distance
    and a heading error that turning removes at up to omega_max, inside ``goal_tolerance`` [m, rad] once
    |heading error| < sqrt(tolerance^2 - distance^2). The law alone curls in: its speed k_rho e fades with the
    distance while the heading error is still large (on the Burger, 5-8 s for the last 0.1 m and 0.3-1.3 rad in
    the campaign's late runs)."""
    return TURN_IN_PLACE_FRACTION * goal_tolerance if gains.turn_in_place else 0.0


def turn_through(error: float, turning: float) -> float:
    """The heading error [rad] to turn through for a wrapped one ``error`` in [-pi, pi]: within ``_TURN_SIDE_BAND``
    of pi, the one on the side of ``turning`` [rad/s], the robot's turn rate now (counter-clockwise from 0)."""
    if abs(error) > math.pi - _TURN_SIDE_BAND:
        if turning < 0.0 and error > 0.0:
            return error - 2.0 * math.pi
        if turning >= 0.0 and error < 0.0:
            return error + 2.0 * math.pi
    return error


def go_to_pose_command(
    z: np.ndarray,
    goal: np.ndarray,
    gains: PlannerConfig,
    limits: RobotLimits,
    *,
    turn_within: float = 0.0,
    turning: float = 0.0,
) -> np.ndarray:
    """The go-to-pose law at pose z (3,) toward goal (3,) -> [v, omega] (2,); within ``turn_within`` [m] of the
    goal position it only turns to the goal heading, about pi off the way of ``turning`` [rad/s] (``turn_through``,
    ``turn_in_place_radius``)."""
    # Scalar math (not numpy) on purpose: this runs N times per control step.
    dx, dy = float(goal[0] - z[0]), float(goal[1] - z[1])
    distance = math.hypot(dx, dy)

    # Only the heading is corrected once the law's speed k_rho e drops under what the robot resolves, or once
    # both its inputs do: below it, the TurtleBot3 truncates the command to zero and the robot would stall short
    # of the goal, heading off (campaign head_on #6 on the turtlebot3 plant: 2 cm from the goal, 1.7 rad off,
    # commanded (0.0095, -0.0009) for good).
    def heading_only() -> np.ndarray:
        error = turn_through(float(wrap_angle(goal[2] - z[2])), turning)
        return _scale_into_limits(np.array([0.0, gains.k_alpha * error]), limits)

    if gains.k_rho * distance < COMMAND_RESOLUTION or distance < turn_within:
        return heading_only()
    bearing = math.atan2(dy, dx)
    alpha = float(wrap_angle(bearing - z[2]))
    beta = float(wrap_angle(bearing - goal[2]))
    sinc = math.sin(alpha) / alpha if alpha != 0.0 else 1.0  # sin(alpha) / alpha
    v = gains.k_rho * distance * math.cos(alpha)
    omega = gains.k_alpha * alpha + gains.k_rho * math.cos(alpha) * sinc * (alpha + gains.k_beta * beta)
    # Both inputs scaled by one factor only rescale time: the law's path, which converges, is kept.
    speedup = gains.approach_speed_min / (gains.k_rho * distance)
    if speedup > 1.0:
        v, omega = speedup * v, speedup * omega
    if abs(v) < COMMAND_RESOLUTION and abs(omega) < COMMAND_RESOLUTION:
        return heading_only()
    return _scale_into_limits(np.array([v, omega]), limits)


def _scale_into_limits(u: np.ndarray, limits: RobotLimits) -> np.ndarray:
    return u * limits.scale_into(u)


def guidance_flow(
    p: np.ndarray,
    goal_xy: np.ndarray,
    centres: np.ndarray,
    guard_radii: np.ndarray,
    *,
    heading: float | None = None,
    velocities: np.ndarray | None = None,
    speed: float = 0.0,
    velocity_reach: float = math.inf,
) -> np.ndarray:
    """Unit direction (2,) from p (2,) toward goal_xy, modulated around circles (M, 2), (M,) [m].

    ``heading`` [rad] places the point whose side of a near head-on obstacle is taken (none: the robot's own).
    ``velocities`` (M, 2) [m/s] of moving circles, with the robot's ``speed`` [m/s]: a moving circle modulates
    the flow relative to it, speed times the direction less its velocity (direction turned, size kept), and its
    velocity is added back (Khansari-Zadeh and Billard 2012, moving obstacles). Near head-on it is passed behind
    once ``_BEHIND`` of its velocity crosses the tangent, if it moves at ``_BEHIND_SPEED_FRACTION`` of the robot's
    speed or more. Where it is, a circle coming at the robot leads it across its front and ahead of itself;
    relative to it the robot steps off its path and lets it pass.

    The velocity of a circle faster than the robot counts in full on its guard circle and fades linearly to nothing
    ``velocity_reach`` [m] outside it: the relative flow is then mostly its velocity reversed, and from far off it
    turned the flow round (campaign mixed #42 on the Burger: a mover 1.2 m outside its guard circle, on a path 2 m
    to the side, made the robot spin in place for 5 s). A slower circle's velocity counts at any distance.
    """
    # Scalar math (not numpy) on purpose, as in go_to_pose_command: this runs N times per control step, per
    # obstacle. The sums and square roots are numpy's 2-vector norm and dot product, bit for bit.
    px, py = float(p[0]), float(p[1])
    fx, fy = float(goal_xy[0]) - px, float(goal_xy[1]) - py
    norm = math.sqrt(fx * fx + fy * fy)
    if norm < 1e-9:
        return np.zeros(2)
    fx, fy = fx / norm, fy / norm
    centres = np.asarray(centres, dtype=float)
    moving = np.zeros((len(centres), 2)) if velocities is None else np.asarray(velocities, dtype=float)
    circles = list(
        zip(range(len(centres)), centres.tolist(), np.asarray(guard_radii).tolist(), moving.tolist(), strict=True)
    )
    # Nearest guard circle last: each modulation bends the flow of the ones before it, so the one the robot is
    # on must have the last word (tangent there). In index order a farther circle ahead could bend the flow back
    # into a nearer one, and the robot would stand on that circle for good (crowded, tests/test_reference_planner.py).
    circles.sort(key=lambda c: math.hypot(px - c[1][0], py - c[1][1]) - c[2], reverse=True)
    for j, (cx, cy), radius, (vx, vy) in circles:
        ox, oy = px - cx, py - cy
        distance = max(math.sqrt(ox * ox + oy * oy), 1e-9)
        nx, ny = ox / distance, oy / distance  # the normal; the tangent is (-ny, nx)
        if math.hypot(vx, vy) > speed:
            reach = min(max(1.0 - (distance - radius) / velocity_reach, 0.0), 1.0)
            vx, vy = reach * vx, reach * vy
        relative = (vx != 0.0 or vy != 0.0) and speed > 0.0
        if relative:  # the velocity relative to the circle: its direction is modulated, its size kept
            rx, ry = speed * fx - vx, speed * fy - vy
            relative_speed = math.sqrt(rx * rx + ry * ry)
            if relative_speed < 1e-9:
                continue  # keeping pace with it
            fx, fy = rx / relative_speed, ry / relative_speed
        along_normal, along_tangent = fx * nx + fy * ny, fx * -ny + fy * nx
        if along_normal >= 0.0:  # moving away: no modulation (no "tail" behind the obstacle)
            if relative:
                fx, fy = _unit_flow(relative_speed * fx + vx, relative_speed * fy + vy)
            continue
        inverse_ratio = min(radius / distance, 1.0)  # 1/G, saturated on and inside the guard circle
        if abs(along_tangent) < _HEAD_ON:
            side = float(np.sign(along_tangent))
            if heading is not None:
                side = _side_of(_point_ahead(p, heading), goal_xy, centres[j])
            crossing = -ny * vx + nx * vy  # the circle's velocity along the tangent
            passed_behind = relative and math.hypot(vx, vy) >= _BEHIND_SPEED_FRACTION * speed
            if passed_behind and abs(crossing) > _BEHIND * math.hypot(vx, vy):
                side = -math.copysign(1.0, crossing)  # behind it, not across its front
            along_tangent = (side if side != 0.0 else 1.0) * max(abs(along_tangent), 0.05)  # exact head-on: CCW
        normal_part, tangent_part = (1.0 - inverse_ratio) * along_normal, (1.0 + inverse_ratio) * along_tangent
        fx, fy = normal_part * nx + tangent_part * -ny, normal_part * ny + tangent_part * nx
        fx, fy = _unit_flow(fx, fy)
        if relative:
            fx, fy = _unit_flow(relative_speed * fx + vx, relative_speed * fy + vy)
    return np.array([fx, fy])


def _unit_flow(fx: float, fy: float) -> tuple[float, float]:
    """(fx, fy) scaled to unit length (a zero flow stays put)."""
    norm = max(math.sqrt(fx * fx + fy * fy), 1e-12)
    return fx / norm, fy / norm


def _point_ahead(p: np.ndarray, heading: float) -> np.ndarray:
    """The point (2,) ``_SIDE_LOOKAHEAD_M`` ahead of p (2,) along heading [rad]: where sides and routes are chosen."""
    return p + _SIDE_LOOKAHEAD_M * np.array([np.cos(heading), np.sin(heading)])


def _side_of(point: np.ndarray, goal_xy: np.ndarray, centre: np.ndarray) -> float:
    """+1 where the way from point (2,) to goal_xy passes centre (2,) counter-clockwise, -1 clockwise, 0 on it."""
    offset, to_goal = point - centre, np.asarray(goal_xy, dtype=float) - point
    return float(np.sign(offset[0] * to_goal[1] - offset[1] * to_goal[0]))


def _avoidance_weight(
    p: np.ndarray, goal_xy: np.ndarray, centres: np.ndarray, guard_radii: np.ndarray, guard_distance: float
) -> float:
    """0 far from every obstacle ahead, 1 on a guard circle ahead."""
    px, py = float(p[0]), float(p[1])
    gx, gy = float(goal_xy[0]) - px, float(goal_xy[1]) - py
    goal_distance = math.hypot(gx, gy)
    weight = 0.0
    for (cx, cy), radius in zip(np.asarray(centres).tolist(), np.asarray(guard_radii).tolist(), strict=True):
        ox, oy = cx - px, cy - py
        distance = math.hypot(ox, oy)
        if ox * gx + oy * gy > 0.0 and distance < goal_distance + radius:  # ahead
            weight = max(weight, min(max(1.0 - (distance - radius) / guard_distance, 0.0), 1.0))
    return weight


def reference_command(
    z: np.ndarray,
    goal: np.ndarray,
    centres: np.ndarray,
    guard_radii: np.ndarray,
    *,
    gains: PlannerConfig,
    limits: RobotLimits,
    waypoint: Callable[[], np.ndarray] | None = None,
    turn_within: float = 0.0,
    velocities: np.ndarray | None = None,
    turning: float = 0.0,
) -> np.ndarray:
    """The planner's command at pose ``z``: the go-to-pose law, blended near obstacles with the guidance flow.

    Args:
      z: the pose [x, y, theta] (3,) [m, m, rad].
      goal: the goal pose (3,) [m, m, rad].
      centres: obstacle centres (M, 2) [m], where the robot would meet them.
      guard_radii: their guard radii (M,) [m].
      gains: the planner's gains.
      limits: the input set the command is scaled into.
      waypoint: near obstacles the flow heads for ``waypoint()`` (2,) [m] (routing.py), called only there;
        default: the goal.
      turn_within: the law only turns within this distance of the goal [m] (``turn_in_place_radius``).
      velocities: the obstacles' velocities (M, 2) [m/s]: the flow passes a moving one relative to it
        (``guidance_flow``); None: all static.
      turning: the robot's turn rate [rad/s] at ``z``: a heading about pi off the goal's or the flow's is turned
        that way (``turn_through``).

    Returns:
      The command [v, omega] (2,) [m/s, rad/s].
    """
    u_goal = go_to_pose_command(z, goal, gains, limits, turn_within=turn_within, turning=turning)
    weight = _avoidance_weight(z[:2], goal[:2], centres, guard_radii, gains.guard_distance)
    if weight == 0.0:
        return u_goal
    target = goal[:2] if waypoint is None else waypoint()
    flow = guidance_flow(
        z[:2],
        target,
        centres,
        guard_radii,
        heading=z[2],
        velocities=velocities,
        speed=limits.speed_max(),
        velocity_reach=gains.guard_distance,
    )
    heading_error = turn_through(float(wrap_angle(np.arctan2(flow[1], flow[0]) - z[2])), turning)
    u_flow = _scale_into_limits(
        np.array([limits.v_max * max(np.cos(heading_error), 0.0), gains.k_alpha * heading_error]), limits
    )
    return _scale_into_limits((1.0 - weight) * u_goal + weight * u_flow, limits)


def meeting_centres(
    p: np.ndarray,
    centres: np.ndarray,
    velocities: np.ndarray,
    guard_radii: np.ndarray,
    *,
    robot_speed: float,
    max_lead_s: float,
) -> np.ndarray:
    """Obstacle centres predicted to when a robot at ``p`` could reach their guard circles.

    The lead is gap / (robot_speed + approach speed), in [0, max_lead_s]. Static obstacles stay put.

    Args:
      p: the robot's position (2,) [m].
      centres: obstacle centres (M, 2) [m] now.
      velocities: their velocities (M, 2) [m/s].
      guard_radii: their guard radii (M,) [m].
      robot_speed: the robot's top speed [m/s].
      max_lead_s: the longest lead [s].

    Returns:
      The centres (M, 2) [m] where the robot would meet the obstacles.
    """
    offsets = np.asarray(centres, dtype=float) - p
    distances = np.hypot(offsets[:, 0], offsets[:, 1]).tolist()  # numpy's hypot (C's), not math.hypot: bit for bit
    met = []
    for (cx, cy), (ox, oy), distance, (vx, vy), radius in zip(
        np.asarray(centres).tolist(),
        offsets.tolist(),
        distances,
        np.asarray(velocities).tolist(),
        np.asarray(guard_radii).tolist(),
        strict=True,
    ):
        distance = max(distance, 1e-9)
        approach = max(-(vx * ox + vy * oy) / distance, 0.0)
        lead = min(max(distance - radius, 0.0) / (robot_speed + approach), max_lead_s)
        met.append((cx + lead * vx, cy + lead * vy))
    return np.array(met, dtype=float).reshape(-1, 2)


def plan_reference(
    z0: np.ndarray,
    goal: np.ndarray,
    t0: float,
    obstacles: ObstacleList,
    keep_out_radii: np.ndarray,
    *,
    dt: float,
    horizon: int,
    gains: PlannerConfig,
    limits: RobotLimits,
    turn_within: float = 0.0,
    turning: float = 0.0,
) -> ReferenceTrajectory:
    """Roll the planner out for ``horizon`` steps of ``dt`` from pose ``z0`` at time ``t0``.

    The guard circles are the keep-out circles grown by ``gains.guard_margin`` and, for a moving obstacle, by the
    distance it covers in ``gains.guard_growth_s``. With ``gains.pass_behind_movers`` the flow passes a moving one
    relative to it, behind it (``guidance_flow``).

    Args:
      z0: the pose [x, y, theta] (3,) [m, m, rad] at ``t0``.
      goal: the goal pose (3,) [m, m, rad].
      t0: the time of the first step [s].
      obstacles: the obstacles the planner avoids (M of them).
      keep_out_radii: the controller's keep-out radii (M,) [m] of ``obstacles``
        (``control.policy.keep_out_radii``); required, since a planner that guards zero radii leads the robot
        into the keep-out.
      dt: the step [s].
      horizon: the number of steps N.
      gains: the planner's gains.
      limits: the input set the commands are scaled into.
      turn_within: within this distance of the goal position [m] the law only turns to the goal heading
        (``turn_in_place_radius`` of the goal tolerance; 0: the law alone).
      turning: the robot's turn rate [rad/s] at ``t0`` (its command in flight): a heading about pi off is turned
        that way at the first step, and at each later one the way the step before it turned (``turn_through``).

    Returns:
      The reference at t0 + k dt, k = 0..N: states (N + 1, 3), inputs (N, 2).
    """
    if len(keep_out_radii) != len(obstacles):
        raise ValueError(f"keep_out_radii has {len(keep_out_radii)} entries for {len(obstacles)} obstacles")
    times = t0 + dt * np.arange(horizon + 1)
    centres = obstacles.predicted_centres(times)
    velocities = obstacles.velocities()
    guard_radii = (
        np.asarray(keep_out_radii, dtype=float)
        + gains.guard_margin
        + np.minimum(gains.guard_growth_s * np.linalg.norm(velocities, axis=1), _GUARD_GROWTH_MAX_M)
    )
    # A goal in a static obstacle's guard band (outside its keep-out) is legitimate: shrink that guard circle to
    # leave the goal outside it, or the flow never lets the robot settle there (its heading chatters at the goal).
    static = np.linalg.norm(velocities, axis=1) < _STATIC_SPEED
    goal_distances = np.linalg.norm(centres[0] - goal[:2], axis=1) - _GOAL_CLEARANCE_M
    shrunk = np.maximum(np.minimum(guard_radii, goal_distances), keep_out_radii)
    guard_radii = np.where(static, shrunk, guard_radii)
    states = np.empty((horizon + 1, 3))
    inputs = np.empty((horizon, 2))
    states[0] = z0
    # The route, found once per plan and only if some step comes near an obstacle.
    waypoint = functools.cache(
        lambda: first_waypoint(
            _point_ahead(z0[:2], z0[2]),
            goal[:2],
            centres[0][static],
            guard_radii[static],
            inner_radii=keep_out_radii[static],
        )
    )
    moving = bool(np.any(velocities))
    for k in range(horizon):
        meeting = centres[k]
        if moving:  # a static obstacle is met where it is
            meeting = meeting_centres(
                states[k, :2],
                centres[k],
                velocities,
                guard_radii,
                robot_speed=limits.speed_max(),
                max_lead_s=gains.meeting_lead_max_s,
            )
        inputs[k] = reference_command(
            states[k],
            goal,
            meeting,
            guard_radii,
            gains=gains,
            limits=limits,
            waypoint=waypoint,
            turn_within=turn_within,
            velocities=velocities if moving and gains.pass_behind_movers else None,
            turning=turning if k == 0 else float(inputs[k - 1, 1]),
        )
        states[k + 1] = unicycle_step(states[k], inputs[k], dt)
    return ReferenceTrajectory(times=times, states=states, inputs=inputs)


def scenario_reference(
    scenario: Scenario, z0: np.ndarray, t0: float, obstacles: ObstacleList, keep_out_radii: np.ndarray
) -> ReferenceTrajectory:
    """``plan_reference`` from pose z0 (3,) at t0 [s] with the scenario's goal, controller step and horizon, planner
    gains, limits and turn-in-place band, as from rest; ``keep_out_radii`` (M,) [m] of ``obstacles``."""
    c = scenario.controller
    return plan_reference(
        z0,
        scenario.goal.as_array(),
        t0,
        obstacles,
        keep_out_radii,
        dt=c.dt,
        horizon=c.horizon,
        gains=scenario.planner,
        limits=scenario.robot,
        turn_within=turn_in_place_radius(scenario.planner, scenario.goal_tolerance),
    )
