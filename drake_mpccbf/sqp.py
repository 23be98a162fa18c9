"""The ``sqp`` solver mode: eq. (20)-(26) by sequential quadratic programming.

Each iteration solves one QP, a ``MathematicalProgram`` built once over the
same decision variables as the NLP (states Z (N + 1, 3), inputs U (N, 2)):

- the dynamics (eq. 21) linearised at the current iterate: one sparse
  ``LinearEqualityConstraint`` with a fixed pattern, coefficients updated;
- the DCBF rows (eq. 26) linearised: one ``LinearConstraint`` of N rows per
  obstacle slot, taken out of the program while its slot is empty;
- the cost: eq. (20) plus the curvature of the constraints weighted by the
  multipliers of the previous QP (the exact Hessian of the Lagrangian),
  made convex. That Hessian is block diagonal by stage: the DCBF adds a
  multiple of the identity on each position p_k, the dynamics a 2 x 2 block
  on (theta_k, v_k). Each block's eigenvalues are raised to ``hessian_floor``.

Warm-started from the previous plan and multipliers, one iteration per step
(``sqp.iterations = 1``) is a real-time iteration; a cold start iterates to
convergence (at most ``sqp.cold_iterations``). An infeasible QP is re-linearised
once at the robot standing still.

Why the applied input stays exactly safe: z_0 is pinned, so p_1 is linear in
u_0 and the linearised dynamics of step 0 are exact; h is convex in p_1 and
h(p_0) is a constant, so the linearised DCBF row of step 0 is a conservative
(inner) version of the true one. Whatever the QP returns for u_0 satisfies
eq. (19) for the first step (with ``_ROW0_BACKOFF`` to spare for the QP
solver's tolerance); the policy's check confirms it every sample.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, keep_out_barrier_gradient
from drake_mpccbf.dynamics import unicycle_step, unicycle_step_jacobians
from drake_mpccbf.mpc_cbf import (
    MpcSolution,
    MpcStepData,
    mpc_step_data,
    reference_is_feasible,
    reference_solution,
    shifted_plan,
)
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.planning import ReferenceTrajectory
from drake_mpccbf.scenario import ControllerConfig, RobotLimits, Workspace

_ROW0_BACKOFF = 1e-4  # [m^2] row 0 is tightened by this, above the QP solver's feasibility tolerance


class MpcCbfSqpProblem:
    """Eq. (20)-(26) by SQP on a QP program built once; same interface as ``MpcCbfProblem``."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        self.config, self.limits, self.workspace = controller, limits, workspace
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M
        self._n = 5 * N + 3  # [Z (N + 1, 3), U (N, 2)] row-major

        prog = MathematicalProgram()
        Z = prog.NewContinuousVariables(N + 1, 3, "z")
        U = prog.NewContinuousVariables(N, 2, "u")
        x = np.concatenate([Z.ravel(), U.ravel()])
        self._Z, self._U = Z, U
        self._initial_state = prog.AddBoundingBoxConstraint(np.zeros(3), np.zeros(3), Z[0])
        u_max = np.tile([limits.v_max, limits.omega_max], N)
        prog.AddBoundingBoxConstraint(-u_max, u_max, U.ravel())
        lower = np.tile([workspace.x_min, workspace.y_min], N)
        upper = np.tile([workspace.x_max, workspace.y_max], N)
        prog.AddBoundingBoxConstraint(lower, upper, Z[1:, :2].ravel())

        # Dynamics rows z_{k+1} - A_k z_k - B_k u_k = f(zbar_k, ubar_k) - A_k zbar_k - B_k ubar_k.
        self._dynamics_jacobian = _FixedPattern(*self._dynamics_pattern(), shape=(3 * N, self._n))
        self._dynamics = prog.AddLinearEqualityConstraint(self._dynamics_jacobian.matrix, np.zeros(3 * N), x)

        positions = Z[:, :2].ravel()  # 2 (N + 1) variables
        dcbf_rows = np.repeat(np.arange(N), 4)
        dcbf_cols = (2 * np.arange(N)[:, None] + np.arange(4)[None]).ravel()  # [p_k, p_{k+1}] of row k
        self._dcbf_jacobian = _FixedPattern(dcbf_rows, dcbf_cols, shape=(N, 2 * (N + 1)))
        self._slot_constraints = [
            prog.AddLinearConstraint(self._dcbf_jacobian.matrix, np.full(N, -np.inf), np.full(N, np.inf), positions)
            for _ in range(M)
        ]
        self._slots_in_program = M
        self._no_upper_bound = np.full(N, np.inf)

        self._weights = np.concatenate(
            [np.tile(controller.state_weights, N), controller.terminal_weights, np.tile(controller.input_weights, N)]
        )
        self._cost_hessian = np.diag(2.0 * self._weights)
        self._cost = prog.AddQuadraticCost(self._cost_hessian, np.zeros(self._n), x, is_convex=True)
        # Where the constraints' curvature enters the Hessian: (theta_k, v_k) pairs, and x_k, y_k.
        self._theta_v = np.stack([3 * np.arange(N) + 2, [self._u(k, 0) for k in range(N)]], axis=1)  # (N, 2)
        self._x_index, self._y_index = 3 * np.arange(N + 1), 3 * np.arange(N + 1) + 1
        self._prog = prog
        self._solver, self._options = _qp_solver(controller.sqp.qp_solver)
        self._carry: tuple[np.ndarray, np.ndarray, dict] | None = None  # shifted plan, dynamics duals, DCBF duals

    @property
    def horizon(self) -> int:
        """N, the number of steps predicted."""
        return self._N

    def _u(self, k: int, i: int) -> int:
        return 3 * (self._N + 1) + 2 * k + i

    def _dynamics_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the dynamics Jacobian's entries, in the order ``_linearise`` fills them."""
        N, rows, cols = self._N, [], []
        for k in range(N):
            z, z_next = 3 * k, 3 * (k + 1)
            rows += [3 * k] * 4 + [3 * k + 1] * 4 + [3 * k + 2] * 3
            cols += [z_next, z, z + 2, self._u(k, 0)]  # x_{k+1} - x_k - (dx/dtheta) theta_k - (dx/dv) v_k
            cols += [z_next + 1, z + 1, z + 2, self._u(k, 0)]
            cols += [z_next + 2, z + 2, self._u(k, 1)]
        return np.array(rows), np.array(cols)

    def solve(
        self,
        z0: np.ndarray,
        reference: ReferenceTrajectory,
        obstacles: ObstacleList,
        warm_start: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> MpcSolution:
        """Solve from pose z0 (3,) toward ``reference`` around ``obstacles`` (see ``MpcCbfProblem.solve``)."""
        start = time.perf_counter()
        data = mpc_step_data(z0, reference, obstacles, self.config, self.limits)
        ids = [obstacles.obstacles[i].track_id for i in data.slots]
        if self.config.accept_feasible_reference and reference_is_feasible(
            data, self.limits, self.workspace, self.config.dt, self.config.gamma
        ):
            # The optimum with no constraint active: every multiplier is zero.
            self._carry_over(
                data.target_states, data.target_inputs, np.zeros((self._N, 3)), np.zeros((len(ids), self._N)), ids
            )
            return reference_solution(data, start)
        self._initial_state.evaluator().set_bounds(data.z0, data.z0)
        self._set_slots(len(data.slots))
        states, inputs = warm_start or (data.target_states, data.target_inputs)
        states = np.array(states, dtype=float)
        states[0] = data.z0
        inputs = np.array(inputs, dtype=float)
        nu, mu = self._multipliers(warm_start, ids)
        iterations = self.config.sqp.iterations if nu is not None else self.config.sqp.cold_iterations
        if nu is None:
            nu, mu = np.zeros((self._N, 3)), np.zeros((len(ids), self._N))

        success, status, used, solved, restarted = False, "not solved", 0, 0, False
        while used < iterations + restarted:
            used += 1
            self._linearise(data, states, inputs, nu, mu)
            result = self._solver.Solve(self._prog, None, self._options)
            if not result.is_success():
                if solved:
                    break  # keep the last QP's solution: its first input keeps eq. (19) (module docstring)
                if restarted:
                    success, status = False, result.get_solution_result().name
                    break
                # Linearised far from a solution the QP can be infeasible where the NLP is not (after a fallback,
                # say); a robot stopped by its fallback would then stay stopped. Standing still keeps every
                # static obstacle's DCBF, so re-linearise once there.
                restarted = True
                states, inputs = np.tile(data.z0, (self._N + 1, 1)), np.zeros((self._N, 2))
                nu, mu = np.zeros_like(nu), np.zeros_like(mu)
                continue
            solved += 1
            success, status = True, result.get_solution_result().name
            new_states, new_inputs = result.GetSolution(self._Z), result.GetSolution(self._U)
            step = max(np.max(np.abs(new_states - states)), np.max(np.abs(new_inputs - inputs)))
            states, inputs = new_states, new_inputs
            nu = result.GetDualSolution(self._dynamics).reshape(self._N, 3)
            mu = np.array([result.GetDualSolution(c) for c in self._slot_constraints[: len(ids)]]).reshape(-1, self._N)
            if step < self.config.sqp.tolerance:
                break
        elapsed = time.perf_counter() - start

        cost = float(np.sum(self._weights * (np.concatenate([states.ravel(), inputs.ravel()]) - data.target) ** 2))
        if success:
            self._carry_over(states, inputs, nu, mu, ids)
        else:
            self._carry = None
        return MpcSolution(
            success=success,
            status=f"{status} ({used} QP)",
            states=states,
            inputs=inputs,
            cost=cost,
            solve_time_s=elapsed,
            obstacle_slots=data.slots,
        )

    def _carry_over(self, states, inputs, nu, mu, ids) -> None:
        """Keep the plan (states (N + 1, 3), inputs (N, 2)) and its multipliers nu (N, 3), mu (K, N), shifted."""
        duals_by_id = dict(zip(ids, _shift(mu.T).T, strict=True))
        self._carry = (*shifted_plan(states, inputs, self.config.dt), _shift(nu), duals_by_id)

    def _multipliers(self, warm_start, ids) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The previous step's shifted multipliers, if ``warm_start`` is the previous plan shifted."""
        if warm_start is None or self._carry is None:
            return None, None
        states, inputs, nu, by_id = self._carry
        if not (np.array_equal(states, warm_start[0]) and np.array_equal(inputs, warm_start[1])):
            return None, None
        mu = np.array([by_id.get(i, np.zeros(self._N)) for i in ids]).reshape(-1, self._N)
        return nu, mu

    def _set_slots(self, count: int) -> None:
        while self._slots_in_program > count:
            self._slots_in_program -= 1
            self._prog.RemoveConstraint(self._slot_constraints[self._slots_in_program])
        while self._slots_in_program < count:
            self._prog.AddConstraint(self._slot_constraints[self._slots_in_program])
            self._slots_in_program += 1

    def _linearise(self, data: MpcStepData, states, inputs, nu, mu) -> None:
        """Update the QP at the iterate (states (N + 1, 3), inputs (N, 2)) with multipliers nu (N, 3), mu (K, N)."""
        N, dt, gamma = self._N, self.config.dt, self.config.gamma
        z, u = states[:-1], inputs
        A, B = unicycle_step_jacobians(z, u, dt)
        values = np.concatenate(
            [
                np.ones((N, 1)), -A[:, 0, [0]], -A[:, 0, [2]], -B[:, 0, [0]],
                np.ones((N, 1)), -A[:, 1, [1]], -A[:, 1, [2]], -B[:, 1, [0]],
                np.ones((N, 1)), -A[:, 2, [2]], -B[:, 2, [1]],
            ],
            axis=1,
        ).ravel()  # fmt: skip
        offset = unicycle_step(z, u, dt) - np.einsum("kij,kj->ki", A, z) - np.einsum("kij,kj->ki", B, u)
        self._dynamics.evaluator().UpdateCoefficients(self._dynamics_jacobian.with_values(values), offset.ravel())

        p = states[:, :2]
        hessian = self._cost_hessian.copy()
        position_curvature = np.zeros(N + 1)
        for j in range(len(data.slots)):
            c = data.centres[:, j]
            h = keep_out_barrier(p, c, np.sqrt(data.radii_squared[j]))
            grad = keep_out_barrier_gradient(p, c)  # (N + 1, 2)
            now, nxt = -(1.0 - gamma) * grad[:-1], grad[1:]
            residual = dcbf_residual(h[:-1], h[1:], gamma)
            linear_part = np.sum(now * p[:-1], axis=1) + np.sum(nxt * p[1:], axis=1)
            linear_part[0] += _ROW0_BACKOFF
            self._slot_constraints[j].evaluator().UpdateCoefficients(
                self._dcbf_jacobian.with_values(np.concatenate([now, nxt], axis=1).ravel()),
                linear_part - residual,
                self._no_upper_bound,
            )
            # -mu * Hessian of the row: -2 mu on p_{k+1}, +2 (1 - gamma) mu on p_k.
            position_curvature[:-1] += 2.0 * (1.0 - gamma) * mu[j]
            position_curvature[1:] -= 2.0 * mu[j]

        # -nu . Hessian of z_{k+1} - f(z_k, u_k) = +nu . Hessian of f, on (theta_k, v_k).
        theta, v = z[:, 2], u[:, 0]
        cos, sin = np.cos(theta), np.sin(theta)
        block = np.empty((N, 2, 2))
        block[:, 0, 0] = -dt * v * (nu[:, 0] * cos + nu[:, 1] * sin)
        block[:, 0, 1] = block[:, 1, 0] = -dt * (nu[:, 0] * sin - nu[:, 1] * cos)
        block[:, 1, 1] = 0.0
        rows, cols = self._theta_v[:, :, None], self._theta_v[:, None, :]
        block += hessian[rows, cols]
        hessian[rows, cols] = _raise_eigenvalues(block, self.config.sqp.hessian_floor)
        for index in (self._x_index, self._y_index):
            hessian[index, index] = np.maximum(
                hessian[index, index] + position_curvature, self.config.sqp.hessian_floor
            )

        x_bar = np.concatenate([states.ravel(), inputs.ravel()])
        curvature = hessian - self._cost_hessian
        linear = -2.0 * self._weights * data.target - curvature @ x_bar
        self._cost.evaluator().UpdateCoefficients(hessian, linear, 0.0, is_convex=True)


class _FixedPattern:
    """A CSC matrix whose sparsity never changes: values are given in the order of (rows, cols)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
        order = np.arange(1, len(rows) + 1, dtype=float)
        self.matrix = sp.csc_matrix((order, (rows, cols)), shape=shape)
        self._order = self.matrix.data.astype(int) - 1  # CSC slot i holds entry _order[i]

    def with_values(self, values: np.ndarray) -> sp.csc_matrix:
        """The matrix with these entry values (same order as the pattern's rows and cols)."""
        self.matrix.data = values[self._order]
        return self.matrix


def _raise_eigenvalues(blocks: np.ndarray, floor: float) -> np.ndarray:
    """Symmetric blocks (K, n, n) with every eigenvalue raised to at least ``floor``."""
    values, vectors = np.linalg.eigh(blocks)
    return np.einsum("kij,kj,klj->kil", vectors, np.maximum(values, floor), vectors)


def _shift(values: np.ndarray) -> np.ndarray:
    """Per-stage values (N, ...) advanced one stage, the last repeated."""
    return np.concatenate([values[1:], values[-1:]]) if len(values) else values


def _qp_solver(name: str) -> tuple[OsqpSolver | ClarabelSolver, SolverOptions]:
    options = SolverOptions()
    if name == "clarabel":
        solver = ClarabelSolver()
        settings = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}
    else:
        solver = OsqpSolver()
        settings = {"eps_abs": 1e-5, "eps_rel": 1e-5, "polishing": 1, "max_iter": 20000}  # polishing: exact active set
    for key, value in settings.items():
        options.SetOption(solver.solver_id(), key, value)
    return solver, options
