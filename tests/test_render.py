"""The target's image (annvs_vision.render), its lens (lens) and its detection (detection),
without ROS."""

import functools

import cv2
import numpy as np
import pytest

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_scenarios.scenarios import WORKSPACE, sample_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision import lens, render
from annvs_vision.camera import CentralCamera
from annvs_vision.detection import DotDetector, symmetries
from annvs_vision.scene import Scene
from annvs_vision.target import box_points

K = CentralCamera().K
SIZE = (1000, 1000)
BARREL = lens.lens("plumb_bob", [-0.25, 0.08, 0.001, -0.001, 0.0])
RATIONAL = lens.lens("rational_polynomial", [0.2, -0.1, 0.001, 0.001, 0.01, 0.5, -0.05, 0.02])
LENSES = {"none": render.NO_LENS, "plumb_bob": BARREL, "rational_polynomial": RATIONAL}


def _ideal(T: np.ndarray, P: np.ndarray) -> np.ndarray:
    Pc = T[:3, :3] @ P + T[:3, 3:]
    return (K @ Pc)[:2] / Pc[2]


def _detector(P: np.ndarray, desired_in_target: np.ndarray, D: lens.Lens) -> DotDetector:
    return DotDetector(P, 0.005, K, D, SIZE, _ideal(np.linalg.inv(desired_in_target), P))


@functools.cache
def _workspace_views(n: int) -> list:
    """(target in camera, scenario) at the start, half way (in joints) and the goal of the
    workspace family's first ``n`` scenarios."""
    robot = Puma560()
    scenarios = [sample_scenario(seed, WORKSPACE, robot) for seed in range(n)]
    return [(np.linalg.inv(robot.fkine(q, "camera_optical")) @ sc.target_pose, sc)
            for sc in scenarios for q in (sc.q0, 0.5 * (sc.q0 + sc.q_star), sc.q_star)]


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial"])
def test_undistortion_inverts_the_lens_to_the_corners(model):
    u, v = np.meshgrid(np.linspace(0, 999, 11), np.linspace(0, 999, 11))
    uv = np.vstack([u.ravel(), v.ravel()])
    D = LENSES[model]
    image = lens.distort(uv, K, D)
    assert np.max(np.abs(image - uv)) > 50  # a strong lens: tens of pixels at the corners
    np.testing.assert_allclose(lens.undistort(image, K, D), uv, atol=1e-6)


def test_a_lens_names_its_model_and_coefficients():
    with pytest.raises(ValueError, match="fisheye"):
        lens.lens("fisheye", [0.1] * 4)
    with pytest.raises(ValueError, match="takes 8 coefficients, got 5"):
        lens.lens("rational_polynomial", [0.1] * 5)
    with pytest.raises(ValueError, match="finite"):
        lens.lens("plumb_bob", [0.1, np.nan, 0, 0, 0])
    assert not lens.lens("plumb_bob", [0.0] * 5).distorted


def test_a_tilted_disc_is_an_ellipse_whose_centroid_is_not_its_centre():
    P = np.zeros((3, 1))
    T = pose_from_xyz_rpy([0.15, 0.1, 0.3, 0.9, 0.3, 0.0])  # the disc ~55° to its ray
    img = render.render(K, SIZE, T, P, 0.01)
    found = render.blobs(img)
    centre = _ideal(T, P)
    bias = render.centroid_bias(K, render.NO_LENS, T, P, 0.01)
    assert np.linalg.norm(bias) > 0.1  # the perspective's bias, well above the goal
    np.testing.assert_allclose(found, centre + bias, atol=0.02)  # the render's coverage
    m = cv2.moments(img)
    assert m["mu20"] != pytest.approx(m["mu02"], rel=0.05)  # not a circle


@pytest.mark.parametrize("name", list(LENSES))
def test_dots_are_detected_within_the_goal_over_the_workspace_family(name):
    """Issue 38's goal: median <= 0.05 px, p99 <= 0.2 px from each disc centre's true
    projection, noise-free, at the start, half way and the goal of 12 workspace scenarios."""
    D = LENSES[name]
    errors, merged = [], 0
    for T, sc in _workspace_views(12):
        det = _detector(sc.points, sc.desired_pose, D)
        d = det.detect(render.render(K, SIZE, T, sc.points, 0.005, D))
        assert d.visible.all(), d.reason
        errors.append(np.linalg.norm(d.uv - _ideal(T, sc.points), axis=0))
        np.testing.assert_allclose(d.depth, (T[:3, :3] @ sc.points + T[:3, 3:])[2], atol=1e-3)
        merged += d.merged.sum()
    e = np.concatenate(errors)
    assert np.median(e) <= 0.05 and np.percentile(e, 99) <= 0.2, (np.median(e),
                                                                  np.percentile(e, 99))
    assert merged > 0  # the family has near and far corners in line: their dots merge


def test_the_box_has_eight_symmetries_and_the_labelling_nearest_desired_is_taken():
    P = box_points()
    assert len(symmetries(P)) == 8
    assert len(symmetries(box_points((0.2, 0.3, 0.1)))) == 4
    desired = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    for roll in (-40.0, 0.0, 40.0):  # each turn of the box's 90° gives the same image
        T = np.linalg.inv(desired @ pose_from_xyz_rpy([0.02, 0.0, 0.05, 0.1, 0.0,
                                                       np.radians(roll)]))
        d = _detector(P, desired, render.NO_LENS).detect(render.render(K, SIZE, T, P, 0.005))
        np.testing.assert_allclose(d.uv, _ideal(T, P), atol=0.05)


