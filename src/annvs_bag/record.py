"""annvs-record: record every topic (also ones that appear later) raw into a rosbag2 MCAP bag.

Topics are discovered on a timer and subscribed raw (serialized CDR, never decoded) with QoS
matched to their publishers, as rosbag2 does: reliable only if every publisher is, transient
local only if every publisher is (so latched topics such as ``/robot_description`` are caught).
log_time = DDS receive time, publish_time = ``header.stamp`` when the type starts with a
Header, else the publisher's source time. SIGINT/SIGTERM finish the bag; the per-topic counts
are printed and kept in ``metadata.yaml``.
"""

from __future__ import annotations

import bisect
import re
import time
from collections.abc import Callable
from datetime import datetime

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from annvs_bag.bagfile import COMPRESSION, BagWriter, is_regex
from annvs_msgs_py.cdr import header_stamp_ns
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.schemas import (
    SchemaError,
    has_header,
    message_class,
    message_definition,
    type_hash,
)
from annvs_rclpy.rosparams import between, declare
from annvs_rclpy.spin import spin_node

DRAIN = 500  # messages taken per callback at most (other topics and timers get their turn)


class SequenceGaps:
    """Messages lost on one topic, from the publishers' sequence numbers (1, 2, 3, ... each).

    The message info has no publisher id, so each number continues the stream whose last number
    is the largest one below it (a new stream if none is). Exact for one publisher; with several
    it can credit a number to the wrong one and miss a gap (an undercount, tested, when each
    publisher's first message arrives). What a publisher sent before the recorder subscribed
    is never counted.
    """

    def __init__(self) -> None:
        self.lasts: list[int] = []  # sorted
        self.dropped = 0

    def add(self, seq: int | None) -> None:
        if not seq:
            return
        i = bisect.bisect_left(self.lasts, seq) - 1
        if i < 0:  # below every stream: a new publisher
            bisect.insort(self.lasts, seq)
            return
        self.dropped += seq - self.lasts[i] - 1
        del self.lasts[i]
        bisect.insort(self.lasts, seq)


def qos_dict(qos: QoSProfile) -> dict:
    """A publisher's QoS as a rosbag2 version 9 ``offered_qos_profiles`` entry."""

    def duration(d) -> dict:
        ns = d.nanoseconds
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    return {
        "history": qos.history.name.lower(),
        "depth": qos.depth,
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline),
        "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


