"""MoveIt Servo's singularity rule by cond(J_c): the scale and code at and between the
thresholds, leaving above the hard stop, rank loss and the length scaling."""

import math

import numpy as np
import pytest

from annvs_controller.singularity import (
    scaled_jacobian_condition,
    singularity_scale,
)
from annvs_msgs_py.status import StatusCode

LOWER, HARD, MULT = 17.0, 30.0, 2.0
S = StatusCode


def scale(now, nxt):
    return singularity_scale(now, nxt, LOWER, HARD, MULT)


def test_below_the_lower_threshold_the_command_is_untouched():
    for c in (1.0, 10.0, LOWER):
        assert scale(c, c + 1) == (1.0, S.SERVOING)
        assert scale(c, c - 0.5) == (1.0, S.SERVOING)


def test_approaching_decelerates_linearly_to_zero_at_the_hard_stop():
    assert scale(LOWER + 1e-9, LOWER + 1)[1] == S.DECELERATE_FOR_APPROACHING_SINGULARITY
    assert scale(LOWER + 1e-9, LOWER + 1)[0] == pytest.approx(1.0)
    mid = (LOWER + HARD) / 2
    assert scale(mid, mid + 0.1) == (pytest.approx(0.5), S.DECELERATE_FOR_APPROACHING_SINGULARITY)
    assert scale(HARD - 1e-9, HARD)[0] == pytest.approx(0.0, abs=1e-9)
    for c in (HARD, HARD + 5, 1e9):
        assert scale(c, c * 1.01) == (0.0, S.HALT_FOR_SINGULARITY)


def test_leaving_decelerates_less_over_a_band_multiplier_times_wider():
    mid = (LOWER + HARD) / 2
    s, code = scale(mid, mid - 0.1)
    assert code == S.DECELERATE_FOR_LEAVING_SINGULARITY
    assert s == pytest.approx(1 - 0.5 / MULT)  # MoveIt: upper = lower + (hard - lower)·mult
    assert s > scale(mid, mid + 0.1)[0]
    assert scale(HARD - 1e-9, HARD - 1)[0] == pytest.approx(1 - 1 / MULT)
    assert scale(mid, mid) == (pytest.approx(1 - 0.5 / MULT), S.DECELERATE_FOR_LEAVING_SINGULARITY)


def test_leaving_above_the_hard_stop_stays_allowed_at_the_floor():
    """Unlike MoveIt (moveit2 issues 3288, 3350): an arm beyond the hard stop can servo out."""
    for c in (HARD, HARD + 1, 500.0, math.inf):
        assert scale(c, HARD - 1) == (pytest.approx(1 - 1 / MULT),
                                      S.DECELERATE_FOR_LEAVING_SINGULARITY)
    assert singularity_scale(HARD + 1, HARD, LOWER, HARD, 4.0)[0] == pytest.approx(0.75)


def test_the_scale_is_continuous_in_the_condition_number_and_within_0_1():
    cs = np.linspace(1, 60, 2001)
    for sign in (+1, -1):
        vals = np.array([scale(c, c + sign * 1e-3)[0] for c in cs])
        assert np.all((vals >= 0) & (vals <= 1))
        assert np.abs(np.diff(vals)).max() < 0.01  # approaching reaches 0 at the hard stop


def test_not_finite_conditions_are_safe():
    assert scale(math.nan, 20.0) == (0.0, S.HALT_FOR_SINGULARITY)
    assert scale(20.0, math.inf)[1] == S.DECELERATE_FOR_APPROACHING_SINGULARITY  # next: rank loss
    assert scale(20.0, math.nan)[1] == S.DECELERATE_FOR_APPROACHING_SINGULARITY
    assert scale(math.inf, math.inf) == (0.0, S.HALT_FOR_SINGULARITY)


@pytest.mark.parametrize("lower, hard, mult", [(30, 17, 2), (17, 17, 2), (0.5, 30, 2),
                                               (17, 30, 0.5)])
def test_bad_thresholds_are_refused(lower, hard, mult):
    with pytest.raises(ValueError):
        singularity_scale(20, 21, lower, hard, mult)


def test_condition_is_inf_at_rank_loss():
    J = np.random.default_rng(0).normal(size=(6, 6))
    J[:, 4] = 2 * J[:, 1]  # two joints move the camera alike
    assert scaled_jacobian_condition(J, 0.5) == math.inf
    assert scaled_jacobian_condition(np.zeros((6, 6)), 0.5) == math.inf
    assert math.isnan(scaled_jacobian_condition(np.full((6, 6), np.nan), 0.5))


def test_length_scaling_makes_the_condition_unit_free():
    """Linear rows in units twice as small (×2) with ℓ = 2 is the original with ℓ = 1."""
    J = np.random.default_rng(1).normal(size=(6, 6))
    J2 = J.copy()
    J2[:3] *= 2
    assert scaled_jacobian_condition(J2, 2.0) == pytest.approx(scaled_jacobian_condition(J, 1.0),
                                                                rel=1e-12)
    assert scaled_jacobian_condition(J, 1.0) == pytest.approx(np.linalg.cond(J), rel=1e-12)
    D = np.diag([1 / 0.5] * 3 + [1.0] * 3)
    assert scaled_jacobian_condition(J, 0.5) == pytest.approx(np.linalg.cond(D @ J), rel=1e-12)


