"""What every annvs node's ``main()`` shares: declared, validated parameters and a clean spin.

A bad parameter raises ``ParameterError`` naming it; ``spin_node`` prints that and exits 2, so
``annvs-sim --ros-args -p rate:=-5`` fails at start-up with a message naming ``rate``. Bad ROS
arguments (``-p rate`` without a value, a missing or unparsable ``--params-file``) also exit 2
with one line. ``declare_schema`` declares a node's ``annvs_msgs_py.params`` schema (typed,
ranged, read-only unless live); ``on_live_change`` validates live values and hands them to the
node.
"""

from __future__ import annotations

import array
import contextlib
import functools
import math
import os
import re
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy._rclpy_pybind11 import RCLError
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerGuardCondition

from annvs_msgs_py.params import Param, ParameterError

__all__ = ["ParameterError", "Throttle", "declare", "declare_schema", "on_live_change",
           "spin_node"]
INT_MAX = 2**63 - 1


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS descriptor of ``p``: statically typed, ranged (scalars), read-only unless live."""
    d = ParameterDescriptor(name=p.name, description=p.description,
                            additional_constraints=p.constraint, read_only=not p.live)
    if not p.is_list and (p.lo is not None or p.hi is not None):
        if p.kind is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if p.lo is None else float(p.lo),
                to_value=math.inf if p.hi is None else float(p.hi), step=0.0)]
        elif p.kind is int:
            d.integer_range = [IntegerRange(
                from_value=-INT_MAX if p.lo is None else int(p.lo),
                to_value=INT_MAX if p.hi is None else int(p.hi), step=1)]
    return d


def declare_schema(node: Node, schema: list[Param]) -> dict[str, Any]:
    """Declare every parameter of ``schema``; their start-up values, validated (ParameterError
    naming the first bad one; integers given for float parameters become floats)."""
    values = {}
    for p in schema:
        override = node._parameter_overrides.get(p.name)
        value = p.validate(p.default if override is None else override.value)
        if override is not None:
            node._parameter_overrides[p.name] = Parameter(p.name, value=value)
        default = list(p.default) if p.is_list else p.default
        node.declare_parameter(p.name, default, descriptor(p))
        values[p.name] = value
    return values


def on_live_change(node: Node, schema: list[Param],
                   apply: Callable[[dict[str, Any]], None]) -> None:
    """Accept a set_parameters request only if every value passes its Param (integers for float
    parameters are taken as floats) and ``apply(changes)`` does not raise ValueError, whose
    text is then the reason of the refusal. Read-only ones rclpy refuses itself."""
    by_name = {p.name: p for p in schema}

    def as_floats(params: list[Parameter]) -> list[Parameter]:
        out = []
        for q in params:
            p = by_name.get(q.name)
            if p is not None and p.kind is float and q.type_ in (
                    Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
                q = Parameter(q.name, value=p.coerce(q.value))
            out.append(q)
        return out

    def on_set(params: list[Parameter]) -> SetParametersResult:
        try:
            changes = {q.name: by_name[q.name].validate(q.value) for q in params
                       if q.name in by_name}
            if changes:
                apply(changes)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(as_floats)
    node.add_on_set_parameters_callback(on_set)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    check: Callable[[Any], bool] | None = None,
    expect: str = "",
) -> Any:
    """Declare a parameter with a description, read it, and check it (``expect`` says what).

    A float parameter (or list of floats) also takes integers (``rate:=500``), as a user types
    them; any other type than the default's is a ParameterError naming the parameter.
    """
    floats = isinstance(default, float) or (
        isinstance(default, list) and default and isinstance(default[0], float))
    node.declare_parameter(name, default, ParameterDescriptor(
        description=description, dynamic_typing=floats))
    value = node.get_parameter(name).value
    if floats:
        value = _as_floats(name, value, isinstance(default, list), expect)
    if check is not None:
        try:
            ok = bool(check(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError(f"parameter '{name}' = {value!r}: expected {expect or 'valid'}")
    return value


def _as_floats(name: str, value: Any, is_list: bool, expect: str) -> Any:
    items = list(value) if is_list and isinstance(value, list | tuple | array.array) else [value]
    if (is_list and not isinstance(value, list | tuple | array.array)) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in items):
        raise ParameterError(f"parameter '{name}' = {value!r}: expected "
                             f"{expect or ('a list of numbers' if is_list else 'a number')}")
    floats = [float(v) for v in items]
    if not all(math.isfinite(v) for v in floats):
        raise ParameterError(f"parameter '{name}' = {value!r}: expected finite values"
                             f"{' (' + expect + ')' if expect else ''}")
    return floats if is_list else floats[0]


def between(lo: float, hi: float, lo_open: bool = False) -> tuple[Callable[[Any], bool], str]:
    """``check`` and ``expect`` of ``declare`` for a number in [lo, hi] (or (lo, hi])."""
    def check(v: Any) -> bool:
        return math.isfinite(v) and (lo < v if lo_open else lo <= v) and v <= hi

    def text(x: float) -> str:
        return f"{x:g}" if isinstance(x, float) else str(x)
    return check, f"{text(lo)} {'<' if lo_open else '<='} value <= {text(hi)}"


def default_to_sim_time(node: Node) -> None:
    """Make ``use_sim_time`` true unless the command line or a params file set it."""
    if "use_sim_time" not in node._parameter_overrides:
        node.set_parameters([Parameter("use_sim_time", value=True)])


def spin_node(factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Init, build the node, spin until SIGINT/SIGTERM, shut down; exit 2 on a bad parameter or
    bad ROS arguments, with one line naming it."""
    try:
        rclpy.init(args=args)
    except RCLError as err:
        print(f"error: bad ROS arguments: {ros_error(err)}", file=sys.stderr, flush=True)
        sys.exit(2)
    try:
        node = factory()
    except (ParameterError, rclpy.exceptions.ParameterException) as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # rclpy can fail a take that races the SIGINT/SIGTERM shutdown
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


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
    waiting = []
    with sub.handle:
        while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            waiting.append(taken[0])
    return waiting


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
        sub, context = self.sub, self.node.context
        with context.handle, sub.handle, self._stop.handle, self._sigint.handle:
            wait_set = _rclpy.WaitSet(1, 2, 0, 0, 0, 0, context.handle)
            while not stopping.is_set() and context.ok():
                wait_set.clear_entities()
                wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._stop.handle)
                wait_set.add_guard_condition(self._sigint.handle)
                wait_set.wait(-1)
                if stopping.is_set() or not wait_set.get_ready_entities("subscription"):
                    continue
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is not None:
                    with self.lock:
                        self.callback(taken[0])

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
    the sim's physics thread, which then waited for a core for up to 0.75 s at a tick
    (measured: the run-queue delay in /proc/thread-self/schedstat). Unloaded, niceness changes
    nothing. Idempotent: call it again for threads started later."""
    with contextlib.suppress(OSError):  # no /proc/self/task: not Linux
        for task in Path("/proc/self/task").iterdir():
            with contextlib.suppress(OSError):  # a thread that has just ended
                if not (task / "comm").read_text().startswith(DDS_THREADS):
                    continue
                tid = int(task.name)
                if os.getpriority(os.PRIO_PROCESS, tid) < nice:
                    os.setpriority(os.PRIO_PROCESS, tid, nice)


class Throttle:
    """Log lines rate-limited per ``key``: at most one per ``period`` s (wall), the next one
    saying how many were left out. rclpy's own ``throttle_duration_sec`` finds its caller with
    ``inspect`` (reading the source file) on every call, even a suppressed one: ~1 ms each, so a
    flood of bad input cost the sim its real time in log calls that printed nothing."""

    def __init__(self, logger, period: float = 1.0):
        self.logger, self.period = logger, period
        self._last: dict[str, float] = {}
        self.suppressed: Counter[str] = Counter()

    def due(self, key: str) -> bool:
        """True (and the line counts as logged) if a line of ``key`` may be logged now."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < self.period:
            self.suppressed[key] += 1
            return False
        self._last[key] = now
        return True

    def log(self, key: str, text: str, level: str = "warning") -> None:
        """Log ``text`` at ``level`` unless a line of ``key`` was logged less than ``period``
        ago."""
        if self.due(key):
            n = self.suppressed.pop(key, 0)
            getattr(self.logger, level)(text + (f" (and {n} more since the last)" if n else ""))

    def warning(self, key: str, text: str) -> None:
        self.log(key, text, "warning")


