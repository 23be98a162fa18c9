"""The robot that ``simulate`` and the emulator drive: ``ideal``, or the TurtleBot3 Burger as it really is.

``PlantConfig`` (a scenario's ``plant``, drake_mpccbf.robot.plant_config) picks the model and sets its parameters.
``ideal`` is eq. (1) with the command applied at once within the input box. ``turtlebot3`` follows a ``/cmd_vel``
command down the Burger's own chain, stepped every ``PLANT_TICK_S`` (10 ms):

1. **Latency.** The firmware has the command ``command_latency_s`` after it was sent (Wi-Fi, the ROS 2 node,
   the serial link). An assumption: no figure is published.
2. **The ROS 2 node** sends v and omega times 100 as integers (``static_cast<int32_t>``, ROBOTIS-GIT/turtlebot3
   ``turtlebot3_node/src/turtlebot3.cpp``): truncated toward zero to 0.01 m/s, 0.01 rad/s.
3. **The OpenCR firmware**, every 20 ms (``INTERVAL_MS_TO_CONTROL_MOTOR``), clamps v to +-0.2108 m/s
   (0.033 m x 2 pi x 61 rpm / 60 s, the Burger's ``model_motor_rpm``) and omega to +-2.635 rad/s (that over
   the 0.080 m turning radius), splits them into wheel speeds v -+ omega L / 2 (L = 0.160 m), converts each
   to Dynamixel units of 0.229 rpm (x 1263.63), clamps it to +-337 (``LIMIT_X_MAX_VELOCITY``) and truncates
   it to an integer. Source: ROBOTIS-GIT/OpenCR, ``libraries/turtlebot3_ros2``: ``turtlebot3.cpp``
   (``burger_info``, ``begin``, the ``ADDR_CMD_VEL_*`` callback), ``turtlebot3_motor_driver.cpp``
   (``control_motors``), ``turtlebot3.h``.
4. **The XL430-W250** refuses a Goal Velocity above its Velocity Limit register (default 265 units, 0.2097 m/s
   at the wheel) with a Data Limit Error (DYNAMIXEL Protocol 2.0), so that wheel keeps its previous goal
   (``over_limit: reject``); ``clamp`` is the kinder reading. The firmware's 337 is the Waffle's XM430 limit.
5. **The wheels** follow their goals with a first-order lag (``wheel_lag_s``, an assumption).
6. **The pose** integrates the wheels' speeds over the ground, v = (w_l + w_r) / 2 and omega = (w_r - w_l) / L,
   with ``kinematics.unicycle_step`` over each tick, at the mean of the tick's first and last speeds. Over the
   ground each wheel makes (1 - ``wheel_slip``) of what it turns (an assumption).
7. **The odometry** (what /odom reports: ROBOTIS-GIT/turtlebot3 ``turtlebot3_node/src/odometry.cpp``) integrates
   what the wheels turn, slip included, with its heading from the IMU (``odometry.use_imu: true`` in the
   node's ``param/burger.yaml``): the true turn rate plus ``gyro_bias_rad_s``; or from the wheels
   (``odometry_heading: wheels``). It starts at the start pose. The node steps the heading at each interval's
   midpoint; this plant steps the odometry like the pose, so that without slip and bias both are one.

So the commands that reach the wheels unchanged form the polygon |v| + (L / 2) |omega| <= 0.2097 m/s
(``model.wheel_limit_speed``): at full speed the Burger cannot turn, and 0.22 m/s is out of reach.

The state is one flat vector, so a Drake system can keep it as discrete state:
[x, y, theta, w_l, w_r, goal_l, goal_r, tick, the odometry's x, y, theta, then the commands in flight, oldest
first (2 per tick of latency)] ([m, m, rad, m/s, m/s, units, units, -, m, m, rad, m/s and rad/s]).
"""

import math

import numpy as np

from drake_mpccbf.robot.clock import FIRMWARE_PERIOD_TICKS, PLANT_TICK_S, whole_ticks
from drake_mpccbf.robot.kinematics import WHEEL_SEPARATION_M, saturate, unicycle_step, wrap_angle
from drake_mpccbf.robot.limits import UNITS_PER_M_S, RobotLimits, node_command, requested_goals
from drake_mpccbf.robot.plant_config import PlantConfig

_POSE, _WHEELS, _GOALS, _TICK, _ODOMETRY, _IN_FLIGHT = slice(0, 3), slice(3, 5), slice(5, 7), 7, slice(8, 11), 11


def latency_ticks(config: PlantConfig) -> int:
    """The command latency in plant ticks."""
    return round(config.command_latency_s / PLANT_TICK_S)


