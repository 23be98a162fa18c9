"""Loading a scenario: deltas laid on the schema's defaults, then checked and validated.

Every scenario is a delta on the defaults of ``Scenario`` (config/schema.py), as in Drake's hardware_sim: a
shipped one is a named entry of ``drake_mpccbf/config/scenarios.yaml`` (``NAME-walled`` is NAME in a room), a
user's is a YAML file. ``yaml_load_typed(schema=Scenario, data=delta, defaults=scenario)`` lays a delta on: the
keys it sets replace the ones below, a list whole, and the others stay. A ``dotted.key=value`` override is a
delta of one key, laid on the same way. Each delta is checked against the schema first (unknown keys and wrong
types are errors that name the key), the result last (``validate_scenario``).

Below every delta lies the scenario's robot profile (config/robots.py), chosen by its ``robot_profile`` key or
an override of it: defaults, then the profile, then the scenario's delta, then the overrides.
"""

import copy
import dataclasses as dc
import functools
import re
import typing
from importlib import resources
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from drake_mpccbf.config.robots import DEFAULT_PROFILE, robot_profile
from drake_mpccbf.config.schema import Scenario, Workspace, check_schema, field_types, list_item_type, shown, type_name
from drake_mpccbf.config.validation import validate_scenario
from drake_mpccbf.errors import ScenarioError

WALLED_SUFFIX = "-walled"  # every shipped scenario has a variant in a room: NAME-walled
_REQUIRED = ("start", "goal")  # their defaults coincide: a document cut short would "arrive" at once


@functools.cache
def _shipped() -> dict[str, dict]:
    """The shipped scenarios' deltas by name (scenarios.yaml)."""
    return yaml.safe_load(resources.files("drake_mpccbf.config").joinpath("scenarios.yaml").read_text())


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted: each of scenarios.yaml, and its ``-walled`` variant."""
    return sorted(name + suffix for name in _shipped() for suffix in ("", WALLED_SUFFIX))


def _shipped_delta(name: str) -> dict:
    base = name.removesuffix(WALLED_SUFFIX)
    if base not in _shipped():
        raise ScenarioError(f"unknown scenario '{name}'; shipped scenarios: {', '.join(shipped_scenarios())}")
    delta = copy.deepcopy(_shipped()[base])
    if base != name:
        offset = delta.get("workspace", {}).get("wall_offset", Workspace().wall_offset)
        delta.setdefault("workspace", {})["walled"] = True
        delta["description"] = f"{delta['description']} In a room: walls {offset} m outside."
    return delta


def scenario_text(name_or_path: str) -> str:
    """The YAML text of a scenario's delta: a shipped scenario name's, or a file's.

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
    return yaml.safe_dump(_shipped_delta(name_or_path), sort_keys=False, width=1_000_000)


def load_scenario(name_or_path: str, *, robot: str | None = None, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Load a scenario, lay the overrides on it, and validate it.

    Args:
      name_or_path: a shipped scenario name (see ``shipped_scenarios``) or a YAML file's path: its delta on the
        schema's defaults.
      robot: a robot profile (``ideal``, ``burger``; config/robots.yaml) in place of the scenario's own
        ``robot_profile``; None: the scenario's.
      overrides: ``"dotted.key=value"`` strings, each a delta of one key laid on in order; the value is parsed
        as YAML, list entries are addressed by index (``obstacles.0.radius=0.2``).

    Returns:
      The validated scenario.
    """
    return parse_scenario(scenario_text(name_or_path), overrides=with_robot(robot, overrides))


def with_robot(robot: str | None, overrides: typing.Sequence[str]) -> list[str]:
    """``overrides`` with ``robot_profile=ROBOT`` first (the later ones still win); unchanged for None."""
    return list(overrides) if robot is None else [f"robot_profile={robot}", *overrides]


def parse_scenario(text: str, *, overrides: typing.Sequence[str] = ()) -> Scenario:
    """Lay the YAML delta ``text`` on the schema's defaults, then each override, and validate the scenario.

    Args:
      text: the scenario's YAML: a mapping of Scenario keys, which must set ``start`` and ``goal``.
      overrides: ``"dotted.key=value"`` strings (see ``load_scenario``).

    Returns:
      The validated scenario.
    """
    delta = _load_yaml(text, lambda problem: f"scenario is not valid YAML: {problem}")
    if delta is None or delta == {}:
        raise ScenarioError("scenario is empty: the document sets no keys (write at least the start and the goal)")
    if not isinstance(delta, dict):
        raise ScenarioError(f"scenario must be a mapping of Scenario keys, got {shown(delta)}")
    check_schema(delta, Scenario, "")
    missing = [key for key in _REQUIRED if key not in delta]
    if missing:
        raise ScenarioError(
            f"'{missing[0]}' is missing: a scenario sets both the start and the goal (a truncated file?)"
        )
    profile = robot_profile(_chosen_profile(delta, overrides))
    scenario = _laid({**profile.keys, "robot_profile": profile.name}, Scenario())
    scenario = _laid(delta, scenario)
    for override in overrides:
        delta = _override_delta(override, scenario)
        check_schema(delta, Scenario, "")
        scenario = _laid(delta, scenario)
    validate_scenario(scenario)
    return scenario


def _chosen_profile(delta: dict, overrides: typing.Sequence[str]) -> typing.Any:
    """The robot profile's name that the delta and the overrides choose, the last one winning (a value that is
    not valid YAML is left for the override's own check to name)."""
    chosen = delta.get("robot_profile", DEFAULT_PROFILE)
    for override in overrides:
        key, sep, value_text = override.partition("=")
        if sep and key == "robot_profile":
            try:
                chosen = yaml.safe_load(value_text)
            except _YAML_FAILURES:
                pass
    return chosen


def _laid(delta: dict, scenario: Scenario) -> Scenario:
    """``scenario`` (a copy) with ``delta``, a YAML tree that fits the schema, laid on."""
    return yaml_load_typed(schema=Scenario, data=yaml.safe_dump(delta), defaults=scenario)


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


def _override_delta(override: str, scenario: Scenario) -> dict:
    """The delta of ``"dotted.key=value"`` on ``scenario``: the key's path of mappings down to the value, or to
    the first list on the way, which a delta replaces whole: that list as it is with the entry changed."""
    key, sep, value_text = override.partition("=")
    if not sep or not key:
        raise ScenarioError(f"override '{override}' is not of the form dotted.key=value")
    value = _load_yaml(
        value_text, lambda problem: f"override '{key}': the value {shown(value_text)} is not valid YAML ({problem})"
    )
    parts = key.split(".")
    tree = yaml.safe_load(yaml_dump_typed(scenario))  # every key, as YAML
    node: typing.Any = tree
    schema: typing.Any = Scenario
    whole = len(parts)  # the delta's depth: the key's, or that of the first list on its path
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
            whole = min(whole, depth)
        elif dc.is_dataclass(schema):
            if not isinstance(node, dict):
                raise ScenarioError(f"override key '{path}': '{parent}' is not a mapping")
            fields = field_types(schema)
            if part not in fields:
                raise ScenarioError(f"override key '{path}' is unknown; known keys there: {', '.join(fields)}")
            slot, schema = part, fields[part]
        else:
            raise ScenarioError(f"override key '{path}': '{parent}' is a {type_name(schema)}, it has no keys")
        if depth == len(parts) - 1:
            node[slot] = value
        else:
            node = node[slot]
    delta = functools.reduce(lambda node, part: node[part], parts[:whole], tree)
    for part in reversed(parts[:whole]):
        delta = {part: delta}
    return delta