class LiveSubscribers:
    """The subscriptions on ``topic`` (a resolved name) whose node is alive, not only matched.

    A SIGKILLed process's subscriptions stay matched, and its node in the graph, until its DDS
    participant's lease runs out (20 s with Fast DDS's default): ``get_subscription_count``
    counts them. Here a subscription counts only while its node answers: every ``period`` s each
    subscribed node is asked for its parameter types (the parameter service every rclpy and
    rclcpp node has), and it counts if a request sent in the last ``fresh`` s was answered. The
    answers arrive through the node's executor, so ``count`` must be called from a node that
    spins (it is: the controller asks on every frame while it waits)."""

    def __init__(self, node: Node, topic: str, period: float = 0.5, fresh: float = 2.0):
        self.node, self.topic, self.period, self.fresh = node, topic, period, fresh
        self._clients: dict[str, Any] = {}
        self._asked: dict[str, tuple[float, Any]] = {}  # node -> (sent, pending future)
        self._answered: dict[str, float] = {}  # node -> when its last answered request was sent

    def count(self) -> int:
        """Subscriptions on the topic whose node answered lately; asks the others again."""
        from rcl_interfaces.srv import GetParameterTypes

        now = time.monotonic()
        subscribed = Counter(i.node_namespace.rstrip("/") + "/" + i.node_name
                             for i in self.node.get_subscriptions_info_by_topic(self.topic)
                             if i.node_name != "_NODE_NAME_UNKNOWN_")
        for name in set(self._clients) - set(subscribed):  # left the graph
            self.node.destroy_client(self._clients.pop(name))
            self._asked.pop(name, None)
            self._answered.pop(name, None)
        for name in subscribed:
            sent, future = self._asked.get(name, (-math.inf, None))
            if now - sent < self.period:
                continue
            client = self._clients.get(name)
            if client is None:
                client = self._clients[name] = self.node.create_client(
                    GetParameterTypes, name + "/get_parameter_types")
            if future is not None and not future.done():
                client.remove_pending_request(future)  # unanswered: given up
                self._asked[name] = (sent, None)
            if client.service_is_ready():
                future = client.call_async(GetParameterTypes.Request())
                future.add_done_callback(lambda f, name=name, sent=now: self._answer(name, sent, f))
                self._asked[name] = (now, future)
        return sum(n for name, n in subscribed.items()
                   if now - self._answered.get(name, -math.inf) <= self.fresh)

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


def ros_error(err: Exception) -> str:
    """An rcl error message without its C source locations (``, at file.c:123``)."""
    text = re.sub(r",? at /?\S+\.c:\d+", "", str(err))
    return text.removeprefix("failed to initialize rcl: ").strip()