def match_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """Subscription QoS compatible with every offered profile, keeping all they can give."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def drain(sub, write: Callable[[bytes, dict], None], limit: int | None = None) -> int:
    """Pass up to ``limit`` waiting raw messages of ``sub`` to ``write`` (as the executor takes)."""
    n = 0
    with sub.handle:
        while limit is None or n < limit:
            taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                break
            write(*taken)
            n += 1
    return n


class Recorder(Node):
    """Discovers topics, subscribes raw, writes every message into one bag."""

    def __init__(self):
        super().__init__("annvs_recorder")
        output = declare(
            self, "output", "", "bag directory to create (default: ./rosbag2_<date-time>)"
        )
        include = declare(
            self, "include", "", "regex: record only topics it matches (empty: all)",
            is_regex, "a regular expression",
        )
        exclude = declare(
            self, "exclude", "", "regex: never record topics it matches (empty: none)",
            is_regex, "a regular expression",
        )
        period = declare(
            self, "discovery_period", 0.1, "s between topic discovery passes, 0.01..10",
            *between(0.01, 10.0),
        )
        self.depth = declare(
            self, "queue_depth", 1000, "subscription queue depth per topic, 1..100000",
            *between(1, 100_000),
        )
        chunk_size = declare(
            self, "chunk_size", 1 << 20, "bytes of messages per MCAP chunk, 1024..2^30",
            *between(1024, 1 << 30),
        )
        flush_period = declare(
            self, "flush_period", 1.0,
            "s between chunk flushes (what a SIGKILL can lose), 0.01..60", *between(0.01, 60.0),
        )
        compression = declare(
            self, "compression", "lz4", "chunk compression: lz4 or none",
            lambda v: v in COMPRESSION, " or ".join(COMPRESSION),
        )
        self.include = re.compile(include) if include else None
        self.exclude = re.compile(exclude) if exclude else None
        output = output or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        try:
            self.bag = BagWriter(output, chunk_size, compression)
        except OSError as err:
            raise ParameterError(f"parameter 'output' = {output!r}: {err}") from None
        self.subs: dict = {}
        self.writers: dict = {}
        self.gaps: dict[str, SequenceGaps] = {}
        self.warned = 0  # drops last logged
        self.status = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self.report)
        self.skipped: set[str] = set()
        self.create_timer(period, self.discover)
        self.create_timer(flush_period, self.bag.flush)
        self.get_logger().info(f"recording into {self.bag.dir}")
        self.discover()

    def selected(self, topic: str) -> bool:
        """In a namespace (``-r __ns:=/robot1``) only that namespace's topics; then include,
        exclude."""
        ns = self.get_namespace()
        if ns != "/" and not topic.startswith(ns + "/"):
            return False
        if self.include is not None and not self.include.search(topic):
            return False
        return self.exclude is None or not self.exclude.search(topic)

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.skipped or not self.selected(topic):
                continue
            offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)
                       if (p.node_name, p.node_namespace) != (self.get_name(),
                                                              self.get_namespace())]
            if offered:  # a topic without publishers (but its own /diagnostics) waits
                self.subscribe(topic, types[0], offered)

    def subscribe(self, topic: str, type_name: str, offered: list[QoSProfile]) -> None:
        try:
            msg_type = message_class(type_name)
            definition = message_definition(type_name)
        except SchemaError as err:
            self.get_logger().warning(f"not recording {topic}: {err}")
            self.skipped.add(topic)
            return
        self.bag.add_topic(
            topic, type_name, definition, [qos_dict(q) for q in offered], type_hash(type_name)
        )
        stamped = has_header(type_name)
        bag = self.bag
        gaps = self.gaps[topic] = SequenceGaps()

        def write(data: bytes, info: dict) -> None:
            gaps.add(info.get("publication_sequence_number"))
            log_time = info.get("received_timestamp") or time.time_ns()
            stamp = header_stamp_ns(data) if stamped else None
            bag.write(topic, data, log_time, stamp if stamp is not None else
                      info.get("source_timestamp") or log_time)

        def on_message(data: bytes, info: dict) -> None:
            write(data, info)
            # take what else has arrived: one executor round trip per message is the
            # recorder's bottleneck (bench/recorder.py)
            drain(self.subs[topic], write, DRAIN)

        self.subs[topic] = self.create_subscription(
            msg_type, topic, on_message, match_qos(offered, self.depth), raw=True
        )
        self.writers[topic] = write
        self.get_logger().info(f"recording {topic} [{type_name}]")

    def dropped(self) -> dict[str, int]:
        """Messages published but never received, per topic."""
        return {topic: g.dropped for topic, g in self.gaps.items()}

    def report(self) -> None:
        """/diagnostics: recorded and dropped per topic; a warning while drops grow."""
        counts, dropped = {t.name: t.count for t in self.bag.topics.values()}, self.dropped()
        total = sum(dropped.values())
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(
            level=DiagnosticStatus.WARN if total else DiagnosticStatus.OK,
            name=self.get_name(), message=f"{total} dropped" if total else "ok",
            values=[KeyValue(key=f"{t} {k}", value=str(v)) for t in sorted(counts)
                    for k, v in (("recorded", counts[t]), ("dropped", dropped.get(t, 0)))])]
        self.status.publish(msg)
        if total > self.warned:
            self.warned = total
            self.get_logger().warning(f"{total} messages dropped so far: " + ", ".join(
                f"{t} {n}" for t, n in sorted(dropped.items()) if n))

    def destroy_node(self) -> None:
        for topic, sub in self.subs.items():  # what arrived after the last callback
            drain(sub, self.writers[topic])
        counts, dropped = self.bag.close(), self.dropped()
        print(f"bag {self.bag.dir}: {sum(counts.values())} messages, "
              f"{sum(dropped.values())} dropped", flush=True)
        for topic, n in sorted(counts.items()):
            print(f"  {topic}: {n} recorded, {dropped.get(topic, 0)} dropped", flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    spin_node(Recorder, args)


if __name__ == "__main__":
    main()
