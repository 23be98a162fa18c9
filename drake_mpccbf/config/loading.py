"""Loading a scenario: a shipped name or a YAML path, ``dotted.key=value`` overrides, checked, then validated.

Shipped scenarios live in ``drake_mpccbf/config/scenarios/<name>.yaml`` (and ``NAME-walled``, each in a room).
``load_scenario`` takes a shipped name or a path, applies the overrides, checks the YAML against the schema
(unknown keys and wrong types are errors that name the key) and then checks the values (``validate_scenario``).
"""

import dataclasses as dc
import re
import typing
from importlib import resources
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from drake_mpccbf.config.schema import Scenario, check_schema, field_types, list_item_type, shown, type_name
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.errors import ScenarioError

BURGER_COMPENSATED = (
    "plant.model=turtlebot3",  # the Burger: firmware, motors, latency, odometry, a sweeping LiDAR
    "robot.wheel_speed_max=0.2097",  # plan within its wheel-limit polygon
    "controller.response.lag_s=0.1",  # predict the wheels' lag
    "controller.response.latency_s=0.055",  # and the command's latency
    "controller.response.bound_error=true",  # keep the first step's condition within the prediction's bound
)
"""Overrides: the turtlebot3 plant at its defaults, with the controller's full compensation for it
(docs/design/robot.md); ``load_scenario(name, [*BURGER_COMPENSATED, ...])``, or ``--set`` each on the command line."""


_SCENARIO_PACKAGE = "drake_mpccbf.config.scenarios"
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
        raise ScenarioError(f"scenario must be a mapping of Scenario keys, got {shown(data)}")
    for override in overrides:
        _apply_override(data, override)
    check_schema(data, Scenario, "")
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


def dump_scenario(scenario: Scenario) -> str:
    """The full YAML of a scenario, every key written out."""
    return yaml_dump_typed(scenario)


def _apply_override(data: dict, override: str) -> None:
    key, sep, value_text = override.partition("=")
    if not sep or not key:
        raise ScenarioError(f"override '{override}' is not of the form dotted.key=value")
    value = _load_yaml(
        value_text, lambda problem: f"override '{key}': the value {shown(value_text)} is not valid YAML ({problem})"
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
            slot, schema = int(part), list_item_type(schema)
        elif dc.is_dataclass(schema):
            if not isinstance(node, dict):
                raise ScenarioError(f"override key '{path}': '{parent}' is not a mapping")
            fields = field_types(schema)
            if part not in fields:
                raise ScenarioError(f"override key '{path}' is unknown; known keys there: {', '.join(fields)}")
            slot, schema = part, fields[part]
            if depth < len(parts) - 1 and part not in node:
                node[part] = [] if typing.get_origin(schema) is list else {}
        else:
            raise ScenarioError(f"override key '{path}': '{parent}' is a {type_name(schema)}, it has no keys")
        if depth == len(parts) - 1:
            node[slot] = value
        else:
            node = node[slot]
