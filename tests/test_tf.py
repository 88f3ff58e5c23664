"""TF from the Pinocchio model: the transforms, tf2_msgs on the wire, and in the bag."""

import gc
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from tf2_msgs.msg import TFMessage

from annvs_bag.scene3d import Scene, plot_scene
from annvs_msgs_py import convert, schemas, topics
from annvs_msgs_py.tf import STATIC, from_transform_stamped, to_tf_cdr, to_tf_message
from annvs_rclpy import launch
from annvs_sim.frames import joint_transforms, link_frames, static_transforms
from annvs_sim.puma560 import Puma560

MOUNT = [0.01, -0.02, 0.05, 0.1, -0.2, 0.3]
LINK_FRAMES = link_frames(Puma560().model)[1:]  # link1 ... link6
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def chain(transforms: dict[str, tuple[str, np.ndarray]], child: str, root: str) -> np.ndarray:
    """Pose of ``child`` in ``root`` from child -> (parent, T) entries."""
    T = np.eye(4)
    while child != root:
        parent, M = transforms[child]
        T, child = M @ T, parent
    return T


def mount() -> np.ndarray:
    return pin.SE3(pin.rpy.rpyToMatrix(*MOUNT[3:]), np.array(MOUNT[:3])).homogeneous


@pytest.mark.parametrize("seed", range(5))
def test_chained_transforms_are_the_forward_kinematics(seed):
    robot = Puma560(camera_mount=mount())
    lo, hi = robot.qlim
    q = np.random.default_rng(seed).uniform(lo, hi)
    tree = {c: (p, T) for p, c, T in joint_transforms(robot, q) + static_transforms(robot)}
    for name in (*LINK_FRAMES, topics.FLANGE_FRAME, topics.CAMERA_FRAME):
        np.testing.assert_allclose(chain(tree, name, topics.WORLD_FRAME), robot.fkine(q, name),
                                   atol=1e-12)
    msg = to_tf_message(joint_transforms(robot, q), 1.5)
    assert [t.child_frame_id for t in msg.transforms] == list(LINK_FRAMES)
    for t, (_, _, T) in zip(msg.transforms, joint_transforms(robot, q), strict=True):
        np.testing.assert_allclose(from_transform_stamped(t), T, atol=1e-12)


def test_hand_serialized_tf_is_what_rclpy_serializes():
    robot = Puma560(camera_mount=mount())
    q = np.random.default_rng(7).uniform(*robot.qlim)
    for transforms in (joint_transforms(robot, q), static_transforms(robot), []):
        raw = to_tf_cdr(transforms, 1234.5678)
        expected = to_tf_message(transforms, 1234.5678)
        assert len(raw) == len(serialize_message(expected))  # rclpy's padding bytes are garbage
        assert deserialize_message(raw, TFMessage) == expected
    with pytest.raises(ValueError, match="world -> target"):
        to_tf_cdr([("world", "target", np.full((4, 4), np.nan))], 0.0)


def test_tf2_msgs_is_jazzys():
    assert schemas.type_hash("tf2_msgs/msg/TFMessage") == JAZZY_TFMESSAGE_HASH
    assert "geometry_msgs/TransformStamped[] transforms" in schemas.msg_text(
        "tf2_msgs/msg/TFMessage")


