"""The MPC-CBF optimisation problem, eq. (20)-(26), as one MathematicalProgram.

Decision variables: states Z (N + 1, 3) and inputs U (N, 2). The obstacle
data the DCBF needs (predicted centres C (N + 1, M, 2) and squared keep-out
radii rho (M,)) are *parameters*: variables pinned by bounding boxes, which
IPOPT removes from the problem (``fixed_variable_treatment=make_parameter``).
The program is built once; each step only updates

- the bounds that pin Z[0] to the measured pose (eq. 22) and the parameters,
- the coefficients of the quadratic cost toward the planner's reference
  (eq. 4-5, 20),

then warm-starts from the shifted previous solution and solves with IPOPT.
The dynamics (eq. 21) are symbolic expressions built by
``dynamics.unicycle_step``; every DCBF row (eq. 26) is a QuadraticConstraint
with the constant coefficients of ``barriers.dcbf_quadratic_form``. Both are
evaluated in C++, with no Python callback in the solver loop.

Obstacle slots are reserved up to ``max_obstacles``; the rows of a slot
with no obstacle that can bind this step (``dcbf_can_bind``) are taken out
of the program (and put back when needed), so the solver never sees them.

A step whose reference already meets every constraint is answered with the
reference itself, the optimum (cost 0), without calling the solver
(``reference_is_feasible``, ``controller.accept_feasible_reference``).

Terminal set (eq. 25): a hard terminal set around a goal several metres away
is infeasible with N = 8 (0.18 m of reach), so Z_f is the workspace and the
terminal cost p(.) with weight P carries the stabilising role. Workspace
(eq. 23): a box on the position of z_1..z_N.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.solvers import IpoptSolver, MathematicalProgram, QuadraticConstraint, SnoptSolver, SolverOptions

from drake_mpccbf.barriers import dcbf_quadratic_form, dcbf_residual, keep_out_barrier
from drake_mpccbf.dynamics import unicycle_step, wrap_angle
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.planning import ReferenceTrajectory
from drake_mpccbf.scenario import ControllerConfig, RobotLimits, Workspace

# IPOPT stops at the first iterate that is feasible to 1e-8 with complementarity 1e-7 and an optimality
# (dual) error of 1e-3: the plan is as safe as a tight solve, and the closed loop the same (tests/test_solver_modes.py).
IPOPT_SETTINGS = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-5,
    "acceptable_tol": 1e-3,
    "acceptable_iter": 1,
    "acceptable_constr_viol_tol": 1e-8,
    "acceptable_compl_inf_tol": 1e-7,
    "acceptable_dual_inf_tol": 1e-3,
    "max_iter": 300,
    # The adaptive barrier update's probing oracle: one extra back-solve per iteration instead of the quality
    # function's search (20-25 % less time per solve on this problem, the same closed loops; docs/performance.md).
    "mu_oracle": "probing",
}
REFERENCE_FEASIBLE = "reference feasible"  # the status of a step that sent the planner's reference without a solve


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


def keep_out_radii(obstacles: ObstacleList, config: ControllerConfig) -> np.ndarray:
    """The controller's keep-out radii r_obs + r_s + k sigma, shape (M,) [m]."""
    return obstacles.keep_out_radii(config.safety_margin, config.uncertainty_sigmas)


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
    """

    z0: np.ndarray
    target_states: np.ndarray
    target_inputs: np.ndarray
    centres: np.ndarray
    radii_squared: np.ndarray
    slots: np.ndarray

    @property
    def target(self) -> np.ndarray:
        """[target_states, target_inputs] flattened row-major, shape (5N + 3,)."""
        return np.concatenate([self.target_states.ravel(), self.target_inputs.ravel()])


def mpc_step_data(
    z0: np.ndarray,
    reference: ReferenceTrajectory,
    obstacles: ObstacleList,
    config: ControllerConfig,
    limits: RobotLimits,
) -> MpcStepData:
    """The targets and the obstacles one solve constrains.

    The nearest ``max_obstacles`` obstacles are kept; with
    ``drop_inactive_obstacles``, those whose DCBF rows cannot bind anywhere
    within the horizon's reach (see ``dcbf_can_bind``) are left out too:
    the optimum is the same with or without them.
    """
    z0 = np.asarray(z0, dtype=float)
    target = np.array(reference.states, dtype=float)
    target[:, 2] += z0[2] + wrap_angle(target[0, 2] - z0[2]) - target[0, 2]
    radii = keep_out_radii(obstacles, config)
    slots = obstacles.nearest(z0, radii, config.max_obstacles)
    centres = obstacles.predicted_centres(reference.times)[:, slots]
    if config.drop_inactive_obstacles and len(slots):
        speeds = np.linalg.norm(obstacles.velocities()[slots], axis=1)
        binding = dcbf_can_bind(z0[:2], centres, radii[slots], speeds, config.dt, limits.v_max, config.gamma)
        slots, centres = slots[binding], centres[:, binding]
    return MpcStepData(
        z0=z0,
        target_states=target,
        target_inputs=np.asarray(reference.inputs, dtype=float),
        centres=centres,
        radii_squared=radii[slots] ** 2,
        slots=slots,
    )


def dcbf_can_bind(
    p0: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    speeds: np.ndarray,
    dt: float,
    v_max: float,
    gamma: float,
) -> np.ndarray:
    """Whether an obstacle's DCBF rows can be active somewhere in the horizon, shape (K,).

    p0 (2,) is the robot's position, centres (N + 1, K, 2) the predicted
    centres, radii (K,) the keep-out radii, speeds (K,) the obstacles' speeds.
    After k steps the robot is within k dt v_max of p0, so its distance to
    centre k is at least d_k = |c_k - p0| - k dt v_max. One step changes the
    distance by at most delta = dt (v_max + speed), so h by at most
    2 d delta + delta^2, and row k binds only where gamma h_k reaches that:
    gamma (d^2 - r^2) <= 2 d delta + 3 delta^2 (with margin) for some
    d >= d_k. The difference of the two sides is a parabola in d with its
    vertex at delta / gamma, so checking d = max(d_k, delta / gamma) decides.
    """
    steps = np.arange(centres.shape[0])[:, None]
    distance = np.linalg.norm(centres - np.asarray(p0)[None, None], axis=-1) - steps * dt * v_max
    delta = dt * (v_max + np.asarray(speeds))[None]
    d = np.maximum(distance, delta / gamma)
    slack = gamma * (d**2 - np.asarray(radii)[None] ** 2) - 2.0 * d * delta - 3.0 * delta**2
    return np.any(slack <= 0.0, axis=0)


def reference_is_feasible(
    data: MpcStepData, limits: RobotLimits, workspace: Workspace, dt: float, gamma: float
) -> bool:
    """Whether the planner's reference (``data.target_*``) satisfies every constraint of eq. (21)-(26).

    Then it is the optimum: the cost (20) is a sum of weighted squares of the
    deviation from it, so its value 0 there is the least there is, and no
    solver is needed (``controller.accept_feasible_reference``). The planner
    rolls the reference out with ``unicycle_step`` from z0 and saturated inputs,
    so only the workspace box and the DCBF rows (eq. 26) can fail.
    """
    states, inputs = data.target_states, data.target_inputs
    p = states[1:, :2]
    h = keep_out_barrier(states[:, None, :2], data.centres, np.sqrt(data.radii_squared))  # (N + 1, K)
    return bool(
        np.max(np.abs(states[0] - data.z0)) <= 1e-12
        and np.all(np.abs(inputs) <= np.array([limits.v_max, limits.omega_max]) + 1e-12)  # the planner's rounding
        and np.all(p >= [workspace.x_min, workspace.y_min])
        and np.all(p <= [workspace.x_max, workspace.y_max])
        and np.max(np.abs(states[1:] - unicycle_step(states[:-1], inputs, dt))) <= 1e-9
        and np.all(dcbf_residual(h[:-1], h[1:], gamma) >= 0.0)
    )


def reference_shortcut(
    data: MpcStepData, config: ControllerConfig, limits: RobotLimits, workspace: Workspace, started: float
) -> MpcSolution | None:
    """The reference as the solution, where ``config.accept_feasible_reference`` and ``reference_is_feasible``
    allow it; None where the solver must run. ``started`` is the solve's perf_counter()."""
    if not (
        config.accept_feasible_reference and reference_is_feasible(data, limits, workspace, config.dt, config.gamma)
    ):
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


