"""The pieces of the Jacobian-inverse IBVS law (annvs_controller.laws), without ROS."""

import numpy as np
import pytest

from annvs_controller import kernels, laws, limits


def test_feature_error_is_stacked_u_v_per_point():
    uv = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]])
    e = laws.feature_error(uv, np.zeros((2, 3)))
    assert e.tolist() == [1.0, 10.0, 2.0, 20.0, 3.0, 30.0]


def test_saturate_scales_the_whole_vector():
    qd = np.array([2.0, -0.5, 0.1, 0.0, 4.0, -1.0])
    out = limits.saturate(qd, np.full(6, 1.0))
    assert np.max(np.abs(out)) == pytest.approx(1.0)
    np.testing.assert_allclose(out / np.linalg.norm(out), qd / np.linalg.norm(qd))
    small = np.full(6, 0.1)
    assert limits.saturate(small, np.full(6, 1.0)) is small


def test_limit_margin_stops_only_motion_towards_the_limit():
    qlim = np.array([[-1.0] * 6, [1.0] * 6])
    q = np.array([-0.99, -0.99, 0.99, 0.99, 0.0, 0.0])
    qd = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])
    out = limits.JointLimits.of(qlim, 0.05, np.inf).apply(q, qd)
    assert out.tolist() == [0.0, 1.0, 0.0, -1.0, 1.0, -1.0]


def test_compiled_joint_rules_are_the_readable_ones_bit_for_bit():
    """``kernels.limit_and_saturate`` is ``JointLimits.apply``: the same operations."""
    rng = np.random.default_rng(7)
    qlim = np.array([[-2.0] * 6, [2.0] * 6])
    for _ in range(500):
        rule = limits.JointLimits.of(qlim, rng.uniform(0, 0.2), rng.uniform(0.1, 2.0, 6))
        q, qd = rng.uniform(-2.1, 2.1, 6), rng.normal(0, 2.0, 6)
        fast = qd.copy()
        kernels.limit_and_saturate(q, fast, rule.packed)
        np.testing.assert_array_equal(fast, rule.apply(q, qd))


def test_joint_limits_refuse_a_non_positive_velocity_limit():
    with pytest.raises(ValueError, match="max_joint_velocity"):
        limits.JointLimits.of(np.zeros((2, 6)), 0.05, 0.0)


def test_adaptive_gain_matches_visp_end_points():
    assert laws.adaptive_gain(0.0, 4.0, 0.4, 30.0) == pytest.approx(4.0)
    assert laws.adaptive_gain(1e6, 4.0, 0.4, 30.0) == pytest.approx(0.4)
    h = 1e-6  # slope at zero is -λ'0
    slope = (laws.adaptive_gain(h, 4.0, 0.4, 30.0) - 4.0) / h
    assert slope == pytest.approx(-30.0, rel=1e-3)


def test_dls_is_exact_away_from_singularities():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    v = rng.normal(size=6)
    qd, lam, cond = laws.dls_solve(J, v, eps=0.05, lam_max=0.1)
    assert lam == 0.0
    np.testing.assert_allclose(J @ qd, v, atol=1e-10)
    assert cond == pytest.approx(np.linalg.cond(J))


@pytest.mark.parametrize("s_min", [0.0, 1e-9, 1e-4, 0.01, 0.049])
def test_dls_bounds_joint_velocity_at_and_near_a_singularity(s_min):
    rng = np.random.default_rng(1)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    J = U @ np.diag([2.0, 1.5, 1.0, 0.8, 0.5, s_min]) @ V.T
    v = U[:, -1]  # a unit twist along the direction J can (nearly) not produce
    qd, lam, _ = laws.dls_solve(J, v, eps=0.05, lam_max=0.1)
    assert np.all(np.isfinite(qd))
    assert np.linalg.norm(qd) <= 1.0 / 0.05 + 1e-9  # ‖q̇‖ ≤ ‖v‖ / ε
    if s_min < 1e-3:  # at the singularity the gain along it is at most 1 / (2 λ_max)
        assert np.linalg.norm(qd) <= 1.0 / (2 * 0.1) + 1e-9
    assert lam > 0


def test_unknown_interaction_is_rejected():
    with pytest.raises(ValueError, match="interaction 'middle'"):
        laws.JacobianLaw(robot=None, camera=None, interaction="middle")
