"""CasADi implementations of the same MPC-CBF problem, the speed benchmark's peers.

Each class has the interface of ``drake_mpccbf.mpc.problem.MpcProblem``
(``horizon``, ``solve(z0, reference, obstacles, radii, warm_start) -> MpcSolution``),
so ``MpcCbfPolicy`` runs it in the very same closed loop, with the same
planner, safety check and fallback. The problem is eq. (20)-(26) exactly as
mpc/nlp.py poses it: the targets and obstacles come from
``mpc_step_data`` (with ``drop_inactive_obstacles`` off, as a CasADi user
would write it: every one of the M obstacles is a parameter with its N
DCBF rows), the DCBF rows are ``barriers.dcbf_quadratic_form`` and the
dynamics are the transcription below of ``kinematics.unicycle_step``
(``python benchmarks/casadi_mpc.py --check`` checks both, and each peer's optimum, against the package;
tests/test_casadi_peers.py runs it).

- ``OptiIpopt``: Opti + IPOPT, multiple shooting, shifted primal warm start
  (what the paper's code looks like).
- ``NlpsolIpopt``: an SX ``nlpsol`` built once with parameters, IPOPT,
  primal and dual warm start.
- ``Fatrop``: the same SX NLP, solved by fatrop with structure detection.
- ``OptiIpoptDefaults``: the same Opti code on IPOPT's own defaults (the others get the package's
  ``IPOPT_SETTINGS``).
- ``RtiHpipm``: one SQP iteration per step (real-time iteration),
  ``sqpmethod`` with the exact Hessian made convex, on hpipm.
- ``RtiHpipmJit``: the same, its functions generated as C and compiled (``jit``, gcc -O3).

casadi is a benchmark-only dependency: ``pip install -e '.[bench]'``.
"""

from __future__ import annotations

import dataclasses as dc
import time

import casadi as ca
import numpy as np

from drake_mpccbf.barriers import dcbf_quadratic_form
from drake_mpccbf.config import ControllerConfig, RobotLimits, Workspace
from drake_mpccbf.mpc.nlp import IPOPT_SETTINGS
from drake_mpccbf.mpc.problem import MpcSolution, MpcStepData, mpc_step_data

IPOPT_OPTIONS = IPOPT_SETTINGS  # the same termination as the package (spral_scaling: Drake's SPRAL only)


def unicycle_step_casadi(z: ca.SX, u: ca.SX, dt: float) -> ca.SX:
    """``kinematics.unicycle_step`` on CasADi column vectors z (3), u (2)."""
    return z + dt * ca.vertcat(u[0] * ca.cos(z[2]), u[0] * ca.sin(z[2]), u[1])


def dcbf_row_casadi(Q: np.ndarray, b: np.ndarray, y: ca.SX) -> ca.SX:
    """``0.5 y' Q y + b' y`` with Q, b of ``barriers.dcbf_quadratic_form``: the DCBF residual."""
    return 0.5 * ca.mtimes([y.T, ca.DM(Q), y]) + ca.mtimes(ca.DM(b).T, y)


class _CasadiPeer:
    """What every peer shares: all M obstacle slots filled each step, unused ones with a far dummy obstacle."""

    name = ""

    def __init__(self, controller: ControllerConfig, limits: RobotLimits):
        self.config = dc.replace(controller, drop_inactive_obstacles=False)
        self.limits = limits
        self._N, self._M = controller.horizon, controller.max_obstacles
        # A dummy this far away cannot make a DCBF row bind: the horizon stays within `reach` of z_0.
        reach = (self._N + 1) * controller.dt * limits.v_max + 1.0
        self._dummy_offset = np.array([8.0 * reach / controller.gamma, 0.0])

    @property
    def horizon(self) -> int:
        return self._N

    def _step(self, z0, reference, obstacles, radii) -> tuple[MpcStepData, np.ndarray, np.ndarray]:
        """The step's data, its centres padded to (N + 1, M, 2) [m] and squared radii to (M,) [m^2]."""
        data = mpc_step_data(z0, reference, obstacles, radii, config=self.config, limits=self.limits)
        K = len(data.slots)
        centres = np.broadcast_to(data.z0[:2] + self._dummy_offset, (self._N + 1, self._M, 2)).copy()
        centres[:, :K] = data.centres
        rho = np.zeros(self._M)
        rho[:K] = data.radii_squared
        return data, centres, rho

    def _guess(self, data, warm_start):
        states, inputs = warm_start or (data.target_states, data.target_inputs)
        states = np.array(states, dtype=float)
        states[0] = data.z0
        return states, np.asarray(inputs, dtype=float)


