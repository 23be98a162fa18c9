"""The turtlebot3 plant: the Burger's firmware limits, its motors' refusal, lag and latency (drake_mpccbf.robot)."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpccbf.config import (
    PlantConfig,
    RobotLimits,
    ScenarioError,
    load_scenario,
    validate_scenario,
)
from drake_mpccbf.robot import limits, plant
from drake_mpccbf.robot.model import wheel_limit_speed, within_wheel_limits
from drake_mpccbf.systems import DifferentialDriveRobot
from drake_mpccbf.viability.kernel import spec_for

BURGER = PlantConfig(model="turtlebot3")


def test_firmware_limits_are_the_burgers():
    assert limits.FIRMWARE_V_MAX == pytest.approx(0.2108, abs=1e-4)  # 0.033 m x 2 pi x 61 rpm / 60 s
    assert limits.FIRMWARE_OMEGA_MAX == pytest.approx(2.635, abs=1e-3)  # over the 0.080 m turning radius
    assert wheel_limit_speed(BURGER) == pytest.approx(265 / 1263.632956882)  # 0.2097 m/s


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


def test_the_node_truncates_as_a_cast_of_100_u_does():
    np.testing.assert_allclose(
        limits.node_command([[0.29, -2.55], [0.0199, 0.03], [np.nan, 1.0]]),
        [[0.28, -2.54], [0.01, 0.03], [0.0, 1.0]],
        atol=1e-15,
    )


def test_the_wheel_limits_are_the_polygon_after_the_nodes_truncation():
    commands = np.array(
        [[0.2097, 0.0], [0.0, 2.62], [0.1, 1.3], [0.22, 0.0], [0.1, 1.4], [0.0, 2.7], [-0.2, -0.1], [0.215, 0.0]]
    )
    inside = within_wheel_limits(commands, BURGER)
    assert inside.tolist() == [True, True, True, False, False, False, True, True]  # 0.215 is sent as 0.21
    # The exact test agrees with the firmware and motors on every command of a grid over the ideal box.
    v, omega = np.meshgrid(np.linspace(-0.22, 0.22, 45), np.linspace(-2.84, 2.84, 41))
    grid = np.column_stack([v.ravel(), omega.ravel()])
    goals = np.array([plant.firmware_wheel_goals(u, np.full(2, np.nan), BURGER) for u in grid])
    clamped = (np.abs(limits.node_command(grid)) > [limits.FIRMWARE_V_MAX, limits.FIRMWARE_OMEGA_MAX]).any(axis=1)
    applied = ~np.isnan(goals).any(axis=1) & ~clamped
    np.testing.assert_array_equal(within_wheel_limits(grid, BURGER), applied)
    # And the polygon is sufficient: every command in it is applied as sent.
    polygon = np.abs(grid[:, 0]) + 0.08 * np.abs(grid[:, 1]) <= wheel_limit_speed(BURGER)
    assert np.all(applied[polygon]) and 0 < polygon.sum() < applied.sum()


def test_commands_reach_the_wheels_after_the_latency_and_with_the_lag():
    config = dc.replace(BURGER, command_latency_s=0.05, wheel_lag_s=0.1)
    state = plant.initial_state(config, np.zeros(3))
    speeds = []
    for _ in range(60):
        state = plant.turtlebot3_tick(state, [0.1, 0.0], config)
        speeds.append(plant.body_velocity_of(state)[0])  # both wheels alike: v is each one's speed
    goal = 126 / limits.UNITS_PER_M_S  # 0.1 m/s is 126.36 units, truncated
    assert speeds[5] == 0.0 and speeds[6] > 0.0  # 5 ticks in flight, then the firmware's next 20 ms sample
    # First order from the tick the goal was set (tick 6): 1 - exp(-k dt / tau) of the goal, k ticks later.
    for k in (1, 10, 50):
        assert speeds[5 + k] == pytest.approx(goal * (1.0 - np.exp(-k * 0.01 / 0.1)), rel=1e-9)


def test_the_drake_system_runs_the_plants_code_a_tick_at_a_time():
    """The pose moves between the controller's samples too, as the robot does (the LiDAR's sweep casts from it),
    not once per sample."""
    scenario = load_scenario("paper-static")
    robot = DifferentialDriveRobot(scenario.robot, 0.1, initial_pose=(1.0, 2.0, 0.5), plant=BURGER)
    context = robot.CreateDefaultContext()
    robot.GetInputPort("command").FixValue(context, [0.15, 0.5])
    simulator = Simulator(robot, context)
    start = plant.initial_state(BURGER, np.array([1.0, 2.0, 0.5]))
    for end, ticks in ((0.655, 66), (1.095, 110)):  # ticks at t = 0, 0.01, ... up to end
        simulator.AdvanceTo(end)
        expected = plant.turtlebot3_hold(start, [0.15, 0.5], BURGER, ticks * 0.01)
        np.testing.assert_allclose(robot.GetOutputPort("pose").Eval(context), plant.pose_of(expected), atol=1e-12)


def test_from_rest_a_022_command_leaves_the_burger_standing_unless_the_motors_clamp():
    scenario = load_scenario("paper-static")
    final = {}
    for rule in ("reject", "clamp"):
        robot = DifferentialDriveRobot(
            scenario.robot, 0.1, initial_pose=(0.0, 0.0, 0.0), plant=dc.replace(BURGER, over_limit=rule)
        )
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
        ("wheel_slip", [0.5, 0.0], "plant.wheel_slip"),
        ("wheel_slip", [0.01], "plant.wheel_slip"),
        ("odometry_heading", "compass", "plant.odometry_heading"),
        ("lidar_driver", "ld06", "plant.lidar_driver"),
    ],
)
def test_bad_plant_settings_are_named(key, value, message):
    scenario = load_scenario("paper-static")
    bad = dc.replace(scenario, plant=dc.replace(BURGER, **{key: value}))
    with pytest.raises(ScenarioError, match=message.replace(".", r"\.")):
        validate_scenario(bad)


def test_the_ideal_robot_refuses_odometry_errors_and_a_lidar_driver_it_does_not_model():
    for key in ("plant.wheel_slip=[0.01, 0.0]", "plant.gyro_bias_rad_s=0.001", "plant.lidar_driver=ld08"):
        with pytest.raises(ScenarioError, match="turtlebot3 plant only"):
            load_scenario("paper-static", overrides=[key])
    with pytest.raises(ScenarioError, match="gyro_bias_rad_s' does nothing with plant.odometry_heading: wheels"):
        load_scenario(
            "paper-static",
            overrides=["robot_profile=burger", "plant.gyro_bias_rad_s=0.001", "plant.odometry_heading=wheels"],
        )


def _drive(config, commands, ticks_each=100):
    state = plant.initial_state(config, np.array([0.5, -0.2, 0.4]))
    for command in commands:
        for _ in range(ticks_each):
            state = plant.turtlebot3_tick(state, np.asarray(command), config)
    return state


def test_without_slip_or_bias_the_odometry_is_the_pose_bit_for_bit():
    state = _drive(BURGER, [[0.15, 0.6], [-0.1, -1.2], [0.2, 0.0]])
    np.testing.assert_array_equal(plant.odometry_of(state), plant.pose_of(state))
    assert not BURGER.odometry_drifts() and not dc.replace(BURGER, odometry_heading="wheels").odometry_drifts()


def test_the_odometry_counts_what_the_wheels_turn_and_takes_the_imus_drifting_heading():
    slip, bias = 0.03, 0.004
    straight = dc.replace(BURGER, wheel_slip=[slip, slip], gyro_bias_rad_s=bias)
    state = _drive(straight, [[0.15, 0.0]] * 10)  # 10 s
    start = np.array([0.5, -0.2, 0.4])
    travelled = np.linalg.norm(plant.pose_of(state)[:2] - start[:2])
    assert plant.pose_of(state)[2] == pytest.approx(start[2], abs=1e-12)  # equal slip: still straight
    assert plant.odometry_of(state)[2] - start[2] == pytest.approx(bias * 10.0, rel=1e-9)  # the gyro's bias
    counted = np.linalg.norm(plant.odometry_of(state)[:2] - start[:2])  # along an arc turned by 0.04 rad
    assert travelled == pytest.approx((1 - slip) * counted, rel=1e-3)
    # One wheel slipping turns the robot: the IMU sees the turn, the wheels' difference does not.
    left = dc.replace(BURGER, wheel_slip=[0.05, 0.0])
    for heading, seen in (("imu", True), ("wheels", False)):
        state = _drive(dc.replace(left, odometry_heading=heading), [[0.15, 0.0]] * 5)
        turned = plant.pose_of(state)[2] - 0.4
        wheel = np.trunc(0.15 * limits.UNITS_PER_M_S) / limits.UNITS_PER_M_S  # as the motors hold it
        moving = 5.0 - BURGER.command_latency_s - BURGER.wheel_lag_s  # less the latency and the lag's lost travel
        assert turned == pytest.approx(0.05 * wheel / 0.16 * moving, rel=0.01)  # (w_r - 0.95 w_l) / L
        assert plant.odometry_of(state)[2] - 0.4 == pytest.approx(turned if seen else 0.0, abs=1e-12)


def test_a_controller_period_off_the_plants_tick_is_refused():
    for dt in ("0.105", "1.0e-12"):
        with pytest.raises(ScenarioError, match=r"controller\.dt.*0\.01 s tick"):
            load_scenario(
                "paper-static", overrides=["mismatch_study=true", "plant.model=turtlebot3", f"controller.dt={dt}"]
            )
    load_scenario("paper-static", overrides=["controller.dt=0.105"])  # the ideal plant takes any dt
    with pytest.raises(ValueError, match="not a positive multiple"):
        plant.turtlebot3_hold(plant.initial_state(BURGER, np.zeros(3)), np.zeros(2), BURGER, 0.015)


class _Loopback:
    """A participant that records nothing: the emulator's plant is stepped by hand."""

    def reader(self, *args, **kwargs):
        return None

    def writer(self, *args):
        return self

    def write(self, *args):
        return None


