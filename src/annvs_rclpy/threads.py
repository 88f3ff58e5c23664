"""A node's work outside its executor: on threads of its own (``Apart``, ``ServedApart``, under
the node's lock: ``locked``) or taken on its own tick (``Polled``, ``take_waiting``); and the
DDS threads' niceness (``lower_dds_threads``)."""

from __future__ import annotations

import contextlib
import functools
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.time_source import CLOCK_TOPIC
from rosgraph_msgs.msg import Clock

from annvs_rclpy.rclpy_internals import (
    clock_subscription,
    parameter_override,
    set_clock_subscription,
    take,
    time_source,
    waiting_on,
)


class Polled(CallbackGroup):
    """A callback group that no executor serves: its entities stay out of every wait set and
    their owner takes from them itself. The sim polls its command subscription on its physics
    tick this way, so a flood of commands wakes nothing and costs at most one QoS depth of takes
    per tick (DDS keeps only the newest samples)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_waiting(sub) -> list:
    """The messages waiting in a subscription (a ``Polled`` one: no executor takes them),
    oldest first; the CDR bytes if it is raw."""
    return list(iter(lambda: take(sub), None))


class Apart:
    """A node's work on a thread of its own, apart from its executor (MoveIt Servo runs its
    servo loop apart from its node's callbacks the same way).

    ``body(stopping)`` runs on the thread until it returns; ``stop`` sets ``stopping`` (a
    ``threading.Event``), calls ``wake`` (for a body that waits on something else) and joins.
    An exception in ``body`` ends the node as it would in an executor callback: it is raised
    again on the executor's thread (a guard condition); one raised after ``stop`` or once the
    context is shut down (a publish racing SIGINT) is not an error."""

    def __init__(self, node: Node, name: str, body: Callable[[threading.Event], None],
                 wake: Callable[[], None] | None = None):
        self.node, self.name, self._body, self._wake = node, name, body, wake
        self.stopping = threading.Event()
        self._failure: BaseException | None = None
        self._failed = node.create_guard_condition(self._raise)
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self._body(self.stopping)
        except Exception as err:  # noqa: BLE001 (handed to the executor's thread)
            if not self.stopping.is_set() and self.node.context.ok():
                self._failure = err
                self._failed.trigger()

    def _raise(self) -> None:
        raise RuntimeError(f"{self.name} failed: {self._failure!r}") from self._failure

    def stop(self) -> None:
        """Stop and join the thread (call it without holding a lock the body takes)."""
        self.stopping.set()
        if self._wake is not None:
            self._wake()
        self.thread.join()
        self.node.destroy_guard_condition(self._failed)


def locked(method):
    """Run a callback of the executor's thread under its node's ``lock`` (state it shares with
    the thread of a ``ServedApart``)."""
    @functools.wraps(method)
    def run(self, *args):
        with self.lock:
            return method(self, *args)
    return run


class ServedApart:
    """A subscription served on a thread of its own (``Apart``) instead of by the node's
    executor.

    rclpy's executor rebuilds its wait set from every entity of the node at each wake-up, and a
    message waits behind whatever callback the executor is in; this thread waits on one
    subscription only (a wait set of it, a stop and the SIGINT guard condition) and calls
    ``callback(msg)`` under ``lock`` as soon as a message is taken. The subscription is in a
    ``Polled`` group, so the executor never serves it. ``raw``: the callback gets the message's
    CDR bytes."""

    def __init__(self, node: Node, msg_type, topic: str, callback: Callable[[Any], None], qos,
                 lock: threading.RLock, raw: bool = False):
        self.node, self.callback, self.lock = node, callback, lock
        self.sub = node.create_subscription(msg_type, topic, callback, qos,
                                            callback_group=Polled(), raw=raw)
        self._stop = GuardCondition(None, None, context=node.context)
        self._sigint = SignalHandlerGuardCondition(node.context)
        self.apart = Apart(node, f"serving {topic}", self._serve, wake=self._stop.trigger)

    def _serve(self, stopping: threading.Event) -> None:
        context = self.node.context
        with waiting_on(self.sub, (self._stop, self._sigint), context) as wait:
            while not stopping.is_set() and context.ok():
                ready = wait()
                if stopping.is_set() or not ready:
                    continue
                taken = take(self.sub)
                if taken is not None:
                    with self.lock:
                        self.callback(taken)

    def close(self) -> None:
        """Stop the thread (call it without holding ``lock``), then destroy the subscription."""
        self.apart.stop()
        self.node.destroy_subscription(self.sub)
        self._stop.destroy()
        self._sigint.destroy()


DDS_THREADS = "dds."  # Fast DDS 2.14 names its threads dds.shm.<port>, dds.udp.<port>, dds.ev...


def lower_dds_threads(nice: int) -> None:
    """Raise the niceness of this process's DDS threads to ``nice`` (a lower CPU priority).
    Linux only (elsewhere nothing).

    Those threads take in every sample that arrives, wanted or not, and answer its protocol
    (acknowledgements, heartbeats). Under a command flood on saturated cores they competed with
    the sim's physics thread, which then waited for a core for long stretches at a tick (the
    run-queue delay in /proc/thread-self/schedstat shows it; bench/flood.py). Unloaded,
    niceness changes nothing. Idempotent: call it again for threads started later."""
    with contextlib.suppress(OSError):  # no /proc/self/task: not Linux
        for task in Path("/proc/self/task").iterdir():
            with contextlib.suppress(OSError):  # a thread that has just ended
                if not (task / "comm").read_text().startswith(DDS_THREADS):
                    continue
                tid = int(task.name)
                if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                    os.setpriority(os.PRIO_PROCESS, tid, nice)


class PolledClock:
    """The node's sim time taken from /clock when the node reads its clock (``poll``), not
    served by its executor.

    With ``use_sim_time`` rclpy's TimeSource subscribes /clock and the executor wakes for each
    message (100 a second from annvs-sim) to rebuild its wait set in Python: most of a node's
    executor thread (bench/loop.py). Here that subscription is ``Polled``: ``poll()`` takes the
    newest message waiting (depth 1) and sets the node's clocks from it as the TimeSource
    would. A node polls before it reads the time; its ROS-time timers fire as the polls move
    the time. Make it before ``use_sim_time`` comes on (``rosparams.default_to_sim_time``):
    the TimeSource then keeps this subscription instead of making its own (one given at the
    node's start is replaced). With ``use_sim_time:=false`` given at the start there is none,
    and ``poll`` does nothing; so it does once ``use_sim_time`` is turned off at run time."""

    def __init__(self, node: Node):
        self.source, self.sub = time_source(node), None
        given = parameter_override(node, "use_sim_time")
        if given is not None and given.value is False:  # wall time asked for
            return
        if (served := clock_subscription(self.source)) is not None:
            node.destroy_subscription(served)
        self.sub = node.create_subscription(
            Clock, CLOCK_TOPIC, self.source.clock_callback,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
            callback_group=Polled())
        set_clock_subscription(self.source, self.sub)

    def poll(self) -> None:
        if self.sub is None or clock_subscription(self.source) is not self.sub:
            return
        waiting = take_waiting(self.sub)
        if waiting:
            self.source.clock_callback(waiting[-1])
