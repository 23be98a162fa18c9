import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_mpccbf.config import load_scenario
from drake_mpccbf.control.policy import CbfQpPolicy, MpcCbfPolicy
from drake_mpccbf.controller_values import ControllerDiagnostics, ControllerMemory
from drake_mpccbf.mpc.problem import REFERENCE_FEASIBLE
from drake_mpccbf.planning.reference import scenario_reference
from drake_mpccbf.port_values import Obstacle, ObstacleList, ReferenceTrajectory
from drake_mpccbf.systems import DifferentialDriveRobot, ObstacleField, ReferencePlanner, make_controller


@pytest.fixture
def scenario():
    return load_scenario("paper-static")


def test_robot_ports_and_saturated_update(scenario):
    robot = DifferentialDriveRobot(scenario.robot, 0.1, initial_pose=(1.0, 2.0, 0.0))
    assert robot.GetInputPort("command").size() == 2 and robot.GetOutputPort("pose").size() == 3
    context = robot.CreateDefaultContext()
    np.testing.assert_allclose(robot.GetOutputPort("pose").Eval(context), [1.0, 2.0, 0.0])
    robot.GetInputPort("command").FixValue(context, [1.0, 10.0])  # beyond both limits
    simulator = Simulator(robot, context)
    simulator.AdvanceTo(0.05)  # the update at t=0 has run
    np.testing.assert_allclose(robot.GetOutputPort("pose").Eval(context), [1.022, 2.0, 0.284])


@pytest.mark.parametrize("model", ["ideal", "turtlebot3"])
def test_robot_has_the_same_ports_for_both_plants(scenario, model):
    """pose, odometry and velocity on both plants; the ideal robot's velocity is the command its last step
    applied, saturated to the box (not cut by the wheel limit), and zero before its first step."""
    plant = dc.replace(scenario.plant, model=model)
    robot = DifferentialDriveRobot(
        dc.replace(scenario.robot, wheel_speed_max=0.2), 0.1, initial_pose=(1.0, 2.0, 0.0), plant=plant
    )
    names = [robot.get_output_port(i).get_name() for i in range(robot.num_output_ports())]
    assert names == ["pose", "odometry", "velocity"]
    assert [robot.GetOutputPort(name).size() for name in names] == [3, 3, 2]
    if model == "ideal":
        context = robot.CreateDefaultContext()
        np.testing.assert_array_equal(robot.GetOutputPort("velocity").Eval(context), [0.0, 0.0])
        robot.GetInputPort("command").FixValue(context, [1.0, -10.0])  # beyond both limits
        Simulator(robot, context).AdvanceTo(0.05)  # the update at t=0 has run
        np.testing.assert_array_equal(robot.GetOutputPort("velocity").Eval(context), [0.22, -2.84])


def test_robot_wraps_heading(scenario):
    robot = DifferentialDriveRobot(scenario.robot, 0.1, initial_pose=(0.0, 0.0, 3.1))
    context = robot.CreateDefaultContext()
    robot.GetInputPort("command").FixValue(context, [0.0, 2.0])
    Simulator(robot, context).AdvanceTo(0.05)
    assert robot.GetOutputPort("pose").Eval(context)[2] == pytest.approx(3.3 - 2 * np.pi)


def test_obstacle_field_moves_at_constant_velocity():
    scenario = load_scenario("paper-dynamic")
    field = ObstacleField(scenario.obstacles)
    context = field.CreateDefaultContext()
    context.SetTime(10.0)
    obstacles = field.GetOutputPort("obstacles_W").Eval(context)
    assert isinstance(obstacles, ObstacleList) and obstacles.stamp == 10.0
    np.testing.assert_allclose(obstacles.centres(), [[3.0 - 0.7071067811865475, 3.0 - 0.7071067811865475]])
    assert obstacles.radii().tolist() == [0.15]


def test_planner_reference_is_time_indexed_and_feasible(scenario):
    planner = ReferencePlanner(
        scenario.planner,
        scenario.robot,
        scenario.controller,
        goal=scenario.goal,
        goal_tolerance=scenario.goal_tolerance,
    )
    context = planner.CreateDefaultContext()
    context.SetTime(2.0)
    planner.GetInputPort("pose").FixValue(context, [0.0, 0.0, 0.0])
    planner.GetInputPort("obstacles_W").FixValue(context, ObstacleList(0.0))
    reference = planner.GetOutputPort("reference").Eval(context)
    assert isinstance(reference, ReferenceTrajectory)
    N = scenario.controller.horizon
    np.testing.assert_allclose(reference.times, 2.0 + 0.1 * np.arange(N + 1))
    assert reference.states.shape == (N + 1, 3) and reference.inputs.shape == (N, 2)
    assert np.all(np.abs(reference.inputs[:, 0]) <= 0.22 + 1e-12)
    assert np.all(np.abs(reference.inputs[:, 1]) <= 2.84 + 1e-12)
    # It moves toward the goal (3, 3).
    assert np.linalg.norm(reference.states[-1, :2] - [3, 3]) < np.linalg.norm([3, 3])