@pytest.mark.parametrize("model", ["ideal", "turtlebot3", "turtlebot3 drifting"])
def test_the_emulator_ticks_the_scenarios_plant(model):
    from drake_mpccbf.hardware.emulator import TurtleBot3Emulator

    drift = ["plant.wheel_slip=[0.03, 0.0]", "plant.gyro_bias_rad_s=0.01"] if "drifting" in model else []
    robot = model.split()[0].replace("turtlebot3", "burger")
    scenario = load_scenario("paper-static", robot=robot, overrides=["start.theta=0.3", *drift])
    emulator = TurtleBot3Emulator(scenario, _Loopback())
    commands = [np.array([0.15, 0.6])] * 30 + [np.array([np.nan, 0.2])] * 5
    for command in commands:
        emulator._tick(command)
    if model == "ideal":
        pose, velocity = scenario.start.as_array(), np.zeros(2)
        for command in commands:
            velocity = plant.ideal_velocity(command, scenario.robot)
            pose = plant.ideal_step(pose, command, scenario.robot, 0.01)
    else:
        state = plant.initial_state(scenario.plant, scenario.start.as_array())
        for command in commands:
            state = plant.turtlebot3_tick(state, command, scenario.plant)
        pose, velocity = plant.pose_of(state), plant.body_velocity_of(state)
        np.testing.assert_array_equal(emulator.odometry, plant.odometry_of(state))  # what /odom carries
        assert ("drifting" in model) == (not np.array_equal(emulator.odometry, emulator.pose))
    np.testing.assert_array_equal(emulator.pose, pose)
    np.testing.assert_array_equal(emulator.velocity, velocity)
    assert np.all(np.isfinite(emulator.pose))  # a NaN command is taken as 0 by both plants


