"""Fundamental matrix, epipoles and the 8-point estimate (annvs_vision.epipolar), without ROS."""

import numpy as np
import pytest

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import epipolar
from annvs_vision.camera import CentralCamera
from annvs_vision.scene import Scene
from annvs_vision.target import box_points

CAM1 = CentralCamera()
CAM2 = CentralCamera(f=6e-3, pp=(480.0, 520.0))
DESIRED = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
TWISTED = box_points(twist=np.radians(20))


def _views(seed: int):
    """A current camera pose near DESIRED (8 cm, 0.2 rad) and DESIRED, both 4x4 in world."""
    rng = np.random.default_rng(seed)
    T1 = DESIRED @ pose_from_xyz_rpy(np.r_[rng.uniform(-0.08, 0.08, 3),
                                           rng.uniform(-0.2, 0.2, 3)])
    return T1, DESIRED


def _line_distance(F, uv1, uv2):
    """Distance (px) of each point of image 2 from the epipolar line F p1 of its partner."""
    p1, p2 = _homogeneous(uv1), _homogeneous(uv2)
    lines = F @ p1
    return np.abs(np.sum(p2 * lines, axis=0)) / np.linalg.norm(lines[:2], axis=0)


def _image_of(camera, C, T):
    """Homogeneous image (u, v, 1) of the world point C by camera at pose T, also behind it."""
    p = camera.K @ (T[:3, :3].T @ (C - T[:3, 3]))
    return p / p[2]


def _homogeneous(uv):
    return np.vstack([uv, np.ones(uv.shape[1])])


@pytest.mark.parametrize("seed", range(5))
def test_fundamental_matrix_satisfies_the_epipolar_constraint(seed):
    T1, T2 = _views(seed)
    rng = np.random.default_rng(100 + seed)
    P = np.vstack([rng.uniform(-0.3, 0.3, (2, 20)), rng.uniform(-0.2, 0.3, 20)])
    uv1, _, _ = CAM1.project_point(P, T1)
    uv2, _, _ = CAM2.project_point(P, T2)
    R, t = epipolar.relative_pose(T1, T2)
    F, degenerate = epipolar.fundamental_matrix(CAM1.K, CAM2.K, R, t)
    assert not degenerate
    assert np.linalg.norm(F) == pytest.approx(1.0)
    assert np.max(_line_distance(F, uv1, uv2)) < 1e-9
    # the F of a camera 1 cm away is measurably wrong: the check can fail
    F_off, _ = epipolar.fundamental_matrix(CAM1.K, CAM2.K, R, t + [0.01, 0.0, 0.0])
    assert np.max(_line_distance(F_off, uv1, uv2)) > 1.0


