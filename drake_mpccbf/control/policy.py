"""One control step, independent of Drake systems.

``SafePolicy.step`` asks a controller for a command (the MPC-CBF's first
input, or the CBF-QP baseline's), checks it with the one-step DCBF test and,
when that fails, sends a checked fallback. The controller systems, the
verification suite and the benchmarks all call this same step.
"""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np

from drake_mpccbf.barriers import keep_out_barrier
from drake_mpccbf.config.schema import ControllerConfig, Scenario, SensorHealthConfig, Workspace
from drake_mpccbf.control.cbf_qp import CbfQpProblem
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import ControllerDiagnostics, ControllerMemory, FallbackSource, Mode
from drake_mpccbf.mpc.nlp import MpcCbfProblem
from drake_mpccbf.mpc.problem import MpcProblem, shifted_plan
from drake_mpccbf.mpc.sqp import MpcCbfSqpProblem
from drake_mpccbf.port_values import ObstacleList, ReferenceTrajectory
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import (
    CommandResponse,
    ErrorModel,
    FirstStepMisses,
    ModelError,
    error_model,
    predict_arrival,
    rollout_with_response,
)
from drake_mpccbf.viability.kernel import barrier_tables

BLIND_PLAN_S = 30.0  # [s] how far ahead a blind robot's escapes are ranked: long enough for a slow mover to pass


def keep_out_radii(obstacles: ObstacleList, config: ControllerConfig, t: float) -> np.ndarray:
    """The controller's keep-out radii r_obs + r_s + k sigma for the sample at t [s], shape (M,) [m].

    sigma is each estimate's centre std predicted from its stamp (``Obstacle.position_covariance_at``) to the end
    of the step the command decided at t is judged over: t + ``controller.response.latency_s`` + dt. So an old
    estimate is kept out of by more, and a command that passes the check is judged against the keep-out the
    obstacle may have grown to by the step's end. The planner, the MPC, the check and the fallback all use it.
    """
    end = t + config.response.latency_s + config.dt
    return obstacles.keep_out_radii(config.safety_margin, uncertainty_sigmas=config.uncertainty_sigmas, at=end)


def blind_reason(t: float, obstacles: ObstacleList, max_age_s: float) -> str:
    """Why the obstacle view at time t [s] cannot be trusted as complete ("" when it can).

    The sensor said so (``obstacles.blind_reason``), or the view is older than ``max_age_s`` [s]: estimates age
    with the controller's clock, not with scans, so a sensor that stops sending leaves the robot blind.
    """
    if obstacles.blind_reason:
        return obstacles.blind_reason
    age = t - obstacles.stamp
    if age > max_age_s + 1e-9:  # stamps are sums of float periods
        return f"stale estimate: the obstacle estimate is {age:.2f} s old (> {max_age_s} s), no recent scan"
    return ""


@dc.dataclass(frozen=True)
class Proposal:
    """What a controller proposes before the safety check; ``command`` is None when its solve failed."""

    command: np.ndarray | None
    solver_status: str
    solve_time_s: float
    cost: float = float("nan")
    predicted_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    planned_inputs: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))


@dc.dataclass(frozen=True)
class Arrival:
    """When and where the command decided now takes over, and what the controller knows of the robot then.

    Attributes:
      t: the time it takes over [s] (the sample's, with no latency modelled).
      z: the pose predicted then, shape (3,).
      reference: the planner's reference rolled out from there (its times shifted by the latency).
      response: the robot's velocity then and its lag (None: eq. (1), the command at once).
      error_of: the model's misses for candidate commands (C, 2) (``ErrorModel.bounds``), or None (exact).
      first_step: the misses as they grow with the command's change from the one in flight (the solvers' first
        rows; ``first_step.worst()`` for any command of the input set), or None.
      in_flight: the previous command, which the robot answers until this one arrives, shape (2,).
      pending_error: the earlier changes' velocity-error integral still to come [m, rad], shape (2,).
    """

    t: float
    z: np.ndarray
    reference: ReferenceTrajectory
    response: CommandResponse | None = None
    error_of: typing.Callable[[np.ndarray], ModelError] | None = None
    first_step: FirstStepMisses | None = None
    in_flight: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    pending_error: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))


