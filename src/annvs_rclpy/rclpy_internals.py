"""The parts of rclpy's internals annvs uses, where rclpy 7 (Jazzy) has no public API: every
use of them is here, so that an rclpy upgrade that moves them breaks this module alone.

- A node's parameter overrides (``Node._parameter_overrides``: ``-p``, ``--params-file`` and the
  constructor's ``parameter_overrides``). rclpy reads them only inside ``declare_parameter``;
  annvs validates an override (an integer given for a float becomes a float) before declaring
  the parameter with it, and asks whether ``use_sim_time`` was given at all.
- ``RCLError``, what ``rclpy.init`` raises on bad ROS arguments, defined in rclpy's C extension.
- Waiting on one subscription and taking its messages outside an executor: what rclpy's
  executor and ``rclpy.wait_for_message`` do with the C extension's wait set and the
  subscription handle's ``take_message``.
- A node's TimeSource (``Node._time_source``) and its /clock subscription
  (``TimeSource._clock_sub``), which ``threads.PolledClock`` replaces by a polled one.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from rclpy.context import Context
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.time_source import TimeSource

RCLError = _rclpy.RCLError


def parameter_override(node: Node, name: str) -> Parameter | None:
    """The value given for parameter ``name`` at the node's start, None if none was."""
    return node._parameter_overrides.get(name)  # noqa: SLF001 (no public API, see above)


def replace_override(node: Node, parameter: Parameter) -> None:
    """Make ``parameter`` the value the node's ``declare_parameter`` of its name will take."""
    node._parameter_overrides[parameter.name] = parameter  # noqa: SLF001 (no public API)


def drop_override(node: Node, name: str) -> None:
    """Forget the value given for parameter ``name`` at the node's start (its default then)."""
    node._parameter_overrides.pop(name, None)  # noqa: SLF001 (no public API)


def take(sub: Subscription) -> Any | None:
    """The oldest message waiting in ``sub`` (its CDR bytes if it is raw), None if none is."""
    with sub.handle:
        taken = sub.handle.take_message(sub.msg_type, sub.raw)
    return None if taken is None else taken[0]


@contextlib.contextmanager
def waiting_on(sub: Subscription, guards: Sequence[GuardCondition],
               context: Context) -> Iterator[Callable[[], bool]]:
    """Hold ``sub``, ``guards`` and ``context`` (none is destroyed meanwhile) and give
    ``wait()``: it blocks until ``sub`` has a message or a guard condition is triggered, and
    says whether ``sub`` is ready."""
    with contextlib.ExitStack() as held:
        for entity in (context, sub, *guards):
            held.enter_context(entity.handle)
        wait_set = _rclpy.WaitSet(1, len(guards), 0, 0, 0, 0, context.handle)

        def wait() -> bool:
            wait_set.clear_entities()
            wait_set.add_subscription(sub.handle)
            for guard in guards:
                wait_set.add_guard_condition(guard.handle)
            wait_set.wait(-1)
            return bool(wait_set.get_ready_entities("subscription"))

        yield wait


def time_source(node: Node) -> TimeSource:
    """The node's TimeSource (``Node._time_source``): it feeds /clock to the node's clocks."""
    return node._time_source  # noqa: SLF001 (no public API, see above)


def clock_subscription(source: TimeSource) -> Subscription | None:
    """The /clock subscription ``source`` made when ``use_sim_time`` came on (None: wall time)."""
    return source._clock_sub  # noqa: SLF001 (no public API, see above)


def set_clock_subscription(source: TimeSource, sub: Subscription) -> None:
    """Make ``sub`` the /clock subscription ``source`` destroys when ``use_sim_time`` goes off."""
    source._clock_sub = sub  # noqa: SLF001 (no public API, see above)
