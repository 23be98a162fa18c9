"""The ``sqp`` solver mode: eq. (20)-(26) by sequential quadratic programming.

Each iteration solves one QP, min 0.5 x'Px + q'x s.t. l <= Ax <= u, over the
same decision variables as the NLP (x = [Z (N + 1, 3), U (N, 2)]). P and A keep
one sparsity pattern for good; each QP updates their values and the bounds:

- the pin z_0 = measured pose, the input box and the workspace box;
- the dynamics (eq. 21) linearised at the current iterate;
- the DCBF rows (eq. 26) linearised: N rows per obstacle slot (l = -inf while
  the slot is empty);
- P: eq. (20) plus the curvature of the constraints weighted by the
  multipliers of the previous QP (the exact Hessian of the Lagrangian),
  made convex. That Hessian is block diagonal by stage: the DCBF adds a
  multiple of the identity on each position p_k, the dynamics a 2 x 2 block
  on (theta_k, v_k). Each block's eigenvalues are raised to ``hessian_floor``.

``qp_solver: osqp`` (the default) keeps one OSQP workspace, set up once and
updated in place; ``clarabel`` solves the same matrices through Drake's
``MathematicalProgram`` with Clarabel.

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

import dataclasses as dc
import time

import numpy as np
import osqp
import scipy.sparse as sp
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, keep_out_barrier_gradient
from drake_mpccbf.dynamics import unicycle_step, unicycle_step_jacobians
from drake_mpccbf.mpc.problem import (
    MpcSolution,
    MpcStepData,
    mpc_step_data,
    reference_shortcut,
    shifted_plan,
    viability_rows,
    workspace_bounds,
)
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.response import ModelError
from drake_mpccbf.scenario import ControllerConfig, RobotLimits, Workspace
from drake_mpccbf.viability.kernel import barrier_tables

_ROW0_BACKOFF = 1e-4  # [m^2] row 0 is tightened by this, above the QP solver's feasibility tolerance


class MpcCbfSqpProblem:
    """Eq. (20)-(26) by SQP on a QP program built once; same interface as ``MpcCbfProblem``."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        self.config, self.limits, self.workspace = controller, limits, workspace
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M
        self._n = n = 5 * N + 3  # x = [Z (N + 1, 3), U (N, 2)] row-major
        z_index = np.arange(3 * (N + 1)).reshape(N + 1, 3)
        u_index = 3 * (N + 1) + np.arange(2 * N).reshape(N, 2)

        # Rows of A, in this order: the pin z_0 = measured pose (3), the dynamics z_{k+1} - A_k z_k - B_k u_k =
        # f(zbar_k, ubar_k) - A_k zbar_k - B_k ubar_k (3 N), M slots of N DCBF rows (a slot without an obstacle
        # has l = -inf), the input box (2 N) and the workspace box on p_1..p_N (2 N).
        pin_rows, pin_cols = np.arange(3), z_index[0]
        dyn_rows, dyn_cols = self._dynamics_pattern()
        position = z_index[:, :2]  # (N + 1, 2)
        dcbf_cols = np.concatenate([position[:-1], position[1:]], axis=1)  # (N, 4): [p_k, p_{k+1}] of row k
        self._dynamics_rows = 3 + np.arange(3 * N)
        self._dcbf_rows = 3 + 3 * N + np.arange(M * N).reshape(M, N)
        box_rows = 3 + 3 * N + M * N + np.arange(4 * N)
        box_cols = np.concatenate([u_index.ravel(), position[1:].ravel()])
        # With the viability barrier, M slots of N more rows after the boxes: the DCBF on V linearised at the
        # iterate (problem.viability_rows), on [z_k, z_{k+1}].
        self._kernel = barrier_tables(controller, limits)
        slots_on_V = M if self._kernel is not None else 0
        self._v_rows = box_rows[-1] + 1 + np.arange(slots_on_V * N).reshape(slots_on_V, N)
        v_cols = np.concatenate([z_index[:-1], z_index[1:]], axis=1)  # (N, 6)
        # Last, the wheel limit G u_k <= g on every u_k (none without one): constant rows.
        G, g = limits.wheel_rows()
        wheel_rows = box_rows[-1] + 1 + slots_on_V * N + np.arange(len(g) * N)
        rows = np.concatenate(
            [
                pin_rows,
                3 + dyn_rows,
                np.repeat(self._dcbf_rows.ravel(), 4),
                box_rows,
                np.repeat(self._v_rows.ravel(), 6),
                np.repeat(wheel_rows, 2),
            ]
        )
        wheel_cols = np.repeat(u_index, len(g), axis=0).ravel()  # (v_k, omega_k) of each of step k's rows
        cols = np.concatenate(
            [
                pin_cols, dyn_cols, np.tile(dcbf_cols.ravel(), M), box_cols, np.tile(v_cols.ravel(), slots_on_V),
                wheel_cols,
            ]
        )  # fmt: skip
        self._A = _FixedPattern(rows, cols, shape=(box_rows[-1] + 1 + slots_on_V * N + len(g) * N, n))
        self._a_values = np.ones(len(rows))
        self._a_values[len(rows) - 2 * len(g) * N :] = np.tile(G.ravel(), N)
        self._dyn_entries = slice(3, 3 + len(dyn_rows))
        self._dcbf_entries = slice(3 + len(dyn_rows), 3 + len(dyn_rows) + 4 * M * N)
        v_start = 3 + len(dyn_rows) + 4 * M * N + len(box_rows)
        self._v_entries = slice(v_start, v_start + 6 * slots_on_V * N)
        u_max = np.tile([limits.v_max, limits.omega_max], N)
        self._workspace_rows = box_rows[2 * N :]  # p_1 .. p_N, bounded by workspace_bounds each solve
        workspace_lower, workspace_upper = workspace_bounds(workspace, None, N)
        box_lower, box_upper = np.concatenate([-u_max, workspace_lower]), np.concatenate([u_max, workspace_upper])
        off = np.full(slots_on_V * N, np.inf)
        self._lower = np.concatenate(
            [np.zeros(3 + 3 * N), np.full(M * N, -np.inf), box_lower, -off, np.full(len(g) * N, -np.inf)]
        )
        self._upper = np.concatenate([np.zeros(3 + 3 * N), np.full(M * N, np.inf), box_upper, off, np.tile(g, N)])

        self._weights = np.concatenate(
            [np.tile(controller.state_weights, N), controller.terminal_weights, np.tile(controller.input_weights, N)]
        )
        # P, upper triangle: the diagonal, and (theta_k, v_k), where the dynamics' curvature couples them.
        self._theta_v = np.stack([z_index[:-1, 2], u_index[:, 0]], axis=1)  # (N, 2)
        self._x_index, self._y_index = z_index[:, 0], z_index[:, 1]
        self._P = _FixedPattern(
            np.concatenate([np.arange(n), self._theta_v[:, 0]]), np.concatenate([np.arange(n), self._theta_v[:, 1]]),
            shape=(n, n),
        )  # fmt: skip
        self._qp = _qp_backend(controller.sqp.qp_solver, self._P, self._A, self._lower, self._upper)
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
        radii: np.ndarray,
        warm_start: tuple[np.ndarray, np.ndarray] | None = None,
        velocity: np.ndarray | None = None,
        error: ModelError | None = None,
    ) -> MpcSolution:
        """Solve from pose z0 (3,) toward ``reference`` around ``obstacles`` (see ``MpcCbfProblem.solve``).

        ``velocity`` and ``error`` are not used: this mode has no response lag or model error bound
        (``validate_scenario`` refuses them)."""
        started = time.perf_counter()
        data = mpc_step_data(z0, reference, obstacles, radii, self.config, self.limits)
        ids = [obstacles.obstacles[i].track_id for i in data.slots]
        shortcut = reference_shortcut(data, self.config, self.limits, self.workspace, started, self._kernel)
        if shortcut is not None:
            # The optimum with no constraint active: every multiplier is zero.
            self._carry_over(
                shortcut.states, shortcut.inputs, np.zeros((self._N, 3)), np.zeros((len(ids), self._N)), ids
            )
            return shortcut
        start = time.perf_counter()  # the span the CasADi peers time too: the step's data in, the plan out
        self._lower[:3] = self._upper[:3] = data.z0
        self._lower[self._workspace_rows], self._upper[self._workspace_rows] = workspace_bounds(
            self.workspace, data.z0, self._N
        )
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
            p_values, q = self._linearise(data, states, inputs, nu, mu)
            x_guess = np.concatenate([states.ravel(), inputs.ravel()])
            result = self._qp.solve(p_values, q, self._a_values, self._lower, self._upper, x_guess)
            if not result.success:
                if solved:
                    break  # keep the last QP's solution: its first input keeps eq. (19) (module docstring)
                if restarted:
                    success, status = False, result.status
                    break
                # Linearised far from a solution the QP can be infeasible where the NLP is not (after a fallback,
                # say); a robot stopped by its fallback would then stay stopped. Standing still keeps every
                # static obstacle's DCBF, so re-linearise once there.
                restarted = True
                states, inputs = np.tile(data.z0, (self._N + 1, 1)), np.zeros((self._N, 2))
                nu, mu = np.zeros_like(nu), np.zeros_like(mu)
                continue
            solved += 1
            success, status = True, result.status
            new_states = result.x[: 3 * (self._N + 1)].reshape(self._N + 1, 3)
            new_inputs = result.x[3 * (self._N + 1) :].reshape(self._N, 2)
            step = max(np.max(np.abs(new_states - states)), np.max(np.abs(new_inputs - inputs)))
            states, inputs = new_states, new_inputs
            # Multipliers >= 0 on active lower bounds (OSQP's y is their negative).
            nu = -result.y[self._dynamics_rows].reshape(self._N, 3)
            mu = -result.y[self._dcbf_rows[: len(ids)]]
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

    def _linearise(self, data: MpcStepData, states, inputs, nu, mu) -> tuple[np.ndarray, np.ndarray]:
        """Update A's values and bounds at the iterate (states (N + 1, 3), inputs (N, 2)) with multipliers
        nu (N, 3), mu (K, N); return the values of P (in its pattern's order) and q."""
        N, dt, gamma, floor = self._N, self.config.dt, self.config.gamma, self.config.sqp.hessian_floor
        z, u = states[:-1], inputs
        A, B = unicycle_step_jacobians(z, u, dt)
        self._a_values[self._dyn_entries] = np.concatenate(
            [
                np.ones((N, 1)), -A[:, 0, [0]], -A[:, 0, [2]], -B[:, 0, [0]],
                np.ones((N, 1)), -A[:, 1, [1]], -A[:, 1, [2]], -B[:, 1, [0]],
                np.ones((N, 1)), -A[:, 2, [2]], -B[:, 2, [1]],
            ],
            axis=1,
        ).ravel()  # fmt: skip
        offset = unicycle_step(z, u, dt) - np.einsum("kij,kj->ki", A, z) - np.einsum("kij,kj->ki", B, u)
        self._lower[self._dynamics_rows] = self._upper[self._dynamics_rows] = offset.ravel()

        p = states[:, :2]
        dcbf_values = np.zeros((self._M, N, 4))
        self._lower[self._dcbf_rows] = -np.inf  # slots without an obstacle, or whose rows cannot bind
        position_curvature = np.zeros(N + 1)
        for j in np.flatnonzero(data.distance_rows):
            c = data.centres[:, j]
            h = keep_out_barrier(p, c, np.sqrt(data.radii_squared[j]))
            grad = keep_out_barrier_gradient(p, c)  # (N + 1, 2)
            now, nxt = -(1.0 - gamma) * grad[:-1], grad[1:]
            residual = dcbf_residual(h[:-1], h[1:], gamma)
            linear_part = np.sum(now * p[:-1], axis=1) + np.sum(nxt * p[1:], axis=1)
            linear_part[0] += _ROW0_BACKOFF
            dcbf_values[j] = np.concatenate([now, nxt], axis=1)
            self._lower[self._dcbf_rows[j]] = linear_part - residual
            # -mu * Hessian of the row: -2 mu on p_{k+1}, +2 (1 - gamma) mu on p_k.
            position_curvature[:-1] += 2.0 * (1.0 - gamma) * mu[j]
            position_curvature[1:] -= 2.0 * mu[j]
        self._a_values[self._dcbf_entries] = dcbf_values.ravel()
        if self._kernel is not None:
            K = len(data.slots)
            v_values = np.zeros((self._M, N, 6))
            self._lower[self._v_rows] = -np.inf
            v_values[:K], self._lower[self._v_rows[:K]] = viability_rows(data, self._kernel, states, gamma)
            self._a_values[self._v_entries] = v_values.ravel()

        # -nu . Hessian of z_{k+1} - f(z_k, u_k) = +nu . Hessian of f, on (theta_k, v_k).
        cost_diagonal = 2.0 * self._weights
        diagonal = cost_diagonal.copy()
        theta, v = z[:, 2], u[:, 0]
        cos, sin = np.cos(theta), np.sin(theta)
        block = np.zeros((N, 2, 2))
        block[:, 0, 0] = cost_diagonal[self._theta_v[:, 0]] - dt * v * (nu[:, 0] * cos + nu[:, 1] * sin)
        block[:, 0, 1] = block[:, 1, 0] = -dt * (nu[:, 0] * sin - nu[:, 1] * cos)
        block[:, 1, 1] = cost_diagonal[self._theta_v[:, 1]]
        block = _raise_eigenvalues(block, floor)
        diagonal[self._theta_v[:, 0]], diagonal[self._theta_v[:, 1]] = block[:, 0, 0], block[:, 1, 1]
        coupling = block[:, 0, 1]
        for index in (self._x_index, self._y_index):
            diagonal[index] = np.maximum(cost_diagonal[index] + position_curvature, floor)

        # q = -2 W x_ref - (P - 2 W) xbar: the Lagrangian's curvature taken about the iterate xbar.
        x_bar = np.concatenate([states.ravel(), inputs.ravel()])
        q = -cost_diagonal * data.target - (diagonal - cost_diagonal) * x_bar
        q[self._theta_v[:, 0]] -= coupling * x_bar[self._theta_v[:, 1]]
        q[self._theta_v[:, 1]] -= coupling * x_bar[self._theta_v[:, 0]]
        return np.concatenate([diagonal, coupling]), q


