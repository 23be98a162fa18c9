"""Property tests of scenario parsing: whatever the overrides or the document, the result is a Scenario that
validates and round-trips, or a ScenarioError that names the offending key; never another exception."""

import dataclasses as dc
import functools
import math

import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from drake_mpccbf.config import (
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_text,
    validate_scenario,
)

BASES = ("paper-static", "paper-dynamic")
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _key_paths(value, prefix: str = "") -> list[str]:
    """Every key path of a loaded scenario: each dataclass field, and each list entry by index."""
    if dc.is_dataclass(value):
        items = [(field.name, getattr(value, field.name)) for field in dc.fields(value)]
    elif isinstance(value, list):
        items = list(enumerate(value))
    else:
        return []
    paths = []
    for name, item in items:
        path = f"{prefix}{name}"
        paths += [path, *_key_paths(item, f"{path}.")]
    return paths


@functools.cache
def _base(name: str) -> Scenario:
    return load_scenario(name)


def _value_at(scenario: Scenario, key: str):
    node = scenario
    for part in key.split("."):
        node = node[int(part)] if isinstance(node, list) else getattr(node, part)
    return node


SCHEMA_KEYS = sorted({path for name in BASES for path in _key_paths(_base(name))})
UNKNOWN_KEYS = [
    "nosuch",
    "controller.horizn",
    "lidar.Beams",
    "obstacles.1.radius",  # one obstacle in the paper scenarios
    "obstacles.x.radius",
    "obstacles.-1.radius",
    "obstacles.²",
    "walls.0.points",  # no walls
    "robot.v_max.extra",
    "obstacles.0.position.0.x",
    "controller.sqp.iterations.0",
    "start..x",
    ".x",
    " start.x",
]
ENUMS = ["ipopt", "snopt", "sqp", "cplex", "osqp", "clarabel", "lidar", "oracle", "mpc_cbf", "cbf_qp"]
MALFORMED = [
    "[1,",
    "{",
    "]",
    "a: b: c",
    "'open",
    '"open',
    "!!float abc",
    "!!int x",
    "!!timestamp 2001-13-45",
    "!!binary ###",
    "!!python/object:os.system x",
    "*undefined",
    "&a [*a]",
    "? [1]\n: 2",
    "{a: 1, a: 2}",
    "- a\nb: c",
    "\t",
    "%YAML 9",
    "@x",
    "`x",
    "\x00",
    "[" * 2000,
]
SPECIAL_NUMBERS = [
    ".nan",
    ".NaN",
    ".inf",
    "-.inf",
    "1.0e400",
    "-1.0e999",
    "1e5",  # a string in YAML 1.1
    "0x10",
    "017",
    "1_000",
    "1:30",
    "+.5",
    "5.0e-324",
    str(10**400),
    str(2**63),
    str(-(2**63) - 1),
    "-0.0",
]


def _yaml(value) -> str:
    """``value`` written as a YAML document (no end marker), as a user would type it after ``key=``."""
    return yaml.safe_dump(value, default_flow_style=True, width=math.inf).removesuffix("\n...\n").rstrip("\n")


numbers = st.one_of(
    st.floats(),  # NaN, +-inf, subnormal and huge included
    st.integers(),
    st.floats(-5, 5),
    st.integers(-3, 400),
)
leaves = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12), st.sampled_from(ENUMS))
documents = st.recursive(
    leaves,
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=3),
    max_leaves=10,
)
generic_values = st.one_of(
    documents.map(_yaml),
    st.lists(numbers, max_size=4).map(_yaml),  # lists of the wrong length, wrong entries
    st.lists(st.lists(numbers, max_size=3), max_size=3).map(_yaml),
    st.sampled_from(["null", "~", "", "true", "no", "on", "[]", "{}"]),
    st.sampled_from(SPECIAL_NUMBERS),
    st.sampled_from(MALFORMED),
    st.text(max_size=16),  # raw text: often malformed YAML
)


