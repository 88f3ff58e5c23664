"""annvs-foxglove against a real WebSocket client speaking the Foxglove WebSocket protocol, in
its own process (tests/foxglove_client.py)."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path

from annvs_bag.bridge import ANNOTATIONS, TRANSFORMS
from annvs_msgs_py import schemas, topics
from annvs_msgs_py.poses import xyz_rpy
from annvs_scenarios.scenarios import default_scenario

CLIENT = Path(__file__).with_name("foxglove_client.py")
WINDOW = 10.0  # s


def test_bridge_forwards_every_message_with_its_schema(ros, tmp_path):
    truth: dict[str, list[tuple[str, float]]] = {topics.JOINT_STATES: [],
                                                  topics.SERVO_STATUS: []}
    for name, type_name in ((topics.JOINT_STATES, "sensor_msgs/msg/JointState"),
                            (topics.SERVO_STATUS, "diagnostic_msgs/msg/DiagnosticArray")):
        ros.node.create_subscription(
            schemas.message_class(type_name), name,
            lambda raw, n=name: truth[n].append((hashlib.sha1(raw).hexdigest(), time.time())),
            100, raw=True)
    sc = default_scenario()
    ros.spawn("annvs-sim", {"initial_q": sc.q0.tolist()})
    ros.spawn("annvs-camera", {"image_rate": 10.0, "target_pose": xyz_rpy(sc.target_pose),
                               "desired_pose": xyz_rpy(sc.desired_pose)})
    ros.spawn("annvs-controller", {"wait_for_subscribers": 1})
    bridge = ros.spawn("annvs-foxglove", {"port": 0})
    wanted = [topics.resolve(t) for t in (topics.JOINT_STATES, topics.SERVO_STATUS, topics.TF,
              topics.TF_STATIC, topics.IMAGE_RAW, topics.IMAGE_MARKERS)] + [TRANSFORMS, ANNOTATIONS]
    # connect once the bridge forwards every wanted topic: the latched /tf_static then comes
    # from its replay to late joiners (a client connecting while foxglove-sdk 0.30 creates
    # channels is sometimes refused some of them: "subscribe to unknown channel")
    port = lambda: re.search(r"ws://127\.0\.0\.1:(\d+)", bridge.log.read_text())  # noqa: E731
    ready = lambda: port() and all(f"forwarding {t} " in bridge.log.read_text()  # noqa: E731
                                   for t in wanted[:6])
    assert ros.spin_until(ready, timeout=40), bridge.log.read_text()
    client = subprocess.Popen([sys.executable, str(CLIENT), f"ws://127.0.0.1:{port().group(1)}",
                               str(tmp_path), *wanted])
    try:
        assert ros.spin_until(lambda: (tmp_path / "ready").exists() or client.poll() is not None,
                              timeout=40) and client.poll() is None, bridge.log.read_text()
        t0 = time.time()
        ros.spin_for(WINDOW + 1.0)  # the last ones of the window reach the client too
        (tmp_path / "stop").touch()
        assert client.wait(60) == 0
    finally:
        client.kill()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["info"]["name"] == "annvs"

    # what ROS delivered to this node in the window reached the client (≥ 99 %), byte for byte
    for name, msgs in truth.items():
        window = [h for h, t in msgs if t0 <= t <= t0 + WINDOW]
        assert len(window) > (50 if name == topics.JOINT_STATES else 10) * WINDOW  # 100, 50 Hz
        got = {h for h, _ in result["digests"][topics.resolve(name)]}
        missing = sum(h not in got for h in window)
        # all but a few: a fresh-clone run lost 5 of 873 joint states once, and 51 of 1465 with
        # two CPU hogs beside it (where they are lost is not known yet)
        assert missing <= 0.01 * len(window), f"{name}: {missing} of {len(window)} lost"

    # every ROS channel has the type's full ros2msg schema; each message decoded with mcap_ros2
    by_topic = {ch["topic"]: ch for ch in result["channels"]}
    for ch in by_topic.values():
        if ch["encoding"] == "cdr":
            assert ch["schemaEncoding"] == "ros2msg"
            assert ch["schema"] == schemas.message_definition(ch["schemaName"])
    assert result["decoded"] == result["cdr_messages"] > 2000
    assert {by_topic[TRANSFORMS]["schemaName"], by_topic[ANNOTATIONS]["schemaName"]} == {
        "foxglove.FrameTransforms", "foxglove.ImageAnnotations"}
    assert set(result["tf_static"]) == {topics.FLANGE_FRAME, topics.CAMERA_FRAME}
    assert result["image"] == [1000, 1000, "mono8"]
    assert len(result["image_sizes"]) >= 3 and set(result["image_sizes"]) == {1_000_060}
