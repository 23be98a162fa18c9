"""What ``verify`` found for one obstacle configuration, as typed values: its entry of invariance.json, and the
one-step check of each sampled state (``OneStepResult``).

``invariance.verify_configuration`` fills an ``InvarianceReport``; ``to_json`` gives the entry's keys in the
file's order (non-finite numbers stay; ``runs.folder.write_json`` writes them as null) and ``counterexamples``
the entries of counterexamples.json.
"""

from __future__ import annotations

import dataclasses as dc

from drake_mpccbf.controller_values import Mode
from drake_mpccbf.robot.model import ResponseConfig

TOLERANCE = 1e-6  # [m^2] on the one-step condition (solver tolerance)
INSIDE, OUTSIDE, UNDECIDED = "inside", "outside", "undecided"  # where a state lies against the kernel


@dc.dataclass(frozen=True)
class OneStepResult:
    """The one-step check of one sampled state.

    A violation is the distance condition's: h(z1) < (1 - gamma) h(z0) - tolerance or h(z1) < 0, for any
    obstacle. With ``controller.barrier: viability`` the condition on V is checked too (``v_margin``).
    """

    state: list[float]
    mode: Mode  # what the controller sent
    margin: float  # min over obstacles of h(z1) - (1 - gamma) h(z0) [m^2]
    h_next: float  # min over obstacles of h(z1) [m^2]
    one_step_infeasible: bool = False  # no admissible command meets the distance condition (closed form)
    kernel: str = UNDECIDED  # inside (min V >= eps + delta), outside (min V <= -eps) or undecided
    kernel_next: str = UNDECIDED  # the same of the state one step later, under the command sent
    v_margin: float = float("inf")  # min over obstacles of V(z1) - (1 - gamma) V(z0) [m] (viability barrier)
    viability_infeasible: bool = False  # no command of the dense grid meets (19) on V and h (viability barrier)
    hidden: list[float] = dc.field(default_factory=list)  # the turtlebot3 plant's (sample_hidden_states); [] ideal

    @property
    def violation(self) -> bool:
        return self.margin < -TOLERANCE or self.h_next < 0.0

    @property
    def v_violation(self) -> bool:
        return self.v_margin < -TOLERANCE

    @property
    def any_violation(self) -> bool:
        """Of the conditions the controller promises: (19) on h, and with the viability barrier on V too."""
        return self.violation or self.v_violation

    @property
    def infeasible(self) -> bool:
        """No admissible command meets the promised conditions: h's exactly, h's and V's on the dense grid."""
        return self.one_step_infeasible or self.viability_infeasible


@dc.dataclass(frozen=True, kw_only=True)
class PlantReport:
    """The plant the checks ran and what the controller was told of it."""

    robot_profile: str  # the robot the scenario drives (config/robots.yaml)
    mismatch_study: bool  # the controller was let model another robot than the plant
    one_step: str  # the plant model of the one-step check
    rollouts: str  # the plant model of the closed-loop rollouts
    hidden_state: str  # how the plant's state beside the pose was sampled
    controller_response: ResponseConfig  # the controller's model of the robot's response

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class ClosedLoopReport:
    """The closed-loop rollouts from sampled safe starts."""

    rollouts: int
    duration_s: float  # [s] of each
    violations: int  # rollouts whose min h went below 0
    violation_upper_bound_95: float | None  # Clopper-Pearson, 95 %; None without rollouts
    min_h: float | None  # [m^2] over every rollout; None without one
    fallback_steps: int
    blind_steps: int

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class CostDecrease:
    """Away from obstacles, the share of sampled states at which the MPC's optimal cost, and the goal-based
    V(z) = ||z - z_f||^2_Q, did not increase over one closed-loop step (``invariance.check_cost_decrease``)."""

    samples: int
    cost_decrease_fraction: float
    goal_distance_decrease_fraction: float

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class KernelCounts:
    """A count per class of a state against the viability kernel (``invariance.kernel_class``)."""

    inside: int
    outside: int
    undecided: int

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class ViolationsByCause:
    """The one-step violations at states where no admissible command meets the condition, and where one does."""

    infeasible: KernelCounts
    feasible: KernelCounts

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class RolloutsByKernel:
    """Rollouts, those started inside the kernel of every obstacle, and their keep-out entries."""

    rollouts: int
    started_inside: int
    violations_started_inside: int
    violations: int

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True, kw_only=True)
class KernelReport:
    """The samples and violations by cause: one-step infeasible or not; inside the proven kernel, outside (not
    proven viable), undecided (an obstacle beyond the tables)."""

    tables_key: str  # the tables' file key (viability.kernel.KernelSpec.key)
    certificate: dict | None  # the tables' certificate counts (cells, proven, unproven); None: not certified here
    samples: KernelCounts
    undecided_fraction: float
    one_step_infeasible_samples: int
    viability_infeasible_samples: int | None  # None unless controller.barrier is viability
    violations: ViolationsByCause
    violations_inside_kernel: int
    inside_then_outside: int  # inside the kernel, and outside it one step later under the command sent
    inside_then_not_inside: int  # inside, and outside or undecided one step later
    unexplained_violations: int  # feasible, and inside the kernel or undecided: the controller's fault
    viability_condition_violations: int | None  # of (19) on V; None unless controller.barrier is viability
    rollouts_lidar: RolloutsByKernel | None  # None unless perception is lidar
    rollouts_oracle: RolloutsByKernel  # with the LiDAR: the same starts with oracle perception

    def to_json(self) -> dict:
        return dc.asdict(self)


@dc.dataclass(frozen=True)
class KernelUnavailable:
    """No kernel tables exist for the robot's limits and dt: the samples were not classified."""

    reason: str

    def to_json(self) -> dict:
        return {"unavailable": self.reason}


@dc.dataclass(frozen=True, kw_only=True)
class InvarianceReport:
    """The one-step and closed-loop checks of one scenario (module docstring of ``invariance``)."""

    scenario: str  # a shipped scenario name or a YAML path
    overrides: tuple[str, ...]  # KEY=VALUE on it
    seed: int
    plant: PlantReport
    samples: int  # one-step samples
    near_boundary_samples: int
    feasible: int  # samples the controller decided without a fallback
    fallbacks: int
    violations: int  # of (19) on h, and with the viability barrier on V
    violations_when_feasible: int
    distance_violations: int  # of (19) on h alone
    violation_upper_bound_95: float  # Clopper-Pearson on the violations, 95 %
    min_margin: float  # [m^2] the smallest one-step margin on h
    closed_loop: ClosedLoopReport
    stability: CostDecrease | None  # None without stability samples
    kernel: KernelReport | KernelUnavailable
    worst: tuple[OneStepResult, ...]  # violations first, then the smallest margins

    def to_json(self) -> dict:
        """The configuration's entry of invariance.json: every field but ``worst``, in order."""
        data = {}
        for field in dc.fields(self):
            value = getattr(self, field.name)
            if field.name != "worst":
                data[field.name] = value.to_json() if hasattr(value, "to_json") else value
        data["overrides"] = list(self.overrides)
        return data

    def counterexamples(self) -> list[dict]:
        """The entries of counterexamples.json: each worst case with what ``invariance.replay`` needs."""
        return [
            {"scenario": self.scenario, "overrides": list(self.overrides), **dc.asdict(w), "violation": w.any_violation}
            for w in self.worst
        ]
