"""Fiducial targets (annvs_vision.fiducials), without ROS: the description file, the tags'
image and their corners (issue 39's first goal)."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from test_render import BARREL, LENSES  # the dots' lenses

from annvs_controller.laws import JacobianLaw, law_refusal
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import WORKSPACE, sample_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision import epipolar, fiducials, lens, targets
from annvs_vision.camera import CentralCamera

ROOT = Path(__file__).resolve().parents[1]
K = CentralCamera().K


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


@pytest.mark.parametrize(("name", "lens_name"), [
    ("apriltag", "none"), ("apriltag", "plumb_bob"), ("apriltag", "rational_polynomial"),
    ("apriltag_one", "plumb_bob")])
def test_tag_corners_are_found_within_the_goal_over_the_workspace_family(name, lens_name):
    """Issue 39's goal: median <= 0.05 px, p99 <= 0.2 px from each corner's true projection,
    noise-free, with and without a lens, at the start, half way and the goal of 10 workspace
    scenarios. The one 12 cm tag comes near the image's corners, where the lens bows its sides
    (the second pass along the curves)."""
    target, D = fiducials.TARGETS[name], LENSES[lens_name]
    aruco, robot, errors = fiducials.aruco_detector(target), Puma560(), []
    for seed in range(10):
        sc = sample_scenario(seed, WORKSPACE, robot, target=target)
        for q in (sc.q0, 0.5 * (sc.q0 + sc.q_star), sc.q_star):
            T = np.linalg.inv(robot.fkine(q, "camera_optical")) @ sc.target_pose
            uv, found = fiducials.corners(target.render(K, (1000, 1000), T, D), target, K, D,
                                          aruco)
            assert found.all()
            Pc = T[:3, :3] @ sc.points + T[:3, 3:]
            errors.append(np.linalg.norm(uv - (K @ Pc)[:2] / Pc[2], axis=0))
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


def test_targets_by_name_or_file_and_which_laws_run_on_them(tmp_path):
    assert isinstance(targets.named("box"), targets.Dots)
    assert targets.named("aruco").family == "aruco_4x4_50"
    f = ROOT / "config" / "targets" / "apriltag.yaml"
    np.testing.assert_allclose(targets.named(str(f)).points(), fiducials.DEFAULT.points())
    with pytest.raises(ValueError, match="not one of box, apriltag"):
        targets.named("qr")
    for law in ("jacobian", "epipolar", "ann"):  # 8 corners, not coplanar: every law
        assert law_refusal(law, fiducials.DEFAULT.points()) == ""
    one = fiducials.TARGETS["apriltag_one"].points()
    assert law_refusal("jacobian", one) == ""
    assert "4 coplanar points: use the jacobian law" in law_refusal("epipolar", one)
    assert "the network's input" in law_refusal("ann", one)
    # side by side (not 2 cm either way along the ridge) the 8-point F is undetermined
    side_by_side = fiducials.FiducialTarget("apriltag_36h11", tuple(
        fiducials.Tag(t.id, t.size, _ridge_centred(t.pose)) for t in fiducials.DEFAULT.tags))
    assert epipolar.quadric_family_dim(side_by_side.points()) == 3
    assert epipolar.quadric_family_dim(fiducials.DEFAULT.points()) == 2


def _ridge_centred(pose: np.ndarray) -> np.ndarray:
    centred = pose.copy()
    centred[1, 3] = 0.0
    return centred


@pytest.mark.parametrize("name", ["apriltag", "apriltag_one"])
def test_the_jacobian_law_servos_on_the_detected_tags(name):
    """The Scene renders the tags and detects their corners (``feature_source`` detected, as
    annvs-features does); the Jacobian law converges on them, one tag's 4 corners too."""
    robot, target = Puma560(), fiducials.TARGETS[name]
    sc = sample_scenario(3, WORKSPACE, robot, target=target)
    scene = scenario_scene(sc, feature_source="detected")
    r = run_episode(sc, JacobianLaw(robot, CentralCamera()), scene, max_time=8.0)
    assert r.converged and r.final_error_px < 0.5 and r.pose_error_mm < 3.0, r