def _recorded_run(path, config, seconds=20.0):
    """A bag of the turtlebot3 plant under random steps inside the wheel limits: /cmd_vel at 10 Hz, /odom at 20 Hz,
    logged on the plant's clock, as hil records a real robot."""
    from drake_mpccbf.hardware.bag import BagRecorder
    from drake_mpccbf.hardware.ros2_conversions import odometry_message, twist_message

    rng = np.random.default_rng(3)
    recorder = BagRecorder(path)
    state, command = plant.initial_state(config, np.zeros(3)), np.zeros(2)
    for k in range(round(seconds / 0.01)):
        t = k * 0.01
        if k % 10 == 0:
            v = rng.uniform(-0.15, 0.15)
            command = np.array([v, rng.uniform(-1, 1) * (0.2 - abs(v)) / 0.08])
            recorder.write("/cmd_vel", twist_message(command, False, t), log_time_s=t)
        if k % 5 == 0:
            recorder.write(
                "/odom", odometry_message(plant.pose_of(state), plant.body_velocity_of(state), t), log_time_s=t
            )
        state = plant.turtlebot3_tick(state, command, config)
    recorder.close()
    return path


def test_fit_plant_recovers_the_latency_and_lag_of_a_recorded_run(tmp_path):
    from drake_mpccbf.hardware.plant_fit import fit_recorded_run, read_recorded_run

    truth = dc.replace(BURGER, command_latency_s=0.07, wheel_lag_s=0.12)
    fit = fit_recorded_run(read_recorded_run(_recorded_run(tmp_path / "run.mcap", truth)), BURGER)
    assert fit.command_latency_s == pytest.approx(0.07) and fit.wheel_lag_s == pytest.approx(0.12, abs=0.005)
    assert fit.rms_wheel_speed_m_s < 1e-9 < 0.01 < fit.rms_without_lag_m_s  # noiseless: the plant itself
    assert fit.overrides() == [
        "plant.command_latency_s=0.07",
        "plant.wheel_lag_s=0.12",
        "controller.response.latency_s=0.075",  # the controller's model follows the fitted plant
        "controller.response.lag_s=0.12",
    ]


