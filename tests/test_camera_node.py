"""The annvs-camera node in its own process, over DDS: what it publishes for a pose it is sent."""

import math

import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float64MultiArray

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.defaults import DESIRED_POSE, TARGET_POSE
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion

SCENE = Scene(motion=TargetMotion(pose_from_xyz_rpy(TARGET_POSE)),
              desired_pose=pose_from_xyz_rpy(DESIRED_POSE))
POSE = SCENE.desired_camera_pose(0.0) @ pose_from_xyz_rpy([0.03, -0.02, -0.05, 0.1, -0.05, 0.15])


def _pose_publisher(ros, sim_time: bool, period: float = 0.01):
    """Publish /camera/pose (and /clock in sim time) every ``period`` s; returns a dict whose
    'pose' entry is the next PoseStamped to send (None: send nothing)."""
    pub_pose = ros.node.create_publisher(PoseStamped, topics.CAMERA_POSE, qos.STREAM)
    pub_clock = ros.node.create_publisher(Clock, topics.CLOCK, qos.STREAM)
    state = {"pose": convert.to_pose_stamped(POSE, topics.WORLD_FRAME), "t": 0.0}

    def tick():
        state["t"] += period
        t = state["t"] if sim_time else ros.node.get_clock().now().nanoseconds * 1e-9
        if sim_time:
            pub_clock.publish(Clock(clock=convert.to_stamp(t)))
        if state["pose"] is not None:
            state["pose"].header.stamp = convert.to_stamp(t)
            pub_pose.publish(state["pose"])

    ros.node.create_timer(period, tick)
    return state


def test_publishes_the_projection_of_the_pose_it_receives(ros):
    features = ros.collect(PolygonStamped, topics.FEATURES)
    desired = ros.collect(PolygonStamped, topics.FEATURES_DESIRED, qos.LATCHED)
    epipoles = ros.collect(PolygonStamped, topics.EPIPOLES)
    fundamental = ros.collect(Float64MultiArray, topics.FUNDAMENTAL)
    info = ros.collect(CameraInfo, topics.CAMERA_INFO)
    target = ros.collect(PoseStamped, topics.TARGET_POSE)
    images = ros.collect(Image, topics.IMAGE_RAW, qos.IMAGE)
    ros.spawn("annvs-camera", {"image_rate": 10.0})  # sim time by default: /clock from here
    state = _pose_publisher(ros, sim_time=True)
    assert ros.spin_until(lambda: len(features) >= 40 and desired and images and target,
                          timeout=30), \
        ros.procs[0].log.read_text()

    f = SCENE.project(POSE, 0.0)
    expected = convert.join_features(f)
    assert f.visible.all()
    for msg in features[-10:]:
        np.testing.assert_allclose(convert.from_polygon(msg, 8), expected, rtol=1e-6, atol=1e-4)
        assert msg.header.frame_id == topics.CAMERA_FRAME
    stamps = [convert.from_stamp(m.header.stamp) for m in features]
    assert 0 < stamps[-1] <= state["t"] + 1e-6  # sim time, not the wall clock
    assert np.all(np.diff(stamps) > 0), np.diff(stamps)  # each frame once
    # 50 Hz of sim time (the median: a starved process can miss a tick now and then)
    assert abs(np.median(np.diff(stamps)) - 0.02) < 0.002, np.diff(stamps)
    d = SCENE.desired_features()
    np.testing.assert_allclose(convert.from_polygon(desired[-1], 8), convert.join_features(d),
                               atol=1e-4)

    view = SCENE.epipolar(POSE, 0.0)
    np.testing.assert_allclose(convert.from_multiarray(fundamental[-1], (3, 3)), view.F,
                               atol=1e-9)
    e = np.array([[p.x, p.y, p.z] for p in epipoles[-1].polygon.points])
    np.testing.assert_allclose(e, [view.epipoles.e1, view.epipoles.e2], rtol=1e-6, atol=1e-3)
    K, size = convert.from_camera_info(info[-1])
    np.testing.assert_allclose(K, SCENE.camera.K)
    assert size == (1000, 1000)
    np.testing.assert_allclose(convert.from_pose_stamped(target[-1]), SCENE.target_pose(0.0),
                               atol=1e-9)
    img = np.frombuffer(bytes(images[-1].data), np.uint8).reshape(1000, 1000)
    assert images[-1].encoding == "mono8"
    np.testing.assert_array_equal(img, SCENE.render(POSE, 0.0))
    image_stamps = [convert.from_stamp(m.header.stamp) for m in images]
    assert np.all(np.diff(image_stamps) >= 0.1 - 1e-6), image_stamps  # 10 Hz beside 50 Hz


def test_malformed_or_stale_poses_give_no_features_and_the_node_lives_on(ros):
    features = ros.collect(PolygonStamped, topics.FEATURES)
    proc = ros.spawn("annvs-camera", {
        "use_sim_time": False, "feature_source": "detected", "focal_scale": 1.05,
        "image_rate": 0.0})
    state = _pose_publisher(ros, sim_time=False)
    bad = convert.to_pose_stamped(POSE, topics.WORLD_FRAME)
    bad.pose.position.x = math.nan
    state["pose"] = bad
    ros.spin_until(lambda: "rejected /camera/pose" in proc.log.read_text(), timeout=30)
    ros.spin_for(0.5)
    assert not features and proc.poll() is None
    assert "non-finite" in proc.log.read_text()
    state["pose"] = convert.to_pose_stamped(POSE, "map")  # a pose in an unknown frame
    assert ros.spin_until(lambda: "'map'" in proc.log.read_text(), timeout=5)
    assert not features

    state["pose"] = convert.to_pose_stamped(POSE, topics.WORLD_FRAME)
    assert ros.spin_until(lambda: len(features) >= 10, timeout=10)
    true_camera = SCENE.camera.miscalibrated(1.05)
    uv, _, visible = true_camera.project_point(SCENE.world_points(0.0), POSE)
    got, _, seen = convert.from_features(features[-1], 8)
    assert np.array_equal(seen, visible)
    assert np.max(np.abs(got - uv)) < 0.3  # detected in the image of the true camera

    state["pose"] = None  # the pose stream stops: features stop within pose_timeout
    ros.spin_for(0.3)
    n = len(features)
    ros.spin_for(0.5)
    assert len(features) == n
    assert "no usable camera pose" in proc.log.read_text()
    assert proc.poll() is None


def test_bad_parameter_fails_at_start_naming_it(ros):
    proc = ros.spawn("annvs-camera", {"feature_source": "psychic"})
    assert proc.wait(timeout=30) == 2
    assert "feature_source" in proc.log.read_text()
