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
from annvs_controller.ann import MLP, SHIPPED_MODEL, ANNLaw, FactoredMLP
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
        # to rounding: 1e-10 of the vector's largest joint rate (kernels.tanh is within 3 ULP
        # of numpy's, not bit for bit; B's normal equations and A amplify rounding by
        # cond(L̂)²·cond(Ĵ_θ): measured up to 1.3e-11)
        np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-10 * np.abs(b.qd).max())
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
    from annvs_controller.laws import dls_inverse
    from annvs_learning.factors import fit_jacobe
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
    law = ANNLaw.load(SHIPPED_MODEL, ROBOT, CentralCamera())  # the servo's J_c for the network
    for x in q_far[:50]:
        np.testing.assert_allclose(law.camera_jacobian(x), law.mlp.jacobe(x), rtol=0,
                                   atol=1e-12 * np.abs(law.mlp.jacobe(x)).max())


def test_learned_interaction_is_eq14_for_any_pinhole_camera_and_its_kernel_equals_its_twin():
    """W_L (``factors.fit_interaction``) fitted at 300 states of one camera gives Eq. 14 from
    the true inverse depths at 200 others, for a camera with another focal length and
    principal point too (each point's block is exactly linear in its 9 features); the compiled
    ``interaction`` and ``factors`` equal ``MLP.interaction`` and ``MLP.factors_at``, and B from
    the exact depths is -λ·dt·L⁺."""
    from annvs_controller.ann import interaction_features
    from annvs_learning import dataset, factors

    q, s, Z = dataset.synthetic_states(range(5_000_000, 5_000_005), "workspace", 100)
    for camera in (CAMERA, CAMERA.miscalibrated(0.9, (20.0, -35.0))):
        J, L = factors.factor_targets(q, s, Z, (ROBOT, camera))
        W_L, loss = factors.fit_interaction(s[:300], Z[:300], L[:300])
        assert loss < 1e-20
        Lx = (interaction_features(s[300:], 1 / Z[300:]) @ W_L.T).reshape(-1, 16, 6)
        assert np.abs(Lx - L[300:]).max() < 1e-9 * np.abs(L).max()
    rng = np.random.default_rng(4)
    W, _ = factors.fit_jacobe(q, J)
    t = {"a.W": W, "a.dls": np.array([JacobianLaw.eps, JacobianLaw.lam_max]), "b.L": W_L,
         "b.W1": rng.normal(0, 0.3, (12, 16)), "b.b1": rng.normal(size=12),
         "b.W2": rng.normal(0, 0.3, (12, 12)), "b.b2": rng.normal(size=12),
         "b.W3": np.zeros((8, 12)), "b.b3": np.zeros(8), "b.in_mean": s.mean(0),
         "b.in_std": s.std(0), "b.out_mean": np.zeros(8), "b.out_scale": np.ones(8),
         "x_min": np.zeros(60), "x_max": np.ones(60)}
    exact = FactoredMLP({**t, "b.b3": 1 / Z[0]}, 0.02, 2.0)  # ρ̂ = the true 1/Z at s[0]
    np.testing.assert_allclose(exact.b(s[0]), factors.depth_free_b(L[None, 0])[0],
                               rtol=1e-9, atol=1e-9 * np.abs(exact.b(s[0])).max())
    t["b.W3"] = rng.normal(0, 0.1, (8, 12))
    mlp = FactoredMLP({**t, "b.out_mean": 1 / Z.mean(0)}, 0.02, 2.0)
    net = mlp.net()
    rho = mlp.depths(s[7])
    np.testing.assert_allclose(kernels.interaction(s[7], rho, mlp.tensors["b.L"].T.copy()),
                               mlp.interaction(s[7]), rtol=1e-13, atol=1e-10)
    for k in range(0, len(q), 9):
        A, B = kernels.factors(q[k], s[k], net)
        A2, B2 = mlp.factors_at(q[k], s[k])
        np.testing.assert_allclose(B, B2, rtol=1e-9, atol=1e-12 * np.abs(B2).max())
        np.testing.assert_allclose(A, A2, rtol=1e-9, atol=1e-12 * np.abs(A2).max())


def test_roll_canonical_features_are_those_of_any_roll_and_its_kernel_equals_its_twin():
    """``roll_canonical`` of features rolled about the principal point by any angle (the camera
    turned about its optical axis: the same depths) is that of the features themselves, so a
    model with ``b.roll`` reads the same depths from both; point 1 ends level with the
    centroid; the compiled twin equals it, with the roll and without (s as it is), and where
    point 1 sits on the centroid."""
    from annvs_controller.ann import roll_canonical
    from annvs_learning import dataset

    _, s, _ = dataset.synthetic_states(range(5_000_000, 5_000_004), "large roll", 50)
    pp = np.array(CAMERA.pp)
    rng = np.random.default_rng(8)
    a = rng.uniform(-np.pi, np.pi, len(s))
    R = np.moveaxis(np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]), -1, 0)
    rolled = (np.einsum("kij,knj->kni", R, s.reshape(-1, 8, 2) - pp) + pp).reshape(-1, 16)
    c = roll_canonical(s, pp)
    np.testing.assert_allclose(roll_canonical(rolled, pp), c, rtol=0, atol=1e-9)
    p = c.reshape(-1, 8, 2)
    np.testing.assert_allclose(p[:, 0, 1], p[:, :, 1].mean(1), atol=1e-9)
    assert np.all(p[:, 0, 0] > p[:, :, 0].mean(1))
    np.testing.assert_array_equal(roll_canonical(s, None), s)
    t = MLP.load(SHIPPED_MODEL).tensors
    mlp = FactoredMLP({**t, "b.roll": pp}, 0.02, 2.0)
    np.testing.assert_allclose(mlp.depths(rolled), mlp.depths(s), rtol=1e-9)
    centred = np.round(s[0]).reshape(8, 2)  # whole pixels: the centroid below is exact
    centred[0], centred[7] = (300.0, 200.0), 7 * np.array([300.0, 200.0]) - centred[1:7].sum(0)
    centred = centred.ravel()  # point 1 on the centroid of all eight
    for x in (*s[::37], centred):
        np.testing.assert_allclose(kernels.roll_canonical(x, np.append(pp, 1.0)),
                                   roll_canonical(x, pp), rtol=0, atol=1e-10)
        np.testing.assert_array_equal(kernels.roll_canonical(x, np.zeros(3)), x)
    np.testing.assert_array_equal(roll_canonical(centred, pp), centred)
    net = mlp.net()
    for k in range(0, len(s), 23):
        A, B = kernels.factors(t["x_min"][32:38], s[k], net)
        A2, B2 = mlp.factors_at(t["x_min"][32:38], s[k])
        np.testing.assert_allclose(B, B2, rtol=1e-9, atol=1e-12 * np.abs(B2).max())


