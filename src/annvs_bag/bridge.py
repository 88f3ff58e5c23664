"""annvs-foxglove: a live Foxglove bridge (WebSocket, ``ws://localhost:8765``) on foxglove-sdk.

Every ROS topic (also ones that appear later) is discovered as annvs-record does, subscribed raw
with QoS matched to its publishers and forwarded as it came: ``cdr`` messages on a channel with
the type's full ``ros2msg`` schema (``annvs_msgs_py.schemas``), log time = DDS receive time.
Two derived channels in Foxglove's own schemas: ``/foxglove/transforms`` (FrameTransforms, from
``/tf`` and ``/tf_static``) and ``/camera/image_annotations`` (ImageAnnotations: the latest
``/camera/image_markers`` of each namespace, drawn over ``/camera/image_raw``). Nothing is
decoded until a client subscribes. Latched topics (``/robot_description``, ``/tf_static``, ...:
every publisher transient local) are sent again to each client that subscribes later, as a
transient-local subscription would get them.
"""

from __future__ import annotations

import re
import time

import foxglove
from foxglove.channels import FrameTransformsChannel, ImageAnnotationsChannel
from foxglove.messages import (
    Color,
    FrameTransform,
    FrameTransforms,
    ImageAnnotations,
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Quaternion,
    Timestamp,
    Vector3,
)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message

from annvs_bag.bagfile import is_regex
from annvs_bag.record import DRAIN, drain, match_qos
from annvs_msgs_py import topics
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.schemas import SchemaError, message_class, message_definition
from annvs_rclpy.rosparams import declare
from annvs_rclpy.spin import spin_node

TRANSFORMS = "/foxglove/transforms"
ANNOTATIONS = "/camera/image_annotations"
QUIET = re.compile(r"^/(rosout|parameter_events)$")


def _time(stamp) -> Timestamp:
    return Timestamp(stamp.sec, stamp.nanosec)


def _color(c) -> Color:
    return Color(r=c.r, g=c.g, b=c.b, a=c.a)


def frame_transforms(msg) -> FrameTransforms:
    """tf2_msgs/TFMessage -> foxglove FrameTransforms."""
    return FrameTransforms(transforms=[FrameTransform(
        timestamp=_time(t.header.stamp), parent_frame_id=t.header.frame_id,
        child_frame_id=t.child_frame_id,
        translation=Vector3(x=t.transform.translation.x, y=t.transform.translation.y,
                            z=t.transform.translation.z),
        rotation=Quaternion(x=t.transform.rotation.x, y=t.transform.rotation.y,
                            z=t.transform.rotation.z, w=t.transform.rotation.w),
    ) for t in msg.transforms])


def points_annotation(marker) -> PointsAnnotation:
    """visualization_msgs/ImageMarker (POINTS) -> foxglove PointsAnnotation."""
    return PointsAnnotation(
        timestamp=_time(marker.header.stamp), type=PointsAnnotationType.Points,
        points=[Point2(x=p.x, y=p.y) for p in marker.points],
        outline_color=_color(marker.outline_color), fill_color=_color(marker.fill_color),
        thickness=float(marker.scale))


class Subscriptions(foxglove.ServerListener):
    """Topics clients subscribed to since the last ``take`` (called from the SDK's threads)."""

    def __init__(self):
        self.topics: set[str] = set()

    def on_subscribe(self, client, channel) -> None:
        self.topics.add(channel.topic)

    def take(self) -> set[str]:
        out = set()
        while self.topics:
            out.add(self.topics.pop())
        return out


class Bridge(Node):
    """Discovers topics, subscribes raw, logs every message to a foxglove-sdk WebSocket server."""

    def __init__(self):
        super().__init__("annvs_foxglove")
        host = declare(self, "host", "127.0.0.1", "address to listen on (0.0.0.0: every one)")
        port = declare(self, "port", 8765, "WebSocket port", lambda v: 0 <= v <= 65535,
                       "0..65535 (0: any free port)")
        exclude = declare(self, "exclude", "", "regex: never forward matching topics",
                          is_regex, "a regular expression")
        period = declare(self, "discovery_period", 0.1, "s between topic discovery passes",
                         lambda v: v > 0, "> 0")
        self.depth = declare(self, "queue_depth", 1000, "subscription depth per topic",
                             lambda v: v >= 1, ">= 1")
        self.exclude = re.compile(exclude) if exclude else None
        self.joined = Subscriptions()
        try:
            self.server = foxglove.start_server(name="annvs", host=host, port=port,
                                                server_listener=self.joined)
        except Exception as err:  # the SDK raises its own error types for bind failures
            raise ParameterError(f"cannot listen on {host}:{port}: {err}") from None
        self.channels: dict[str, foxglove.Channel] = {}
        self.subs: dict = {}
        self.skipped: set[str] = set()
        self.transforms = FrameTransformsChannel(TRANSFORMS)
        self.annotations = ImageAnnotationsChannel(ANNOTATIONS)
        self.markers: dict[str, PointsAnnotation] = {}
        self.latched: dict[str, bytes] = {}  # the last message of each latched topic
        self.create_timer(period, self.discover)
        self.get_logger().info(f"Foxglove WebSocket on ws://{host}:{self.server.port}")
        self.discover()

    def discover(self) -> None:
        for topic in self.joined.take() & self.latched.keys():  # a late joiner
            self.channels[topic].log(self.latched[topic], log_time=time.time_ns())
        for topic, types in self.get_topic_names_and_types():
            if (topic in self.subs or topic in self.skipped or QUIET.match(topic)
                    or self.exclude is not None and self.exclude.search(topic)):
                continue
            offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
            if offered:
                self.subscribe(topic, types[0], offered)

    def subscribe(self, topic: str, type_name: str, offered: list) -> None:
        try:
            msg_type = message_class(type_name)
            schema = foxglove.Schema(name=type_name, encoding="ros2msg",
                                     data=message_definition(type_name).encode())
        except SchemaError as err:
            self.get_logger().warning(f"not forwarding {topic}: {err}")
            self.skipped.add(topic)
            return
        channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr")
        derived, derive = {topics.TF: (self.transforms, self.on_tf),
                           topics.TF_STATIC: (self.transforms, self.on_tf),
                           topics.IMAGE_MARKERS: (self.annotations, self.on_marker),
                           }.get(topics.match(topic, (topics.TF, topics.TF_STATIC,
                                                      topics.IMAGE_MARKERS)), (None, None))
        qos = match_qos(offered, self.depth)
        latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL

        def forward(data: bytes, info: dict) -> None:
            log_time = info.get("received_timestamp") or time.time_ns()
            channel.log(data, log_time=log_time)
            if latched:
                self.latched[topic] = data
            if derived is not None and derived.has_sinks():
                derive(deserialize_message(data, msg_type), log_time)

        def on_message(data: bytes, info: dict) -> None:
            forward(data, info)
            drain(self.subs[topic], forward, DRAIN)

        self.channels[topic] = channel
        self.subs[topic] = self.create_subscription(msg_type, topic, on_message, qos, raw=True)
        self.get_logger().info(f"forwarding {topic} [{type_name}]")

    def on_tf(self, msg, log_time: int) -> None:
        self.transforms.log(frame_transforms(msg), log_time=log_time)

    def on_marker(self, msg, log_time: int) -> None:
        self.markers[msg.ns] = points_annotation(msg)
        self.annotations.log(ImageAnnotations(points=list(self.markers.values())),
                             log_time=log_time)

    def destroy_node(self) -> None:
        self.server.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    spin_node(Bridge, args)


if __name__ == "__main__":
    main()