class SafePolicy:
    """Propose, check, fall back. Subclasses implement ``propose``.

    A policy keeps no state between samples: what carries over (the command in flight, the plan used as warm
    start and as the shifted-plan fallback) is the ``ControllerMemory`` that ``step`` takes and returns, which
    the controller system keeps in its state.
    """

    mode = Mode.PROPOSAL  # the diagnostics' mode when the proposal is sent
    lookahead = 0.0  # where the barrier of the safety check is taken (see safety_check.SafetyContext)
    keeps_distance_rows = True  # the proposal meets (19) on h as well as on V (the MPC-CBF keeps h's rows)

    def __init__(
        self,
        *,
        controller: ControllerConfig,
        limits: RobotLimits,
        workspace: Workspace,
        sensor_health: SensorHealthConfig,
        error_model: ErrorModel | None = None,
    ):
        """A policy from the parts of a scenario it reads (``make_policy`` takes them from one).

        Args:
          controller: the controller's configuration (sample period, barrier, gamma, response model, ...).
          limits: the robot's input set.
          workspace: where the blind escape may drive.
          sensor_health: how old an estimate may be, and how long the blind escape plans.
          error_model: the bound on the model error that (19) is kept within (``model_error``), or None.
        """
        self.controller, self.limits, self.workspace, self.sensor_health = controller, limits, workspace, sensor_health
        self.kernel = barrier_tables(controller, limits)
        self.also_distance = self.kernel is not None and self.keeps_distance_rows  # check (19) on h beside V
        self.error_model = error_model

    def propose(self, arrival: Arrival, safety: SafetyContext, memory: ControllerMemory) -> Proposal:
        """The controller's command for the robot at ``arrival`` (where and when the command takes over), given
        the step's ``safety`` context (the obstacles and their keep-out radii) and the last sample's ``memory``."""
        raise NotImplementedError

    def arrival(self, t: float, z: np.ndarray, reference: ReferenceTrajectory, memory: ControllerMemory) -> Arrival:
        """When and where the command decided now at pose z (3,) takes over, and the model's misses.

        With ``controller.response`` zero: now, at z, the planner's reference (eq. (1)). Otherwise the robot
        answers the command in flight (``memory.command``) until the new one arrives ``latency_s`` later
        (``model.predict_arrival``); the reference's inputs are rolled out again from there through the lag, its
        times shifted by the latency. With ``bound_error`` the misses follow from the changes of command still
        pending (``memory.pending_error``) and the candidate's change.
        """
        c = self.controller
        latency, lag = c.response.latency_s, c.response.lag_s
        command, velocity, pending = memory.command, memory.arrival_velocity, memory.pending_error
        error_of = first_step = None
        if self.error_model is not None:
            model = self.error_model

            def error_of(commands: np.ndarray) -> ModelError:
                return model.bounds(pending, np.asarray(commands) - command)

            first_step = model.first_step(pending, command)
        if latency == 0 and lag == 0:
            return Arrival(t, z, reference, None, error_of, first_step, command, pending)
        pose, response = predict_arrival(z, command, velocity, lag_s=lag, latency_s=latency, dt=c.dt)
        states = rollout_with_response(pose, response, reference.inputs, c.dt)[0]
        shifted = ReferenceTrajectory(reference.times + latency, states, reference.inputs)
        return Arrival(t + latency, pose, shifted, response, error_of, first_step, command, pending)

    def step(
        self,
        t: float,
        z: np.ndarray,
        reference: ReferenceTrajectory,
        obstacles: ObstacleList,
        *,
        memory: ControllerMemory,
    ) -> tuple[ControllerDiagnostics, ControllerMemory]:
        """The checked command for pose z at time t, and what the next sample needs of it.

        Args:
          t: the sample's time [s].
          z: the pose [x, y, theta] (3,) [m, m, rad].
          reference: the planner's reference from z.
          obstacles: the obstacle view the command is checked against.
          memory: what the last sample returned; ``ControllerMemory()`` (a robot at rest, no plan) at the first,
            or to decide a sample on its own. ``Navigator`` and the controller system hand it back themselves.
        Returns:
          diagnostics: the command sent, its mode, and why (``ControllerDiagnostics``).
          memory: the next sample's: this command in flight, the velocity it arrives with, the pending model
            error and the plan left for the warm start and the shifted-plan fallback.
        """
        z = np.asarray(z, dtype=float)
        arrival = self.arrival(t, z, reference, memory)
        decision, plan = self._decide(t, z, arrival, obstacles, memory)
        velocity = np.zeros(2) if arrival.response is None else np.asarray(arrival.response.velocity, dtype=float)
        pending = np.zeros(2)
        if self.error_model is not None:
            pending = self.error_model.pending_next(arrival.pending_error, decision.command - arrival.in_flight)
        return decision, ControllerMemory(
            command=decision.command,
            arrival_velocity=velocity,
            pending_error=pending,
            planned_inputs=plan,
            predicted_states=decision.predicted_states,
            plan_mode=decision.mode,
        )

    def _decide(
        self,
        t: float,
        z: np.ndarray,
        arrival: Arrival,
        obstacles: ObstacleList,
        memory: ControllerMemory,
    ) -> tuple[ControllerDiagnostics, np.ndarray]:
        """``step``'s decision for pose z at time t, judged at ``arrival``, and the inputs still planned (N', 2)."""
        config, limits = self.controller, self.limits
        problem = _non_finite_input(t, z, arrival)
        if problem:  # never reaches a solver: stand still and say why
            decision = ControllerDiagnostics(
                time=t,
                pose=z,
                command=np.zeros(2),
                mode=Mode.BLIND,
                fallback_source=FallbackSource.STAND_STILL,
                fallback_reason=f"bad input: {problem}",
            )
            return decision, np.zeros((0, 2))
        blind = blind_reason(t, obstacles, self.sensor_health.max_age_s)
        if blind:
            return self._blind_step(t, z, arrival, obstacles, blind), np.zeros((0, 2))
        if not obstacles.observed:
            return ControllerDiagnostics(time=t, pose=z, command=np.zeros(2), mode=Mode.WAITING), np.zeros((0, 2))
        radii = keep_out_radii(obstacles, config, t)
        safety = self._safety_context(arrival, obstacles, radii)
        proposal = self.propose(arrival, safety, memory)
        reference = arrival.reference
        common = dict(
            time=t,
            pose=z,
            solver_status=proposal.solver_status,
            solve_time_s=proposal.solve_time_s,
            predicted_states=proposal.predicted_states,
            reference_states=reference.states,
            h=keep_out_barrier(z[:2], obstacles.centres(), radii),
        )
        if proposal.command is not None:
            command = limits.clip(proposal.command)
            check = safety.check(arrival.z, command[None])
            margin = float(check.margins[0])
            if check.passes[0]:
                accepted = ControllerDiagnostics(
                    command=command, mode=self.mode, cost=proposal.cost, dcbf_margin=margin, **common
                )
                return accepted, proposal.planned_inputs
            reason = f"proposed command fails the DCBF check (margin {margin:.3g})"
            if check.passes_barrier[0]:
                reason = "proposed command meets the DCBF check on V but not on h"
        else:
            reason = f"solver returned {proposal.solver_status}"
        remaining = memory.planned_inputs[1:]
        choice = safety.fallback(
            arrival.z, shifted_plan=remaining[0] if len(remaining) else None, reference_input=reference.inputs[0]
        )
        fallback = ControllerDiagnostics(
            command=choice.command,
            mode=Mode.FALLBACK,
            dcbf_margin=choice.margin,
            fallback_source=choice.source,
            fallback_reason=reason,
            **common,
        )
        return fallback, remaining

    def _blind_step(
        self, t: float, z: np.ndarray, arrival: Arrival, last_view: ObstacleList, reason: str
    ) -> ControllerDiagnostics:
        """Stand still, or escape an obstacle the last view sees coming (``SafetyContext.blind_command``), judged
        at ``arrival``."""
        if not last_view.observed:
            return ControllerDiagnostics(
                time=t,
                pose=z,
                command=np.zeros(2),
                mode=Mode.BLIND,
                fallback_source=FallbackSource.STAND_STILL,
                fallback_reason=reason,
            )
        config = self.controller
        steps = round(self.sensor_health.blind_escape_s / config.dt)

        def radii_at(times: np.ndarray) -> np.ndarray:  # (T, M): the keep-out grows with the view's age
            return last_view.keep_out_radii(
                config.safety_margin, uncertainty_sigmas=config.uncertainty_sigmas, at=times
            )

        safety = self._safety_context(arrival, last_view, keep_out_radii(last_view, config, t))
        choice = safety.blind_command(
            arrival.z, steps=steps, plan_s=BLIND_PLAN_S, workspace=self.workspace, radii_at=radii_at
        )
        h = keep_out_barrier(z[:2], last_view.centres(), safety.radii)
        return ControllerDiagnostics(
            time=t,
            pose=z,
            command=choice.command,
            mode=Mode.BLIND,
            dcbf_margin=choice.margin,
            h=h,
            fallback_source=choice.source,
            fallback_reason=reason,
        )

    def _safety_context(self, arrival: Arrival, obstacles: ObstacleList, radii: np.ndarray) -> SafetyContext:
        """What the step's safety judgements share: ``obstacles`` with keep-out radii ``radii`` (M,) [m], judged
        at ``arrival`` with this policy's barrier, its look-ahead and the model's response and misses."""
        config = self.controller
        return SafetyContext(
            obstacles=obstacles,
            radii=radii,
            t=arrival.t,
            dt=config.dt,
            gamma=config.gamma,
            limits=self.limits,
            lookahead=self.lookahead,
            kernel=self.kernel,
            also_distance=self.also_distance,
            response=arrival.response,
            error_of=arrival.error_of,
        )


