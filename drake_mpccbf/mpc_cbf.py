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

Unused obstacle slots hold a dummy obstacle far beyond the horizon's reach,
for which the DCBF row cannot bind.

Terminal set (eq. 25): a hard terminal set around a goal several metres away
is infeasible with N = 8 (0.18 m of reach), so Z_f is the workspace and the
terminal cost p(.) with weight P carries the stabilising role. Workspace
(eq. 23): a box on the position of z_1..z_N.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.solvers import IpoptSolver, MathematicalProgram, QuadraticConstraint, SolverOptions

from drake_mpccbf.barriers import dcbf_quadratic_form
from drake_mpccbf.dynamics import unicycle_step, wrap_angle
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.planning import ReferenceTrajectory
from drake_mpccbf.scenario import ControllerConfig, RobotLimits, Workspace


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


class MpcCbfProblem:
    """Eq. (20)-(26), built once, updated and solved each control step."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        self.config = controller
        self.limits = limits
        N, M = controller.horizon, controller.max_obstacles
        self._N, self._M = N, M
        # A dummy obstacle this far away cannot make a DCBF row bind, since the
        # predicted positions stay within `reach` of z_0.
        reach = (N + 1) * controller.dt * limits.v_max + 1.0
        self._dummy_offset = np.array([8.0 * reach / controller.gamma, 0.0])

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

        Q, b = dcbf_quadratic_form(controller.gamma)
        for k in range(N):
            for j in range(M):
                y = np.concatenate([Z[k, :2], Z[k + 1, :2], C[k, j], C[k + 1, j], [rho[j]]])
                prog.AddQuadraticConstraint(Q, b, 0.0, np.inf, y, QuadraticConstraint.HessianType.kIndefinite)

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
        self._solver = IpoptSolver()
        self._options = SolverOptions()
        for name, value in {
            "print_level": 0,
            "sb": "yes",
            "tol": 1e-6,
            "acceptable_tol": 1e-4,
            "max_iter": 300,
            "max_cpu_time": controller.max_solve_time_s,
        }.items():
            self._options.SetOption(self._solver.solver_id(), name, value)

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
        z0 = np.asarray(z0, dtype=float)
        self._initial_state.evaluator().set_bounds(z0, z0)

        target = np.array(reference.states, dtype=float)
        target[:, 2] += z0[2] + wrap_angle(target[0, 2] - z0[2]) - target[0, 2]
        x_ref = np.concatenate([target.ravel(), np.asarray(reference.inputs, dtype=float).ravel()])
        w = self._weights
        self._cost.evaluator().UpdateCoefficients(
            2 * np.diag(w), -2 * w * x_ref, float(np.sum(w * x_ref * x_ref)), is_convex=True
        )

        slots = self._set_obstacles(z0, reference.times, obstacles)

        guess = self._initial_guess(z0, warm_start or (target, reference.inputs))
        start = time.perf_counter()
        result = self._solver.Solve(self._prog, guess, self._options)
        elapsed = time.perf_counter() - start

        solution = MpcSolution(
            success=result.is_success(),
            status=result.get_solution_result().name,
            states=result.GetSolution(self._Z),
            inputs=result.GetSolution(self._U),
            cost=float(result.get_optimal_cost()),
            solve_time_s=elapsed,
            obstacle_slots=slots,
        )
        return solution

    def _set_obstacles(self, z0: np.ndarray, times: np.ndarray, obstacles: ObstacleList) -> np.ndarray:
        """Pin the parameters to the nearest ``max_obstacles`` obstacles."""
        radii = keep_out_radii(obstacles, self.config)
        slots = obstacles.nearest(z0, radii, self._M)
        centres = np.broadcast_to(z0[:2] + self._dummy_offset, (self._N + 1, self._M, 2)).copy()
        centres[:, : len(slots)] = obstacles.predicted_centres(times)[:, slots]
        radii_squared = np.zeros(self._M)
        radii_squared[: len(slots)] = radii[slots] ** 2
        self._centres.evaluator().set_bounds(centres.ravel(), centres.ravel())
        self._radii_squared.evaluator().set_bounds(radii_squared, radii_squared)
        self._parameters = np.concatenate([centres.ravel(), radii_squared])
        return slots

    def _initial_guess(self, z0: np.ndarray, plan: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        states, inputs = np.array(plan[0], dtype=float), np.asarray(plan[1], dtype=float)
        states[0] = z0
        guess = np.empty(len(self._guess_order))
        guess[self._guess_order] = np.concatenate([states.ravel(), inputs.ravel(), self._parameters])
        return guess
