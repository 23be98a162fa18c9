import dataclasses as dc
import math
import re

import numpy as np
import pytest
import yaml

from drake_mpccbf.config import (
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_text,
    shipped_scenarios,
    validate_scenario,
)


def test_paper_scenarios_are_shipped():
    assert {"paper-static", "paper-dynamic"} <= set(shipped_scenarios())


@pytest.mark.parametrize("name", ["paper-static", "paper-dynamic", "crowded"])
def test_a_shipped_scenario_is_its_delta_on_the_defaults(name):
    """Every key a shipped scenario writes differs from the default, but start and goal, which every scenario
    writes (their defaults coincide: a file cut short would arrive at once); lists count whole."""
    delta = _leaves(yaml.safe_load(scenario_text(name)))
    defaults = _leaves(yaml.safe_load(dump_scenario(Scenario())))
    assert {"description", "obstacles", "goal.x"} <= set(delta)
    assert [
        key for key, value in delta.items() if value == defaults[key] and key.split(".")[0] not in ("start", "goal")
    ] == []
    assert load_scenario(name) == parse_scenario(yaml.safe_dump(yaml.safe_load(scenario_text(name))))


def test_the_walled_variant_is_its_scenario_in_a_room():
    plain, walled = load_scenario("crowded"), load_scenario("crowded-walled")
    assert walled.workspace.walled and walled.description == plain.description + " In a room: walls 0.5 m outside."
    assert dc.replace(walled, workspace=plain.workspace, description=plain.description) == plain


def test_a_users_file_is_a_delta_on_the_defaults(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("start: {x: 0, y: 0, theta: 0}\ngoal: {x: 2, y: 0, theta: 0}\ncontroller: {horizon: 12}\n")
    scenario = load_scenario(str(mine))
    defaults = Scenario()
    assert scenario == dc.replace(
        defaults, goal=dc.replace(defaults.goal, x=2.0), controller=dc.replace(defaults.controller, horizon=12)
    )


def test_an_override_is_a_delta_of_one_key_laid_on_the_same_way():
    base = load_scenario("crowded")
    # A mapping is laid on key by key: the keys it leaves out keep the scenario's values.
    sqp = load_scenario("crowded", overrides=["controller.sqp={iterations: 2}"]).controller.sqp
    assert sqp == dc.replace(base.controller.sqp, iterations=2)
    workspace = load_scenario("crowded", overrides=["workspace={walled: true}"]).workspace
    assert workspace == dc.replace(base.workspace, walled=True) and workspace.x_max == 5.0
    # A list is replaced whole; an entry by index changes only that key of that entry.
    one = load_scenario("crowded", overrides=["obstacles=[{position: [2.0, 0.5]}]"]).obstacles
    assert one == [dc.replace(base.obstacles[0], position=[2.0, 0.5], radius=0.15)]
    changed = load_scenario("crowded", overrides=["obstacles.6.velocity=[0.05, 0]"]).obstacles
    assert changed == [*base.obstacles[:6], dc.replace(base.obstacles[6], velocity=[0.05, 0.0]), base.obstacles[7]]
    # In order: a later override is laid on the earlier ones.
    assert (
        load_scenario("crowded", overrides=["controller.horizon=12", "controller.horizon=14"]).controller.horizon == 14
    )


def _leaves(tree: dict, prefix: str = "") -> dict:
    """Every key path of a YAML tree to its value (a list whole)."""
    out = {}
    for key, value in tree.items():
        out.update(_leaves(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


def test_where_the_shipped_scenarios_agree_they_use_the_defaults():
    shipped = [_leaves(yaml.safe_load(dump_scenario(load_scenario(n)))) for n in ("paper-static", "paper-dynamic")]
    shipped.append(_leaves(yaml.safe_load(dump_scenario(load_scenario("crowded")))))
    defaults = _leaves(yaml.safe_load(dump_scenario(Scenario())))
    agreed = {key: value for key, value in shipped[0].items() if all(s[key] == value for s in shipped[1:])}
    assert {key: value for key, value in agreed.items() if defaults[key] != value} == {}
    assert Scenario().controller.barrier == "viability" and Scenario().controller.max_obstacles == 8


def test_paper_values():
    static, dynamic = load_scenario("paper-static"), load_scenario("paper-dynamic")
    assert (static.robot.v_max, static.robot.omega_max) == (0.22, 2.84)
    assert (static.controller.dt, static.controller.horizon) == (0.1, 8)
    assert static.obstacles[0].position == [1.5, 1.5] and static.obstacles[0].radius == 0.15
    v = dynamic.obstacles[0].velocity
    assert (v[0] ** 2 + v[1] ** 2) ** 0.5 == pytest.approx(0.1)
    assert v[0] == pytest.approx(v[1]) and v[0] < 0  # heading -3pi/4
    assert static.goal.as_array().tolist() == [3.0, 3.0, 0.0]


def test_show_round_trips():
    scenario = load_scenario("paper-dynamic")
    assert parse_scenario(dump_scenario(scenario)) == scenario


def test_overrides():
    s = load_scenario("paper-static", overrides=["controller.horizon=20", "obstacles.0.radius=0.2", "start.theta=-1.5"])
    assert s.controller.horizon == 20 and s.obstacles[0].radius == 0.2 and s.start.theta == -1.5


BASE = scenario_text("paper-static")


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["controller.horizn=3"], "override key 'controller.horizn' is unknown"),
        (["obstacles.3.radius=1"], "override key 'obstacles.3': index out of range"),
        (["controller.horizon=0"], "'controller.horizon' (N) must be >= 1, got 0"),
        (["controller.horizon=2.5"], "'controller.horizon' must be of type int, got 2.5"),
        (["controller.dt=0"], "'controller.dt' must be > 0"),
        (["controller.dt=abc"], "'controller.dt' must be of type float, got 'abc'"),
        (["controller.safety_margin=-0.1"], "'controller.safety_margin' must be >= 0"),
        (["controller.gamma=1.5"], "'controller.gamma' must be in (0, 1]"),
        (["controller.solver=cplex"], "'controller.solver' must be one of ipopt"),
        (["controller.state_weights=[1, 1]"], "'controller.state_weights' must have 3 entries"),
        (["robot.v_max=0"], "'robot.v_max' must be > 0"),
        (["robot.omega_max=-1"], "'robot.omega_max' must be > 0"),
        (["obstacles.0.radius=-0.15"], "'obstacles.0.radius' must be > 0"),
        (["obstacles.0.position=[1]"], "'obstacles.0.position' must be [x, y]"),
        (["goal.x=1.6", "goal.y=1.6"], "'goal' lies inside the keep-out circle of static obstacles.0"),
        (["start.x=1.4", "start.y=1.4"], "'start' lies inside the keep-out circle of obstacles.0"),
        (["start.x=9"], "'start' (9.0, 0.0) lies outside the workspace"),
        (["goal_tolerance=0"], "'goal_tolerance' must be > 0"),
        (["planner.approach_speed_min=-0.05"], "'planner.approach_speed_min' must be >= 0"),
        (["robot=5"], "'robot' must be a mapping of RobotLimits keys"),
    ],
)
def test_bad_configuration_names_the_key(overrides, message):
    with pytest.raises(ScenarioError) as error:
        parse_scenario(BASE, overrides=overrides)
    assert message in str(error.value)


