"""The scenario's schema: the dataclasses ``yaml_load_typed`` reads a scenario into, each with the ``check`` of its
own values, and the checks of a tree's types.

A ``Scenario`` holds every parameter of one run: robot limits, plant, controller and planner tuning, workspace,
obstacles, LiDAR, estimator, start and goal. ``RobotLimits``, ``PlantConfig`` and ``ResponseConfig`` are the
robot's (drake_mpccbf.robot). ``check_schema`` names the first key of a YAML tree (dicts and lists) that does not
fit the schema, ``check_types`` the first field of a dataclass tree whose value is not of its type.

The defaults are the shipped scenarios' values; a scenario is a delta on them. The schema is the only place a
parameter is explained: each field's trailing comment says what it is, ending with its unit in brackets where it
has one, and comment lines right above a field add detail. config/parameters.py reads them into the parameter
table of docs/guide/scenarios.md and the comments of ``drake-mpccbf show-scenario``.
"""

import dataclasses as dc  # no "from __future__ import annotations": yaml_load_typed reads field types
import math
import re
import reprlib
import typing

import numpy as np

from drake_mpccbf.errors import ScenarioError, require
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import ResponseConfig
from drake_mpccbf.robot.plant_config import PlantConfig


@dc.dataclass
class Pose:
    """A planar pose in the world frame W (on a real robot: its odometry frame, ``odom``)."""

    x: float = 0.0  # position along the x axis [m]
    y: float = 0.0  # position along the y axis [m]
    theta: float = 0.0  # heading, counter-clockwise from the x axis [rad]

    def as_array(self) -> np.ndarray:
        """The pose as ``[x, y, theta]``, shape (3,)."""
        return np.array([self.x, self.y, self.theta])


@dc.dataclass
class Workspace:
    """The operational set Z of eq. (23): a box the MPC keeps the robot's predicted positions in."""

    x_min: float = -1.0  # the box's lower x bound [m]
    x_max: float = 4.0  # its upper x bound [m]
    y_min: float = -1.0  # its lower y bound [m]
    y_max: float = 4.0  # its upper y bound [m]
    # Walls are what a scan's health is judged by (docs/design/sensor-health.md): give a scenario its room's.
    walled: bool = False  # a room: the LiDAR sees closed walls wall_offset outside the box
    wall_offset: float = 0.5  # how far outside the box the room's walls stand [m]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for an empty box or a wall offset that is not positive."""
        require(self.x_min < self.x_max, f"{key}.x_max", f"must be > {key}.x_min ({self.x_min}), got {self.x_max}")
        require(self.y_min < self.y_max, f"{key}.y_max", f"must be > {key}.y_min ({self.y_min}), got {self.y_max}")
        require(self.wall_offset > 0, f"{key}.wall_offset", f"must be > 0, got {self.wall_offset}")

    def room_walls(self) -> list["WallConfig"]:
        """The room's walls (a closed rectangle ``wall_offset`` outside the box), or none when not walled."""
        if not self.walled:
            return []
        d = self.wall_offset
        x0, x1, y0, y1 = self.x_min - d, self.x_max + d, self.y_min - d, self.y_max + d
        return [WallConfig(points=[[x0, y0], [x1, y0], [x1, y1], [x0, y1]], closed=True)]


@dc.dataclass
class ObstacleConfig:
    """A circular obstacle moving at constant velocity."""

    position: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])  # its centre [x, y] at t = 0 [m]
    radius: float = 0.15  # r_obs [m]
    velocity: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])  # [vx, vy]; zero: static [m/s]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a position or velocity that is no 2-vector, or a radius
        that is not positive."""
        require(len(self.position) == 2, f"{key}.position", f"must be [x, y], got {self.position}")
        require(len(self.velocity) == 2, f"{key}.velocity", f"must be [vx, vy], got {self.velocity}")
        require(self.radius > 0, f"{key}.radius", f"must be > 0, got {self.radius}")


@dc.dataclass
class WallConfig:
    """A wall the LiDAR sees: a polyline (the controller avoids obstacles, and keeps to the workspace)."""

    points: list[list[float]] = dc.field(default_factory=list)  # its vertices [[x, y], ...] [m]
    closed: bool = False  # the last vertex joins the first: a polygon

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.points unless they are two or more [x, y]."""
        require(len(self.points) >= 2, f"{key}.points", "needs at least 2 points")
        require(all(len(p) == 2 for p in self.points), f"{key}.points", "entries must be [x, y]")


