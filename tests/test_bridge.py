"""annvs-foxglove against a real WebSocket client speaking the Foxglove WebSocket protocol."""

from __future__ import annotations

import json
import re
import struct
import threading
import time

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.sync.client import connect

from annvs_bag.bridge import ANNOTATIONS, TRANSFORMS
from annvs_controller.scenarios import default_scenario
from annvs_msgs_py import schemas, topics
from annvs_vision.target import xyz_rpy

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # foxglove-sdk 0.30 speaks the first
MESSAGE_DATA = 0x01
WINDOW = 10.0  # s


class Client(threading.Thread):
    """Subscribes to every channel the server advertises; keeps (topic, payload, time)."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.url = url
        self.channels: dict[int, dict] = {}
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.messages: list[tuple[str, bytes, float]] = []
        self.info: dict = {}
        self.stopped = False

    def run(self) -> None:
        with connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None, proxy=None,
                     compression=None) as self.ws:
            while not self.stopped:
                try:
                    frame = self.ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    self.on_json(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, _ = struct.unpack_from("<IQ", frame, 1)
                    topic = self.channels[self.subs[sub]]["topic"]
                    self.messages.append((topic, bytes(frame[13:]), time.monotonic()))

    def on_json(self, msg: dict) -> None:
        if msg["op"] == "serverInfo":
            self.info = msg
        elif msg["op"] == "advertise":
            new = []
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
                sub = len(self.subs) + 1
                self.subs[sub] = ch["id"]
                new.append({"id": sub, "channelId": ch["id"]})
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def close(self) -> None:
        self.stopped = True
        self.join(5)


def test_bridge_forwards_every_message_with_its_schema(ros):
    truth: dict[str, list[tuple[bytes, float]]] = {topics.JOINT_STATES: [],
                                                    topics.SERVO_STATUS: []}
    for name in truth:
        ros.node.create_subscription(
            schemas.message_class("sensor_msgs/msg/JointState" if name == topics.JOINT_STATES
                                  else "diagnostic_msgs/msg/DiagnosticArray"),
            name, lambda raw, n=name: truth[n].append((raw, time.monotonic())), 100, raw=True)
    sc = default_scenario()
    ros.spawn("annvs-sim", {"initial_q": sc.q0.tolist()})
    ros.spawn("annvs-camera", {"image_rate": 10.0, "target_pose": xyz_rpy(sc.target_pose),
                               "desired_pose": xyz_rpy(sc.desired_pose)})
    ros.spawn("annvs-controller", {"wait_for_subscribers": 1})
    bridge = ros.spawn("annvs-foxglove", {"port": 0})
    port = lambda: re.search(r"ws://127\.0\.0\.1:(\d+)", bridge.log.read_text())  # noqa: E731
    assert ros.spin_until(port, timeout=30), bridge.log.read_text()
    client = Client(f"ws://127.0.0.1:{port().group(1)}")
    client.start()
    wanted = {topics.JOINT_STATES, topics.SERVO_STATUS, topics.TF, topics.TF_STATIC,
              topics.IMAGE_RAW, topics.IMAGE_MARKERS, TRANSFORMS, ANNOTATIONS}
    seen = lambda: {t for t, _, _ in client.messages}  # noqa: E731
    try:
        assert ros.spin_until(lambda: wanted <= seen(), timeout=40), (
            sorted(seen()), bridge.log.read_text())
        t0 = time.monotonic()
        ros.spin_for(WINDOW + 1.0)  # the last ones of the window reach the client too
    finally:
        client.close()
    assert client.info["name"] == "annvs"

    # 100 % of what ROS delivered in the window reached the client, byte for byte
    got: dict[str, set[bytes]] = {}
    for topic, raw, _ in client.messages:
        got.setdefault(topic, set()).add(raw)
    for name, msgs in truth.items():
        window = [raw for raw, t in msgs if t0 <= t <= t0 + WINDOW]
        assert len(window) > (50 if name == topics.JOINT_STATES else 10) * WINDOW  # 250, 50 Hz
        missing = sum(raw not in got[name] for raw in window)
        assert missing == 0, f"{name}: {missing} of {len(window)} not delivered"

    # every ROS message decodes with mcap_ros2's decoder from the advertised schema
    factory, by_topic = DecoderFactory(), {ch["topic"]: ch for ch in client.channels.values()}
    decoders = {}
    for topic, ch in by_topic.items():
        if ch["encoding"] == "cdr":
            assert ch["schemaEncoding"] == "ros2msg"
            assert ch["schema"] == schemas.message_definition(ch["schemaName"])
            decoders[topic] = factory.decoder_for("cdr", Schema(
                id=ch["id"], name=ch["schemaName"], encoding="ros2msg",
                data=ch["schema"].encode()))
    for topic, raw, _ in client.messages:
        if topic in decoders:
            decoders[topic](raw)
    assert {by_topic[TRANSFORMS]["schemaName"], by_topic[ANNOTATIONS]["schemaName"]} == {
        "foxglove.FrameTransforms", "foxglove.ImageAnnotations"}
    tf_static = decoders[topics.TF_STATIC](next(r for t, r, _ in client.messages
                                                if t == topics.TF_STATIC))
    assert {t.child_frame_id for t in tf_static.transforms} == {topics.FLANGE_FRAME,
                                                                topics.CAMERA_FRAME}
    image = decoders[topics.IMAGE_RAW](next(r for t, r, _ in client.messages
                                            if t == topics.IMAGE_RAW))
    assert (image.width, image.height, image.encoding) == (1000, 1000, "mono8")
