"""The controller's model of how the robot answers a command: late, and with a lag.

A command sent at t arrives ``latency_s`` later; from then on the body velocity s = [v, omega] follows it to
first order with time constant ``lag_s``. Over a time T under the command u, from s:

    s(T) = u + (s - u) e^{-T / lag}                          (``velocity_after``)
    mean velocity over T = u + (s - u) (lag / T)(1 - e^{-T / lag})   (``mean_velocity``)

and the pose step (``dynamics.unicycle_step``) integrates the mean velocity. The turtlebot3 plant's wheels
each follow their goals with one time constant, and v, omega are linear in the wheel speeds, so within the
wheel limits (no goal refused or clamped) v and omega follow the command exactly so (drake_mpccbf.plant).
With ``lag_s = 0`` the velocity is the command at once: eq. (1).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from drake_mpccbf.dynamics import unicycle_step


def decay(lag_s: float, duration_s: float) -> float:
    """e^{-T / lag}: how much of the velocity's distance to the command is left after ``duration_s`` (0 at lag 0)."""
    return math.exp(-duration_s / lag_s) if lag_s > 0 else 0.0


def mean_weight(lag_s: float, duration_s: float) -> float:
    """(lag / T)(1 - e^{-T / lag}): the weight of the initial velocity in the mean over ``duration_s``
    (0 at lag 0, 1 over no time)."""
    if lag_s <= 0:
        return 0.0
    return lag_s / duration_s * -math.expm1(-duration_s / lag_s) if duration_s > 0 else 1.0


@dc.dataclass(frozen=True)
class CommandResponse:
    """The robot's velocity [v, omega] (..., 2) [m/s, rad/s] when the next command takes over, and its lag [s].

    ``step`` moves it on under held commands; the safety check and the fallback judge their candidates with it.
    """

    velocity: np.ndarray
    lag_s: float

    def step(self, commands: np.ndarray, duration_s: float) -> tuple[np.ndarray, CommandResponse]:
        """The mean velocity (..., 2) under ``commands`` (..., 2) over ``duration_s``, and the response after it."""
        commands = np.asarray(commands, dtype=float)
        gap = np.asarray(self.velocity, dtype=float) - commands
        mean = commands + mean_weight(self.lag_s, duration_s) * gap
        after = commands + decay(self.lag_s, duration_s) * gap
        return mean, CommandResponse(after, self.lag_s)


@dc.dataclass(frozen=True)
class ModelError:
    """How far the robot can be from the controller's prediction, for one command (or one per candidate).

    ``arrival_position`` [m] and ``arrival_heading`` [rad] bound the miss when the command takes over;
    ``step_position`` [m] the miss of the step's displacement from there to one dt later, and ``next_heading``
    [rad] the heading's miss then. Floats, or arrays (C,) for C candidate commands; all zero where the model
    is exact (eq. 1 on the ideal plant). From ``ErrorModel.bounds``.
    """

    arrival_position: float | np.ndarray = 0.0
    arrival_heading: float | np.ndarray = 0.0
    step_position: float | np.ndarray = 0.0
    next_heading: float | np.ndarray = 0.0

    @property
    def next_position(self) -> float | np.ndarray:
        """The miss [m] one dt after the arrival."""
        return self.arrival_position + self.step_position

    def at_lookahead(self, lookahead: float) -> tuple[float | np.ndarray, float | np.ndarray]:
        """The position misses [m] (at the arrival, of the step) of the point ``lookahead`` [m] ahead of the robot:
        the heading's miss moves it by ``lookahead`` times more."""
        arrival = self.arrival_position + lookahead * np.asarray(self.arrival_heading)
        return arrival, self.step_position + lookahead * np.asarray(self.next_heading)

    def viability_margin(self, lipschitz: tuple[float, float], gamma: float) -> float | np.ndarray:
        """What (19) on V [m] must hold by at the prediction to hold for every pose within the misses, for V with
        Lipschitz constants (position [1], heading [m/rad]) (``KernelTables.lipschitz``): V one dt later may be
        lower, and V at the arrival higher, by their spread."""
        position, heading = lipschitz
        later = position * self.next_position + heading * self.next_heading
        now = position * self.arrival_position + heading * self.arrival_heading
        return later + (1.0 - gamma) * now


