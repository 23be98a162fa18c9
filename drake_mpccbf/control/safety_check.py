"""The one-step safety check every command passes, and the safe fallback, judged in one ``SafetyContext``.

No command leaves the controller unchecked: the command u for pose z is
propagated one step with the plant model (with ``controller.response``, from
where the robot will be when u arrives, through its lag) and must satisfy the discrete CBF
condition (19) against every obstacle, taken where it is now and where it is
predicted one step later. When the MPC's command fails (or the solver does),
candidates are tried in order: the shifted previous plan, braking, then a grid
over the input box, nearest the reference input first. If none passes, the
candidate that, held for ``ESCAPE_STEPS`` steps, gets least deep into the
keep-out circles (deepest -h, summed over obstacles; ties broken by the total
one-step DCBF violation) is sent and flagged unsafe. Looking ahead matters:
the command that loses least in one step can keep turning the robot into the
path of an obstacle it could still outrun (tests/test_safety_check.py). Summing
over obstacles matters too: maximising only the worst margin would let one
obstacle that cannot be satisfied (a spurious track around the robot, say)
push the robot into another.

With ``controller.barrier: viability`` (``kernel`` given) the barrier is the
viability kernel's proven V [m] (``viability.kernel.proven_values``) instead of
h = ||p - c||^2 - R^2 [m^2]: the same check (19) on V, decaying from the smaller of
the proven and the smooth V now (``viability.kernel.decay_from``: the proven V falls
in cell steps where the MPC's smooth V falls gradually), and when nothing passes
the kernel's escape policy (``kernel_escape``). With one obstacle and eq. (1)
both keep V >= 0 for good: some command of the kernel's grid never lowers V
(docs/design/viability.md), so (19) on V, with any gamma, always has a command
that meets it inside the kernel, and the escape sends one. A
controller that keeps the distance rows beside V's (the MPC-CBF) checks (19)
on h as well (``also_distance``): its command then keeps both promises, the
distance barrier's and the kernel's, wherever some candidate can.

What every judgement of one control step shares (the obstacles and their keep-out radii, the time and pose
judged, the step, gamma, the input set, the barrier, the response and the model error) is one
``SafetyContext``, made once per step; the judgements are its methods.
"""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np

from drake_mpccbf.barriers import dcbf_residual, keep_out_barrier, robust_dcbf_margin
from drake_mpccbf.config.schema import Workspace
from drake_mpccbf.controller_values import FallbackSource
from drake_mpccbf.port_values import ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import CommandResponse, ModelError
from drake_mpccbf.viability.kernel import KernelTables, decay_start, escape_scores, proven_values

DCBF_TOLERANCE = 1e-6  # [m^2]; absorbs the solver's constraint tolerance
_GRID_V = 5  # fallback grid size along v
_GRID_OMEGA = 9  # fallback grid size along omega
ESCAPE_STEPS = 10  # how far ahead a least-unsafe candidate is judged: 1 s at dt = 0.1 s


def lookahead_point(z: np.ndarray, lookahead: float) -> np.ndarray:
    """p + l [cos th, sin th] for poses (..., 3) -> (..., 2) [m]; the robot centre for l = 0."""
    z = np.asarray(z, dtype=float)
    return z[..., :2] + lookahead * np.stack([np.cos(z[..., 2]), np.sin(z[..., 2])], axis=-1)


def held_command_poses(
    z: np.ndarray, commands: np.ndarray, dt: float, steps: int, *, response: CommandResponse | None = None
) -> np.ndarray:
    """The poses (steps + 1, C, 3) while each command (C, 2) is held from pose z (3,), every dt [s]. With
    ``response`` (the robot's velocity as the command takes over, and its lag) the pose follows the mean
    velocity the lag lets through (drake_mpccbf.robot.model); without it, the command at once: eq. (1)."""
    states = np.broadcast_to(np.asarray(z, dtype=float), (len(commands), 3))
    poses = [states]
    for _ in range(steps):
        applied = commands
        if response is not None:
            applied, response = response.step(commands, dt)
        states = unicycle_step(states, applied, dt)
        poses.append(states)
    return np.array(poses)


