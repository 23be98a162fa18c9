"""Sample-checked forward invariance of the safe set.

What this checks: for states z sampled in the safe set S = {h_j(z) >= 0 for
every obstacle j} (uniform over the workspace, and concentrated within
``boundary_width`` of the keep-out circles, every heading), one controller
step followed by one step of the true plant (eq. 1) gives

    h_j(z_{k+1}) >= (1 - gamma) h_j(z_k)  and  h_j(z_{k+1}) >= 0   for every j,

with the obstacles where they truly are at t and t + dt. Closed-loop
rollouts from sampled starts check h >= 0 at every sample of a whole run.

What it proves: an exact (Clopper-Pearson) upper bound, at 95 % confidence,
on the probability that a state drawn from the *sampling distribution*
violates the one-step condition. With zero violations in n samples the bound
is about 3 / n.

Each sample is also classified (viability/kernel.py): one-step infeasible (no
admissible command meets the condition, decided in closed form by
``one_step_feasible``), and inside the proven viability kernel (min of the
proven V >= 0), outside it (< 0: not proven viable, which a state may still be),
or undecided (an obstacle beyond the tables' top speed). With
``controller.barrier: viability`` a violation is one of (19) on h or on V, and
the state is one-step infeasible also where no command of a dense grid over the
input set meets both (``viability_step_feasible``). A violation at a one-step
infeasible state was unavoidable for any controller of this plant; one inside
the kernel is the controller's fault (with one obstacle and eq. (1) the kernel
always has a command that keeps V, so none may be inside).

What it does not prove: invariance for every state (it is not a
reachability or SOS certificate); anything about states or obstacle
configurations outside the distribution sampled; safety between samples
(the plant is the discrete model); robustness to model mismatch. The check
runs with the true obstacles (the controller's one-step guarantee); the
estimator's error enters only in closed-loop rollouts with perception.

Over 500 lines: the sampling, the one-step check with its feasibility classes, the rollouts and the replay of a
counterexample are one procedure over the same samples; its report is ``invariance_report``.
"""

from __future__ import annotations

import dataclasses as dc
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import beta

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier
from drake_mpccbf.config.loading import dump_scenario, load_scenario, parse_scenario
from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.control.policy import keep_out_radii, make_policy
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.controller_values import ControllerMemory, Mode
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import ObstacleList
from drake_mpccbf.robot import plant
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.robot.model import CommandResponse, decay, mean_weight
from drake_mpccbf.truth import true_obstacles
from drake_mpccbf.verification.certificate import Certificate
from drake_mpccbf.verification.invariance_report import (
    INSIDE,
    OUTSIDE,
    TOLERANCE,
    UNDECIDED,
    ClosedLoopReport,
    CostDecrease,
    InvarianceReport,
    KernelCounts,
    KernelReport,
    KernelUnavailable,
    OneStepResult,
    PlantReport,
    RolloutsByKernel,
    ViolationsByCause,
)
from drake_mpccbf.viability.kernel import (
    KernelTables,
    find_tables,
    input_grid,
    proven_step_residuals,
    proven_values,
    spec_for,
)

COUNTEREXAMPLES_KEPT = 10


def clopper_pearson_upper(violations: int, samples: int, *, confidence: float = 0.95) -> float:
    """One-sided exact upper confidence bound on a binomial probability."""
    if samples <= 0:
        raise ValueError("samples must be > 0")
    if violations >= samples:
        return 1.0
    return float(beta.ppf(confidence, violations + 1, samples - violations))