class _CasadiMpc(_CasadiPeer):
    """The symbolic problem over stage-ordered variables [z_0, u_0, z_1, u_1, ..., z_N]."""

    gap_form = "f_minus_next"  # hpipm wants [A B -I] in the gap rows, fatrop x_{k+1} - F(x_k, u_k)

    def __init__(self, controller: ControllerConfig, limits: RobotLimits, workspace: Workspace):
        super().__init__(controller, limits)
        N, M, dt = self._N, self._M, controller.dt
        z = [ca.SX.sym(f"z{k}", 3) for k in range(N + 1)]
        u = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
        target = ca.SX.sym("target", 5 * N + 3)  # [states (N + 1, 3), inputs (N, 2)] row-major
        centres = ca.SX.sym("c", 2 * (N + 1) * M)  # (N + 1, M, 2) row-major
        rho = ca.SX.sym("rho", M)
        self.parameters = ca.vertcat(target, centres, rho)
        weights = np.concatenate(
            [np.tile(controller.state_weights, N), controller.terminal_weights, np.tile(controller.input_weights, N)]
        )
        decisions = ca.vertcat(*z, *u)
        error = decisions - target
        self.cost = ca.sum1(ca.DM(weights) * error * error)

        Q, b = dcbf_quadratic_form(controller.gamma)
        c = ca.reshape(centres, 2, (N + 1) * M)  # column (k M + j) is centre j at step k

        def centre(k, j):
            return c[:, k * M + j]

        # Stage-wise, as hpipm and fatrop need: variables [z_0, u_0, z_1, ...], rows [gap_0, dcbf_0, gap_1, ...].
        # The DCBF row k is written on (z_k, u_k) with p_{k+1} = f(z_k, u_k): the same rows on the feasible set.
        variables, lbx, ubx, g, lbg, ubg = [], [], [], [], [], []
        u_max = np.array([limits.v_max, limits.omega_max])
        box_low, box_high = np.array([workspace.x_min, workspace.y_min]), np.array([workspace.x_max, workspace.y_max])
        for k in range(N + 1):
            variables.append(z[k])
            lbx += [*box_low, -np.inf] if k else [0.0] * 3  # z_0 is pinned to the measured pose each solve
            ubx += [*box_high, np.inf] if k else [0.0] * 3
            if k == N:
                break
            variables.append(u[k])
            lbx += list(-u_max)
            ubx += list(u_max)
            z_next = unicycle_step_casadi(z[k], u[k], dt)
            g += [z[k + 1] - z_next] if self.gap_form == "next_minus_f" else [z_next - z[k + 1]]
            lbg += [0.0] * 3
            ubg += [0.0] * 3
            for j in range(M):
                y = ca.vertcat(z[k][:2], z_next[:2], centre(k, j), centre(k + 1, j), rho[j])
                g += [dcbf_row_casadi(Q, b, y)]
                lbg += [0.0]
                ubg += [np.inf]
        self.x = ca.vertcat(*variables)
        self.g = ca.vertcat(*g)
        self.bounds = dict(lbx=np.array(lbx), ubx=np.array(ubx), lbg=np.array(lbg), ubg=np.array(ubg))
        self.equality = [bool(lo == hi) for lo, hi in zip(lbg, ubg, strict=True)]
        self.stages = {"N": N, "nx": [3] * (N + 1), "nu": [2] * N + [0], "ng": [M] * N + [0]}
        # Positions in x of z_k and u_k.
        stride = 5
        self._z_index = np.array([[k * stride + i for i in range(3)] for k in range(N + 1)])
        self._u_index = np.array([[k * stride + 3 + i for i in range(2)] for k in range(N)])

    def _parameter_vector(self, z0, reference, obstacles, radii) -> tuple[np.ndarray, MpcStepData]:
        data, centres, rho = self._step(z0, reference, obstacles, radii)
        return np.concatenate([data.target, centres.ravel(), rho]), data

    def _stage_vector(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        x = np.empty(self.x.shape[0])
        x[self._z_index] = states
        x[self._u_index] = inputs
        return x

    def _solution(self, x, success, status, elapsed, data, cost) -> MpcSolution:
        x = np.asarray(x, dtype=float).ravel()
        return MpcSolution(
            success=success,
            status=status,
            states=x[self._z_index],
            inputs=x[self._u_index],
            cost=float(cost),
            solve_time_s=elapsed,
            obstacle_slots=data.slots,
        )


class NlpsolIpopt(_CasadiMpc):
    """SX nlpsol built once with parameters; IPOPT (MUMPS, exact Hessian); primal and dual warm start."""

    name = "casadi nlpsol + IPOPT"
    plugin = "ipopt"

    def __init__(self, controller, limits, workspace):
        super().__init__(controller, limits, workspace)
        nlp = {"x": self.x, "p": self.parameters, "f": self.cost, "g": self.g}
        self._solver = ca.nlpsol("mpc", self.plugin, nlp, self._options(controller))
        self._duals = None

    def _options(self, controller):
        return {"print_time": False, "ipopt": dict(IPOPT_OPTIONS, max_cpu_time=controller.max_solve_time_s)}

    def solve(self, z0, reference, obstacles, radii, *, warm_start=None, velocity=None, misses=None) -> MpcSolution:
        _refuse_response(velocity, misses)
        p, data = self._parameter_vector(z0, reference, obstacles, radii)
        x0 = self._stage_vector(*self._guess(data, warm_start))
        duals = {} if self._duals is None or warm_start is None else self._duals
        bounds = dict(self.bounds, lbx=self.bounds["lbx"].copy(), ubx=self.bounds["ubx"].copy())
        bounds["lbx"][:3] = bounds["ubx"][:3] = data.z0
        start = time.perf_counter()
        result = self._solver(x0=x0, p=p, **bounds, **duals)
        elapsed = time.perf_counter() - start
        stats = self._solver.stats()
        self._duals = {"lam_x0": result["lam_x"], "lam_g0": result["lam_g"]}
        return self._solution(result["x"], stats["success"], stats["return_status"], elapsed, data, result["f"])


class Fatrop(NlpsolIpopt):
    """The same SX NLP on fatrop (structure-exploiting interior point), stages detected automatically."""

    name = "casadi fatrop"
    plugin = "fatrop"
    gap_form = "next_minus_f"

    def _options(self, controller):
        return {
            "print_time": False,
            "structure_detection": "auto",
            "equality": self.equality,
            "expand": True,
            "fatrop": {"print_level": 0, "tol": 1e-6, "max_iter": 300},
        }


class RtiHpipm(NlpsolIpopt):
    """One SQP iteration per step (real-time iteration): exact Hessian made convex, QPs on hpipm."""

    name = "casadi RTI (sqpmethod + hpipm)"
    plugin = "sqpmethod"

    def __init__(self, controller, limits, workspace):
        self._cold = True
        super().__init__(controller, limits, workspace)

    def _options(self, controller):
        return {
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "hessian_approximation": "exact",
            "convexify_strategy": "eigen-clip",
            "max_iter": 1,
            "error_on_fail": False,
            "qpsol": "hpipm",
            "qpsol_options": dict(self.stages, print_time=False, error_on_fail=False),  # a failed QP: fallback
        }

    def solve(self, z0, reference, obstacles, radii, *, warm_start=None, velocity=None, misses=None) -> MpcSolution:
        _refuse_response(velocity, misses)
        solution = super().solve(z0, reference, obstacles, radii, warm_start=warm_start)
        # One iteration ends at max_iter: success means the QP solved.
        ok = solution.status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded")
        return dc.replace(solution, success=ok)


class OptiIpopt(_CasadiPeer):
    """Opti + IPOPT, multiple shooting, shifted primal warm start: the paper's kind of code."""

    name = "casadi Opti + IPOPT"
    ipopt_options: dict | None = None  # None: the package's IPOPT settings

    @staticmethod
    def _package_options(controller) -> dict:
        return dict(IPOPT_OPTIONS, max_cpu_time=controller.max_solve_time_s)

    def __init__(self, controller, limits, workspace):
        super().__init__(controller, limits)
        N, M, dt = self._N, self._M, controller.dt
        opti = ca.Opti()
        Z, U = opti.variable(3, N + 1), opti.variable(2, N)
        self._p_z0, self._p_states, self._p_inputs = opti.parameter(3), opti.parameter(3, N + 1), opti.parameter(2, N)
        self._p_centres = [opti.parameter(2, N + 1) for _ in range(M)]
        self._p_rho = opti.parameter(M)
        Qw, Rw, Pw = (
            ca.DM(w) for w in (controller.state_weights, controller.input_weights, controller.terminal_weights)
        )
        cost = 0
        for k in range(N):
            cost += ca.sumsqr(ca.sqrt(Qw) * (Z[:, k] - self._p_states[:, k]))
            cost += ca.sumsqr(ca.sqrt(Rw) * (U[:, k] - self._p_inputs[:, k]))
        cost += ca.sumsqr(ca.sqrt(Pw) * (Z[:, N] - self._p_states[:, N]))
        opti.minimize(cost)
        opti.subject_to(Z[:, 0] == self._p_z0)
        Q, b = dcbf_quadratic_form(controller.gamma)
        for k in range(N):
            opti.subject_to(Z[:, k + 1] == unicycle_step_casadi(Z[:, k], U[:, k], dt))
            for j, c in enumerate(self._p_centres):
                y = ca.vertcat(Z[:2, k], Z[:2, k + 1], c[:, k], c[:, k + 1], self._p_rho[j])
                opti.subject_to(dcbf_row_casadi(Q, b, y) >= 0)
        opti.subject_to(opti.bounded(-limits.v_max, U[0, :], limits.v_max))
        opti.subject_to(opti.bounded(-limits.omega_max, U[1, :], limits.omega_max))
        opti.subject_to(opti.bounded(workspace.x_min, Z[0, 1:], workspace.x_max))
        opti.subject_to(opti.bounded(workspace.y_min, Z[1, 1:], workspace.y_max))
        opti.solver("ipopt", {"print_time": False}, self.ipopt_options or self._package_options(controller))
        self._opti, self._Z, self._U = opti, Z, U

    def solve(self, z0, reference, obstacles, radii, *, warm_start=None, velocity=None, misses=None) -> MpcSolution:
        _refuse_response(velocity, misses)
        data, centres, rho = self._step(z0, reference, obstacles, radii)
        opti = self._opti
        start = time.perf_counter()
        opti.set_value(self._p_z0, data.z0)
        opti.set_value(self._p_states, data.target_states.T)
        opti.set_value(self._p_inputs, data.target_inputs.T)
        for j, parameter in enumerate(self._p_centres):
            opti.set_value(parameter, centres[:, j].T)
        opti.set_value(self._p_rho, rho)
        states, inputs = self._guess(data, warm_start)
        opti.set_initial(self._Z, states.T)
        opti.set_initial(self._U, inputs.T)
        try:
            solution = opti.solve()
            success, value = True, solution.value
        except RuntimeError:
            success, value = False, opti.debug.value
        elapsed = time.perf_counter() - start
        status = opti.stats()["return_status"]
        return MpcSolution(
            success=success,
            status=status,
            states=np.asarray(value(self._Z)).T,
            inputs=np.asarray(value(self._U)).reshape(2, -1).T,
            cost=float(value(opti.f)),
            solve_time_s=elapsed,
            obstacle_slots=data.slots,
        )


class RtiHpipmJit(RtiHpipm):
    """The RTI with its functions (the NLP's, the Hessian's, the Jacobian's) generated as C and compiled at -O3."""

    name = "casadi RTI (sqpmethod + hpipm), code-generated"

    def _options(self, controller):
        jit = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O3"], "verbose": False}}
        return dict(super()._options(controller), **jit)


class OptiIpoptDefaults(OptiIpopt):
    """Opti + IPOPT on CasADi's and IPOPT's own defaults (output off): what a CasADi user runs."""

    name = "casadi Opti + IPOPT, defaults"
    ipopt_options = {"print_level": 0, "sb": "yes"}


PEERS = {
    "opti_ipopt": OptiIpopt,
    "opti_ipopt_defaults": OptiIpoptDefaults,
    "nlpsol_ipopt": NlpsolIpopt,
    "fatrop": Fatrop,
    "rti_hpipm": RtiHpipm,
    "rti_hpipm_jit": RtiHpipmJit,
}


def _refuse_response(velocity, misses) -> None:
    """The CasADi peers are eq. (1) only: no response lag, no model error bound."""
    if (velocity is not None and np.any(velocity)) or misses is not None:
        raise ValueError("the CasADi peers model neither a response lag nor a model error bound")


def check_peers() -> list[str]:
    """What differs between the package and its CasADi peers (empty: none): the dynamics and DCBF rows on 20
    random points, and each peer's optimum on a two-obstacle step of paper-dynamic (distance barrier)."""
    from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier
    from drake_mpccbf.config import load_scenario
    from drake_mpccbf.mpc.nlp import MpcCbfProblem
    from drake_mpccbf.planning.reference import scenario_reference
    from drake_mpccbf.port_values import Obstacle, ObstacleList
    from drake_mpccbf.robot.kinematics import unicycle_step

    problems = []
    rng = np.random.default_rng(0)
    z, u, y = ca.SX.sym("z", 3), ca.SX.sym("u", 2), ca.SX.sym("y", 9)
    step = ca.Function("step", [z, u], [unicycle_step_casadi(z, u, 0.1)])
    Q, b = dcbf_quadratic_form(0.2)
    row = ca.Function("row", [y], [dcbf_row_casadi(Q, b, y)])
    for _ in range(20):
        zk, uk = rng.normal(size=3), rng.normal(size=2)
        if not np.allclose(np.asarray(step(zk, uk)).ravel(), unicycle_step(zk, uk, 0.1), rtol=0, atol=1e-12):
            problems.append(f"dynamics differ at z {zk}, u {uk}")
        (p, p_next, c, c_next), r = (rng.normal(size=2) for _ in range(4)), 0.4
        expected = dcbf_residual(keep_out_barrier(p, c, r), keep_out_barrier(p_next, c_next, r), 0.2)
        if abs(float(row(np.r_[p, p_next, c, c_next, r * r])) - expected) > 1e-12:
            problems.append(f"DCBF row differs at p {p}")
    scenario = load_scenario("paper-dynamic", overrides=["controller.max_obstacles=2", "controller.barrier=distance"])
    config = scenario.controller
    z0 = np.array([0.8, 0.8, np.pi / 4])
    obstacles = ObstacleList(
        1.0,
        (
            Obstacle(np.array([1.3, 1.3]), 0.15, np.array([-0.1, -0.1])),
            Obstacle(np.array([0.9, 1.4]), 0.1, np.zeros(2)),
        ),
    )
    radii = obstacles.keep_out_radii(
        config.safety_margin, uncertainty_sigmas=config.uncertainty_sigmas, at=obstacles.stamp
    )
    reference = scenario_reference(scenario, z0, 1.0, obstacles, radii)
    ours = MpcCbfProblem(config, scenario.robot, scenario.workspace).solve(z0, reference, obstacles, radii)
    for name, peer in sorted(PEERS.items()):
        problem = peer(config, scenario.robot, scenario.workspace)
        theirs = problem.solve(z0, reference, obstacles, radii)
        if name.startswith("rti_hpipm"):  # one QP per call: iterate it to convergence
            for _ in range(15):
                theirs = problem.solve(z0, reference, obstacles, radii, warm_start=(theirs.states, theirs.inputs))
        if not (ours.success and theirs.success):
            problems.append(f"{name}: {theirs.status}")
        elif not np.allclose(theirs.inputs, ours.inputs, rtol=0, atol=5e-3):
            problems.append(f"{name}: inputs differ by {np.abs(theirs.inputs - ours.inputs).max():.2g}")
        elif abs(theirs.cost - ours.cost) > max(5e-3 * abs(ours.cost), 1e-6):
            problems.append(f"{name}: cost {theirs.cost} against {ours.cost}")
    return problems


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--check"]:
        sys.exit("usage: python benchmarks/casadi_mpc.py --check   (the peers solve the package's problem)")
    found = check_peers()
    print("\n".join(found) or "the CasADi peers solve the package's problem")
    sys.exit(1 if found else 0)