def test_a_redundant_arms_network_steps_as_the_jacobian_law_and_equals_its_twin():
    """The Panda (7 joints): Ĵ_θ over the 3⁶ = 729 products (``factors.fit_jacobe``) is its
    camera-frame Jacobian with 192 of them; with it and the true depths the network's step (the
    learned twist B(s)·z through the Jacobian law's joint rules with Ĵ_θ) is the Jacobian law's
    command; its compiled step (``kernels.factored_twist``, ``kernels.joint_step``) equals
    ``reference_step`` with any depths' MLP, near a joint limit (the null-space task moves the
    command there) and out of the training range too."""
    from annvs_controller.ann import layout
    from annvs_learning import dataset, factors
    from annvs_scenarios.scenarios import robot_named

    panda, rng = robot_named("panda"), np.random.default_rng(37)
    q, s, Z = dataset.synthetic_states(range(5_000_000, 5_000_004), "workspace", 30,
                                       robot="panda")
    qr = rng.uniform(*panda.qlim, (900, 7))
    W, loss = factors.fit_jacobe(qr, factors.factor_targets(qr, s[:1].repeat(900, 0),
                                                            Z[:1].repeat(900, 0),
                                                            (panda, CAMERA))[0])
    assert W.shape == (42, 729) and np.any(W != 0, axis=0).sum() == 192 and loss < 1e-20
    J, L = factors.factor_targets(q, s, Z, (panda, CAMERA))
    W_L, _ = factors.fit_interaction(s, Z, L)
    size = layout(7).size
    t = {"a.W": W, "a.dls": np.array([JacobianLaw.eps, JacobianLaw.lam_max]), "b.L": W_L,
         "b.W1": rng.normal(0, 0.3, (12, 16)), "b.b1": rng.normal(size=12),
         "b.W2": rng.normal(0, 0.3, (12, 12)), "b.b2": rng.normal(size=12),
         "b.W3": np.zeros((8, 12)), "b.b3": 1 / Z[0], "b.in_mean": s.mean(0),
         "b.in_std": s.std(0), "b.out_mean": np.zeros(8), "b.out_scale": np.ones(8),
         "x_min": np.full(size, -1e3), "x_max": np.full(size, 1e3)}
    uv_star = s[-1].reshape(8, 2).T

    def obs(k, qk=None, uv=None):
        uv = s[k].reshape(8, 2).T if uv is None else uv
        return Observation(uv, uv_star, Z[k], Z[-1], q[k] if qk is None else qk,
                           rng.normal(0, 1e-3, 7), 0.02)

    exact = ANNLaw(FactoredMLP(t, 0.02, 2.0), panda, CAMERA)  # ρ̂ = the true 1/Z at s[0]
    jacobian = JacobianLaw(panda, CAMERA, gain=2.0, max_joint_velocity=np.inf)
    for a in (exact.step(obs(0)), exact.reference_step(obs(0))):
        np.testing.assert_allclose(a.qd, jacobian.step(obs(0)).qd, rtol=1e-7, atol=1e-9)
    mlp = FactoredMLP({**t, "b.W3": rng.normal(0, 0.1, (8, 12)), "b.out_mean": 1 / Z.mean(0)},
                      0.02, 2.0)
    law, without = ANNLaw(mlp, panda, CAMERA), ANNLaw(mlp, panda, CAMERA,
                                                       joint_limit_avoidance=False)
    lo, span = panda.qlim[0], np.diff(panda.qlim, axis=0)[0]
    near = [obs(k, np.where(np.arange(7) == k % 7, lo + 0.04 * span, q[k])) for k in range(14)]
    for o in [*(obs(k) for k in range(0, len(q), 5)), *near,
              obs(3, uv=s[3].reshape(8, 2).T + 1e4)]:
        a, b = law.step(o), law.reference_step(o)
        assert (a.code, a.reason, a.source) == (b.code, b.reason, b.source)
        np.testing.assert_allclose(a.qd, b.qd, rtol=1e-9, atol=1e-12)
    assert a.code == StatusCode.LAW_REFUSED and "outside training range" in a.reason
    assert sum(not np.allclose(law.step(o).qd, without.step(o).qd) for o in near) >= 10