@dc.dataclass
class LidarConfig:
    """The simulated 2-D LiDAR, like the Burger's LDS-02, at the robot's centre."""

    beams: int = 360  # beams per full turn
    range_min: float = 0.16  # closer surfaces read NaN, as on the LDS-02 [m]
    range_max: float = 8.0  # farther ones read NaN [m]
    period: float = 0.2  # one sweep per period (the LDS-02: about 5 Hz) [s]
    noise_std: float = 0.01  # Gaussian range noise, one standard deviation [m]
    vary_beam_count: bool = True  # draw each sweep's beam count, as the real sensor does
    beam_count_spread: int = 10  # a sweep has between beams - spread and beams beams
    dropout_probability: float = 0.0  # chance that a beam that hits reads NaN anyway (fault injection)
    fail_after_s: float = math.inf  # no sweep after this time (a dead sensor); .inf: never [s]
    seed: int = 0  # seeds the noise, the beam counts and the dropouts
    # A sensor noisier than estimator.measurement_std, or losing so many beams that an obstacle may be confirmed
    # only inside its keep-out, is refused before any work; with fault_injection it is simulated on purpose, a
    # fault the health monitor must catch (docs/design/sensor-health.md). Every summary records it.
    fault_injection: bool = False  # simulate a sensor worse than the checks accept, on purpose

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range."""
        _require_fits(self.beams, MAX_BEAMS, f"{key}.beams")
        require(self.beams >= 8, f"{key}.beams", f"must be >= 8, got {self.beams}")
        require(self.range_min >= 0, f"{key}.range_min", f"must be >= 0, got {self.range_min}")
        require(
            self.range_min < self.range_max, f"{key}.range_max", f"must be > {key}.range_min >= 0, got {self.range_max}"
        )
        require(self.period > 0, f"{key}.period", f"must be > 0, got {self.period}")
        require(self.noise_std >= 0, f"{key}.noise_std", f"must be >= 0, got {self.noise_std}")
        require(0 <= self.beam_count_spread < self.beams, f"{key}.beam_count_spread", f"must be in [0, {key}.beams)")
        require(0 <= self.dropout_probability < 1, f"{key}.dropout_probability", "must be in [0, 1)")
        require(self.fail_after_s >= 0, f"{key}.fail_after_s", f"must be >= 0 (.inf: never), got {self.fail_after_s}")
        require(self.seed >= 0, f"{key}.seed", f"must be >= 0 (a numpy seed), got {self.seed}")


@dc.dataclass
class EstimatorConfig:
    """The LiDAR obstacle estimator: clustering, circle fitting and tracking (perception/tracker.py)."""

    cluster_gap: float = 0.1  # a larger jump between neighbouring points splits clusters [m]
    min_points: int = 4  # smaller clusters are dropped
    max_radius: float = 0.6  # larger fitted circles (walls) are dropped [m]
    max_fit_rms: float = 0.03  # worse circle fits are dropped [m]
    gate: float = 0.4  # association distance between a track and a detection [m]
    confirm_hits: int = 3  # detections before a track is published
    max_misses: int = 4  # scans that miss a visible track before it is deleted
    acceleration_std: float = 0.05  # process noise of the constant-velocity filter [m/s^2]
    measurement_std: float = 0.01  # floor on a detection's centre standard deviation [m]
    # A turning sensor on a moving robot takes each beam from another pose.
    undistort: bool = True  # place each beam of a sweep with the pose when it was taken (false: the first beam's)

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range."""
        for name in ("cluster_gap", "max_radius", "max_fit_rms", "gate", "acceleration_std", "measurement_std"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("min_points", "confirm_hits", "max_misses"):
            require(getattr(self, name) >= 1, f"{key}.{name}", f"must be >= 1, got {getattr(self, name)}")
        require(self.min_points >= 3, f"{key}.min_points", f"must be >= 3 to fit a circle, got {self.min_points}")


@dc.dataclass
class SensorHealthConfig:
    """What a healthy LiDAR must show, and how old the controller's view may be (docs/design/sensor-health.md)."""

    min_return_fraction: float = 0.7  # of the beams that should return (walls, confirmed tracks), the share that must
    min_expected_beams: int = 5  # with fewer beams that should return, a scan cannot be judged (an empty world)
    range_tolerance: float = 0.1  # a return this far beyond the surface it should hit counts as missing [m]
    max_range_noise: float = 0.02  # robust std of wall returns about their expected range [m]
    max_age_s: float = 0.5  # obstacle estimates older than this leave the controller blind: it stands still [s]
    max_pose_extrapolation_s: float = 0.1  # a scan newer than the pose history is placed this far ahead at most [s]
    # Blind, the robot stands still, unless its last view has an obstacle reaching it within blind_escape_s.
    blind_escape_s: float = 3.0  # blind, it moves only for an obstacle that would reach it sooner; 0: never [s]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range."""
        require(
            0 <= self.min_return_fraction <= 1,
            f"{key}.min_return_fraction",
            f"must be in [0, 1], got {self.min_return_fraction}",
        )
        require(
            self.min_expected_beams >= 1, f"{key}.min_expected_beams", f"must be >= 1, got {self.min_expected_beams}"
        )
        for name in ("range_tolerance", "max_range_noise", "max_age_s"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        require(
            self.max_pose_extrapolation_s >= 0,
            f"{key}.max_pose_extrapolation_s",
            f"must be >= 0, got {self.max_pose_extrapolation_s}",
        )
        require(self.blind_escape_s >= 0, f"{key}.blind_escape_s", f"must be >= 0, got {self.blind_escape_s}")


QP_SOLVERS = ("osqp", "clarabel")


@dc.dataclass
class SqpConfig:
    """The ``sqp`` solver mode (``controller.solver: sqp``): sequential QPs on the exact Hessian made convex."""

    iterations: int = 1  # QPs per warm-started step (1: the real-time iteration)
    cold_iterations: int = 20  # the most QPs without a previous plan
    tolerance: float = 1e-6  # a cold start stops when no variable moves more than this [m, rad, m/s, rad/s]
    qp_solver: str = "osqp"  # osqp (one persistent workspace) or clarabel (through MathematicalProgram)
    hessian_floor: float = 1e-6  # eigenvalue floor of the convexified Lagrangian Hessian blocks

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range."""
        require(self.iterations >= 1, f"{key}.iterations", f"must be >= 1, got {self.iterations}")
        require(
            self.cold_iterations >= self.iterations,
            f"{key}.cold_iterations",
            f"must be >= {key}.iterations ({self.iterations}), got {self.cold_iterations}",
        )
        require(self.tolerance > 0, f"{key}.tolerance", f"must be > 0, got {self.tolerance}")
        require(self.hessian_floor > 0, f"{key}.hessian_floor", f"must be > 0, got {self.hessian_floor}")
        require(
            self.qp_solver in QP_SOLVERS,
            f"{key}.qp_solver",
            f"must be one of {', '.join(QP_SOLVERS)}, got '{self.qp_solver}'",
        )


@dc.dataclass
class CbfQpConfig:
    """The CBF-QP baseline (``controller.kind: cbf_qp``): min (u - u_nom)' W (u - u_nom) s.t. the look-ahead DCBF."""

    lookahead: float = 0.1  # l: the barrier is taken at p + l [cos th, sin th], radius + l [m]
    weights: list[float] = dc.field(default_factory=lambda: [1.0, 0.02])  # W's diagonal, on u - u_nom (steering cheap)

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a negative look-ahead or weights that are not two > 0."""
        require(self.lookahead >= 0, f"{key}.lookahead", f"must be >= 0, got {self.lookahead}")
        require(
            len(self.weights) == 2 and min(self.weights) > 0,
            f"{key}.weights",
            f"must be 2 entries > 0, got {self.weights}",
        )


SUPPORTED_SOLVERS = ("ipopt", "snopt", "sqp")
# Sizes beyond these build arrays no machine holds (a horizon of 1600 already takes 1.7 GB and 9 s).
MAX_HORIZON, MAX_OBSTACLES, MAX_BEAMS = 200, 100, 100_000


def _require_fits(size: int, largest: int, key: str) -> None:
    """Refuse a size beyond ``largest``: the arrays it sizes would not fit in memory."""
    require(size <= largest, key, f"must be <= {largest} (the arrays it sizes would not fit), got {size}")


CONTROLLER_KINDS = ("mpc_cbf", "cbf_qp")
BARRIERS = ("distance", "viability")


@dc.dataclass
class ControllerConfig:
    """The MPC-CBF's tuning, eq. (20)-(26) of the paper: the cost's weights, the DCBF, the solver."""

    # The one period of the loop: the controller samples and commands every dt, the ideal plant (eq. (1)) steps
    # by dt with the command held, the planner's reference and the MPC's horizon are spaced by it. The turtlebot3
    # plant ticks every 10 ms inside it (robot.clock).
    dt: float = 0.1  # sample period (the paper's) [s]
    horizon: int = 8  # N, the steps the MPC looks ahead (the paper's)
    # The weights are diagonals; the paper gives none. Q weighs the position error 10x the heading error, so the
    # robot tracks the planner's path first; R weighs the deviation from the planner's reference input, omega
    # lightly, so the MPC may steer hard to avoid; P = 5 Q makes the terminal state dominate the stage costs.
    state_weights: list[float] = dc.field(default_factory=lambda: [10.0, 10.0, 1.0])  # Q, on the x, y, theta errors
    input_weights: list[float] = dc.field(default_factory=lambda: [1.0, 0.05])  # R, on v, omega less the reference
    terminal_weights: list[float] = dc.field(default_factory=lambda: [50.0, 50.0, 5.0])  # P, on the errors at step N
    gamma: float = 0.2  # DCBF decay rate in (0, 1]: h may shrink by at most this share per step
    safety_margin: float = 0.3  # r_s (the paper's safety radius): keep-out radius = r_obs + r_s [m]
    uncertainty_sigmas: float = 3.0  # the keep-out grows by this many standard deviations of an estimate's centre
    max_obstacles: int = 8  # DCBF rows reserved per step (the program is built once): the nearest obstacles fill them
    drop_inactive_obstacles: bool = True  # leave out obstacles whose DCBF rows cannot bind within the horizon
    accept_feasible_reference: bool = True  # a reference that meets every constraint is the optimum (cost 0): no solve
    # ipopt: the NLP by interior point; snopt: the same NLP by SQP with a quasi-Newton Hessian; sqp: one convex QP
    # per warm step on the exact Hessian (docs/design/control.md).
    solver: str = "ipopt"  # ipopt, snopt (the same program) or sqp (docs/results/performance.md)
    sqp: SqpConfig = dc.field(default_factory=SqpConfig)
    max_solve_time_s: float = 0.5  # the solver's time cap: a slower solve falls back (IPOPT's: time_capped_steps) [s]
    kind: str = "mpc_cbf"  # mpc_cbf, or cbf_qp: the CBF-QP baseline (the same planner and checks)
    # viability: the viability kernel's V = W - R (docs/design/viability.md); its tables ship for the Burger's box
    # and wheel-limit polygon at dt = 0.1 s, others are built with `drake-mpccbf kernels`.
    barrier: str = "viability"  # viability, or distance: the paper's h = ||p - c||^2 - R^2
    cbf_qp: CbfQpConfig = dc.field(default_factory=CbfQpConfig)
    response: ResponseConfig = dc.field(default_factory=ResponseConfig)

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a value out of its range (its sections' too)."""
        require(self.dt > 0, f"{key}.dt", f"must be > 0, got {self.dt}")
        _require_fits(self.horizon, MAX_HORIZON, f"{key}.horizon")
        _require_fits(self.max_obstacles, MAX_OBSTACLES, f"{key}.max_obstacles")
        require(self.horizon >= 1, f"{key}.horizon", f"(N) must be >= 1, got {self.horizon}")
        require(0 < self.gamma <= 1, f"{key}.gamma", f"must be in (0, 1], got {self.gamma}")
        require(self.safety_margin >= 0, f"{key}.safety_margin", f"must be >= 0, got {self.safety_margin}")
        require(self.max_obstacles >= 1, f"{key}.max_obstacles", f"must be >= 1, got {self.max_obstacles}")
        require(self.max_solve_time_s > 0, f"{key}.max_solve_time_s", f"must be > 0, got {self.max_solve_time_s}")
        require(
            self.solver in SUPPORTED_SOLVERS,
            f"{key}.solver",
            f"must be one of {', '.join(SUPPORTED_SOLVERS)}, got '{self.solver}'",
        )
        self.sqp.check(f"{key}.sqp")
        require(
            self.kind in CONTROLLER_KINDS,
            f"{key}.kind",
            f"must be one of {', '.join(CONTROLLER_KINDS)}, got '{self.kind}'",
        )
        require(
            self.barrier in BARRIERS, f"{key}.barrier", f"must be one of {', '.join(BARRIERS)}, got '{self.barrier}'"
        )
        require(
            0 <= self.response.latency_s <= self.dt,
            f"{key}.response.latency_s",
            f"must be in [0, {key}.dt ({self.dt} s)]: one command in flight; got {self.response.latency_s}",
        )
        self.response.check(f"{key}.response")
        self.cbf_qp.check(f"{key}.cbf_qp")
        for name, size in (("state_weights", 3), ("input_weights", 2), ("terminal_weights", 3)):
            weights = getattr(self, name)
            require(len(weights) == size, f"{key}.{name}", f"must have {size} entries, got {len(weights)}")
            require(all(w >= 0 for w in weights), f"{key}.{name}", f"entries must be >= 0, got {weights}")
        require(min(self.input_weights) > 0, f"{key}.input_weights", "entries must be > 0 (R positive definite)")
        require(
            self.uncertainty_sigmas >= 0, f"{key}.uncertainty_sigmas", f"must be >= 0, got {self.uncertainty_sigmas}"
        )


@dc.dataclass
class PlannerConfig:
    """The reference planner: its go-to-pose law's gains and its obstacle guidance (planning/reference.py)."""

    k_rho: float = 0.5  # distance gain [1/s]
    k_alpha: float = 1.5  # bearing gain [1/s]
    k_beta: float = 1.0  # final-heading gain [-]
    guard_margin: float = 0.15  # the guard circle is the keep-out circle grown by this [m]
    guard_distance: float = 0.6  # avoidance starts this far outside the guard circle [m]
    guard_growth_s: float = 2.0  # a moving obstacle's guard grows by what it covers in this, 0.3 m at most [s]
    meeting_lead_max_s: float = 3.0  # a moving obstacle is avoided where the robot would meet it, this far ahead [s]
    turn_in_place: bool = False  # within half the goal tolerance, only turn to the goal heading; off: the paper's law
    pass_behind_movers: bool = False  # the flow passes a moving obstacle relative to it, behind it; off: where it is
    approach_speed_min: float = 0.0  # the law's speed k_rho e is kept at least this near the goal, same path [m/s]

    def check(self, key: str) -> None:
        """Raise ScenarioError naming ``key``.field for a gain or distance that is not positive, or a negative
        margin or time."""
        for name in ("k_rho", "k_alpha", "k_beta", "guard_distance"):
            require(getattr(self, name) > 0, f"{key}.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("guard_margin", "guard_growth_s", "meeting_lead_max_s", "approach_speed_min"):
            require(getattr(self, name) >= 0, f"{key}.{name}", f"must be >= 0, got {getattr(self, name)}")


PERCEPTION_MODES = ("lidar", "oracle")


@dc.dataclass
class Scenario:
    """Everything one closed-loop run depends on."""

    description: str = ""  # what the scenario is, in one line
    # A profile of drake_mpccbf/config/robots.yaml, laid on before the scenario's own keys: ideal (the paper's
    # robot of eq. (1)) or burger (a TurtleBot3 Burger with an LDS-02). The command line's --robot sets it.
    robot_profile: str = "ideal"  # the robot: its plant, input set, predicted response and LiDAR driver together
    # The plant and the controller's model of it must be one robot (drake_mpccbf/config/robots.py); true lets
    # them differ, to measure what a mismatch costs. Summaries and reports record it.
    mismatch_study: bool = False  # let the controller model another robot than the plant it drives
    robot: RobotLimits = dc.field(default_factory=RobotLimits)
    plant: PlantConfig = dc.field(default_factory=PlantConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    workspace: Workspace = dc.field(default_factory=Workspace)
    obstacles: list[ObstacleConfig] = dc.field(default_factory=list)  # circles moving at constant velocity
    walls: list[WallConfig] = dc.field(default_factory=list)  # polylines the LiDAR sees
    perception: str = "lidar"  # lidar: LiDAR -> estimator -> controller; oracle: the true obstacles
    lidar: LidarConfig = dc.field(default_factory=LidarConfig)
    estimator: EstimatorConfig = dc.field(default_factory=EstimatorConfig)
    sensor_health: SensorHealthConfig = dc.field(default_factory=SensorHealthConfig)
    start: Pose = dc.field(default_factory=Pose)  # the robot's pose at t = 0
    goal: Pose = dc.field(default_factory=Pose)  # the pose to reach
    goal_tolerance: float = 0.15  # ||z - z_goal|| (heading wrapped) that counts as reached (Algorithm 1) [m, rad]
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
