"""A scenario's configuration: its schema, loading (shipped names, YAML files, ``--set`` overrides), validation."""

from drake_mpccbf.config.loading import (
    BURGER_COMPENSATED,
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_text,
    shipped_scenarios,
)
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
    "BURGER_COMPENSATED",
    "CbfQpConfig",
    "ControllerConfig",
    "EstimatorConfig",
    "LidarConfig",
    "ObstacleConfig",
    "PlannerConfig",
    "PlantConfig",
    "Pose",
    "ResponseConfig",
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
    "scenario_text",
    "shipped_scenarios",
    "validate_scenario",
]
