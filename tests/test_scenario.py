import pytest
import yaml

from drake_mpccbf.scenario import (
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_text,
    shipped_scenarios,
)


def test_paper_scenarios_are_shipped():
    assert {"paper-static", "paper-dynamic"} <= set(shipped_scenarios())


@pytest.mark.parametrize("name", ["paper-static", "paper-dynamic", "crowded"])
def test_shipped_files_hold_every_parameter(name):
    written = yaml.safe_load(scenario_text(name))
    full = yaml.safe_load(dump_scenario(Scenario()))

    def keys(d, prefix=""):
        out = set()
        for k, v in d.items():
            out.add(prefix + k)
            if isinstance(v, dict):
                out |= keys(v, prefix + k + ".")
        return out

    assert keys(full) - {"obstacles", "walls"} <= keys(written)
    for obstacle in written["obstacles"]:
        assert set(obstacle) == {"position", "radius", "velocity"}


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
    s = load_scenario("paper-static", ["controller.horizon=20", "obstacles.0.radius=0.2", "start.theta=-1.5"])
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
        (["obstacles.0.radius=-0.15"], "'obstacles.0.radius' must be >= 0"),
        (["obstacles.0.position=[1]"], "'obstacles.0.position' must be [x, y]"),
        (["goal.x=1.6", "goal.y=1.6"], "'goal' lies inside the keep-out circle of static obstacles.0"),
        (["start.x=1.4", "start.y=1.4"], "'start' lies inside the keep-out circle of obstacles.0"),
        (["start.x=9"], "'start' (9.0, 0.0) lies outside the workspace"),
        (["goal_tolerance=0"], "'goal_tolerance' must be > 0"),
        (["robot=5"], "'robot' must be a mapping of RobotLimits keys"),
    ],
)
def test_bad_configuration_names_the_key(overrides, message):
    with pytest.raises(ScenarioError) as error:
        parse_scenario(BASE, overrides)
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
