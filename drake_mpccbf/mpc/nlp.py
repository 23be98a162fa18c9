"""The ``ipopt`` and ``snopt`` solver modes: eq. (20)-(26) as one MathematicalProgram.

Decision variables: states Z (N + 1, 3) and inputs U (N, 2); with a response lag
(``controller.response.lag_s``, drake_mpccbf.robot.model) the state is augmented with the body velocity
S (N + 1, 2): S_0 pinned to the velocity as u_0 takes over, S_{k+1} = a S_k + (1 - a) U_k, and the pose
step integrates the mean velocity (1 - b) U_k + b S_k (a = ``model.decay``, b = ``model.mean_weight``
over dt). The obstacle
data the DCBF needs (predicted centres C (N + 1, M, 2) and squared keep-out
radii rho (M,)) are *parameters*: variables pinned by bounding boxes, which
IPOPT removes from the problem (``fixed_variable_treatment=make_parameter``).
The program is built once; each step only updates

- the bounds that pin Z[0] to the measured pose (eq. 22) and the parameters,
- the workspace box (``problem.workspace_bounds``: grown to hold a robot outside it),
- the coefficients of the quadratic cost toward the planner's reference
  (eq. 4-5, 20),
- with the viability barrier, V's linearised rows (``problem.viability_rows``),
- with a model error bound, the first rows' margins, affine in u_0's change from the command in flight: a
  variable D (2,) >= |u_0 - u_in_flight| enters the first rows' bounds with their slopes
  (``problem.MpcStepData.first_row_slopes``), so holding the command costs only its own misses,

then warm-starts from the shifted previous solution and solves with IPOPT (with the viability barrier, once
more where V's rows made the program infeasible, or where the solution misses the first rows on the exact V:
see ``solve``; and not at all where a linear program proves V's first rows exclude every command:
``first_step.FirstRowsCertificate``).
The dynamics (eq. 21) are symbolic expressions built by
``kinematics.unicycle_step``; every DCBF row (eq. 26) is a QuadraticConstraint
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
    MathematicalProgramResult,
    QuadraticConstraint,
    SnoptSolver,
    SolutionResult,
    SolverOptions,
)

from drake_mpccbf.barriers import dcbf_quadratic_form
from drake_mpccbf.config.schema import ControllerConfig, Workspace
from drake_mpccbf.mpc.first_step import FirstRowsCertificate, tolerance_misses
from drake_mpccbf.mpc.problem import (
    CPU_TIME_CAP,
    MpcSolution,
    MpcStepData,
    mpc_step_data,
    proven_first_residuals,
    reference_shortcut,
    viability_residuals,
    viability_rows,
    workspace_bounds,
)
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse, FirstStepMisses, decay, mean_weight, rollout_with_response
from drake_mpccbf.viability.kernel import barrier_tables

# IPOPT stops at the first iterate that is feasible to 1e-8 with complementarity 1e-7 and an optimality
# (dual) error of 1e-3: the plan is as safe as a tight solve, and the closed loop the same (tests/test_solver_modes.py).
IPOPT_SETTINGS = {
    "print_level": 0,
    "sb": "yes",
    "tol": 1e-5,
    "acceptable_tol": 1e-3,
    # IPOPT's default, stated: the certificate of mpc/first_step.py reads it (a success misses no row by more).
    "constr_viol_tol": 1e-4,
    "acceptable_iter": 1,
    "acceptable_constr_viol_tol": 1e-8,
    "acceptable_compl_inf_tol": 1e-7,
    "acceptable_dual_inf_tol": 1e-3,
    "max_iter": 300,
    # The adaptive barrier update's probing oracle: one extra back-solve per iteration instead of the quality
    # function's search (20-25 % less time per solve on this problem, the same closed loops;
    # docs/results/performance.md).
    "mu_oracle": "probing",
}


# Drake's IPOPT factors with SPRAL, whose defaults suit large problems. Its supernode amalgamation (nemin 32) merges
# this program's small fronts into dense blocks: nemin 8 takes 13-38 % off the median solve at N = 8-50, with the
# same closed loops (docs/results/performance/spral-nemin.md). It changes the factorisation's rounding, not the program.
SPRAL_SETTINGS = {"spral_scaling": "none", "spral_nemin": 8}

# Where a solution misses V's first rows on the exact V, the solve once more tightens them by this many times what a
# point within IPOPT's constr_viol_tol can miss them by (first_step.tolerance_misses, about 3e-4 m): the one-step
# check holds the command to them within 1e-6. Untightened, a solution on a binding row 0 missed it by 1e-5 to 3e-4 m
# and was refused: on the Burger profile 35 of the 73 fallback steps of campaign mixed #36 (LiDAR, N = 20). Only
# there: tightened always, a robot pinched a few mm from two kernels' edges (tests/test_viability_control.py) has
# no plan, since holding the pose keeps row 0 by only gamma V.
_ROW0_BACKOFF = 2.0


class MpcCbfProblem:
    """Eq. (20)-(26), built once, updated and solved each control step with IPOPT or SNOPT."""

    def __init__(
        self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace, *, bound_error: bool = False
    ):
        """``bound_error``: the first DCBF rows get a lower bound each solve (``solve``'s ``error``)."""
        self.config = controller
        self.limits = limits
        self.workspace = workspace
        self._bound_error = bound_error
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M

        prog = MathematicalProgram()
        Z = prog.NewContinuousVariables(N + 1, 3, "z")
        U = prog.NewContinuousVariables(N, 2, "u")
        C = prog.NewContinuousVariables((N + 1) * M, 2, "c").reshape(N + 1, M, 2)
        rho = prog.NewContinuousVariables(M, "rho")
        self._Z, self._U = Z, U
        self._decisions = np.concatenate([Z.ravel(), U.ravel()])
        self._lag = controller.response.lag_s
        S = prog.NewContinuousVariables(N + 1, 2, "s") if self._lag > 0 else np.zeros((0, 2))
        # With a model error bound, a variable per slot: the lower bound of its first DCBF row, tied to u_0's change
        # below (it enters the row as -beta, since a QuadraticConstraint's bounds cannot be updated).
        beta = prog.NewContinuousVariables(M, "beta") if bound_error else np.zeros(0)
        # And D >= |u_0 - the command in flight|, the change the first rows' margins grow with.
        D = prog.NewContinuousVariables(2, "change") if bound_error else np.zeros(0)
        # Position in the program's variable vector of [Z, U, C, rho, beta, D, S] in row-major order.
        self._guess_order = prog.FindDecisionVariableIndices(
            np.concatenate([self._decisions, C.ravel(), rho, beta, D, S.ravel()])
        )

        self._initial_state = prog.AddBoundingBoxConstraint(np.zeros(3), np.zeros(3), Z[0])
        applied = U  # the velocity each pose step integrates
        if self._lag > 0:
            self._initial_velocity = prog.AddBoundingBoxConstraint(np.zeros(2), np.zeros(2), S[0])
            a, b = decay(self._lag, controller.dt), mean_weight(self._lag, controller.dt)
            with np.errstate(invalid="ignore"):  # numpy's FP checks misfire on symbolic object arrays
                prog.AddLinearEqualityConstraint((S[1:] - a * S[:-1] - (1 - a) * U).ravel(), np.zeros(2 * N))
                applied = (1 - b) * U + b * S[:-1]
        self._centres = prog.AddBoundingBoxConstraint(np.zeros(C.size), np.zeros(C.size), C.ravel())
        self._radii_squared = prog.AddBoundingBoxConstraint(np.zeros(M), np.zeros(M), rho)
        if bound_error:
            # beta_j = base_j + slope_j . D, and D >= +-(u_0 - u_in_flight): coefficients and bounds set each solve.
            self._first_row_bounds = [
                prog.AddLinearEqualityConstraint(np.array([[1.0, 0.0, 0.0]]), [0.0], np.concatenate([[beta[j]], D]))
                for j in range(M)
            ]
            eye = np.eye(2)
            self._change_above = prog.AddLinearConstraint(
                np.hstack([eye, -eye]), np.full(2, -np.inf), np.zeros(2), np.concatenate([U[0], D])
            )
            self._change_below = prog.AddLinearConstraint(
                np.hstack([eye, eye]), np.zeros(2), np.full(2, np.inf), np.concatenate([U[0], D])
            )
        u_max = np.tile([limits.v_max, limits.omega_max], N)
        prog.AddBoundingBoxConstraint(-u_max, u_max, U.ravel())
        G, g = limits.wheel_rows()  # the wheel limit G u_k <= g (no rows: the box alone)
        if len(g):
            for k in range(N):
                prog.AddLinearConstraint(G, np.full(len(g), -np.inf), g, U[k])
        self._workspace_box = prog.AddBoundingBoxConstraint(*workspace_bounds(workspace, None, N), Z[1:, :2].ravel())

        with np.errstate(invalid="ignore"):  # numpy's FP checks misfire on symbolic object arrays
            residual = Z[1:] - unicycle_step(Z[:-1], applied, controller.dt)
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
                Q_row, b_row = Q, b
                if k == 0 and bound_error:
                    y, Q_row, b_row = np.append(y, beta[j]), np.pad(Q, ((0, 1), (0, 1))), np.append(b, -1.0)
                rows.append(
                    prog.AddQuadraticConstraint(
                        Q_row, b_row, 0.0, np.inf, y, QuadraticConstraint.HessianType.kIndefinite
                    )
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
                # Row 0 also reads D (its margin's growth with u_0's change) when the error is bounded.
                self._viability_rows.append(
                    [
                        prog.AddLinearConstraint(
                            np.zeros((1, 6 + (2 if k == 0 else 0) * bound_error)),
                            [-np.inf],
                            [np.inf],
                            np.concatenate([Z[k], Z[k + 1], D if k == 0 else []]),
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
        self._certificate = None
        if self._kernel is not None:  # mean_weight is 0 without a lag
            self._certificate = FirstRowsCertificate(
                limits,
                dt=controller.dt,
                mean_weight=mean_weight(self._lag, controller.dt),
                slots=M,
                tolerance=IPOPT_SETTINGS["constr_viol_tol"],
            )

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
        *,
        warm_start: tuple[np.ndarray, np.ndarray] | None = None,
        velocity: np.ndarray | None = None,
        misses: FirstStepMisses | None = None,
    ) -> MpcSolution:
        """Solve from pose z0 (3,) toward ``reference`` around ``obstacles``: the arguments and the result of
        ``problem.MpcProblem.solve``. ``velocity`` pins S_0 with a response lag; ``misses`` needs ``bound_error``."""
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
        )
        shortcut = reference_shortcut(
            data, self.config, limits=self.limits, workspace=self.workspace, started=started, kernel=self._kernel
        )
        if shortcut is not None:
            return shortcut
        self._initial_state.evaluator().set_bounds(data.z0, data.z0)
        if self._lag > 0:
            self._initial_velocity.evaluator().set_bounds(data.velocity, data.velocity)
        self._workspace_box.evaluator().set_bounds(*workspace_bounds(self.workspace, data.z0, self.config.horizon))
        x_ref, w = data.target, self._weights
        self._cost.evaluator().UpdateCoefficients(
            2 * np.diag(w), -2 * w * x_ref, float(np.sum(w * x_ref * x_ref)), is_convex=True
        )
        parameters = self._set_obstacles(data)

        plan = warm_start or (data.target_states, data.target_inputs)
        start = time.perf_counter()
        result = self._solve_about(data, plan, parameters)
        infeasible = result is None or result.get_solution_result() == SolutionResult.kInfeasibleConstraints
        if infeasible and self._kernel is not None and len(data.slots):
            # V's rows, linearised about a plan that runs into a kink, can exclude every plan where the exact
            # conditions do not (a robot pinched between two obstacles, tests/test_viability_control.py).
            # Linearised about standing still, holding the pose meets the row of every static obstacle with
            # V(z0) >= 0. Only on infeasibility: a solve that ran out of time is not given a second one.
            plan = (np.tile(data.z0, (self.config.horizon + 1, 1)), np.zeros((self.config.horizon, 2)))
            result = self._solve_about(data, plan, parameters)
        elif result.is_success() and self._kernel is not None and not self._first_rows_hold(data, result):
            # V's first rows are linear about the plan: the exact V at the solved z_1 can miss them by up to
            # ~1e-3 m where the table's slope changes, or by IPOPT's tolerance where row 0 binds, and the safety
            # check would refuse the command. Once more, linearised about the solution, row 0 tightened.
            solved = (result.GetSolution(self._Z), result.GetSolution(self._U))
            self._set_viability_rows(data, solved[0], tightened=True)
            again = self._solver.Solve(self._prog, self._guess(data, solved, parameters), self._options)
            result = again if again.is_success() else result
        elapsed = time.perf_counter() - start
        if result is None:  # proven infeasible at its first rows, not solved
            return MpcSolution(
                success=False,
                status=SolutionResult.kInfeasibleConstraints.name,
                states=np.asarray(plan[0], dtype=float),
                inputs=np.asarray(plan[1], dtype=float),
                cost=float("nan"),
                solve_time_s=elapsed,
                obstacle_slots=data.slots,
            )
        return MpcSolution(
            success=result.is_success(),
            status=_status(result),
            states=result.GetSolution(self._Z),
            inputs=result.GetSolution(self._U),
            cost=float(result.get_optimal_cost()),
            solve_time_s=elapsed,
            obstacle_slots=data.slots,
        )

    def _solve_about(self, data: MpcStepData, plan: tuple[np.ndarray, np.ndarray], parameters: np.ndarray):
        """The program solved from ``plan`` (states (N + 1, 3), inputs (N, 2)), with the viability barrier V's rows
        linearised about it; None, unsolved, where those rows' first step excludes every command
        (``first_step.FirstRowsCertificate``)."""
        if self._kernel is not None:
            A, lower = self._set_viability_rows(data, plan[0])
            slopes = data.first_row_slope_V if self._bound_error else np.zeros((len(data.slots), 2))
            if self._certificate.excludes_every_command(data, A[:, 0], lower[:, 0], slopes):
                return None
        return self._solver.Solve(self._prog, self._guess(data, plan, parameters), self._options)

    def _first_rows_hold(self, data: MpcStepData, result) -> bool:
        """Whether the solved z_1 meets the first rows (19) with their bound for the solved u_0, on the exact smooth
        V the rows plan with and on the proven V the one-step check judges."""
        if not len(data.slots):
            return True
        states, u0 = result.GetSolution(self._Z)[:2], result.GetSolution(self._U)[0]
        gamma = self.config.gamma
        smooth = viability_residuals(data, self._kernel, states, gamma)[0]
        proven = proven_first_residuals(data, self._kernel, states, gamma)
        return bool(np.all(np.minimum(smooth, proven) >= data.first_row_margins(u0)[1]))

    def _guess(self, data: MpcStepData, plan: tuple[np.ndarray, np.ndarray], parameters: np.ndarray) -> np.ndarray:
        """The program's initial guess from a plan (states (N + 1, 3), inputs (N, 2)) starting at z0; with a
        response lag, the velocities S are the plan's inputs' response from ``data.velocity``."""
        states, inputs = np.array(plan[0], dtype=float), np.asarray(plan[1], dtype=float)
        states[0] = data.z0
        velocities = np.zeros(0)
        if self._lag > 0:
            response = CommandResponse(data.velocity, self._lag)
            velocities = rollout_with_response(data.z0, response, inputs, self.config.dt)[2].ravel()
        margins = np.zeros(0)
        if self._bound_error:  # beta and D where the plan's u_0 puts them
            change = np.abs(inputs[0] - data.in_flight)
            beta = np.zeros(self._M)
            beta[: len(data.slots)] = data.first_row_bounds + data.first_row_slopes @ change
            margins = np.concatenate([beta, change])
        guess = np.empty(len(self._guess_order))
        guess[self._guess_order] = np.concatenate([states.ravel(), inputs.ravel(), parameters, margins, velocities])
        return guess

    def _set_obstacles(self, data: MpcStepData) -> np.ndarray:
        """Pin the first K slots' parameters to the step's obstacles, with only the DCBF rows that can bind in
        the program (``data.distance_rows``), and with a model error bound tie the first rows' margins to u_0's
        change; [C, rho] (flat)."""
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
        if self._bound_error:
            for j, tie in enumerate(self._first_row_bounds):
                base, slope = (data.first_row_bounds[j], data.first_row_slopes[j]) if j < K else (0.0, np.zeros(2))
                tie.evaluator().UpdateCoefficients(np.concatenate([[1.0], -slope])[None], [base])
            self._change_above.evaluator().set_bounds(np.full(2, -np.inf), data.in_flight)
            self._change_below.evaluator().set_bounds(data.in_flight, np.full(2, np.inf))
        return np.concatenate([centres.ravel(), radii_squared])

    def _set_viability_rows(
        self, data: MpcStepData, states: np.ndarray, *, tightened: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """The first K slots' V rows linearised about ``states`` (N + 1, 3) (z_0 set to the pose), ``tightened``: row
        0 by ``_ROW0_BACKOFF`` times what IPOPT's tolerance lets a solution miss it by; the rest off.
        Returns ``problem.viability_rows``' A (K, N, 6) and lower (K, N), as set."""
        states = np.array(states, dtype=float)
        states[0] = data.z0
        A, lower = viability_rows(data, self._kernel, states, self.config.gamma)
        K = len(data.slots)
        if tightened:
            slopes = data.first_row_slope_V if self._bound_error else np.zeros((K, 2))
            lower[:, 0] += _ROW0_BACKOFF * tolerance_misses(A[:, 0], slopes, IPOPT_SETTINGS["constr_viol_tol"])
        for j in range(K):
            change = [-data.first_row_slope_V[j]] if self._bound_error else []  # row 0's margin grows with D
            for k, row in enumerate(self._viability_rows[j]):
                coefficients = np.concatenate([A[j, k], *change]) if k == 0 else A[j, k]
                row.evaluator().UpdateCoefficients(coefficients[None], [lower[j, k]], [np.inf])
        for j in range(K, self._viability_slots_on):  # slots used last step, free now
            for row in self._viability_rows[j]:
                width = row.evaluator().num_vars()
                row.evaluator().UpdateCoefficients(np.zeros((1, width)), [-np.inf], [np.inf])
        self._viability_slots_on = K
        return A, lower


# IPOPT's SolverReturn for a solve stopped at max_cpu_time (Ipopt's IpAlgTypes.hpp: CPUTIME_EXCEEDED), which Drake
# reports as kSolverSpecificError.
_IPOPT_CPU_TIME_EXCEEDED = 2


def _status(result: MathematicalProgramResult) -> str:
    """The solution's status: its SolutionResult's name, or ``CPU_TIME_CAP`` where IPOPT stopped at its CPU cap."""
    if result.get_solver_id() == IpoptSolver.id() and result.get_solver_details().status == _IPOPT_CPU_TIME_EXCEEDED:
        return CPU_TIME_CAP
    return result.get_solution_result().name


def _nlp_solver(config: ControllerConfig) -> tuple[IpoptSolver | SnoptSolver, SolverOptions]:
    """IPOPT (the default) or SNOPT, with the options of docs/results/performance.md."""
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
        settings = dict(IPOPT_SETTINGS, max_cpu_time=config.max_solve_time_s, **SPRAL_SETTINGS)
    for name, value in settings.items():
        options.SetOption(solver.solver_id(), name, value)
    return solver, options