def _non_finite_input(t: float, z: np.ndarray, arrival: Arrival) -> str:
    """What is not finite among the step's time, pose and reference ("" when all are). Obstacles and scans
    cannot be (``port_values`` checks them when they are made); these come from ports and arithmetic."""
    if not np.isfinite(t):
        return f"time {t}"
    if z.shape != (3,) or not np.isfinite(z).all():
        return f"pose {z.tolist()}"
    reference = arrival.reference
    if not (np.isfinite(reference.states).all() and np.isfinite(reference.inputs).all()):
        return "the planner's reference is not finite"
    if not np.isfinite(arrival.z).all():
        return "the predicted arrival pose is not finite"
    return ""


def model_error(scenario: Scenario) -> ErrorModel | None:
    """The bound on the controller's model error that ``controller.response.bound_error`` asks to keep (19)
    within (``model.error_model``), or None (also where the model is exact). Raises ScenarioError where the
    bound does not cover the scenario's plant and controller."""
    if not scenario.controller.response.bound_error:
        return None
    return error_model(scenario.plant, scenario.controller.response, scenario.robot, dt=scenario.controller.dt)


def make_mpc_problem(scenario: Scenario) -> MpcProblem:
    """The MPC-CBF solver that ``controller.solver`` names: ipopt or snopt (one NLP), or sqp."""
    config = scenario.controller
    if config.solver == "sqp":
        return MpcCbfSqpProblem(config, scenario.robot, scenario.workspace)
    return MpcCbfProblem(config, scenario.robot, scenario.workspace, bound_error=model_error(scenario) is not None)


