"""The turtlebot3 plant: the Burger's firmware limits, its motors' refusal, lag and latency (drake_mpccbf.plant)."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpccbf import plant
from drake_mpccbf.scenario import PlantConfig, ScenarioError, load_scenario, validate_scenario
from drake_mpccbf.systems import DifferentialDriveRobot

BURGER = PlantConfig(model="turtlebot3")


def test_firmware_limits_are_the_burgers():
    assert plant.FIRMWARE_V_MAX == pytest.approx(0.2108, abs=1e-4)  # 0.033 m x 2 pi x 61 rpm / 60 s
    assert plant.FIRMWARE_OMEGA_MAX == pytest.approx(2.635, abs=1e-3)  # over the 0.080 m turning radius
    assert plant.wheel_limit_speed(BURGER) == pytest.approx(265 / 1263.632956882)  # 0.2097 m/s


def test_a_wheel_goal_over_the_velocity_limit_is_refused_and_the_previous_goal_kept():
    """ROBOTIS-GIT/turtlebot3#765: 0.22 m/s is clamped to 0.2108 m/s, 266 units, over the XL430's 265, and ignored."""
    rest = np.zeros(2)
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.22, 0.0], rest, BURGER), [0, 0])
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.22, 0.0], np.array([100, 120]), BURGER), [100, 120])
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.20, 0.0], rest, BURGER), [252, 252])  # trunc 252.7
    # Turning left at 0.15 m/s: the right wheel's 0.23 m/s is refused, so the robot turns right instead.
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.15, 1.0], rest, BURGER), [88, 0])
    clamping = dc.replace(BURGER, over_limit="clamp")
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.15, 1.0], rest, clamping), [88, 265])
    # The ROS 2 node truncates to 0.01 first: 0.0199 m/s is 0.01 m/s, 12 units.
    np.testing.assert_array_equal(plant.firmware_wheel_goals([0.0199, 0.0], rest, BURGER), [12, 12])


def test_the_wheel_limit_polygon():
    inside = plant.within_wheel_limits(
        np.array([[0.2097, 0.0], [0.0, 2.62], [0.1, 1.3], [0.22, 0.0], [0.1, 1.4], [0.0, 2.7], [-0.2, -0.1]]), BURGER
    )
    assert inside.tolist() == [True, True, True, False, False, False, True]


def test_commands_reach_the_wheels_after_the_latency_and_with_the_lag():
    config = dc.replace(BURGER, command_latency_s=0.05, wheel_lag_s=0.1)
    state = plant.initial_state(config, np.zeros(3))
    speeds = []
    for _ in range(60):
        state = plant.turtlebot3_tick(state, [0.1, 0.0], config)
        speeds.append(plant.wheel_speeds_of(state)[0])
    goal = 126 / plant.UNITS_PER_M_S  # 0.1 m/s is 126.36 units, truncated
    assert speeds[5] == 0.0 and speeds[6] > 0.0  # 5 ticks in flight, then the firmware's next 20 ms sample
    # First order from the tick the goal was set (tick 6): 1 - exp(-k dt / tau) of the goal, k ticks later.
    for k in (1, 10, 50):
        assert speeds[5 + k] == pytest.approx(goal * (1.0 - np.exp(-k * 0.01 / 0.1)), rel=1e-9)


def test_the_drake_system_runs_the_plants_code():
    scenario = load_scenario("paper-static")
    robot = DifferentialDriveRobot(scenario.robot, 0.1, (1.0, 2.0, 0.5), BURGER)
    context = robot.CreateDefaultContext()
    robot.GetInputPort("command").FixValue(context, [0.15, 0.5])
    Simulator(robot, context).AdvanceTo(1.05)  # 11 updates (t = 0 ... 1.0)
    expected = plant.turtlebot3_hold(plant.initial_state(BURGER, np.array([1.0, 2.0, 0.5])), [0.15, 0.5], BURGER, 1.1)
    np.testing.assert_allclose(robot.GetOutputPort("pose").Eval(context), plant.pose_of(expected), atol=1e-12)


def test_from_rest_a_022_command_leaves_the_burger_standing_unless_the_motors_clamp():
    scenario = load_scenario("paper-static")
    final = {}
    for rule in ("reject", "clamp"):
        robot = DifferentialDriveRobot(scenario.robot, 0.1, (0.0, 0.0, 0.0), dc.replace(BURGER, over_limit=rule))
        context = robot.CreateDefaultContext()
        robot.GetInputPort("command").FixValue(context, [0.22, 0.0])
        Simulator(robot, context).AdvanceTo(2.0)
        final[rule] = robot.GetOutputPort("pose").Eval(context)[0]
    assert final["reject"] == 0.0
    assert final["clamp"] == pytest.approx(0.2097 * 1.9, abs=0.03)  # 0.2097 m/s, less the 50 ms and the lag


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("model", "gazebo", "plant.model"),
        ("command_latency_s", 0.055, "plant.command_latency_s"),
        ("command_latency_s", -0.01, "plant.command_latency_s"),
        ("wheel_lag_s", -0.1, "plant.wheel_lag_s"),
        ("over_limit", "wrap", "plant.over_limit"),
        ("velocity_limit", 0, "plant.velocity_limit"),
    ],
)
def test_bad_plant_settings_are_named(key, value, message):
    scenario = load_scenario("paper-static")
    bad = dc.replace(scenario, plant=dc.replace(BURGER, **{key: value}))
    with pytest.raises(ScenarioError, match=message.replace(".", r"\.")):
        validate_scenario(bad)


def test_a_controller_period_off_the_plants_tick_is_refused():
    with pytest.raises(ScenarioError, match=r"controller\.dt.*0\.01 s tick"):
        load_scenario("paper-static", ["plant.model=turtlebot3", "controller.dt=0.105"])
    load_scenario("paper-static", ["controller.dt=0.105"])  # the ideal plant takes any dt
