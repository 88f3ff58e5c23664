"""A Foxglove WebSocket client in its own process, for tests/test_bridge.py.

    python tests/foxglove_client.py ws://127.0.0.1:PORT DIR TOPIC...

Subscribes to every channel the server advertises; writes DIR/ready once a message of each
TOPIC has arrived, stops when DIR/stop appears, then decodes every message of a ``cdr`` channel
with mcap_ros2's decoder from the advertised schema (images: the first 3, the others by size) and
writes DIR/result.json.
"""

from __future__ import annotations

import hashlib
import json
import struct
import sys
import time
from pathlib import Path

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # foxglove-sdk 0.30 speaks the first
MESSAGE_DATA = 0x01
IMAGE = "sensor_msgs/msg/Image"
DIGESTS = ("/joint_states", "/servo/status")


def subscribe(ws, subs: dict[int, int], channel_ids: list[int]) -> None:
    new = []
    for cid in channel_ids:
        subs[len(subs) + 1] = cid
        new.append({"id": len(subs), "channelId": cid})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))


def receive(url: str, out: Path, wanted: set[str]) -> tuple[dict, dict, list]:
    """Until DIR/stop: the server's info, its channels by id, and every message as (topic,
    payload or, past the first 3 images, its size, time); DIR/ready once each of ``wanted``
    has come."""
    info, channels, subs = {}, {}, {}
    messages: list[tuple[str, bytes | int, float]] = []
    images_kept, seen = 0, set()
    with connect(url, subprotocols=SUBPROTOCOLS, max_size=None, proxy=None,
                 compression=None) as ws:
        while not (out / "stop").exists():
            try:
                frame = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    channels.update({ch["id"]: ch for ch in msg["channels"]})
                    subscribe(ws, subs, [ch["id"] for ch in msg["channels"]])
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            ch = channels[subs[struct.unpack_from("<I", frame, 1)[0]]]
            payload = bytes(frame[13:])
            if ch["schemaName"] == IMAGE:
                images_kept += 1
                payload = payload if images_kept <= 3 else len(payload)
            messages.append((ch["topic"], payload, time.time()))
            seen.add(ch["topic"])
            if wanted and wanted <= seen:
                (out / "ready").touch()
                wanted = set()
    return info, channels, messages


def decode(channels: dict, messages: list) -> dict:
    """Every ``cdr`` message decoded from its channel's schema: how many, the image sizes and
    the first image's size and encoding, /tf_static's child frames, and the channels'
    decoders' topics (``cdr_messages``)."""
    factory = DecoderFactory()
    decoders = {ch["topic"]: factory.decoder_for("cdr", Schema(
        id=ch["id"], name=ch["schemaName"], encoding=ch["schemaEncoding"],
        data=ch["schema"].encode())) for ch in channels.values() if ch["encoding"] == "cdr"}
    decoded, sizes, tf_static, image = 0, [], [], None
    for topic, payload, _ in messages:
        if isinstance(payload, int):
            sizes.append(payload)
        elif topic in decoders:
            msg = decoders[topic](payload)
            decoded += 1
            if topic == "/tf_static":
                tf_static = [t.child_frame_id for t in msg.transforms]
            elif topic == "/camera/image_raw":
                image = [msg.width, msg.height, msg.encoding]
                sizes.append(len(payload))
    return {"decoded": decoded, "image_sizes": sizes, "image": image, "tf_static": tf_static,
            "cdr_messages": sum(1 for t, p, _ in messages
                                if t in decoders and not isinstance(p, int))}


def main(url: str, out: Path, wanted: set[str]) -> None:
    info, channels, messages = receive(url, out, wanted)
    counts: dict[str, int] = {}
    for topic, _, _ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    (out / "result.json").write_text(json.dumps({
        "info": info, "channels": list(channels.values()), "counts": counts,
        **decode(channels, messages),
        "digests": {t: [(hashlib.sha1(p).hexdigest(), s) for tt, p, s in messages if tt == t]
                    for t in DIGESTS},
    }))


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]), set(sys.argv[3:]))
