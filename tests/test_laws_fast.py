"""The fused ``JacobianLaw.step`` equals the composition of the named functions (Eq. 3, 4, 12,
14, DLS, limits) to 1e-9 on many random states, including near-singular arms and ill-conditioned
interaction matrices, for every interaction and with or without saturation and adaptive gain."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from annvs_controller import kernels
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
        assert a.values.keys() == b.values.keys() == {"error_px", "gain", "damping", "cond"}
        for k, v in b.values.items():
            assert a.values[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
        damped += b.values["damping"] > 0
    assert damped >= 30  # the near-singular states really were damped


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


def test_compiled_linear_algebra_matches_lapack():
    """``kernels``' 6x6 eigenvalues, Cholesky and LU solves against numpy's LAPACK, on matrices
    with condition numbers up to 1e12 (the eigenvalues to 1e-13 of the largest)."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        A = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-3, 3, 6)
        S, b, x = A.T @ A, rng.normal(size=6), np.zeros(6)
        w = np.linalg.eigvalsh(S)
        lo, hi = kernels.eig_extremes(S)
        assert abs(lo - w[0]) <= 1e-13 * w[-1] and abs(hi - w[-1]) <= 1e-13 * w[-1]
        kernels.cholesky_solve(S + np.eye(6), b, x)
        np.testing.assert_allclose(x, np.linalg.solve(S + np.eye(6), b), rtol=1e-9, atol=1e-12)
        kernels.lu_solve(A, b, x)
        np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-9 * np.abs(A).max() * np.abs(x).max())
