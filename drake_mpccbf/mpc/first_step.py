"""A proof, before a solve, that no first command meets V's first rows: a linear program of five variables.

With the viability barrier, a program no command can pass costs IPOPT 40-260 ms to call infeasible (its
restoration phase), against 10-30 ms for a solve that succeeds: on the Burger profile these steps are the control
step's tail (docs/results/step-time.md). Most of them are infeasible at the first step already: V's first rows
(``problem.viability_rows``, row 0) are linear in [z_0, z_1] and the first step's change D of the command, z_0 is
the pose, z_1 is affine in u_0 (eq. (1) with theta_0 given; with a response lag, in the mean velocity
(1 - b) u_0 + b s_0), and D >= |u_0 - u_in_flight|. Whether some u_0 in the input set meets every first row is
then this program in (u_0, D, t):

    minimise t >= 0  s.t.  row_j(u_0, D) + w_j t >= 0 for every slot j,  u_0 in the input set,  D >= |u_0 - u_f|

with w_j the most a point the solver calls feasible can miss row j by: its tolerance on each constraint (the V row,
the three dynamics rows through z_1, the two rows of D) times their weights in row j. Where t > 2 no point within
the solver's tolerance exists, so no solve of the whole program can succeed (its constraints include these), and
``nlp.MpcCbfProblem`` skips it. The distance rows and the later steps are left out: they only remove more points.
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClpSolver, MathematicalProgram

from drake_mpccbf.mpc.problem import MpcStepData
from drake_mpccbf.robot.kinematics import unicycle_step, unicycle_step_jacobians
from drake_mpccbf.robot.limits import RobotLimits

_MARGIN = 2.0  # t above this proves the rows exclude every command: twice the solver's tolerance


def tolerance_misses(A: np.ndarray, slopes: np.ndarray, tolerance: float) -> np.ndarray:
    """The most a point the solver calls feasible can miss each of V's first rows by, (K,) [m]: ``tolerance`` on the
    row itself, on the three dynamics rows through z_1 and on D's two rows, times their weights in the row
    (A (K, 6) . [z_0, z_1] - slopes (K, 2) . D >= lower)."""
    return tolerance * (1.0 + np.abs(A[:, 3:]).sum(axis=1) + np.abs(slopes).sum(axis=1))


class FirstRowsCertificate:
    """The program above, built once for ``slots`` obstacle slots; ``excludes_every_command`` updates and solves it.

    ``tolerance``: the solver's constraint tolerance [m, and m/s for the command's rows] (IPOPT's
    ``constr_viol_tol``); ``mean_weight``: b, the weight of s_0 in the first step's velocity (0 without a lag).
    """

    def __init__(self, limits: RobotLimits, *, dt: float, mean_weight: float, slots: int, tolerance: float):
        self._dt, self._b, self._tolerance = dt, mean_weight, tolerance
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(5, "x")  # u_0 (2), D (2), t
        u, change = x[:2], x[2:4]
        u_max = np.array([limits.v_max, limits.omega_max]) + tolerance
        prog.AddBoundingBoxConstraint(-u_max, u_max, u)
        prog.AddBoundingBoxConstraint(0.0, np.inf, x[4])
        G, g = limits.wheel_rows()
        if len(g):
            prog.AddLinearConstraint(G, np.full(len(g), -np.inf), g + tolerance, u)
        eye = np.eye(2)
        self._change_above = prog.AddLinearConstraint(  # u_0 - D <= u_f
            np.hstack([eye, -eye]), np.full(2, -np.inf), np.zeros(2), np.concatenate([u, change])
        )
        self._change_below = prog.AddLinearConstraint(  # u_0 + D >= u_f
            np.hstack([eye, eye]), np.zeros(2), np.full(2, np.inf), np.concatenate([u, change])
        )
        self._rows = [prog.AddLinearConstraint(np.zeros((1, 5)), [-np.inf], [np.inf], x) for _ in range(slots)]
        prog.AddLinearCost(np.array([0.0, 0.0, 0.0, 0.0, 1.0]), x)
        self._prog, self._solver = prog, ClpSolver()

    def excludes_every_command(self, data: MpcStepData, A: np.ndarray, lower: np.ndarray, slopes: np.ndarray) -> bool:
        """Whether no u_0 meets V's first rows A (K, 6) . [z_0, z_1] - slopes (K, 2) . D >= lower (K,) within the
        tolerance (A, lower: row 0 of ``problem.viability_rows``; slopes: the rows' growth with D, zero without a
        model error bound). False where the program cannot be solved: a solve is skipped only on a proof."""
        K = len(data.slots)
        if K == 0:
            return False
        z0 = data.z0
        B = (1.0 - self._b) * unicycle_step_jacobians(z0, np.zeros(2), self._dt)[1]  # dz_1 / du_0 (3, 2)
        z1 = unicycle_step(z0, self._b * data.velocity, self._dt)  # z_1 at u_0 = 0
        weights = tolerance_misses(A, slopes, self._tolerance)
        for j, row in enumerate(self._rows):
            if j >= K:
                row.evaluator().UpdateCoefficients(np.zeros((1, 5)), [-np.inf], [np.inf])
                continue
            coefficients = np.concatenate([A[j, 3:] @ B, -slopes[j], [weights[j]]])
            row.evaluator().UpdateCoefficients(
                coefficients[None], [lower[j] - A[j] @ np.concatenate([z0, z1])], [np.inf]
            )
        self._change_above.evaluator().set_bounds(np.full(2, -np.inf), data.in_flight)
        self._change_below.evaluator().set_bounds(data.in_flight, np.full(2, np.inf))
        result = self._solver.Solve(self._prog)
        return bool(result.is_success() and result.get_optimal_cost() > _MARGIN)
