"""A scenario's configuration: its schema, loading (shipped names, YAML files, ``--set`` overrides), validation."""

from drake_mpccbf.config.loading import (
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_text,
    shipped_scenarios,
    with_robot,
)
from drake_mpccbf.config.robots import RobotProfile, robot_profile, robot_profiles
from drake_mpccbf.config.schema import (
    CbfQpConfig,
    ControllerConfig,
    EstimatorConfig,
    LidarConfig,
    ObstacleConfig,
    PlannerConfig,
    Pose,
    Scenario,
    SensorHealthConfig,
    SqpConfig,
    WallConfig,
    Workspace,
)
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.errors import ScenarioError
from drake_mpccbf.robot.limits import RobotLimits
from drake_mpccbf.robot.model import ResponseConfig
from drake_mpccbf.robot.plant_config import PlantConfig

__all__ = [
    "CbfQpConfig",
    "ControllerConfig",
    "EstimatorConfig",
    "LidarConfig",
    "ObstacleConfig",
    "PlannerConfig",
    "PlantConfig",
    "Pose",
    "ResponseConfig",
    "RobotProfile",
    "RobotLimits",
    "Scenario",
    "ScenarioError",
    "SensorHealthConfig",
    "SqpConfig",
    "WallConfig",
    "Workspace",
    "dump_scenario",
    "load_scenario",
    "parse_scenario",
    "robot_profile",
    "robot_profiles",
    "scenario_text",
    "shipped_scenarios",
    "validate_scenario",
    "with_robot",
]
