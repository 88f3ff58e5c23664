"""Viewer topics: image markers, metric target points, /diagnostics."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import CameraInfo, PointCloud2
from visualization_msgs.msg import ImageMarker

from annvs_msgs_py import convert, topics
from annvs_msgs_py.poses import xyz_rpy
from annvs_msgs_py.viz import CURRENT, from_point_cloud, to_image_marker, to_point_cloud
from annvs_scenarios.scenarios import default_scenario


def test_point_cloud_round_trip_and_bad_shape():
    P = np.array([[0.1, -0.2, 0.3], [1.0, 2.0, 0.5]]).T
    msg = to_point_cloud(P, topics.CAMERA_FRAME, 2.0)
    assert (msg.width, msg.point_step, msg.header.frame_id) == (2, 12, topics.CAMERA_FRAME)
    np.testing.assert_allclose(from_point_cloud(msg), P, rtol=1e-6)
    with pytest.raises(ValueError, match="3xN"):
        to_point_cloud(P.T, topics.CAMERA_FRAME, 0.0)


def test_image_marker_holds_the_visible_points_only():
    uv = np.array([[10.0, 20.0, 30.0], [5.0, 6.0, 7.0]])
    m = to_image_marker(uv, np.array([True, False, True]), "features", CURRENT,
                        topics.CAMERA_FRAME, 1.0)
    assert m.type == ImageMarker.POINTS and m.ns == "features"
    assert [(p.x, p.y) for p in m.points] == [(10.0, 5.0), (30.0, 7.0)]


def test_camera_and_sim_publish_viewer_topics(ros):
    points, features = ros.collect(PointCloud2, topics.POINTS), ros.collect(
        PolygonStamped, topics.FEATURES)
    markers, info = ros.collect(ImageMarker, topics.IMAGE_MARKERS), ros.collect(
        CameraInfo, topics.CAMERA_INFO)
    diagnostics = ros.collect(DiagnosticArray, topics.DIAGNOSTICS)
    sc = default_scenario()
    ros.spawn("annvs-sim", {"initial_q": sc.q0.tolist()})
    ros.spawn("annvs-camera", {"image_rate": 10.0, "target_pose": xyz_rpy(sc.target_pose),
                               "desired_pose": xyz_rpy(sc.desired_pose)})
    names = lambda: {s.name for d in diagnostics for s in d.status}  # noqa: E731
    assert ros.spin_until(lambda: len(markers) >= 4 and len(points) > 10 and len(names()) == 2,
                          timeout=40), ros.procs[1].log.read_text()

    # the metric points, projected with the camera's K, are the published features
    K, _ = convert.from_camera_info(info[-1])
    by_stamp = {convert.from_stamp(f.header.stamp): f for f in features}
    cloud = next(p for p in reversed(points) if convert.from_stamp(p.header.stamp) in by_stamp)
    P = from_point_cloud(cloud)
    assert cloud.header.frame_id == topics.CAMERA_FRAME and (P[2] > 0.3).all()
    uvz = convert.from_polygon(by_stamp[convert.from_stamp(cloud.header.stamp)], 8)
    uv = (K @ (P / P[2]))[:2]
    np.testing.assert_allclose(uv.T, uvz[:, :2], atol=1e-3)
    np.testing.assert_allclose(P[2], uvz[:, 2], rtol=1e-6)
    # markers: the current and the desired points, 8 each, in pixels
    assert {m.ns for m in markers} == {"features", "desired"}
    assert all(len(m.points) == 8 and m.header.frame_id == topics.CAMERA_FRAME for m in markers)
    # diagnostics from both nodes, once a second (OK, or WARN when this machine is too loaded
    # for 1x real time or the camera dropped frames: the values say which)
    assert names() == {"annvs_sim", "annvs_camera"}
    ros.spin_until(lambda: sum(s.name == "annvs_sim" for d in diagnostics for s in d.status) >= 2,
                   timeout=5)
    values = {}
    for d in diagnostics:
        for st in d.status:
            assert st.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
            assert (st.level == DiagnosticStatus.OK) == (st.message == "ok"), st
            values.setdefault(st.name, []).append({kv.key: kv.value for kv in st.values})
    sim_times = [float(v["sim_time_s"]) for v in values["annvs_sim"]]
    assert len(sim_times) >= 2 and sim_times[-1] - sim_times[-2] > 0.3  # ~1 s apart
    assert 0.3 < float(values["annvs_sim"][-1]["real_time_factor"]) < 1.5
    assert int(values["annvs_camera"][-1]["frames"]) > 10  # 50 Hz
    assert float(values["annvs_camera"][-1]["image_rate_hz"]) == 10.0
