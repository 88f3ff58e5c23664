"""Round trips and rejections of the annvs_msgs_py conversions."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_msgs_py import convert
from annvs_msgs_py.features import Features
from annvs_msgs_py.topics import JOINT_NAMES


def test_joint_state_round_trip_any_order():
    q = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    msg = convert.to_joint_state(position=q, velocity=2 * q, effort=3 * q, stamp=12.25)
    order = [5, 0, 3, 1, 4, 2]  # shuffle the joints: conversions go by name
    msg.name = [msg.name[i] for i in order]
    msg.position = [msg.position[i] for i in order]
    msg.velocity = [msg.velocity[i] for i in order]
    np.testing.assert_array_equal(convert.from_joint_state(msg), q)
    np.testing.assert_array_equal(convert.from_joint_state(msg, "velocity"), 2 * q)
    assert convert.from_stamp(msg.header.stamp) == 12.25


@pytest.mark.parametrize(
    ("names", "position", "match"),
    [
        (list(JOINT_NAMES), [0.0] * 5, "5 values for 6 names"),
        (list(JOINT_NAMES[:5]) + ["elbow"], [0.0] * 6, "unknown joints"),
        (list(JOINT_NAMES[:5]), [0.0] * 5, "missing joints"),
        (list(JOINT_NAMES), [0.0] * 5 + [float("nan")], "non-finite"),
        (list(JOINT_NAMES), [0.0] * 5 + [float("inf")], "non-finite"),
        (list(JOINT_NAMES[:5]) + ["joint1"], [0.0] * 6, "duplicate"),
    ],
)
def test_joint_state_rejects_bad_input(names, position, match):
    msg = convert.to_joint_state(position=[0.0] * 6)
    msg.name, msg.position = names, position
    with pytest.raises(ValueError, match=match):
        convert.from_joint_state(msg)


def test_joint_state_empty_field_is_reported():
    msg = convert.to_joint_state(position=[0.0] * 6)
    with pytest.raises(ValueError, match="velocity: 0 values"):
        convert.from_joint_state(msg, "velocity")


def test_pose_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(20):
        pin.seed(int(rng.integers(1 << 30)))
        T = pin.SE3.Random().homogeneous
        out = convert.from_pose_stamped(convert.to_pose_stamped(T, "world", 1.5))
        np.testing.assert_allclose(out, T, atol=1e-12)


def test_pose_rejects_nan_and_bad_quaternion():
    msg = convert.to_pose_stamped(np.eye(4), "world")
    msg.pose.orientation.w = 2.0
    with pytest.raises(ValueError, match="quaternion norm"):
        convert.from_pose_stamped(msg)
    msg.pose.orientation.w = 1.0
    msg.pose.position.x = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_pose_stamped(msg)
    with pytest.raises(ValueError, match="4x4"):
        convert.to_pose_stamped(np.eye(3), "world")


def test_features_round_trip_and_visibility_encoding():
    uv = np.array([[100.0, 900.5, 1200.0, 0.0], [250.25, 10.0, 500.0, 0.0]])
    depth = np.array([0.5, 0.75, 0.6, -0.2])
    visible = np.array([True, True, False, False])
    msg = convert.to_features(Features(uv, depth, visible), "camera_optical", 3.0)
    back = convert.from_polygon(msg, n=4)
    uv2, d2, vis2 = convert.from_features(msg, n=4)
    np.testing.assert_allclose(uv2[:, :3], uv[:, :3], atol=1e-4)  # float32 on the wire
    np.testing.assert_array_equal(vis2, visible)
    np.testing.assert_allclose(d2[:3], depth[:3], rtol=1e-6)
    assert back[3].tolist() == [0.0, 0.0, 0.0]  # behind the camera
    assert back[2].tolist() == pytest.approx([1200.0, 500.0, -0.6])  # in front, outside


def test_features_reject_wrong_count_and_nan():
    msg = convert.to_polygon(np.ones((8, 3)), "camera_optical")
    with pytest.raises(ValueError, match="8 points, expected 4"):
        convert.from_features(msg, n=4)
    with pytest.raises(ValueError, match="non-finite"):
        convert.to_polygon(np.full((8, 3), np.nan), "camera_optical")
    msg.polygon.points[2].x = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_features(msg)


def test_multiarray_round_trip_and_layout_check():
    F = np.arange(9.0).reshape(3, 3)
    msg = convert.to_multiarray(F, ["rows", "cols"])
    assert [d.stride for d in msg.layout.dim] == [9, 3]
    np.testing.assert_array_equal(convert.from_multiarray(msg, (3, 3)), F)
    with pytest.raises(ValueError, match="expected"):
        convert.from_multiarray(msg, (9,))
    msg.data = msg.data[:8]
    with pytest.raises(ValueError, match="8 values"):
        convert.from_multiarray(msg)


def test_camera_info_round_trip():
    K = np.array([[800.0, 0, 500], [0, 800.0, 500], [0, 0, 1]])
    K2, size = convert.from_camera_info(convert.to_camera_info(K, (1000, 1000), "camera_optical"))
    np.testing.assert_array_equal(K2, K)
    assert size == (1000, 1000)
    msg = convert.to_camera_info(K, (0, 1000), "camera_optical")
    with pytest.raises(ValueError, match="not usable"):
        convert.from_camera_info(msg)


def test_stamp_round_trip():
    for t in (0.0, 1.999999999, 1234.5):
        assert abs(convert.from_stamp(convert.to_stamp(t)) - t) < 1e-9


def test_status_round_trip_carries_the_code_and_numbers():
    from annvs_msgs_py.status import Status, StatusCode

    s = Status(StatusCode.NOT_VISIBLE, "points [3] not visible",
               {"law": "jacobian", "error_px": 1.5, "iteration": 7})
    msg = convert.to_status(s, "annvs_controller", "puma560", 2.5)
    assert msg.status[0].message == "holding: points [3] not visible"
    assert msg.status[0].level == msg.status[0].WARN
    back = convert.from_status(msg)
    assert back.code == StatusCode.NOT_VISIBLE and back.holding
    assert back.reason == s.reason and back.value("error_px") == 1.5
    assert back.values["law"] == "jacobian" and back.value("iteration") == 7
    ok = convert.from_status(convert.to_status(Status(StatusCode.CONVERGED), "c", "p", 0.0))
    assert ok.code == StatusCode.CONVERGED and not ok.holding and ok.reason == ""
    msg.status[0].values = [kv for kv in msg.status[0].values if kv.key != "code"]
    with pytest.raises(ValueError, match="no valid servo status code"):
        convert.from_status(msg)


def test_every_status_code_is_its_own_member_and_waiting_decodes_as_before():
    """No alias: each member its own value (WAITING was an alias of the threshold HOLDING,
    absent from ``list(StatusCode)``); WAITING stays 10, so a status recorded before decodes
    the same; HOLDING is the threshold, not a member."""
    from annvs_msgs_py.status import HOLDING, TEXT, Status, StatusCode

    members = StatusCode.__members__
    assert len(members) == len({m.value for m in members.values()}) == len(list(StatusCode))
    assert "HOLDING" not in members and set(TEXT) == set(StatusCode)
    assert StatusCode.WAITING == 10 and StatusCode.WAITING.name == "WAITING"
    assert [c for c in StatusCode if Status(c).holding] == [c for c in StatusCode if c >= 10]
    assert HOLDING == 10 and not Status(StatusCode.TRACKING).holding
    waiting = convert.to_status(Status(StatusCode.WAITING, "waiting for camera_info"), "c",
                                "p", 0.0)
    assert [kv.value for kv in waiting.status[0].values if kv.key == "code"] == ["10"]
    assert convert.from_status(waiting).code.name == "WAITING"


def test_servo_state_holds_the_status_numbers():
    from annvs_msgs_py.status import Status, StatusCode

    msg = convert.to_servo_state(Status(StatusCode.TRACKING, "", {"error_px": 0.4, "iteration": 9,
                                                                  "servo_time_s": 2.5}))
    assert msg.layout.dim[0].label.split() == list(convert.SERVO_STATE)
    assert list(msg.data[:4]) == [2.0, 0.4, 9.0, 2.5] and np.isnan(msg.data[4])


def test_joint_trajectory_round_trip_any_order_and_rejects_bad_points():
    names = ("a", "b", "c")
    msg = convert.to_joint_trajectory(("c", "a", "b"), [3.0, 1.0, 2.0], [0.3, 0.1, 0.2], 0.04)
    assert msg.header.stamp.sec == msg.header.stamp.nanosec == 0  # "start now"
    P, V, t, stamp = convert.from_joint_trajectory(msg, names)
    np.testing.assert_array_equal(P, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(V, [[0.1, 0.2, 0.3]])
    assert t.tolist() == [0.04] and stamp == 0.0
    with pytest.raises(ValueError, match="joint_names"):
        convert.from_joint_trajectory(convert.to_joint_trajectory(("a", "b", "d"), [0] * 3,
                                                                  [0] * 3, 0.1), names)
    msg.points[0].positions = [1.0, float("nan"), 2.0]
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_joint_trajectory(msg, names)
    msg.points = []
    with pytest.raises(ValueError, match="no points"):
        convert.from_joint_trajectory(msg, names)
    with pytest.raises(ValueError, match="time_from_start"):
        convert.to_joint_trajectory(names, [0] * 3, [0] * 3, 0.0)


def test_forward_command_has_one_value_per_joint():
    msg = convert.to_forward_command([0.1, -0.2])
    assert list(msg.data) == [0.1, -0.2] and not msg.layout.dim
    np.testing.assert_array_equal(convert.from_forward_command(msg, 2), [0.1, -0.2])
    with pytest.raises(ValueError, match="3 joints"):
        convert.from_forward_command(msg, 3)
    msg.data = [0.1, float("inf")]
    with pytest.raises(ValueError, match="non-finite"):
        convert.from_forward_command(msg, 2)