def test_fit_plant_recovers_the_plant_of_a_simulated_runs_bag(tmp_path):
    """`simulate --bag` writes the turtlebot3 plant's wheel speeds as /odom's twist, as the robot's node does, so
    the fit calibrates against a simulated run too; it wrote the command, which fitted no lag at all."""
    from drake_mpccbf.hardware.bag import write_run_bag
    from drake_mpccbf.hardware.plant_fit import fit_recorded_run, read_recorded_run
    from drake_mpccbf.simulation import simulate

    truth = ["plant.command_latency_s=0.07", "plant.wheel_lag_s=0.12", "time_limit_s=10"]
    result = simulate(
        load_scenario("paper-dynamic", overrides=["mismatch_study=true", "plant.model=turtlebot3", *truth])
    )
    fit = fit_recorded_run(read_recorded_run(write_run_bag(result, tmp_path / "run.mcap")), BURGER)
    assert (fit.command_latency_s, fit.wheel_lag_s) == pytest.approx((0.07, 0.12)) and fit.rms_wheel_speed_m_s < 1e-9


def test_fit_plant_cli_prints_the_overrides_and_names_a_missing_topic(tmp_path, capsys):
    from drake_mpccbf.cli import main
    from drake_mpccbf.hardware.bag import BagRecorder
    from drake_mpccbf.hardware.ros2_conversions import twist_message

    run = _recorded_run(tmp_path / "run.mcap", dc.replace(BURGER, command_latency_s=0.0, wheel_lag_s=0.05), 8.0)
    assert main(["fit-plant", str(run)]) == 0
    printed = capsys.readouterr().out
    assert "--set plant.command_latency_s=0 --set plant.wheel_lag_s=0.05" in printed
    assert "--set controller.response.latency_s=0.005 --set controller.response.lag_s=0.05" in printed
    commands_only = BagRecorder(tmp_path / "commands.mcap")
    commands_only.write("/cmd_vel", twist_message(np.array([0.1, 0.0]), False, 0.0), log_time_s=0.0)
    commands_only.close()
    assert main(["fit-plant", str(tmp_path / "commands.mcap")]) == 2
    assert "no /odom messages" in capsys.readouterr().err
    assert main(["fit-plant", str(tmp_path / "missing.mcap")]) == 2
    assert "not found" in capsys.readouterr().err


BURGER_LIMITS = RobotLimits(wheel_speed_max=0.2097)


def test_the_input_set_is_the_box_cut_by_the_wheel_limit():
    from drake_mpccbf.control.safety_check import input_grid

    box = RobotLimits()
    np.testing.assert_array_equal(box.input_vertices(), [[0.22, 2.84], [-0.22, 2.84], [-0.22, -2.84], [0.22, -2.84]])
    assert spec_for(box, 0.1).key() == "4e46ad114ab8e98b"  # the shipped box tables keep their key
    np.testing.assert_allclose(
        BURGER_LIMITS.input_vertices(), [[0.0, -2.62125], [0.2097, 0.0], [0.0, 2.62125], [-0.2097, 0.0]]
    )
    cut = RobotLimits(v_max=0.2, omega_max=2.0, wheel_speed_max=0.2097)
    assert len(cut.input_vertices()) == 8 and np.all(cut.contains(cut.input_vertices()))
    assert BURGER_LIMITS.contains([[0.1, 1.3], [0.1, 1.4], [0.2097, 0.0]]).tolist() == [True, False, True]
    np.testing.assert_allclose(BURGER_LIMITS.clip([0.22, 1.0]), np.array([0.22, 1.0]) * 0.2097 / 0.3, atol=1e-15)
    np.testing.assert_array_equal(box.clip([[0.3, -3.0], [0.1, 1.0]]), [[0.22, -2.84], [0.1, 1.0]])
    assert BURGER_LIMITS.speed_max() == 0.2097
    slack = RobotLimits(wheel_speed_max=0.5)  # above the box's corners (0.447 m/s): no rows, the box's grid
    assert len(slack.wheel_rows()[1]) == 0 and len(input_grid(slack)) == len(input_grid(box)) == 45


