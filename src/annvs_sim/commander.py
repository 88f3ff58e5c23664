"""One commander at a time (ROS-free): which joint commands the sim obeys, and how.

A command carries its publisher's identity: the DDS GID of the publisher, in hex, in
``header.frame_id`` (``annvs_rclpy.graph.publisher_gid``). The sim checks that identity
against the ROS graph: it must be the GID of a live publisher on the sim's command topic (of the
node named ``commander``, if set). The first such publisher becomes the commander; every other
publisher's commands are rejected and counted until the commander's publisher leaves the graph.
This stops accidents (a second controller, a test script, ``ros2 topic pub``, a bag replay, a
robot in another namespace remapped wrongly), not an attacker, who can copy the identity from
the commands it sees: that takes DDS security, which the PyPI Fast DDS build does not have.

A command stamped more than ``timeout`` before (or after) the sim's time is stale; the velocity
vector is scaled as a whole to the joint speed limits (its direction kept); one beyond
``reject_factor`` times the limits is rejected, not scaled.

ros2_control's command topics carry no identity: there ``SolePublisher`` holds the arm while
more than one publisher is on the topic.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable

import numpy as np

GRAPH_PERIOD = 0.5  # s of wall time a graph look-up is reused for
LOOKUP_PERIOD = 0.02  # s of wall time between two look-ups for an unknown identity (floods)


class CommandError(ValueError):
    """A command the sim does not obey; ``kind`` counts it: unidentified (no live publisher's
    identity), foreign (another publisher than the commander), stale, excessive; on
    ros2_control's topics also contested (``SolePublisher``), refused (by a controller model,
    ``annvs_sim.controllers``) and malformed."""

    def __init__(self, kind: str, reason: str):
        super().__init__(reason)
        self.kind = kind


class Commander:
    """Decides on each command. ``publishers()`` gives the live publishers on the command topic
    as {GID hex: node's fully qualified name}; ``name`` is the node to obey ('' = the first
    identified one); ``qd_max`` (6,) the joint speed limits (rad/s); a graph look-up is reused
    for ``graph_period`` s (wall), one for an unknown identity for LOOKUP_PERIOD."""

    def __init__(self, publishers: Callable[[], dict[str, str]], qd_max: np.ndarray,
                 timeout: float, name: str = "", reject_factor: float = 10.0,
                 graph_period: float = GRAPH_PERIOD):
        self.publishers, self.name = publishers, name
        self.qd_max, self.timeout, self.reject_factor = np.asarray(qd_max, float), timeout, \
            reject_factor
        self.gid = ""  # the commander's publisher
        self.node = ""  # and its node
        self.counts: Counter[str] = Counter()
        self._graph: dict[str, str] = {}
        self._graph_wall, self.graph_period = -np.inf, graph_period

    def _live(self, fresh: bool) -> dict[str, str]:
        wall = time.monotonic()
        if wall - self._graph_wall > (min(LOOKUP_PERIOD, self.graph_period) if fresh
                                         else self.graph_period):
            self._graph, self._graph_wall = self.publishers(), wall
        return self._graph

    def identify(self, gid: str) -> None:
        """Pass if ``gid`` is the commander: the first identified publisher becomes it, another
        one only once the commander's publisher has left the graph; else CommandError."""
        if gid and gid == self.gid:
            return
        live = self._live(gid not in self._graph)
        if gid not in live:
            raise CommandError("unidentified", f"identity {gid[:12] or '(none)'}... is no "
                               "live publisher on the command topic")
        if self.name and live[gid] != self.name:
            raise CommandError("foreign", f"from {live[gid]}, not the commander {self.name}")
        if self.gid and self.gid in live:
            raise CommandError("foreign", f"from {live[gid]}: the commander is {self.node}")
        self.gid, self.node = gid, live[gid]

    def admit(self, gid: str, stamp: float, now: float) -> None:
        """Pass a command's identity and age (read from its header, before the body is decoded:
        a flood of foreign or stale commands is rejected without decoding), or CommandError
        (counted by kind)."""
        try:
            self.identify(gid)
            if abs(now - stamp) > self.timeout:
                raise CommandError("stale", f"stamped t={stamp:.3f} s at sim time "
                                   f"{now:.3f} s (command_max_age {self.timeout:g} s)")
        except CommandError as err:
            self.counts[err.kind] += 1
            raise

    def ratio(self, qd: np.ndarray) -> float:
        """The largest ratio of ``|qd|`` to the joint speed limits, or CommandError
        (excessive, counted) beyond ``reject_factor``."""
        s = float(np.max(np.abs(qd) / self.qd_max))
        if s > self.reject_factor:
            self.counts["excessive"] += 1
            raise CommandError("excessive", f"{s:.3g} times the joint speed limits "
                               f"(> {self.reject_factor:g})")
        return s

    def limit(self, qd: np.ndarray) -> np.ndarray:
        """The velocity to obey for an admitted command's ``qd``, or CommandError (excessive);
        counts it as accepted."""
        s = self.ratio(qd)
        self.counts["accepted"] += 1
        return qd / s if s > 1.0 else qd

    def check(self, gid: str, stamp: float, now: float, qd: np.ndarray) -> np.ndarray:
        """``admit`` and ``limit`` in one: the velocity to obey, or CommandError."""
        self.admit(gid, stamp, now)
        return self.limit(qd)


class SolePublisher:
    """The one-commander rule on a command topic whose messages name no publisher (ros2_control's:
    a Float64MultiArray has no header, a streamed JointTrajectory an empty one). While more than
    one publisher is on the topic the arm is held; after the others leave it stays held until
    the next command, which then can only be the one publisher's. ``publishers()`` counts the
    topic's live publishers; a look-up is reused for ``graph_period`` s (wall)."""

    def __init__(self, publishers: Callable[[], int], counts: Counter[str],
                 graph_period: float = GRAPH_PERIOD):
        self.publishers, self.counts, self.graph_period = publishers, counts, graph_period
        self.count = 0
        self.held = False
        self._wall = -np.inf

    def update(self) -> str:
        """Look at the graph (at most once a ``graph_period``); what changed: 'contested' (a
        second publisher appeared: the arm is held from now), 'alone' (back to one or none:
        held until the next command) or ''."""
        wall = time.monotonic()
        if wall - self._wall <= self.graph_period:
            return ""
        before, (self.count, self._wall) = self.count, (self.publishers(), wall)
        if self.count > 1 >= before:
            self.held = True
            return "contested"
        return "alone" if before > 1 >= self.count else ""

    def admit(self) -> None:
        """Pass a command (it ends a hold) unless the topic has more than one publisher:
        CommandError (contested, counted)."""
        if self.count > 1:
            self.counts["contested"] += 1
            raise CommandError("contested", f"{self.count} publishers on the command topic: "
                               "the arm is held until one is left and it commands again")
        self.held = False
