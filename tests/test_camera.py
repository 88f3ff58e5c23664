"""CentralCamera, the 8-point target and its motion, and Scene (annvs_vision), without ROS."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision.camera import CentralCamera
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion, box_points

CAM = CentralCamera()
LOOK = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])  # camera 0.5 m before the target


def test_defaults_are_corkes_central_camera():
    np.testing.assert_allclose(CAM.K, [[800, 0, 500], [0, 800, 500], [0, 0, 1]])
    assert CAM.imagesize == (1000, 1000)


def test_project_point_follows_the_pinhole_model():
    P = np.array([[0.0, 0.1, -0.05], [0.0, 0.0, 0.02], [1.0, 2.0, 0.5]])
    uv, depth, visible = CAM.project_point(P, np.eye(4))
    np.testing.assert_allclose(uv, [[500, 540, 420], [500, 500, 532]])
    np.testing.assert_allclose(depth, [1.0, 2.0, 0.5])
    assert visible.all()


def test_project_point_uses_the_camera_pose_in_world():
    T = pose_from_xyz_rpy([0.3, -0.2, 0.1, 0.4, -0.3, 1.0])
    Pc = np.array([[0.05, -0.1], [0.02, 0.07], [0.8, 1.2]])  # points in the camera frame
    uv0, d0, _ = CAM.project_point(Pc, np.eye(4))
    uv, d, _ = CAM.project_point(T[:3, :3] @ Pc + T[:3, 3:], T)
    np.testing.assert_allclose(uv, uv0, atol=1e-9)
    np.testing.assert_allclose(d, d0, atol=1e-12)


def test_points_outside_the_image_or_behind_are_not_visible():
    P = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -0.7, 0.0], [1.0, 1.0, 1.0, -1.0]])
    uv, depth, visible = CAM.project_point(P, np.eye(4))
    assert visible.tolist() == [True, False, False, False]
    assert np.isfinite(uv[:, 1]).all() and uv[0, 1] > 1000  # outside: projection still given
    assert np.isnan(uv[:, 3]).all() and depth[3] == -1.0  # behind: no projection


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_visjac_p_matches_finite_differences_of_project_point(seed):
    rng = np.random.default_rng(seed)
    P = np.vstack([rng.uniform(-0.2, 0.2, (2, 8)), rng.uniform(0.4, 1.0, 8)])
    T = pose_from_xyz_rpy(np.r_[rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.2, 0.2, 3)])
    uv, depth, _ = CAM.project_point(P, T)
    L = CAM.visjac_p(uv, depth)
    assert L.shape == (16, 6)
    dt = 1e-6
    for k in range(6):
        twist = np.zeros(6)
        twist[k] = 1.0  # unit camera twist [v; w] in the camera frame
        T1 = T @ pin.exp6(pin.Motion(twist * dt)).homogeneous
        uv1, _, _ = CAM.project_point(P, T1)
        sdot = ((uv1 - uv) / dt).T.ravel()  # u1, v1, u2, v2, ...
        np.testing.assert_allclose(L[:, k], sdot, rtol=1e-4, atol=1e-2)


def test_visjac_p_rejects_non_positive_depth():
    uv = np.array([[500.0, 600.0], [500.0, 400.0]])
    with pytest.raises(ValueError, match="depth"):
        CAM.visjac_p(uv, np.array([0.5, 0.0]))
    with pytest.raises(ValueError, match="depth"):
        CAM.visjac_p(uv, -1.0)
    np.testing.assert_allclose(CAM.visjac_p(uv, 0.5), CAM.visjac_p(uv, [0.5, 0.5]))


def test_miscalibrated_camera_scales_focal_length_and_shifts_principal_point():
    true = CAM.miscalibrated(1.1, (5.0, -3.0))
    np.testing.assert_allclose(true.K, [[880, 0, 505], [0, 880, 497], [0, 0, 1]])
    np.testing.assert_allclose(CAM.K[0, 0], 800)  # the nominal camera is unchanged


def test_default_target_is_eight_non_coplanar_box_vertices():
    P = box_points()
    assert P.shape == (3, 8)
    np.testing.assert_allclose(np.ptp(P, axis=1), [0.2, 0.2, 0.1])
    assert np.linalg.matrix_rank(P - P.mean(axis=1, keepdims=True)) == 3


def test_target_motion_static_linear_and_circular():
    T0 = pose_from_xyz_rpy([1.0, 0.0, 0.5, 0.0, 0.0, 0.3])
    assert np.array_equal(TargetMotion(T0).pose(7.0), T0)
    lin = TargetMotion(T0, "linear", speed=0.02, direction=(0.0, 3.0, 4.0))
    np.testing.assert_allclose(lin.pose(5.0)[:3, 3] - T0[:3, 3], [0.0, 0.06, 0.08])
    circ = TargetMotion(T0, "circular", speed=0.05, radius=0.1)
    ts = np.linspace(0.0, 2.0, 201)
    p = np.array([circ.pose(t)[:3, 3] for t in ts])
    np.testing.assert_allclose(p[0], T0[:3, 3])
    np.testing.assert_allclose(np.linalg.norm(p - (T0[:3, 3] - [0.1, 0, 0]), axis=1), 0.1)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(ts)
    np.testing.assert_allclose(speed, 0.05, rtol=1e-3)
    np.testing.assert_allclose(circ.pose(1.0)[:3, :3], T0[:3, :3])
    with pytest.raises(ValueError, match="kind"):
        TargetMotion(T0, "zigzag")


def test_desired_features_are_well_inside_the_image_and_distinct():
    s = Scene()
    uv, depth, visible = s.desired_features()
    assert visible.all()
    assert np.all((uv > 250) & (uv < 750))
    np.testing.assert_allclose(uv.mean(axis=1), [500, 500], atol=1e-9)  # axis on the centre
    np.testing.assert_allclose(np.sort(depth), [0.45] * 4 + [0.55] * 4)
    gaps = np.linalg.norm(uv[:, :, None] - uv[:, None, :], axis=0) + np.eye(8) * 1e9
    assert gaps.min() > 40


def test_desired_pose_must_see_every_point():
    with pytest.raises(ValueError, match="desired_pose"):
        Scene(desired_pose=pose_from_xyz_rpy([0, 0, -0.5, 0, np.pi / 2, 0]))


def test_observe_projected_equals_project_point_and_moves_with_the_target():
    motion = TargetMotion(pose_from_xyz_rpy([1.0, 0, 0.5, 0, 0, 0]), "linear", 0.1, (0, 1, 0))
    s = Scene(motion=motion)
    T = motion.pose(0.0) @ LOOK
    for t in (0.0, 0.3):
        uv, depth, visible = s.observe(T, t)
        P = motion.pose(t)[:3, :3] @ s.points + motion.pose(t)[:3, 3:]
        ref = CAM.project_point(P, T)
        np.testing.assert_array_equal(uv, ref[0])
        np.testing.assert_array_equal(depth, ref[1])
    assert not np.allclose(s.observe(T, 0.3).uv, s.observe(T, 0.0).uv)
    np.testing.assert_allclose(s.observe(s.desired_camera_pose(0.3), 0.3).uv,
                               s.desired_features().uv, atol=1e-9)


def test_pixel_noise_has_the_requested_sigma():
    s = Scene(noise_sigma=0.5)
    rng = np.random.default_rng(3)
    clean = s.project(LOOK, 0.0).uv
    err = np.concatenate([(s.observe(LOOK, 0.0, rng).uv - clean).ravel() for _ in range(500)])
    assert abs(err.mean()) < 0.02
    assert abs(err.std() - 0.5) < 0.02


def test_miscalibrated_scene_images_with_the_true_camera():
    s = Scene(focal_scale=1.05, pp_offset=(4.0, -2.0))
    P = s.world_points(0.0)
    np.testing.assert_allclose(s.observe(LOOK, 0.0).uv,
                               CAM.miscalibrated(1.05, (4.0, -2.0)).project_point(P, LOOK)[0])
    np.testing.assert_allclose(s.camera.K, CAM.K)  # what a controller is told
