import numpy as np
import pytest

from drake_mpccbf.barriers import (
    clearance,
    dcbf_quadratic_form,
    dcbf_residual,
    keep_out_barrier,
    keep_out_barrier_gradient,
)


def test_value_matches_eq_16():
    # (2 - 0.5)^2 + (1 - 1)^2 - 0.45^2
    assert keep_out_barrier([2.0, 1.0], [0.5, 1.0], 0.45) == pytest.approx(1.5**2 - 0.45**2)


@pytest.mark.parametrize(
    "p, sign",
    [([0.0, 0.0], -1), ([0.44, 0.0], -1), ([0.46, 0.0], 1), ([3.0, -2.0], 1)],
    ids=["centre", "just-inside", "just-outside", "far"],
)
def test_sign_positive_outside_negative_inside(p, sign):
    assert np.sign(keep_out_barrier(p, [0.0, 0.0], 0.45)) == sign
    assert np.sign(clearance(p, [0.0, 0.0], 0.45)) == sign


def test_zero_on_the_circle():
    angle = 0.7
    p = 0.45 * np.array([np.cos(angle), np.sin(angle)])
    assert keep_out_barrier(p, [0.0, 0.0], 0.45) == pytest.approx(0.0, abs=1e-15)


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, c, r = rng.normal(size=2), rng.normal(size=2), rng.uniform(0.1, 1.0)
        eps = 1e-6
        fd = [
            (keep_out_barrier(p + eps * e, c, r) - keep_out_barrier(p - eps * e, c, r)) / (2 * eps) for e in np.eye(2)
        ]
        np.testing.assert_allclose(keep_out_barrier_gradient(p, c), fd, rtol=1e-7, atol=1e-8)


def test_discrete_condition_eq_19():
    gamma = 0.2
    # h may shrink by at most gamma h per step.
    assert dcbf_residual(1.0, 0.8, gamma) == pytest.approx(0.0)
    assert dcbf_residual(1.0, 0.81, gamma) > 0
    assert dcbf_residual(1.0, 0.79, gamma) < 0
    # From inside (h < 0) the condition asks for recovery toward the boundary.
    assert dcbf_residual(-1.0, -0.8, gamma) >= 0
    assert dcbf_residual(-1.0, -0.9, gamma) < 0


def test_quadratic_form_equals_the_residual():
    gamma = 0.3
    Q, b = dcbf_quadratic_form(gamma)
    rng = np.random.default_rng(1)
    for _ in range(20):
        p0, p1, c0, c1 = rng.normal(size=(4, 2))
        r = rng.uniform(0.1, 1.0)
        y = np.concatenate([p0, p1, c0, c1, [r * r]])
        expected = dcbf_residual(keep_out_barrier(p0, c0, r), keep_out_barrier(p1, c1, r), gamma)
        assert 0.5 * y @ Q @ y + b @ y == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_broadcasts_over_samples_and_obstacles():
    p = np.zeros((5, 1, 2))
    c = np.ones((5, 3, 2))
    assert keep_out_barrier(p, c, np.full(3, 0.5)).shape == (5, 3)
