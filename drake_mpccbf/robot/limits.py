"""The robot's input limits: the set the controller plans in (``RobotLimits``), and the Burger's firmware's.

On the Burger's command path (drake_mpccbf.robot.plant names the sources) the ROS 2 node truncates [v, omega]
to 0.01 (``node_command``), and the OpenCR firmware clamps them and splits them into wheel goals in Dynamixel
units of 0.229 rpm (``requested_goals``), which the motors take or refuse (``plant.firmware_wheel_goals``).
Commands [v, omega] (..., 2) [m/s, rad/s].
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types
import math

import numpy as np

from drake_mpccbf.errors import require
from drake_mpccbf.robot.kinematics import WHEEL_SEPARATION_M, saturate


@dc.dataclass
class RobotLimits:
    """Actuator limits of the differential-drive robot (TurtleBot3 Burger): the input set the controller plans in.

    The box |v| <= v_max, |omega| <= omega_max, cut by the wheel limit |v| + (wheel_separation / 2) |omega| <=
    wheel_speed_max (each wheel's speed v -+ omega L / 2; the real Burger's is 0.2097 m/s, docs/design/robot.md).
    """

    v_max: float = 0.22  # |v| bound (the paper's Table 1) [m/s]
    omega_max: float = 2.84  # |omega| bound (the paper's Table 1) [rad/s]
    # The real Burger's wheels: 0.2097 m/s, its motors' Velocity Limit (docs/design/robot.md).
    wheel_speed_max: float = math.inf  # bound on each wheel's speed |v| + (L / 2) |omega|; .inf: none [m/s]
    wheel_separation: float = WHEEL_SEPARATION_M  # L, the Burger's [m]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a limit that is not positive."""
        for name in ("v_max", "omega_max", "wheel_speed_max", "wheel_separation"):
            value = getattr(self, name)
            extra = " (.inf: none)" if name == "wheel_speed_max" else ""
            require(value > 0, f"{key}.{name}", f"must be > 0{extra}, got {value}")

    def wheel_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The wheel limit as rows G u <= g on u = [v, omega]: G (4, 2), g (4,); none (0 rows) without one, or
        with one the box's corners already meet."""
        if self.wheel_speed_max >= self.v_max + 0.5 * self.wheel_separation * self.omega_max:
            return np.zeros((0, 2)), np.zeros(0)
        half = 0.5 * self.wheel_separation
        return np.array([[1.0, half], [1.0, -half], [-1.0, half], [-1.0, -half]]), np.full(4, self.wheel_speed_max)

    def input_vertices(self) -> np.ndarray:
        """The input set's vertices, counter-clockwise from (v_max, omega_max) for the box, shape (P, 2)."""
        box = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) * [self.v_max, self.omega_max]
        polygon = box
        for normal, bound in zip(*self.wheel_rows(), strict=True):  # clip the box by each half-plane
            inside = polygon @ normal <= bound + 1e-12
            clipped = []
            for i in range(len(polygon)):
                a, b = polygon[i], polygon[(i + 1) % len(polygon)]
                if inside[i]:
                    clipped.append(a)
                if inside[i] != inside[(i + 1) % len(polygon)]:
                    t = (bound - a @ normal) / ((b - a) @ normal)
                    clipped.append(a + t * (b - a))
            polygon = np.array(clipped)
        polygon = np.round(polygon, 12) + 0.0  # a clean, stable key for the kernel tables (and no -0.0)
        return polygon[np.any(polygon != np.roll(polygon, 1, axis=0), axis=1)]  # no repeated vertex

    def contains(self, u: np.ndarray, *, tolerance: float = 1e-9) -> np.ndarray:
        """Whether each input [v, omega] (..., 2) is in the input set, shape (...)."""
        u = np.asarray(u, dtype=float)
        G, g = self.wheel_rows()
        ok = (np.abs(u[..., 0]) <= self.v_max + tolerance) & (np.abs(u[..., 1]) <= self.omega_max + tolerance)
        return ok & np.all(u @ G.T <= g + tolerance, axis=-1)

    def speed_max(self) -> float:
        """The largest |v| in the input set [m/s] (reached with omega = 0)."""
        return min(self.v_max, self.wheel_speed_max)

    def clip(self, u: np.ndarray) -> np.ndarray:
        """Inputs (..., 2) clipped to the box, then scaled along their ray into the wheel limit."""
        boxed = saturate(u, self.v_max, self.omega_max)
        wheel = np.abs(boxed[..., 0]) + 0.5 * self.wheel_separation * np.abs(boxed[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(wheel > self.wheel_speed_max, self.wheel_speed_max / wheel, 1.0)
        return boxed * scale[..., None]

    def scale_into(self, u: np.ndarray) -> float:
        """The largest s in (0, 1] with s u (2,) in the input set: scaling keeps the path's curvature."""
        v, omega = abs(float(u[0])), abs(float(u[1]))
        scale = min(1.0, self.v_max / max(v, 1e-12), self.omega_max / max(omega, 1e-12))
        wheel = v + 0.5 * self.wheel_separation * omega
        return min(scale, self.wheel_speed_max / wheel) if wheel > 0 else scale


WHEEL_RADIUS_M = 0.033  # burger_info.wheel_radius
TURNING_RADIUS_M = 0.080  # burger_info.turning_radius
MOTOR_RPM = 61  # TurtleBot3Core::begin, the Burger's model_motor_rpm
UNITS_PER_M_S = 1263.632956882  # VELOCITY_CONSTANT_VALUE: Dynamixel velocity units (0.229 rpm) per m/s at the wheel
FIRMWARE_WHEEL_CLAMP = 337  # LIMIT_X_MAX_VELOCITY [units]
FIRMWARE_V_MAX = WHEEL_RADIUS_M * 2 * math.pi * MOTOR_RPM / 60  # 0.2108 m/s
FIRMWARE_OMEGA_MAX = FIRMWARE_V_MAX / TURNING_RADIUS_M  # 2.635 rad/s


def node_command(commands: np.ndarray) -> np.ndarray:
    """[v, omega] (..., 2) as the TurtleBot3's ROS 2 node hands them to the OpenCR: ``static_cast<int32_t>`` of
    100 u, then times 0.01 in the firmware, so truncated toward zero (0.29 becomes 0.28: 0.29 x 100 is
    28.999...); NaN as 0."""
    u = np.nan_to_num(np.asarray(commands, dtype=float), nan=0.0)
    return np.trunc(u * 100.0) * 0.01


def requested_goals(node: np.ndarray) -> np.ndarray:
    """The firmware's wheel goals [units] (..., 2) for node commands (..., 2), before the motors' limit."""
    v = np.clip(node[..., 0], -FIRMWARE_V_MAX, FIRMWARE_V_MAX)
    half = 0.5 * WHEEL_SEPARATION_M * np.clip(node[..., 1], -FIRMWARE_OMEGA_MAX, FIRMWARE_OMEGA_MAX)
    wheels = np.stack([v - half, v + half], axis=-1)
    return np.trunc(np.clip(wheels * UNITS_PER_M_S, -FIRMWARE_WHEEL_CLAMP, FIRMWARE_WHEEL_CLAMP))
