"""Scenario configuration: dataclasses loaded with ``yaml_load_typed``.

A scenario holds every parameter of one run: robot limits, controller and
planner tuning, workspace, obstacles, start and goal. Shipped scenarios live in
``drake_mpccbf/scenarios/<name>.yaml``; ``load_scenario`` takes a shipped name
or a path, applies ``dotted.key=value`` overrides, checks the YAML against the
schema (unknown keys and wrong types are errors that name the key) and then
checks the values (``validate_scenario``).
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types
import functools
import math
import numbers
import re
import reprlib
import typing
from importlib import resources
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from drake_mpccbf.dynamics import WHEEL_SEPARATION_M, saturate
from drake_mpccbf.port_values import Obstacle, ObstacleList


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the offending key."""


@dc.dataclass
class RobotLimits:
    """Actuator limits of the differential-drive robot (TurtleBot3 Burger): the input set the controller plans in.

    The box |v| <= v_max, |omega| <= omega_max, cut by the wheel limit |v| + (wheel_separation / 2) |omega| <=
    wheel_speed_max (each wheel's speed v -+ omega L / 2; the real Burger's is 0.2097 m/s, docs/plant.md).
    """

    v_max: float = 0.22  # |v| bound [m/s]
    omega_max: float = 2.84  # |omega| bound [rad/s]
    wheel_speed_max: float = math.inf  # [m/s] bound on each wheel's speed; .inf: none (the paper's box)
    wheel_separation: float = WHEEL_SEPARATION_M  # L [m] (Burger)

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

    def contains(self, u: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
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


PLANT_TICK_S = 0.01  # the turtlebot3 plant's integration step [s] (the emulator's too)


BURGER_COMPENSATED = (
    "plant.model=turtlebot3",  # the Burger: firmware, motors, latency, odometry, a sweeping LiDAR
    "robot.wheel_speed_max=0.2097",  # plan within its wheel-limit polygon
    "controller.response.lag_s=0.1",  # predict the wheels' lag
    "controller.response.latency_s=0.055",  # and the command's latency
    "controller.response.bound_error=true",  # keep the first step's condition within the prediction's bound
)
"""Overrides: the turtlebot3 plant at its defaults, with the controller's full compensation for it (docs/plant.md);
``load_scenario(name, [*BURGER_COMPENSATED, ...])``, or ``--set`` each on the command line."""


def whole_ticks(duration_s: float) -> int | None:
    """How many PLANT_TICK_S ticks ``duration_s`` [s] is, or None where it is not a whole number of them."""
    ticks = duration_s / PLANT_TICK_S
    return round(ticks) if abs(ticks - round(ticks)) < 1e-9 else None


def tick_offsets(period: float) -> list[float]:
    """The plant's ticks within one ``period`` (a multiple of PLANT_TICK_S) as event offsets [s]: systems that
    tick declare one event per offset, all with this period, so their ticks fall at the same times (Drake's
    k-th time is offset + k period) and at the samples' own."""
    return [j * PLANT_TICK_S for j in range(round(period / PLANT_TICK_S))]


ODOM_PERIOD_S = 0.05  # /odom's period [s]: the emulator's 20 Hz, and the estimator's pose samples under a sweep
# The plant's times are bounded before work: the simulated plant holds a command queue and a tick history as long
# as they are, so an unbounded one (1e6 s) exhausts memory rather than being refused.
PLANT_TIME_BOUNDS_S = {"command_latency_s": 1.0, "wheel_lag_s": 2.0, "scan_latency_s": 1.0}


@dc.dataclass
class PlantConfig:
    """The robot that ``simulate`` and the emulator drive (``drake_mpccbf.plant``).

    ``ideal``: eq. (1), the command applied at once and exactly within ``robot``'s box (the paper's setting).
    ``turtlebot3``: the Burger as its ROS 2 node, OpenCR firmware and XL430 motors make it; the limits are the
    firmware's and the motors' (docs/plant.md), the parameters below are assumptions (not published).
    """

    model: str = "ideal"  # "ideal" or "turtlebot3"
    command_latency_s: float = 0.05  # /cmd_vel sent -> the firmware has it [s]; a multiple of PLANT_TICK_S
    wheel_lag_s: float = 0.1  # first-order time constant of each wheel's speed toward its goal [s]
    over_limit: str = "reject"  # a wheel goal above the motor's Velocity Limit: "reject" (kept) or "clamp"
    velocity_limit: int = 265  # the XL430-W250's Velocity Limit register [0.229 rpm], its default
    # The odometry (turtlebot3 only; assumptions, docs/plant.md). wheel_slip [left, right]: the share of each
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
    # assumption; the rest of scan_latency_s is the transport). docs/plant.md.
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


@dc.dataclass
class Pose:
    """A planar pose in the world frame W."""

    x: float = 0.0  # [m]
    y: float = 0.0  # [m]
    theta: float = 0.0  # heading [rad]

    def as_array(self) -> np.ndarray:
        """The pose as ``[x, y, theta]``, shape (3,)."""
        return np.array([self.x, self.y, self.theta])


@dc.dataclass
class Workspace:
    """The operational set Z of eq. (23): a box on the robot position [m]."""

    x_min: float = -1.0
    x_max: float = 4.0
    y_min: float = -1.0
    y_max: float = 4.0
    walled: bool = False  # a room: the LiDAR sees closed walls ``wall_offset`` outside this box
    wall_offset: float = 0.5  # [m]

    def room_walls(self) -> list["WallConfig"]:
        """The room's walls (a closed rectangle ``wall_offset`` outside the box), or none when not walled."""
        if not self.walled:
            return []
        d = self.wall_offset
        x0, x1, y0, y1 = self.x_min - d, self.x_max + d, self.y_min - d, self.y_max + d
        return [WallConfig(points=[[x0, y0], [x1, y0], [x1, y1], [x0, y1]], closed=True)]


@dc.dataclass
class ObstacleConfig:
    """A circular obstacle moving at constant velocity (zero for static)."""

    position: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])  # at t=0 [m]
    radius: float = 0.15  # r_obs [m]
    velocity: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])  # [m/s]