def worst_margin(margins: np.ndarray) -> np.ndarray:
    """Worst case over obstacles of (C, M) margins -> (C,); +inf with no obstacle."""
    return margins.min(axis=1, initial=np.inf)


@dc.dataclass(frozen=True)
class OneStepCheck:
    """The one-step check (19) of candidate commands.

    Attributes:
      barrier: the barrier now and one step later, shape (2, C, M) [m^2 on h; m on V].
      residuals: (19)'s residual per command and obstacle, shape (C, M) [m^2; m on V].
      passes: whether each command passes, shape (C,): every residual >= -``DCBF_TOLERANCE``, and with
        ``also_distance`` (19) on h as well.
      passes_barrier: whether it passes on the barrier alone, shape (C,).
    """

    barrier: np.ndarray
    residuals: np.ndarray
    passes: np.ndarray
    passes_barrier: np.ndarray

    @property
    def margins(self) -> np.ndarray:
        """The worst residual of each command, shape (C,)."""
        return worst_margin(self.residuals)


@dc.dataclass(frozen=True)
class FallbackChoice:
    """The command chosen when the MPC's own command cannot be sent."""

    command: np.ndarray  # (2,) [m/s, rad/s]
    source: FallbackSource  # SHIFTED_PLAN, BRAKE, GRID, LEAST_UNSAFE, (viability) KERNEL_ESCAPE; blind: below
    margin: float  # worst DCBF residual of the command [m^2; m on V]


