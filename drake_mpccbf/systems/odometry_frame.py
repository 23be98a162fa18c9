"""Oracle obstacles as the robot would see them: in its odometry frame, not the world's."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from drake_mpccbf.port_values import NOT_OBSERVED, ObstacleList


def in_odometry_frame(obstacles: ObstacleList, pose: np.ndarray, odometry: np.ndarray) -> ObstacleList:
    """``obstacles`` (world frame) in the frame where the robot at ``pose`` [x, y, theta] (3,) believes it is at
    ``odometry`` (3,): each centre keeps its place relative to the robot (p_O = R(d) (p_W - p) + p_odom,
    d = theta_odom - theta), each velocity and covariance is turned by d. The identity when they agree."""
    turn = float(odometry[2] - pose[2])
    c, s = np.cos(turn), np.sin(turn)
    rotation = np.array([[c, -s], [s, c]])
    moved = tuple(
        dc.replace(
            o,
            p_WO=rotation @ (np.asarray(o.p_WO) - pose[:2]) + odometry[:2],
            v_WO=rotation @ np.asarray(o.v_WO),
            position_covariance=rotation @ o.position_covariance @ rotation.T,
        )
        for o in obstacles.obstacles
    )
    return dc.replace(obstacles, obstacles=moved)


class OdometryFrameObstacles(LeafSystem):
    """The true obstacles placed in the robot's odometry frame (``in_odometry_frame``): the oracle of a robot
    whose odometry drifts sees the obstacles where they are relative to it, as a perfect sensor would.

    Input ports:
      obstacles_W: ``ObstacleList``, world frame (the ``ObstacleField``).
      pose: [x, y, theta] (3,), the true pose; odometry: (3,), the odometry's.
    Output ports:
      obstacles_O: ``ObstacleList`` in the odometry frame, the same stamp.
    """

    def __init__(self):
        super().__init__()
        self._obstacles = self.DeclareAbstractInputPort("obstacles_W", AbstractValue.Make(NOT_OBSERVED))
        self._pose = self.DeclareVectorInputPort("pose", 3)
        self._odometry = self.DeclareVectorInputPort("odometry", 3)
        self.DeclareAbstractOutputPort("obstacles_O", lambda: AbstractValue.Make(NOT_OBSERVED), self.CalcObstacles)

    def CalcObstacles(self, context: Context, output: AbstractValue) -> None:
        output.set_value(
            in_odometry_frame(self._obstacles.Eval(context), self._pose.Eval(context), self._odometry.Eval(context))
        )