def _solve_toward_a_hard_turn(overrides):
    from drake_mpccbf.control.policy import keep_out_radii, make_mpc_problem
    from drake_mpccbf.planning.reference import scenario_reference
    from drake_mpccbf.port_values import ObstacleList

    scenario = load_scenario("paper-static", overrides=["robot.wheel_speed_max=0.2097", *overrides])
    c = scenario.controller
    z = np.array([0.0, 0.0, 1.2])  # the goal (3, 3) 0.4 rad to the right: the box's optimum is fast and turning
    none = ObstacleList(0.0, ())
    reference = scenario_reference(scenario, z, 0.0, none, np.zeros(0))
    reference = dc.replace(reference, inputs=np.tile([0.22, -1.5], (c.horizon, 1)))  # a reference outside the set
    return make_mpc_problem(scenario).solve(z, reference, none, keep_out_radii(none, c, none.stamp))


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_every_solver_mode_plans_within_the_wheel_limit(solver):
    solution = _solve_toward_a_hard_turn([f"controller.solver={solver}", "controller.accept_feasible_reference=false"])
    assert solution.success, solution.status
    wheel = np.abs(solution.inputs[:, 0]) + 0.08 * np.abs(solution.inputs[:, 1])
    assert np.max(wheel) <= 0.2097 + 1e-6 and np.max(wheel) > 0.2  # it uses the set, up to its edge


@pytest.mark.parametrize("obstacle", [None, (0.7, 0.1)])  # free; a DCBF row and the wheel limit both binding
def test_the_cbf_qp_solves_within_the_wheel_limit_and_the_fallback_searches_it(obstacle):
    """The QP's optimum is the weighted projection onto {DCBF rows} within the polygon (brute force on a fine
    grid), not the box's optimum scaled onto the polygon's edge (what clip alone would give)."""
    from drake_mpccbf.control.cbf_qp import CbfQpProblem, linearised_dcbf_rows
    from drake_mpccbf.control.safety_check import SafetyContext, input_grid
    from drake_mpccbf.port_values import Obstacle, ObstacleList

    scenario = load_scenario("paper-static", overrides=["robot.wheel_speed_max=0.2097", "controller.barrier=distance"])
    c, robot = scenario.controller, scenario.robot
    qp = CbfQpProblem(c, robot)
    z, u_nominal = np.zeros(3), np.array([0.22, 2.0])
    obstacles = ObstacleList(0.0, () if obstacle is None else (Obstacle(np.array(obstacle), 0.15, np.zeros(2)),))
    radii = np.full(len(obstacles), 0.15 + c.safety_margin)
    context = SafetyContext(
        obstacles=obstacles, radii=radii, t=0.0, dt=c.dt, gamma=c.gamma, limits=robot, lookahead=c.cbf_qp.lookahead
    )
    solution = qp.solve(context, z, u_nominal)
    assert solution.success
    v, omega = np.meshgrid(np.linspace(-0.2097, 0.2097, 801), np.linspace(-2.62125, 2.62125, 801))
    grid = np.column_stack([v.ravel(), omega.ravel()])
    A, b = linearised_dcbf_rows(context, z)
    feasible = robot.contains(grid, tolerance=0.0) & np.all(grid @ A.T >= b, axis=1)
    assert 0 < feasible.sum() <= robot.contains(grid, tolerance=0.0).sum()
    weights = np.asarray(c.cbf_qp.weights)
    best = np.min(np.sum(weights * (grid[feasible] - u_nominal) ** 2, axis=1))
    u = solution.command
    assert robot.contains(u, tolerance=1e-6) and np.all(A @ u >= b - 1e-6)  # feasible, to OSQP's tolerance
    assert np.sum(weights * (u - u_nominal) ** 2) <= best + 1e-6  # and no feasible grid point does better
    assert abs(u[0]) + 0.08 * abs(u[1]) == pytest.approx(0.2097, abs=1e-5)  # on the wheel limit
    assert not np.allclose(solution.command, robot.clip(u_nominal), atol=1e-2)
    grid = input_grid(robot)
    assert np.all(robot.contains(grid)) and len(grid) == len(np.unique(grid, axis=0)) == 73


