"""What every MPC-CBF solver mode shares: the problem interface, one step's data and the reference shortcut.

A solver mode (``nlp.MpcCbfProblem``: IPOPT or SNOPT on one NLP; ``sqp.MpcCbfSqpProblem``: sequential QPs)
solves eq. (20)-(26) from ``MpcStepData``: the measured pose, the planner's targets and the obstacles the
DCBF rows constrain, with the keep-out radii the policy computed once for the step.

A step whose reference already meets every constraint is answered with the
reference itself, the optimum (cost 0), without calling the solver
(``reference_is_feasible``, ``controller.accept_feasible_reference``).
"""

from __future__ import annotations

import dataclasses as dc
import time
import typing

import numpy as np

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, robust_dcbf_margin_affine
from drake_mpccbf.config.schema import ControllerConfig, Workspace
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.robot.kinematics import unicycle_step, wrap_angle
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse, FirstStepMisses, rollout_with_response
from drake_mpccbf.viability.kernel import KernelTables, proven_step_residuals, viability_values

REFERENCE_FEASIBLE = "reference feasible"  # the status of a step that sent the planner's reference without a solve
# The status of a solve IPOPT stopped at its CPU cap (controller.max_solve_time_s): the iterate it stopped at depends
# on the machine's speed, so the closed loop after it does too (docs/results/campaign-time.md).
CPU_TIME_CAP = "CPU time cap"


@dc.dataclass(frozen=True)
class MpcSolution:
    """One solve of the MPC-CBF problem.

    Attributes:
      success: the solver reported an optimal (or acceptable) point.
      status: the solver's result code, e.g. ``kSolutionFound``.
      states: predicted poses z_0..z_N, shape (N + 1, 3).
      inputs: planned inputs u_0..u_{N-1}, shape (N, 2).
      cost: optimal value of eq. (20).
      solve_time_s: wall-clock time of the solver call [s].
      obstacle_slots: indices into the obstacle list that were constrained, shape (M',).
    """

    success: bool
    status: str
    states: np.ndarray
    inputs: np.ndarray
    cost: float
    solve_time_s: float
    obstacle_slots: np.ndarray


