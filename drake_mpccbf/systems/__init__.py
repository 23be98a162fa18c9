"""Drake LeafSystems of the closed loop."""

from drake_mpccbf.systems.controller import MpcCbfController
from drake_mpccbf.systems.obstacle_field import ObstacleField
from drake_mpccbf.systems.planner import ReferencePlanner
from drake_mpccbf.systems.robot import DifferentialDriveRobot

__all__ = ["DifferentialDriveRobot", "MpcCbfController", "ObstacleField", "ReferencePlanner"]