@dc.dataclass
class WallConfig:
    """A wall the LiDAR sees: a polyline through ``points`` (closed: a polygon)."""

    points: list[list[float]] = dc.field(default_factory=list)  # [[x, y], ...] [m]
    closed: bool = False


@dc.dataclass
class LidarConfig:
    """A 2-D LiDAR like the LDS-02, at the robot's centre."""

    beams: int = 360  # beams per full turn
    range_min: float = 0.16  # closer returns read NaN, as on the LDS-02 [m]
    range_max: float = 8.0  # [m]
    period: float = 0.2  # scan period [s] (LDS-02: about 5 Hz)
    noise_std: float = 0.01  # Gaussian range noise [m]
    vary_beam_count: bool = True  # draw the beam count per sweep, as the real sensor does
    beam_count_spread: int = 10  # beams per sweep in [beams - spread, beams]
    dropout_probability: float = 0.0  # chance a beam with a hit reads NaN anyway
    fail_after_s: float = math.inf  # no sweep after this time [s] (a dead sensor); .inf: never
    seed: int = 0
    # A sensor noisier than estimator.measurement_std, or losing so many beams that an obstacle may be confirmed
    # only inside its keep-out, is refused before work; true simulates one on purpose (a fault study: the health
    # monitor must catch it, docs/sensor-health.md). Every summary records it.
    fault_injection: bool = False


@dc.dataclass
class EstimatorConfig:
    """Clustering, circle fitting and tracking of the LiDAR obstacle estimator."""

    cluster_gap: float = 0.1  # [m] a larger jump between neighbouring points splits clusters
    min_points: int = 4  # smaller clusters are dropped
    max_radius: float = 0.6  # [m] larger fitted circles (walls) are dropped
    max_fit_rms: float = 0.03  # [m] worse circle fits are dropped
    gate: float = 0.4  # [m] association distance between a track and a detection
    confirm_hits: int = 3  # detections before a track is published
    max_misses: int = 4  # missed scans (while visible) before a track is deleted
    acceleration_std: float = 0.05  # [m/s^2] process noise of the constant-velocity filter
    measurement_std: float = 0.01  # [m] floor on a detection's centre standard deviation
    undistort: bool = True  # place each beam of a sweep with the pose when it was taken (false: the first beam's)


@dc.dataclass
class SensorHealthConfig:
    """What a healthy LiDAR must show, and how old the controller's view may be (perception/health.py)."""

    min_return_fraction: float = 0.7  # of the beams that should return (walls, confirmed tracks), this many must
    min_expected_beams: int = 5  # with fewer beams that should return, a scan cannot be judged (open world)
    range_tolerance: float = 0.1  # [m] a return this far beyond the surface it should hit counts as missing
    max_range_noise: float = 0.02  # [m] robust std of wall returns about the expected range
    max_age_s: float = 0.5  # [s] obstacle estimates older than this leave the controller blind
    max_pose_extrapolation_s: float = 0.1  # [s] a scan newer than the pose history is placed this far at most
    blind_escape_s: float = 3.0  # [s] blind, it moves only if its last view sees an obstacle reach it sooner


@dc.dataclass
class SqpConfig:
    """The ``sqp`` solver mode: sequential QPs on the exact Hessian made convex (mpc/sqp.py)."""

    iterations: int = 1  # QP iterations per warm-started step (1 = real-time iteration)
    cold_iterations: int = 20  # the most iterations without a warm start; stops when the step is < tolerance
    tolerance: float = 1e-6  # max |step| of a converged cold start [m, rad, m/s, rad/s]
    qp_solver: str = "osqp"  # osqp (one persistent workspace) or clarabel (through MathematicalProgram)
    hessian_floor: float = 1e-6  # eigenvalues of the Lagrangian's Hessian blocks are raised to this


@dc.dataclass
class CbfQpConfig:
    """The CBF-QP baseline: min (u - u_nom)' W (u - u_nom) s.t. the linearised look-ahead DCBF."""

    lookahead: float = 0.1  # l: the barrier is taken at p + l [cos th, sin th], radius + l [m]
    weights: list[float] = dc.field(default_factory=lambda: [1.0, 0.02])  # W diagonal on [v, omega]


@dc.dataclass
class ResponseConfig:
    """The controller's model of the robot's answer to a command (drake_mpccbf.response); zeros: eq. (1).

    With a lag the MPC's state is augmented with the body velocity, and its first step starts where the robot
    will be when the command arrives. Set them to the robot's (``plant``'s, or ``drake-mpccbf fit-plant``'s).
    ``bound_error`` then also covers what the model leaves out (truncation, the firmware's loop, one Euler step
    per span), with the bound derived in docs/plant.md.
    """

    latency_s: float = 0.0  # command sent -> it takes over [s]; at most controller.dt
    lag_s: float = 0.0  # first-order time constant of [v, omega] toward the command [s]
    bound_error: bool = False  # keep the first step's (19) for every pose the model may miss (plant.error_model)


@dc.dataclass
class ControllerConfig:
    """MPC-CBF tuning, eq. (20)-(26).

    Weights are the diagonals of Q (on [x, y, theta] error), R (on the
    deviation of [v, omega] from the planner's reference input) and the
    terminal weight P (on the error at step N).
    """

    dt: float = 0.1  # sample period [s]
    horizon: int = 8  # N
    state_weights: list[float] = dc.field(default_factory=lambda: [10.0, 10.0, 1.0])
    input_weights: list[float] = dc.field(default_factory=lambda: [1.0, 0.05])
    terminal_weights: list[float] = dc.field(default_factory=lambda: [50.0, 50.0, 5.0])
    gamma: float = 0.2  # DCBF decay rate, 0 < gamma <= 1
    safety_margin: float = 0.3  # r_s added to every obstacle radius [m]
    uncertainty_sigmas: float = 3.0  # keep-out grows by this many std of an estimate's centre
    max_obstacles: int = 8  # CBF rows reserved per step; the program is built once
    drop_inactive_obstacles: bool = True  # leave out obstacles whose DCBF rows cannot bind (mpc.problem.dcbf_can_bind)
    accept_feasible_reference: bool = True  # a reference that meets eq. (21)-(26) is the optimum: no solve
    solver: str = "ipopt"  # ipopt (default), snopt (same program), or sqp (see SqpConfig)
    sqp: SqpConfig = dc.field(default_factory=SqpConfig)
    max_solve_time_s: float = 0.5  # wall-clock cap per solve [s]
    kind: str = "mpc_cbf"  # "mpc_cbf", or "cbf_qp" for the OSQP CBF-QP baseline
    barrier: str = "distance"  # distance: h = ||p - c||^2 - R^2; viability: the kernel's V (viability/kernel.py)
    cbf_qp: CbfQpConfig = dc.field(default_factory=CbfQpConfig)
    response: ResponseConfig = dc.field(default_factory=ResponseConfig)  # predict the robot's latency and lag


