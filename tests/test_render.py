"""Rendering the target and detecting its points back (annvs_vision.render), without ROS."""

import numpy as np
import pytest

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import render
from annvs_vision.scene import Scene


def _separation(uv):
    d = np.linalg.norm(uv[:, :, None] - uv[:, None, :], axis=0)
    return np.min(d + np.eye(uv.shape[1]) * 1e9)


def _poses(n: int, seed: int = 0):
    """Camera poses around the default desired one that see all 8 dots apart (> 25 px) and
    30 px inside the image."""
    rng = np.random.default_rng(seed)
    base = pose_from_xyz_rpy([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    scene = Scene()
    while n:
        T = base @ pose_from_xyz_rpy(np.r_[rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.15, 0.4),
                                          rng.uniform(-0.25, 0.25, 3)])
        f = scene.project(T, 0.0)
        if np.all((f.uv > 30) & (f.uv < 970)) and _separation(f.uv) > 25:
            n -= 1
            yield T


def test_render_is_a_mono8_image_with_one_dot_per_visible_point():
    uv = np.array([[100.3, 500.0, 2000.0], [200.7, 400.2, 10.0]])
    img = render.render(uv, np.array([True, True, False]), (640, 480), 5.0)
    assert img.shape == (480, 640) and img.dtype == np.uint8
    assert img[201, 100] == 255 and img[400, 500] == 255 and img[10, 630] == 0
    assert np.count_nonzero(img) < 2 * np.pi * 7**2  # two dots of radius 5, AA rims
    assert render.blobs(img).shape == (2, 2)


@pytest.mark.parametrize("draw_edges", [False, True])
def test_detected_points_match_the_projection_below_a_tenth_of_a_pixel(draw_edges):
    scene = Scene(draw_edges=draw_edges)
    errors = []
    for T in _poses(40):
        f = scene.project(T, 0.0)
        assert f.visible.all()
        uv, found = render.detect(scene.render(T, 0.0), f.uv)
        assert found.all()
        errors.append(uv - f.uv)
    rms = np.sqrt(np.mean(np.square(errors)))
    assert rms < 0.1, f"RMS {rms:.3f} px"


def test_correspondence_follows_target_order_from_a_rough_prediction():
    scene = Scene()
    rng = np.random.default_rng(5)
    T = next(_poses(1, seed=3))
    f = scene.project(T, 0.0)
    img = scene.render(T, 0.0)
    prediction = f.uv + rng.normal(0.0, 4.0, f.uv.shape)  # a tracker's guess, 4 px off
    uv, found = render.detect(img, prediction)
    assert found.all()
    np.testing.assert_allclose(uv, f.uv, atol=0.3)
    shuffled, _ = render.detect(img, prediction[:, ::-1])
    np.testing.assert_allclose(shuffled, f.uv[:, ::-1], atol=0.3)


def test_points_out_of_view_or_beyond_the_gate_are_not_found():
    scene = Scene()
    T = pose_from_xyz_rpy([0.2, 0.0, -0.5, 0.0, 0.0, 0.0])  # the box's -x half leaves the image
    f = scene.project(T, 0.0)
    assert 0 < f.visible.sum() < 8
    uv, found = render.detect(scene.render(T, 0.0), f.uv)
    assert np.array_equal(found, f.visible)
    assert np.isnan(uv[:, ~found]).all()
    far = f.uv + np.array([[30.0], [0.0]])
    _, found = render.detect(scene.render(T, 0.0), far, gate=20.0)
    assert not found.any()


def test_detected_feature_source_agrees_with_projected():
    projected, detected = Scene(), Scene(feature_source="detected")
    for T in _poses(10, seed=9):
        p, d = projected.observe(T, 0.0), detected.observe(T, 0.0)
        assert np.array_equal(d.visible, p.visible)
        assert np.max(np.abs(d.uv - p.uv)) < 0.3
        np.testing.assert_array_equal(d.depth, p.depth)


def test_merged_dots_give_at_most_one_point():
    uv = np.array([[300.0, 304.0, 600.0], [300.0, 301.0, 600.0]])  # two dots overlap
    img = render.render(uv, np.ones(3, bool), (1000, 1000), 6.0)
    out, found = render.detect(img, uv)
    assert found.tolist().count(True) == 2 and found[2]
    assert np.sum(found[:2]) == 1


def test_dots_cut_by_the_image_border_are_not_detected():
    uv = np.array([[3.0, 500.0, 997.0], [500.0, 500.0, 996.5]])
    img = render.render(uv, np.ones(3, bool), (1000, 1000), 6.0)
    _, found = render.detect(img, uv)
    assert found.tolist() == [False, True, False]


def test_dots_shrink_with_depth():
    r = render.dot_radius_px(np.array([0.25, 0.5, 5.0, -1.0]), 800.0, 0.005)
    np.testing.assert_allclose(r, [16.0, 8.0, 3.0, 3.0])
