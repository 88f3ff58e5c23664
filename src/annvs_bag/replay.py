"""annvs-replay: publish a bag's messages on their topics (raw bytes) with the original timing.

``annvs-replay BAG [--rate R] [--loop] [--topics REGEX] [--start-offset S]`` or the same as
parameters (``--ros-args -p bag:=BAG -p rate:=2.0 ...``). Publishers use the recorded QoS
(reliable / transient local when every recorded publisher was). ``/clock`` comes from the bag:
a recorded ``/clock`` topic is replayed like any other; a bag without one gets ``/clock`` from
its log times at ``clock_rate`` Hz (``clock_rate:=0`` turns that off). With a start offset,
the latched topics' earlier messages (``/robot_description``, desired features) are still sent
first, so a node started against the replay gets the state it needs.
"""

from __future__ import annotations

import argparse
import re
import threading
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from annvs_bag.bagfile import BagError, BagReader, is_regex
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.qos import STREAM
from annvs_msgs_py.schemas import SchemaError, message_class
from annvs_msgs_py.topics import CLOCK
from annvs_rclpy.rosparams import between, declare
from annvs_rclpy.spin import spin_node


def recorded_qos(offered: list[dict], depth: int) -> QoSProfile:
    """Publisher QoS from a topic's recorded ``offered_qos_profiles``."""
    reliable = all(q.get("reliability") == "reliable" for q in offered)
    latched = bool(offered) and all(q.get("durability") == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class Replay(Node):
    """Publishes a bag in a worker thread; shuts down when done (unless ``loop``)."""

    def __init__(self, overrides: list[Parameter] | None = None):
        super().__init__("annvs_replay", parameter_overrides=overrides or [])
        bag = declare(self, "bag", "", "rosbag2 directory or .mcap file to replay",
                      lambda v: bool(v), "a bag path")
        self.rate = declare(self, "rate", 1.0, "playback speed factor, 0.01..100",
                            *between(0.01, 100.0))
        self.loop = declare(self, "loop", False, "start again at the end")
        topics = declare(self, "topics", "", "regex: replay only topics it matches (empty: all)",
                         is_regex, "a regular expression")
        self.offset = declare(self, "start_offset", 0.0, "s into the bag to start at, 0..1e6",
                              *between(0.0, 1e6))
        self.delay = declare(self, "delay", 1.0, "s to wait (for discovery) before playing, "
                             "0..60", *between(0.0, 60.0))
        self.wait_subscribers = declare(
            self, "wait_subscribers", False,
            "after the delay, wait until every replayed topic has a subscriber",
        )
        self.clock_rate = declare(self, "clock_rate", 100.0,
                                  "Hz of /clock made from log times when the bag has none, "
                                  "0..1000, 0 = none", *between(0.0, 1000.0))
        depth = declare(self, "queue_depth", 1000, "publisher queue depth, 1..100000",
                        *between(1, 100_000))
        try:
            self.reader = BagReader(bag)
            infos = self.reader.scan()
        except BagError as err:
            raise ParameterError(f"parameter 'bag' = {bag!r}: {err}") from None
        if self.reader.truncated:
            self.get_logger().warning(f"{bag} is truncated: replaying its readable part")
        selected = re.compile(topics) if topics else None
        self.pubs = {}
        self.latched: set[str] = set()
        for t in infos.values():
            if t.count == 0 or (selected is not None and not selected.search(t.name)):
                continue
            try:
                msg_type = message_class(t.type)
            except SchemaError as err:
                self.get_logger().warning(f"not replaying {t.name}: {err}")
                continue
            qos = recorded_qos(t.qos, depth)
            self.pubs[t.name] = self.create_publisher(msg_type, t.name, qos)
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                self.latched.add(t.name)
        if not self.pubs:
            raise ParameterError(f"parameter 'topics' = {topics!r}: no topic of {bag} to replay")
        self.start_ns = min(t.first for t in infos.values() if t.count) + int(self.offset * 1e9)
        self.clock = None
        if CLOCK not in self.pubs and self.clock_rate > 0:
            self.clock = self.create_publisher(Clock, CLOCK, STREAM)
        self.stop = threading.Event()
        self.sent = 0
        self.worker = threading.Thread(target=self.play, daemon=True)
        self.worker.start()

    def play(self) -> None:
        if self.stop.wait(self.delay):
            return
        while self.wait_subscribers and not all(p.get_subscription_count() for p in
                                                self.pubs.values()):
            if self.stop.wait(0.05):
                return
        while True:
            self.play_once()
            if self.stop.is_set():
                return
            if not self.loop:
                break
        for pub in self.pubs.values():  # let reliable subscribers get the last messages
            pub.wait_for_all_acked(Duration(seconds=2))
        self.get_logger().info(f"replayed {self.sent} messages")
        self.context.try_shutdown()

    def play_once(self) -> None:
        t0 = time.monotonic()
        tick = 1.0 / self.clock_rate if self.clock is not None else None
        next_tick = t0
        for m in self.reader.messages(self.pubs):
            if m.log_time < self.start_ns:  # before the offset: only latched state is sent
                if m.topic in self.latched:
                    self.pubs[m.topic].publish(m.data)
                continue
            due = t0 + (m.log_time - self.start_ns) / 1e9 / self.rate
            while True:
                now = time.monotonic()
                if tick is not None and next_tick <= min(now, due):
                    self.publish_clock(self.start_ns + int((next_tick - t0) * self.rate * 1e9))
                    next_tick += tick
                    continue
                wait = due - now if tick is None else min(due, next_tick) - now
                if wait <= 0:
                    break
                if self.stop.wait(wait):
                    return
            self.pubs[m.topic].publish(m.data)
            self.sent += 1

    def publish_clock(self, ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock.publish(msg)

    def destroy_node(self) -> None:
        self.stop.set()
        self.worker.join(timeout=2.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    import sys

    argv = remove_ros_args(args if args is not None else sys.argv)[1:]
    parser = argparse.ArgumentParser(prog="annvs-replay", description=__doc__.split("\n")[0])
    parser.add_argument("bag", nargs="?", help="rosbag2 directory or .mcap file")
    parser.add_argument("--rate", type=float, help="playback speed factor")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", help="regex of topics to replay")
    parser.add_argument("--start-offset", type=float, help="s into the bag to start at")
    opts = parser.parse_args(argv)
    overrides = [
        Parameter(name, value=value)
        for name, value in (
            ("bag", opts.bag), ("rate", opts.rate), ("topics", opts.topics),
            ("start_offset", opts.start_offset), ("loop", True if opts.loop else None),
        )
        if value is not None
    ]
    spin_node(lambda: Replay(overrides), args)


if __name__ == "__main__":
    main()
