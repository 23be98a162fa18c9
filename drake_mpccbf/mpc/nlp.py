"""The ``ipopt`` and ``snopt`` solver modes: eq. (20)-(26) as one MathematicalProgram.

Decision variables: states Z (N + 1, 3) and inputs U (N, 2). The obstacle
data the DCBF needs (predicted centres C (N + 1, M, 2) and squared keep-out
radii rho (M,)) are *parameters*: variables pinned by bounding boxes, which
IPOPT removes from the problem (``fixed_variable_treatment=make_parameter``).
The program is built once; each step only updates

- the bounds that pin Z[0] to the measured pose (eq. 22) and the parameters,
- the workspace box (``problem.workspace_bounds``: grown to hold a robot outside it),
- the coefficients of the quadratic cost toward the planner's reference
  (eq. 4-5, 20),
- with the viability barrier, V's linearised rows (``problem.viability_rows``),

then warm-starts from the shifted previous solution and solves with IPOPT (with the viability barrier, once
more where V's rows made the program infeasible: see ``solve``).
The dynamics (eq. 21) are symbolic expressions built by
``dynamics.unicycle_step``; every DCBF row (eq. 26) is a QuadraticConstraint
with the constant coefficients of ``barriers.dcbf_quadratic_form``. Both are
evaluated in C++, with no Python callback in the solver loop.

Obstacle slots are reserved up to ``max_obstacles``; the DCBF rows of a slot
with no obstacle, or whose obstacle's rows cannot bind this step (``problem.dcbf_can_bind``), are taken
out of the program (and put back when needed), so the solver never sees them.
A step whose reference is feasible is answered without a solve (``problem.reference_shortcut``).

Terminal set (eq. 25): a hard terminal set around a goal several metres away
is infeasible with N = 8 (0.18 m of reach), so Z_f is the workspace and the
terminal cost p(.) with weight P carries the stabilising role. Workspace
(eq. 23): a box on the position of z_1..z_N, grown to hold z_0 where it is outside.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.solvers import (
    IpoptSolver,
    MathematicalProgram,
    QuadraticConstraint,
    SnoptSolver,
    SolutionResult,
    SolverOptions,
)

from drake_mpccbf.barriers import dcbf_quadratic_form
from drake_mpccbf.dynamics import unicycle_step
from drake_mpccbf.mpc.problem import (
    MpcSolution,
    MpcStepData,
    mpc_step_data,
    reference_shortcut,
    viability_rows,
    workspace_bounds,
)
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.scenario import ControllerConfig, RobotLimits, Workspace
from drake_mpccbf.viability.kernel import barrier_tables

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
        G, g = limits.wheel_rows()  # the wheel limit G u_k <= g (no rows: the box alone)
        if len(g):
            for k in range(N):
                prog.AddLinearConstraint(G, np.full(len(g), -np.inf), g, U[k])
        self._workspace_box = prog.AddBoundingBoxConstraint(*workspace_bounds(workspace, None, N), Z[1:, :2].ravel())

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
        self._slot_rows_in = [True] * M  # whether slot j's DCBF rows are in the program

        # With the viability barrier: per slot and step, the DCBF row on V linearised about the step's plan
        # (problem.viability_rows), updated in place each solve; an unused slot's rows are 0 >= -inf.
        self._kernel = barrier_tables(controller, limits)
        self._viability_rows = []
        self._viability_slots_on = 0  # slots whose V rows are on (the rest are 0 >= -inf)
        if self._kernel is not None:
            for _ in range(M):
                self._viability_rows.append(
                    [
                        prog.AddLinearConstraint(
                            np.zeros((1, 6)), [-np.inf], [np.inf], np.concatenate([Z[k], Z[k + 1]])
                        )
                        for k in range(N)
                    ]
                )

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
        radii: np.ndarray,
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
        data = mpc_step_data(z0, reference, obstacles, radii, self.config, self.limits)
        shortcut = reference_shortcut(data, self.config, self.limits, self.workspace, started, self._kernel)
        if shortcut is not None:
            return shortcut
        self._initial_state.evaluator().set_bounds(data.z0, data.z0)
        self._workspace_box.evaluator().set_bounds(*workspace_bounds(self.workspace, data.z0, self.config.horizon))
        x_ref, w = data.target, self._weights
        self._cost.evaluator().UpdateCoefficients(
            2 * np.diag(w), -2 * w * x_ref, float(np.sum(w * x_ref * x_ref)), is_convex=True
        )
        parameters = self._set_obstacles(data)

        plan = warm_start or (data.target_states, data.target_inputs)
        if self._kernel is not None:
            self._set_viability_rows(data, plan[0])
        guess = _scatter_guess(self._guess_order, data.z0, plan, parameters)
        start = time.perf_counter()
        result = self._solver.Solve(self._prog, guess, self._options)
        infeasible = result.get_solution_result() == SolutionResult.kInfeasibleConstraints
        if infeasible and self._kernel is not None and len(data.slots):
            # V's rows, linearised about a plan that runs into a kink, can exclude every plan where the exact
            # conditions do not (a robot pinched between two obstacles, tests/test_viability_control.py).
            # Linearised about standing still, holding the pose meets the row of every static obstacle with
            # V(z0) >= 0. Only on infeasibility: a solve that ran out of time is not given a second one.
            stopped = (np.tile(data.z0, (self.config.horizon + 1, 1)), np.zeros((self.config.horizon, 2)))
            self._set_viability_rows(data, stopped[0])
            result = self._solver.Solve(
                self._prog, _scatter_guess(self._guess_order, data.z0, stopped, parameters), self._options
            )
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
        """Pin the first K slots' parameters to the step's obstacles, with only the DCBF rows that can bind in
        the program (``data.distance_rows``); [C, rho] (flat)."""
        K = len(data.slots)
        for j, rows in enumerate(self._slot_rows):
            wanted = j < K and bool(data.distance_rows[j])
            if wanted != self._slot_rows_in[j]:
                for row in rows:
                    (self._prog.AddConstraint if wanted else self._prog.RemoveConstraint)(row)
                self._slot_rows_in[j] = wanted
        centres = np.zeros((self._N + 1, self._M, 2))
        centres[:, :K] = data.centres
        radii_squared = np.zeros(self._M)
        radii_squared[:K] = data.radii_squared
        self._centres.evaluator().set_bounds(centres.ravel(), centres.ravel())
        self._radii_squared.evaluator().set_bounds(radii_squared, radii_squared)
        return np.concatenate([centres.ravel(), radii_squared])

    def _set_viability_rows(self, data: MpcStepData, states: np.ndarray) -> None:
        """The first K slots' V rows linearised about ``states`` (N + 1, 3) (z_0 set to the pose); the rest off."""
        states = np.array(states, dtype=float)
        states[0] = data.z0
        A, lower = viability_rows(data, self._kernel, states, self.config.gamma)
        K = len(data.slots)
        for j in range(K):
            for k, row in enumerate(self._viability_rows[j]):
                row.evaluator().UpdateCoefficients(A[j, k][None], [lower[j, k]], [np.inf])
        for j in range(K, self._viability_slots_on):  # slots used last step, free now
            for row in self._viability_rows[j]:
                row.evaluator().UpdateCoefficients(np.zeros((1, 6)), [-np.inf], [np.inf])
        self._viability_slots_on = K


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
