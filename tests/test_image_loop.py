"""The loop on images: annvs-camera's images -> annvs-features -> annvs-controller, real
processes over DDS; a target occluded for a second, and a bag's images replayed into
annvs-features."""

import json
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from test_camera_node import SCENE, _pose_publisher
from test_run_all import run_all

from annvs_bag.bagfile import BagReader
from annvs_msgs_py import convert, topics
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.status import StatusCode
from annvs_rclpy import launch

FRAME_S = 0.02


def _statuses(msgs: list) -> list[tuple[float, StatusCode, dict]]:
    out = []
    for m in msgs:
        s = convert.from_status(m)
        out.append((convert.from_stamp(m.header.stamp), s.code, s.values))
    return out


def test_a_target_occluded_for_a_second_holds_the_arm_and_the_servo_resumes(ros, tmp_path):
    """The AprilTag roof (issue 39) through the nodes: the camera renders the tags,
    annvs-features finds their corners, the controller servos on them; hidden for a second,
    every frame holds, then the tags are found again (the whole image searched) and the servo
    converges. (The box's dots through the nodes: the replay test below.)"""
    status = ros.collect(DiagnosticArray, topics.SERVO_STATUS)
    proc = run_all(ros, tmp_path / "run", "--features", "image", "--target", "apriltag",
                   "--max-time", "60", "--no-record")

    def servoing() -> bool:  # a second of servoing: the arm well under way
        moving = [t for t, code, _ in _statuses(status) if code == StatusCode.SERVOING]
        return len(moving) > 50

    assert ros.spin_until(servoing, timeout=120), proc.stdout.read() if proc.poll() else ""
    t_now = _statuses(status)[-1][0]
    t0, t1 = t_now + 0.3, t_now + 1.3
    [ok] = ros.set_params("/annvs_camera", occlusion=[t0, t1])
    assert ok.successful, ok.reason
    ros.spin_until(lambda: proc.poll() is not None, timeout=180)  # the statuses come in
    output, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["converged"] and summary["final_error_px"] < 0.5, summary

    seen = _statuses(status)
    during = [(t, code) for t, code, _ in seen if t0 <= t < t1]
    # every frame from the first occluded one holds: no command comes from an occluded frame
    # (at real time on 2 loaded cores images drop: the first frame served may come 3-4 later)
    assert during and during[0][0] < t0 + 10 * FRAME_S, (t0, during[:3])
    assert all(code == StatusCode.NOT_VISIBLE for _, code in during), during
    assert len(during) > 10  # frames kept coming, each held
    after = [(t, code) for t, code, _ in seen if t >= t1]
    resumed = next(t for t, code in after if code == StatusCode.SERVOING)
    assert resumed < t1 + 0.2  # a few frames to see the target again
    assert any(code == StatusCode.CONVERGED for _, code in after)  # after the occlusion


def test_features_replayed_from_a_bag_are_those_published_at_record_time(ros, tmp_path):
    bag = tmp_path / "bag"
    small = {"imagesize": [640, 480], "pp": [320.0, 240.0]}  # 0.3 MB images
    camera = ros.spawn("annvs-camera", {"feature_source": "image", **small,
                                        "distortion": [-0.2, 0.05, 0.001, -0.001, 0.0]})
    features = ros.spawn("annvs-features", {})
    recorder = ros.spawn("annvs-record", {
        "output": str(bag),
        "include": "^/(clock|camera/(image_raw|camera_info|features))$"})
    state = _pose_publisher(ros, sim_time=True)
    far = SCENE.desired_camera_pose(0.0) @ pose_from_xyz_rpy([0.02, -0.01, -0.25, 0.05, -0.03,
                                                              0.1])  # all 8 in 640 x 480
    recorded = ros.collect(PolygonStamped, topics.FEATURES)

    def move():  # the camera sways: each image differs from the last
        if state.get("done"):
            return
        t = state["t"]
        T = far @ pose_from_xyz_rpy([0.02 * math.sin(3 * t), 0.0, 0.0, 0.0, 0.0,
                                      0.05 * math.sin(2 * t)])
        state["pose"] = convert.to_pose_stamped(T, topics.WORLD_FRAME)

    ros.node.create_timer(0.01, move)
    assert ros.spin_until(lambda: len(recorded) >= 60, timeout=60), \
        features.log.read_text() + camera.log.read_text()
    for p in (camera, features):
        launch.stop(p)
    assert launch.stop(recorder) == 0
    state["pose"], state["done"] = None, True  # no more poses: the camera is gone anyway

    msgs = {}
    for m in BagReader(bag).messages():
        msgs.setdefault(m.topic, []).append(m)
    assert {"/camera/image_raw", "/camera/camera_info", "/camera/features"} <= set(msgs)
    at_record = {}
    for m in msgs["/camera/features"]:
        f, stamp = convert.features_from_cdr(m.data, 8)
        at_record[round(stamp, 6)] = f

    replayed = []
    fresh = ros.spawn("annvs-features", {})
    box = ros.collect(PolygonStamped, topics.FEATURES)
    play = ros.spawn("annvs-replay", args=[
        str(bag), "--topics", "^/(clock|camera/(image_raw|camera_info))$",
        "--ros-args", "-p", "wait_subscribers:=true"])
    assert play.wait(120) == 0, play.log.read_text()
    ros.spin_for(1.0)
    launch.stop(fresh)
    for msg in box:
        stamp = round(convert.from_stamp(msg.header.stamp), 6)
        if stamp in at_record:
            replayed.append((convert.from_features(msg, 8), at_record[stamp]))
    assert len(replayed) >= 30, (len(box), len(at_record))
    for got, want in replayed:
        assert got.visible.all() and want.visible.all()
        np.testing.assert_allclose(got.uv, want.uv, atol=1e-3)
        np.testing.assert_allclose(got.depth, want.depth, atol=1e-4)
