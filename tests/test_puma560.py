"""The PUMA 560 model against an independent standard-DH implementation and Corke's book."""

from math import pi

import numpy as np
import pinocchio as pin
import pytest

from annvs_sim.puma560 import LINKS, Puma560

RNG = np.random.default_rng(560)

# --- an independent DH model, numpy only (not Pinocchio) ----------------------------------------
# Corke's Robotics Toolbox DH table, typed again here (not imported from the module under test).
DH_D = [0.67183, 0, 0.15005, 0.4318, 0, 0]
DH_A = [0, 0.4318, 0.0203, 0, 0, 0]
DH_ALPHA = [pi / 2, 0, -pi / 2, pi / 2, -pi / 2, 0]
MASS = [0, 17.4, 4.8, 0.82, 0.34, 0.09]
COM = [[0, 0, 0], [-0.3638, 0.006, 0.2275], [-0.0203, -0.0141, 0.070],
       [0, 0.019, 0], [0, 0, 0], [0, 0, 0.032]]
I_DIAG = [[0, 0.35, 0], [0.13, 0.524, 0.539], [0.066, 0.086, 0.0125],
          [1.8e-3, 1.3e-3, 1.8e-3], [0.3e-3, 0.4e-3, 0.3e-3], [0.15e-3, 0.15e-3, 0.04e-3]]
JM = [200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6]
GEAR = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]
VISC = [1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6]
COULOMB = [[0.395, -0.435], [0.126, -0.071], [0.132, -0.105],
           [11.2e-3, -16.9e-3], [9.26e-3, -14.5e-3], [3.96e-3, -10.5e-3]]
G0 = 9.81


