"""The fused ``JacobianLaw.step`` equals the composition of the named functions (Eq. 3, 4, 12,
14, DLS, limits) to 1e-9 on many random states, including near-singular arms and ill-conditioned
interaction matrices, for every interaction and with or without saturation and adaptive gain."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from annvs_controller import kernels, laws
from annvs_controller.kernels import NONE
from annvs_controller.laws import JacobianLaw, Observation
from annvs_msgs_py.status import StatusCode
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera

ROBOT, CAMERA = Puma560(), CentralCamera()


def random_observation(rng: np.random.Generator, q5: float | None = None,
                       spread: float = 400.0) -> Observation:
    """Features anywhere in the image (±spread px about the centre), depths 0.2-2 m, q within
    the limits (joint 5 = ``q5``: the PUMA's wrist singularity at 0)."""
    q = rng.uniform(ROBOT.qlim[0] * 0.98, ROBOT.qlim[1] * 0.98)
    if q5 is not None:
        q[4] = q5
    c = np.array(CAMERA.pp)[:, None]
    return Observation(c + rng.uniform(-spread, spread, (2, 8)),
                       c + rng.uniform(-300, 300, (2, 8)), rng.uniform(0.2, 2.0, 8),
                       rng.uniform(0.2, 2.0, 8), q, rng.normal(0, 0.01, 6), 0.02)


def observations() -> list[Observation]:
    rng = np.random.default_rng(14)
    obs = [random_observation(rng) for _ in range(300)]
    obs += [random_observation(rng, q5) for q5 in (0.0, 1e-9, 1e-6, 1e-4, 1e-3, 0.01, 0.03)
            for _ in range(10)]  # damped (σ_min < ε) and around the ε boundary
    obs += [random_observation(rng, spread=s) for s in (1e-3, 1e-2, 0.1, 1.0) for _ in range(10)]
    obs += [replace(o, e_dot=rng.normal(0, 100.0, 16)) for o in obs[::7]]  # target motion
    return obs  # points bunched together, L nearly rank 3 (Eq. 4 falls back to pinv), e_dot


@pytest.mark.parametrize("kwargs", [
    {}, {"interaction": "desired"}, {"interaction": "mean"}, {"max_joint_velocity": np.inf},
    {"adaptive": (4.0, 0.4, 30.0), "max_joint_velocity": 0.5},
])
def test_fused_step_equals_reference_composition(kwargs):
    fast, ref = JacobianLaw(ROBOT, CAMERA, **kwargs), JacobianLaw(ROBOT, CAMERA, **kwargs)
    damped = 0
    for obs in observations():
        a, b = fast.step(obs), ref.reference_step(obs)
        scale = max(1.0, float(np.abs(b.qd).max()))
        np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-9 * scale)
        assert (a.code, a.reason, a.source) == (b.code, b.reason, b.source) == \
            (StatusCode.SERVOING, "", "jacobian")
        assert a.values.keys() == b.values.keys() == {"error_px", "gain", "damping", "cond",
                                                      "at_limit"}
        for k, v in b.values.items():
            assert a.values[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
        damped += b.values["damping"] > 0
    assert damped >= 30  # the near-singular states really were damped


@pytest.mark.parametrize("avoid", [True, False])
def test_fused_step_equals_reference_composition_on_a_redundant_arm(avoid):
    """The same on the Panda (7 joints: J⁺ and the null-space joint-limit task of
    ``limits.joint_limit_avoidance``), half the states near a joint limit, where the task
    acts (and changes the command) in many of them."""
    from annvs_sim.arm import Arm

    panda = Arm.named("panda")
    fast, ref = (JacobianLaw(panda, CAMERA, joint_limit_avoidance=avoid) for _ in range(2))
    plain = JacobianLaw(panda, CAMERA, joint_limit_avoidance=False)
    rng, moved, stopped = np.random.default_rng(5), 0, 0
    lo, hi = panda.qlim
    for k in range(200):
        obs = replace(random_observation(rng), dq_prev=np.zeros(7),
                      q=rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)))
        if k % 2:  # one joint 0-8 % of its range from a limit
            i, x = rng.integers(7), rng.uniform(0, 0.08)
            obs.q[i] = lo[i] + x * (hi[i] - lo[i]) if rng.uniform() < 0.5 else \
                hi[i] - x * (hi[i] - lo[i])
        a, b = fast.step(obs), ref.reference_step(obs)
        scale = max(1.0, float(np.abs(b.qd).max()))
        np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-9 * scale)
        assert a.values == pytest.approx(b.values, rel=1e-9, abs=1e-12)
        moved += not np.allclose(a.qd, plain.step(obs).qd, rtol=0, atol=1e-9)
        stopped += a.values["at_limit"] > 0
    assert (moved >= 20) if avoid else moved == 0
    assert stopped >= 5


def test_fused_step_returns_a_new_array_each_call():
    law = JacobianLaw(ROBOT, CAMERA)
    obs = observations()[:2]
    a = law.step(obs[0]).qd
    a_copy = a.copy()
    law.step(obs[1])
    np.testing.assert_array_equal(a, a_copy)


