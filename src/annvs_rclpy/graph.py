"""What a node reads of the ROS graph: live subscribers of a topic, its publishers' GIDs."""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from rclpy.node import Node

GUID_PREFIX = 12  # bytes of an endpoint's GID naming its DDS participant (RTPS GUID prefix)


class LiveSubscribers:
    """The subscriptions on ``topic`` (a resolved name) whose node is alive, not only matched.

    A SIGKILLed process's subscriptions stay matched, and its node in the graph, until its DDS
    participant's lease runs out (20 s with Fast DDS's default): ``get_subscription_count``
    counts them. Here a subscription counts only while its node answers: every ``period`` s each
    subscribed node is asked for its parameter types (the parameter service every rclpy and
    rclcpp node has; a request unanswered is given ``fresh`` s before another is sent), and it
    counts if a request sent in the last ``fresh`` s was answered. The
    answers arrive through the node's executor, so ``count`` must be called from a node that
    spins (it is: the controller asks on every frame and watchdog tick while it waits).

    An answer names no participant: a node restarted under the killed one's name answers for
    the dead one's subscriptions too. So a subscription counts only if its participant (the
    first 12 bytes of its GID, the DDS GUID prefix) serves the node's parameter service and,
    where several participants serve one name, is among those this counter saw last: a name is
    meant to be unique, and the older one is a killed process until its lease ends. (A new
    participant never learns of a dead one, so the participants of a name seen together at the
    first count are all alive: two hosts' run_all, say; the owner counts from its start.)"""

    def __init__(self, node: Node, topic: str, period: float = 0.5, fresh: float = 2.0):
        self.node, self.topic, self.period, self.fresh = node, topic, period, fresh
        self._clients: dict[str, Any] = {}
        self._asked: dict[str, tuple[float, Any]] = {}  # node -> (sent, pending future)
        self._answered: dict[str, float] = {}  # node -> when its last answered request was sent
        self.shared: list[str] = []  # subscribed nodes whose name several participants serve
        self._seen: dict[tuple[str, bytes], int] = {}  # (node, participant) -> count() call
        self._calls = 0

    def count(self) -> int:
        """Subscriptions on the topic whose node answered lately; asks the others again."""
        from rcl_interfaces.srv import GetParameterTypes

        now = time.monotonic()
        subscriptions = Counter((i.node_namespace.rstrip("/") + "/" + i.node_name,
                                 bytes(i.endpoint_gid)[:GUID_PREFIX])
                                for i in self.node.get_subscriptions_info_by_topic(self.topic)
                                if i.node_name != "_NODE_NAME_UNKNOWN_")
        subscribed = {name for name, _ in subscriptions}
        for name in set(self._clients) - subscribed:  # left the graph
            self.node.destroy_client(self._clients.pop(name))
            self._asked.pop(name, None)
            self._answered.pop(name, None)
        for name in subscribed:
            sent, future = self._asked.get(name, (-math.inf, None))
            pending = future is not None and not future.done()
            if now - sent < (self.fresh if pending else self.period):
                continue  # an answer may take up to ``fresh`` s (a loaded machine)
            client = self._clients.get(name)
            if client is None:
                client = self._clients[name] = self.node.create_client(
                    GetParameterTypes, name + "/get_parameter_types")
            if pending:
                client.remove_pending_request(future)  # unanswered for ``fresh`` s: given up
                self._asked[name] = (sent, None)
            if client.service_is_ready():
                future = client.call_async(GetParameterTypes.Request())
                future.add_done_callback(lambda f, name=name, sent=now: self._answer(name, sent, f))
                self._asked[name] = (now, future)
        self._calls += 1
        servers = {name: self._servers(name) for name in subscribed}
        self.shared = sorted(name for name, s in servers.items() if len(s) > 1)
        newest = {name: self._newest(name, s) for name, s in servers.items()}
        return sum(n for (name, prefix), n in subscriptions.items()
                   if now - self._answered.get(name, -math.inf) <= self.fresh
                   and prefix in newest[name])

    def _newest(self, name: str, servers: set[bytes]) -> set[bytes]:
        """Of the participants ``servers`` serving ``name``, those this counter saw last (the
        first call sees them all at once)."""
        seen = {prefix: self._seen.setdefault((name, prefix), self._calls) for prefix in servers}
        return {prefix for prefix, call in seen.items() if call == max(seen.values())}

    def _servers(self, name: str) -> set[bytes]:
        """The participants (GUID prefixes) serving ``name``'s parameter-types service: the
        readers of its request topic, by its DDS name (rmw's ``rq/<node>/<service>Request``)."""
        topic = f"rq{name}/get_parameter_typesRequest"
        return {bytes(i.endpoint_gid)[:GUID_PREFIX]
                for i in self.node.get_subscriptions_info_by_topic(topic, no_mangle=True)}

    def _answer(self, name: str, sent: float, future) -> None:
        if not future.cancelled() and future.exception() is None:
            self._answered[name] = max(sent, self._answered.get(name, -math.inf))

    def close(self) -> None:
        for client in self._clients.values():
            self.node.destroy_client(client)
        self._clients.clear()
        self._asked.clear()


def publisher_gids(node: Node, topic: str) -> dict[str, str]:
    """The live publishers on ``topic`` (a resolved name) in the node's graph: {GID hex: the
    publishing node's fully qualified name}; not those whose node the graph does not know yet."""
    return {bytes(i.endpoint_gid).hex(): (i.node_namespace.rstrip("/") + "/" + i.node_name)
            for i in node.get_publishers_info_by_topic(topic)
            if i.node_name != "_NODE_NAME_UNKNOWN_"}


def publisher_gid(node: Node, topic: str) -> str:
    """The GID (hex) of this node's publisher on ``topic`` (a resolved name), '' until the graph
    shows it (a node with two publishers on the topic, or two nodes of the same name, make it
    ambiguous: the first is taken)."""
    me = node.get_fully_qualified_name()
    return next((gid for gid, name in publisher_gids(node, topic).items() if name == me), "")
