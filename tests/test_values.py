import copy

import numpy as np
import pytest

from drake_mpccbf.controller_values import ControllerDiagnostics
from drake_mpccbf.port_values import Obstacle, ObstacleList


def test_shared_values_are_not_copied_and_cannot_be_written():
    pose = np.array([1.0, 2.0, 0.5])
    diagnostics = ControllerDiagnostics(time=0.1, pose=pose, command=np.array([0.2, 0.0]))
    assert copy.deepcopy(diagnostics) is diagnostics and copy.copy(diagnostics) is diagnostics
    with pytest.raises(ValueError, match="read-only"):
        diagnostics.pose[0] = 0.0
    pose[0] = 9.0  # the caller's array stays its own: the value took a copy
    assert diagnostics.pose[0] == 1.0
    obstacles = ObstacleList(0.0, (Obstacle(np.array([1.0, 1.0]), 0.1, np.zeros(2)),))
    assert copy.deepcopy(obstacles) is obstacles
    with pytest.raises(ValueError, match="read-only"):
        obstacles.obstacles[0].v_WO[:] = 1.0
