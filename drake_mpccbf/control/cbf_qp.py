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

from drake_mpccbf.barriers import keep_out_barrier, keep_out_barrier_gradient, robust_dcbf_margin
from drake_mpccbf.config.schema import ControllerConfig
from drake_mpccbf.control.safety_check import lookahead_point
from drake_mpccbf.port_values import ObstacleList
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse, ModelError, mean_weight
from drake_mpccbf.viability.kernel import KernelTables, barrier_tables, viability_values


@dc.dataclass(frozen=True)
class QpSolution:
    """One solve: success, OSQP's status text, the command (2,), the solve time [s]."""

    success: bool
    status: str
    command: np.ndarray
    solve_time_s: float


def linearised_dcbf_rows(
    z: np.ndarray,
    centres_now: np.ndarray,
    centres_next: np.ndarray,
    keep_out_radii: np.ndarray,
    dt: float,
    gamma: float,
    lookahead: float,
    kernel: KernelTables | None = None,
    velocities: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The rows A u >= b of the linearised look-ahead DCBF: A (M, 2), b (M,).

    With ``kernel`` (and the obstacles' ``velocities`` (M, 2) [m/s]): the rows on V at the centre instead.
    """
    if kernel is not None:
        now = viability_values(kernel, z[None], centres_now, velocities, keep_out_radii)
        ahead = viability_values(kernel, z[None], centres_next, velocities, keep_out_radii)
        G = np.array([[np.cos(z[2]), 0.0], [np.sin(z[2]), 0.0], [0.0, 1.0]])
        return dt * ahead.gradient[0] @ G, (1.0 - gamma) * now.V[0] - ahead.V[0]
    p = lookahead_point(z, lookahead)
    radii = keep_out_radii + lookahead
    theta = z[2]
    J = np.array([[np.cos(theta), -lookahead * np.sin(theta)], [np.sin(theta), lookahead * np.cos(theta)]])
    A = dt * keep_out_barrier_gradient(p, centres_next) @ J
    b = (1.0 - gamma) * keep_out_barrier(p, centres_now, radii) - keep_out_barrier(p, centres_next, radii)
    return A, b


class CbfQpProblem:
    """The QP above for up to ``max_obstacles`` obstacles, set up once."""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits):
        self.config = controller
        self.limits = limits
        M = controller.max_obstacles
        self._M = M
        self._W = np.asarray(controller.cbf_qp.weights, dtype=float)
        self._kernel = barrier_tables(controller, limits)
        # A = [DCBF rows (M, 2); I (2, 2); the wheel limit G (W, 2)] in CSC with every entry stored, so the
        # pattern never changes when values do.
        G, g = limits.wheel_rows()
        W = len(g)
        wheel = M + 2 + np.arange(W)
        rows = np.r_[np.arange(M), M, wheel, np.arange(M), M + 1, wheel]
        indptr = np.array([0, M + 1 + W, 2 * (M + 1 + W)])
        self._A_data = np.r_[np.zeros(M), 1.0, G[:, 0], np.zeros(M), 1.0, G[:, 1]]
        self._omega_column = M + 1 + W  # where column omega's entries start in the data
        A = sp.csc_matrix((self._A_data.copy(), rows, indptr), shape=(M + 2 + W, 2))
        P = sp.csc_matrix(2.0 * np.diag(self._W))
        self._u_max = np.array([limits.v_max, limits.omega_max])
        self._lower = np.r_[np.full(M, -np.inf), -self._u_max, np.full(W, -np.inf)]
        self._upper = np.r_[np.full(M, np.inf), self._u_max, g]
        self._solver = osqp.OSQP()
        self._solver.setup(
            P, np.zeros(2), A, self._lower, self._upper,
            verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=False, warm_starting=True,
        )  # fmt: skip

    def solve(
        self,
        z: np.ndarray,
        u_nominal: np.ndarray,
        obstacles: ObstacleList,
        keep_out_radii: np.ndarray,
        t: float,
        response: CommandResponse | None = None,
        error: ModelError | None = None,
    ) -> QpSolution:
        """The filtered command at pose z (3,) and time t [s] for the nominal input (2,).

        With ``response`` (the velocity s as the command takes over, and the lag) the rows constrain the mean
        velocity the lag lets through, (1 - b) u + b s (``model.mean_weight``), not u itself; with ``error``
        (the model's misses for any command) they keep (19) for every pose within them."""
        c = self.config
        M = self._M
        nearest = obstacles.nearest(z, keep_out_radii, M)
        centres = obstacles.predicted_centres(np.array([t, t + c.dt]))[:, nearest]
        A_rows, b = linearised_dcbf_rows(
            z, centres[0], centres[1], keep_out_radii[nearest], c.dt, c.gamma, c.cbf_qp.lookahead, self._kernel,
            obstacles.velocities()[nearest],
        )  # fmt: skip
        if response is not None:
            weight = mean_weight(response.lag_s, c.dt)
            A_rows, b = (1.0 - weight) * A_rows, b - weight * A_rows @ response.velocity
        if error is not None:
            b = b + self._robust_margins(z, centres, keep_out_radii[nearest], obstacles.velocities()[nearest], error)
        data = self._A_data.copy()
        data[: len(nearest)] = A_rows[:, 0]
        data[self._omega_column : self._omega_column + len(nearest)] = A_rows[:, 1]
        lower = self._lower.copy()
        lower[: len(nearest)] = b
        start = time.perf_counter()
        self._solver.update(q=-2.0 * self._W * u_nominal, Ax=data, l=lower, u=self._upper)
        result = self._solver.solve(raise_error=False)  # a failed QP is handled by the fallback
        elapsed = time.perf_counter() - start
        status = str(result.info.status)
        success = status.startswith("solved") and "inaccurate" not in status
        command = self.limits.clip(result.x) if success else np.full(2, np.nan)
        return QpSolution(success, status, command, elapsed)

    def _robust_margins(
        self, z: np.ndarray, centres: np.ndarray, radii: np.ndarray, velocities: np.ndarray, error: ModelError
    ) -> np.ndarray:
        """What each row's right side grows by to keep (19) for every pose within the model's misses ``error``:
        ``barriers.robust_dcbf_margin`` at the look-ahead point, with upper bounds on the step's relative motion
        and the next distance (centres (2, M, 2) now and one dt later), or V's spread (the CBVF-QP)."""
        c = self.config
        if self._kernel is not None:
            return np.full(len(radii), float(error.viability_margin(self._kernel.lipschitz, c.gamma)))
        lookahead = c.cbf_qp.lookahead
        distance = np.linalg.norm(centres[0] - lookahead_point(z, lookahead), axis=-1)
        motion = c.dt * (
            self.limits.speed_max() + lookahead * self.limits.omega_max + np.linalg.norm(velocities, axis=-1)
        )
        arrival_error, step_error = error.at_lookahead(lookahead)
        return robust_dcbf_margin(
            distance, motion, distance + motion, c.gamma, arrival_error=arrival_error, step_error=step_error
        )
