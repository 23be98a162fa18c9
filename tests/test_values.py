import copy
import json

import numpy as np
import pytest

from drake_mpccbf.controller_values import ControllerDiagnostics, ControllerMemory, FallbackSource, Mode
from drake_mpccbf.port_values import Obstacle, ObstacleList, Verdict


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


def test_labels_are_their_text_in_comparisons_strings_json_and_arrays():
    assert Mode.BLIND == "blind" and f"{Mode.BLIND}" == str(Mode.BLIND) == "blind"
    assert (
        json.dumps({"mode": Mode.FALLBACK, "verdict": Verdict.UNHEALTHY})
        == '{"mode": "fallback", "verdict": "unhealthy"}'
    )
    recorded = np.full(2, "", dtype="<U8")
    recorded[0] = Mode.MPC
    assert recorded.tolist() == ["mpc", ""] and (recorded == Mode.MPC).tolist() == [True, False]
    assert np.array([Verdict.HEALTHY, Verdict.UNVERIFIABLE]).tolist() == ["healthy", "unverifiable"]


def test_controller_diagnostics_take_a_label_by_its_text_and_refuse_an_unknown_one():
    diagnostics = ControllerDiagnostics(mode="fallback", fallback_source="least_unsafe")  # FallbackChoice.source
    assert diagnostics.mode is Mode.FALLBACK and diagnostics.fallback_source is FallbackSource.LEAST_UNSAFE
    assert ControllerDiagnostics().mode is Mode.IDLE and ControllerDiagnostics().fallback_source is FallbackSource.NONE
    with pytest.raises(ValueError, match="'shifted' is not a valid FallbackSource"):
        ControllerDiagnostics(mode="fallback", fallback_source="shifted")
    with pytest.raises(ValueError, match="'MPC' is not a valid Mode"):
        ControllerDiagnostics(mode="MPC")


def test_the_default_memory_is_a_robot_at_rest_with_no_plan():
    memory = ControllerMemory()
    assert not memory.command.any() and not memory.arrival_velocity.any() and not memory.pending_error.any()
    assert memory.planned_inputs.shape == (0, 2) and memory.predicted_states.shape == (0, 3)
    assert memory.plan_mode is Mode.IDLE
    assert copy.deepcopy(memory) is memory
