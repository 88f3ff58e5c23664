"""Fiducial targets (annvs_vision.fiducials), without ROS: the description file, the tags'
image and their corners (issue 39's first goal)."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import fiducials, lens, render
from annvs_vision.camera import CentralCamera

ROOT = Path(__file__).resolve().parents[1]
K = CentralCamera().K
BARREL = lens.lens("plumb_bob", [-0.25, 0.08, 0.001, -0.001, 0.0])


def _views(n: int, seed: int = 0):
    """Target poses in the camera frame around the desired view (0.5 m, facing the roof) with
    all 8 corners 40 px inside the image."""
    rng = np.random.default_rng(seed)
    P = fiducials.DEFAULT.points()
    while n:
        Tc = pose_from_xyz_rpy([0, 0, -0.5, 0, 0, 0]) @ pose_from_xyz_rpy(
            np.r_[rng.uniform(-0.06, 0.06, 2), rng.uniform(-0.15, 0.3), rng.uniform(-0.3, 0.3, 3)])
        T = np.linalg.inv(Tc)
        Pc = T[:3, :3] @ P + T[:3, 3:]
        uv = (K @ Pc)[:2] / Pc[2]
        if np.all((uv > 40) & (uv < 960)):
            n -= 1
            yield T, uv


def test_the_shipped_target_file_is_the_default_target():
    t = fiducials.load(ROOT / "config" / "targets" / "apriltag.yaml")
    assert t.family == fiducials.DEFAULT.family
    np.testing.assert_allclose(t.points(), fiducials.DEFAULT.points(), atol=1e-12)
    P = t.points() - t.points().mean(axis=1, keepdims=True)
    assert np.linalg.svd(P, compute_uv=False)[2] > 1e-3  # the 8 corners are not coplanar


def test_a_bad_target_file_is_refused_naming_it(tmp_path):
    bad = tmp_path / "t.yaml"
    tag = {"id": 0, "size": 0.1, "pose": [0.0] * 6}
    for data, why in (({"family": "qr", "tags": [tag]}, "'qr' not one of"),
                      ({"family": "apriltag_36h11", "tags": [tag, tag]}, "distinct ids"),
                      ({"family": "apriltag_36h11", "tags": [{**tag, "id": 9999}]}, "0..586"),
                      ({"family": "apriltag_36h11"}, "tags")):
        bad.write_text(yaml.safe_dump(data))
        with pytest.raises(ValueError, match=f"target file {bad}: .*{why}"):
            fiducials.load(bad)


@pytest.mark.parametrize("name", ["none", "plumb_bob"])
def test_tag_corners_are_found_within_the_goal(name):
    """Issue 39's goal: median <= 0.05 px, p99 <= 0.2 px from each corner's true projection,
    noise-free, with and without a lens (30 views near the desired one)."""
    D = BARREL if name == "plumb_bob" else render.NO_LENS
    target, errors = fiducials.DEFAULT, []
    aruco = fiducials.detector(target)
    for T, truth in _views(30):
        img = target.render(K, (1000, 1000), T, D)
        uv, found = fiducials.corners(img, target, K, D, aruco)
        assert found.all()
        errors.append(np.linalg.norm(uv - truth, axis=0))
    e = np.concatenate(errors)
    assert np.median(e) <= 0.05 and np.percentile(e, 99) <= 0.2, (np.median(e),
                                                                  np.percentile(e, 99))


def test_the_tag_detector_gives_each_corner_and_its_depth_one_tag_alone_too():
    target = fiducials.DEFAULT
    det = fiducials.TagDetector(target, K, BARREL, (1000, 1000))
    views = list(_views(6, seed=3))
    P = target.points()
    for T, truth in views:
        d = det.detect(target.render(K, (1000, 1000), T, BARREL))
        assert d.visible.all() and d.reason == ""
        np.testing.assert_allclose(d.uv, truth, atol=0.3)
        np.testing.assert_allclose(d.depth, (T[:3, :3] @ P + T[:3, 3:])[2], atol=1e-3)
    T, truth = views[-1]
    img = target.render(K, (1000, 1000), T, BARREL)
    covered = img.copy()  # tag 1 (its corners 4..7) and its paper out of sight
    quad = truth[:, 4:].mean(axis=1, keepdims=True) + 1.3 * (truth[:, 4:] - truth[:, 4:].mean(
        axis=1, keepdims=True))
    px = lens.distort(quad, K, BARREL)  # the image's pixels
    cv2.fillConvexPoly(covered, np.rint(px.T).astype(np.int32), 0)
    d = det.detect(covered)
    assert d.visible.tolist() == [True] * 4 + [False] * 4 and d.reason == "tags [1] not seen"
    np.testing.assert_allclose(d.depth[:4], (T[:3, :3] @ P[:, :4] + T[:3, 3:])[2], atol=2e-3)
    d = det.detect(np.zeros_like(img))
    assert not d.visible.any() and "target not found: tags [0, 1] not seen" in d.reason
