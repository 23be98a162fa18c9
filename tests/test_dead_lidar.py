"""The LiDAR dies mid-run: the last view's keep-out grows with its age, and the blind robot keeps out of every
keep-out circle by ground truth, a mover walking into it included (docs/design/sensor-health.md)."""

import numpy as np
import pytest

from drake_mpccbf.config import RobotLimits, Workspace, load_scenario
from drake_mpccbf.control.safety_check import SafetyContext
from drake_mpccbf.port_values import Obstacle, ObstacleList
from drake_mpccbf.robot.kinematics import unicycle_step
from drake_mpccbf.simulation import simulate


def _blind_at(t: float, view: ObstacleList) -> SafetyContext:
    """What a blind robot judges at time t [s] of its last ``view``: dt 0.1 s, the default input set."""
    radii = view.keep_out_radii(0.3, uncertainty_sigmas=3.0, at=t)
    return SafetyContext(obstacles=view, radii=radii, t=t, dt=0.1, gamma=0.2, limits=RobotLimits())


def _grown(view: ObstacleList):
    """The view's keep-out (T, M) [m] at times (T,) [s]: 0.3 m beyond r_obs plus 3 sigma, sigma growing with age."""
    return lambda times: view.keep_out_radii(0.3, uncertainty_sigmas=3.0, at=times)


def _dead_at(name: str, fail_s: float):
    limit = 90.0 if name.startswith("crowded") else 60.0
    return simulate(load_scenario(name, overrides=[f"lidar.fail_after_s={fail_s}", f"time_limit_s={limit}"]), name=name)


def test_a_lidar_dead_at_2_s_leaves_no_robot_in_the_movers_way():
    """paper-dynamic: the last estimate's heading is a few degrees off; with its keep-out held as sure as when it
    was made, the robot would stand for 57 s and the mover pass 1.8 cm from its body (min h -0.128 m^2)."""
    result = _dead_at("paper-dynamic", 2.0)
    s = result.summary
    assert np.all(result.signals["h_true"] >= 0) and s.min_body_gap_m > 0.5
    assert "stale estimate" in s.stop_reason
    pose = result.signals["pose"]
    w = load_scenario("paper-dynamic").workspace
    assert np.all(
        (pose[:, 0] >= w.x_min - 0.01) & (pose[:, 0] <= w.x_max + 0.01)
    )  # it fled within its workspace (to a cm)
    assert np.all((pose[:, 1] >= w.y_min - 0.01) & (pose[:, 1] <= w.y_max + 0.01))


@pytest.mark.slow
@pytest.mark.parametrize("fail_s", [1.0, 2.0, 4.0, 8.0])
@pytest.mark.parametrize("name", ["paper-dynamic", "crowded", "paper-dynamic-walled", "crowded-walled"])
def test_a_dead_lidar_never_leaves_the_robot_inside_a_keep_out(name, fail_s):
    result = _dead_at(name, fail_s)
    assert np.all(result.signals["h_true"] >= 0), result.summary.min_h


def test_a_blind_robot_in_a_movers_path_steps_off_it_rather_than_backing_into_a_corner():
    """A mover comes straight down the diagonal toward the robot, whose back is to the workspace corner the mover
    also reaches; the view is 30 s old, so its grown keep-out already reaches the robot. The escape turns off the
    path (judged 30 s ahead); judged over the 3 s trigger horizon alone, it backs up along the path."""
    mover = Obstacle(
        np.array([2.0, 2.0]),
        0.15,
        0.1 * np.array([-1.0, -1.0]) / np.sqrt(2),
        np.eye(2) * 1e-4,
        np.eye(2) * 1e-4,
        acceleration_std=0.05,
    )
    view = ObstacleList(0.0, (mover,))
    z = np.array([-0.5, -0.5, np.pi / 4])  # facing the mover, the workspace corner (-1, -1) behind
    workspace = Workspace(x_min=-1.0, x_max=4.0, y_min=-1.0, y_max=4.0)

    def escape(plan_s):
        return _blind_at(30.0, view).blind_command(
            z, steps=30, plan_s=plan_s, workspace=workspace, radii_at=_grown(view)
        )

    turning, backing = escape(30.0), escape(0.0)
    assert turning.source == backing.source == "blind_escape"
    assert turning.command[0] == 0.0 and abs(turning.command[1]) > 0  # it turns first
    assert backing.command[0] < 0


def test_a_blind_escape_never_sends_a_command_that_leaves_the_workspace():
    rng = np.random.default_rng(3)
    workspace = Workspace(x_min=-1.0, x_max=4.0, y_min=-1.0, y_max=4.0)
    mover = Obstacle(
        np.array([1.5, 1.5]), 0.15, np.array([0.0, 0.0]), np.eye(2) * 1e-3, np.eye(2) * 1e-2, acceleration_std=0.05
    )
    view = ObstacleList(0.0, (mover,))
    for _ in range(300):
        z = np.r_[rng.uniform(-1.0, 4.0, 2), rng.uniform(-np.pi, np.pi)]
        z[rng.integers(2)] = rng.choice([-1.0, 4.0])  # on an edge
        choice = _blind_at(20.0, view).blind_command(
            z, steps=30, plan_s=30.0, workspace=workspace, radii_at=_grown(view)
        )
        after = unicycle_step(z, choice.command, 0.1)
        inside = workspace.x_min <= after[0] <= workspace.x_max and workspace.y_min <= after[1] <= workspace.y_max
        assert inside or choice.source == "stand_still", (z, choice)