@dc.dataclass(frozen=True, kw_only=True)
class SafetyContext:
    """What every safety judgement of one control step shares, with the judgements as methods.

    ``SafePolicy`` makes one per step, for the pose and time its command takes over; ``verify`` makes one of the
    ground truth.

    Attributes:
      obstacles: the obstacles judged against, predicted at constant velocity from their stamp.
      radii: their keep-out radii, shape (M,) [m].
      t: the time of the pose judged [s]: when the command takes over.
      dt: the step [s].
      gamma: the decay rate of the discrete CBF condition (19).
      limits: the input set.
      lookahead: the distance barrier is taken l [m] ahead of the robot's centre, with radius r + l (the
        CBF-QP baseline's barrier; it implies h >= 0 at the centre); 0: at the centre.
      kernel: the viability kernel's tables: the barrier is V [m] instead of h [m^2]; None: h.
      also_distance: with ``kernel``, a command passes only if (19) holds on h as well (a controller that keeps
        h's rows beside V's).
      response: the robot's velocity as the command takes over, and its lag (None: eq. (1), the command at
        once); the poses judged follow it (``held_command_poses``).
      error_of: the model's misses for candidate commands (C, 2) (``ErrorModel.bounds``), within which (19)
        must hold for every pose; None: the model is exact.
    """

    obstacles: ObstacleList
    radii: np.ndarray
    t: float
    dt: float
    gamma: float
    limits: RobotLimits
    lookahead: float = 0.0
    kernel: KernelTables | None = None
    also_distance: bool = False
    response: CommandResponse | None = None
    error_of: typing.Callable[[np.ndarray], ModelError] | None = None

    def __post_init__(self) -> None:
        radii = np.asarray(self.radii, dtype=float)
        if radii.shape != (len(self.obstacles),):
            raise ValueError(f"SafetyContext.radii has shape {radii.shape} for {len(self.obstacles)} obstacles")
        object.__setattr__(self, "radii", radii)

    def nearest(self, z: np.ndarray, count: int) -> SafetyContext:
        """This context with only the ``count`` obstacles whose keep-out circles are nearest pose z.

        Args:
          z: the pose, shape (3,) (its position counts).
          count: how many obstacles to keep.

        Returns:
          The context, its obstacles and radii nearest first.
        """
        slots = self.obstacles.nearest(z, self.radii, count)
        kept = dc.replace(self.obstacles, obstacles=tuple(self.obstacles.obstacles[i] for i in slots))
        return dc.replace(self, obstacles=kept, radii=self.radii[slots])

    def check(self, z: np.ndarray, commands: np.ndarray) -> OneStepCheck:
        """Check (19) for each command at pose z: on h, or with ``kernel`` on V, and with ``kernel`` and
        ``also_distance`` on h too. With ``error_of`` the residuals are what is left after the margins the model's
        misses for these commands ask (``_robust_margins``): (19) for every pose the model may miss.

        Args:
          z: the pose when the commands take over, shape (3,).
          commands: the candidate commands [v, omega], shape (C, 2) [m/s, rad/s].

        Returns:
          The barrier, residuals and verdicts per command.
        """
        # once, for V, h and the bound alike
        poses = held_command_poses(z, commands, self.dt, 1, response=self.response)
        centres = self.obstacles.predicted_centres(np.array([self.t, self.t + self.dt]))
        error = None if self.error_of is None else self.error_of(commands)
        barrier, residuals = self._one_step(poses, centres, error, self.kernel)
        passes_barrier = worst_margin(residuals) >= -DCBF_TOLERANCE
        passes = passes_barrier
        if self.kernel is not None and self.also_distance:
            _, on_h = self._one_step(poses, centres, error, None)
            passes = passes_barrier & (worst_margin(on_h) >= -DCBF_TOLERANCE)
        return OneStepCheck(barrier, residuals, passes, passes_barrier)

    def barriers_held(self, z: np.ndarray, commands: np.ndarray, *, steps: int) -> np.ndarray:
        """The distance barrier h against each obstacle while each command is held from pose z, the obstacles
        predicted at each step; taken at the look-ahead point with radius r + l (``lookahead``), the kernel's V
        aside.

        Args:
          z: the pose at ``t``, shape (3,).
          commands: the commands held, shape (C, 2) [m/s, rad/s].
          steps: how many steps of dt they are held.

        Returns:
          h [m^2], shape (steps + 1, C, M): row k after k steps.
        """
        poses = held_command_poses(z, commands, self.dt, steps, response=self.response)
        centres = self.obstacles.predicted_centres(self.t + self.dt * np.arange(steps + 1))  # (steps + 1, M, 2)
        return self._barriers(poses, centres, None)

    def escape_penetration(self, z: np.ndarray, commands: np.ndarray, *, steps: int = ESCAPE_STEPS) -> np.ndarray:
        """How deep each command, held from pose z, gets into the keep-out circles.

        Args:
          z: the pose at ``t``, shape (3,).
          commands: the commands held, shape (C, 2) [m/s, rad/s].
          steps: how many steps of dt they are held.

        Returns:
          The deepest -h over the steps, at least 0, summed over obstacles, shape (C,) [m^2].
        """
        h = self.barriers_held(z, commands, steps=steps)
        return np.maximum(-h[1:], 0.0).max(axis=0).sum(axis=1)

    def fallback(
        self, z: np.ndarray, *, shifted_plan: np.ndarray | None, reference_input: np.ndarray
    ) -> FallbackChoice:
        """The first safe command at pose z among the candidates (see the module docstring); with ``kernel``
        and ``also_distance``, safe means (19) holds on V and on h.

        Args:
          z: the pose at ``t``, shape (3,).
          shifted_plan: the shifted previous plan's first input, shape (2,), the first candidate (None: no plan).
          reference_input: the planner's input, shape (2,): the grid is tried nearest it first.

        Returns:
          The command, where it came from and its worst residual.
        """
        limits = self.limits
        named = [(FallbackSource.BRAKE, np.zeros(2))]
        if shifted_plan is not None:
            named.insert(0, (FallbackSource.SHIFTED_PLAN, limits.clip(shifted_plan)))
        grid = input_grid(limits)
        scale = np.array([limits.v_max, limits.omega_max])
        grid = grid[np.argsort(np.linalg.norm((grid - reference_input) / scale, axis=1), kind="stable")]
        commands = np.vstack([u for _, u in named] + [grid])
        sources = [name for name, _ in named] + [FallbackSource.GRID] * len(grid)
        check = self.check(z, commands)
        margins = check.margins
        safe = np.flatnonzero(check.passes)
        if len(safe):
            i = int(safe[0])
            return FallbackChoice(commands[i], sources[i], float(margins[i]))
        if self.kernel is not None:
            return self.kernel_escape(z)
        depth = self.escape_penetration(z, commands)
        violation = np.sum(np.maximum(-check.residuals, 0.0), axis=1)
        i = int(np.lexsort((violation, depth))[0])
        return FallbackChoice(commands[i], FallbackSource.LEAST_UNSAFE, float(margins[i]))

    def kernel_escape(self, z: np.ndarray) -> FallbackChoice:
        """The viability kernel's escape policy at pose z: among the kernel's own commands, the one whose next
        pose (as ``check`` predicts it: ``response``) scores best (``viability.kernel.escape_scores``: one
        continuation for every obstacle). With one obstacle the score is the proven V one step later, and with
        eq. (1) the command sent never lowers it (the kernel's witness is among the commands).

        Args:
          z: the pose at ``t``, shape (3,).

        Returns:
          The command, ``KERNEL_ESCAPE``, and its worst one-step residual.
        """
        commands = self.kernel.commands
        firsts = held_command_poses(z, commands, self.dt, 1, response=self.response)[1]
        centres = self.obstacles.predicted_centres(np.array([self.t + self.dt]))[0]
        scores = escape_scores(self.kernel, firsts, centres, self.obstacles.velocities(), self.radii)
        i = int(np.argmax(scores))
        return FallbackChoice(
            commands[i], FallbackSource.KERNEL_ESCAPE, float(self.check(z, commands[i : i + 1]).margins[0])
        )

    def blind_command(
        self,
        z: np.ndarray,
        *,
        steps: int,
        plan_s: float,
        workspace: Workspace | None,
        radii_at: typing.Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> FallbackChoice:
        """What a robot that cannot trust its sensor sends: stand still, unless its last view (``obstacles``)
        says that is unsafe.

        Space the sensor no longer sees is unknown, so standing still is the one command whose safety does not
        depend on it. Only when the last view (its obstacles predicted ``steps`` steps of dt ahead; 0: never) has
        an obstacle reaching the stopped robot's keep-out does the robot move (``BLIND_ESCAPE``; else
        ``STAND_STILL``). The candidates: each grid command held, and a turn in place to one of
        ``_HARBOUR_HEADINGS`` headings followed by driving straight (the turns let the robot step off a mover's
        path sideways, which no command held for long does). With a workspace a candidate whose first step leaves
        it is dropped, and the others are judged as stopping where they would leave it: a blind robot does not
        flee into space nobody said was free. They are judged every dt over the ``steps`` steps, then every
        ``_PLAN_SAMPLE_S`` up to ``plan_s``, on exact arcs of eq. (1) (``response`` aside). The one sent keeps
        the largest clearance from the obstacles' predicted mean paths over all of that (keep-out radii as at
        ``t``, to the centimetre), then enters a grown keep-out circle last within the ``steps``, then has the
        least penetration summed over them (once inside, every path's deepest point is now), then moves least.
        The grown keep-out says when to move; the mean paths say where to: off a mover's path rather than back
        along it into a corner it also reaches, and never across it to be behind it later.

        Args:
          z: the pose at ``t``, shape (3,).
          steps: the trigger horizon, in steps of dt (0: never move).
          plan_s: how far ahead the escapes are ranked [s] (0: the ``steps`` only).
          workspace: the box the robot must stay in (None: anywhere).
          radii_at: the keep-out radii (T, M) [m] at times (T,) [s]: the last view's keep-out grown with its age
            (``ObstacleList.keep_out_radii``), so an obstacle that may have drifted from where it was last seen
            counts as coming; None: ``radii`` at every time.

        Returns:
          The command, ``STAND_STILL`` or ``BLIND_ESCAPE``, and its one-step residual with gamma 1 [m^2].
        """
        keep_out = self._radii_held if radii_at is None else radii_at
        last_view, t, dt, limits = self.obstacles, self.t, self.dt, self.limits
        # (K + 1, 1, 3), braking
        stay = held_command_poses(z, np.zeros((1, 2)), dt, max(steps, 1), response=self.response)
        times = t + dt * np.arange(len(stay))
        h_stay = _distance_barriers(stay[..., :2], last_view.predicted_centres(times), keep_out(times))
        standing = FallbackChoice(
            np.zeros(2), FallbackSource.STAND_STILL, float(worst_margin(dcbf_residual(h_stay[0], h_stay[1], 1.0))[0])
        )
        if np.maximum(-h_stay[1 : steps + 1], 0.0).sum() <= 0:
            return standing
        held = input_grid(limits)
        rate, speed = _turn_rate_and_speed(limits)
        headings, turns = _harbour_headings(z)
        firsts = np.vstack([np.zeros(2), held, _turn_commands(turns, rate, speed, dt)])
        leads = np.unique(
            np.r_[dt * np.arange(1, max(steps, 1) + 1), np.arange(_PLAN_SAMPLE_S, plan_s + 1e-9, _PLAN_SAMPLE_S)]
        )
        at_rest = np.broadcast_to(stay[-1], (len(leads), 1, 3))  # standing still is judged at rest
        poses = np.concatenate(
            [at_rest, _arc_poses(z, held, leads), _turn_then_drive(z, headings, turns, rate, speed, leads)], axis=1
        )  # (T, C, 3)
        allowed = np.ones(len(firsts), dtype=bool)
        if workspace is not None:
            first_step = unicycle_step(np.broadcast_to(z, firsts.shape[:1] + (3,)), firsts, dt)  # eq. (1), the plant
            allowed = _inside(first_step, workspace)
            allowed[0] = True
            poses = _stopped_at_the_edge(np.concatenate([np.broadcast_to(z, (1, len(firsts), 3)), poses]), workspace)
            poses = poses[1:]
        centres, radii = last_view.predicted_centres(t + leads), keep_out(t + leads)
        h = _distance_barriers(poses[..., :2], centres, radii)  # (T, C, M), the grown keep-out
        soon = leads <= steps * dt + 1e-9
        entered = (h[soon] < 0).any(axis=2)
        entry = np.where(entered.any(axis=0), np.argmax(entered, axis=0), soon.sum())  # first sample inside, per C
        penetration = np.maximum(-h[soon], 0.0).sum(axis=(0, 2))
        gap = np.linalg.norm(poses[:, :, None, :2] - centres[:, None], axis=-1) - keep_out(np.array([t]))[0]
        clearance = np.round(gap.min(axis=(0, 2)), 2)  # from the mean paths, to the centimetre: ties go to less travel
        clearance[~allowed] = -np.inf
        travel = np.linalg.norm(poses[-1, :, :2] - z[:2], axis=1)
        i = int(np.lexsort((travel, penetration, -entry, -clearance))[0])
        if i == 0:
            return standing
        one_step = _arc_poses(z, firsts[i : i + 1], leads[:1])  # the command sent, one step on: not stopped at an edge
        h_one = _distance_barriers(one_step[..., :2], centres[:1], radii[:1])
        margin = float(worst_margin(dcbf_residual(h_stay[0], h_one[0], 1.0))[0])
        return FallbackChoice(firsts[i], FallbackSource.BLIND_ESCAPE, margin)

    def _radii_held(self, times: np.ndarray) -> np.ndarray:
        """``radii`` at each of the times (T,) [s]: (T, M) [m]."""
        return np.broadcast_to(self.radii, (len(times), len(self.obstacles)))

    def _barriers(self, poses: np.ndarray, centres: np.ndarray, kernel: KernelTables | None) -> np.ndarray:
        """The barrier (K + 1, C, M) of the poses (K + 1, C, 3) against the centres (K + 1, M, 2) then: h at the
        barrier's point (``lookahead``) [m^2], or with ``kernel`` V [m]."""
        velocities = self.obstacles.velocities()

        def barrier(states: np.ndarray, k: int) -> np.ndarray:
            if kernel is not None:
                return proven_values(kernel, states, centres[k], velocities, self.radii)
            point = lookahead_point(states, self.lookahead)[:, None]
            return keep_out_barrier(point, centres[k][None], self.radii + self.lookahead)

        shape = (poses.shape[1], len(self.obstacles))
        h = [np.broadcast_to(barrier(poses[0][:1], 0), shape)]  # every candidate starts at the one pose z
        h.extend(barrier(poses[k], k) for k in range(1, len(poses)))
        return np.array(h)

    def _robust_margins(
        self, poses: np.ndarray, centres: np.ndarray, error: ModelError, kernel: KernelTables | None
    ) -> np.ndarray:
        """What each command's (19) residual (C, M) must exceed for it to hold for every pose the model may miss
        by ``error`` (one bound per command, ``ErrorModel.bounds``) [m^2; m on V], for the poses (2, C, 3) now
        and one step later and the centres (2, M, 2) then: ``barriers.robust_dcbf_margin`` at the barrier's
        point (the look-ahead point misses by l times the heading's miss more), or with ``kernel`` V's spread."""
        shape = (poses.shape[1], centres.shape[1])
        if kernel is not None:  # per obstacle, its table's slopes
            slopes = kernel.slopes_for(self.obstacles.velocities())
            columns = [np.asarray(error.viability_margin(tuple(s), self.gamma), dtype=float) for s in slopes]
            margins = np.zeros(shape)
            for m, column in enumerate(columns):
                margins[:, m] = column.reshape(-1) if column.ndim else column
            return margins
        now, later = (lookahead_point(poses[k], self.lookahead)[:, None] for k in (0, 1))  # (C, 1, 2)
        arrival, step = (np.reshape(miss, (-1, 1)) for miss in error.at_lookahead(self.lookahead))
        return robust_dcbf_margin(
            np.linalg.norm(now - centres[0][None], axis=-1),
            np.linalg.norm((later - now) - (centres[1] - centres[0])[None], axis=-1),
            np.linalg.norm(later - centres[1][None], axis=-1),
            self.gamma,
            arrival_error=arrival,
            step_error=step,
        )

    def _one_step(
        self, poses: np.ndarray, centres: np.ndarray, error: ModelError | None, kernel: KernelTables | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The barrier (2, C, M) and (19)'s residual (C, M), less ``_robust_margins`` with ``error``, for the
        poses (2, C, 3) and centres (2, M, 2) now and one step later; on h, or with ``kernel`` on the proven V,
        decaying from ``kernel.decay_start``: the smaller of the proven and the smooth V now."""
        barrier = self._barriers(poses, centres, kernel)
        now = barrier[0]
        if kernel is not None:  # every candidate starts at the one pose
            now = decay_start(kernel, now, poses[0][0], centres[0], self.obstacles.velocities(), self.radii)
        residual = dcbf_residual(now, barrier[1], self.gamma)
        if error is not None:
            residual = residual - self._robust_margins(poses, centres, error, kernel)
        return barrier, residual


def input_grid(limits: RobotLimits) -> np.ndarray:
    """The fallback's candidate commands: a grid over the input box, shape (C, 2) [m/s, rad/s]; with a wheel
    limit, the points of a grid twice as fine over the input set's bounding box that are in the set, and its
    vertices (the diamond fills half its box)."""
    if not len(limits.wheel_rows()[1]):
        v, omega = np.meshgrid(
            np.linspace(-limits.v_max, limits.v_max, _GRID_V),
            np.linspace(-limits.omega_max, limits.omega_max, _GRID_OMEGA),
        )
        return np.column_stack([v.ravel(), omega.ravel()])
    vertices = limits.input_vertices()
    (v_lo, omega_lo), (v_hi, omega_hi) = vertices.min(axis=0), vertices.max(axis=0)
    v, omega = np.meshgrid(
        np.linspace(v_lo, v_hi, 2 * _GRID_V - 1), np.linspace(omega_lo, omega_hi, 2 * _GRID_OMEGA - 1)
    )
    grid = np.column_stack([v.ravel(), omega.ravel()])
    grid = grid[limits.contains(grid)]
    new = ~np.any(np.all(np.abs(vertices[:, None] - grid[None]) < 1e-12, axis=2), axis=1)  # vertices off the grid
    return np.vstack([grid, vertices[new]])


_HARBOUR_HEADINGS = 16  # turn-then-drive escapes of a blind robot: this many headings around the turn
_PLAN_SAMPLE_S = 0.5  # [s] a blind robot's escapes are judged this often beyond the trigger horizon


def _distance_barriers(positions: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """h = ||p - c||^2 - R^2 [m^2] of positions (T, C, 2) against centres (T, M, 2) with radii (T, M): (T, C, M)."""
    offset = positions[:, :, None, :] - centres[:, None, :, :]
    return np.einsum("tcmi,tcmi->tcm", offset, offset) - np.asarray(radii)[:, None, :] ** 2


def _arc_poses(z: np.ndarray, commands: np.ndarray, leads: np.ndarray) -> np.ndarray:
    """Poses (T, C, 3) of each command (C, 2) held from z (3,) for each lead (T,) [s], on exact arcs of eq. (1)."""
    v, omega = commands[None, :, 0], commands[None, :, 1]
    tau = leads[:, None]
    theta = z[2] + omega * tau
    turning = np.abs(omega) > 1e-9
    safe = np.where(turning, omega, 1.0)
    x = np.where(turning, z[0] + v / safe * (np.sin(theta) - np.sin(z[2])), z[0] + v * tau * np.cos(z[2]))
    y = np.where(turning, z[1] - v / safe * (np.cos(theta) - np.cos(z[2])), z[1] + v * tau * np.sin(z[2]))
    return np.stack([x, y, theta], axis=-1)


def _turn_rate_and_speed(limits: RobotLimits) -> tuple[float, float]:
    """The top turn rate in place [rad/s] and the top straight speed [m/s] within ``limits``."""
    rate = float(limits.clip(np.array([0.0, limits.omega_max]))[1])
    return rate, float(limits.clip(np.array([limits.v_max, 0.0]))[0])


def _harbour_headings(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``_HARBOUR_HEADINGS`` world headings (H,) [rad] and the shortest turn from z's heading to each (H,)."""
    headings = np.linspace(-np.pi, np.pi, _HARBOUR_HEADINGS, endpoint=False)
    return headings, np.angle(np.exp(1j * (headings - z[2])))


def _turn_commands(turns: np.ndarray, rate: float, speed: float, dt: float) -> np.ndarray:
    """The first command (H, 2) of each turn-then-drive escape: turn toward its heading, or drive once facing it."""
    facing = np.abs(turns) <= 1e-9
    return np.column_stack([np.where(facing, speed, 0.0), np.where(facing, 0.0, np.clip(turns / dt, -rate, rate))])


def _turn_then_drive(
    z: np.ndarray, headings: np.ndarray, turns: np.ndarray, rate: float, speed: float, leads: np.ndarray
) -> np.ndarray:
    """Poses (T, H, 3) at each lead (T,) [s]: turn in place by ``turns`` at ``rate`` toward each heading, then
    drive straight along it at ``speed``."""
    turning_s = np.abs(turns) / rate  # (H,)
    tau = leads[:, None]
    theta = np.where(tau < turning_s, z[2] + np.sign(turns) * rate * tau, headings)
    run = speed * np.maximum(tau - turning_s, 0.0)
    return np.stack([z[0] + run * np.cos(headings), z[1] + run * np.sin(headings), theta], axis=-1)


def _inside(poses: np.ndarray, workspace: Workspace) -> np.ndarray:
    """Whether each pose (..., 3)'s position lies in the workspace box, shape (...)."""
    x, y = poses[..., 0], poses[..., 1]
    return (x >= workspace.x_min) & (x <= workspace.x_max) & (y >= workspace.y_min) & (y <= workspace.y_max)


def _stopped_at_the_edge(poses: np.ndarray, workspace: Workspace) -> np.ndarray:
    """Held-command poses (K + 1, C, 3) with each command stopped at its last pose inside the workspace box."""
    left = np.cumsum(~_inside(poses, workspace), axis=0) > 0  # from the first step outside on
    last_inside = np.maximum(np.argmax(left, axis=0) - 1, 0)  # (C,), used only where some step is outside
    stopped = poses.copy()
    for c in np.flatnonzero(left.any(axis=0)):
        stopped[left[:, c], c] = poses[last_inside[c], c]
    return stopped
