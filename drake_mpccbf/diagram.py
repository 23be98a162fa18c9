"""Wire the closed loop of one scenario into a Drake Diagram."""

from __future__ import annotations

import dataclasses as dc

from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_mpccbf.scenario import Scenario
from drake_mpccbf.systems import DifferentialDriveRobot, MpcCbfController, ObstacleField, ReferencePlanner


@dc.dataclass
class ClosedLoop:
    """The built diagram and handles to its systems."""

    diagram: Diagram
    robot: DifferentialDriveRobot
    obstacles: ObstacleField
    planner: ReferencePlanner
    controller: MpcCbfController


def build_closed_loop(scenario: Scenario) -> ClosedLoop:
    """ObstacleField -> (planner, controller); robot pose -> (planner, controller) -> robot."""
    builder = DiagramBuilder()
    robot = builder.AddNamedSystem(
        "robot", DifferentialDriveRobot(scenario.robot, scenario.controller.dt, scenario.start.as_array())
    )
    obstacles = builder.AddNamedSystem("obstacle_field", ObstacleField(scenario.obstacles))
    planner = builder.AddNamedSystem("planner", ReferencePlanner(scenario))
    controller = builder.AddNamedSystem("controller", MpcCbfController(scenario))
    builder.Connect(robot.GetOutputPort("pose"), planner.GetInputPort("pose"))
    builder.Connect(robot.GetOutputPort("pose"), controller.GetInputPort("pose"))
    builder.Connect(obstacles.GetOutputPort("obstacles_W"), planner.GetInputPort("obstacles_W"))
    builder.Connect(obstacles.GetOutputPort("obstacles_W"), controller.GetInputPort("obstacles_W"))
    builder.Connect(planner.GetOutputPort("reference"), controller.GetInputPort("reference"))
    builder.Connect(controller.GetOutputPort("command"), robot.GetInputPort("command"))
    diagram = builder.Build()
    diagram.set_name("mpc_cbf_closed_loop")
    return ClosedLoop(diagram, robot, obstacles, planner, controller)
