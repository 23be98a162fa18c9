"""The CBF-QP baseline: a one-step safety filter, solved with OSQP.

    min_u  (u - u_nom)' W (u - u_nom)
    s.t.   h_l(z, c_{k+1}) + dt grad h_l(z, c_{k+1})' J_l(z) u >= (1 - gamma) h_l(z, c_k)   per obstacle
           |v| <= v_max, |omega| <= omega_max, and the wheel limit G u <= g (``RobotLimits.wheel_rows``)

h_l is the barrier of ``barriers.py`` taken at the look-ahead point
p_l = p + l [cos th, sin th] with the keep-out radius grown by l, so h_l >= 0
implies h >= 0 at the centre. At the centre (l = 0) dh/dz f(z) u contains v
only, and the filter can brake but never steer (it deadlocks head-on); with
l > 0 the Jacobian J_l = [[cos th, -l sin th], [sin th, l cos th]] of p_l
brings omega in. The constraint is the discrete CBF (19) with h_l(z_{k+1})
linearised in u about z_k, the obstacle taken at t + dt. u_nom is the
planner's first reference input, the same reference the MPC tracks, so the
two controllers differ only in how they keep safe.

With ``controller.barrier: viability`` it is the CBVF-QP (a control barrier-value
function, Choi et al. 2021): the same rows on the viability kernel's V at the
robot's centre, V(z, c_{k+1}) + dt dV/dz G(z) u >= (1 - gamma) V(z, c_k) with
G(z) = [[cos th, 0], [sin th, 0], [0, 1]]; dV/dtheta brings omega in, so no
look-ahead point is needed (weakly: the robot turns at up to 2.84 rad/s, so W
depends little on its heading).

With ``controller.response`` the filter runs from where the robot will be when its command arrives, and its
rows constrain the mean velocity the lag lets through (drake_mpccbf.robot.model).

The OSQP problem is set up once with a fixed sparsity pattern; each step
updates q, the values of A and the bounds. Unused obstacle rows get l = -inf.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
import osqp
import scipy.sparse as sp

from drake_mpccbf.barriers import keep_out_barrier, keep_out_barrier_gradient, robust_dcbf_margin_affine
from drake_mpccbf.config.schema import ControllerConfig
from drake_mpccbf.control.safety_check import SafetyContext, lookahead_point
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import FirstStepMisses, mean_weight
from drake_mpccbf.viability.kernel import viability_values


@dc.dataclass(frozen=True)
class QpSolution:
    """One solve: success, OSQP's status text, the command (2,), the solve time [s]."""

    success: bool
    status: str
    command: np.ndarray
    solve_time_s: float


