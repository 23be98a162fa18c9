"""Fit the turtlebot3 plant's command latency and wheel lag to a recorded run: /cmd_vel against /odom's twist.

    drake-mpccbf fit-plant runs/hil/run.mcap

The recorded commands are replayed, held from their log time, through the plant's own firmware and motors
(``plant.firmware_tick``: the 0.01 truncation, the clamps, the Velocity Limit rule) for every latency from 0
to ``MAX_LATENCY_S`` in the plant's 10 ms ticks, and the wheels' response (``plant.wheels_follow``) for every
time constant from 0 to ``MAX_LAG_S`` in ``LAG_STEP_S`` steps. The pair whose wheel speeds best match the
odometry's (v -+ omega L / 2 of its twist, at its log times), in the least-squares sense, is the fit.

Both topics are timed by their log times, i.e. by the recording computer's clock, so the fitted latency is
what the controller lives with: the command's way to the motors and the odometry's way back, together.
"""

from __future__ import annotations

import dataclasses as dc
import os
from pathlib import Path

import numpy as np

from drake_mpccbf.hardware.bag import read_bag
from drake_mpccbf.hardware.ros2_conversions import command_of
from drake_mpccbf.robot import plant
from drake_mpccbf.robot.clock import PLANT_TICK_S
from drake_mpccbf.robot.kinematics import WHEEL_SEPARATION_M
from drake_mpccbf.robot.model import matched_response
from drake_mpccbf.robot.plant_config import PlantConfig

MAX_LATENCY_S = 0.3
MAX_LAG_S = 0.5
LAG_STEP_S = 0.005
MIN_SAMPLES = 20  # odometry messages while commands were being sent
_SLACK_S = 1e-6


class PlantFitError(ValueError):
    """The bag cannot be fitted; the message says why."""


@dc.dataclass(frozen=True)
class PlantFit:
    """The fitted parameters and how well they fit."""

    command_latency_s: float  # [s]
    wheel_lag_s: float  # [s]
    rms_wheel_speed_m_s: float  # of the best fit [m/s]
    rms_without_lag_m_s: float  # latency and lag 0, for scale [m/s]
    samples: int  # odometry messages compared

    def overrides(self) -> list[str]:
        """The scenario overrides that set the fit: the plant's latency and lag, and the controller's response
        model matched to them (``model.matched_response``), so the scenario stays one robot."""
        fitted = PlantConfig(model="turtlebot3", command_latency_s=self.command_latency_s, wheel_lag_s=self.wheel_lag_s)
        response = matched_response(fitted)
        return [
            f"plant.command_latency_s={self.command_latency_s:g}",
            f"plant.wheel_lag_s={self.wheel_lag_s:g}",
            f"controller.response.latency_s={response.latency_s:g}",
            f"controller.response.lag_s={response.lag_s:g}",
        ]