def test_an_observations_gain_is_the_law_at_that_gain():
    rng = np.random.default_rng(4)
    fixed = JacobianLaw(ROBOT, CAMERA, gain=4.0)
    for law in (JacobianLaw(ROBOT, CAMERA), JacobianLaw(ROBOT, CAMERA, adaptive=(4, 0.4, 30))):
        for obs in (random_observation(rng) for _ in range(20)):
            obs = replace(obs, e_dot=rng.normal(0, 5, 16), gain=4.0)
            np.testing.assert_array_equal(law.step(obs).qd, fixed.step(obs).qd)
            ref = law.reference_step(obs)
            np.testing.assert_array_equal(ref.qd, fixed.reference_step(obs).qd)
            assert law.step(obs).values["gain"] == ref.values["gain"] == 4.0


def test_compiled_dls_inverse_and_joint_step_match_numpy():
    """``kernels.dls_inverse`` (LAPACK through numba) equals ``laws.dls_inverse`` (SVD) on 6x6
    Jacobians with condition numbers up to 1e6, both sides of ε; ``kernels.joint_step`` of a
    6 x 7 J is the least-norm J⁺v (= ``laws.joint_velocity``) with cond from JJᵀ."""
    rng = np.random.default_rng(3)
    k = kernels.JointConsts(np.array([np.full(7, -10.0), np.full(7, 10.0), np.full(7, 1e9)]),
                            0.05**2, np.array([np.full(7, -10.0), np.full(7, 10.0)]), NONE)
    for _ in range(300):
        A = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-2, 1, 6)
        ref = laws.dls_inverse(A, 0.05, 0.1)
        np.testing.assert_allclose(kernels.dls_inverse(A, 0.05, 0.1), ref, rtol=1e-9,
                                   atol=1e-9 * np.abs(ref).max())
        J, v, qd = rng.normal(size=(6, 7)), rng.normal(size=6), np.zeros(7)
        cond, stopped = kernels.joint_step(J, v, np.zeros(7), qd, *k)
        if cond == 0:  # the damped case, the caller's
            assert np.linalg.svd(J, compute_uv=False)[-1] < 0.05 * (1 + 1e-9)
            continue
        ref_qd, _, ref_cond = laws.joint_velocity(J, v)
        np.testing.assert_allclose(qd, ref_qd, rtol=1e-9, atol=1e-12)
        assert stopped == 0 and abs(cond - ref_cond) <= 1e-9 * ref_cond


def test_a_redundant_arm_keeps_its_task_with_a_joint_held_at_its_limit():
    """Clamping (``kernels.joint_step``, ``JacobianLaw.joint_command``): a joint the least-norm
    q̇ would move past its limit is held, and the other six carry the camera twist exactly."""
    from annvs_sim.arm import Arm

    panda = Arm.named("panda")
    law = JacobianLaw(panda, CAMERA, max_joint_velocity=np.inf, joint_limit_avoidance=False)
    rng, held = np.random.default_rng(9), 0
    lo, hi = law.limits.lo, law.limits.hi
    consts = kernels.JointConsts(law.limits.packed, law.eps**2 * (1 + 1e-9), panda.qlim, NONE)
    for _ in range(60):
        q = rng.uniform(lo + 0.3, hi - 0.3)
        i = rng.integers(7)
        q[i] = hi[i] + 0.01  # past the margin
        J = panda.jacobe(q, "camera_optical")
        v = J[:, i] * 0.2  # a twist the least-norm solution makes mostly with joint i
        qd = np.zeros(7)
        cond, stopped = kernels.joint_step(J, v, q, qd, *consts)
        ref, _, _, ref_stopped = law.joint_command(J, q, v)
        if cond == 0:  # the six left are singular: the readable, damped
            continue
        np.testing.assert_allclose(qd, ref, atol=1e-12)
        assert stopped == ref_stopped
        assert stopped == 1 and qd[i] == 0.0  # J⁺'s joint i moves towards its limit: held
        np.testing.assert_allclose(J @ qd, v, atol=1e-9)  # the task, by the other six
        held += 1
    assert held >= 20  # random q: half leave σ_min(J) or the other six's below ε


def test_the_hand_written_eigenvalue_extremes_match_lapack():
    """``kernels.eig_extremes`` (the Jacobian step's conditioning tests) against numpy's
    LAPACK on symmetric 6x6 matrices with condition numbers up to 1e12: to 1e-13 of the
    largest eigenvalue."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        A = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-3, 3, 6)
        S = A.T @ A
        w = np.linalg.eigvalsh(S)
        lo, hi = kernels.eig_extremes(S)
        assert abs(lo - w[0]) <= 1e-13 * w[-1] and abs(hi - w[-1]) <= 1e-13 * w[-1]


def test_a_six_joint_arm_counts_a_joint_stopped_at_its_limit_once():
    """No null space: the margin stops the joint (no clamping), ``at_limit`` 1 in both twins."""
    law = JacobianLaw(ROBOT, CAMERA, max_joint_velocity=np.inf)
    q = np.array([0.0, -0.9, 0.07, 0.0, -0.72, -np.pi / 2])
    q[0] = law.limits.hi[0] + 0.01
    J = ROBOT.jacobe(q, "camera_optical")
    v, qd = J[:, 0] * 0.2, np.zeros(6)  # q̇ = 0.2 e_1: joint 1 towards its upper limit
    consts = kernels.JointConsts(law.limits.packed, law.eps**2 * (1 + 1e-9),
                                 np.ascontiguousarray(ROBOT.qlim), NONE)
    assert kernels.joint_step(J, v, q, qd, *consts)[1] == 1 and qd[0] == 0.0
    assert law.joint_command(J, q, v)[3] == 1