def test_tracking_follows_the_target_and_searches_a_region_of_it():
    P = box_points()
    desired = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    det = _detector(P, desired, BARREL)
    for k in range(10):
        T = np.linalg.inv(desired @ pose_from_xyz_rpy([0.005 * k, 0.0, 0.0, 0.0, 0.0,
                                                       0.03 * k]))
        d = det.detect(render.render(K, SIZE, T, P, 0.005, BARREL))
        assert d.visible.all()
        np.testing.assert_allclose(d.uv, _ideal(T, P), atol=0.05)
        assert det.roi is not None and det.roi != (0, 0, *SIZE)


def test_a_lost_or_partly_seen_target_has_its_dots_not_visible_and_a_reason():
    P = box_points()
    desired = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    det = _detector(P, desired, render.NO_LENS)
    T = np.linalg.inv(desired)
    img = render.render(K, SIZE, T, P, 0.005)
    assert det.detect(img).visible.all()
    covered = img.copy()
    covered[:, 500:] = 0  # a hand over the right half while tracking: its dots vanish
    d = det.detect(covered)
    lost = np.flatnonzero(~d.visible)
    assert 0 < lost.size < 8 and f"dots {lost.tolist()} not seen" in d.reason
    np.testing.assert_allclose(d.uv[:, d.visible], _ideal(T, P)[:, d.visible], atol=0.05)
    d = det.detect(np.zeros_like(img))
    assert not d.visible.any() and d.pose is None and "target not found: 0 dots" in d.reason
    assert det.roi is None and det.last is None  # found again in the whole image
    d = det.detect(covered)  # half a target is not acquired
    assert not d.visible.any() and "target not found: 4 dots seen of 8" in d.reason
    d = det.detect(img)  # seen again
    assert d.visible.all() and d.reason == ""


def test_a_detector_refuses_an_image_of_another_size_or_type():
    det = _detector(box_points(), pose_from_xyz_rpy([0, 0, -0.5, 0, 0, 0]), render.NO_LENS)
    with pytest.raises(ValueError, match="expected mono8 1000x1000"):
        det.detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="expected mono8"):
        det.detect(np.zeros((1000, 1000), np.uint16))


@pytest.mark.parametrize("draw_edges", [False, True])
def test_detected_feature_source_agrees_with_projected(draw_edges):
    projected, detected = Scene(), Scene(feature_source="detected", draw_edges=draw_edges,
                                         lens=BARREL, blur=0.7)
    T0 = projected.desired_camera_pose(0.0)
    for k in range(10):
        T = T0 @ pose_from_xyz_rpy([0.004 * k, -0.003 * k, -0.01 * k, 0.01 * k, 0.0, 0.02 * k])
        p, d = projected.observe(T, 0.0), detected.observe(T, 0.0)
        assert np.array_equal(d.visible, p.visible)
        assert np.max(np.abs(d.uv - p.uv)) < 0.1
        np.testing.assert_allclose(d.depth, p.depth, atol=1e-3)  # by PnP


def test_an_occluded_target_is_not_visible_and_its_image_is_empty():
    scene = Scene(feature_source="detected", occlusion=(1.0, 2.0))
    T = scene.desired_camera_pose(0.0)
    assert scene.observe(T, 0.5).visible.all()
    assert not scene.observe(T, 1.5).visible.any() and not scene.render(T, 1.5).any()
    assert scene.observe(T, 2.0).visible.all()
    assert not Scene(occlusion=(1.0, 2.0)).observe(T, 1.5).visible.any()  # projected too


def test_blur_and_noise_degrade_the_image():
    img = render.render(K, SIZE, np.linalg.inv(pose_from_xyz_rpy([0, 0, -0.5, 0, 0, 0])),
                        box_points(), 0.005)
    blurred = render.degrade(img.copy(), blur=1.5)
    assert np.count_nonzero(blurred) > 1.3 * np.count_nonzero(img)  # wider, softer rims
    noisy = render.degrade(img.copy(), noise=5.0, rng=np.random.default_rng(0))
    assert 1.5 < noisy[:100, :100].mean() < 2.5  # σ = 5 clipped at black: 5·0.399


def test_dots_cut_by_the_image_border_are_not_detected():
    P = np.array([[-0.1, 0.0, 0.1], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    T = pose_from_xyz_rpy([0.0, 0.0, 0.16, 0.0, 0.0, 0.0])  # the outer discs on the border
    found = render.blobs(render.render(K, SIZE, T, P, 0.005))
    assert found.shape[1] == 1 and abs(found[0, 0] - 500.0) < 0.05


def test_match_pairs_the_nearest_unique_detections():
    found = np.array([[10.0, 50.0, 90.0], [0.0, 0.0, 0.0]])
    reference = np.array([[49.0, 11.0, 200.0, np.nan], [0.0, 0.0, 0.0, 0.0]])
    assert render.match_index(found, reference, 5.0).tolist() == [1, 0, -1, -1]
    uv, matched = render.match(found, reference, 5.0)
    assert matched.tolist() == [True, True, False, False] and uv[0, 0] == 50.0