class MpcCbfProblem:
    """Eq. (20)-(26), built once, updated and solved each control step with IPOPT or SNOPT."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        self.config = controller
        self.limits = limits
        self.workspace = workspace
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M

        prog = MathematicalProgram()
        Z = prog.NewContinuousVariables(N + 1, 3, "z")
        U = prog.NewContinuousVariables(N, 2, "u")
        C = prog.NewContinuousVariables((N + 1) * M, 2, "c").reshape(N + 1, M, 2)
        rho = prog.NewContinuousVariables(M, "rho")
        self._Z, self._U = Z, U
        self._decisions = np.concatenate([Z.ravel(), U.ravel()])
        # Position in the program's variable vector of [Z, U, C, rho] in row-major order.
        self._guess_order = prog.FindDecisionVariableIndices(np.concatenate([self._decisions, C.ravel(), rho]))

        self._initial_state = prog.AddBoundingBoxConstraint(np.zeros(3), np.zeros(3), Z[0])
        self._centres = prog.AddBoundingBoxConstraint(np.zeros(C.size), np.zeros(C.size), C.ravel())
        self._radii_squared = prog.AddBoundingBoxConstraint(np.zeros(M), np.zeros(M), rho)
        u_max = np.tile([limits.v_max, limits.omega_max], N)
        prog.AddBoundingBoxConstraint(-u_max, u_max, U.ravel())
        lower = np.tile([workspace.x_min, workspace.y_min], N)
        upper = np.tile([workspace.x_max, workspace.y_max], N)
        prog.AddBoundingBoxConstraint(lower, upper, Z[1:, :2].ravel())

        with np.errstate(invalid="ignore"):  # numpy's FP checks misfire on symbolic object arrays
            residual = Z[1:] - unicycle_step(Z[:-1], U, controller.dt)
        for row in residual[:, :2].ravel():
            prog.AddConstraint(row, 0.0, 0.0)
        prog.AddLinearEqualityConstraint(residual[:, 2], np.zeros(N))

        # The DCBF rows of each obstacle slot; a slot without an obstacle is taken out of the program.
        Q, b = dcbf_quadratic_form(controller.gamma)
        self._slot_rows = []
        for j in range(M):
            rows = []
            for k in range(N):
                y = np.concatenate([Z[k, :2], Z[k + 1, :2], C[k, j], C[k + 1, j], [rho[j]]])
                rows.append(
                    prog.AddQuadraticConstraint(Q, b, 0.0, np.inf, y, QuadraticConstraint.HessianType.kIndefinite)
                )
            self._slot_rows.append(rows)
        self._slots_in_program = M

        weights = np.concatenate(
            [
                np.tile(controller.state_weights, N),
                controller.terminal_weights,
                np.tile(controller.input_weights, N),
            ]
        )
        self._weights = weights
        self._cost = prog.AddQuadraticCost(
            2 * np.diag(weights), np.zeros(weights.size), self._decisions, is_convex=True
        )

        self._prog = prog
        self._solver, self._options = _nlp_solver(controller)

    @property
    def horizon(self) -> int:
        """N, the number of steps predicted."""
        return self._N

    def solve(
        self,
        z0: np.ndarray,
        reference: ReferenceTrajectory,
        obstacles: ObstacleList,
        warm_start: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> MpcSolution:
        """Solve from pose z0 (3,) toward ``reference`` around ``obstacles``.

        The reference's times give the prediction instants t + k dt; moving
        obstacles are predicted at those instants (constant velocity).
        ``warm_start`` is an initial guess (states (N + 1, 3), inputs (N, 2)),
        typically ``shifted_plan`` of the previous solution; without it the
        reference is the guess.
        """
        started = time.perf_counter()
        data = mpc_step_data(z0, reference, obstacles, self.config, self.limits)
        shortcut = reference_shortcut(data, self.config, self.limits, self.workspace, started)
        if shortcut is not None:
            return shortcut
        self._initial_state.evaluator().set_bounds(data.z0, data.z0)
        x_ref, w = data.target, self._weights
        self._cost.evaluator().UpdateCoefficients(
            2 * np.diag(w), -2 * w * x_ref, float(np.sum(w * x_ref * x_ref)), is_convex=True
        )
        parameters = self._set_obstacles(data)

        plan = warm_start or (data.target_states, data.target_inputs)
        guess = _scatter_guess(self._guess_order, data.z0, plan, parameters)
        start = time.perf_counter()
        result = self._solver.Solve(self._prog, guess, self._options)
        elapsed = time.perf_counter() - start

        return MpcSolution(
            success=result.is_success(),
            status=result.get_solution_result().name,
            states=result.GetSolution(self._Z),
            inputs=result.GetSolution(self._U),
            cost=float(result.get_optimal_cost()),
            solve_time_s=elapsed,
            obstacle_slots=data.slots,
        )

    def _set_obstacles(self, data: MpcStepData) -> np.ndarray:
        """Pin the first K slots' parameters to the step's obstacles and keep only their rows; [C, rho] (flat)."""
        K = len(data.slots)
        while self._slots_in_program > K:
            self._slots_in_program -= 1
            for row in self._slot_rows[self._slots_in_program]:
                self._prog.RemoveConstraint(row)
        while self._slots_in_program < K:
            for row in self._slot_rows[self._slots_in_program]:
                self._prog.AddConstraint(row)
            self._slots_in_program += 1
        centres = np.zeros((self._N + 1, self._M, 2))
        centres[:, :K] = data.centres
        radii_squared = np.zeros(self._M)
        radii_squared[:K] = data.radii_squared
        self._centres.evaluator().set_bounds(centres.ravel(), centres.ravel())
        self._radii_squared.evaluator().set_bounds(radii_squared, radii_squared)
        return np.concatenate([centres.ravel(), radii_squared])


def _scatter_guess(
    order: np.ndarray, z0: np.ndarray, plan: tuple[np.ndarray, np.ndarray], parameters: np.ndarray
) -> np.ndarray:
    """The program's initial guess from a plan (states (N + 1, 3), inputs (N, 2)) starting at z0."""
    states, inputs = np.array(plan[0], dtype=float), np.asarray(plan[1], dtype=float)
    states[0] = z0
    guess = np.empty(len(order))
    guess[order] = np.concatenate([states.ravel(), inputs.ravel(), parameters])
    return guess


def _nlp_solver(config: ControllerConfig) -> tuple[IpoptSolver | SnoptSolver, SolverOptions]:
    """IPOPT (the default) or SNOPT, with the options of docs/performance.md."""
    options = SolverOptions()
    if config.solver == "snopt":
        solver = SnoptSolver()
        settings = {
            "Major optimality tolerance": 1e-6,
            "Major feasibility tolerance": 1e-8,
            "Major iterations limit": 300,
            "Time limit": config.max_solve_time_s,
        }
    else:
        solver = IpoptSolver()
        settings = dict(IPOPT_SETTINGS, max_cpu_time=config.max_solve_time_s, spral_scaling="none")
    for name, value in settings.items():
        options.SetOption(solver.solver_id(), name, value)
    return solver, options