def sample_safe_states(
    rng: np.random.Generator,
    count: int,
    scenario: Scenario,
    *,
    boundary_fraction: float = 0.5,
    boundary_width: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """States (count, 3) in the safe set at t = 0 and a flag (count,) for the near-boundary ones.

    A ``boundary_fraction`` of the samples lies within ``boundary_width`` [m] of a
    keep-out circle (obstacle chosen uniformly, clearance uniform in [0, width],
    direction uniform); the rest is uniform over the workspace. Headings are
    uniform on [-pi, pi). Samples outside the workspace or inside any keep-out
    circle are redrawn.
    """
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    radii = keep_out_radii(obstacles, scenario.controller, 0.0)
    w = scenario.workspace
    near_count = int(round(boundary_fraction * count)) if len(obstacles) else 0
    states, near = [], []
    while len(states) < count:
        batch = 2 * (count - len(states)) + 16
        want_near = len(states) < near_count
        if want_near:
            j = rng.integers(len(obstacles), size=batch)
            angle = rng.uniform(-np.pi, np.pi, batch)
            distance = radii[j] + rng.uniform(0.0, boundary_width, batch)
            xy = obstacles.centres()[j] + distance[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        else:
            xy = np.column_stack([rng.uniform(w.x_min, w.x_max, batch), rng.uniform(w.y_min, w.y_max, batch)])
        inside = (xy[:, 0] >= w.x_min) & (xy[:, 0] <= w.x_max) & (xy[:, 1] >= w.y_min) & (xy[:, 1] <= w.y_max)
        if len(obstacles):
            inside &= np.all(keep_out_barrier(xy[:, None], obstacles.centres()[None], radii) > 0, axis=1)
        xy = xy[inside][: (near_count if want_near else count) - len(states)]
        states.extend(np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(xy))]))
        near.extend([want_near] * len(xy))
    return np.array(states), np.array(near)


def sample_input_set(rng: np.random.Generator, count: int, scenario: Scenario) -> np.ndarray:
    """Commands (count, 2) [m/s, rad/s] uniform over the controller's input set (``robot``'s box, cut by its
    wheel limit), by rejection from the box."""
    limits = scenario.robot
    box = np.array([limits.v_max, limits.omega_max])
    commands = np.zeros((0, 2))
    while len(commands) < count:
        batch = rng.uniform(-box, box, (2 * (count - len(commands)) + 16, 2))
        commands = np.vstack([commands, batch[limits.contains(batch)]])
    return commands[:count]


def sample_hidden_states(rng: np.random.Generator, count: int, scenario: Scenario) -> np.ndarray:
    """What the turtlebot3 plant hides beside the pose, for each sample: (count, 5).

    Columns: the previous command [v, omega], held for the last dt (so it fills the commands in flight and its
    goals are the motors'); the body velocity [v, omega] now; the firmware loop's phase (0 or 1). Command and
    velocity are uniform over the controller's input set, the phase uniform. A controller with a response model
    is told them exactly (``known_history``).
    """
    previous, velocity = sample_input_set(rng, count, scenario), sample_input_set(rng, count, scenario)
    return np.column_stack([previous, velocity, rng.integers(0, 2, count)])


def known_history(scenario: Scenario, hidden: np.ndarray) -> ControllerMemory:
    """The controller memory that tells the controller a hidden state (a row of ``sample_hidden_states``)
    exactly: the command in flight, and the velocity it took over with that its lag turns into the velocity now
    (no plan, no pending model error)."""
    c = scenario.controller
    previous, velocity = hidden[:2], hidden[2:4]
    remaining = decay(c.response.lag_s, c.dt - c.response.latency_s)  # of the gap to the command, still there now
    arrived = previous + (velocity - previous) / remaining if remaining > 0 else velocity
    return ControllerMemory(command=previous, arrival_velocity=arrived)


