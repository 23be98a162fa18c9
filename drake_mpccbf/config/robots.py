"""The robot profiles (robots.yaml): one switch, a scenario's ``robot_profile``, for the robot it drives.

A profile names a robot and is a delta on the schema's defaults that sets, together, the plant, the input set the
controller plans in, the response it predicts and the LiDAR driver. The loader lays it on first and the
scenario's own keys on top (config/loading.py). ``check_robot_matches`` keeps the two sides together: a scenario
whose controller models another robot than the plant it drives is refused unless it sets ``mismatch_study``.
"""

import dataclasses as dc
import functools
from importlib import resources

import yaml

from drake_mpccbf.config.schema import Scenario
from drake_mpccbf.errors import ScenarioError, require
from drake_mpccbf.robot.model import error_model

DEFAULT_PROFILE = Scenario.robot_profile  # the schema's default: the paper's robot
MISMATCH_HINT = "or set mismatch_study: true to study a controller on a robot it does not model"


@dc.dataclass(frozen=True)
class RobotProfile:
    """A robot: its ``name``, what it is in one line (``about``) and ``keys``, its delta on the schema's defaults."""

    name: str
    about: str
    keys: dict

    def plant_model(self) -> str:
        """The ``plant.model`` it drives."""
        return self.keys.get("plant", {}).get("model", "ideal")


@functools.cache
def robot_profiles() -> dict[str, RobotProfile]:
    """The shipped profiles by name (robots.yaml)."""
    text = resources.files("drake_mpccbf.config").joinpath("robots.yaml").read_text()
    return {name: RobotProfile(name, entry["about"], entry["keys"]) for name, entry in yaml.safe_load(text).items()}


def robot_profile(name: object, *, key: str = "robot_profile") -> RobotProfile:
    """The profile called ``name``; ScenarioError naming ``key`` if there is none."""
    profiles = robot_profiles()
    require(isinstance(name, str) and name in profiles, key, f"must be one of {', '.join(profiles)}, got {name!r}")
    return profiles[name]


def check_robot_matches(scenario: Scenario) -> None:
    """Raise ScenarioError naming the key where the controller's model of the robot is not the plant it drives:
    a plant other than the profile's, or on the turtlebot3 plant a controller that does not plan within its wheel
    limits, predict its response and bound the error left (``model.error_model``'s conditions). Nothing is refused
    with ``mismatch_study``."""
    if scenario.mismatch_study:
        return
    profile = robot_profile(scenario.robot_profile)
    plant = scenario.plant
    if plant.model != profile.plant_model():
        other = [p.name for p in robot_profiles().values() if p.plant_model() == plant.model]
        choose = f"choose robot_profile: {other[0]} (--robot {other[0]}), " if other else ""
        raise ScenarioError(
            f"'plant.model' is {plant.model}, but robot_profile '{profile.name}' drives the "
            f"{profile.plant_model()} plant: {choose}{MISMATCH_HINT}"
        )
    response = scenario.controller.response
    require(
        plant.model != "turtlebot3" or response.bound_error,
        "controller.response.bound_error",
        f"must be true on the turtlebot3 plant: the first step's condition must hold for every pose the model may "
        f"miss (robot_profile: burger sets it); {MISMATCH_HINT}",
    )
    try:
        error_model(plant, response, scenario.robot, dt=scenario.controller.dt)
    except ScenarioError as error:
        raise ScenarioError(f"{error}; {MISMATCH_HINT}") from error