def shifted_plan(states: np.ndarray, inputs: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A plan (N + 1, 3), (N, 2) advanced one step: the last input is repeated."""
    inputs = np.vstack([inputs[1:], inputs[-1:]])
    states = np.vstack([states[1:], unicycle_step(states[-1], inputs[-1], dt)])
    return states, inputs


@dc.dataclass(frozen=True)
class MpcStepData:
    """What one solve is asked, the same for every solver mode.

    Attributes:
      z0: measured pose, shape (3,).
      target_states: the planner's poses for z_0..z_N, heading unwrapped next to z0's, shape (N + 1, 3).
      target_inputs: the planner's inputs for u_0..u_{N-1}, shape (N, 2).
      centres: predicted centres of the K constrained obstacles at t + k dt, shape (N + 1, K, 2) [m].
      radii_squared: their squared keep-out radii, shape (K,) [m^2].
      slots: their indices in the obstacle list, nearest first, shape (K,).
      velocities: their velocities, shape (K, 2) [m/s] (the viability barrier's kernel speed and frame).
      distance_rows: whether each one's DCBF rows on h can bind within the horizon (``dcbf_can_bind``), shape
        (K,); the solver leaves the others out. All true with the distance barrier, whose other obstacles are
        not kept at all.
      velocity: the robot's body velocity [v, omega] as u_0 takes over, shape (2,) [m/s, rad/s]; it matters
        only with ``controller.response.lag_s`` > 0 (drake_mpccbf.robot.model).
      first_row_bounds: the lower bounds of each obstacle's first DCBF row on h, shape (K,) [m^2]: 0, or with a
        model error bound what keeps (19) for every pose within it (``barriers.robust_dcbf_margin``) when u_0
        holds the command in flight.
      first_row_slopes: how those bounds grow with u_0's change from the command in flight, per unit |dv| and
        |d omega|, shape (K, 2) [m^2 s/m, m^2 s/rad] (``robot.model.FirstStepMisses``; zeros without a bound).
      first_row_bound_V, first_row_slope_V: the same for the first rows on V, per obstacle: (K,) [m], and (K, 2)
        [s, m s/rad].
      in_flight: the command in flight, shape (2,): u_0's change is taken from it.
      change_span: the largest change u_0 can make, shape (2,): the bounds at it hold for any u_0.
    """

    z0: np.ndarray
    target_states: np.ndarray
    target_inputs: np.ndarray
    centres: np.ndarray
    radii_squared: np.ndarray
    slots: np.ndarray
    velocities: np.ndarray
    distance_rows: np.ndarray
    velocity: np.ndarray
    first_row_bounds: np.ndarray
    first_row_bound_V: np.ndarray | None = None
    first_row_slopes: np.ndarray | None = None
    first_row_slope_V: np.ndarray | None = None
    in_flight: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    change_span: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        K = len(self.first_row_bounds)
        for name, shape in (("first_row_slopes", (K, 2)), ("first_row_bound_V", (K,)), ("first_row_slope_V", (K, 2))):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(shape))

    def first_row_margins(self, u0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The first rows' lower bounds on h (K,) [m^2] and on V (K,) [m] for first input u0 (2,); None: for any."""
        change = self.change_span if u0 is None else np.abs(np.asarray(u0, dtype=float) - self.in_flight)
        return (
            self.first_row_bounds + self.first_row_slopes @ change,
            self.first_row_bound_V + self.first_row_slope_V @ change,
        )

    def with_margins_for_any_first_input(self) -> MpcStepData:
        """These data with the first rows' bounds those of any u_0 (the largest change), and no slopes: for a
        solver that does not take u_0's change as a variable."""
        h, V = self.first_row_margins()
        return dc.replace(
            self,
            first_row_bounds=h,
            first_row_bound_V=V,
            first_row_slopes=np.zeros_like(self.first_row_slopes),
            first_row_slope_V=np.zeros_like(self.first_row_slope_V),
        )

    @property
    def target(self) -> np.ndarray:
        """[target_states, target_inputs] flattened row-major, shape (5N + 3,)."""
        return np.concatenate([self.target_states.ravel(), self.target_inputs.ravel()])


def mpc_step_data(
    z0: np.ndarray,
    reference: ReferenceTrajectory,
    obstacles: ObstacleList,
    radii: np.ndarray,
    *,
    config: ControllerConfig,
    limits: RobotLimits,
    velocity: np.ndarray | None = None,
    misses: FirstStepMisses | None = None,
    kernel: KernelTables | None = None,
) -> MpcStepData:
    """The targets and the obstacles one solve constrains.

    The nearest ``max_obstacles`` obstacles are kept. With ``drop_inactive_obstacles``, the distance rows that
    cannot bind anywhere within the horizon's reach (see ``dcbf_can_bind``) are left out: the optimum is the
    same with or without them. With the distance barrier such an obstacle is left out; with the viability
    barrier it stays, for its V rows (the bound is on h, not on V), without its distance rows.

    Args:
      z0: the measured pose, shape (3,).
      reference: the planner's reference; its times are the prediction instants.
      obstacles: the obstacles, predicted at constant velocity.
      radii: their keep-out radii, shape (M,) [m].
      config: the controller's settings (horizon, dt, gamma, max_obstacles, drop_inactive_obstacles, barrier).
      limits: the input set.
      velocity: the robot's body velocity [v, omega] as u_0 takes over, shape (2,) (None: at rest).
      misses: the first command's misses as they grow with its change from the command in flight: the first
        rows' lower bounds, affine in that change, then keep (19) for every pose within them
        (``barriers.robust_dcbf_margin_affine``, ``ModelError.viability_margin``).
      kernel: the viability barrier's tables, for the first rows' bound on V.

    Returns:
      The step's ``MpcStepData``. Raises ValueError where ``radii`` is not (M,).
    """
    z0 = np.asarray(z0, dtype=float)
    target = np.array(reference.states, dtype=float)
    target[:, 2] += z0[2] + wrap_angle(target[0, 2] - z0[2]) - target[0, 2]
    radii = np.asarray(radii, dtype=float)
    if radii.shape != (len(obstacles),):
        raise ValueError(f"radii has shape {radii.shape} for {len(obstacles)} obstacles")
    slots = obstacles.nearest(z0, radii, config.max_obstacles)
    centres = obstacles.predicted_centres(reference.times)[:, slots]
    speeds = np.linalg.norm(obstacles.velocities()[slots], axis=1)
    first_row_bounds, first_row_slopes = np.zeros(len(slots)), np.zeros((len(slots), 2))
    first_row_bound_V, first_row_slope_V = np.zeros(len(slots)), np.zeros((len(slots), 2))
    if misses is not None:
        # Upper bounds on what the margin takes: the step's motion relative to each obstacle, and the distance
        # one step later. The margin is linear in the misses, which are affine in u_0's change.
        distance = np.linalg.norm(centres[0] - z0[:2], axis=-1)
        motion = config.dt * (limits.speed_max() + speeds)
        base, per = misses.base, misses.per_change
        first_row_bounds, first_row_slopes = robust_dcbf_margin_affine(
            distance,
            motion,
            distance + motion,
            config.gamma,
            arrival_error=(base.arrival_position, per.arrival_position),
            step_error=(base.step_position, per.step_position),
            step_error_max=misses.worst().step_position,
        )
        if kernel is not None:  # per obstacle, its table's slopes
            slopes = [tuple(s) for s in kernel.slopes_for(obstacles.velocities()[slots])]
            first_row_bound_V = np.array([float(base.viability_margin(s, config.gamma)) for s in slopes])
            first_row_slope_V = np.array([per.viability_margin(s, config.gamma) for s in slopes]).reshape(-1, 2)
    in_flight = np.zeros(2) if misses is None else misses.in_flight
    span = np.zeros(2) if misses is None else misses.span
    binding = np.ones(len(slots), dtype=bool)
    if config.drop_inactive_obstacles and len(slots):
        binding = dcbf_can_bind(
            z0[:2],
            centres,
            radii[slots],
            speeds,
            dt=config.dt,
            v_max=limits.v_max,
            gamma=config.gamma,
            first_row_bounds=first_row_bounds + first_row_slopes @ span,  # for any u_0
        )
        if config.barrier == "distance":
            keep = binding
            slots, centres, binding, first_row_bounds, first_row_slopes, first_row_bound_V, first_row_slope_V = (
                slots[keep],
                centres[:, keep],
                keep[keep],
                first_row_bounds[keep],
                first_row_slopes[keep],
                first_row_bound_V[keep],
                first_row_slope_V[keep],
            )
    return MpcStepData(
        z0=z0,
        target_states=target,
        target_inputs=np.asarray(reference.inputs, dtype=float),
        centres=centres,
        radii_squared=radii[slots] ** 2,
        slots=slots,
        velocities=obstacles.velocities()[slots],
        distance_rows=binding,
        velocity=np.zeros(2) if velocity is None else np.asarray(velocity, dtype=float),
        first_row_bounds=first_row_bounds,
        first_row_bound_V=first_row_bound_V,
        first_row_slopes=first_row_slopes,
        first_row_slope_V=first_row_slope_V,
        in_flight=in_flight,
        change_span=span,
    )


def dcbf_can_bind(
    p0: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    speeds: np.ndarray,
    *,
    dt: float,
    v_max: float,
    gamma: float,
    first_row_bounds: np.ndarray | None = None,
) -> np.ndarray:
    """Whether an obstacle's DCBF rows can be active somewhere in the horizon.

    After k steps the robot is within k dt v_max of p0, so its distance to
    centre k is at least d_k = |c_k - p0| - k dt v_max. One step changes the
    distance by at most delta = dt (v_max + speed), so h by at most
    2 d delta + delta^2, and row k binds only where gamma h_k reaches that:
    gamma (d^2 - r^2) <= 2 d delta + 3 delta^2 (with margin) for some
    d >= d_k. The difference of the two sides is a parabola in d with its
    vertex at delta / gamma, so checking d = max(d_k, delta / gamma) decides.

    Args:
      p0: the robot's position, shape (2,) [m].
      centres: the obstacles' predicted centres at each step, shape (N + 1, K, 2) [m].
      radii: their keep-out radii, shape (K,) [m].
      speeds: their speeds, shape (K,) [m/s].
      dt: the step [s].
      v_max: the robot's top speed [m/s].
      gamma: the decay rate of (19).
      first_row_bounds: what the first row's bound is raised by from 0, shape (K,) [m^2] (``mpc_step_data``'s
        model error margins); the first row then binds where the slack reaches it. None: 0.

    Returns:
      Whether each obstacle's rows can bind, shape (K,).
    """
    steps = np.arange(centres.shape[0])[:, None]
    distance = np.linalg.norm(centres - np.asarray(p0)[None, None], axis=-1) - steps * dt * v_max
    delta = dt * (v_max + np.asarray(speeds))[None]
    d = np.maximum(distance, delta / gamma)
    slack = gamma * (d**2 - np.asarray(radii)[None] ** 2) - 2.0 * d * delta - 3.0 * delta**2
    if first_row_bounds is not None:
        slack[0] -= first_row_bounds
    return np.any(slack <= 0.0, axis=0)


def workspace_bounds(workspace: Workspace, z0: np.ndarray | None, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on p_1 .. p_N, flat (2 N,) [m]: the workspace box, grown to hold the robot's
    position z0[:2] where it is outside the box (a fallback command may have taken it there). A fixed box would
    make every solve infeasible from there on; the grown one lets the MPC bring the robot back."""
    lower, upper = np.array([workspace.x_min, workspace.y_min]), np.array([workspace.x_max, workspace.y_max])
    if z0 is not None:
        lower, upper = np.minimum(lower, z0[:2]), np.maximum(upper, z0[:2])
    return np.tile(lower, horizon), np.tile(upper, horizon)


def reference_is_feasible(
    data: MpcStepData,
    *,
    limits: RobotLimits,
    workspace: Workspace,
    dt: float,
    gamma: float,
    kernel: KernelTables | None = None,
    lag_s: float = 0.0,
) -> bool:
    """Whether the planner's reference (``data.target_*``) satisfies every constraint of eq. (21)-(26).

    Then it is the optimum: the cost (20) is a sum of weighted squares of the
    deviation from it, so its value 0 there is the least there is, and no
    solver is needed (``controller.accept_feasible_reference``). The planner
    rolls the reference out with ``unicycle_step`` from z0 and saturated inputs
    (with a response lag, the policy rolls it out again with the lag: ``rollout_with_response``),
    so only the workspace box (``workspace_bounds``) and the DCBF rows (eq. 26) can fail.

    Args:
      data: the step's data, with the reference as its targets.
      limits: the input set.
      workspace: the workspace box.
      dt: the step [s].
      gamma: the decay rate of (19).
      kernel: the viability barrier's tables: the DCBF rows on V must hold too, with the exact V.
      lag_s: the response lag [s] the reference's poses follow (0: eq. (1)).

    Returns:
      Whether the reference is feasible.
    """
    states, inputs = data.target_states, data.target_inputs
    means = inputs
    if lag_s > 0:
        _, means, _ = rollout_with_response(data.z0, CommandResponse(data.velocity, lag_s), inputs, dt)
    p = states[1:, :2].ravel()
    lower, upper = workspace_bounds(workspace, data.z0, len(inputs))
    first_bounds, first_bound_V = data.first_row_margins(inputs[0])
    h = keep_out_barrier(states[:, None, :2], data.centres, np.sqrt(data.radii_squared))  # (N + 1, K)
    feasible = bool(
        np.max(np.abs(states[0] - data.z0)) <= 1e-12
        and np.all(limits.contains(inputs, tolerance=1e-12))  # the input set, up to the planner's rounding
        and np.all(p >= lower)
        and np.all(p <= upper)
        and np.max(np.abs(states[1:] - unicycle_step(states[:-1], means, dt))) <= 1e-9
        and np.all(dcbf_residual(h[:-1], h[1:], gamma) >= 0.0)
        and np.all(dcbf_residual(h[0], h[1], gamma) >= first_bounds)
    )
    if kernel is None or not feasible:
        return feasible
    residual = viability_residuals(data, kernel, states, gamma)
    return bool(np.all(residual >= 0.0) and np.all(residual[0] >= first_bound_V))


def viability_residuals(data: MpcStepData, kernel: KernelTables, states: np.ndarray, gamma: float) -> np.ndarray:
    """(19) on the exact V along the first P of a plan's poses ``states`` (P, 3), against the step's obstacles:
    V(z_{k+1}) - (1 - gamma) V(z_k), shape (P - 1, K) [m]."""
    centres = data.centres[: len(states)]
    V = viability_values(kernel, states, centres, data.velocities, np.sqrt(data.radii_squared)).V  # (P, K)
    return dcbf_residual(V[:-1], V[1:], gamma)


def proven_first_residuals(data: MpcStepData, kernel: KernelTables, states: np.ndarray, gamma: float) -> np.ndarray:
    """(19) on the proven V from pose ``states[0]`` to ``states[1]`` (states (P >= 2, 3)), decaying from
    ``kernel.decay_start``, as the one-step check judges a command: shape (K,) [m]."""
    states = np.asarray(states, dtype=float)
    radii = np.sqrt(data.radii_squared)
    return proven_step_residuals(kernel, states[0], states[1:2], data.centres[:2], data.velocities, radii, gamma)[0]


def reference_shortcut(
    data: MpcStepData,
    config: ControllerConfig,
    *,
    limits: RobotLimits,
    workspace: Workspace,
    started: float,
    kernel: KernelTables | None = None,
) -> MpcSolution | None:
    """The reference as the solution, where ``config.accept_feasible_reference`` and ``reference_is_feasible``
    allow it.

    Args:
      data: the step's data.
      config: the controller's settings.
      limits: the input set.
      workspace: the workspace box.
      started: the solve's ``time.perf_counter()`` [s], for its solve time.
      kernel: the viability barrier's tables (None: the distance barrier).

    Returns:
      The reference as an ``MpcSolution``, or None where the solver must run.
    """
    if not config.accept_feasible_reference:
        return None
    feasible = reference_is_feasible(
        data,
        limits=limits,
        workspace=workspace,
        dt=config.dt,
        gamma=config.gamma,
        kernel=kernel,
        lag_s=config.response.lag_s,
    )
    if not feasible:
        return None
    return MpcSolution(
        success=True,
        status=REFERENCE_FEASIBLE,
        states=data.target_states,
        inputs=data.target_inputs,
        cost=0.0,
        solve_time_s=time.perf_counter() - started,
        obstacle_slots=data.slots,
    )


def viability_rows(
    data: MpcStepData, kernel: KernelTables, states: np.ndarray, gamma: float
) -> tuple[np.ndarray, np.ndarray]:
    """The DCBF condition (19) on V, linearised about ``states`` (N + 1, 3): A (K, N, 6) and lower (K, N) (row 0's
    raised by ``data.first_row_bound_V``).

    Row (j, k) reads A[j, k] . [z_k, z_{k+1}] >= lower[j, k], the first-order expansion of
    V_j(z_{k+1}) - (1 - gamma) V_j(z_k) >= 0; trilinear V has kinks, so it enters as linear rows updated each
    step, never as a callback. z_0 is pinned, so row 0's only linearisation is that of z_1.
    """
    states = np.asarray(states, dtype=float)
    values = viability_values(kernel, states, data.centres, data.velocities, np.sqrt(data.radii_squared))
    V, g = values.V.T, values.gradient.transpose(1, 0, 2)  # (K, N + 1), (K, N + 1, 3)
    decay = 1.0 - gamma
    A = np.concatenate([-decay * g[:, :-1], g[:, 1:]], axis=2)
    through = np.einsum("kni,ni->kn", g, states)  # g . zbar
    lower = -(V[:, 1:] - through[:, 1:]) + decay * (V[:, :-1] - through[:, :-1])
    lower[:, 0] += data.first_row_bound_V
    return A, lower


class MpcProblem(typing.Protocol):
    """What ``MpcCbfPolicy`` needs of a solver of eq. (20)-(26): ``nlp.MpcCbfProblem``, ``sqp.MpcCbfSqpProblem``."""

    @property
    def horizon(self) -> int: ...

    def solve(
        self,
        z0: np.ndarray,
        reference: ReferenceTrajectory,
        obstacles: ObstacleList,
        radii: np.ndarray,
        *,
        warm_start: tuple[np.ndarray, np.ndarray] | None = None,
        velocity: np.ndarray | None = None,
        misses: FirstStepMisses | None = None,
    ) -> MpcSolution:
        """Solve from pose z0 toward ``reference`` around ``obstacles``.

        Args:
          z0: the pose the first input takes over at, shape (3,).
          reference: the planner's reference; its times are the prediction instants t + k dt.
          obstacles: the obstacles, predicted at those instants at constant velocity.
          radii: their keep-out radii, shape (M,) [m].
          warm_start: an initial guess (states (N + 1, 3), inputs (N, 2)), typically ``shifted_plan`` of the
            previous solution; None: the reference is the guess.
          velocity: the robot's body velocity [v, omega] as u_0 takes over, shape (2,) (None: at rest), used
            with a response lag.
          misses: the first command's misses, growing with its change from the command in flight, which the
            first DCBF rows then keep (19) within.

        Returns:
          The solution.
        """
        ...
