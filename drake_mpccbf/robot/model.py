"""The controller's model of how the robot answers a command: late, and with a lag.

A command sent at t arrives ``latency_s`` later; from then on the body velocity s = [v, omega] follows it to
first order with time constant ``lag_s``. Over a time T under the command u, from s:

    s(T) = u + (s - u) e^{-T / lag}                                  (``decay``)
    mean velocity over T = u + (s - u) (lag / T)(1 - e^{-T / lag})   (``mean_weight``)

and the pose step (``kinematics.unicycle_step``) integrates the mean velocity. The turtlebot3 plant's wheels
each follow their goals with one time constant, and v, omega are linear in the wheel speeds, so within the
wheel limits (no goal refused or clamped) v and omega follow the command exactly so (drake_mpccbf.robot.plant).
With ``lag_s = 0`` the velocity is the command at once: eq. (1). ``ResponseConfig`` (a scenario's
``controller.response``) sets the model; ``within_wheel_limits`` says which commands reach the Burger's wheels as
sent, and ``error_model`` bounds what the model leaves out of its answer.
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types
import math

import numpy as np

from drake_mpccbf.errors import ScenarioError, require
from drake_mpccbf.robot.clock import FIRMWARE_PERIOD_TICKS, PLANT_TICK_S
from drake_mpccbf.robot.kinematics import COMMAND_RESOLUTION, WHEEL_SEPARATION_M, unicycle_step
from drake_mpccbf.robot.limits import (
    FIRMWARE_OMEGA_MAX,
    FIRMWARE_V_MAX,
    UNITS_PER_M_S,
    RobotLimits,
    node_command,
    requested_goals,
)
from drake_mpccbf.robot.plant_config import PlantConfig


@dc.dataclass
class ResponseConfig:
    """The controller's model of the robot's answer to a command; zeros: eq. (1).

    With a lag the MPC's state is augmented with the body velocity, and its first step starts where the robot
    will be when the command arrives. Set them to the robot's (``plant``'s, or ``drake-mpccbf fit-plant``'s).
    ``bound_error`` then also covers what the model leaves out (truncation, the firmware's loop, one Euler step
    per span), with the bound derived in docs/design/robot.md.
    """

    latency_s: float = 0.0  # command sent -> it takes over, at most controller.dt (the Burger: 0.055) [s]
    lag_s: float = 0.0  # first-order time constant of [v, omega] toward the command (the Burger: 0.1) [s]
    bound_error: bool = False  # keep the first step's condition (19) for every pose the model may miss

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.lag_s for a negative lag (the latency's bound, controller.dt, is the
        controller's check)."""
        require(self.lag_s >= 0, f"{key}.lag_s", f"must be >= 0, got {self.lag_s}")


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

    def step(self, commands: np.ndarray, duration_s: float) -> tuple[np.ndarray, "CommandResponse"]:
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
        Lipschitz constants (position [1], heading [m/rad]) (one obstacle's ``KernelTables.slopes_for``): V one dt
        later may be lower, and V at the arrival higher, by their spread."""
        position, heading = lipschitz
        later = position * self.next_position + heading * self.next_heading
        now = position * self.arrival_position + heading * self.arrival_heading
        return later + (1.0 - gamma) * now


_MISSES = tuple(field.name for field in dc.fields(ModelError))  # its four bounds, by name


@dc.dataclass(frozen=True)
class FirstStepMisses:
    """The first command's misses as they grow with its change from the command in flight, for a solver that
    chooses the command: ``base`` (no change) plus ``per_change`` times |change| (``ErrorModel.bounds`` is affine
    in it, so this is exact), for changes up to ``span``.

    Attributes:
      in_flight: the command in flight, shape (2,) [m/s, rad/s].
      base: the misses of holding it (``ModelError``, float fields).
      per_change: their growth per unit |dv| and per unit |d omega|: a ``ModelError`` with fields (2,) [per m/s,
        per rad/s].
      span: the largest change the input set allows, [dv, d omega] (2,).
    """

    in_flight: np.ndarray
    base: ModelError
    per_change: ModelError
    span: np.ndarray

    @classmethod
    def fixed(cls, error: ModelError) -> "FirstStepMisses":
        """The same misses ``error`` (float fields) whatever the first command."""
        none = ModelError(*(np.zeros(2),) * 4)
        return cls(np.zeros(2), error, none, np.zeros(2))

    def at(self, change: np.ndarray) -> ModelError:
        """The misses for a change (2,) from the command in flight (its absolute value is taken)."""
        change = np.abs(np.asarray(change, dtype=float))
        return ModelError(
            *(getattr(self.base, name) + float(np.dot(getattr(self.per_change, name), change)) for name in _MISSES)
        )

    def worst(self) -> ModelError:
        """The misses of the largest change: those of any command of the input set."""
        return self.at(self.span)


@dc.dataclass(frozen=True)
class ErrorModel:
    """The terms of the bound on what the controller's model leaves out (``error_model`` builds it from the
    plant and the controller's model; docs/design/robot.md derives it).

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

    def first_step(self, pending: np.ndarray, in_flight: np.ndarray) -> "FirstStepMisses":
        """The misses of the next command as an affine function of its change from ``in_flight`` (2,), with
        ``pending`` (2,) of the earlier changes still to come (``bounds``)."""
        at = self.bounds(pending, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
        base = ModelError(*(float(getattr(at, name)[0]) for name in _MISSES))
        per_change = ModelError(*(np.asarray(getattr(at, name)[1:]) - getattr(at, name)[0] for name in _MISSES))
        return FirstStepMisses(np.asarray(in_flight, dtype=float), base, per_change, self.span)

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
    *,
    lag_s: float,
    latency_s: float,
    dt: float,
) -> tuple[np.ndarray, CommandResponse]:
    """Where the robot measured at pose z will be when the command sent now arrives, ``latency_s`` later.

    Until then it answers the previous command, sent dt ago. Needs latency_s <= dt: one command in flight.

    Args:
      z: the pose measured now, shape (3,).
      previous_command: the command sent dt ago, [v, omega] (2,) [m/s, rad/s] (zero for a robot at rest).
      previous_arrival_velocity: the body velocity it took over with, (2,) [m/s, rad/s] (zero at rest).
      lag_s: the first-order lag of the velocity toward the command [s].
      latency_s: how long a command takes to take over [s].
      dt: the sample period [s].

    Returns:
      The pose (3,) and the response (velocity and lag) at the new command's arrival.
    """
    previous = CommandResponse(np.asarray(previous_arrival_velocity, dtype=float), lag_s)
    _, now = previous.step(previous_command, dt - latency_s)
    mean, arrival = now.step(previous_command, latency_s)
    return unicycle_step(np.asarray(z, dtype=float), mean, latency_s), arrival


def matched_response(plant: PlantConfig) -> ResponseConfig:
    """The response model that predicts ``plant`` and that ``error_model`` covers: the plant's lag, its latency
    plus half the firmware's wait for its loop (the middle of the span the bound allows), the error bounded; the
    ideal plant's is eq. (1), zeros."""
    if plant.model != "turtlebot3":
        return ResponseConfig()
    half_wait = 0.5 * (FIRMWARE_PERIOD_TICKS - 1) * PLANT_TICK_S
    return ResponseConfig(
        latency_s=round(plant.command_latency_s + half_wait, 9), lag_s=plant.wheel_lag_s, bound_error=True
    )


def wheel_limit_speed(config: PlantConfig) -> float:
    """The largest wheel speed [m/s] the motors accept: |v| + (L / 2) |omega| must stay under it."""
    return config.velocity_limit / UNITS_PER_M_S


def within_wheel_limits(commands: np.ndarray, config: PlantConfig) -> np.ndarray:
    """Whether each command [v, omega] (..., 2), truncated by the node, reaches the wheels neither clamped by the
    firmware nor refused by the motors, shape (...). The polygon |v| + (L / 2) |omega| <= ``wheel_limit_speed``
    is sufficient; the truncation lets a little more through (0.215 m/s becomes 0.21, 265 units)."""
    node = node_command(commands)
    unclamped = (np.abs(node[..., 0]) <= FIRMWARE_V_MAX) & (np.abs(node[..., 1]) <= FIRMWARE_OMEGA_MAX)
    return unclamped & np.all(np.abs(requested_goals(node)) <= config.velocity_limit, axis=-1)


def error_model(plant: PlantConfig, response: ResponseConfig, limits: RobotLimits, *, dt: float) -> ErrorModel | None:
    """The terms of the bound on how far ``plant`` can be from the prediction of the controller's model
    ``response``, for the input set ``limits`` and the sample period ``dt`` [s] (``ErrorModel``; derived in
    docs/design/robot.md, checked against the plant in tests/test_robot_model.py); None for the ideal plant and a
    controller without a response model, which is exact.

    For turtlebot3 it needs every command within the wheel limits, the controller's lag the plant's and its
    latency between the plant's and that plus the firmware's loop. The velocity [v, omega] the model integrates
    then differs from the plant's by

    - the truncation: under q = 0.01 (the node) + one Dynamixel unit per wheel, at every instant;
    - the wheels' slip: each wheel makes |slip| w_max less or more over the ground than it turns (w_max the
      input set's wheel speed), so v by max |slip| w_max and omega by 2 max |slip| w_max / L, at every instant
      (added to q; the gyro's bias is in the odometry only, and the pose at a sample is exact in its frame);
    - one pulse per command change Du whose integral is at most |Du| ``timing``: the firmware takes a command
      0-10 ms after it arrives (set the latency halfway: 5 ms either way), and the plant's trapezoid over a
      tick lags the exact response by (tick / 2) coth(tick / 2 lag) - lag (under 0.1 ms; half a tick at lag 0);
      of a pulse whose change took over by ``latest`` after its sample, a part e^{-(dt - latest) / lag} is still
      to come at the next sample (``fresh``), and a part e^{-dt / lag} of what is pending then one more dt later
      (``carry``).

    Raises ScenarioError for a configuration the bound does not cover.
    """
    if plant.model != "turtlebot3":
        if response.latency_s or response.lag_s:
            raise ScenarioError(
                "'controller.response': the ideal plant answers at once; a latency or lag it "
                "does not have is a model error the bound does not cover"
            )
        return None
    if abs(response.lag_s - plant.wheel_lag_s) > 1e-12:
        raise ScenarioError(
            f"'controller.response.lag_s' must be the plant's wheel lag ({plant.wheel_lag_s} s) "
            f"for controller.response.bound_error, got {response.lag_s}"
        )
    gap = (FIRMWARE_PERIOD_TICKS - 1) * PLANT_TICK_S  # a command waits at most this for the firmware's loop
    earliest, latest = plant.command_latency_s, plant.command_latency_s + gap
    if not earliest - 1e-12 <= response.latency_s <= latest + 1e-12:
        raise ScenarioError(
            f"'controller.response.latency_s' must be within [{earliest:g}, {latest:g}] s (the "
            f"plant's latency to it plus the firmware's loop) for controller.response.bound_error, "
            f"got {response.latency_s}"
        )
    wheel_limit = wheel_limit_speed(plant)
    if limits.wheel_speed_max > wheel_limit + 1e-12:
        raise ScenarioError(
            f"'robot.wheel_speed_max' must be at most the motors' {wheel_limit:.4f} m/s for "
            f"controller.response.bound_error: a refused command is no small error; got "
            f"{limits.wheel_speed_max}"
        )
    if abs(limits.wheel_separation - WHEEL_SEPARATION_M) > 1e-12:
        raise ScenarioError(
            f"'robot.wheel_separation' must be the Burger's {WHEEL_SEPARATION_M} m for "
            f"controller.response.bound_error, got {limits.wheel_separation}"
        )
    outside = ~within_wheel_limits(limits.input_vertices(), plant)
    if outside.any():
        raise ScenarioError(
            f"'robot': the input set's corner {limits.input_vertices()[outside][0].tolist()} is "
            "clamped or refused by this plant's firmware or motors: controller.response."
            "bound_error needs every command to reach the wheels"
        )
    lag, tick = response.lag_s, PLANT_TICK_S
    v_max, omega_max = np.abs(limits.input_vertices()).max(axis=0)
    unit = 1.0 / UNITS_PER_M_S
    slip = max(abs(s) for s in plant.wheel_slip) * limits.wheel_speed_max
    trapezoid = 0.5 * tick / math.tanh(0.5 * tick / lag) - lag if lag > 0 else 0.5 * tick
    return ErrorModel(
        truncation=(
            COMMAND_RESOLUTION + unit + slip,
            COMMAND_RESOLUTION + 2.0 * (unit + slip) / WHEEL_SEPARATION_M,
        ),
        timing=max(response.latency_s - earliest, latest - response.latency_s) + trapezoid,
        carry=decay(lag, dt),
        fresh=decay(lag, dt - latest) if dt > latest else 1.0,
        latency_s=response.latency_s,
        dt=dt,
        new_after_s=min(response.latency_s, earliest),
        v_max=float(v_max),
        omega_max=float(omega_max),
    )