@dc.dataclass
class PlannerConfig:
    """Gains of the reference planner's go-to-pose law (see planning/reference.py)."""

    k_rho: float = 0.5  # distance gain [1/s]
    k_alpha: float = 1.5  # bearing gain [1/s]
    k_beta: float = 1.0  # final-heading gain [-]
    guard_margin: float = 0.15  # guard circle = keep-out circle + this [m]
    guard_distance: float = 0.6  # avoidance starts this far outside the guard circle [m]
    guard_growth_s: float = 2.0  # a moving obstacle's guard circle grows by what it covers in this [s] (<= 0.3 m)
    meeting_lead_max_s: float = 3.0  # moving obstacles are avoided where the robot would meet them, <= this ahead [s]


@dc.dataclass
class Scenario:
    """Everything one closed-loop run needs."""

    description: str = ""
    robot: RobotLimits = dc.field(default_factory=RobotLimits)
    plant: PlantConfig = dc.field(default_factory=PlantConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    workspace: Workspace = dc.field(default_factory=Workspace)
    obstacles: list[ObstacleConfig] = dc.field(default_factory=list)
    walls: list[WallConfig] = dc.field(default_factory=list)
    perception: str = "lidar"  # "lidar" (LiDAR -> estimator) or "oracle" (true obstacles)
    lidar: LidarConfig = dc.field(default_factory=LidarConfig)
    estimator: EstimatorConfig = dc.field(default_factory=EstimatorConfig)
    sensor_health: SensorHealthConfig = dc.field(default_factory=SensorHealthConfig)
    start: Pose = dc.field(default_factory=Pose)
    goal: Pose = dc.field(default_factory=Pose)
    goal_tolerance: float = 0.15  # ||z - z_f|| that counts as reached [m, rad]
    time_limit_s: float = 60.0  # simulated time after which the run stops [s]

    def all_walls(self) -> list[WallConfig]:
        """The walls the LiDAR sees: ``walls`` and, when the workspace is walled, the room's."""
        return list(self.walls) + self.workspace.room_walls()


SUPPORTED_SOLVERS = ("ipopt", "snopt", "sqp")
QP_SOLVERS = ("osqp", "clarabel")
PERCEPTION_MODES = ("lidar", "oracle")
CONTROLLER_KINDS = ("mpc_cbf", "cbf_qp")
BARRIERS = ("distance", "viability")
PLANT_MODELS = ("ideal", "turtlebot3")
OVER_LIMIT_RULES = ("reject", "clamp")
LIDAR_DRIVERS = ("ros", "ld08")
ODOMETRY_HEADINGS = ("imu", "wheels")
WHEEL_SLIP_MAX = 0.5  # |slip| beyond this is no wheel rolling on a floor
_SCENARIO_PACKAGE = "drake_mpccbf.scenarios"


WALLED_SUFFIX = "-walled"  # every shipped scenario has a variant in a room: NAME-walled


def _scenario_files() -> list[str]:
    folder = resources.files(_SCENARIO_PACKAGE)
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted: each file's, and its ``-walled`` variant."""
    return sorted(name + suffix for name in _scenario_files() for suffix in ("", WALLED_SUFFIX))


def scenario_text(name_or_path: str) -> str:
    """The YAML text of a shipped scenario name or of a file path.

    ``NAME-walled`` is shipped scenario NAME with ``workspace.walled: true``: the same run inside a room.
    """
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {name_or_path}")
        try:
            return path.read_text()
        except (UnicodeDecodeError, OSError) as error:
            raise ScenarioError(f"scenario file {name_or_path} cannot be read as text: {error}") from error
    base = name_or_path.removesuffix(WALLED_SUFFIX)
    if base not in _scenario_files():
        known = ", ".join(shipped_scenarios())
        raise ScenarioError(f"unknown scenario '{name_or_path}'; shipped scenarios: {known}")
    text = resources.files(_SCENARIO_PACKAGE).joinpath(f"{base}.yaml").read_text()
    if base == name_or_path:
        return text
    data = yaml.safe_load(text)
    data["workspace"]["walled"] = True
    data["description"] = f"{data['description']} In a room: walls {data['workspace']['wall_offset']} m outside."
    return yaml.safe_dump(data, sort_keys=False)


def load_scenario(name_or_path: str, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Load, override and validate a scenario.

    Args:
      name_or_path: a shipped scenario name (see ``shipped_scenarios``) or a YAML path.
      overrides: ``"dotted.key=value"`` strings; the value is parsed as YAML,
        list entries are addressed by index (``obstacles.0.radius=0.2``).
    """
    return parse_scenario(scenario_text(name_or_path), overrides)


def parse_scenario(text: str, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Parse YAML text into a validated ``Scenario`` (see ``load_scenario``)."""
    data = _load_yaml(text, lambda problem: f"scenario is not valid YAML: {problem}")
    if data is None or data == {}:
        raise ScenarioError("scenario is empty: the document sets no keys (write at least the start and the goal)")
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario must be a mapping of Scenario keys, got {_shown(data)}")
    for override in overrides:
        _apply_override(data, override)
    _check_schema(data, Scenario, "")
    missing = [key for key in ("start", "goal") if key not in data]
    if missing:  # their defaults coincide: a file cut short would "arrive" at once
        raise ScenarioError(
            f"'{missing[0]}' is missing: a scenario sets both the start and the goal (a truncated file?)"
        )
    scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(data))
    validate_scenario(scenario)
    return scenario


# What PyYAML's safe loader raises besides YAMLError: ValueError from tagged scalars (!!float abc,
# !!timestamp 2001-13-45), RecursionError from deep nesting; OverflowError and TypeError to be safe.
_YAML_FAILURES = (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError)


def _load_yaml(text: str, message: typing.Callable[[str], str]) -> typing.Any:
    """``yaml.safe_load(text)``; any failure is a ScenarioError whose text is ``message(problem)``."""
    try:
        return yaml.safe_load(text)
    except _YAML_FAILURES as error:
        raise ScenarioError(message(_yaml_problem(error))) from error


def _yaml_problem(error: Exception) -> str:
    if isinstance(error, yaml.MarkedYAMLError) and error.problem:
        mark = error.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        return f"{error.problem}{where}"
    return " ".join(str(error).split()) or type(error).__name__


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 4, 8, 8, 80, 40, 80


def _shown(value: typing.Any) -> str:
    """``repr(value)``, shortened for long or deeply nested values."""
    return _REPR.repr(value)


def dump_scenario(scenario: Scenario) -> str:
    """The full YAML of a scenario, every key written out."""
    return yaml_dump_typed(scenario)


def _apply_override(data: dict, override: str) -> None:
    key, sep, value_text = override.partition("=")
    if not sep or not key:
        raise ScenarioError(f"override '{override}' is not of the form dotted.key=value")
    value = _load_yaml(
        value_text, lambda problem: f"override '{key}': the value {_shown(value_text)} is not valid YAML ({problem})"
    )
    parts = key.split(".")
    node: typing.Any = data
    schema: typing.Any = Scenario
    for depth, part in enumerate(parts):
        path = ".".join(parts[: depth + 1])
        parent = ".".join(parts[:depth])
        slot: int | str
        if typing.get_origin(schema) is list:
            if not isinstance(node, list):
                raise ScenarioError(f"override key '{path}': '{parent}' is not a list")
            if not re.fullmatch(r"[0-9]+", part):
                raise ScenarioError(f"override key '{path}': '{part}' is not a list index")
            if int(part) >= len(node):
                raise ScenarioError(f"override key '{path}': index out of range (length {len(node)})")
            slot, schema = int(part), _list_item_type(schema)
        elif dc.is_dataclass(schema):
            if not isinstance(node, dict):
                raise ScenarioError(f"override key '{path}': '{parent}' is not a mapping")
            fields = _fields(schema)
            if part not in fields:
                raise ScenarioError(f"override key '{path}' is unknown; known keys there: {', '.join(fields)}")
            slot, schema = part, fields[part]
            if depth < len(parts) - 1 and part not in node:
                node[part] = [] if typing.get_origin(schema) is list else {}
        else:
            raise ScenarioError(f"override key '{path}': '{parent}' is a {_type_name(schema)}, it has no keys")
        if depth == len(parts) - 1:
            node[slot] = value
        else:
            node = node[slot]


def _fields(schema: type) -> dict[str, typing.Any]:
    if not dc.is_dataclass(schema):
        return {}
    hints = typing.get_type_hints(schema)
    return {f.name: hints[f.name] for f in dc.fields(schema)}


def _list_item_type(schema: typing.Any) -> typing.Any:
    args = typing.get_args(schema)
    return args[0] if args else None


def _type_name(schema: typing.Any) -> str:
    return getattr(schema, "__name__", str(schema))


def _check_schema(value: typing.Any, schema: typing.Any, path: str) -> None:
    """Raise ScenarioError naming ``path`` where ``value`` does not fit ``schema``."""
    where = path or "<scenario>"
    if dc.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"'{where}' must be a mapping of {schema.__name__} keys, got {_shown(value)}")
        fields = _fields(schema)
        for key, item in value.items():
            child = f"{path}.{key}" if path else str(key)
            if key not in fields:
                raise ScenarioError(f"unknown key '{child}'; known keys there: {', '.join(fields)}")
            _check_schema(item, fields[key], child)
        return
    if typing.get_origin(schema) is list:
        if not isinstance(value, list):
            raise ScenarioError(f"'{where}' must be a list, got {_shown(value)}")
        for index, item in enumerate(value):
            _check_schema(item, _list_item_type(schema), f"{path}.{index}")
        return
    ok = {
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        str: isinstance(value, str),
        bool: isinstance(value, bool),
    }.get(schema, True)
    if not ok:
        hint = ""
        if schema is float and isinstance(value, str) and re.fullmatch(r"[-+]?[0-9.]+[eE][-+]?[0-9]+", value):
            hint = f" (YAML reads {value} as text: write it with a point and a signed exponent, e.g. 1.0e+9)"
        raise ScenarioError(f"'{where}' must be of type {_type_name(schema)}, got {_shown(value)}{hint}")
    if schema is float and isinstance(value, int) and not _fits_float(value):
        raise ScenarioError(f"'{where}' must be finite, got {_shown(value)}")