def test_planning_within_the_wheel_limit_drives_the_burger_to_the_goal_with_every_command_applied():
    """paper-dynamic on the turtlebot3 plant, where a controller planning for the ideal robot sends commands the
    Burger refuses and can leave it standing to be run into (docs/design/robot.md), is reached, clear, with no
    command refused or clamped when the controller plans within the wheel limit."""
    from drake_mpccbf.simulation import simulate

    planned_in_the_polygon = ["mismatch_study=true", "plant.model=turtlebot3", "robot.wheel_speed_max=0.2097"]
    scenario = load_scenario("paper-dynamic", overrides=planned_in_the_polygon)  # no lag predicted
    summary = simulate(scenario).summary
    assert summary.reached and summary.min_h > 0 and summary.commands_outside_wheel_limits == 0


def test_a_drifting_burger_stops_where_its_odometry_says_and_is_judged_by_the_truth():
    """Slip on one wheel and a gyro bias: the robot reaches the goal by its odometry, which is all it knows, and
    misses it by ground truth by about the odometry's drift; it kept clear of the obstacle by ground truth, the
    oracle giving the obstacle where it is relative to the robot (in the odometry frame)."""
    from drake_mpccbf.simulation import simulate

    overrides = [
        "robot_profile=burger",
        "goal_tolerance=0.05",
        "plant.wheel_slip=[0.02, 0.0]",
        "plant.gyro_bias_rad_s=0.003",
    ]
    s = simulate(load_scenario("paper-static", overrides=overrides)).summary
    odometry = s.odometry
    assert odometry.reached and not s.reached and s.stop_reason.startswith("goal reached by odometry")
    assert 0.05 < odometry.final_drift_m < 0.3 and odometry.final_heading_drift_rad > 0.05
    miss = np.hypot(s.final_error.x, s.final_error.y)
    assert abs(miss - odometry.final_drift_m) < 0.05  # the miss is the drift, within the goal tolerance
    assert s.min_h > 0 and s.keep_out_entries_by_own_motion == 0 and s.commands_outside_wheel_limits == 0


def test_a_drifting_robots_lidar_tracks_are_in_its_odometry_frame_and_its_bag_reports_the_odometry(tmp_path):
    """The LiDAR casts from the true pose and the estimator places the points with the odometry: with a large
    gyro bias the static obstacle's track sits where the obstacle is relative to the robot (in the odometry
    frame), not at its world position. The run's bag carries the odometry on /odom, as the robot would."""
    from drake_mpccbf.hardware.bag import read_bag, write_run_bag
    from drake_mpccbf.hardware.ros2_conversions import pose_of
    from drake_mpccbf.port_values import Obstacle, ObstacleList
    from drake_mpccbf.simulation import simulate
    from drake_mpccbf.systems.odometry_frame import in_odometry_frame

    overrides = ["robot_profile=burger", "perception=lidar", "plant.gyro_bias_rad_s=0.02", "time_limit_s=12"]
    result = simulate(load_scenario("paper-static", overrides=overrides))
    s = result.signals
    k = int(np.searchsorted(s["t"], s["estimate_stamp"][-1]))  # the sample of the last estimate
    assert abs(s["odometry"][k, 2] - s["pose"][k, 2]) > 0.2  # the heading has drifted by 0.02 rad/s x 12 s
    track = s["estimates"][-1][np.isfinite(s["estimates"][-1][:, 0])][0, :2]
    obstacle = result.scenario.obstacles[0]
    seen = in_odometry_frame(
        ObstacleList(0.0, (Obstacle(np.asarray(obstacle.position), obstacle.radius, np.zeros(2)),)),
        s["pose"][k],
        s["odometry"][k],
    ).obstacles[0]
    assert np.linalg.norm(track - seen.p_WO) < 0.05  # where the robot sees it
    assert np.linalg.norm(track - np.asarray(obstacle.position)) > 0.2  # not where it is in the world
    bag = read_bag(write_run_bag(result, tmp_path / "run.mcap"))
    odometry = np.array([pose_of(m) for _, m in bag["/odom"]])
    np.testing.assert_allclose(odometry, s["odometry"], atol=1e-9)
