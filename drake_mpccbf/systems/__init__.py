"""Drake LeafSystems of the closed loop."""

from drake_mpccbf.systems.controller import SafetyController, make_controller
from drake_mpccbf.systems.estimator import LidarObstacleEstimator
from drake_mpccbf.systems.lidar import Lidar2d
from drake_mpccbf.systems.meshcat_view import MeshcatLiveView
from drake_mpccbf.systems.obstacle_field import ObstacleField
from drake_mpccbf.systems.odometry_frame import OdometryFrameObstacles
from drake_mpccbf.systems.planner import ReferencePlanner
from drake_mpccbf.systems.robot import DifferentialDriveRobot

__all__ = [
    "DifferentialDriveRobot",
    "Lidar2d",
    "LidarObstacleEstimator",
    "MeshcatLiveView",
    "ObstacleField",
    "OdometryFrameObstacles",
    "ReferencePlanner",
    "SafetyController",
    "make_controller",
]