def _fits_float(value: int) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _require(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"'{key}' {message}")


# Floats that may be +inf; every other float must be finite.
_INFINITY_ALLOWED = {"lidar.fail_after_s": "or .inf (never)", "robot.wheel_speed_max": "or .inf (no wheel limit)"}
_INT64 = 2**63


def _check_numbers(node: typing.Any, path: str = "") -> None:
    """Raise ScenarioError naming the first field of the dataclass tree ``node`` holding a NaN, an infinity
    (only the keys of ``_INFINITY_ALLOWED`` may be +inf) or an integer beyond 64 bits.

    A list of numbers (``obstacles.0.position``, ``walls.0.points``) is named by its field key; a list of
    dataclasses (``obstacles``) by each entry's index.
    """
    for field in dc.fields(node):
        key = f"{path}{field.name}"
        value = getattr(node, field.name)
        if dc.is_dataclass(value):
            _check_numbers(value, f"{key}.")
        elif isinstance(value, list) and value and all(dc.is_dataclass(item) for item in value):
            for index, item in enumerate(value):
                _check_numbers(item, f"{key}.{index}.")
        elif (problem := _number_problem(value, key in _INFINITY_ALLOWED)) is not None:
            suffix = f" {_INFINITY_ALLOWED[key]}" if key in _INFINITY_ALLOWED and problem == "must be finite" else ""
            raise ScenarioError(f"'{key}' {problem}{suffix}, got {_shown(value)}")


