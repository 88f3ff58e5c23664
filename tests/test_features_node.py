"""The annvs-features node in its own process, over DDS: features from the images and the
CameraInfo it is sent, and what it does with ones it cannot use."""

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Float64MultiArray

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.defaults import DESIRED_POSE, TARGET_POSE
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import lens
from annvs_vision.image_features import ImageFeatures
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion

BARREL = lens.lens("plumb_bob", [-0.2, 0.05, 0.001, -0.001, 0.0])
SCENE = Scene(motion=TargetMotion(pose_from_xyz_rpy(TARGET_POSE)),
              desired_pose=pose_from_xyz_rpy(DESIRED_POSE), lens=BARREL)
POSE = SCENE.desired_camera_pose(0.0) @ pose_from_xyz_rpy([0.03, -0.02, -0.05, 0.1, -0.05, 0.15])
FRAME = topics.CAMERA_FRAME


def _info(K=SCENE.camera.K, size=(1000, 1000), D=BARREL.D) -> CameraInfo:
    return convert.to_camera_info(K, size, FRAME, 0.0, "plumb_bob", D)


def _streamer(ros, compressed: bool = False):
    """Publish the state's CameraInfo and image (CDR, stamped with the node's clock) at 20 Hz;
    returns the state to change them."""
    kind = CompressedImage if compressed else Image
    pub_image = ros.node.create_publisher(kind, topics.IMAGE_RAW + "/compressed" * compressed,
                                          qos.IMAGE)
    pub_info = ros.node.create_publisher(CameraInfo, topics.CAMERA_INFO, qos.STREAM)
    state = {"info": _info(), "image": SCENE.render(POSE, 0.0), "encoding": "mono8"}

    def tick():
        t = ros.node.get_clock().now().nanoseconds * 1e-9
        state["info"].header.stamp = convert.to_stamp(t)
        pub_info.publish(state["info"])
        if compressed:
            msg = CompressedImage(format="png",
                                  data=cv2.imencode(".png", state["image"])[1].tobytes())
            msg.header.frame_id, msg.header.stamp = FRAME, convert.to_stamp(t)
            pub_image.publish(msg)
        else:
            pub_image.publish(convert.image_cdr(state["image"], state["encoding"], FRAME, t))

    ros.node.create_timer(0.05, tick)
    return state


def _expect_projection(msg: PolygonStamped) -> None:
    f = SCENE.project(POSE, 0.0)
    got = convert.from_features(msg, 8)
    assert got.visible.all()
    np.testing.assert_allclose(got.uv, f.uv, atol=0.05)  # float32 on the wire: ~3e-5 px
    np.testing.assert_allclose(got.depth, f.depth, atol=1e-3)  # by PnP


def test_features_of_raw_distorted_images_refused_camera_infos_and_a_lost_target(ros):
    features = ros.collect(PolygonStamped, topics.FEATURES)
    desired = ros.collect(PolygonStamped, topics.FEATURES_DESIRED, qos.LATCHED)
    fundamental = ros.collect(Float64MultiArray, topics.FUNDAMENTAL)
    proc = ros.spawn("annvs-features", {"use_sim_time": False,
                                        "desired_pose": list(DESIRED_POSE)})
    state = _streamer(ros)
    assert ros.spin_until(lambda: len(features) >= 5 and desired and fundamental, timeout=30), \
        proc.log.read_text()
    _expect_projection(features[-1])
    stamps = [convert.from_stamp(m.header.stamp) for m in features]
    assert np.all(np.diff(stamps) > 0)  # each image's stamp
    d = convert.from_features(desired[-1], 8)
    np.testing.assert_allclose(d.uv, SCENE.desired_features().uv, atol=1e-3)
    assert convert.from_multiarray(fundamental[-1], (3, 3)).shape == (3, 3)

    nan = _info()
    nan.k = [float("nan")] * 9
    for info in (_info(np.zeros((3, 3))), nan, _info(D=[0.1, 0.2, 0.0])):
        state["info"] = info  # refused, one line a second; the last usable one stays
        n = len(features)
        ros.spin_for(1.1)
        assert len(features) >= n + 5
        _expect_projection(features[-1])
    log = proc.log.read_text()
    assert "refused camera/camera_info: CameraInfo.k" in log
    assert "CameraInfo.d: 3 coefficients for plumb_bob (expected 5)" in log

    state["info"], state["image"] = _info(), np.zeros((480, 640), np.uint8)
    ros.spin_for(1.0)
    assert "image 640x480, CameraInfo 1000x1000" in proc.log.read_text()
    n = len(features)
    ros.spin_for(0.5)
    assert len(features) == n  # no features from an image that is not the camera's

    rgb = np.repeat(SCENE.render(POSE, 0.0)[:, :, None], 3, axis=2)
    state["image"], state["encoding"] = rgb, "rgb8"
    assert ros.spin_until(lambda: len(features) >= n + 3, timeout=10), proc.log.read_text()
    _expect_projection(features[-1])

    # the target lost: published not visible on its own frame, seen again: servoed again
    state["image"], state["encoding"] = np.zeros((1000, 1000), np.uint8), "mono8"
    assert ros.spin_until(lambda: not convert.from_features(features[-1], 8).visible.any(),
                          timeout=10)
    assert "target: target not found: 0 dots seen of 8" in proc.log.read_text()
    state["image"] = SCENE.render(POSE, 0.0)
    assert ros.spin_until(lambda: convert.from_features(features[-1], 8).visible.all(),
                          timeout=10)
    _expect_projection(features[-1])
    assert proc.poll() is None


