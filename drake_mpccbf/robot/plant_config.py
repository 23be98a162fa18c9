"""``PlantConfig``: which robot ``simulate`` and the emulator drive, and its parameters (a scenario's ``plant``).

The plants themselves are in drake_mpccbf.robot.plant; the controller's model of the robot (drake_mpccbf.robot.model)
reads this configuration without importing the simulator.
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types

from drake_mpccbf.errors import require
from drake_mpccbf.robot.clock import PLANT_TICK_S, PLANT_TIME_BOUNDS_S, whole_ticks

PLANT_MODELS = ("ideal", "turtlebot3")
OVER_LIMIT_RULES = ("reject", "clamp")
LIDAR_DRIVERS = ("ros", "ld08")
ODOMETRY_HEADINGS = ("imu", "wheels")
WHEEL_SLIP_MAX = 0.5  # |slip| beyond this is no wheel rolling on a floor


@dc.dataclass
class PlantConfig:
    """The robot that ``simulate`` and the emulator drive; every key but ``model`` is the turtlebot3 plant's.

    ``ideal``: eq. (1), the command applied at once and exactly within ``robot``'s box (the paper's setting).
    ``turtlebot3``: the Burger as its ROS 2 node, OpenCR firmware and XL430 motors make it (drake_mpccbf.robot.plant);
    its limits are the firmware's and the motors' (docs/design/robot.md), its times and the odometry's errors are
    assumptions, not published figures.
    """

    # The turtlebot3 plant's limits are the firmware's and the motors'; its times and odometry errors are
    # assumptions, not published figures.
    model: str = "ideal"  # ideal: eq. (1), the paper's; turtlebot3: the Burger's node, firmware and motors
    command_latency_s: float = 0.05  # /cmd_vel sent -> the firmware has it, in whole 10 ms ticks [s]
    wheel_lag_s: float = 0.1  # first-order time constant of each wheel's speed toward its goal [s]
    # reject: what the XL430 does, refusing the goal and keeping its previous one; clamp: a firmware that clamps
    # the goal to the register.
    over_limit: str = "reject"  # a wheel goal over the motor's Velocity Limit: reject (the last kept) or clamp
    velocity_limit: int = 265  # the XL430-W250's Velocity Limit register, its default [0.229 rpm]
    # Over the ground: slip, or a tyre under the nominal 0.033 m radius (negative: over it); the odometry counts
    # every turn.
    wheel_slip: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])  # [left, right]: share of a turn not made
    gyro_bias_rad_s: float = 0.0  # the IMU's yaw-rate bias, in the odometry's heading with imu [rad/s]
    odometry_heading: str = "imu"  # the odometry's heading: imu (the Burger's use_imu: true) or wheels
    lidar_sweep: bool = True  # each beam taken from where the robot is as the LDS-02 turns (false: all at once)
    scan_latency_s: float = 0.03  # the sweep's last beam -> the estimator has the scan (driver, DDS, Wi-Fi) [s]
    # ros: sensor_msgs' convention, the sensor turning counter-clockwise in the order of ranges, stamped at its
    # first beam. ld08: ROBOTIS' LDS-02 driver, the sensor turning clockwise with ranges listed counter-clockwise
    # (ranges[0] taken last), stamped when the driver publishes.
    lidar_driver: str = "ros"  # how /scan lists and stamps its beams: ros or ld08
    # Half the driver's 10 ms poll, on average; the rest of scan_latency_s is the transport.
    lidar_stamp_delay_s: float = 0.005  # with ld08: the last beam -> the driver's stamp [s]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range, or one the model does not have
        (the times on the plant's tick with the controller's period and the LiDAR's are the scenario's check)."""
        require(
            self.model in PLANT_MODELS, f"{key}.model", f"must be one of {', '.join(PLANT_MODELS)}, got '{self.model}'"
        )
        require(
            self.command_latency_s > PLANT_TIME_BOUNDS_S["command_latency_s"]  # refused below, with its bound
            or (self.command_latency_s >= 0 and whole_ticks(self.command_latency_s) is not None),
            f"{key}.command_latency_s",
            f"must be >= 0 and a multiple of the plant's {PLANT_TICK_S} s tick, got {self.command_latency_s}",
        )
        for name, longest in PLANT_TIME_BOUNDS_S.items():
            value = getattr(self, name)
            require(
                0 <= value <= longest,
                f"{key}.{name}",
                f"must be in [0, {longest}] s (a TurtleBot3's is tens of milliseconds; beyond this it is not a robot "
                f"that can be driven at 10 Hz), got {value}",
            )
        require(
            self.lidar_driver in LIDAR_DRIVERS,
            f"{key}.lidar_driver",
            f"must be one of {', '.join(LIDAR_DRIVERS)}, got '{self.lidar_driver}'",
        )
        require(
            self.lidar_driver == "ros" or self.model == "turtlebot3",
            f"{key}.lidar_driver",
            f"'{self.lidar_driver}' is modelled by the turtlebot3 plant only: the ideal robot's scan is one instant, "
            f"listed as ROS lists it (set {key}.model: turtlebot3)",
        )
        require(
            self.scan_driver() != "ld08" or 0 <= self.lidar_stamp_delay_s <= self.scan_latency_s,
            f"{key}.lidar_stamp_delay_s",
            f"must be in [0, {key}.scan_latency_s ({self.scan_latency_s} s)]: the driver stamps a scan before it is "
            f"received; got {self.lidar_stamp_delay_s}",
        )
        require(
            self.over_limit in OVER_LIMIT_RULES,
            f"{key}.over_limit",
            f"must be one of {', '.join(OVER_LIMIT_RULES)}, got '{self.over_limit}'",
        )
        require(self.velocity_limit > 0, f"{key}.velocity_limit", f"must be > 0, got {self.velocity_limit}")
        require(
            len(self.wheel_slip) == 2 and all(abs(s) < WHEEL_SLIP_MAX for s in self.wheel_slip),
            f"{key}.wheel_slip",
            f"must be [left, right], each in (-{WHEEL_SLIP_MAX}, {WHEEL_SLIP_MAX}), got {self.wheel_slip}",
        )
        require(
            self.odometry_heading in ODOMETRY_HEADINGS,
            f"{key}.odometry_heading",
            f"must be one of {', '.join(ODOMETRY_HEADINGS)}, got '{self.odometry_heading}'",
        )
        require(
            self.gyro_bias_rad_s == 0.0 or self.odometry_heading == "imu",
            f"{key}.gyro_bias_rad_s",
            f"does nothing with {key}.odometry_heading: wheels (the heading does not come from the gyro); set it to 0",
        )
        require(
            self.model == "turtlebot3" or (not any(self.wheel_slip) and self.gyro_bias_rad_s == 0.0),
            f"{key}.wheel_slip" if any(self.wheel_slip) else f"{key}.gyro_bias_rad_s",
            f"is modelled by the turtlebot3 plant only: the ideal robot's odometry is its pose (set {key}.model: "
            "turtlebot3)",
        )

    def odometry_drifts(self) -> bool:
        """Whether the odometry can leave the true pose (the turtlebot3 plant with slip, or a gyro bias it uses)."""
        gyro = self.odometry_heading == "imu" and self.gyro_bias_rad_s != 0.0
        return self.model == "turtlebot3" and (any(s != 0.0 for s in self.wheel_slip) or gyro)

    def scan_timing(self, lidar_period: float) -> tuple[float, float]:
        """(sweep duration, latency) [s] of the plant's scans: the turtlebot3's sweep takes a scan period and
        reaches the estimator ``scan_latency_s`` after its last beam; the ideal plant's is one instant, at once."""
        if self.model != "turtlebot3":
            return 0.0, 0.0
        return (lidar_period if self.lidar_sweep else 0.0), self.scan_latency_s

    def scan_driver(self) -> str:
        """How the plant's /scan lists and stamps its beams: ``lidar_driver`` on the turtlebot3 plant; the ideal
        plant's scan, one instant, is the convention's (``ros``)."""
        return self.lidar_driver if self.model == "turtlebot3" else "ros"

    def lidar_turns_clockwise(self) -> bool:
        """Whether the plant's LiDAR takes its beams clockwise, from the last listed to the first (``ld08``)."""
        return self.scan_driver() == "ld08"