def _number_problem(value: typing.Any, infinity_allowed: bool) -> str | None:
    """What is wrong with the numbers in ``value`` (a number or a nested list of them), or None."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return next((p for item in value if (p := _number_problem(item, False)) is not None), None)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    if isinstance(value, numbers.Integral):
        return None if -_INT64 <= int(value) < _INT64 else "must be a 64-bit integer"
    if math.isfinite(value) or (infinity_allowed and value == math.inf):
        return None
    return "must be finite"


def _check_lidar_detection(s: Scenario) -> None:
    """Reject a LiDAR that may confirm some obstacle only inside its keep-out circle (plus one step's travel).

    At least ``beams`` = lidar.beams (less lidar.beam_count_spread when the count varies) hit the turn,
    ``spacing`` = 2 pi / beams apart; an obstacle of radius r at centre distance d gets at least
    n(d) = floor(2 asin(r / d) / spacing) of them while its surface is within lidar.range_max. A scan detects it
    when estimator.min_points of those return, each lost with lidar.dropout_probability p (independently): with
    chance P(Binomial(n(d), 1 - p) >= min_points). Scans come every lidar.period, the gap closing by
    (v_max + |velocity|) lidar.period between two, from the farthest distance d_det at which n(d) >= min_points.
    A track is confirmed at estimator.confirm_hits detections and a tentative one dies at its second scan in a row
    without one (``_confirmation_probability``). A confirmation counts if it comes while the gap, one more scan's
    closing later, still leaves the keep-out radius r + safety_margin plus the stopping distance v_max dt. The
    chance of that must be at least ``DETECTION_CONFIDENCE``. With p = 0 this is the deterministic rule:
    confirmed at d_det - (v_max + |velocity|) confirm_hits period. Range noise is bounded by ``_check_lidar_noise``.
    """
    if s.perception != "lidar":
        return
    li, e, c, v_max = s.lidar, s.estimator, s.controller, s.robot.v_max
    beams = li.beams - (li.beam_count_spread if li.vary_beam_count else 0)
    spacing = 2.0 * math.pi / beams
    half_angle = e.min_points * math.pi / beams  # half the angle min_points beams span
    confirm_s = e.confirm_hits * li.period
    stopping = v_max * c.dt
    fewest = "lidar.beams - lidar.beam_count_spread" if li.vary_beam_count else "lidar.beams"
    sources = (
        f"from {fewest} = {beams} beams, lidar.range_max, estimator.min_points, "
        "estimator.confirm_hits x lidar.period, robot.v_max, controller.safety_margin, controller.dt"
    )
    returns = 1.0 - li.dropout_probability
    for i, o in enumerate(s.obstacles):
        r, speed = o.radius, math.hypot(*o.velocity)
        if half_angle >= math.pi / 2:
            raise ScenarioError(
                f"'lidar.beams' is too few for obstacles.{i}: no distance puts estimator.min_points "
                f"({e.min_points}) of {beams} beams on it, it is never detected ({sources}, obstacles.{i})"
            )
        by_beams, by_range = r / math.sin(half_angle), li.range_max + r
        detected = min(by_beams, by_range)
        closing = (v_max + speed) * li.period
        keep_out = r + c.safety_margin
        confirmed = detected - (v_max + speed) * confirm_s
        if not confirmed >= keep_out + stopping:
            key, what = ("lidar.range_max", "too short") if by_range < by_beams else ("lidar.beams", "too few")
            raise ScenarioError(
                f"'{key}' is {what} for obstacles.{i}: it is first confirmed at {confirmed:.2f} m "
                f"(detected at {detected:.2f} m, less ({v_max:.2f} + {speed:.2f} m/s) x {confirm_s:.2f} s "
                f"confirmation), inside its keep-out {keep_out:.2f} m + stopping {stopping:.3f} m "
                f"({sources}, obstacles.{i})"
            )
        if returns == 1.0 or li.fault_injection:
            continue
        chances: list[float] = []
        gap = detected
        while gap - closing >= keep_out + stopping - 1e-12 and len(chances) < _MOST_SCANS:
            n = min(beams, math.floor(2.0 * math.asin(min(r / gap, 1.0)) / spacing + 1e-9))
            chances.append(_detection_chance(n, e.min_points, returns) if gap - r <= li.range_max else 0.0)
            gap -= closing
        probability = _confirmation_probability(chances, e.confirm_hits)
        if probability < DETECTION_CONFIDENCE:
            raise ScenarioError(
                f"'lidar.dropout_probability' ({li.dropout_probability}) is too high for obstacles.{i}: it is "
                f"confirmed before its keep-out {keep_out:.2f} m + stopping {stopping:.3f} m with probability "
                f"{probability:.4f} < {DETECTION_CONFIDENCE} ({len(chances)} scans from {detected:.2f} m, each "
                f"detecting it when estimator.min_points ({e.min_points}) of its beams return; {sources}, "
                f"obstacles.{i}; lidar.fault_injection: true simulates such a sensor on purpose)"
            )


DETECTION_CONFIDENCE = 0.999  # the chance, per obstacle, that the LiDAR confirms it before its keep-out is reached
_FIT_NOISE_ROOM = 1.5  # a circle fit's RMS is about the range noise: max_fit_rms must leave 50 % of room
_WALL_NOISE_ROOM = 1.5  # the measured wall noise scatters about noise_std: max_range_noise must leave 50 % of room


def _check_lidar_noise(s: Scenario) -> None:
    """Refuse a simulated LiDAR noisier than the estimator and the health check are set for.

    The estimator takes ``estimator.measurement_std`` as the floor on a detection's centre std: a noisier
    sensor would make a confident wrong track. A circle fit worse than ``estimator.max_fit_rms`` is dropped: a
    noise near it loses detections. The health check calls a room's scan unhealthy when its wall noise exceeds
    ``sensor_health.max_range_noise``: a sensor that noisy would leave the robot blind for ever.
    """
    if s.perception != "lidar" or s.lidar.fault_injection:
        return
    noise, e, h = s.lidar.noise_std, s.estimator, s.sensor_health
    _require(
        noise <= e.measurement_std,
        "lidar.noise_std",
        f"must be <= estimator.measurement_std ({e.measurement_std} m), the noise the estimator's tracks assume; "
        f"got {noise} (raise estimator.measurement_std with it; lidar.fault_injection: true simulates such a sensor "
        "on purpose)",
    )
    _require(
        _FIT_NOISE_ROOM * noise <= e.max_fit_rms,
        "lidar.noise_std",
        f"must be <= estimator.max_fit_rms / {_FIT_NOISE_ROOM:g} ({e.max_fit_rms / _FIT_NOISE_ROOM:.4g} m), or "
        f"circle fits of obstacles are dropped as bad; got {noise}",
    )
    _require(
        not s.all_walls() or _WALL_NOISE_ROOM * noise <= h.max_range_noise,
        "lidar.noise_std",
        f"must be <= sensor_health.max_range_noise / {_WALL_NOISE_ROOM:g} "
        f"({h.max_range_noise / _WALL_NOISE_ROOM:.4g} m) in a room, or its scans read as unhealthy and the robot "
        f"never moves; got {noise}",
    )


def _confirmation_probability(detections: list[float], confirm_hits: int) -> float:
    """The chance that a track is confirmed within the scans whose detection chances are ``detections``.

    A track starts at a detection, is confirmed at ``confirm_hits`` detections, and dies (a tentative track, as
    perception/tracker.py) at its second scan in a row without one; with no track, a scan without a detection
    only waits. A Markov chain over (hits, misses in a row).
    """
    alive = {(0, 0): 1.0}  # (hits, misses in a row) -> probability
    confirmed = 0.0
    for q in detections:
        step: dict[tuple[int, int], float] = {}
        for (hits, misses), p in alive.items():
            seen = (hits + 1, 0)
            if seen[0] >= confirm_hits:
                confirmed += p * q
            else:
                step[seen] = step.get(seen, 0.0) + p * q
            unseen = (0, 0) if hits == 0 or misses + 1 >= 2 else (hits, misses + 1)
            step[unseen] = step.get(unseen, 0.0) + p * (1.0 - q)
        alive = step
    return confirmed


_MOST_SCANS = 2000  # scans judged per approach: fewer only lowers the chance (so the check stays conservative)


@functools.cache
def _detection_chance(n: int, k: int, p: float) -> float:
    """P(Binomial(n, p) >= k): a scan with n beams on the obstacle, each returning with chance p, detects it."""
    return sum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k, n + 1)) if n >= k else 0.0


def _check_plant(plant: PlantConfig, dt: float, lidar: LidarConfig) -> None:
    _require(
        plant.model in PLANT_MODELS, "plant.model", f"must be one of {', '.join(PLANT_MODELS)}, got '{plant.model}'"
    )
    _require(
        plant.model == "ideal" or (whole_ticks(dt) or 0) >= 1,
        "controller.dt",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick, got {dt}",
    )
    _require(
        plant.command_latency_s > PLANT_TIME_BOUNDS_S["command_latency_s"]  # refused below, with its bound
        or (plant.command_latency_s >= 0 and whole_ticks(plant.command_latency_s) is not None),
        "plant.command_latency_s",
        f"must be >= 0 and a multiple of the plant's {PLANT_TICK_S} s tick, got {plant.command_latency_s}",
    )
    for key, longest in PLANT_TIME_BOUNDS_S.items():
        value = getattr(plant, key)
        _require(
            0 <= value <= longest,
            f"plant.{key}",
            f"must be in [0, {longest}] s (a TurtleBot3's is tens of milliseconds; beyond this it is not a robot "
            f"that can be driven at 10 Hz), got {value}",
        )
    _require(
        plant.lidar_driver in LIDAR_DRIVERS,
        "plant.lidar_driver",
        f"must be one of {', '.join(LIDAR_DRIVERS)}, got '{plant.lidar_driver}'",
    )
    _require(
        plant.scan_driver() != "ld08" or 0 <= plant.lidar_stamp_delay_s <= plant.scan_latency_s,
        "plant.lidar_stamp_delay_s",
        f"must be in [0, plant.scan_latency_s ({plant.scan_latency_s} s)]: the driver stamps a scan before it is "
        f"received; got {plant.lidar_stamp_delay_s}",
    )
    _require(
        plant.scan_timing(lidar.period) == (0.0, 0.0) or (whole_ticks(lidar.period) or 0) >= 1,
        "lidar.period",
        f"must be a positive multiple of the turtlebot3 plant's {PLANT_TICK_S} s tick (its LiDAR sweeps in ticks), "
        f"got {lidar.period}",
    )
    _require(
        plant.over_limit in OVER_LIMIT_RULES,
        "plant.over_limit",
        f"must be one of {', '.join(OVER_LIMIT_RULES)}, got '{plant.over_limit}'",
    )
    _require(plant.velocity_limit > 0, "plant.velocity_limit", f"must be > 0, got {plant.velocity_limit}")
    _require(
        len(plant.wheel_slip) == 2 and all(abs(s) < WHEEL_SLIP_MAX for s in plant.wheel_slip),
        "plant.wheel_slip",
        f"must be [left, right], each in (-{WHEEL_SLIP_MAX}, {WHEEL_SLIP_MAX}), got {plant.wheel_slip}",
    )
    _require(
        plant.odometry_heading in ODOMETRY_HEADINGS,
        "plant.odometry_heading",
        f"must be one of {', '.join(ODOMETRY_HEADINGS)}, got '{plant.odometry_heading}'",
    )
    _require(
        plant.gyro_bias_rad_s == 0.0 or plant.odometry_heading == "imu",
        "plant.gyro_bias_rad_s",
        "does nothing with plant.odometry_heading: wheels (the heading does not come from the gyro); set it to 0",
    )
    _require(
        plant.model == "turtlebot3" or (not any(plant.wheel_slip) and plant.gyro_bias_rad_s == 0.0),
        "plant.wheel_slip" if any(plant.wheel_slip) else "plant.gyro_bias_rad_s",
        "is modelled by the turtlebot3 plant only: the ideal robot's odometry is its pose (set plant.model: "
        "turtlebot3)",
    )


def _check_types(node: typing.Any, schema: typing.Any, path: str) -> None:
    """Raise ScenarioError naming the first field of the dataclass tree ``node`` whose value is not of its type
    (a Scenario built or changed in Python, which no YAML check has seen)."""
    where = path or "<scenario>"
    if dc.is_dataclass(schema):
        if not isinstance(node, schema):
            raise ScenarioError(f"'{where}' must be a {schema.__name__}, got {_shown(node)}")
        for name, field_type in _fields(schema).items():
            _check_types(getattr(node, name), field_type, f"{path}.{name}" if path else name)
    elif typing.get_origin(schema) is list:
        if not isinstance(node, list):
            raise ScenarioError(f"'{where}' must be a list, got {_shown(node)}")
        for index, item in enumerate(node):
            _check_types(item, _list_item_type(schema), f"{path}.{index}")
    else:
        _check_schema(node.item() if isinstance(node, np.generic) else node, schema, path)


# Sizes beyond these build arrays no machine holds (a horizon of 1600 already takes 1.7 GB and 9 s).
SIZE_BOUNDS = {"controller.horizon": 200, "controller.max_obstacles": 100, "lidar.beams": 100_000}


def validate_scenario(scenario: Scenario) -> None:
    """Check the values of a scenario; raise ScenarioError naming the key."""
    s = scenario
    if not isinstance(s, Scenario):
        raise ScenarioError(f"a Scenario is needed (load_scenario(name) makes one), got {_shown(s)}")
    _check_types(s, Scenario, "")
    _check_numbers(s)  # first: a NaN or an infinity is named where it is, not by a check that trips over it
    _require(s.robot.v_max > 0, "robot.v_max", f"must be > 0, got {s.robot.v_max}")
    _require(s.robot.omega_max > 0, "robot.omega_max", f"must be > 0, got {s.robot.omega_max}")
    _require(
        s.robot.wheel_speed_max > 0, "robot.wheel_speed_max", f"must be > 0 (.inf: none), got {s.robot.wheel_speed_max}"
    )
    _require(s.robot.wheel_separation > 0, "robot.wheel_separation", f"must be > 0, got {s.robot.wheel_separation}")
    c = s.controller
    _require(c.dt > 0, "controller.dt", f"must be > 0, got {c.dt}")
    _check_plant(s.plant, c.dt, s.lidar)
    for key, largest in SIZE_BOUNDS.items():
        section, name = key.split(".")
        value = getattr(getattr(s, section), name)
        _require(value <= largest, key, f"must be <= {largest} (the arrays it sizes would not fit), got {value}")
    _require(c.horizon >= 1, "controller.horizon", f"(N) must be >= 1, got {c.horizon}")
    _require(0 < c.gamma <= 1, "controller.gamma", f"must be in (0, 1], got {c.gamma}")
    _require(c.safety_margin >= 0, "controller.safety_margin", f"must be >= 0, got {c.safety_margin}")
    _require(c.max_obstacles >= 1, "controller.max_obstacles", f"must be >= 1, got {c.max_obstacles}")
    _require(c.max_solve_time_s > 0, "controller.max_solve_time_s", f"must be > 0, got {c.max_solve_time_s}")
    _require(
        c.solver in SUPPORTED_SOLVERS,
        "controller.solver",
        f"must be one of {', '.join(SUPPORTED_SOLVERS)}, got '{c.solver}'",
    )
    _require(c.sqp.iterations >= 1, "controller.sqp.iterations", f"must be >= 1, got {c.sqp.iterations}")
    _require(
        c.sqp.cold_iterations >= c.sqp.iterations,
        "controller.sqp.cold_iterations",
        f"must be >= controller.sqp.iterations ({c.sqp.iterations}), got {c.sqp.cold_iterations}",
    )
    _require(c.sqp.tolerance > 0, "controller.sqp.tolerance", f"must be > 0, got {c.sqp.tolerance}")
    _require(c.sqp.hessian_floor > 0, "controller.sqp.hessian_floor", f"must be > 0, got {c.sqp.hessian_floor}")
    _require(
        c.sqp.qp_solver in QP_SOLVERS,
        "controller.sqp.qp_solver",
        f"must be one of {', '.join(QP_SOLVERS)}, got '{c.sqp.qp_solver}'",
    )
    _require(
        c.kind in CONTROLLER_KINDS, "controller.kind", f"must be one of {', '.join(CONTROLLER_KINDS)}, got '{c.kind}'"
    )
    _require(c.barrier in BARRIERS, "controller.barrier", f"must be one of {', '.join(BARRIERS)}, got '{c.barrier}'")
    r = c.response
    _require(
        0 <= r.latency_s <= c.dt,
        "controller.response.latency_s",
        f"must be in [0, controller.dt ({c.dt} s)]: one command in flight; got {r.latency_s}",
    )
    _require(r.lag_s >= 0, "controller.response.lag_s", f"must be >= 0, got {r.lag_s}")
    _require(c.cbf_qp.lookahead >= 0, "controller.cbf_qp.lookahead", f"must be >= 0, got {c.cbf_qp.lookahead}")
    _require(
        len(c.cbf_qp.weights) == 2 and min(c.cbf_qp.weights) > 0,
        "controller.cbf_qp.weights",
        f"must be 2 entries > 0, got {c.cbf_qp.weights}",
    )
    for key, weights, size in (
        ("controller.state_weights", c.state_weights, 3),
        ("controller.input_weights", c.input_weights, 2),
        ("controller.terminal_weights", c.terminal_weights, 3),
    ):
        _require(len(weights) == size, key, f"must have {size} entries, got {len(weights)}")
        _require(all(w >= 0 for w in weights), key, f"entries must be >= 0, got {weights}")
    _require(min(c.input_weights) > 0, "controller.input_weights", "entries must be > 0 (R positive definite)")
    for key in ("k_rho", "k_alpha", "k_beta", "guard_distance"):
        gain = getattr(s.planner, key)
        _require(gain > 0, f"planner.{key}", f"must be > 0, got {gain}")
    _require(s.planner.guard_margin >= 0, "planner.guard_margin", f"must be >= 0, got {s.planner.guard_margin}")
    for key in ("guard_growth_s", "meeting_lead_max_s"):
        value = getattr(s.planner, key)
        _require(value >= 0, f"planner.{key}", f"must be >= 0, got {value}")
    w = s.workspace
    _require(w.x_min < w.x_max, "workspace.x_max", f"must be > workspace.x_min ({w.x_min}), got {w.x_max}")
    _require(w.y_min < w.y_max, "workspace.y_max", f"must be > workspace.y_min ({w.y_min}), got {w.y_max}")
    for i, o in enumerate(s.obstacles):
        _require(len(o.position) == 2, f"obstacles.{i}.position", f"must be [x, y], got {o.position}")
        _require(len(o.velocity) == 2, f"obstacles.{i}.velocity", f"must be [vx, vy], got {o.velocity}")
        _require(o.radius > 0, f"obstacles.{i}.radius", f"must be > 0, got {o.radius}")
    for key, pose in (("start", s.start), ("goal", s.goal)):
        _require(
            w.x_min <= pose.x <= w.x_max and w.y_min <= pose.y <= w.y_max,
            key,
            f"({pose.x}, {pose.y}) lies outside the workspace",
        )
    for i, o in enumerate(s.obstacles):
        keep_out = o.radius + c.safety_margin
        start_gap = math.dist((s.start.x, s.start.y), o.position)
        _require(
            start_gap > keep_out,
            "start",
            f"lies inside the keep-out circle of obstacles.{i} "
            f"(distance {start_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
        )
        if not any(o.velocity):
            goal_gap = math.dist((s.goal.x, s.goal.y), o.position)
            _require(
                goal_gap > keep_out,
                "goal",
                f"lies inside the keep-out circle of static obstacles.{i} "
                f"(distance {goal_gap:.3f} m <= {keep_out:.3f} m = radius + controller.safety_margin)",
            )
    _require(
        s.perception in PERCEPTION_MODES,
        "perception",
        f"must be one of {', '.join(PERCEPTION_MODES)}, got '{s.perception}'",
    )
    _require(c.uncertainty_sigmas >= 0, "controller.uncertainty_sigmas", f"must be >= 0, got {c.uncertainty_sigmas}")
    li = s.lidar
    _require(li.beams >= 8, "lidar.beams", f"must be >= 8, got {li.beams}")
    _require(li.range_min >= 0, "lidar.range_min", f"must be >= 0, got {li.range_min}")
    _require(li.range_min < li.range_max, "lidar.range_max", f"must be > lidar.range_min >= 0, got {li.range_max}")
    _require(li.period > 0, "lidar.period", f"must be > 0, got {li.period}")
    _require(li.noise_std >= 0, "lidar.noise_std", f"must be >= 0, got {li.noise_std}")
    _require(0 <= li.beam_count_spread < li.beams, "lidar.beam_count_spread", "must be in [0, lidar.beams)")
    _require(0 <= li.dropout_probability < 1, "lidar.dropout_probability", "must be in [0, 1)")
    _require(li.fail_after_s >= 0, "lidar.fail_after_s", f"must be >= 0 (.inf: never), got {li.fail_after_s}")
    _require(li.seed >= 0, "lidar.seed", f"must be >= 0 (a numpy seed), got {li.seed}")
    e = s.estimator
    for key in ("cluster_gap", "max_radius", "max_fit_rms", "gate", "acceleration_std", "measurement_std"):
        _require(getattr(e, key) > 0, f"estimator.{key}", f"must be > 0, got {getattr(e, key)}")
    for key in ("min_points", "confirm_hits", "max_misses"):
        _require(getattr(e, key) >= 1, f"estimator.{key}", f"must be >= 1, got {getattr(e, key)}")
    _require(e.min_points >= 3, "estimator.min_points", f"must be >= 3 to fit a circle, got {e.min_points}")
    for i, wall in enumerate(s.walls):
        _require(len(wall.points) >= 2, f"walls.{i}.points", "needs at least 2 points")
        _require(all(len(p) == 2 for p in wall.points), f"walls.{i}.points", "entries must be [x, y]")
    _require(s.goal_tolerance > 0, "goal_tolerance", f"must be > 0, got {s.goal_tolerance}")
    h = s.sensor_health
    _require(
        0 <= h.min_return_fraction <= 1,
        "sensor_health.min_return_fraction",
        f"must be in [0, 1], got {h.min_return_fraction}",
    )
    _require(h.min_expected_beams >= 1, "sensor_health.min_expected_beams", f"must be >= 1, got {h.min_expected_beams}")
    for key in ("range_tolerance", "max_range_noise", "max_age_s"):
        _require(getattr(h, key) > 0, f"sensor_health.{key}", f"must be > 0, got {getattr(h, key)}")
    if s.perception == "lidar":
        # A scan waits up to one period (a turning one's estimate is held at its last beam, which arrives
        # plant.scan_latency_s later), and its estimate reaches the controller a dt later.
        latency = s.plant.scan_timing(s.lidar.period)[1]
        oldest = s.lidar.period + latency + c.dt
        _require(
            h.max_age_s > oldest + 1e-9,
            "sensor_health.max_age_s",
            f"must exceed lidar.period + controller.dt{' + plant.scan_latency_s' if latency else ''} ({oldest:g} s), "
            f"the age of every estimate at its oldest, or a working LiDAR leaves the robot blind; got {h.max_age_s}",
        )
    _require(
        h.max_pose_extrapolation_s >= 0,
        "sensor_health.max_pose_extrapolation_s",
        f"must be >= 0, got {h.max_pose_extrapolation_s}",
    )
    _require(h.blind_escape_s >= 0, "sensor_health.blind_escape_s", f"must be >= 0, got {h.blind_escape_s}")
    _require(s.workspace.wall_offset > 0, "workspace.wall_offset", f"must be > 0, got {s.workspace.wall_offset}")
    _require(s.time_limit_s > 0, "time_limit_s", f"must be > 0, got {s.time_limit_s}")
    _check_lidar_noise(s)
    _check_lidar_detection(s)


def true_obstacles(configs: list[ObstacleConfig], t: float) -> ObstacleList:
    """A scenario's obstacles at time t [s], moving at constant velocity; ids are list indices."""
    return ObstacleList(
        stamp=t,
        obstacles=tuple(
            Obstacle(
                p_WO=np.asarray(o.position, dtype=float) + t * np.asarray(o.velocity, dtype=float),
                radius=o.radius,
                v_WO=np.asarray(o.velocity, dtype=float),
                track_id=i,
            )
            for i, o in enumerate(configs)
        ),
    )
