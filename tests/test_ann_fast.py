"""The fused ``ANNLaw.step`` of the shipped (``factored``) network, compiled
(``kernels.factored_step``), equals ``reference_step`` (``pattern_input``, ``MLP.__call__``,
joint margins, whole-vector saturation) to rounding, and takes the same branch: in range, at
joint margins, out of the training range (fallback and hold), non-finite input."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from annvs_controller import kernels
from annvs_controller.ann import MLP, SHIPPED_MODEL, ANNLaw
from annvs_controller.laws import JacobianLaw, Observation
from annvs_msgs_py.status import StatusCode
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera

ROBOT, CAMERA = Puma560(), CentralCamera()


def observations() -> list[Observation]:
    """States inside the shipped model's training range, the same out of range, one non-finite."""
    t = MLP.load(SHIPPED_MODEL).tensors
    rng = np.random.default_rng(15)
    obs = []
    for _ in range(300):
        x = rng.uniform(t["x_min"], t["x_max"])
        s, e = x[:16].reshape(8, 2).T, 0.5 * x[16:32].reshape(8, 2).T
        obs.append(Observation(s, s - e, rng.uniform(0.3, 1, 8), rng.uniform(0.3, 1, 8),
                               x[32:38], x[38:44], 0.02, x[44:] if len(obs) % 2 else None))
    for o in obs[:20]:
        obs.append(Observation(o.uv + 400.0, o.uv_star, o.depth, o.depth_star, o.q, o.dq_prev,
                               o.dt))
    o = obs[0]
    obs.append(Observation(o.uv * np.nan, o.uv_star, o.depth, o.depth_star, o.q, o.dq_prev, o.dt))
    return obs


def narrow_robot() -> SimpleNamespace:
    """Joint limits 0.2 rad either side of the training range's centre: the 0.05 rad margins
    act on many in-range states (the PUMA's own limits are far outside the training range)."""
    t = MLP.load(SHIPPED_MODEL).tensors
    mid = (t["x_min"][32:38] + t["x_max"][32:38]) / 2
    return SimpleNamespace(qlim=np.array([mid - 0.2, mid + 0.2]))


def same_values(a: dict, b: dict) -> bool:
    """Equal keys and values, floats to 1e-12 (NaN equal to NaN)."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and (math.isnan(a[k]) and math.isnan(b[k])
                                                      or a[k] == pytest.approx(b[k], rel=1e-12)))
        for k in a)


@pytest.mark.parametrize("fallback", [False, True])
@pytest.mark.parametrize("max_joint_velocity", [1.0, 0.3])
def test_fused_step_equals_reference(fallback, max_joint_velocity):
    jac = JacobianLaw(ROBOT, CAMERA) if fallback else None
    robot = narrow_robot()
    fast = ANNLaw.load(SHIPPED_MODEL, robot, CAMERA, jac, max_joint_velocity=max_joint_velocity)
    ref = ANNLaw.load(SHIPPED_MODEL, robot, CAMERA, jac, max_joint_velocity=max_joint_velocity)
    outcomes = set()
    limited = 0
    for obs in observations():
        a, b = fast.step(obs), ref.reference_step(obs)
        # to rounding: 1e-12 of the vector's largest joint rate (kernels.tanh is within 3 ULP
        # of numpy's, not bit for bit)
        np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-12 * np.abs(b.qd).max())
        np.testing.assert_array_equal(a.qd == 0.0, b.qd == 0.0)  # the same joints stopped
        assert (a.source, a.code, a.reason) == (b.source, b.code, b.reason)
        assert same_values(a.values, b.values)
        outcomes.add((a.source, a.code))
        limited += bool(a.source == "ann" and np.any(a.qd == 0.0))
    refused = ("ann", StatusCode.LAW_REFUSED)
    assert outcomes == {("ann", StatusCode.SERVOING), refused,
                        ("fallback", StatusCode.SERVOING) if fallback else refused}
    assert limited >= 30  # the joint margins really acted


def test_fused_step_returns_a_new_array_each_call():
    law = ANNLaw.load(SHIPPED_MODEL, ROBOT, CAMERA)
    obs = observations()
    a = law.step(obs[0]).qd
    a_copy = a.copy()
    law.step(obs[1])
    np.testing.assert_array_equal(a, a_copy)


def test_compiled_tanh_is_within_3_ulp_of_numpys():
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(size=20000) * s for s in (1e-8, 1e-3, 0.3, 1, 3, 10, 30)])
    x = np.concatenate([x, [0.0, -0.0, np.inf, -np.inf, 19.0, 19.2, 40.0, -40.0, 1e-300]])
    y = x.copy()
    kernels.tanh(y)
    ref = np.tanh(x)
    assert (np.abs(y - ref) <= 3 * np.spacing(np.abs(ref))).all()
    np.testing.assert_array_equal(np.signbit(y), np.signbit(ref))  # -0.0 stays -0.0
    nan = np.array([np.nan, 1.0])
    kernels.tanh(nan)
    assert math.isnan(nan[0]) and nan[1] == pytest.approx(math.tanh(1.0), rel=1e-15)


def test_learned_jacobian_is_the_arms_and_its_kernels_equal_their_twins():
    """Ĵ_θ (``factors.fit_jacobe``) fitted on 400 random arm states is the arm's camera-frame
    Jacobian at 200 others, beyond the fitted range too (it is exactly linear in
    ``jacobe_features``); the compiled features and DLS inverse equal their numpy twins, the
    damped branch (σ_min < ε) included."""
    from annvs_controller.ann import jacobe_features
    from annvs_controller.factors import fit_jacobe
    from annvs_controller.laws import dls_inverse
    from annvs_msgs_py.topics import CAMERA_FRAME

    rng = np.random.default_rng(24)
    q, q_far = rng.uniform(-1.0, 1.0, (400, 6)), rng.uniform(-np.pi, np.pi, (200, 6))
    J = np.array([ROBOT.jacobe(x, CAMERA_FRAME) for x in q]).reshape(len(q), -1)
    W, loss = fit_jacobe(q, J)
    assert loss < 1e-20 and np.any(W != 0, axis=0).sum() == 81  # the PUMA's products, 0 elsewhere
    for x in q_far:
        Jx = ROBOT.jacobe(x, CAMERA_FRAME)
        assert np.abs(jacobe_features(x) @ W.T - Jx.ravel()).max() < 1e-9 * np.abs(Jx).max()
        np.testing.assert_allclose(kernels.jacobe_features(x), jacobe_features(x), rtol=1e-14,
                                   atol=1e-15)
    eps, lam_max = JacobianLaw.eps, JacobianLaw.lam_max
    damped = 0
    for x in q_far:
        Jx = ROBOT.jacobe(x, CAMERA_FRAME)
        U, S, Vt = np.linalg.svd(Jx)
        for Jy in (Jx, (U * np.r_[S[:5], S[5] * rng.uniform(0.0, 0.9 * eps / S[5])]) @ Vt):
            damped += np.linalg.svd(Jy, compute_uv=False)[-1] < eps
            np.testing.assert_allclose(kernels.dls_inverse(Jy, eps, lam_max),
                                       dls_inverse(Jy, eps, lam_max), rtol=1e-9,
                                       atol=1e-9 * np.abs(dls_inverse(Jy, eps, lam_max)).max())
    assert damped >= 200
