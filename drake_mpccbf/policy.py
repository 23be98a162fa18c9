"""One MPC-CBF control step, independent of Drake systems.

``MpcCbfPolicy.step`` solves the MPC-CBF problem, checks the first input with
the one-step DCBF test and, when that fails, sends a checked fallback. The
``MpcCbfController`` system, the verification suite and the benchmarks all
call this same step.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from drake_mpccbf.barriers import keep_out_barrier
from drake_mpccbf.dynamics import saturate
from drake_mpccbf.fallback import DCBF_TOLERANCE, choose_fallback, dcbf_margins, worst_margin
from drake_mpccbf.mpc_cbf import MpcCbfProblem, keep_out_radii, shifted_plan
from drake_mpccbf.obstacles import ObstacleList
from drake_mpccbf.planning import ReferenceTrajectory
from drake_mpccbf.scenario import Scenario


@dc.dataclass(frozen=True)
class ControllerDiagnostics:
    """What the controller decided at one sample, and why.

    Attributes:
      time: sample time t_k [s]; NaN before the first sample.
      pose: the pose the decision was made for, shape (3,).
      command: the command sent, [v, omega] (2,) [m/s, rad/s].
      mode: "mpc" (the MPC's first input), "fallback", or "idle" (no sample yet).
      solver_status: the solver's result code.
      solve_time_s: wall-clock time of the solve [s].
      cost: optimal MPC cost (NaN when the solve failed).
      predicted_states: the MPC's predicted poses, shape (N + 1, 3).
      planned_inputs: the inputs still planned from this sample on, shape (N', 2):
        the MPC's plan, or what is left of the last MPC plan after a fallback.
      h: barrier value per obstacle seen, at ``pose``, shape (M,) [m^2].
      dcbf_margin: worst DCBF residual of the command sent [m^2] (>= 0 is safe).
      fallback_source: which fallback was sent ("" when mode is "mpc").
      fallback_reason: why the MPC's command was not sent.
    """

    time: float = float("nan")
    pose: np.ndarray = dc.field(default_factory=lambda: np.full(3, np.nan))
    command: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    mode: str = "idle"
    solver_status: str = ""
    solve_time_s: float = float("nan")
    cost: float = float("nan")
    predicted_states: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    planned_inputs: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    h: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    dcbf_margin: float = float("inf")
    fallback_source: str = ""
    fallback_reason: str = ""

    @property
    def is_fallback(self) -> bool:
        return self.mode == "fallback"


class MpcCbfPolicy:
    """Solve, check, fall back: the controller's decision at one sample.

    The policy keeps no state between samples: what carries over (the plan
    used as warm start and as the shifted-plan fallback) is in the previous
    ``ControllerDiagnostics``, which the controller system keeps in its
    context.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.problem = MpcCbfProblem(scenario.controller, scenario.robot, scenario.workspace)

    def step(
        self,
        t: float,
        z: np.ndarray,
        reference: ReferenceTrajectory,
        obstacles: ObstacleList,
        previous: ControllerDiagnostics | None = None,
    ) -> ControllerDiagnostics:
        """The checked command for pose z (3,) at time t [s], given the previous sample's decision."""
        config, limits = self.scenario.controller, self.scenario.robot
        radii = keep_out_radii(obstacles, config)
        z = np.asarray(z, dtype=float)
        N = config.horizon
        warm_start = None
        if previous is not None and previous.mode == "mpc" and previous.planned_inputs.shape == (N, 2):
            warm_start = shifted_plan(previous.predicted_states, previous.planned_inputs, config.dt)
        solution = self.problem.solve(z, reference, obstacles, warm_start)
        common = dict(
            time=t,
            pose=z,
            solver_status=solution.status,
            solve_time_s=solution.solve_time_s,
            predicted_states=solution.states,
            h=keep_out_barrier(z[:2], obstacles.centres(), radii),
        )
        if solution.success:
            command = saturate(solution.inputs[0], limits.v_max, limits.omega_max)
            margin = float(
                worst_margin(dcbf_margins(z, command[None], obstacles, radii, t, config.dt, config.gamma))[0]
            )
            if margin >= -DCBF_TOLERANCE:
                return ControllerDiagnostics(
                    command=command, mode="mpc", cost=solution.cost, dcbf_margin=margin,
                    planned_inputs=solution.inputs, **common,
                )  # fmt: skip
            reason = f"MPC command fails the DCBF check (margin {margin:.3g})"
        else:
            reason = f"solver returned {solution.status}"
        remaining = np.zeros((0, 2)) if previous is None else previous.planned_inputs[1:]
        choice = choose_fallback(
            z, remaining[0] if len(remaining) else None, reference.inputs[0], obstacles, radii, t, config.dt,
            config.gamma, limits,
        )  # fmt: skip
        return ControllerDiagnostics(
            command=choice.command,
            mode="fallback",
            dcbf_margin=choice.margin,
            fallback_source=choice.source,
            fallback_reason=reason,
            planned_inputs=remaining,
            **common,
        )
