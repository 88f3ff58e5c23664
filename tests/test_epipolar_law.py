"""The epipolar law (Eq. 13): its geometry against OpenCV, its task function, and the servo."""

from __future__ import annotations

import cv2
import numpy as np
import pinocchio as pin
import pytest

from annvs_controller.epipolar_law import (
    ESSENTIAL,
    FINAL,
    POINTS,
    RAYS,
    EpipolarLaw,
    hybrid_velocity,
    rotation_task,
    switching_weight,
    view_rotation,
)
from annvs_controller.laws import JacobianLaw, Observation
from annvs_learning import dataset
from annvs_msgs_py.status import StatusCode
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import FAMILIES, default_scenario, sample_scenario
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision import epipolar
from annvs_vision.camera import CentralCamera
from annvs_vision.target import box_points

CAM = CentralCamera()


def pose(rng: np.random.Generator, shift: float, turn: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(0, turn, 3))
    T[:3, 3] = rng.normal(0, shift, 3)
    return T


def two_views(rng, twist: float, noise: float = 0.0):
    """The target 0.6 m before the origin seen from two random camera poses: pixels, depths and
    the true (R, t) of X2 = R X1 + t."""
    P = box_points(twist=twist) + np.array([[0.0], [0.0], [0.6]])
    T1, T2 = pose(rng, 0.08, 0.3), pose(rng, 0.05, 0.1)
    uv1, z1, _ = CAM.project_point(P, T1)
    uv2, z2, _ = CAM.project_point(P, T2)
    R, t = epipolar.relative_pose(T1, T2)
    return uv1 + rng.normal(0, noise, uv1.shape), z1, uv2, z2, R, t


def angle(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R1.T @ R2)))


@pytest.mark.parametrize("twist", [0.0, 0.35])
def test_essential_matrix_and_its_decomposition_equal_opencv_and_the_truth(twist):
    """Untwisted (the default box: a critical configuration of the uncalibrated 8-point method)
    and twisted: E from the 8 pairs, the decomposition in front of both cameras, equal to the
    true rotation and baseline direction and to OpenCV's recoverPose of the same E."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        uv1, _, uv2, _, R, t = two_views(rng, twist)
        x1, x2 = epipolar.normalised_points(uv1, CAM.K), epipolar.normalised_points(uv2, CAM.K)
        E = epipolar.essential_matrix(x1, x2)
        np.testing.assert_allclose(np.linalg.svd(E, compute_uv=False), [1, 1, 0], atol=1e-9)
        R_e, t_e = epipolar.decompose_essential(E, x1, x2)
        assert angle(R_e, R) < 1e-8
        assert t_e @ t / np.linalg.norm(t) > 1 - 1e-9
        _, R_cv, t_cv, _ = cv2.recoverPose(E, uv1.T.copy(), uv2.T.copy(), CAM.K)
        assert angle(R_e, R_cv) < 1e-8 and t_e @ t_cv.ravel() > 1 - 1e-9


def test_rotations_from_rays_and_points_are_exact_where_they_apply():
    rng = np.random.default_rng(3)
    P = box_points() + np.array([[0.0], [0.0], [0.6]])
    R = pin.exp3(rng.normal(0, 0.4, 3))
    x1 = P / P[2]
    R_r, parallax = epipolar.rotation_from_rays(x1, R @ x1)  # one centre: pure rotation
    assert angle(R_r, R) < 1e-12 and parallax < 1e-12
    t = np.array([0.05, -0.02, 0.1])
    assert angle(epipolar.rotation_from_points(P, R @ P + t[:, None]), R) < 1e-12
    _, parallax = epipolar.rotation_from_rays(x1, (R @ P + t[:, None]) / (R @ P + t[:, None])[2])
    assert parallax > 1e-3  # a baseline leaves parallax


def test_view_rotation_names_its_source_and_handles_noise_on_the_critical_box():
    rng = np.random.default_rng(5)
    uv1, z1, uv2, z2, R, _ = two_views(rng, 0.0)
    assert view_rotation(uv1, uv1, z1, z1, CAM.K)[1] == RAYS  # at the goal: no baseline
    R_b, src = view_rotation(uv1, uv2, z1, z2, CAM.K)
    assert src == POINTS and angle(R_b, R) < 1e-9
    uv1, z1, uv2, z2, R, _ = two_views(rng, 0.35)
    R_t, src = view_rotation(uv1, uv2, z1, z2, CAM.K)
    assert src == ESSENTIAL and angle(R_t, R) < 1e-9
    errs = []  # σ = 0.5 px on the box: the essential pencil is not used, the error stays small
    for _ in range(30):
        uv1, z1, uv2, z2, R, _ = two_views(rng, 0.0, noise=0.5)
        errs.append(np.degrees(angle(view_rotation(uv1, uv2, z1, z2, CAM.K)[0], R)))
    assert np.percentile(errs, 90) < 3.0


def test_hybrid_velocity_is_rotation_first_and_cancels_the_rotations_image_motion():
    """Eq. 13: ω = −λθu; with γ = 0 the translation is the least-squares cancellation of the
    rotation's image motion (L_vᵀ(L_v v + L_ω ω) = 0), with γ = 1 also of λe."""
    rng = np.random.default_rng(2)
    uv1, z1, uv2, _, R, _ = two_views(rng, 0.0)
    L = CAM.visjac_p(uv1, z1)
    e = (uv1 - uv2).T.ravel()
    theta_u = rotation_task(R)
    for gamma in (0.0, 1.0):
        v = hybrid_velocity(e, L, theta_u, 2.0, gamma)
        np.testing.assert_allclose(v[3:], -2.0 * theta_u)
        resid = L[:, :3] @ v[:3] + L[:, 3:] @ v[3:] + gamma * 2.0 * e
        np.testing.assert_allclose(L[:, :3].T @ resid, 0.0, atol=1e-6 * np.abs(L).max() ** 2)
    assert switching_weight(0.0, 0.1, 0.3) == 1.0 and switching_weight(1.0, 0.1, 0.3, 0.1) == 0.1
    assert switching_weight(0.2, 0.1, 0.3) == pytest.approx(0.5)