def fit_plant(
    command_times: np.ndarray,
    commands: np.ndarray,
    odometry_times: np.ndarray,
    twists: np.ndarray,
    config: PlantConfig,
) -> PlantFit:
    """The latency and lag that best explain ``twists`` [v, omega] (O, 2) at ``odometry_times`` (O,) [s] under
    ``commands`` (C, 2) sent at ``command_times`` (C,) [s]; the firmware rules are ``config``'s."""
    command_times, odometry_times = np.asarray(command_times, float), np.asarray(odometry_times, float)
    commands, twists = np.asarray(commands, float), np.asarray(twists, float)
    if len(command_times) == 0:
        raise PlantFitError("no /cmd_vel message: nothing to fit")
    t0 = command_times[0]
    ticks = np.arange(int(np.floor((odometry_times.max(initial=t0) - t0) / PLANT_TICK_S)) + 1)
    # The command each tick sends: the last one logged at or before the tick's start (to the bag's nanosecond
    # log times: 1 us of slack).
    latest = np.searchsorted(command_times, t0 + ticks * PLANT_TICK_S + _SLACK_S, side="right") - 1
    sent = commands[latest]
    # The odometry message at t reports the wheels after the ticks that ended by t.
    seen = np.floor((odometry_times - t0 + _SLACK_S) / PLANT_TICK_S).astype(int) - 1
    usable = (seen >= 0) & (seen < len(ticks)) & np.all(np.isfinite(twists), axis=1)
    if usable.sum() < MIN_SAMPLES:
        raise PlantFitError(
            f"only {int(usable.sum())} /odom messages while commands were sent (need {MIN_SAMPLES}): record longer"
        )
    if not np.any(np.abs(sent) >= 0.01):
        raise PlantFitError("every command is below 0.01 (the robot's resolution): the robot never moved")
    half = 0.5 * WHEEL_SEPARATION_M
    measured = np.column_stack([twists[:, 0] - half * twists[:, 1], twists[:, 0] + half * twists[:, 1]])[usable]
    seen = seen[usable]
    lags = np.arange(0.0, MAX_LAG_S + 1e-9, LAG_STEP_S)
    best, baseline = None, None
    for delay in range(round(MAX_LATENCY_S / PLANT_TICK_S) + 1):
        trial = dc.replace(config, model="turtlebot3", command_latency_s=delay * PLANT_TICK_S)
        state, speeds = plant.initial_state(trial, np.zeros(3)), np.zeros((len(lags), 2))
        predicted = np.empty((len(ticks), len(lags), 2))
        for k, command in enumerate(sent):
            state = plant.firmware_tick(state, command, trial)
            speeds = plant.wheels_follow(speeds, plant.goals_of(state), lags[:, None])
            predicted[k] = speeds
        rms = np.sqrt(np.mean((predicted[seen] - measured[:, None, :]) ** 2, axis=(0, 2)))  # (lags,)
        if delay == 0:
            baseline = float(rms[0])
        i = int(np.argmin(rms))
        if best is None or rms[i] < best[2]:
            best = (delay * PLANT_TICK_S, float(lags[i]), float(rms[i]))
    return PlantFit(round(best[0], 6), round(best[1], 6), best[2], baseline, int(len(seen)))


@dc.dataclass(frozen=True)
class RecordedRun:
    """What the fit reads from a bag: /cmd_vel and /odom's twist by their log times."""

    command_times: np.ndarray  # (C,) [s]
    commands: np.ndarray  # (C, 2) [m/s, rad/s]
    odometry_times: np.ndarray  # (O,) [s]
    twists: np.ndarray  # (O, 2) [v, omega] [m/s, rad/s]


def read_recorded_run(path: Path | str) -> RecordedRun:
    """The /cmd_vel and /odom messages of a bag. Raises ``bag.BagError`` for a file that is no whole, readable
    ROS 2 MCAP bag and PlantFitError for one without either topic; both messages name the file."""
    topics, where = read_bag(path), repr(os.fspath(path))
    for topic in ("/cmd_vel", "/odom"):
        if not topics.get(topic):
            raise PlantFitError(f"{where}: no {topic} messages (found: {', '.join(sorted(topics)) or 'none'})")
    commands, odometry = topics["/cmd_vel"], topics["/odom"]
    try:
        return RecordedRun(
            np.array([t for t, _ in commands], dtype=float),
            # A decoded TwistStamped is the bag reader's own class, not ros2_messages': unwrap it by its field.
            np.array([command_of(getattr(m, "twist", m)) for _, m in commands], dtype=float).reshape(-1, 2),
            np.array([t for t, _ in odometry], dtype=float),
            np.array([(m.twist.twist.linear.x, m.twist.twist.angular.z) for _, m in odometry], dtype=float),
        )
    except AttributeError as error:  # a topic of that name with another message type
        raise PlantFitError(f"{where}: /cmd_vel or /odom is not of the TurtleBot3's message type ({error})") from error


def fit_recorded_run(run: RecordedRun, config: PlantConfig) -> PlantFit:
    """``fit_plant`` on what ``read_recorded_run`` read."""
    return fit_plant(run.command_times, run.commands, run.odometry_times, run.twists, config)