def test_controller_ports_and_first_command(scenario):
    controller = make_controller(scenario)
    context = controller.CreateDefaultContext()
    z = np.array([0.0, 0.0, 0.0])
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.5, 1.5]), 0.15, np.zeros(2)),))
    reference = scenario_reference(scenario, z, 0.0, ObstacleList(0.0), np.zeros(0))
    controller.GetInputPort("pose").FixValue(context, z)
    controller.GetInputPort("reference").FixValue(context, reference)
    controller.GetInputPort("obstacles_W").FixValue(context, obstacles)
    idle = controller.GetOutputPort("diagnostics").Eval(context)
    assert isinstance(idle, ControllerDiagnostics) and idle.mode == "idle"
    np.testing.assert_allclose(controller.GetOutputPort("command").Eval(context), [0.0, 0.0])
    simulator = Simulator(controller, context)
    simulator.AdvanceTo(0.05)
    diagnostics = controller.GetOutputPort("diagnostics").Eval(context)
    command = controller.GetOutputPort("command").Eval(context)
    # Far from the obstacle the reference meets every constraint: it is the optimum, sent without a solve.
    assert diagnostics.mode == "mpc" and diagnostics.solver_status == REFERENCE_FEASIBLE
    assert diagnostics.time == 0.0 and diagnostics.solve_time_s > 0
    assert diagnostics.predicted_states.shape == (9, 3)
    np.testing.assert_allclose(diagnostics.h, [1.5**2 * 2 - 0.45**2])
    np.testing.assert_allclose(command, diagnostics.command)
    np.testing.assert_allclose(command, reference.inputs[0])


def test_the_controller_keeps_its_memory_in_a_state_of_its_own(scenario):
    controller = make_controller(scenario)
    context = controller.CreateDefaultContext()
    z = np.array([0.0, 0.0, 0.0])
    reference = scenario_reference(scenario, z, 0.0, ObstacleList(0.0), np.zeros(0))
    controller.GetInputPort("pose").FixValue(context, z)
    controller.GetInputPort("reference").FixValue(context, reference)
    controller.GetInputPort("obstacles_W").FixValue(context, ObstacleList(0.0))
    memory = context.get_abstract_state(controller._memory_index).get_value
    at_rest = memory()
    assert at_rest.plan_mode == "idle" and not at_rest.command.any() and at_rest.planned_inputs.shape == (0, 2)
    Simulator(controller, context).AdvanceTo(0.05)
    diagnostics = controller.GetOutputPort("diagnostics").Eval(context)
    assert isinstance(memory(), ControllerMemory) and memory().plan_mode == diagnostics.mode == "mpc"
    np.testing.assert_array_equal(memory().command, diagnostics.command)  # in flight
    np.testing.assert_array_equal(memory().planned_inputs, reference.inputs)  # the reference was the optimum
    np.testing.assert_array_equal(memory().predicted_states, diagnostics.predicted_states)
    assert not hasattr(diagnostics, "planned_inputs")  # the diagnostics port shows no memory


def test_baseline_controller_has_the_same_ports(scenario):
    def ports(system):
        inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
        outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
        return inputs, outputs

    baseline = make_controller(load_scenario("paper-static", overrides=["controller.kind=cbf_qp"]))
    mpc = make_controller(scenario)
    assert isinstance(baseline.policy, CbfQpPolicy) and isinstance(mpc.policy, MpcCbfPolicy)
    assert ports(baseline) == ports(mpc)


def test_the_oracle_in_the_odometry_frame_keeps_each_obstacle_where_it_is_relative_to_the_robot():
    from drake_mpccbf.systems.odometry_frame import in_odometry_frame

    def body(p, pose):  # a point in the robot's body frame
        c, s = np.cos(pose[2]), np.sin(pose[2])
        return np.array([[c, s], [-s, c]]) @ (np.asarray(p) - pose[:2])

    rng = np.random.default_rng(4)
    world = ObstacleList(
        2.5,
        tuple(
            Obstacle(rng.uniform(-2, 2, 2), 0.2, rng.uniform(-0.1, 0.1, 2), np.diag([0.01, 0.0004]), track_id=i)
            for i in range(3)
        ),
    )
    pose, odometry = np.array([1.0, 0.5, 0.3]), np.array([1.2, 0.4, -0.5])
    seen = in_odometry_frame(world, pose, odometry)
    assert seen.stamp == world.stamp and [o.track_id for o in seen.obstacles] == [0, 1, 2]
    for true, moved in zip(world.obstacles, seen.obstacles, strict=True):
        np.testing.assert_allclose(body(moved.p_WO, odometry), body(true.p_WO, pose), atol=1e-12)
        velocity_in_body = body(moved.v_WO, np.r_[0.0, 0.0, odometry[2]])
        np.testing.assert_allclose(velocity_in_body, body(true.v_WO, np.r_[0.0, 0.0, pose[2]]), atol=1e-12)
        turn_to_body = [np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) for a in (odometry[2], pose[2])]
        seen_in_body = turn_to_body[0] @ moved.position_covariance @ turn_to_body[0].T
        np.testing.assert_allclose(
            seen_in_body, turn_to_body[1] @ true.position_covariance @ turn_to_body[1].T, atol=1e-12
        )
        assert moved.radius == true.radius
    same = in_odometry_frame(world, pose, pose)
    for true, moved in zip(world.obstacles, same.obstacles, strict=True):
        np.testing.assert_allclose(moved.p_WO, true.p_WO, atol=1e-15)