class MpcCbfPolicy(SafePolicy):
    """The MPC-CBF of eq. (20)-(26), warm-started from the previous plan."""

    mode = Mode.MPC

    def __init__(self, *, problem: MpcProblem, **parts):
        """The MPC-CBF on ``problem``, the solver of eq. (20)-(26) (``make_mpc_problem``); ``parts``:
        ``SafePolicy``'s keywords."""
        super().__init__(**parts)
        self.problem = problem

    def propose(self, arrival: Arrival, safety: SafetyContext, memory: ControllerMemory) -> Proposal:
        config = self.controller
        warm_start = None
        if memory.plan_mode == Mode.MPC and memory.planned_inputs.shape == (config.horizon, 2):
            warm_start = shifted_plan(memory.predicted_states, memory.planned_inputs, config.dt)
        velocity = None if arrival.response is None else arrival.response.velocity
        solution = self.problem.solve(
            arrival.z,
            arrival.reference,
            safety.obstacles,
            safety.radii,
            warm_start=warm_start,
            velocity=velocity,
            misses=arrival.first_step,
        )
        return Proposal(
            command=solution.inputs[0] if solution.success else None,
            solver_status=solution.status,
            solve_time_s=solution.solve_time_s,
            cost=solution.cost if solution.success else float("nan"),
            predicted_states=solution.states,
            planned_inputs=solution.inputs,
        )


class CbfQpPolicy(SafePolicy):
    """The OSQP CBF-QP baseline (control/cbf_qp.py) filtering the planner's first reference input."""

    mode = Mode.QP
    keeps_distance_rows = False  # the CBVF-QP has V's rows only

    def __init__(self, **parts):
        """The CBF-QP baseline; ``parts``: ``SafePolicy``'s keywords."""
        super().__init__(**parts)
        self.problem = CbfQpProblem(self.controller, self.limits)
        self.lookahead = self.controller.cbf_qp.lookahead

    def propose(self, arrival: Arrival, safety: SafetyContext, memory: ControllerMemory) -> Proposal:
        solution = self.problem.solve(safety, arrival.z, arrival.reference.inputs[0], misses=arrival.first_step)
        return Proposal(
            command=solution.command if solution.success else None,
            solver_status=solution.status,
            solve_time_s=solution.solve_time_s,
        )


def make_policy(scenario: Scenario, *, problem: MpcProblem | None = None) -> SafePolicy:
    """The policy that ``controller.kind`` names, built from ``scenario``'s parts: for mpc_cbf, on ``problem``
    (default: the solver ``controller.solver`` names, ``make_mpc_problem``)."""
    parts = dict(
        controller=scenario.controller,
        limits=scenario.robot,
        workspace=scenario.workspace,
        sensor_health=scenario.sensor_health,
        error_model=model_error(scenario),
    )
    if scenario.controller.kind == "cbf_qp":
        return CbfQpPolicy(**parts)
    return MpcCbfPolicy(problem=problem or make_mpc_problem(scenario), **parts)