def test_bad_jacobians_and_lengths_are_refused():
    for J in (np.eye(5), np.zeros((6, 5)), np.zeros(6)):
        with pytest.raises(ValueError):
            scaled_jacobian_condition(J, 0.5)
    for length in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError):
            scaled_jacobian_condition(np.eye(6), length)


def test_the_puma_wrist_singularity_is_approached_and_left_in_the_right_direction(robot):
    from annvs_msgs_py.topics import CAMERA_FRAME

    jac = lambda q: robot.jacobe(q, CAMERA_FRAME)  # noqa: E731
    q = np.array([0.0, -0.9, 0.07, 0.3, 0.05, 0.2])  # q5 near 0: the wrist singularity
    qd = np.array([0, 0, 0, 0, 1.0, 0])
    now, towards, away = (scaled_jacobian_condition(jac(x), 0.5)
                          for x in (q, q - qd * 0.02, q + qd * 0.02))
    assert now > 30 and towards > now > away
    assert scaled_jacobian_condition(jac(np.array([0.0, -0.9, 0.07, 0.3, 0.0, 0.2])),
                                     0.5) > 1e6
    assert singularity_scale(now, towards, LOWER, HARD, MULT)[1] == S.HALT_FOR_SINGULARITY
    assert singularity_scale(now, away, LOWER, HARD, MULT)[1] == \
        S.DECELERATE_FOR_LEAVING_SINGULARITY


def test_the_compiled_condition_equals_its_twin(robot):
    """``kernels.scaled_condition`` (the Gram's extreme eigenvalues) against the SVD of
    ``scaled_jacobian_condition``, over random and near-singular PUMA states, to the Gram's
    rounding (relative ~ε·cond², 1e-12 at the thresholds) up to cond 10⁶; both beyond 10⁶ at
    rank loss."""
    from annvs_controller import kernels
    from annvs_msgs_py.topics import CAMERA_FRAME

    rng = np.random.default_rng(5)
    qs = rng.uniform(-np.pi, np.pi, (300, 6))
    qs[:100, 4] = rng.uniform(-1e-3, 1e-3, 100)  # near the wrist singularity
    for q in qs:
        J = robot.jacobe(q, CAMERA_FRAME)
        for length in (0.5, 2.0):
            ref, fast = scaled_jacobian_condition(J, length), kernels.scaled_condition(J, length)
            if ref < 1e6:
                assert fast == pytest.approx(ref, rel=1e-10 + 1e-15 * ref**2)
            else:
                assert fast > 1e6
    assert kernels.scaled_condition(np.eye(6)[:, [0, 0, 2, 3, 4, 5]], 0.5) == np.inf
    assert np.isnan(kernels.scaled_condition(np.full((6, 6), np.nan), 0.5))


def test_only_the_part_of_a_command_that_raises_the_condition_is_stopped():
    """The part along ∂cond/∂q is slowed as approaching (gone at the hard stop), the rest as
    leaving; a command that only raises it halts above the hard stop; one that lowers it is
    leaving; below the lower threshold nothing changes."""
    from annvs_controller.singularity import singularity_command

    grad = np.array([0.0, 0.0, 0.0, 0.0, -10.0, 0.0])  # cond rises as q5 falls
    qd = np.array([0.0, 0.0, 0.0, 1.0, -0.2, -1.0])  # the wrist turning, q5 towards 0
    out, share, code = singularity_command(qd, grad, HARD + 1, LOWER, HARD, MULT)
    assert code == S.DECELERATE_FOR_APPROACHING_SINGULARITY
    np.testing.assert_allclose(out, (1 - 1 / MULT) * np.array([0, 0, 0, 1.0, 0, -1.0]))
    assert share == pytest.approx(np.linalg.norm(out) / np.linalg.norm(qd))
    mid = (LOWER + HARD) / 2
    out, _, _ = singularity_command(qd, grad, mid, LOWER, HARD, MULT)
    assert out[4] == pytest.approx(-0.2 * 0.5) and out[3] == pytest.approx(1 - 0.5 / MULT)
    towards = np.array([0.0, 0.0, 0.0, 0.0, -0.5, 0.0])
    assert singularity_command(towards, grad, HARD + 1, LOWER, HARD, MULT)[2] == \
        S.HALT_FOR_SINGULARITY
    assert not singularity_command(towards, grad, HARD + 1, LOWER, HARD, MULT)[0].any()
    out, share, code = singularity_command(-towards, grad, 1e6, LOWER, HARD, MULT)
    assert code == S.DECELERATE_FOR_LEAVING_SINGULARITY and share == pytest.approx(1 - 1 / MULT)
    assert singularity_command(qd, grad, LOWER, LOWER, HARD, MULT) == (qd, 1.0, S.SERVOING)
    assert singularity_command(qd, grad * np.nan, mid, LOWER, HARD, MULT)[2] == \
        S.HALT_FOR_SINGULARITY


def test_the_condition_gradient_points_to_the_wrist_singularity(robot):
    from annvs_controller import kernels
    from annvs_controller.singularity import condition_gradient
    from annvs_msgs_py.topics import CAMERA_FRAME

    cond_at = lambda q: kernels.scaled_condition(robot.jacobe(q, CAMERA_FRAME), 0.5)  # noqa: E731
    q = np.array([0.0, -0.9, 0.07, 0.3, 0.1, 0.2])
    g = condition_gradient(cond_at, q, cond_at(q))
    assert g[4] < 0 and abs(g[4]) > 10 * np.abs(np.delete(g, 4)).max()  # q5 up lowers it