def test_features_of_compressed_images(ros):
    features = ros.collect(PolygonStamped, topics.FEATURES)
    proc = ros.spawn("annvs-features", {"use_sim_time": False, "transport": "compressed"})
    _streamer(ros, compressed=True)
    assert ros.spin_until(lambda: len(features) >= 3, timeout=30), proc.log.read_text()
    _expect_projection(features[-1])


def test_malformed_image_bytes_are_refused_naming_what_is_wrong():
    raw = convert.image_cdr(np.zeros((4, 5), np.uint8), "mono8", FRAME, 1.0)
    for broken, why in ((raw[:-3], "bytes of data"), (raw[:38], "cut short"),
                        (raw.replace(b"mono8", b"mono9"), "Image.encoding 'mono9'")):
        with pytest.raises(ValueError, match=why):
            convert.image_from_cdr(broken)


def test_camera_infos_that_cannot_be_used_are_refused_in_one_line():
    good = _info()
    assert convert.camera_model(good).D == BARREL.D
    cases = {"image size 0x0": dict(width=0, height=0),
             "far off": dict(k=[800.0, 0, 5000, 0, 800, 500, 0, 0, 1]),
             "'fisheye'": dict(distortion_model="fisheye")}
    for why, fields in cases.items():
        msg = _info()
        for k, v in fields.items():
            setattr(msg, k, v)
        with pytest.raises(ValueError, match=why):
            convert.camera_model(msg)
    msg = _info()
    msg.r = [0.0] * 9  # an uncalibrated driver's R: fine for a raw image, not for a rectified
    convert.camera_model(msg)
    with pytest.raises(ValueError, match="CameraInfo.r .*not a rotation"):
        convert.camera_model(msg, rectified=True)


def test_a_rectified_image_gives_the_features_of_the_optical_frame():
    """A rectified image (image_proc's: no distortion, pixels of P, rotated by R): the features
    are still ideal pixels of K in the camera's optical frame."""
    R = pose_from_xyz_rpy([0, 0, 0, 0.02, -0.03, 0.01])[:3, :3]
    K_rect = np.array([[700.0, 0, 480], [0, 700, 510], [0, 0, 1]])
    msg = _info()
    msg.r, msg.p = R.ravel().tolist(), np.hstack([K_rect, np.zeros((3, 1))]).ravel().tolist()
    camera = convert.camera_model(msg, rectified=True)
    T = np.linalg.inv(POSE) @ SCENE.target_pose(0.0)
    T_rect = np.eye(4)
    T_rect[:3, :3] = R
    img = SCENE.target.render(K_rect, (1000, 1000), T_rect @ T)
    core = ImageFeatures(SCENE.target, SCENE.desired_pose, rectified=True)
    f, _ = core.with_camera(camera).frame(img)
    truth = SCENE.project(POSE, 0.0)
    np.testing.assert_allclose(f.uv, truth.uv, atol=0.05)
    np.testing.assert_allclose(f.depth, truth.depth, atol=1e-3)


def test_the_desired_features_from_a_desired_image_are_its_dots():
    camera = convert.camera_model(_info())
    core = ImageFeatures(SCENE.target, SCENE.desired_pose)
    shown = SCENE.render(SCENE.desired_camera_pose(0.0), 0.0)  # taught by showing
    taught = core.with_camera(camera, shown)
    np.testing.assert_allclose(taught.desired.uv, SCENE.desired_features().uv, atol=0.05)
    with pytest.raises(ValueError, match="desired image: target not found"):
        core.with_camera(camera, np.zeros_like(shown))
    aside = SCENE.desired_pose @ pose_from_xyz_rpy([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"desired_pose: target points \[.*\] outside the "
                                         "camera's 1000x1000 image"):
        ImageFeatures(SCENE.target, aside).with_camera(camera)


def test_bad_parameters_fail_at_start_naming_them(ros, tmp_path):
    (tmp_path / "not_an_image.png").write_text("hello")
    for params, name in (({"desired_image": str(tmp_path / "not_an_image.png")}, "desired_image"),
                         ({"transport": "carrier_pigeon"}, "transport")):
        proc = ros.spawn("annvs-features", params)
        assert proc.wait(timeout=30) == 2
        assert name in proc.log.read_text()
