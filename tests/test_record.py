"""annvs-record against test publishers: nothing lost, readable by rosbags, survives SIGKILL."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml
from geometry_msgs.msg import Point32, PolygonStamped
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from annvs_bag.bagfile import BagReader, counts, reindex
from annvs_bag.record import match_qos, qos_dict
from annvs_msgs_py import qos, schemas
from annvs_rclpy import launch

N = 300
NAMES = [f"joint{i}" for i in range(1, 7)]
QUIET = "^/(rosout|parameter_events)$"


def joint_state(i: int) -> JointState:
    msg = JointState(name=NAMES, position=[i * 1e-3] * 6, velocity=[float(i)] * 6,
                     effort=[-float(i)] * 6)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 5000
    return msg


def features(i: int) -> PolygonStamped:
    msg = PolygonStamped()
    msg.header.stamp.sec = 100 + i
    msg.header.frame_id = "camera_optical"
    msg.polygon.points = [Point32(x=float(i + k), y=float(k), z=1.5) for k in range(8)]
    return msg


def wait_matched(ros, pubs, timeout=15.0) -> None:
    assert ros.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout), (
        "recorder did not subscribe"
    )


def stop(proc) -> str:
    assert launch.stop(proc) == 0
    return proc.log.read_text()


def read_rosbags(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def test_records_every_message_of_every_topic_including_late_and_latched(ros, tmp_path):
    latched = ros.node.create_publisher(String, "/robot_description", qos.LATCHED)
    latched.publish(String(data="<robot name='puma560'/>"))
    bag = tmp_path / "bag"
    rec = ros.spawn("annvs-record", {"output": str(bag), "exclude": QUIET})
    js = ros.node.create_publisher(JointState, "/joint_states", qos.STREAM)
    ft = ros.node.create_publisher(PolygonStamped, "/camera/features", qos.STREAM)
    ck = ros.node.create_publisher(Clock, "/clock", qos.STREAM)
    wait_matched(ros, [js, ft, ck, latched])
    for i in range(N):
        js.publish(joint_state(i))
        ft.publish(features(i))
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        ck.publish(c)
        time.sleep(0.002)
    late = ros.node.create_publisher(Float64MultiArray, "/late/topic", qos.STREAM)
    wait_matched(ros, [late])
    for i in range(50):
        late.publish(Float64MultiArray(data=[float(i), 2.0 * i]))
    ros.spin_for(0.5)
    log = stop(rec)

    got = read_rosbags(bag)
    assert {t: len(v) for t, v in got.items()} == {
        "/robot_description": 1, "/joint_states": N, "/camera/features": N, "/clock": N,
        "/late/topic": 50,
    }
    assert got["/robot_description"][0].data == "<robot name='puma560'/>"
    assert [m.velocity.tolist() for m in got["/joint_states"]] == [[float(i)] * 6 for i in range(N)]
    assert [m.effort[0] for m in got["/joint_states"]] == [-float(i) for i in range(N)]
    assert [list(m.name) for m in got["/joint_states"][:1]] == [NAMES]
    assert [m.polygon.points[3].x for m in got["/camera/features"]] == [i + 3.0 for i in range(N)]
    assert [m.clock.nanosec for m in got["/clock"][:3]] == [0, 1_000_000, 2_000_000]
    assert [m.data.tolist() for m in got["/late/topic"]] == [[i, 2.0 * i] for i in range(50)]
    assert f"/joint_states: {N}" in log and "/late/topic: 50" in log


def test_bag_is_written_as_rosbag2_does(ros, tmp_path):
    bag = tmp_path / "bag"
    rec = ros.spawn("annvs-record", {"output": str(bag), "include": "^/joint_states$"})
    js = ros.node.create_publisher(JointState, "/joint_states", qos.STREAM)
    other = ros.node.create_publisher(String, "/not/included", qos.STREAM)
    wait_matched(ros, [js])
    for i in range(20):
        js.publish(joint_state(i))
        other.publish(String(data="x"))
    ros.spin_for(0.3)
    stop(rec)

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"], meta["message_count"]) == (9, "mcap", 20)
    [topic] = meta["topics_with_message_count"]
    assert topic["message_count"] == 20
    tm = topic["topic_metadata"]
    assert (tm["name"], tm["type"], tm["serialization_format"]) == (
        "/joint_states", "sensor_msgs/msg/JointState", "cdr")
    assert tm["type_description_hash"] == schemas.type_hash("sensor_msgs/msg/JointState")
    assert tm["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert meta["relative_file_paths"] == ["bag_0.mcap"]
    assert counts(bag) == {"/joint_states": 20}
    with open(bag / "bag_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        [schema] = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("sensor_msgs/msg/JointState", "ros2msg")
        assert schema.data.decode() == schemas.message_definition("sensor_msgs/msg/JointState")
        [channel] = summary.channels.values()
        assert channel.message_encoding == "cdr"
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert summary.chunk_indexes and all(c.compression == "lz4" for c in summary.chunk_indexes)
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert yaml.safe_load(records["rosbag2"]["serialized_metadata"])["message_count"] == 20
        times = [(m.publish_time, m.log_time) for _, _, m in reader.iter_messages()]
    # publish_time = header stamp, log_time = receive time (wall clock, after the stamp here)
    assert [p for p, _ in times] == [(100 + i) * 10**9 + 5000 for i in range(20)]
    assert all(abs(lt - time.time_ns()) < 60e9 for _, lt in times)


def test_sigkill_leaves_the_bag_readable_up_to_the_last_chunk(ros, tmp_path):
    bag = tmp_path / "bag"
    rec = ros.spawn("annvs-record", {"output": str(bag), "exclude": QUIET, "flush_period": 0.2})
    js = ros.node.create_publisher(JointState, "/joint_states", qos.STREAM)
    wait_matched(ros, [js])
    for i in range(N):
        js.publish(joint_state(i))
        time.sleep(0.002)
    ros.spin_for(1.0)  # > flush_period: everything sent is in complete chunks
    rec.send_signal(signal.SIGKILL)
    rec.wait(5)

    reader = BagReader(bag)
    stamps = [m.publish_time for m in reader.messages()]
    assert reader.truncated
    assert stamps == [(100 + i) * 10**9 + 5000 for i in range(N)]
    info = subprocess.run([Path(sys.executable).with_name("annvs-bag-info"), str(bag)],
                          capture_output=True, text=True, timeout=30)
    assert info.returncode == 0 and "TRUNCATED" in info.stdout and f"Count: {N}" in info.stdout
    assert reindex(bag, tmp_path / "fixed") == {"/joint_states": N}
    assert len(read_rosbags(tmp_path / "fixed")["/joint_states"]) == N


def test_bad_parameters_fail_at_start_naming_the_parameter(ros, tmp_path):
    for params, name in (({"queue_depth": 0}, "queue_depth"), ({"exclude": "(["}, "exclude"),
                         ({"compression": "zip"}, "compression")):
        proc = ros.spawn("annvs-record", {"output": str(tmp_path / name), **params})
        assert proc.wait(30) == 2
        assert f"parameter '{name}'" in proc.log.read_text()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    proc = ros.spawn("annvs-record", {"output": str(tmp_path / "full")})
    assert proc.wait(30) == 2
    assert "parameter 'output'" in proc.log.read_text()


def test_subscription_qos_matches_every_publisher():
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    both = match_qos([qos.LATCHED, qos.STREAM], 1000)
    assert (both.reliability, both.durability, both.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1000)
    latched = match_qos([qos.LATCHED], 10)
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert match_qos([qos.STREAM, best_effort], 10).reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos_dict(qos.LATCHED) == {
        "history": "keep_last", "depth": 1, "reliability": "reliable",
        "durability": "transient_local", "deadline": {"sec": 0, "nsec": 0},
        "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False,
    }
