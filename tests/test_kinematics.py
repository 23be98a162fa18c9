import numpy as np
import pytest

from drake_mpccbf.robot.kinematics import (
    pose_error,
    rollout,
    saturate,
    unicycle_step,
    unicycle_step_jacobians,
    wrap_angle,
)


def test_step_matches_eq_1():
    z = np.array([1.0, 2.0, np.pi / 2])
    np.testing.assert_allclose(unicycle_step(z, [0.2, 1.0], 0.1), [1.0, 2.02, np.pi / 2 + 0.1], atol=1e-15)


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(2)
    z, u, dt, eps = rng.normal(size=3), rng.normal(size=2), 0.1, 1e-6
    A, B = unicycle_step_jacobians(z, u, dt)
    A_fd = np.column_stack(
        [(unicycle_step(z + eps * e, u, dt) - unicycle_step(z - eps * e, u, dt)) / (2 * eps) for e in np.eye(3)]
    )
    B_fd = np.column_stack(
        [(unicycle_step(z, u + eps * e, dt) - unicycle_step(z, u - eps * e, dt)) / (2 * eps) for e in np.eye(2)]
    )
    np.testing.assert_allclose(A, A_fd, atol=1e-8)
    np.testing.assert_allclose(B, B_fd, atol=1e-8)


def test_rollout_and_saturation():
    states = rollout(np.zeros(3), np.tile([0.22, 0.0], (10, 1)), 0.1)
    assert states.shape == (11, 3)
    assert states[-1, 0] == pytest.approx(0.22)
    np.testing.assert_allclose(saturate([1.0, -9.0], 0.22, 2.84), [0.22, -2.84])


def test_wrap_and_pose_error():
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    np.testing.assert_allclose(pose_error([1.0, 1.0, 3.1], [0.0, 0.0, -3.1]), [1.0, 1.0, 6.2 - 2 * np.pi], atol=1e-12)