@dc.dataclass(frozen=True)
class ErrorModel:
    """The terms of the bound on what the controller's model leaves out (``plant.error_model`` builds it from the
    plant and the controller; docs/plant.md derives it).

    Attributes:
      truncation: how far the velocity applied can be from the command at any time, [v, omega] [m/s, rad/s].
      timing: how far a command's change can be from the model's instant, as an integral of its velocity
        error per unit change [s].
      carry: the part of a still-pending integral that is still pending one dt later.
      fresh: the part of a command's change integral still pending at the next sample.
      latency_s, dt: the controller's latency and sample period [s]; lag-free arrival: ``new_after_s`` [s] is
        when a new command's change can first show (the earlier of the two latencies).
      v_max, omega_max: the input set's largest |v|, |omega| [m/s, rad/s]; ``span`` the largest change from one
        command to the next, [v, omega].
    """

    truncation: tuple[float, float]
    timing: float
    carry: float
    fresh: float
    latency_s: float
    dt: float
    new_after_s: float
    v_max: float
    omega_max: float

    @property
    def span(self) -> np.ndarray:
        return 2.0 * np.array([self.v_max, self.omega_max])

    def pending_next(self, pending: np.ndarray, change: np.ndarray) -> np.ndarray:
        """The velocity-error integral [m, rad] (2,) still pending at the next sample: what is left of
        ``pending`` (2,) and of this command's ``change`` from the previous one (2,) [m/s, rad/s]."""
        return self.carry * np.asarray(pending, dtype=float) + self.fresh * self.timing * np.abs(change)

    def bounds(self, pending: np.ndarray, change: np.ndarray) -> ModelError:
        """The misses for a command that changes the previous one by ``change`` ((2,) or (C, 2)), with ``pending``
        (2,) [m, rad] of the earlier changes' error still to come (the pose at the sample is exact).

        The integral over [0, s] of the velocity error is at most truncation s + pending + timing |change| (the
        last once the new command can show); position misses add v_max s times the heading's, and one Euler
        step per span (the sample to the arrival, the arrival to dt later) misses by v_max omega_max T^2 / 2.
        """
        change = np.abs(np.asarray(change, dtype=float))
        pending = np.asarray(pending, dtype=float)
        q = np.asarray(self.truncation)
        L, dt = self.latency_s, self.dt
        shows = 1.0 if L > self.new_after_s + 1e-12 else 0.0  # the new change within [0, L]
        v0, heading0 = (q * L + pending + shows * self.timing * change).T
        v_step, heading1 = (q * dt + pending + self.timing * change).T  # over [L, L + dt]; from 0 for the heading
        heading1 = heading1 + q[1] * L
        euler = 0.5 * self.v_max * self.omega_max
        return ModelError(
            arrival_position=v0 + self.v_max * L * heading0 + euler * L**2,
            arrival_heading=heading0,
            step_position=v_step + self.v_max * dt * heading1 + euler * dt**2,
            next_heading=heading1,
        )


def rollout_with_response(
    z0: np.ndarray, response: CommandResponse, commands: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses z_0..z_N (N + 1, 3) from z0 (3,) under ``commands`` (N, 2), each taking over for dt [s]; the mean
    velocities (N, 2) that step them; the velocities s_0..s_N (N + 1, 2) as each command takes over."""
    states, means, velocities = [np.asarray(z0, dtype=float)], [], [np.asarray(response.velocity, dtype=float)]
    for u in np.asarray(commands, dtype=float):
        mean, response = response.step(u, dt)
        means.append(mean)
        velocities.append(response.velocity)
        states.append(unicycle_step(states[-1], mean, dt))
    return np.array(states), np.array(means).reshape(-1, 2), np.array(velocities)


def predict_arrival(
    z: np.ndarray,
    previous_command: np.ndarray,
    previous_arrival_velocity: np.ndarray,
    lag_s: float,
    latency_s: float,
    dt: float,
) -> tuple[np.ndarray, CommandResponse]:
    """Where the robot measured at pose z (3,) will be when the command sent now arrives, ``latency_s`` later.

    Until then it answers the previous command (2,), sent dt [s] ago, which arrived with the velocity
    ``previous_arrival_velocity`` (2,) (both zero for a robot at rest). Returns the pose (3,) and the response
    at the new command's arrival. Needs latency_s <= dt: one command in flight.
    """
    previous = CommandResponse(np.asarray(previous_arrival_velocity, dtype=float), lag_s)
    _, now = previous.step(previous_command, dt - latency_s)
    mean, arrival = now.step(previous_command, latency_s)
    return unicycle_step(np.asarray(z, dtype=float), mean, latency_s), arrival
