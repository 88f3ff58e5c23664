"""annvs-replay: record -> replay -> record gives the same messages; filter, offset, loop, clock."""

from __future__ import annotations

import time

from geometry_msgs.msg import Point32, PolygonStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from annvs_bag.bagfile import BagReader
from annvs_msgs_py import qos
from annvs_rclpy import launch

NAMES = [f"joint{i}" for i in range(1, 7)]
QUIET = "^/(rosout|parameter_events)$"
N = 200


def record_live(ros, bag) -> None:
    """A bag of /joint_states, /camera/features (both N, 5 ms apart) and a latched String."""
    latched = ros.node.create_publisher(String, "/robot_description", qos.LATCHED)
    latched.publish(String(data="<robot/>"))
    rec = ros.spawn("annvs-record", {"output": str(bag), "exclude": QUIET})
    js = ros.node.create_publisher(JointState, "/joint_states", qos.STREAM)
    ft = ros.node.create_publisher(PolygonStamped, "/camera/features", qos.STREAM)
    assert ros.spin_until(lambda: js.get_subscription_count() and ft.get_subscription_count()
                          and latched.get_subscription_count(), 15)
    for i in range(N):
        msg = JointState(name=NAMES, position=[float(i)] * 6, velocity=[1.0] * 6,
                         effort=[0.0] * 6)
        msg.header.stamp.sec = i
        js.publish(msg)
        poly = PolygonStamped()
        poly.header.stamp.sec = i
        poly.polygon.points = [Point32(x=float(i), y=float(k), z=1.0) for k in range(8)]
        ft.publish(poly)
        time.sleep(0.005)
    ros.spin_for(0.3)
    assert launch.stop(rec) == 0
    ros.node.destroy_publisher(js)
    ros.node.destroy_publisher(ft)
    ros.node.destroy_publisher(latched)


def by_topic(bag) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in BagReader(bag).messages():
        out.setdefault(m.topic, []).append(m)
    return out


def test_record_replay_record_gives_the_same_messages_at_the_rate_factor(ros, tmp_path):
    record_live(ros, tmp_path / "a")
    rec = ros.spawn("annvs-record", {"output": str(tmp_path / "b"), "exclude": QUIET})
    play = ros.spawn("annvs-replay", args=[
        str(tmp_path / "a"), "--rate", "2",
        "--ros-args", "-p", "wait_subscribers:=true", "-p", "clock_rate:=0.0",
    ])
    assert play.wait(30) == 0, play.log.read_text()
    ros.spin_for(0.5)
    assert launch.stop(rec) == 0

    a, b = by_topic(tmp_path / "a"), by_topic(tmp_path / "b")
    assert set(a) == set(b) == {"/joint_states", "/camera/features", "/robot_description"}
    for topic in a:
        assert [m.data for m in b[topic]] == [m.data for m in a[topic]], topic
        if topic != "/robot_description":  # stamped: publish_time is the header stamp
            assert [m.publish_time for m in b[topic]] == [m.publish_time for m in a[topic]]
    span_a = a["/joint_states"][-1].log_time - a["/joint_states"][0].log_time
    span_b = b["/joint_states"][-1].log_time - b["/joint_states"][0].log_time
    assert 0.3 < span_b / span_a < 0.8  # rate 2: about half the original span


def test_replay_filters_topics_starts_at_offset_loops_and_makes_clock(ros, tmp_path):
    """Offset skips the stream's first half but not the latched state; loop wraps around."""
    record_live(ros, tmp_path / "a")
    bag = by_topic(tmp_path / "a")
    a = bag["/joint_states"]
    start = min(bag[t][0].log_time for t in ("/joint_states", "/robot_description"))
    offset = (a[N // 2].log_time - start) / 1e9  # into the bag: from its first replayed message
    expected = [m.data for m in a if m.log_time >= start + int(offset * 1e9)]
    got = ros.collect(JointState, "/joint_states")
    features = ros.collect(PolygonStamped, "/camera/features")
    clock = ros.collect(Clock, "/clock")
    robot = ros.collect(String, "/robot_description", qos.LATCHED)
    play = ros.spawn("annvs-replay", {
        "bag": str(tmp_path / "a"), "wait_subscribers": True, "rate": 4.0,
        "topics": "^/(joint_states|robot_description)$", "start_offset": offset, "loop": True,
    })
    assert ros.spin_until(lambda: len(got) >= 2 * len(expected) + 5, 30), play.log.read_text()
    assert play.poll() is None  # still looping
    launch.stop(play)
    sent = [float(m.position[0]) for m in got]
    want = [float(i) for i in range(N) if a[i].data in expected]
    k = want.index(sent[0])  # discovery may miss the first few: then an unbroken cycle
    assert sent == (want * 10)[k : k + len(sent)]
    assert features == []
    assert robot and robot[0].data == "<robot/>"  # latched, before the offset: still sent
    bag_times = [m.log_time for m in a]
    assert len(clock) > 10
    ns = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    assert all(start + int(offset * 1e9) - 1 <= t <= max(bag_times) + 10**9 for t in ns)


def test_replay_of_a_missing_bag_fails_naming_the_parameter(ros, tmp_path):
    play = ros.spawn("annvs-replay", {"bag": str(tmp_path / "nothing")})
    assert play.wait(30) == 2
    log = play.log.read_text()
    assert "parameter 'bag'" in log and "no such bag" in log and "Traceback" not in log