def initial_state(config: PlantConfig, pose: np.ndarray) -> np.ndarray:
    """The turtlebot3 plant at rest at ``pose`` (3,), nothing in flight: the state vector (see the module)."""
    state = np.zeros(_IN_FLIGHT + 2 * latency_ticks(config))
    state[_POSE] = state[_ODOMETRY] = pose
    return state


def turtlebot3_state(
    config: PlantConfig, pose: np.ndarray, velocity: np.ndarray, command: np.ndarray, *, tick: int = 0
) -> np.ndarray:
    """The turtlebot3 plant at ``pose`` (3,) moving at body velocity [v, omega] (2,), under ``command`` (2,):
    its motors hold that command's goals and it fills the commands in flight (the controller has held it for at
    least the latency). ``tick`` is the firmware loop's phase (goals are written on even ticks)."""
    state = initial_state(config, pose)
    v, omega = np.asarray(velocity, dtype=float)
    half = 0.5 * WHEEL_SEPARATION_M * omega
    state[_WHEELS] = [v - half, v + half]
    state[_GOALS] = firmware_wheel_goals(command, np.zeros(2), config)
    state[_TICK] = tick
    state[_IN_FLIGHT:] = np.tile(np.asarray(command, dtype=float), latency_ticks(config))
    return state


def pose_of(state: np.ndarray) -> np.ndarray:
    """[x, y, theta] (3,) of a state vector."""
    return np.asarray(state)[_POSE]


def odometry_of(state: np.ndarray) -> np.ndarray:
    """The odometry's [x, y, theta] (3,) of a state vector: what the robot reports as its pose."""
    return np.asarray(state)[_ODOMETRY]


def body_velocity(wheel_speeds: np.ndarray) -> np.ndarray:
    """[v, omega] (2,) [m/s, rad/s] of wheel speeds [w_l, w_r] (2,) [m/s]."""
    left, right = wheel_speeds
    return np.array([0.5 * (left + right), (right - left) / WHEEL_SEPARATION_M])


def body_velocity_of(state: np.ndarray) -> np.ndarray:
    """[v, omega] (2,) [m/s, rad/s] of a state vector's wheel speeds."""
    return body_velocity(np.asarray(state)[_WHEELS])


def firmware_wheel_goals(command: np.ndarray, previous: np.ndarray, config: PlantConfig) -> np.ndarray:
    """The wheels' goal velocities [units] (2,) the motors hold after the firmware writes ``command`` [v, omega].

    ``previous`` (2,) are the goals they held: a goal over the Velocity Limit is refused, so it stays
    (``over_limit: reject``), or is cut to the limit (``clamp``).
    """
    goals = requested_goals(node_command(command))
    over = np.abs(goals) > config.velocity_limit
    if config.over_limit == "clamp":
        return np.where(over, np.sign(goals) * config.velocity_limit, goals)
    return np.where(over, previous, goals)


def firmware_tick(state: np.ndarray, command: np.ndarray, config: PlantConfig) -> np.ndarray:
    """The state (a copy) with ``command`` (2,) sent: the commands in flight move on one tick, and on the
    firmware's ticks (every 20 ms) the one that arrives sets the wheels' goals. Wheels and pose are unchanged."""
    state = np.array(state, dtype=float)
    in_flight = np.concatenate([state[_IN_FLIGHT:], np.asarray(command, dtype=float)])
    arrived, state[_IN_FLIGHT:] = in_flight[:2], in_flight[2:]
    if int(state[_TICK]) % FIRMWARE_PERIOD_TICKS == 0:
        state[_GOALS] = firmware_wheel_goals(arrived, state[_GOALS], config)
    state[_TICK] += 1
    return state


def goals_of(state: np.ndarray) -> np.ndarray:
    """The wheels' goal velocities [units] (2,) of a state vector."""
    return np.asarray(state)[_GOALS]


def wheels_follow(
    speeds: np.ndarray, goals: np.ndarray, lag_s: float | np.ndarray, *, duration_s: float = PLANT_TICK_S
) -> np.ndarray:
    """Wheel speeds [m/s] (..., 2) ``duration_s`` (one PLANT_TICK_S) later, toward ``goals`` [units] (2,) with
    first-order time constant ``lag_s`` [s] (a float, or an array that broadcasts against ``speeds``; 0: at
    once)."""
    lag = np.asarray(lag_s, dtype=float)
    with np.errstate(divide="ignore"):
        follow = np.where(lag > 0, -np.expm1(-duration_s / np.where(lag > 0, lag, 1.0)), 1.0)
    return speeds + (np.asarray(goals) / UNITS_PER_M_S - speeds) * follow


