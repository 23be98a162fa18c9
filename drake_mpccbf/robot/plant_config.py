"""``PlantConfig``: which robot ``simulate`` and the emulator drive, and its parameters (a scenario's ``plant``).

The plants themselves are in drake_mpccbf.robot.plant; the controller's model of the robot (drake_mpccbf.robot.model)
reads this configuration without importing the simulator.
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types

PLANT_MODELS = ("ideal", "turtlebot3")
OVER_LIMIT_RULES = ("reject", "clamp")
LIDAR_DRIVERS = ("ros", "ld08")
ODOMETRY_HEADINGS = ("imu", "wheels")
WHEEL_SLIP_MAX = 0.5  # |slip| beyond this is no wheel rolling on a floor


@dc.dataclass
class PlantConfig:
    """The robot that ``simulate`` and the emulator drive (drake_mpccbf.robot.plant).

    ``ideal``: eq. (1), the command applied at once and exactly within ``robot``'s box (the paper's setting).
    ``turtlebot3``: the Burger as its ROS 2 node, OpenCR firmware and XL430 motors make it; the limits are the
    firmware's and the motors' (docs/design/robot.md), the parameters below are assumptions (not published).
    """

    model: str = "ideal"  # "ideal" or "turtlebot3"
    command_latency_s: float = 0.05  # /cmd_vel sent -> the firmware has it [s]; a multiple of PLANT_TICK_S
    wheel_lag_s: float = 0.1  # first-order time constant of each wheel's speed toward its goal [s]
    over_limit: str = "reject"  # a wheel goal above the motor's Velocity Limit: "reject" (kept) or "clamp"
    velocity_limit: int = 265  # the XL430-W250's Velocity Limit register [0.229 rpm], its default
    # The odometry (turtlebot3 only; assumptions, docs/design/robot.md). wheel_slip [left, right]: the share of each
    # wheel's turned distance it does not make over the ground (slip, or a tyre under the nominal 0.033 m radius;
    # negative: over it); the odometry counts it all. gyro_bias_rad_s: the IMU's yaw-rate bias, which the
    # odometry's heading integrates with odometry_heading "imu" (the Burger's odometry.use_imu: true), not
    # with "wheels" (the heading from the wheels' difference).
    wheel_slip: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    gyro_bias_rad_s: float = 0.0
    odometry_heading: str = "imu"
    # The LiDAR (turtlebot3 only). lidar_sweep: each beam is taken from where the robot is as the sensor turns
    # (one sweep per lidar.period, the LDS-02's about 5 Hz); false: the whole scan at one instant.
    # scan_latency_s: the sweep's last beam -> the scan reaches the estimator (driver, DDS, Wi-Fi; an assumption).
    # lidar_driver: how /scan lists and stamps its beams. "ros": sensor_msgs' convention, the sensor turning
    # counter-clockwise in the order of ranges, stamped at its first beam. "ld08": ROBOTIS' LDS-02 driver, the
    # sensor turning clockwise with ranges listed counter-clockwise (ranges[0] taken last), stamped when the
    # driver publishes, lidar_stamp_delay_s after the last beam (its 10 ms poll: half of it on average, an
    # assumption; the rest of scan_latency_s is the transport). docs/design/robot.md.
    lidar_sweep: bool = True
    scan_latency_s: float = 0.03
    lidar_driver: str = "ros"
    lidar_stamp_delay_s: float = 0.005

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
