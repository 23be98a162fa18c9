"""The ``sqp`` solver mode: eq. (20)-(26) by sequential quadratic programming.

Each iteration solves one QP, min 0.5 x'Px + q'x s.t. l <= Ax <= u, over the
same decision variables as the NLP (x = [Z (N + 1, 3), U (N, 2)], and with a
response lag the body velocities S (N + 1, 2): S_0 pinned, S_{k+1} = a S_k +
(1 - a) U_k, the pose step integrating m_k = (1 - b) U_k + b S_k; see mpc/nlp.py).
P and A keep one sparsity pattern for good; each QP updates their values and the bounds:

- the pin z_0 = measured pose (and S_0 = the velocity as u_0 takes over), the
  input box and the workspace box;
- the dynamics (eq. 21) linearised at the current iterate;
- the DCBF rows (eq. 26) linearised: N rows per obstacle slot (l = -inf while
  the slot is empty); with a model error bound, row 0's lower bound raised by
  the step's margin (``problem.mpc_step_data``);
- P: eq. (20) plus the curvature of the constraints weighted by the
  multipliers of the previous QP (the exact Hessian of the Lagrangian),
  made convex. That Hessian is block diagonal by stage: the DCBF adds a
  multiple of the identity on each position p_k, the dynamics a block on
  (theta_k, v_k), or with a lag on (theta_k, v_k, s_v,k), since the step's
  speed is m_v,k. Each block's eigenvalues are raised to ``hessian_floor``.

``qp_solver: osqp`` (the default) keeps one OSQP workspace, set up once and
updated in place; ``clarabel`` solves the same matrices through Drake's
``MathematicalProgram`` with Clarabel.

Over 500 lines: the solver, the fixed sparsity patterns it updates in place and its two QP back ends (one
OSQP workspace, or Clarabel through ``MathematicalProgram``) are one concept.

Warm-started from the previous plan and multipliers, one iteration per step
(``sqp.iterations = 1``) is a real-time iteration; a cold start iterates to
convergence (at most ``sqp.cold_iterations``). An infeasible QP is re-linearised
once at the robot standing still.

Why the applied input stays exactly safe: z_0 (and S_0) are pinned, so p_1 is linear in
u_0 and the linearised dynamics of step 0 are exact; h is convex in p_1 and
h(p_0) is a constant, so the linearised DCBF row of step 0 is a conservative
(inner) version of the true one. Whatever the QP returns for u_0 satisfies
eq. (19) for the first step (with ``_ROW0_BACKOFF`` to spare for the QP
solver's tolerance); the policy's check confirms it every sample.
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import time

import numpy as np
import osqp
import scipy.sparse as sp
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, keep_out_barrier_gradient
from drake_mpccbf.config.schema import ControllerConfig, Workspace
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
from drake_mpccbf.robot.kinematics import unicycle_step, unicycle_step_jacobians
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse, FirstStepMisses, decay, mean_weight, rollout_with_response
from drake_mpccbf.viability.kernel import barrier_tables

_ROW0_BACKOFF = 1e-4  # [m^2] row 0 is tightened by this, above the QP solver's feasibility tolerance


class MpcCbfSqpProblem:
    """Eq. (20)-(26) by SQP on a QP program built once; same interface as ``MpcCbfProblem``."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        self.config, self.limits, self.workspace = controller, limits, workspace
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M
        self._lag = controller.response.lag_s
        velocities = 2 * (N + 1) if self._lag > 0 else 0
        self._n = n = 5 * N + 3 + velocities  # x = [Z (N + 1, 3), U (N, 2), S (N + 1, 2) with a lag] row-major
        z_index = np.arange(3 * (N + 1)).reshape(N + 1, 3)
        u_index = 3 * (N + 1) + np.arange(2 * N).reshape(N, 2)
        self._s_index = 5 * N + 3 + np.arange(velocities).reshape(-1, 2)

        # Rows of A, in this order: the pin z_0 = measured pose (3), the dynamics z_{k+1} - A_k z_k - B_k m_k =
        # f(zbar_k, mbar_k) - A_k zbar_k - B_k mbar_k (3 N; m_k = u_k without a lag), M slots of N DCBF rows (a
        # slot without an obstacle has l = -inf), the input box (2 N) and the workspace box on p_1..p_N (2 N).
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
        # Then the wheel limit G u_k <= g on every u_k (none without one): constant rows.
        G, g = limits.wheel_rows()
        wheel_rows = box_rows[-1] + 1 + slots_on_V * N + np.arange(len(g) * N)
        wheel_cols = np.repeat(u_index, len(g), axis=0).ravel()  # (v_k, omega_k) of each of step k's rows
        # Last, with a lag: the pin S_0 = velocity (2) and S_{k+1} - a S_k - (1 - a) U_k = 0 (2 N), constant rows.
        first_lag_row = box_rows[-1] + 1 + slots_on_V * N + len(g) * N
        lag_rows, lag_cols, lag_values = self._lag_pattern(first_lag_row, u_index)
        self._s_pin_rows = first_lag_row + np.arange(2 if self._lag > 0 else 0)
        rows = np.concatenate(
            [
                pin_rows,
                3 + dyn_rows,
                np.repeat(self._dcbf_rows.ravel(), 4),
                box_rows,
                np.repeat(self._v_rows.ravel(), 6),
                np.repeat(wheel_rows, 2),
                lag_rows,
            ]
        )
        cols = np.concatenate(
            [
                pin_cols,
                dyn_cols,
                np.tile(dcbf_cols.ravel(), M),
                box_cols,
                np.tile(v_cols.ravel(), slots_on_V),
                wheel_cols,
                lag_cols,
            ]
        )
        row_count = first_lag_row + (2 * (N + 1) if self._lag > 0 else 0)
        self._A = _FixedPattern(rows, cols, shape=(row_count, n))
        self._a_values = np.ones(len(rows))
        wheel_start = len(rows) - len(lag_rows) - 2 * len(g) * N
        self._a_values[wheel_start : wheel_start + 2 * len(g) * N] = np.tile(G.ravel(), N)
        self._a_values[len(rows) - len(lag_rows) :] = lag_values
        self._dyn_entries = slice(3, 3 + len(dyn_rows))
        self._dcbf_entries = slice(3 + len(dyn_rows), 3 + len(dyn_rows) + 4 * M * N)
        v_start = 3 + len(dyn_rows) + 4 * M * N + len(box_rows)
        self._v_entries = slice(v_start, v_start + 6 * slots_on_V * N)
        u_max = np.tile([limits.v_max, limits.omega_max], N)
        self._workspace_rows = box_rows[2 * N :]  # p_1 .. p_N, bounded by workspace_bounds each solve
        workspace_lower, workspace_upper = workspace_bounds(workspace, None, N)
        box_lower, box_upper = np.concatenate([-u_max, workspace_lower]), np.concatenate([u_max, workspace_upper])
        off = np.full(slots_on_V * N, np.inf)
        lag_bounds = np.zeros(row_count - first_lag_row)
        self._lower = np.concatenate(
            [np.zeros(3 + 3 * N), np.full(M * N, -np.inf), box_lower, -off, np.full(len(g) * N, -np.inf), lag_bounds]
        )
        self._upper = np.concatenate(
            [np.zeros(3 + 3 * N), np.full(M * N, np.inf), box_upper, off, np.tile(g, N), lag_bounds]
        )

        self._weights = np.concatenate(
            [
                np.tile(controller.state_weights, N),
                controller.terminal_weights,
                np.tile(controller.input_weights, N),
                np.zeros(velocities),
            ]
        )  # S has no cost
        # P, upper triangle: the diagonal, and the pairs of each stage's block, where the dynamics' curvature
        # couples (theta_k, v_k), or with a lag (theta_k, v_k, s_v,k).
        block = [z_index[:-1, 2], u_index[:, 0]] + ([self._s_index[:-1, 0]] if self._lag > 0 else [])
        self._block = np.stack(block, axis=1)  # (N, 2 or 3)
        self._block_pairs = np.array(list(itertools.combinations(range(self._block.shape[1]), 2)))  # (pairs, 2)
        pair_rows = self._block[:, self._block_pairs[:, 0]].T.ravel()  # pair by pair, stage by stage
        pair_cols = self._block[:, self._block_pairs[:, 1]].T.ravel()
        self._x_index, self._y_index = z_index[:, 0], z_index[:, 1]
        self._P = _FixedPattern(
            np.concatenate([np.arange(n), pair_rows]), np.concatenate([np.arange(n), pair_cols]), shape=(n, n)
        )
        self._qp = _qp_backend(controller.sqp.qp_solver, self._P, self._A, self._lower, self._upper)
        self._carry: tuple[np.ndarray, np.ndarray, dict] | None = None  # shifted plan, dynamics duals, DCBF duals

    @property
    def horizon(self) -> int:
        """N, the number of steps predicted."""
        return self._N

    def _u(self, k: int, i: int) -> int:
        return 3 * (self._N + 1) + 2 * k + i

    def _dynamics_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the dynamics Jacobian's entries, in the order ``_linearise`` fills them: per step,
        the x row (x_{k+1}, x_k, theta_k, v_k[, s_v,k]), the y row likewise and the theta row (theta_{k+1},
        theta_k, omega_k[, s_omega,k])."""
        N, lagged, rows, cols = self._N, self._lag > 0, [], []
        for k in range(N):
            z, z_next = 3 * k, 3 * (k + 1)
            for i in range(2):  # x, y: z_{k+1} - z_k - (dz/dtheta) theta_k - (dz/dm_v) m_v,k
                cols += [z_next + i, z + i, z + 2, self._u(k, 0)] + ([self._s_index[k, 0]] if lagged else [])
            cols += [z_next + 2, z + 2, self._u(k, 1)] + ([self._s_index[k, 1]] if lagged else [])
            rows += [3 * k] * (4 + lagged) + [3 * k + 1] * (4 + lagged) + [3 * k + 2] * (3 + lagged)
        return np.array(rows), np.array(cols)

    def _lag_pattern(self, first_row: int, u_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows, columns and (constant) values of the velocity rows from ``first_row`` on: S_0 (2), then
        S_{k+1} - a S_k - (1 - a) U_k (2 N); none without a lag."""
        if self._lag <= 0:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)
        a = decay(self._lag, self.config.dt)
        s = self._s_index
        rows = [first_row, first_row + 1]
        cols, values = [s[0, 0], s[0, 1]], [1.0, 1.0]
        for k in range(self._N):
            for i in range(2):
                rows += [first_row + 2 + 2 * k + i] * 3
                cols += [s[k + 1, i], s[k, i], u_index[k, i]]
                values += [1.0, -a, -(1.0 - a)]
        return np.array(rows), np.array(cols), np.array(values)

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
        """Solve from pose z0 (3,) toward ``reference`` around ``obstacles``: the arguments and the result of
        ``problem.MpcProblem.solve``. ``velocity`` pins S_0 with a response lag; ``misses`` raises the first rows'
        bounds, to what any u_0 needs (the QP keeps u_0's change out of its variables)."""
        started = time.perf_counter()
        data = mpc_step_data(
            z0,
            reference,
            obstacles,
            radii,
            config=self.config,
            limits=self.limits,
            velocity=velocity,
            misses=misses,
            kernel=self._kernel,
        ).with_margins_for_any_first_input()
        ids = [obstacles.obstacles[i].track_id for i in data.slots]
        shortcut = reference_shortcut(
            data, self.config, limits=self.limits, workspace=self.workspace, started=started, kernel=self._kernel
        )
        if shortcut is not None:
            # The optimum with no constraint active: every multiplier is zero.
            self._carry_over(
                shortcut.states, shortcut.inputs, np.zeros((self._N, 3)), np.zeros((len(ids), self._N)), ids
            )
            return shortcut
        start = time.perf_counter()  # the span the CasADi peers time too: the step's data in, the plan out
        self._lower[:3] = self._upper[:3] = data.z0
        self._lower[self._s_pin_rows] = self._upper[self._s_pin_rows] = data.velocity[: len(self._s_pin_rows)]
        self._lower[self._workspace_rows], self._upper[self._workspace_rows] = workspace_bounds(
            self.workspace, data.z0, self._N
        )
        target = np.concatenate([data.target, np.zeros(self._s_index.size)])
        states, inputs = warm_start or (data.target_states, data.target_inputs)
        states = np.array(states, dtype=float)
        states[0] = data.z0
        inputs = np.array(inputs, dtype=float)
        velocities = self._velocities(data, inputs)
        nu, mu = self._multipliers(warm_start, ids)
        iterations = self.config.sqp.iterations if nu is not None else self.config.sqp.cold_iterations
        if nu is None:
            nu, mu = np.zeros((self._N, 3)), np.zeros((len(ids), self._N))

        success, status, used, solved, restarted = False, "not solved", 0, 0, False
        while used < iterations + restarted:
            used += 1
            p_values, q = self._linearise(data, target, states, inputs, velocities, nu, mu)
            x_guess = np.concatenate([states.ravel(), inputs.ravel(), velocities.ravel()])
            result = self._qp.solve(p_values, q, self._a_values, lower=self._lower, upper=self._upper, x_guess=x_guess)
            if not result.success:
                if solved:
                    break  # keep the last QP's solution: its first input keeps eq. (19) (module docstring)
                if restarted:
                    success, status = False, result.status
                    break
                # Linearised far from a solution the QP can be infeasible where the NLP is not (after a fallback,
                # say); a robot stopped by its fallback would then stay stopped. Standing still keeps every
                # static obstacle's DCBF, so re-linearise once there (with a lag, at U = 0: braking from S_0).
                restarted = True
                states, inputs = np.tile(data.z0, (self._N + 1, 1)), np.zeros((self._N, 2))
                velocities = self._velocities(data, inputs)
                nu, mu = np.zeros_like(nu), np.zeros_like(mu)
                continue
            solved += 1
            success, status = True, result.status
            z_end, u_end = 3 * (self._N + 1), 5 * self._N + 3
            new_states = result.x[:z_end].reshape(self._N + 1, 3)
            new_inputs = result.x[z_end:u_end].reshape(self._N, 2)
            velocities = result.x[u_end:].reshape(-1, 2)
            step = max(np.max(np.abs(new_states - states)), np.max(np.abs(new_inputs - inputs)))
            states, inputs = new_states, new_inputs
            # Multipliers >= 0 on active lower bounds (OSQP's y is their negative).
            nu = -result.y[self._dynamics_rows].reshape(self._N, 3)
            mu = -result.y[self._dcbf_rows[: len(ids)]]
            if step < self.config.sqp.tolerance:
                break
        elapsed = time.perf_counter() - start

        x = np.concatenate([states.ravel(), inputs.ravel(), velocities.ravel()])
        cost = float(np.sum(self._weights * (x - target) ** 2))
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

    def _velocities(self, data: MpcStepData, inputs: np.ndarray) -> np.ndarray:
        """The iterate's S (N + 1, 2): the response to ``inputs`` (N, 2) from ``data.velocity``; (0, 2) without a
        lag."""
        if self._lag <= 0:
            return np.zeros((0, 2))
        return rollout_with_response(data.z0, CommandResponse(data.velocity, self._lag), inputs, self.config.dt)[2]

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

    def _linearise(
        self, data: MpcStepData, target: np.ndarray, states, inputs, velocities, nu, mu
    ) -> tuple[np.ndarray, np.ndarray]:
        """Update A's values and bounds at the iterate (states (N + 1, 3), inputs (N, 2), velocities (N + 1, 2) or
        (0, 2)) with multipliers nu (N, 3), mu (K, N); return the values of P (in its pattern's order) and q
        for the cost toward ``target`` (n,)."""
        N, dt, gamma, floor = self._N, self.config.dt, self.config.gamma, self.config.sqp.hessian_floor
        lagged = self._lag > 0
        b = mean_weight(self._lag, dt) if lagged else 0.0
        z, u = states[:-1], inputs
        m = (1.0 - b) * u + b * velocities[:-1] if lagged else u  # the velocity each pose step integrates
        A, B = unicycle_step_jacobians(z, m, dt)
        ones = np.ones((N, 1))

        def on_inputs(column: np.ndarray) -> list[np.ndarray]:  # dz/dm -> the entries on u_k [and s_k]
            return [-(1.0 - b) * column] + ([-b * column] if lagged else [])

        # Each step's x, y and theta rows, in ``_dynamics_pattern``'s order.
        x_row = [ones, -A[:, 0, [0]], -A[:, 0, [2]], *on_inputs(B[:, 0, [0]])]
        y_row = [ones, -A[:, 1, [1]], -A[:, 1, [2]], *on_inputs(B[:, 1, [0]])]
        theta_row = [ones, -A[:, 2, [2]], *on_inputs(B[:, 2, [1]])]
        self._a_values[self._dyn_entries] = np.concatenate(x_row + y_row + theta_row, axis=1).ravel()
        offset = unicycle_step(z, m, dt) - np.einsum("kij,kj->ki", A, z) - np.einsum("kij,kj->ki", B, m)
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
            linear_part[0] += _ROW0_BACKOFF + data.first_row_bounds[j]  # the model error's margin (0 without)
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

        # -nu . Hessian of z_{k+1} - f(z_k, m_k) = +nu . Hessian of f, on (theta_k, m_v,k); m_v,k is v_k, or
        # (1 - b) v_k + b s_v,k with a lag.
        cost_diagonal = 2.0 * self._weights
        diagonal = cost_diagonal.copy()
        cos, sin = np.cos(z[:, 2]), np.sin(z[:, 2])
        theta_speed = -dt * (nu[:, 0] * sin - nu[:, 1] * cos)
        size = self._block.shape[1]
        block = np.zeros((N, size, size))
        block[:, 0, 0] = cost_diagonal[self._block[:, 0]] - dt * m[:, 0] * (nu[:, 0] * cos + nu[:, 1] * sin)
        block[:, 0, 1] = block[:, 1, 0] = (1.0 - b) * theta_speed
        if lagged:
            block[:, 0, 2] = block[:, 2, 0] = b * theta_speed
        for i in range(1, size):
            block[:, i, i] = cost_diagonal[self._block[:, i]]
        block = _raise_eigenvalues(block, floor)
        for i in range(size):
            diagonal[self._block[:, i]] = block[:, i, i]
        for index in (self._x_index, self._y_index):
            diagonal[index] = np.maximum(cost_diagonal[index] + position_curvature, floor)
        diagonal[self._s_index.ravel()] = np.maximum(diagonal[self._s_index.ravel()], floor)  # no cost on S
        pairs = block[:, self._block_pairs[:, 0], self._block_pairs[:, 1]].T  # (pairs, N), P's pattern order

        # q = -2 W x_ref - (P - 2 W) xbar: the Lagrangian's curvature taken about the iterate xbar.
        x_bar = np.concatenate([states.ravel(), inputs.ravel(), velocities.ravel()])
        q = -cost_diagonal * target - (diagonal - cost_diagonal) * x_bar
        for (i, j), values in zip(self._block_pairs, pairs, strict=True):
            q[self._block[:, i]] -= values * x_bar[self._block[:, j]]
            q[self._block[:, j]] -= values * x_bar[self._block[:, i]]
        return np.concatenate([diagonal, pairs.ravel()]), q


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
        )  # polishing: the exact active set

    def solve(
        self,
        p_values: np.ndarray,
        q: np.ndarray,
        a_values: np.ndarray,
        *,
        lower: np.ndarray,
        upper: np.ndarray,
        x_guess: np.ndarray,
    ) -> _QpResult:
        """Solve the QP with P's values ``p_values`` (its pattern's order), q, A's values ``a_values`` and the
        row bounds ``lower``, ``upper``, warm-started at ``x_guess`` (n,)."""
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

    def solve(
        self,
        p_values: np.ndarray,
        q: np.ndarray,
        a_values: np.ndarray,
        *,
        lower: np.ndarray,
        upper: np.ndarray,
        x_guess: np.ndarray,
    ) -> _QpResult:
        """As ``_OsqpWorkspace.solve``; an interior point method takes no guess."""
        upper_triangle = self._P.with_values(p_values).toarray()
        hessian = upper_triangle + upper_triangle.T - np.diag(np.diag(upper_triangle))
        self._cost.evaluator().UpdateCoefficients(hessian, q, 0.0, is_convex=True)
        self._rows.evaluator().UpdateCoefficients(self._A.with_values(a_values), lower, upper)
        result = self._solver.Solve(self._prog, None, self._options)
        # Drake's multipliers are >= 0 on active lower bounds: the negative of OSQP's sign.
        return _QpResult(
            result.is_success(),
            result.get_solution_result().name,
            result.GetSolution(self._x),
            -result.GetDualSolution(self._rows),
        )


def _qp_backend(name: str, P: _FixedPattern, A: _FixedPattern, lower, upper) -> _OsqpWorkspace | _ClarabelProgram:
    """``sqp.qp_solver``: osqp (a persistent workspace) or clarabel (through MathematicalProgram)."""
    return (_ClarabelProgram if name == "clarabel" else _OsqpWorkspace)(P, A, lower, upper)