def plant_one_step(
    scenario: Scenario, z: np.ndarray, hidden: np.ndarray | None, command: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The true pose (3,) when ``command`` (2,), sent at t = 0 from pose z (3,), takes over by the controller's
    model (``controller.response.latency_s`` later), the true pose (3,) one dt after that, and the robot's true
    body velocity [v, omega] (2,) at the first: the span over which the controller promises (19).

    Ideal plant: z itself, then eq. (1). Turtlebot3 plant (``hidden``: a row of ``sample_hidden_states``): its
    own poses (drake_mpccbf.robot.plant, between its ticks where the instants fall there), the command held throughout.
    """
    c = scenario.controller
    if scenario.plant.model != "turtlebot3":
        return z, unicycle_step(z, command, c.dt), np.asarray(command, dtype=float)
    latency = c.response.latency_s
    state = plant.turtlebot3_state(scenario.plant, z, hidden[2:4], hidden[:2], tick=int(hidden[4]))
    at_arrival = plant.turtlebot3_state_at(state, command, scenario.plant, latency)
    after = plant.turtlebot3_pose_at(state, command, scenario.plant, latency + c.dt)
    return plant.pose_of(at_arrival).copy(), after, plant.body_velocity_of(at_arrival)


def one_step_feasible(truth: SafetyContext, z: np.ndarray) -> bool:
    """Whether some admissible command meets the distance condition at pose z against every obstacle.

    Exact: with ``unicycle_step`` the next position is p + dt v [cos th, sin th] whatever omega, so each
    obstacle's residual is a convex quadratic in v and holds outside an interval; the joint feasible set is a
    union of intervals whose ends are among the speeds' bounds and the quadratics' roots, so checking those
    decides. With ``truth.response`` (the plant's velocity at the arrival and its lag) v is the step's mean
    speed, (1 - w) u_v + w s_v for a command's u_v within the input set's top speed (``model.mean_weight``).

    Args:
      truth: the step judged: the true obstacles at ``truth.t`` and one dt later, their keep-out radii, gamma,
        the input set, and the plant's response (None: eq. (1)).
      z: the pose when the command takes over, shape (3,).

    Returns:
      Whether a speed within the bounds meets (19) on h against every obstacle.
    """
    speed = truth.limits.speed_max()
    v_min, v_max = -speed, speed
    if truth.response is not None:
        weight, v = mean_weight(truth.response.lag_s, truth.dt), truth.response.velocity[0]
        v_min, v_max = -(1 - weight) * speed + weight * v, (1 - weight) * speed + weight * v
    centres_now, centres_next = truth.obstacles.predicted_centres(np.array([truth.t, truth.t + truth.dt]))
    radii = truth.radii
    direction = truth.dt * np.array([np.cos(z[2]), np.sin(z[2])])
    d = z[:2] - centres_next  # (M, 2)
    rhs = (1.0 - truth.gamma) * keep_out_barrier(z[:2], centres_now, radii)
    # h(v) - rhs = a v^2 + b v + c
    a = float(direction @ direction)
    b = 2.0 * d @ direction
    c = np.sum(d * d, axis=1) - radii**2 - rhs
    candidates = [v_min, v_max, float(np.clip(0.0, v_min, v_max))]
    disc = b * b - 4.0 * a * c
    real = disc >= 0
    for sign in (-1.0, 1.0):
        roots = (-b[real] + sign * np.sqrt(disc[real])) / (2.0 * a)
        candidates.extend(np.clip(roots + sign * 1e-9, v_min, v_max))
    v = np.array(candidates)[:, None]
    residual = a * v**2 + b[None] * v + c[None]
    return bool(np.any(np.all(residual >= -TOLERANCE, axis=1)))


FEASIBILITY_GRID = (41, 41)  # commands along v and omega over the input set, for viability_step_feasible


def viability_step_feasible(truth: SafetyContext, z: np.ndarray) -> bool:
    """Whether some command of a dense grid over the kernel tables' input set (``FEASIBILITY_GRID`` and the
    polygon's vertices) meets (19) on the proven V and on h at pose z against every obstacle.

    Args:
      truth: the step judged, with ``truth.kernel`` the tables: the true obstacles at ``truth.t`` and one dt
        later, their keep-out radii, gamma, and the plant's response (None: eq. (1)), with which the step
        moves with the mean velocity (1 - w) u + w s (``model.mean_weight``) instead of u.
      z: the pose when the command takes over, shape (3,).

    Returns:
      Whether some grid command meets both conditions against every obstacle.
    """
    tables, dt, gamma, radii = truth.kernel, truth.dt, truth.gamma, truth.radii
    commands = input_grid(tables.spec, count=FEASIBILITY_GRID)
    applied = commands
    if truth.response is not None:
        weight = mean_weight(truth.response.lag_s, dt)
        applied = (1.0 - weight) * commands + weight * np.asarray(truth.response.velocity)
    centres_now, centres_next = truth.obstacles.predicted_centres(np.array([truth.t, truth.t + dt]))
    velocities = truth.obstacles.velocities()
    z1 = unicycle_step(np.broadcast_to(z, (len(commands), 3)), applied, dt)
    on_V = proven_step_residuals(tables, z, z1, (centres_now, centres_next), velocities, radii, gamma)  # (C, M)
    h0 = keep_out_barrier(z[:2], centres_now, radii)
    h1 = keep_out_barrier(z1[:, None, :2], centres_next[None], radii)
    meets = (on_V >= -TOLERANCE) & (dcbf_residual(h0[None], h1, gamma) >= -TOLERANCE)
    return bool(np.any(np.all(meets, axis=1)))


def kernel_class(
    tables: KernelTables, z: np.ndarray, obstacles: ObstacleList, radii: np.ndarray
) -> tuple[str, np.ndarray]:
    """Where pose z (3,) lies against the proven kernels of ``obstacles`` (min over them), and V (M,) [m].

    Undecided where an obstacle is faster than the tables' top speed, and, with V NaN, where no tables were built
    for the robot's limits and dt (``tables`` None)."""
    if tables is None:
        return UNDECIDED, np.full(len(obstacles), np.nan)
    velocities = obstacles.velocities()
    V = proven_values(tables, z[None], obstacles.centres(), velocities, radii)[0]
    if np.any(tables.tables_for(velocities)[1]):
        return UNDECIDED, V
    return (INSIDE if float(np.min(V, initial=np.inf)) >= 0.0 else OUTSIDE), V


def check_one_step(scenario: Scenario, states: np.ndarray, *, hidden: np.ndarray | None = None) -> list[OneStepResult]:
    """One controller step and one true plant step from each state (t = 0, true obstacles).

    On the turtlebot3 plant each state comes with its hidden state (``hidden`` (n, 5), ``sample_hidden_states``;
    required), which the controller is told as its memory (``known_history``), and the condition is
    checked from when the command takes over to one dt later (``plant_one_step``): the first span it decides.
    """
    policy = make_policy(scenario)
    c = scenario.controller
    turtlebot3 = scenario.plant.model == "turtlebot3"
    if turtlebot3 and (hidden is None or len(hidden) != len(states)):
        raise ValueError("the turtlebot3 plant's one-step check needs a hidden state per sample (sample_hidden_states)")
    obstacles = true_obstacles(scenario.obstacles, 0.0)
    start = c.response.latency_s if turtlebot3 else 0.0  # when the command takes over, by the controller's model
    centres = obstacles.predicted_centres(np.array([start, start + c.dt]))
    at_start = true_obstacles(scenario.obstacles, start)
    radii = keep_out_radii(obstacles, c, 0.0)
    tables = find_tables(spec_for(scenario.robot, c.dt))
    truth = SafetyContext(
        obstacles=obstacles,
        radii=radii,
        t=start,
        dt=c.dt,
        gamma=c.gamma,
        limits=scenario.robot,
        kernel=tables if c.barrier == "viability" else None,
    )
    results = []
    for i, z_sample in enumerate(states):
        reference = scenario_reference(scenario, z_sample, 0.0, obstacles, radii)
        memory = known_history(scenario, hidden[i]) if turtlebot3 else ControllerMemory()  # each sample on its own
        decision, _ = policy.step(0.0, z_sample, reference, obstacles, memory=memory)
        z, z1, velocity = plant_one_step(scenario, z_sample, hidden[i] if turtlebot3 else None, decision.command)
        h0 = keep_out_barrier(z[:2], centres[0], radii)
        h1 = keep_out_barrier(z1[:2], centres[1], radii)
        where, _ = kernel_class(tables, z, at_start, radii)
        where_next, _ = kernel_class(tables, z1, true_obstacles(scenario.obstacles, start + c.dt), radii)
        judged = truth
        if turtlebot3:  # its lag lets through the mean velocity (1 - w) u + w s from its velocity s at the arrival
            judged = dc.replace(truth, response=CommandResponse(velocity, scenario.plant.wheel_lag_s))
        v_margin, v_infeasible = float("inf"), False
        if c.barrier == "viability" and len(obstacles):
            on_V = proven_step_residuals(tables, z, z1[None], centres, obstacles.velocities(), radii, c.gamma)
            v_margin = float(np.min(on_V))
            v_infeasible = not viability_step_feasible(judged, z)
        # On the turtlebot3 plant the arrival comes after the previous command's last motion: a sample already
        # inside a keep-out circle then is beyond any command now.
        inside_at_arrival = bool(len(h0) and np.min(h0) < 0.0)
        results.append(
            OneStepResult(
                state=[float(v) for v in z_sample],
                mode=decision.mode,
                margin=float(np.min(dcbf_residual(h0, h1, c.gamma), initial=np.inf)),
                h_next=float(np.min(h1, initial=np.inf)),
                one_step_infeasible=inside_at_arrival or not one_step_feasible(judged, z),
                kernel=where,
                kernel_next=where_next,
                v_margin=v_margin,
                viability_infeasible=v_infeasible,
                hidden=[float(v) for v in hidden[i]] if turtlebot3 else [],
            )
        )
    return results


def check_cost_decrease(scenario: Scenario, states: np.ndarray) -> CostDecrease:
    """Away from obstacles: does the MPC's optimal cost decrease along the closed loop?

    For each state z, solve at z, apply the command to the plant, solve at z+,
    and count J*(z+) <= J*(z) + TOLERANCE. This MPC's cost measures tracking of
    the planner's reference, which is re-planned from each pose, so it is
    near zero wherever no constraint binds; the goal-based candidate
    V(z) = ||z - z_f||^2_Q is reported beside it, since its decrease is what
    convergence to the goal needs (the heading error wrapped).
    """
    from drake_mpccbf.robot.kinematics import pose_error

    clear = dc.replace(scenario, obstacles=[], perception="oracle")
    policy = make_policy(clear)
    c = clear.controller
    goal = clear.goal.as_array()
    Q = np.asarray(c.state_weights)
    obstacles = true_obstacles([], 0.0)

    def decide(t: float, pose: np.ndarray):
        reference = scenario_reference(clear, pose, t, obstacles, np.zeros(0))
        return policy.step(t, pose, reference, obstacles, memory=ControllerMemory())[0]

    cost_ok = value_ok = 0
    for z in states:
        first = decide(0.0, z)
        z1 = unicycle_step(z, first.command, c.dt)
        second = decide(c.dt, z1)
        cost_ok += bool(second.cost <= first.cost + TOLERANCE)
        e0, e1 = pose_error(z, goal), pose_error(z1, goal)
        value_ok += bool(e1 @ (Q * e1) <= e0 @ (Q * e0) + TOLERANCE)
    n = len(states)
    return CostDecrease(samples=n, cost_decrease_fraction=cost_ok / n, goal_distance_decrease_fraction=value_ok / n)


@dc.dataclass(frozen=True, kw_only=True)
class Rollout:
    """A closed-loop run from a sampled start (``rollout_min_h``)."""

    start: tuple[float, float, float]  # [m, m, rad]
    min_h: float | None  # [m^2] over the run; None without obstacles
    fallback_steps: int
    blind_steps: int
    kernel: str = UNDECIDED  # where the start lies against the kernel (``kernel_class``), as verify classes it

    @property
    def violation(self) -> bool:
        """The run entered a keep-out circle."""
        return self.min_h is not None and self.min_h < 0


def rollout_min_h(scenario: Scenario, start: np.ndarray, duration_s: float) -> Rollout:
    """A closed-loop run of the Diagram from ``start`` (3,) for ``duration_s`` [s]: its min h, fallbacks and blind
    steps."""
    from drake_mpccbf.simulation import simulate

    run = dc.replace(
        scenario,
        start=dc.replace(scenario.start, x=float(start[0]), y=float(start[1]), theta=float(start[2])),
        time_limit_s=duration_s,
    )
    summary = simulate(run).summary
    return Rollout(
        start=tuple(float(v) for v in start),
        min_h=summary.min_h,
        fallback_steps=summary.fallback_steps,
        blind_steps=summary.blind_steps,
    )


def _one_step_chunk(args: tuple[str, np.ndarray, np.ndarray | None]) -> list[OneStepResult]:
    text, states, hidden = args
    return check_one_step(parse_scenario(text), states, hidden=hidden)


def _cost_chunk(args: tuple[str, np.ndarray]) -> CostDecrease:
    text, states = args
    return check_cost_decrease(parse_scenario(text), states)


def _rollout_chunk(args: tuple[str, np.ndarray, float]) -> list[Rollout]:
    text, starts, duration = args
    scenario = parse_scenario(text)
    return [rollout_min_h(scenario, start, duration) for start in starts]


def verify_configuration(
    name: str,
    overrides: list[str],
    *,
    samples: int,
    rollouts: int,
    rollout_s: float,
    seed: int,
    workers: int,
    progress: bool = True,
    stability_samples: int = 0,
    certificate: Certificate | None = None,
) -> InvarianceReport:
    """The one-step and closed-loop checks of one scenario (obstacle configuration).

    Args:
        name: a shipped scenario name or a YAML path.
        overrides: KEY=VALUE on it.
        samples: one-step samples.
        rollouts: closed-loop rollouts from sampled safe starts.
        rollout_s: [s] each rollout's duration.
        seed: of the samples.
        workers: local processes.
        progress: show progress bars.
        stability_samples: samples of the cost-decrease check away from obstacles (0: none).
        certificate: the kernel tables' certificate (``verification.certificate.certify``), whose counts the
          report carries; None: not certified in this run.
    """
    scenario = load_scenario(name, overrides=overrides)
    text = dump_scenario(scenario)
    rng = np.random.default_rng(seed)
    states, near = sample_safe_states(rng, samples, scenario)
    starts, _ = sample_safe_states(rng, rollouts, scenario)
    turtlebot3 = scenario.plant.model == "turtlebot3"
    hidden = sample_hidden_states(rng, samples, scenario) if turtlebot3 else None
    tables = find_tables(spec_for(scenario.robot, scenario.controller.dt))
    truth = true_obstacles(scenario.obstacles, 0.0)
    start_classes = [kernel_class(tables, s, truth, keep_out_radii(truth, scenario.controller, 0.0))[0] for s in starts]
    chunks = max(1, min(64, samples // 50))
    one_step: list[OneStepResult] = []
    closed: list[Rollout] = []
    oracle: list[Rollout] = []  # with the LiDAR: the same rollouts with oracle perception
    with ProcessPoolExecutor(workers) as pool:
        parts = np.array_split(np.arange(samples), chunks)
        jobs = [(text, states[part], None if hidden is None else hidden[part]) for part in parts]
        for part in _progress(pool.map(_one_step_chunk, jobs), len(jobs), f"{name}: one-step", progress):
            one_step.extend(part)
        stability = None
        if stability_samples:
            w = scenario.workspace
            clear_states = np.column_stack(
                [
                    rng.uniform(w.x_min, w.x_max, stability_samples),
                    rng.uniform(w.y_min, w.y_max, stability_samples),
                    rng.uniform(-np.pi, np.pi, stability_samples),
                ]
            )
            jobs = [(text, part) for part in np.array_split(clear_states, 2 * workers)]
            parts = list(_progress(pool.map(_cost_chunk, jobs), len(jobs), f"{name}: cost decrease", progress))
            n = sum(p.samples for p in parts)
            stability = CostDecrease(
                samples=n,
                cost_decrease_fraction=sum(p.cost_decrease_fraction * p.samples for p in parts) / n,
                goal_distance_decrease_fraction=sum(p.goal_distance_decrease_fraction * p.samples for p in parts) / n,
            )
        runs = [(text, closed, "rollouts")]
        if scenario.perception == "lidar":  # the same starts with oracle perception: the kernel's own claim
            runs.append((dump_scenario(dc.replace(scenario, perception="oracle")), oracle, "oracle rollouts"))
        for run_text, results, label in runs if rollouts else []:
            jobs = [(run_text, part, rollout_s) for part in np.array_split(starts, min(rollouts, 4 * workers))]
            for part in _progress(pool.map(_rollout_chunk, jobs), len(jobs), f"{name}: {label}", progress):
                results.extend(part)
            results[:] = [dc.replace(r, kernel=where) for r, where in zip(results, start_classes, strict=True)]
    feasible = [r for r in one_step if r.mode != Mode.FALLBACK]
    violations = sum(r.any_violation for r in one_step)  # of (19) on h, and with the viability barrier on V
    closed_violations = sum(r.violation for r in closed)
    worst = sorted(one_step, key=lambda r: (not r.any_violation, r.margin))[:COUNTEREXAMPLES_KEPT]
    return InvarianceReport(
        scenario=name,
        overrides=tuple(overrides),
        seed=seed,
        # Both the one-step check and the rollouts run the scenario's plant (drake_mpccbf.robot.plant).
        plant=PlantReport(
            robot_profile=scenario.robot_profile,
            mismatch_study=scenario.mismatch_study,
            one_step=scenario.plant.model,
            rollouts=scenario.plant.model,
            hidden_state=(
                "sampled: the previous command (in flight, and the motors' goals) and the velocity now, each "
                "uniform over the controller's input set, and the firmware loop's phase; a controller with a "
                "response model is told them; the condition is checked from the command's arrival by its model "
                f"({scenario.controller.response.latency_s} s) to one dt later, on the plant's own poses"
            )
            if turtlebot3
            else "none (eq. 1)",
            controller_response=scenario.controller.response,
        ),
        samples=len(one_step),
        near_boundary_samples=int(near.sum()),
        feasible=len(feasible),
        fallbacks=len(one_step) - len(feasible),
        violations=int(violations),
        violations_when_feasible=int(sum(r.any_violation for r in feasible)),
        distance_violations=int(sum(r.violation for r in one_step)),  # of (19) on h alone
        violation_upper_bound_95=clopper_pearson_upper(int(violations), len(one_step)),
        min_margin=float(min(r.margin for r in one_step)),
        closed_loop=ClosedLoopReport(
            rollouts=len(closed),
            duration_s=rollout_s,
            violations=int(closed_violations),
            violation_upper_bound_95=clopper_pearson_upper(int(closed_violations), len(closed)) if closed else None,
            min_h=min((r.min_h for r in closed if r.min_h is not None), default=None),
            fallback_steps=int(sum(r.fallback_steps for r in closed)),
            blind_steps=int(sum(r.blind_steps for r in closed)),
        ),
        stability=stability,
        kernel=_kernel_report(tables, one_step, closed, oracle, scenario, certificate),
        worst=tuple(worst),
    )


def _kernel_report(
    tables,
    one_step: list[OneStepResult],
    closed: list[Rollout],
    oracle: list[Rollout],
    scenario: Scenario,
    certificate: Certificate | None,
) -> KernelReport | KernelUnavailable:
    """The samples and violations by cause: one-step infeasible or not, inside, outside or undecided."""
    if tables is None:
        spec = spec_for(scenario.robot, scenario.controller.dt)
        return KernelUnavailable(
            f"no kernel tables for inputs {spec.input_vertices}, dt {spec.dt} s: build them with "
            "`drake-mpccbf kernels --scenario ...`"
        )

    def by_class(counted) -> KernelCounts:
        inside, outside, undecided = (
            sum(counted(r, where) for r in one_step) for where in (INSIDE, OUTSIDE, UNDECIDED)
        )
        return KernelCounts(inside=inside, outside=outside, undecided=undecided)

    def violations(infeasible: bool) -> KernelCounts:
        return by_class(lambda r, where: r.any_violation and r.kernel == where and r.infeasible == infeasible)

    by_cause = ViolationsByCause(infeasible=violations(True), feasible=violations(False))

    def started_inside(rollouts: list[Rollout]) -> RolloutsByKernel:
        inside = [r for r in rollouts if r.kernel == INSIDE]
        return RolloutsByKernel(
            rollouts=len(rollouts),
            started_inside=len(inside),
            violations_started_inside=sum(r.violation for r in inside),
            violations=sum(r.violation for r in rollouts),
        )

    viability = scenario.controller.barrier == "viability"
    counts = None
    if certificate is not None and certificate.key == tables.spec.key():
        counts = {
            "cells": sum(t.cells for t in certificate.tables),
            "proven": sum(t.proven for t in certificate.tables),
            "unproven": certificate.unproven_count,
            "proven_fraction": certificate.proven_fraction,
        }
    return KernelReport(
        tables_key=tables.spec.key(),
        certificate=counts,
        samples=by_class(lambda r, where: r.kernel == where),
        undecided_fraction=sum(r.kernel == UNDECIDED for r in one_step) / max(len(one_step), 1),
        one_step_infeasible_samples=sum(r.infeasible for r in one_step),
        viability_infeasible_samples=sum(r.viability_infeasible for r in one_step) if viability else None,
        violations=by_cause,
        violations_inside_kernel=sum(r.any_violation and r.kernel == INSIDE for r in one_step),
        inside_then_outside=sum(r.kernel == INSIDE and r.kernel_next == OUTSIDE for r in one_step),
        inside_then_not_inside=sum(r.kernel == INSIDE and r.kernel_next != INSIDE for r in one_step),
        unexplained_violations=by_cause.feasible.inside + by_cause.feasible.undecided,
        viability_condition_violations=sum(r.v_violation for r in one_step) if viability else None,
        rollouts_lidar=started_inside(closed) if scenario.perception == "lidar" else None,
        rollouts_oracle=started_inside(oracle if scenario.perception == "lidar" else closed),
    )


def _progress(iterable, total: int, label: str, enabled: bool):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=label, unit="chunk")


def write_invariance_report(reports: list[InvarianceReport], out_dir: Path | str) -> Path:
    """invariance.json (each configuration's report, by scenario) and counterexamples.json (each worst case
    replayable) in out_dir, strict JSON (NaN and infinities as null)."""
    from drake_mpccbf.runs.folder import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "invariance.json", {report.scenario: report.to_json() for report in reports})
    write_json(out / "counterexamples.json", [entry for report in reports for entry in report.counterexamples()])
    return out


class CounterexampleError(ValueError):
    """A counterexamples file, or an entry of one, that cannot be replayed; the message says why."""


def read_counterexamples(path: Path | str) -> list[dict]:
    """The entries of a counterexamples.json written by verify, each checked with ``check_counterexample``.

    Raises CounterexampleError when the file cannot be read, is not JSON, is not a non-empty list, or an
    entry is malformed.
    """
    if not str(path).strip():
        raise CounterexampleError(f"{str(path)!r}: no file given")
    try:
        text = Path(path).read_text()
    except FileNotFoundError as error:
        raise CounterexampleError(f"{str(path)!r} not found") from error
    except (OSError, UnicodeDecodeError, ValueError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else str(error)
        raise CounterexampleError(f"{str(path)!r} cannot be read as text: {reason}") from error
    if not text.strip():
        raise CounterexampleError(f"{str(path)!r} is empty (no counterexamples)")
    try:
        entries = json.loads(text)
    except ValueError as error:
        raise CounterexampleError(f"{str(path)!r} is not valid JSON: {error}") from error
    if not isinstance(entries, list):
        raise CounterexampleError(f"{str(path)!r} must hold a list of counterexamples, got {type(entries).__name__}")
    if not entries:
        raise CounterexampleError(f"{str(path)!r} holds no counterexamples (an empty list)")
    for index, entry in enumerate(entries):
        check_counterexample(entry, where=f"{str(path)!r} entry {index}")
    return entries


def check_counterexample(counterexample: object, *, where: str = "counterexample") -> None:
    """Raise CounterexampleError unless ``counterexample`` has what ``replay`` needs: ``scenario`` (a name or
    path), ``overrides`` (a list of strings) and ``state`` ([x, y, theta], finite numbers)."""
    if not isinstance(counterexample, dict):
        raise CounterexampleError(f"{where} must be a mapping, got {type(counterexample).__name__}")
    missing = [key for key in ("scenario", "overrides", "state") if key not in counterexample]
    if missing:
        raise CounterexampleError(f"{where}: key {', '.join(repr(k) for k in missing)} missing")
    scenario, overrides, state = counterexample["scenario"], counterexample["overrides"], counterexample["state"]
    if not isinstance(scenario, str) or not scenario:
        raise CounterexampleError(f"{where}: key 'scenario' must be a scenario name or path, got {scenario!r}")
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise CounterexampleError(f"{where}: key 'overrides' must be a list of strings, got {overrides!r}")
    if not isinstance(state, list) or len(state) != 3 or not all(_finite_number(v) for v in state):
        raise CounterexampleError(f"{where}: key 'state' must be [x, y, theta] (3 finite numbers), got {state!r}")


def _finite_number(value) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return bool(np.isfinite(float(value)))
    except OverflowError:  # an int beyond float's range
        return False


def replay(counterexample: dict) -> OneStepResult:
    """Re-run the one-step check of a saved counterexample (see ``check_counterexample`` for its keys)."""
    check_counterexample(counterexample)
    scenario = load_scenario(counterexample["scenario"], overrides=counterexample["overrides"])
    hidden = counterexample.get("hidden") or None
    if scenario.plant.model == "turtlebot3" and (
        not isinstance(hidden, list) or len(hidden) != 5 or not all(_finite_number(v) for v in hidden)
    ):
        raise CounterexampleError(f"a turtlebot3 counterexample needs key 'hidden' (5 finite numbers), got {hidden!r}")
    hidden = None if hidden is None else np.array([hidden], dtype=float)
    return check_one_step(scenario, np.array([counterexample["state"]], dtype=float), hidden=hidden)[0]