class _FixedPattern:
    """A CSC matrix whose sparsity never changes: values are given in the order of (rows, cols)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
        order = np.arange(1, len(rows) + 1, dtype=float)
        self.matrix = sp.csc_matrix((order, (rows, cols)), shape=shape)
        self._order = self.matrix.data.astype(int) - 1  # CSC slot i holds entry _order[i]

    @property
    def nnz(self) -> int:
        return len(self._order)

    def data_in_order(self, values: np.ndarray) -> np.ndarray:
        """CSC data of the matrix with these entry values (same order as the pattern's rows and cols)."""
        return values[self._order]

    def with_values(self, values: np.ndarray) -> sp.csc_matrix:
        """The matrix with these entry values (same order as the pattern's rows and cols)."""
        self.matrix.data = self.data_in_order(values)
        return self.matrix


def _raise_eigenvalues(blocks: np.ndarray, floor: float) -> np.ndarray:
    """Symmetric blocks (K, n, n) with every eigenvalue raised to at least ``floor``."""
    values, vectors = np.linalg.eigh(blocks)
    return np.einsum("kij,kj,klj->kil", vectors, np.maximum(values, floor), vectors)


def _shift(values: np.ndarray) -> np.ndarray:
    """Per-stage values (N, ...) advanced one stage, the last repeated."""
    return np.concatenate([values[1:], values[-1:]]) if len(values) else values


@dc.dataclass(frozen=True)
class _QpResult:
    success: bool
    status: str
    x: np.ndarray  # (n,)
    y: np.ndarray  # (m,) OSQP's sign: > 0 where an upper bound is active, < 0 where a lower one is


class _OsqpWorkspace:
    """One OSQP workspace, set up once with the QP's fixed patterns and updated in place for every QP."""

    def __init__(self, P: _FixedPattern, A: _FixedPattern, lower: np.ndarray, upper: np.ndarray):
        self._P, self._A = P, A
        n = P.matrix.shape[0]
        # Set up with a positive definite stand-in for P (the real values come with each update).
        stand_in = np.concatenate([np.ones(n), np.full(P.nnz - n, 1e-3)])
        self._solver = osqp.OSQP()
        self._solver.setup(
            P.with_values(stand_in),
            np.zeros(n),
            A.with_values(np.ones(A.nnz)),
            lower,
            upper,
            verbose=False,
            eps_abs=1e-5,
            eps_rel=1e-5,
            polishing=True,
            max_iter=20000,
            warm_starting=True,
        )  # fmt: skip; polishing: the exact active set

    def solve(self, p_values, q, a_values, lower, upper, x_guess) -> _QpResult:
        self._solver.update(
            Px=self._P.data_in_order(p_values), q=q, Ax=self._A.data_in_order(a_values), l=lower, u=upper
        )
        self._solver.warm_start(x=x_guess)
        result = self._solver.solve(raise_error=False)
        success = result.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return _QpResult(success, result.info.status, result.x, result.y)


class _ClarabelProgram:
    """The same QP through Drake's ``MathematicalProgram`` and Clarabel (interior point), built once."""

    def __init__(self, P: _FixedPattern, A: _FixedPattern, lower: np.ndarray, upper: np.ndarray):
        self._P, self._A = P, A
        n = P.matrix.shape[0]
        self._prog = MathematicalProgram()
        self._x = self._prog.NewContinuousVariables(n, "x")
        self._cost = self._prog.AddQuadraticCost(np.eye(n), np.zeros(n), self._x, is_convex=True)
        self._rows = self._prog.AddLinearConstraint(A.with_values(np.ones(A.nnz)), lower, upper, self._x)
        self._solver, self._options = ClarabelSolver(), SolverOptions()
        for key, value in {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}.items():
            self._options.SetOption(self._solver.solver_id(), key, value)

    def solve(self, p_values, q, a_values, lower, upper, x_guess) -> _QpResult:
        upper_triangle = self._P.with_values(p_values).toarray()
        hessian = upper_triangle + upper_triangle.T - np.diag(np.diag(upper_triangle))
        self._cost.evaluator().UpdateCoefficients(hessian, q, 0.0, is_convex=True)
        self._rows.evaluator().UpdateCoefficients(self._A.with_values(a_values), lower, upper)
        result = self._solver.Solve(self._prog, None, self._options)
        # Drake's multipliers are >= 0 on active lower bounds: the negative of OSQP's sign.
        return _QpResult(
            result.is_success(), result.get_solution_result().name, result.GetSolution(self._x),
            -result.GetDualSolution(self._rows),
        )  # fmt: skip


def _qp_backend(name: str, P: _FixedPattern, A: _FixedPattern, lower, upper) -> _OsqpWorkspace | _ClarabelProgram:
    """``sqp.qp_solver``: osqp (a persistent workspace) or clarabel (through MathematicalProgram)."""
    return (_ClarabelProgram if name == "clarabel" else _OsqpWorkspace)(P, A, lower, upper)