def test_unknown_key_in_file():
    with pytest.raises(ScenarioError, match=r"unknown key 'controller.horizn'; known keys there: dt, horizon"):
        parse_scenario("controller: {horizn: 3}")


def test_moving_obstacle_may_start_on_the_goal():
    assert load_scenario("paper-dynamic").obstacles[0].position == [3.0, 3.0]


def test_unknown_scenario_and_missing_file():
    with pytest.raises(
        ScenarioError, match="unknown scenario .paper.; shipped scenarios: crowded, crowded-walled, paper-dynamic, "
    ):
        load_scenario("paper")
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario("/nonexistent/x.yaml")


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["start.theta=.nan"], "'start.theta' must be finite, got nan"),
        (["obstacles.0.velocity=[.nan, 0]"], "'obstacles.0.velocity' must be finite, got [nan, 0.0]"),
        (["obstacles.0.velocity=[-.inf, 0]"], "'obstacles.0.velocity' must be finite, got [-inf, 0.0]"),
        (["obstacles.0.position=[.inf, 1.5]"], "'obstacles.0.position' must be finite, got [inf, 1.5]"),
        # These two name the obstacle, not 'start': the finiteness check runs before the keep-out check.
        (["obstacles.0.position=[.nan, 1.5]"], "'obstacles.0.position' must be finite, got [nan, 1.5]"),
        (["obstacles.0.radius=.inf"], "'obstacles.0.radius' must be finite, got inf"),
        (["time_limit_s=.inf"], "'time_limit_s' must be finite, got inf"),
        (["controller.state_weights=[10, .nan, 1]"], "'controller.state_weights' must be finite, got [10.0, nan, 1.0]"),
        (["walls=[{points: [[0, 0], [1, .nan]]}]"], "'walls.0.points' must be finite, got [[0.0, 0.0], [1.0, nan]]"),
        (["workspace.x_max=.inf"], "'workspace.x_max' must be finite, got inf"),
        (["start.x=1" + "0" * 400], "'start.x' must be finite, got 1000"),  # an integer beyond any float
        (["controller.horizon=" + str(2**63)], "'controller.horizon' must be a 64-bit integer"),
        (["lidar.fail_after_s=.nan"], "'lidar.fail_after_s' must be finite or .inf (never), got nan"),
        (["lidar.fail_after_s=-.inf"], "'lidar.fail_after_s' must be finite or .inf (never), got -inf"),
        (["lidar.fail_after_s=-1"], "'lidar.fail_after_s' must be >= 0"),
        (["lidar.seed=-1"], "'lidar.seed' must be >= 0"),  # numpy refuses a negative seed at run time
    ],
)
def test_every_number_is_finite_and_named(overrides, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        parse_scenario(BASE, overrides=overrides)


def test_only_the_fault_time_may_be_infinite():
    assert load_scenario("paper-static", overrides=["lidar.fail_after_s=.inf"]).lidar.fail_after_s == math.inf
    assert load_scenario("paper-static", overrides=["lidar.fail_after_s=12.5"]).lidar.fail_after_s == 12.5


def test_numbers_are_checked_in_scenarios_built_in_python():
    scenario = load_scenario("paper-dynamic")
    bad = dc.replace(scenario, obstacles=[dc.replace(scenario.obstacles[0], velocity=[float("nan"), 0.0])])
    with pytest.raises(ScenarioError, match=re.escape("'obstacles.0.velocity' must be finite, got [nan, 0.0]")):
        validate_scenario(bad)
    bad = dc.replace(scenario, start=dc.replace(scenario.start, y=np.float64("-inf")))
    with pytest.raises(ScenarioError, match=re.escape("'start.y' must be finite")):
        validate_scenario(bad)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "scenario is empty: "),
        ("   \n# only a comment\n", "scenario is empty: "),
        ("---\n", "scenario is empty: "),
        ("{}", "scenario is empty: "),
        ("[1, 2]", "scenario must be a mapping of Scenario keys, got [1, 2]"),
        ("42", "scenario must be a mapping of Scenario keys, got 42"),
        ("just words", "scenario must be a mapping of Scenario keys, got 'just words'"),
        ("goal: {x: 1", "scenario is not valid YAML: "),
        ("goal: {x: !!float one}", "scenario is not valid YAML: could not convert string to float"),
        ("start: " + "[" * 3000 + "]" * 3000, "scenario is not valid YAML: "),  # PyYAML recurses per level
    ],
)
def test_empty_non_mapping_or_broken_document(text, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        parse_scenario(text)


@pytest.mark.parametrize(
    "override, message",
    [
        ("obstacles.0.position=[1,", "override 'obstacles.0.position': the value '[1,' is not valid YAML (expected"),
        ("start.x={", "override 'start.x': the value '{' is not valid YAML"),
        ("description=!!float abc", "override 'description': the value '!!float abc' is not valid YAML"),
        ("start.theta=!!timestamp 2001-13-45", "override 'start.theta': the value '!!timestamp 2001-13-45' is not"),
        ("obstacles.²=1", "override key 'obstacles.²': '²' is not a list index"),
        ("obstacles.x.radius=1", "override key 'obstacles.x': 'x' is not a list index"),
        ("controller.dt.x=1", "override key 'controller.dt.x': 'controller.dt' is a float, it has no keys"),
        ("obstacles.0.position.0.x=1", "override key 'obstacles.0.position.0.x': 'obstacles.0.position.0' is a float"),
    ],
)
def test_bad_override_is_a_scenario_error(override, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario("paper-static", overrides=[override])


def test_more_obstacles_than_controller_slots():
    # The controller keeps the nearest max_obstacles obstacles in its slots: more obstacles are fine.
    three = "obstacles=[{position: [1.5, 1.5]}, {position: [3.0, 0.5]}, {position: [0.5, 3.0]}]"
    scenario = load_scenario("paper-static", overrides=["controller.max_obstacles=1", three])
    assert len(scenario.obstacles) == 3 > scenario.controller.max_obstacles
    validate_scenario(scenario)


@pytest.mark.parametrize("name", shipped_scenarios())
def test_shipped_scenarios_validate(name):
    validate_scenario(load_scenario(name))


@pytest.mark.parametrize(
    "name, overrides, message",
    [
        (
            "paper-static",
            ["lidar.range_max=0.3"],
            "'lidar.range_max' is too short for obstacles.0: it is first confirmed at 0.32 m (detected at 0.45 m, "
            "less (0.22 + 0.00 m/s) x 0.60 s confirmation), inside its keep-out 0.45 m + stopping 0.022 m",
        ),
        (
            "paper-dynamic",
            ["lidar.range_max=0.3"],
            "'lidar.range_max' is too short for obstacles.0: it is first confirmed at 0.26 m (detected at 0.45 m, "
            "less (0.22 + 0.10 m/s) x 0.60 s confirmation), inside its keep-out 0.45 m + stopping 0.022 m",
        ),
        (  # 40 beams: 4 beams span 0.31 rad, which a 0.15 m obstacle fills at 0.49 m
            "paper-static",
            ["lidar.beams=40", "lidar.vary_beam_count=false"],
            "'lidar.beams' is too few for obstacles.0: it is first confirmed at 0.35 m (detected at 0.49 m",
        ),
        (  # the spread counts: 50 - 10 beams is as few as 40
            "paper-static",
            ["lidar.beams=50", "lidar.beam_count_spread=10"],
            "'lidar.beams' is too few for obstacles.0: it is first confirmed at 0.35 m (detected at 0.49 m",
        ),
        (
            "paper-static",
            ["lidar.beams=8", "lidar.beam_count_spread=0"],
            "'lidar.beams' is too few for obstacles.0: no distance puts estimator.min_points (4) of 8 beams on it",
        ),
        (  # slow confirmation: 30 scans of 0.2 s at 0.22 m/s cover 1.32 m
            "paper-static",
            ["lidar.range_max=1.5", "estimator.confirm_hits=30"],
            "'lidar.range_max' is too short for obstacles.0: it is first confirmed at 0.33 m (detected at 1.65 m, "
            "less (0.22 + 0.00 m/s) x 6.00 s confirmation)",
        ),
        (  # a fast obstacle closes the gap faster
            "paper-static",
            ["lidar.range_max=1.0", "obstacles.0.velocity=[-1.0, 0.0]"],
            "'lidar.range_max' is too short for obstacles.0: it is first confirmed at 0.42 m (detected at 1.15 m, "
            "less (0.22 + 1.00 m/s) x 0.60 s confirmation)",
        ),
    ],
)
def test_lidar_that_cannot_see_in_time_is_rejected(name, overrides, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario(name, overrides=overrides)


def test_lidar_rule_holds_only_for_lidar_perception():
    assert load_scenario("paper-static", overrides=["lidar.range_max=0.3", "perception=oracle"]).lidar.range_max == 0.3
    # Dropouts and noise a LiDAR cannot work with are refused; simulated on purpose, they are faults for the
    # sensor-health monitor to catch.
    with pytest.raises(ScenarioError, match="'lidar.noise_std'"):
        load_scenario("paper-static", overrides=["lidar.dropout_probability=0.9", "lidar.noise_std=0.2"])
    faulty = ["lidar.dropout_probability=0.9", "lidar.noise_std=0.2"]
    load_scenario("paper-static", overrides=[*faulty, "lidar.fault_injection=true"])
    load_scenario("paper-static", overrides=[*faulty, "perception=oracle"])
    # Just enough: detected at 0.3 + 0.15 m, confirmed after 0.6 s at 0.22 m/s: 0.318 m >= 0.15 + 0.05 + 0.022 m.
    load_scenario("paper-static", overrides=["lidar.range_max=0.3", "controller.safety_margin=0.05"])


@pytest.mark.parametrize(
    "override, message",
    [
        ("sensor_health.min_return_fraction=1.5", "'sensor_health.min_return_fraction' must be in [0, 1]"),
        ("sensor_health.min_expected_beams=0", "'sensor_health.min_expected_beams' must be >= 1"),
        ("sensor_health.max_age_s=-1", "'sensor_health.max_age_s' must be > 0"),
        ("sensor_health.range_tolerance=0", "'sensor_health.range_tolerance' must be > 0"),
        ("sensor_health.max_pose_extrapolation_s=-0.1", "'sensor_health.max_pose_extrapolation_s' must be >= 0"),
        ("workspace.wall_offset=0", "'workspace.wall_offset' must be > 0"),
        ("lidar.period=0.4", "'sensor_health.max_age_s' must exceed lidar.period + controller.dt (0.5 s)"),
    ],
)
def test_sensor_health_and_room_values_are_checked(override, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario("paper-static", overrides=[override])


def test_an_exponent_yaml_reads_as_text_gets_a_hint():
    with pytest.raises(ScenarioError, match=re.escape("YAML reads 1e9 as text: write it with a point")):
        load_scenario("paper-static", overrides=["sensor_health.max_age_s=1e9"])
