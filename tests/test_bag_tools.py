"""annvs-bag-info and annvs-plot on good bags; info, replay and plot on broken ones."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PolygonStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from annvs_bag.bagfile import BagWriter
from annvs_bag.info import describe
from annvs_bag.plot import error_series, load
from annvs_msgs_py import qos, schemas, topics
from annvs_rclpy import launch

STEPS = 60
POLY = "geometry_msgs/msg/PolygonStamped"


def script(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def polygon(points, stamp: float) -> PolygonStamped:
    msg = PolygonStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(stamp % 1 * 1e9)
    msg.header.frame_id = topics.CAMERA_FRAME
    msg.polygon.points = [Point32(x=float(u), y=float(v), z=float(z)) for u, v, z in points]
    return msg


def write_features_bag(path: Path, n: int, chunk_size: int = 1 << 20) -> None:
    """A bag of ``n`` feature messages at 100 Hz and 11 joint commands at 10 Hz (ROS-free)."""
    bag = BagWriter(path, chunk_size=chunk_size)
    bag.add_topic(topics.FEATURES, POLY, schemas.message_definition(POLY), [])
    js = "sensor_msgs/msg/JointState"
    bag.add_topic(topics.JOINT_COMMAND, js, schemas.message_definition(js), [])
    t0 = 1_700_000_000 * 10**9
    for i in range(n):
        uvz = [(100 + i + 10 * k, 200 + k, 1.0) for k in range(8)]
        bag.write(topics.FEATURES, serialize_message(polygon(uvz, i / 100)), t0 + i * 10**7)
    for i in range(11):
        msg = JointState(name=list(topics.JOINT_NAMES), velocity=[0.1 * i] * 6, effort=[0.0] * 6)
        bag.write(topics.JOINT_COMMAND, serialize_message(msg), t0 + i * 10**8)
    bag.close()


def test_info_shows_duration_topics_types_counts_and_rates(tmp_path):
    write_features_bag(tmp_path / "bag", 101)
    text = describe(tmp_path / "bag")
    assert "Duration:          1.000s" in text
    assert "Messages:          112" in text
    assert "Start:             Nov 14 2023 22:13:20.000 UTC" in text
    assert (f"Topic: {topics.FEATURES} | Type: {POLY} | Count: 101 | Rate: 100.0 Hz"
            in text)
    assert "Type: sensor_msgs/msg/JointState | Count: 11 | Rate: 10.0 Hz" in text
    assert "TRUNCATED" not in text
    cli = run(script("annvs-bag-info"), str(tmp_path / "bag" / "bag_0.mcap"))
    assert cli.returncode == 0 and cli.stdout.strip() == text


def test_plot_draws_the_paper_figures_from_a_recorded_run(ros, tmp_path):
    pub = {
        name: ros.node.create_publisher(kind, name, qos.LATCHED if latched else qos.STREAM)
        for name, kind, latched in (
            (topics.FEATURES, PolygonStamped, False),
            (topics.FEATURES_DESIRED, PolygonStamped, True),
            (topics.JOINT_COMMAND, JointState, False),
            (topics.SERVO_STATUS, DiagnosticArray, False),
            (topics.EPIPOLES, PolygonStamped, False),
        )
    }
    desired = np.array([(400 + 50 * (k % 4), 400 + 100 * (k // 4), 1.0) for k in range(8)])
    start = desired + [150.0, -80.0, 0.5]
    pub[topics.FEATURES_DESIRED].publish(polygon(desired, 0.0))
    rec = ros.spawn("annvs-record", {"output": str(tmp_path / "bag"),
                                     "exclude": "^/(rosout|parameter_events)$"})
    assert ros.spin_until(lambda: all(p.get_subscription_count() for p in pub.values()), 15)
    errors = []
    for i in range(STEPS):
        t, a = 0.02 * i, np.exp(-0.08 * i)
        uvz = desired + a * (start - desired)
        pub[topics.FEATURES].publish(polygon(uvz, t))
        cmd = JointState(name=list(topics.JOINT_NAMES), velocity=list(a * np.arange(1.0, 7.0)),
                         effort=[0.0] * 6)
        cmd.header.stamp = polygon(uvz, t).header.stamp
        pub[topics.JOINT_COMMAND].publish(cmd)
        errors.append(float(np.linalg.norm(uvz[:, :2] - desired[:, :2])))
        status = DiagnosticArray(header=cmd.header, status=[DiagnosticStatus(
            name="servo", message="servoing",
            values=[KeyValue(key="law", value="jacobian"),
                    KeyValue(key="error_px", value=repr(errors[-1]))])])
        pub[topics.SERVO_STATUS].publish(status)
        pub[topics.EPIPOLES].publish(polygon([(500 + i, 300, 1.0), (0, 0, 0)], t))
        time.sleep(0.005)
    ros.spin_for(0.3)
    assert launch.stop(rec) == 0

    data = load(tmp_path / "bag")
    assert {k: len(v) for k, v in data.items()} == {
        topics.FEATURES: STEPS, topics.FEATURES_DESIRED: 1, topics.JOINT_COMMAND: STEPS,
        topics.SERVO_STATUS: STEPS, topics.EPIPOLES: STEPS,
    }
    t, e = error_series(data)
    assert e.tolist() == errors
    assert np.allclose(t, 0.02 * np.arange(STEPS), atol=1e-6)
    cli = run(script("annvs-plot"), str(tmp_path / "bag"), "--out", str(tmp_path / "figs"))
    assert cli.returncode == 0, cli.stderr
    names = {"features.png", "joint_velocity.png", "error.png", "epipoles.png", "phases.png"}
    assert {Path(p).name for p in cli.stdout.split()} == names
    for name in names:
        image = matplotlib.image.imread(tmp_path / "figs" / name)
        assert image.shape[0] > 300 and image.shape[1] > 500
        assert image[..., :3].std() > 0.05  # not blank
    # without /servo/status the error comes from the features and the desired features
    del data[topics.SERVO_STATUS]
    assert np.allclose(error_series(data)[1], errors)


@pytest.fixture
def broken(tmp_path) -> dict[str, Path]:
    """Bags of 400 feature messages in small chunks: intact, truncated, corrupted, garbage."""
    write_features_bag(tmp_path / "good", 400, chunk_size=4096)
    raw = (tmp_path / "good" / "good_0.mcap").read_bytes()
    bags = {"good": tmp_path / "good"}
    bags["truncated"] = tmp_path / "truncated.mcap"
    bags["truncated"].write_bytes(raw[: len(raw) // 2])
    bad = bytearray(raw)
    bad[len(raw) // 3 : len(raw) // 3 + 64] = bytes(64)
    bags["corrupted"] = tmp_path / "corrupted.mcap"
    bags["corrupted"].write_bytes(bytes(bad))
    bags["garbage"] = tmp_path / "garbage.mcap"
    bags["garbage"].write_bytes(b"this is not a bag\n" * 10)
    bags["missing"] = tmp_path / "nothing_here"
    return bags


def test_truncated_bag_is_read_up_to_the_last_complete_chunk(broken, tmp_path):
    info = run(script("annvs-bag-info"), str(broken["truncated"]), "--reindex",
               str(tmp_path / "fixed"))
    assert info.returncode == 0, info.stderr
    assert "TRUNCATED" in info.stdout
    count = int(info.stdout.split("Messages:")[1].split()[0])
    assert 100 < count < 400
    assert f"reindexed {count} messages" in info.stdout
    assert "TRUNCATED" not in describe(tmp_path / "fixed")
    plot = run(script("annvs-plot"), str(broken["truncated"]), "--out", str(tmp_path / "figs"))
    assert plot.returncode == 0 and "truncated" in plot.stderr
    assert (tmp_path / "figs" / "features.png").is_file()


@pytest.mark.parametrize("kind", ["corrupted", "garbage", "missing"])
def test_broken_bags_give_info_and_plot_a_clear_error(broken, kind, tmp_path):
    expect = {"corrupted": "corrupted", "garbage": "not an MCAP", "missing": "no such bag"}[kind]
    for cmd in (["annvs-bag-info"], ["annvs-plot", "--out", str(tmp_path / "figs")]):
        out = run(script(cmd[0]), str(broken[kind]), *cmd[1:])
        assert out.returncode == 1
        assert out.stderr.startswith("error: ") and expect in out.stderr
        assert "Traceback" not in out.stderr + out.stdout


def test_broken_bags_give_replay_a_clear_error(ros, broken):
    procs = {kind: ros.spawn("annvs-replay", {"bag": str(broken[kind]), "rate": 50.0,
                                              "delay": 0.0})
             for kind in ("truncated", "corrupted", "garbage")}
    assert procs["corrupted"].wait(30) == 2 and procs["garbage"].wait(30) == 2
    assert procs["truncated"].wait(30) == 0
    for kind, proc in procs.items():
        log = proc.log.read_text()
        assert "Traceback" not in log
        assert ("truncated" if kind == "truncated" else "parameter 'bag'") in log