def dh_frames(q):
    """World poses of DH frames 0..6 (4x4 each): T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = [np.eye(4)]
    for i in range(6):
        ct, st = np.cos(q[i]), np.sin(q[i])
        ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
        A = np.array([[ct, -st * ca, st * sa, DH_A[i] * ct],
                      [st, ct * ca, -ct * sa, DH_A[i] * st],
                      [0, sa, ca, DH_D[i]],
                      [0, 0, 0, 1]])
        T.append(T[-1] @ A)
    return T


def dh_inertia(q, h=1e-7):
    """Joint-space inertia from link COM Jacobians (finite differences) plus G^2 Jm."""
    def coms(q):
        return [T[:3, :3] @ np.array(COM[i]) + T[:3, 3] for i, T in enumerate(dh_frames(q)[1:])]

    T = dh_frames(q)
    M = np.diag(np.array(GEAR) ** 2 * np.array(JM))
    for k in range(6):  # link k+1
        Jv = np.zeros((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Jv[:, j] = (coms(q + dq)[k] - coms(q - dq)[k]) / (2 * h)
        Jw = np.zeros((3, 6))
        for j in range(k + 1):
            Jw[:, j] = T[j][:3, 2]  # joint j+1 turns about z of DH frame j
        R = T[k + 1][:3, :3]
        Iw = R @ np.diag(I_DIAG[k]) @ R.T
        M += MASS[k] * Jv.T @ Jv + Jw.T @ Iw @ Jw
    return M


def dh_potential(q):
    return sum(MASS[i] * G0 * (T[:3, :3] @ np.array(COM[i]) + T[:3, 3])[2]
               for i, T in enumerate(dh_frames(q)[1:]))


def dh_gravload(q, h=1e-6):
    return np.array([(dh_potential(q + h * e) - dh_potential(q - h * e)) / (2 * h)
                     for e in np.eye(6)])


def dh_coriolis(q, qd, h=1e-5):
    """C(q, qd) qd = dM/dt qd - 1/2 d(qd^T M qd)/dq, by central differences of dh_inertia."""
    dM = [(dh_inertia(q + h * e) - dh_inertia(q - h * e)) / (2 * h) for e in np.eye(6)]
    Mdot = sum(dM[k] * qd[k] for k in range(6))
    return Mdot @ qd - 0.5 * np.array([qd @ dM[k] @ qd for k in range(6)])


def random_q(n):
    lo, hi = Puma560().qlim
    return RNG.uniform(lo, hi, size=(n, 6))


@pytest.fixture(scope="module")
def puma():
    return Puma560()


# --- kinematics ---------------------------------------------------------------------------------

def test_table_matches_toolbox_values(puma):
    assert [L.d for L in LINKS] == pytest.approx(DH_D, abs=1e-5)  # 26.45 in = 0.67183 m
    np.testing.assert_allclose(puma.G, GEAR)
    np.testing.assert_allclose(puma.Jm, JM)
    np.testing.assert_allclose(puma.B, VISC)
    np.testing.assert_allclose(puma.Tc, COULOMB)
    assert puma.qlim[1] == pytest.approx(np.deg2rad([160, 110, 135, 266, 100, 266]))
    assert puma.qn == pytest.approx([0, pi / 4, pi, 0, pi / 4, 0])
    assert puma.qr == pytest.approx([0, pi / 2, -pi / 2, 0, 0, 0])
    assert puma.qs == pytest.approx([0, 0, -pi / 2, 0, 0, 0]) and not puma.qz.any()
    assert [puma.model.names[j] for j in range(1, 7)] == [f"joint{i}" for i in range(1, 7)]


def test_fkine_matches_independent_dh():
    puma = Puma560()
    for q in [puma.qz, puma.qr, puma.qs, puma.qn, *random_q(20)]:
        T = dh_frames(q)
        np.testing.assert_allclose(puma.fkine(q), T[6], atol=1e-12)
        for i in range(1, 7):  # link i frame: DH frame i-1 turned by q_i
            Rz = pin.SE3(pin.utils.rotate("z", q[i - 1]), np.zeros(3)).homogeneous
            np.testing.assert_allclose(puma.fkine(q, f"link{i}"), T[i - 1] @ Rz, atol=1e-12)


def test_fkine_qz_is_the_hand_computed_pose(puma):
    # q = 0: flange at (a2 + a3, -d3, d1 + d4) with identity rotation
    np.testing.assert_allclose(
        puma.fkine(puma.qz)[:3, 3], [0.4521, -0.15005, 0.67183 + 0.4318], atol=1e-5
    )
    np.testing.assert_allclose(puma.fkine(puma.qz)[:3, :3], np.eye(3), atol=1e-12)


def test_jacobians_match_finite_differences_of_dh(puma):
    h = 1e-7
    for q in random_q(5):
        T = dh_frames(q)[6]
        J = np.zeros((6, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Tp, Tm = dh_frames(q + dq)[6], dh_frames(q - dq)[6]
            J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T  # skew(omega)
            J[3:, j] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(puma.jacob0(q), J, atol=1e-6)
        R = T[:3, :3]
        Je = np.vstack([R.T @ J[:3], R.T @ J[3:]])
        np.testing.assert_allclose(puma.jacobe(q), Je, atol=1e-6)


def test_camera_frame_default_and_custom_mount():
    puma = Puma560()
    q = random_q(1)[0]
    np.testing.assert_allclose(puma.fkine(q, "camera_optical"), puma.fkine(q), atol=1e-12)
    mount = pin.SE3(pin.utils.rotate("x", 0.3), np.array([0.01, -0.02, 0.05])).homogeneous
    cam = Puma560(camera_mount=mount)
    np.testing.assert_allclose(cam.fkine(q, "camera_optical"), cam.fkine(q) @ mount, atol=1e-12)
    with pytest.raises(ValueError, match="camera_mount"):
        Puma560(camera_mount=np.eye(3))


# --- dynamics -----------------------------------------------------------------------------------

def test_gravload_qn_matches_corke_book(puma):
    # Corke, Robotics, Vision and Control: gravload(qn) = [0, 31.6399, 6.0351, 0, 0.0283, 0] N m
    np.testing.assert_allclose(
        puma.gravload(puma.qn), [0, 31.6399, 6.0351, 0, 0.0283, 0], atol=1e-4
    )


def test_gravload_matches_independent_potential_gradient(puma):
    for q in random_q(10):
        np.testing.assert_allclose(puma.gravload(q), dh_gravload(q), atol=1e-6)


def test_inertia_with_armature_matches_independent_model(puma):
    for q in [puma.qn, *random_q(5)]:
        M = puma.inertia(q)
        np.testing.assert_allclose(M, M.T, atol=0)
        np.testing.assert_allclose(M, dh_inertia(q), atol=1e-6)


def test_rne_terms_match_independent_model(puma):
    for q in random_q(3):
        qd, qdd = RNG.uniform(-1, 1, 6), RNG.uniform(-2, 2, 6)
        expected = dh_inertia(q) @ qdd + dh_coriolis(q, qd) + dh_gravload(q)
        np.testing.assert_allclose(puma.rne(q, qd, qdd, friction=False), expected, atol=1e-4)
        rigid = puma.rne(q, qd, qdd, motor_inertia=False, friction=False)
        np.testing.assert_allclose(
            rigid, expected - np.array(GEAR) ** 2 * np.array(JM) * qdd, atol=1e-4
        )


def test_rne_friction_is_viscous_plus_directional_coulomb(puma):
    q, qdd = puma.qn, np.zeros(6)
    for qd in (np.full(6, 0.5), np.full(6, -0.5), np.array([1, -1, 0.2, -0.2, 2, -2.0])):
        coulomb = [COULOMB[i][0] if v > 0 else COULOMB[i][1] for i, v in enumerate(qd)]
        expected = np.array(GEAR) ** 2 * np.array(VISC) * qd + np.abs(GEAR) * coulomb
        got = puma.rne(q, qd, qdd) - puma.rne(q, qd, qdd, friction=False)
        np.testing.assert_allclose(got, expected, rtol=1e-12)
        np.testing.assert_allclose(puma.friction(qd), -expected, rtol=1e-12)
    # regularised Coulomb: linear up to coulomb_velocity, full strength beyond
    qd = np.array([0.01, -0.01, 0.05, -0.05, 0.0, 0.02])
    s = np.clip(qd / 0.02, -1, 1)
    coulomb = [COULOMB[i][0] * s[i] if v > 0 else -COULOMB[i][1] * s[i] for i, v in enumerate(qd)]
    expected = np.array(GEAR) ** 2 * np.array(VISC) * qd + np.abs(GEAR) * coulomb
    np.testing.assert_allclose(puma.friction(qd, 0.02), -expected, rtol=1e-12, atol=1e-15)


# --- URDF ---------------------------------------------------------------------------------------

def test_urdf_loads_into_an_identical_model(puma):
    other = pin.buildModelFromXML(puma.urdf())
    m = puma.model
    assert other.nq == m.nq == 6
    for name in [f"joint{i}" for i in range(1, 7)]:
        a, b = m.getJointId(name), other.getJointId(name)
        assert a == b
        assert other.jointPlacements[b].isApprox(m.jointPlacements[a], 1e-12)
        assert other.inertias[b].isApprox(m.inertias[a], 1e-12)
    np.testing.assert_allclose(other.lowerPositionLimit, m.lowerPositionLimit, atol=1e-15)
    np.testing.assert_allclose(other.upperPositionLimit, m.upperPositionLimit, atol=1e-15)
    np.testing.assert_allclose(other.effortLimit, m.effortLimit, atol=1e-15)
    np.testing.assert_allclose(other.velocityLimit, m.velocityLimit, atol=1e-15)
    other.armature = m.armature  # URDF has no motor inertia
    d = other.createData()
    for q in random_q(5):
        qd, qdd = RNG.uniform(-1, 1, 6), RNG.uniform(-1, 1, 6)
        np.testing.assert_allclose(
            pin.rnea(other, d, q, qd, qdd), puma.rne(q, qd, qdd, friction=False), atol=1e-10
        )
        pin.framesForwardKinematics(other, d, q)
        for frame in ("flange", "camera_optical", "link3"):
            np.testing.assert_allclose(
                d.oMf[other.getFrameId(frame)].homogeneous, puma.fkine(q, frame), atol=1e-12
            )


def test_urdf_has_visuals_of_every_link_and_the_camera(puma, tmp_path):
    path = tmp_path / "puma560.urdf"
    path.write_text(puma.urdf())
    model = pin.buildModelFromUrdf(str(path))
    visuals = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL)
    links = {o.name.rsplit("_", 1)[0] for o in visuals.geometryObjects}
    assert links == {f"link{i}" for i in range(1, 7)} | {"camera_optical"}
    # the drawn arm spans the real one: the pedestal cylinder is d1 long, the upper arm a2
    lengths = sorted(round(o.geometry.halfLength * 2, 5) for o in visuals.geometryObjects
                     if isinstance(o.geometry, pin.hppfcl.Cylinder))
    assert {0.67183, 0.4318, 0.15005, 0.0203} <= set(lengths)