def test_relative_pose_maps_camera_1_coordinates_to_camera_2():
    T1, T2 = _views(7)
    R, t = epipolar.relative_pose(T1, T2)
    X1 = np.array([0.1, -0.2, 0.7])
    Xw = T1[:3, :3] @ X1 + T1[:3, 3]
    np.testing.assert_allclose(R @ X1 + t, T2[:3, :3].T @ (Xw - T2[:3, 3]), atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_epipoles_are_the_projected_camera_centres(seed):
    T1, T2 = _views(seed)
    F, _ = epipolar.fundamental_matrix(CAM1.K, CAM2.K, *epipolar.relative_pose(T1, T2))
    e = epipolar.epipoles(F)
    assert e.finite1 and e.finite2
    np.testing.assert_allclose(e.e1, _image_of(CAM1, T2[:3, 3], T1), rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(e.e2, _image_of(CAM2, T1[:3, 3], T2), rtol=1e-7, atol=1e-6)
    assert e.e1[2] == 1.0 and e.e2[2] == 1.0
    np.testing.assert_allclose(F @ e.e1, 0, atol=1e-12)
    np.testing.assert_allclose(F.T @ e.e2, 0, atol=1e-12)


def test_sign_rule_makes_f_unique():
    F, _ = epipolar.fundamental_matrix(CAM1.K, CAM1.K, *epipolar.relative_pose(*_views(3)))
    np.testing.assert_allclose(epipolar.normalise_fundamental(-7.0 * F), F, atol=1e-15)
    assert F.flat[np.argmax(np.abs(F))] > 0


@pytest.mark.parametrize("seed", range(5))
def test_eight_point_estimate_equals_the_analytic_f(seed):
    T1, T2 = _views(seed)
    uv1, _, v1 = CAM1.project_point(TWISTED, T1)
    uv2, _, v2 = CAM1.project_point(TWISTED, T2)
    assert v1.all() and v2.all()
    F_est, degenerate = epipolar.estimate_fundamental(uv1, uv2)
    F, _ = epipolar.fundamental_matrix(CAM1.K, CAM1.K, *epipolar.relative_pose(T1, T2))
    assert not degenerate
    # OpenCV's FM_8POINT is accurate to ~1e-5 here (an SVD of the normalised system gets 1e-14)
    np.testing.assert_allclose(F_est, F, atol=1e-4)
    assert np.max(_line_distance(F_est, uv1, uv2)) < 1e-3


def test_zero_baseline_is_degenerate_without_nan():
    T = DESIRED @ pose_from_xyz_rpy([0, 0, 0, 0.1, -0.2, 0.3])  # pure rotation about the centre
    R, t = epipolar.relative_pose(T, DESIRED)
    F, degenerate = epipolar.fundamental_matrix(CAM1.K, CAM1.K, R, t)
    assert degenerate and not np.any(F)
    e = epipolar.epipoles(F)
    assert not e.finite1 and not e.finite2
    assert np.all(e.e1 == 0) and np.all(e.e2 == 0)


def test_no_motion_and_coplanar_points_make_the_estimate_degenerate():
    T1, T2 = _views(1)
    uv, _, _ = CAM1.project_point(TWISTED, T2)
    F, degenerate = epipolar.estimate_fundamental(uv, uv)
    assert degenerate and not np.any(F)
    rng = np.random.default_rng(0)
    planar = np.vstack([rng.uniform(-0.1, 0.1, (2, 8)), np.zeros(8)])
    F, degenerate = epipolar.estimate_fundamental(CAM1.project_point(planar, T1)[0],
                                                  CAM1.project_point(planar, T2)[0])
    assert degenerate and not np.any(F)
    F, degenerate = epipolar.estimate_fundamental(uv[:, :7], uv[:, :7] + 1.0)
    assert degenerate  # fewer than 8 points


def test_untwisted_box_is_critical_for_the_eight_point_estimate():
    """The box vertices lie on a 3-dim family of quadrics, so one passes through any two camera
    centres too: the 8-point system is rank-deficient from every pair of views."""
    assert epipolar.quadric_family_dim(box_points()) == 3
    assert epipolar.quadric_family_dim(TWISTED) == 2
    T1, T2 = _views(2)
    F, degenerate = epipolar.estimate_fundamental(CAM1.project_point(box_points(), T1)[0],
                                                  CAM1.project_point(box_points(), T2)[0])
    assert degenerate
    with pytest.raises(ValueError, match="twist"):
        Scene(fundamental_source="estimated")


def test_epipole_at_infinity_is_a_direction():
    """Translation parallel to the image plane: the epipoles are at infinity along it."""
    T1 = DESIRED @ pose_from_xyz_rpy([0.1, 0.05, 0.0, 0.0, 0.0, 0.0])
    R, t = epipolar.relative_pose(T1, DESIRED)
    F, degenerate = epipolar.fundamental_matrix(CAM1.K, CAM1.K, R, t)
    assert not degenerate
    e = epipolar.epipoles(F)
    assert not e.finite1 and not e.finite2
    assert e.e1[2] == 0 and e.e2[2] == 0 and np.all(np.isfinite(e.e1))
    np.testing.assert_allclose(abs(e.e1[:2] @ [2, 1]) / np.sqrt(5), 1.0, atol=1e-9)


def test_scene_epipolar_relates_the_current_to_the_desired_view():
    s = Scene(target=TWISTED)
    T1, _ = _views(4)
    view = s.epipolar(T1, 0.0)
    f, d = s.observe(T1, 0.0), s.desired_features()
    assert f.visible.all()
    assert np.max(_line_distance(view.F, f.uv, d.uv)) < 1e-9
    est = Scene(target=TWISTED, fundamental_source="estimated").epipolar(T1, 0.0)
    np.testing.assert_allclose(est.F, view.F, atol=1e-4)
    at_goal = s.epipolar(s.desired_camera_pose(0.0), 0.0)
    assert at_goal.degenerate and not np.any(at_goal.F)
    noisy = Scene(target=TWISTED, fundamental_source="estimated", noise_sigma=0.3, seed=1)
    assert noisy.epipolar(noisy.desired_camera_pose(0.0), 0.0).degenerate  # no disparity