def _plausible(name: str, key: str) -> st.SearchStrategy[str]:
    """Values near the key's own: scaled, negated, of the right type (so that many runs succeed)."""
    value = _value_at(_base(name), key) if key in _key_paths(_base(name)) else None
    if isinstance(value, bool):
        return st.booleans().map(_yaml)
    if isinstance(value, int):
        return st.integers(min(-2, value - 5), value * 3 + 5).map(_yaml)
    if isinstance(value, float):
        scaled = st.floats(-2, 4).map(lambda f: value * f if value else f)
        return st.one_of(scaled, st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -value])).map(_yaml)
    if isinstance(value, str):
        return st.one_of(st.sampled_from(ENUMS), st.text(max_size=20)).map(_yaml)
    if isinstance(value, list) and all(isinstance(v, float) for v in value):
        factors = st.lists(st.floats(-1, 3), min_size=len(value), max_size=len(value))
        return factors.map(lambda fs: _yaml([v * f for v, f in zip(value, fs, strict=True)]))
    if dc.is_dataclass(value) or isinstance(value, list):  # the same block written out, or with a key left out
        whole = yaml.safe_load(_yaml(dc.asdict(value) if dc.is_dataclass(value) else [dc.asdict(v) for v in value]))
        if isinstance(whole, dict) and whole:
            keep = st.sampled_from([None, *whole])
            return keep.map(lambda drop: _yaml({k: v for k, v in whole.items() if k != drop}))
        return st.just(_yaml(whole))
    return generic_values


@st.composite
def overrides(draw, name: str) -> list[str]:
    result = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["schema", "schema", "schema", "unknown", "no_equals"]))
        if kind == "no_equals":
            result.append(draw(st.sampled_from(SCHEMA_KEYS + ["", "x"])))
            continue
        key = draw(st.sampled_from(SCHEMA_KEYS if kind == "schema" else UNKNOWN_KEYS))
        value = draw(_plausible(name, key) if draw(st.integers(0, 3)) else generic_values)  # mostly plausible
        result.append(f"{key}={value}")
    return result


def _assert_valid_and_round_trips(scenario: Scenario) -> None:
    validate_scenario(scenario)
    assert parse_scenario(dump_scenario(scenario)) == scenario


@SETTINGS
@given(data=st.data(), name=st.sampled_from(BASES))
def test_overrides_give_a_valid_scenario_or_name_the_key(data, name):
    sets = data.draw(overrides(name), label="overrides")
    try:
        scenario = load_scenario(name, overrides=sets)
    except ScenarioError as error:
        message = str(error)
        tops = {override.partition("=")[0].split(".")[0] for override in sets}
        named = any(top in message for top in tops)
        assert named or "is not of the form dotted.key=value" in message, f"{message!r} names none of {sets}"
        event("ScenarioError")
        return
    event("valid")
    _assert_valid_and_round_trips(scenario)


TOP_KEYS = [field.name for field in dc.fields(Scenario)]


@st.composite
def edited_documents(draw) -> str:
    """A shipped scenario with a few top-level or second-level entries dropped or replaced."""
    data = yaml.safe_load(scenario_text(draw(st.sampled_from(BASES))))
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.sampled_from(TOP_KEYS + ["nosuch"]))
        action = draw(st.sampled_from(["drop", "replace", "replace_inner"]))
        if action == "drop":
            data.pop(key, None)
        elif action == "replace_inner" and isinstance(data.get(key), dict) and data[key]:
            data[key][draw(st.sampled_from(sorted(data[key])))] = draw(documents)
        else:
            data[key] = draw(documents)
    return _yaml(data)


any_documents = st.one_of(
    edited_documents(),
    documents.map(_yaml),  # mappings with random keys, lists, scalars
    st.dictionaries(st.sampled_from(TOP_KEYS), documents, max_size=4).map(_yaml),
    st.text(),
    st.binary().map(lambda b: b.decode("latin-1")),
    st.sampled_from(MALFORMED + SPECIAL_NUMBERS + ["", "# comment", "---", "{}", "[]"]),
)


@SETTINGS
@given(text=any_documents)
def test_any_document_gives_a_scenario_or_a_scenario_error(text):
    try:
        scenario = parse_scenario(text)
    except ScenarioError:
        event("ScenarioError")
        return
    event("valid")
    _assert_valid_and_round_trips(scenario)