def test_the_law_refuses_what_it_cannot_use_and_hands_over_near_the_goal():
    robot = Puma560()
    law = EpipolarLaw(robot, CAM)
    sc = default_scenario(robot)
    P = sc.target_pose[:3, :3] @ sc.points + sc.target_pose[:3, 3:]
    uv_s, z_s, _ = CAM.project_point(P, sc.desired_camera_pose)
    near = Observation(uv_s + 2.0, uv_s, z_s, z_s, sc.q_star, np.zeros(6), 0.02)
    step = law.step(near)
    assert step.values["phase"] == FINAL
    np.testing.assert_allclose(step.qd, JacobianLaw(robot, CAM).reference_step(near).qd)
    bad = Observation(uv_s + 200.0, uv_s, np.full(8, np.nan), z_s, sc.q_star, np.zeros(6), 0.02)
    held = law.step(bad)
    assert held.code == StatusCode.LAW_REFUSED and not held.qd.any() and held.reason
    with pytest.raises(ValueError, match="gamma_on"):
        EpipolarLaw(robot, CAM, gamma_on=0.5, gamma_off=0.1)


def test_a_large_roll_is_done_wrist_first_and_converges_where_point_ibvs_fails():
    """A start rolled ~150° about the optical axis: the epipolar law converges to 0.5 px, its
    first half second moves mostly the wrist (joints 4-6, paper Fig. 6), while the Jacobian law
    loses the features (Chaumette 1998's retreat)."""
    robot = Puma560()
    family = FAMILIES["large roll"]
    outcome = {}
    for seed in range(40):  # the first seed where the Jacobian law fails
        sc = sample_scenario(seed, family.space, robot, CAM)
        jac = run_episode(sc, JacobianLaw(robot, CAM), scenario_scene(sc, CAM), 20.0, 0.02,
                          0.5, sim=Simulator(robot))
        if not jac.converged:
            epi = run_episode(sc, EpipolarLaw(robot, CAM), scenario_scene(sc, CAM), 20.0, 0.02,
                              0.5, sim=Simulator(robot))
            outcome = {"seed": seed, "epi": epi}
            break
    epi = outcome["epi"]
    assert epi.converged and epi.final_error_px < 0.5
    early = np.abs(epi.qd_cmd[:25])
    assert early[:, 3:].sum() > early[:, :3].sum()


def test_annvs_bench_rows_for_the_epipolar_law_and_the_dataset_teacher(tmp_path):
    cfg = dataset.Config(teacher="epipolar", family="nominal", converge_px=0.5, record=True)
    res = dataset.collect(range(3), cfg, workers=1, progress=False)
    assert all(r["success"] for r in res) and all(r["path_ratio"] >= 1.0 for r in res)
    patterns = dataset.Patterns.from_episodes(res, dataset.make_meta(range(3), cfg))
    assert patterns.meta["law"]["name"] == "epipolar" and len(patterns.X) > 100
