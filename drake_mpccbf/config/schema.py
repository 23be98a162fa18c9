"""The scenario's schema: the dataclasses ``yaml_load_typed`` reads a scenario into, and the checks of a tree's types.

A ``Scenario`` holds every parameter of one run: robot limits, plant, controller and planner tuning, workspace,
obstacles, LiDAR, estimator, start and goal. ``RobotLimits``, ``PlantConfig`` and ``ResponseConfig`` are the
robot's (drake_mpccbf.robot). ``check_schema`` names the first key of a YAML tree (dicts and lists) that does not
fit the schema, ``check_types`` the first field of a dataclass tree whose value is not of its type.
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types
import math
import re
import reprlib
import typing

import numpy as np

from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import ResponseConfig
from drake_mpccbf.robot.plant_config import PlantConfig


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
    # monitor must catch it, docs/design/sensor-health.md). Every summary records it.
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


QP_SOLVERS = ("osqp", "clarabel")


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


SUPPORTED_SOLVERS = ("ipopt", "snopt", "sqp")
CONTROLLER_KINDS = ("mpc_cbf", "cbf_qp")
BARRIERS = ("distance", "viability")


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
    barrier: str = "viability"  # viability: the kernel's V (viability/kernel.py); distance: h = ||p - c||^2 - R^2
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


PERCEPTION_MODES = ("lidar", "oracle")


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


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 4, 8, 8, 80, 40, 80


def shown(value: typing.Any) -> str:
    """``repr(value)``, shortened for long or deeply nested values."""
    return _REPR.repr(value)


def field_types(schema: type) -> dict[str, typing.Any]:
    """The field types of a dataclass by name (none for another type)."""
    if not dc.is_dataclass(schema):
        return {}
    hints = typing.get_type_hints(schema)
    return {f.name: hints[f.name] for f in dc.fields(schema)}


def list_item_type(schema: typing.Any) -> typing.Any:
    """The item type of ``list[T]``: T (None for a bare list)."""
    args = typing.get_args(schema)
    return args[0] if args else None


def type_name(schema: typing.Any) -> str:
    """A type's name for messages."""
    return getattr(schema, "__name__", str(schema))


def check_schema(value: typing.Any, schema: typing.Any, path: str) -> None:
    """Raise ScenarioError naming ``path`` where ``value`` does not fit ``schema``."""
    where = path or "<scenario>"
    if dc.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"'{where}' must be a mapping of {schema.__name__} keys, got {shown(value)}")
        fields = field_types(schema)
        for key, item in value.items():
            child = f"{path}.{key}" if path else str(key)
            if key not in fields:
                raise ScenarioError(f"unknown key '{child}'; known keys there: {', '.join(fields)}")
            check_schema(item, fields[key], child)
        return
    if typing.get_origin(schema) is list:
        if not isinstance(value, list):
            raise ScenarioError(f"'{where}' must be a list, got {shown(value)}")
        for index, item in enumerate(value):
            check_schema(item, list_item_type(schema), f"{path}.{index}")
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
        raise ScenarioError(f"'{where}' must be of type {type_name(schema)}, got {shown(value)}{hint}")
    if schema is float and isinstance(value, int) and not _fits_float(value):
        raise ScenarioError(f"'{where}' must be finite, got {shown(value)}")


def _fits_float(value: int) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def check_types(node: typing.Any, schema: typing.Any, path: str) -> None:
    """Raise ScenarioError naming the first field of the dataclass tree ``node`` whose value is not of its type
    (a Scenario built or changed in Python, which no YAML check has seen)."""
    where = path or "<scenario>"
    if dc.is_dataclass(schema):
        if not isinstance(node, schema):
            raise ScenarioError(f"'{where}' must be a {schema.__name__}, got {shown(node)}")
        for name, field_type in field_types(schema).items():
            check_types(getattr(node, name), field_type, f"{path}.{name}" if path else name)
    elif typing.get_origin(schema) is list:
        if not isinstance(node, list):
            raise ScenarioError(f"'{where}' must be a list, got {shown(node)}")
        for index, item in enumerate(node):
            check_types(item, list_item_type(schema), f"{path}.{index}")
    else:
        check_schema(node.item() if isinstance(node, np.generic) else node, schema, path)