def turtlebot3_tick(
    state: np.ndarray, command: np.ndarray, config: PlantConfig, *, duration_s: float = PLANT_TICK_S
) -> np.ndarray:
    """The turtlebot3 plant one PLANT_TICK_S later, with ``command`` [v, omega] (2,) sent during this tick.

    ``duration_s`` < PLANT_TICK_S gives the pose part of the way through the tick (wheels and pose moved for that
    long, the same tick's firmware step): an instant between the plant's ticks, to read, not to step on from.
    """
    state = firmware_tick(state, command, config)
    wheels_before = state[_WHEELS].copy()
    state[_WHEELS] = wheels_follow(wheels_before, state[_GOALS], config.wheel_lag_s, duration_s=duration_s)
    # The wheels speed up within the tick: the pose steps with the mean of their speeds at its ends (the
    # trapezoid), within 0.1 ms of the exact first-order response's travel, not a tick's lead.
    turned = 0.5 * (body_velocity(wheels_before) + body_velocity(state[_WHEELS]))
    if not config.odometry_drifts():  # without slip or bias the odometry is the pose, bit for bit
        state[_POSE] = state[_ODOMETRY] = _moved(state[_POSE], turned, duration_s)
        return state
    slip = 1.0 - np.asarray(config.wheel_slip, dtype=float)
    ground = body_velocity(0.5 * (wheels_before + state[_WHEELS]) * slip)
    heading_rate = ground[1] + config.gyro_bias_rad_s if config.odometry_heading == "imu" else turned[1]
    state[_POSE] = _moved(state[_POSE], ground, duration_s)
    state[_ODOMETRY] = _moved(state[_ODOMETRY], np.array([turned[0], heading_rate]), duration_s)
    return state


def _moved(pose: np.ndarray, velocity: np.ndarray, duration_s: float) -> np.ndarray:
    """``pose`` (3,) after ``duration_s`` [s] at body ``velocity`` (2,) (``unicycle_step``), heading wrapped."""
    pose = unicycle_step(pose, velocity, duration_s)
    pose[2] = wrap_angle(pose[2])
    return pose


def ideal_velocity(command: np.ndarray, limits: RobotLimits) -> np.ndarray:
    """The ideal robot's body velocity (2,) under ``command``: saturated to the input box, NaN as 0."""
    return saturate(np.nan_to_num(np.asarray(command, dtype=float), nan=0.0), limits.v_max, limits.omega_max)


def ideal_step(pose: np.ndarray, command: np.ndarray, limits: RobotLimits, dt: float) -> np.ndarray:
    """Eq. (1): the pose (3,) dt [s] later under ``command`` (2,) (``ideal_velocity``), heading wrapped."""
    pose = unicycle_step(pose, ideal_velocity(command, limits), dt)
    pose[2] = wrap_angle(pose[2])
    return pose


def turtlebot3_state_at(state: np.ndarray, command: np.ndarray, config: PlantConfig, duration_s: float) -> np.ndarray:
    """The turtlebot3 plant ``duration_s`` >= 0 later, ``command`` (2,) sent each tick: whole ticks, then the part
    of the next one that is left (``turtlebot3_tick``'s ``duration_s``). Between ticks: to read, not to step on."""
    ticks = math.floor(duration_s / PLANT_TICK_S + 1e-9)
    if ticks:
        state = turtlebot3_hold(state, command, config, ticks * PLANT_TICK_S)
    rest = duration_s - ticks * PLANT_TICK_S
    return turtlebot3_tick(state, command, config, duration_s=rest) if rest > 1e-12 else np.array(state, dtype=float)


def turtlebot3_pose_at(state: np.ndarray, command: np.ndarray, config: PlantConfig, duration_s: float) -> np.ndarray:
    """The turtlebot3 plant's pose (3,) ``duration_s`` >= 0 later (``turtlebot3_state_at``)."""
    return pose_of(turtlebot3_state_at(state, command, config, duration_s)).copy()


def turtlebot3_hold(state: np.ndarray, command: np.ndarray, config: PlantConfig, duration_s: float) -> np.ndarray:
    """The turtlebot3 plant ``duration_s`` (a multiple of PLANT_TICK_S) later, ``command`` (2,) sent each tick:
    a zero-order hold, as the controller's command between its samples."""
    ticks = whole_ticks(duration_s) or 0
    if ticks < 1:
        raise ValueError(f"duration {duration_s} s is not a positive multiple of the plant's {PLANT_TICK_S} s tick")
    for _ in range(ticks):
        state = turtlebot3_tick(state, command, config)
    return state