def test_sim_and_camera_publish_tf_that_a_subscriber_and_the_bag_receive(ros, tmp_path):
    tf = ros.collect(TFMessage, topics.TF)
    poses, targets = ros.collect(PoseStamped, topics.CAMERA_POSE), ros.collect(
        PoseStamped, topics.TARGET_POSE)
    bag = tmp_path / "bag"
    ros.spawn("annvs-record", {"output": str(bag), "exclude": "^/camera/image_raw$"})
    ros.spawn("annvs-sim", {"camera_mount": MOUNT})
    ros.spawn("annvs-camera", {"image_rate": 0.0})
    def stamps() -> dict[float, set]:
        out: dict[float, set] = {}
        for msg in tf:
            for t in msg.transforms:
                out.setdefault(convert.from_stamp(t.header.stamp), set()).add(t.child_frame_id)
        return out

    def matched() -> bool:  # a camera pose and a target pose whose TF arrived too (best effort)
        have = stamps()
        return any(LINK_FRAMES[-1] in have.get(convert.from_stamp(p.header.stamp), ())
                   for p in poses) and any(
            topics.TARGET_FRAME in have.get(convert.from_stamp(p.header.stamp), ())
            for p in targets)

    assert ros.spin_until(lambda: len(targets) > 20 and len(tf) > 100 and matched(),
                          timeout=60), ros.procs[1].log.read_text()
    static = ros.collect(TFMessage, topics.TF_STATIC, STATIC)  # a late joiner gets it
    assert ros.spin_until(lambda: static, timeout=10)

    tree = {t.child_frame_id: (t.header.frame_id, from_transform_stamped(t))
            for t in static[0].transforms}
    assert set(tree) == {topics.FLANGE_FRAME, topics.CAMERA_FRAME}
    by_stamp: dict[float, dict] = {}
    for msg in tf:
        for t in msg.transforms:
            by_stamp.setdefault(convert.from_stamp(t.header.stamp), {})[t.child_frame_id] = (
                t.header.frame_id, from_transform_stamped(t))
    pose = next(p for p in reversed(poses) if convert.from_stamp(p.header.stamp) in by_stamp
                and LINK_FRAMES[-1] in by_stamp[convert.from_stamp(p.header.stamp)])
    links = by_stamp[convert.from_stamp(pose.header.stamp)]
    np.testing.assert_allclose(chain({**tree, **links}, topics.CAMERA_FRAME, topics.WORLD_FRAME),
                               convert.from_pose_stamped(pose), atol=1e-6)
    target = next(p for p in reversed(targets)  # one whose TF arrived too
                  if topics.TARGET_FRAME in by_stamp.get(convert.from_stamp(p.header.stamp), {}))
    got = by_stamp[convert.from_stamp(target.header.stamp)][topics.TARGET_FRAME]
    assert got[0] == topics.WORLD_FRAME
    np.testing.assert_allclose(got[1], convert.from_pose_stamped(target), atol=1e-6)

    # the recorder (and this node) subscribe to /tf_static, and the recorder has discovered the
    # camera (on a loaded machine its discovery of a new process can lag this node's by seconds;
    # /tf it subscribed from the sim's publisher); then SIGINT finishes the bag
    assert ros.spin_until(lambda: ros.node.count_subscribers(topics.TF_STATIC) >= 2, timeout=10)
    line, log = f"recording {topics.resolve(topics.TARGET_POSE)} ", ros.procs[0].log
    assert ros.spin_until(lambda: line in log.read_text(), 30), log.read_text()
    ros.spin_for(0.5)
    assert launch.stop(ros.procs[0]) == 0
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns[topics.TF].msgtype == conns[topics.TF_STATIC].msgtype == \
            "tf2_msgs/msg/TFMessage"
        frames = set()
        for c, _, raw in reader.messages([conns[topics.TF], conns[topics.TF_STATIC]]):
            frames |= {t.child_frame_id for t in reader.deserialize(raw, c.msgtype).transforms}
    assert frames == {*LINK_FRAMES, topics.FLANGE_FRAME, topics.CAMERA_FRAME, topics.TARGET_FRAME}

    # annvs-plot's 3-D scene draws the arm from the bag's TF: its tip is the camera
    scene = Scene(bag)
    S = scene.skeleton(scene.arms[-1])  # world, link1 ... link6, flange, camera_optical
    assert S.shape == (3, 9)
    np.testing.assert_allclose(S[:, -1], scene.camera[max(scene.camera)][:3, 3], atol=1e-3)
    assert plot_scene(bag, tmp_path) == tmp_path / "scene3d.png"


def test_packing_tf_keeps_no_memory():
    """pin.Quaternion(R) leaks 80 B a call (pin 4.1.0): at 600 transforms a second the sim's /tf
    grew 2.9 MB a minute. 60,000 transforms packed: well under 1 MB (3.7 MB with the leak)."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.array([0.1, 0.2, 0.3]))

    def rss() -> int:
        gc.collect()
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    for _ in range(2000):
        to_tf_cdr([("world", "target", T)], 1.0)
    before = rss()
    for _ in range(60_000):
        to_tf_cdr([("world", "target", T)], 1.0)
    assert rss() - before < 1_000_000