def test_a_law_refuses_desired_features_of_another_point_count_in_one_line():
    from annvs_controller.ann import MLP, SHIPPED_MODEL
    from annvs_controller.params import ServoParams
    from annvs_controller.servo import Servo
    from annvs_msgs_py.features import Features

    one = Features(np.array([[400.0, 600, 600, 400], [400, 400, 600, 600]]), np.full(4, 0.5),
                   np.ones(4, bool))
    for law, ok in (("jacobian", True), ("epipolar", False), ("ann", False)):
        servo = Servo(ServoParams(law=law), mlp=MLP.load(SHIPPED_MODEL))
        servo.set_robot(Puma560())
        servo.set_camera(CentralCamera().K, (1000, 1000))
        if ok:
            servo.set_desired(one)
            continue
        with pytest.raises(ValueError, match=f"4 points: the {law} law servos on 8 "
                                             r"\(use the jacobian law\)"):
            servo.set_desired(one)


def test_the_roofs_network_servos_on_it_and_the_boxs_is_refused():
    """The network learns one target's features: the shipped roof network (models/apriltag)
    converges alone on the roof's default scenario; the box's network is refused there, and a
    target without a network is told how to train one."""
    from annvs_controller.ann import ANNLaw, shipped_model
    from annvs_scenarios.scenarios import ann_refusal, default_scenario

    robot = Puma560()
    law = ANNLaw.load(shipped_model("puma560", "apriltag"), robot, CentralCamera())  # alone:
    r = run_episode(default_scenario(robot, fiducials.DEFAULT), law)  # no fallback, it'd hold
    assert r.converged and r.final_error_px < 0.5 and r.pose_error_mm < 2.0, r
    assert ann_refusal("puma560", None, "apriltag") == ""
    assert "is the network of the target box, not apriltag" in ann_refusal(
        "puma560", shipped_model(), "apriltag")
    assert "`make model TARGET=aruco` trains one" in ann_refusal("puma560", None, "aruco")


PYRAMID = {"family": "aruco_6x6_250", "tags": [  # three 6 cm tags on a pyramid, apex to the camera
    {"id": 20, "size": 0.06, "pose": [0.0, 0.05362, 0.045, 0.698132, 0.0, 0.0]},
    {"id": 21, "size": 0.06, "pose": [-0.04644, -0.02681, 0.045, 0.698132, 0.0, 2.094395]},
    {"id": 22, "size": 0.06, "pose": [0.04644, -0.02681, 0.045, 0.698132, 0.0, -2.094395]}]}


def test_a_users_three_tag_target_servos_with_the_jacobian_law(tmp_path):
    """A target file of the user's (12 corners, another family): the Jacobian law converges on
    its detected corners, a tag seen at a grazing angle too (seed 9's start: its border cells
    4 px across, which the edge search's reach now stays within)."""
    f = tmp_path / "pyramid.yaml"
    f.write_text(yaml.safe_dump(PYRAMID))
    robot, target = Puma560(), targets.named(str(f))
    assert law_refusal("epipolar", target.points()).startswith("the epipolar law needs 8")
    for seed in (3, 9):
        sc = sample_scenario(seed, WORKSPACE, robot, target=target)
        r = run_episode(sc, JacobianLaw(robot, CentralCamera()),
                        scenario_scene(sc, feature_source="detected"), max_time=8.0)
        assert r.converged and r.final_error_px < 0.5, (seed, r)


def test_tags_hide_what_is_behind_them_and_a_tag_turned_away_is_not_seen():
    target = fiducials.DEFAULT
    front = pose_from_xyz_rpy([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])  # the roof in the camera frame
    turned = front @ pose_from_xyz_rpy([0.0, 0.0, 0.0, 0.0, np.radians(70), 0.0])
    uv, found = fiducials.corners(target.render(K, (1000, 1000), turned), target, K)
    assert found.tolist() == [False] * 4 + [True] * 4  # tag 0's face 100° from the axis, 1's 40°
    # a tag on the camera's side of tag 0, hiding its right half: tag 0 is not found
    # (its sides are not one straight edge), never found with biased corners
    cover = fiducials.Tag(5, 0.08, target.tags[0].pose @ pose_from_xyz_rpy(
        [0.06, 0.0, -0.01, 0.0, 0.0, 0.0]))
    both = fiducials.FiducialTarget("apriltag_36h11", (target.tags[0], cover))
    uv, found = fiducials.corners(both.render(K, (1000, 1000), front), both, K)
    assert found.tolist() == [False] * 4 + [True] * 4