def linearised_dcbf_rows(context: SafetyContext, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows A u >= b of the linearised look-ahead DCBF against each of the context's obstacles, taken at its t
    and t + dt; with ``context.kernel`` the rows on V at the centre instead.

    Args:
      context: the step: its obstacles and keep-out radii, t, dt, gamma, look-ahead and barrier.
      z: the pose at ``context.t``, shape (3,).

    Returns:
      A (M, 2) and b (M,) [m^2 on h; m on V].
    """
    centres_now, centres_next = context.obstacles.predicted_centres(np.array([context.t, context.t + context.dt]))
    radii, dt, gamma, lookahead = context.radii, context.dt, context.gamma, context.lookahead
    if context.kernel is not None:
        velocities = context.obstacles.velocities()
        now = viability_values(context.kernel, z[None], centres_now, velocities, radii)
        ahead = viability_values(context.kernel, z[None], centres_next, velocities, radii)
        G = np.array([[np.cos(z[2]), 0.0], [np.sin(z[2]), 0.0], [0.0, 1.0]])
        return dt * ahead.gradient[0] @ G, (1.0 - gamma) * now.V[0] - ahead.V[0]
    p = lookahead_point(z, lookahead)
    radii = radii + lookahead
    theta = z[2]
    J = np.array([[np.cos(theta), -lookahead * np.sin(theta)], [np.sin(theta), lookahead * np.cos(theta)]])
    A = dt * keep_out_barrier_gradient(p, centres_next) @ J
    b = (1.0 - gamma) * keep_out_barrier(p, centres_now, radii) - keep_out_barrier(p, centres_next, radii)
    return A, b


def _robust_margins(context: SafetyContext, z: np.ndarray, misses: FirstStepMisses) -> tuple[np.ndarray, np.ndarray]:
    """What each row's right side grows by to keep (19) for every pose within the model's misses, holding the
    command in flight (M,), and how that grows per unit |dv| and |d omega| of the command's change (M, 2):
    ``barriers.robust_dcbf_margin_affine`` at the look-ahead point, with upper bounds on the step's relative
    motion and the next distance, or V's spread (the CBVF-QP)."""
    base, per = misses.base, misses.per_change
    M = len(context.radii)
    if context.kernel is not None:  # per obstacle, its table's slopes
        slopes = [tuple(s) for s in context.kernel.slopes_for(context.obstacles.velocities())]
        gamma = context.gamma
        return np.array([float(base.viability_margin(s, gamma)) for s in slopes]), np.array(
            [per.viability_margin(s, gamma) for s in slopes]
        ).reshape(M, 2)
    lookahead, limits = context.lookahead, context.limits
    centres_now = context.obstacles.predicted_centres(np.array([context.t, context.t + context.dt]))[0]
    distance = np.linalg.norm(centres_now - lookahead_point(z, lookahead), axis=-1)
    speeds = np.linalg.norm(context.obstacles.velocities(), axis=-1)
    motion = context.dt * (limits.speed_max() + lookahead * limits.omega_max + speeds)
    (arrival, step), (arrival_rate, step_rate) = base.at_lookahead(lookahead), per.at_lookahead(lookahead)
    return robust_dcbf_margin_affine(
        distance,
        motion,
        distance + motion,
        context.gamma,
        arrival_error=(arrival, arrival_rate),
        step_error=(step, step_rate),
        step_error_max=misses.worst().at_lookahead(lookahead)[1],
    )


class CbfQpProblem:
    """The QP above for up to ``max_obstacles`` obstacles, set up once.

    With ``controller.response.bound_error`` its variables are [u, D]: D (2,) >= |u - the command in flight|,
    which the rows' margins grow with (``robot.model.FirstStepMisses``), so holding the command costs only its
    own misses.
    """

    def __init__(self, controller: ControllerConfig, limits: RobotLimits):
        self.limits = limits
        M = controller.max_obstacles
        self._M = M
        self._W = np.asarray(controller.cbf_qp.weights, dtype=float)
        self._changes = controller.response.bound_error
        G, g = limits.wheel_rows()
        # A = [DCBF rows (M, n); I on u (2); the wheel limit G on u (W); with D: D -+ u (4)], every entry of the
        # DCBF rows stored, so the CSC pattern (``_pattern``) never changes when values do.
        n = 4 if self._changes else 2
        template = np.zeros((M + 2 + len(g) + (4 if self._changes else 0), n))
        template[M : M + 2, :2] = np.eye(2)
        template[M + 2 : M + 2 + len(g), :2] = G
        if self._changes:
            template[M + 2 + len(g) :] = [
                [-1.0, 0.0, 1.0, 0.0],
                [1.0, 0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0, 1.0],
                [0.0, 1.0, 0.0, 1.0],
            ]
        self._pattern = template != 0.0
        self._pattern[:M] = True
        self._template = template
        A = sp.csc_matrix(self._pattern.astype(float))
        A.data = self._values(template)
        P = sp.csc_matrix(np.diag(np.r_[2.0 * self._W, np.zeros(n - 2)]))
        self._u_max = np.array([limits.v_max, limits.omega_max])
        self._lower = np.r_[np.full(M, -np.inf), -self._u_max, np.full(len(g), -np.inf), np.zeros(2 * n - 4)]
        self._upper = np.r_[np.full(M, np.inf), self._u_max, g, np.full(2 * n - 4, np.inf)]
        self._solver = osqp.OSQP()
        options = dict(verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=False, warm_starting=True)
        self._solver.setup(P, np.zeros(n), A, self._lower, self._upper, **options)

    def _values(self, dense: np.ndarray) -> np.ndarray:
        """The CSC data of A for its dense values: the pattern's entries, column by column."""
        return dense.T[self._pattern.T]

    def solve(
        self, context: SafetyContext, z: np.ndarray, u_nominal: np.ndarray, *, misses: FirstStepMisses | None = None
    ) -> QpSolution:
        """The filtered command: the nearest ``controller.max_obstacles`` obstacles' rows, constraining with
        ``context.response`` (the velocity s as the command takes over, and the lag) the mean velocity the lag
        lets through, (1 - b) u + b s (``model.mean_weight``), not u itself.

        Args:
          context: the step judged: its obstacles and keep-out radii, t, dt, gamma, look-ahead, barrier and
            response.
          z: the pose at ``context.t``, shape (3,).
          u_nominal: the input to filter, shape (2,) [m/s, rad/s].
          misses: the model's misses, growing with the command's change from the one in flight: the rows then
            keep (19) for every pose within them (for the largest change without ``bound_error``'s D).

        Returns:
          The solve's outcome and command.
        """
        near = context.nearest(z, self._M)
        A_rows, b = linearised_dcbf_rows(near, z)
        if near.response is not None:
            weight = mean_weight(near.response.lag_s, near.dt)
            A_rows, b = (1.0 - weight) * A_rows, b - weight * A_rows @ near.response.velocity
        rows = len(b)
        dense = self._template.copy()
        dense[:rows, :2] = A_rows
        lower = self._lower.copy()
        if misses is not None:
            base, slopes = _robust_margins(near, z, misses)
            if self._changes:
                dense[:rows, 2:] = -slopes
                lower[len(lower) - 4 :] = np.repeat(misses.in_flight, 2) * [-1.0, 1.0, -1.0, 1.0]
                b = b + base
            else:
                b = b + base + slopes @ misses.span
        lower[:rows] = b
        start = time.perf_counter()
        q = np.r_[-2.0 * self._W * u_nominal, np.zeros(self._template.shape[1] - 2)]
        self._solver.update(q=q, Ax=self._values(dense), l=lower, u=self._upper)
        result = self._solver.solve(raise_error=False)  # a failed QP is handled by the fallback
        elapsed = time.perf_counter() - start
        status = str(result.info.status)
        success = status.startswith("solved") and "inaccurate" not in status
        command = self.limits.clip(result.x[:2]) if success else np.full(2, np.nan)
        return QpSolution(success, status, command, elapsed)
