"""A node's process: ``spin_node`` inits rclpy, builds the node, spins it until SIGINT or
SIGTERM and shuts down.

``before_shutdown(node)`` (the controller's controlled stop) runs on SIGINT or SIGTERM while the
context is still up: rclpy's own signal handler shuts the context down first, so such a node's
process takes the signals itself (``take_signals``), and a second signal during that stop is
ignored (SIGKILL ends it).

A bad parameter raises ``ParameterError`` naming it while the node is built; ``spin_node``
prints that and exits 2, so ``annvs-sim --ros-args -p rate:=-5`` fails at start-up with a
message naming ``rate``. Bad ROS arguments (``-p rate`` without a value, a missing or
unparsable ``--params-file``) also exit 2 with one line.
"""

from __future__ import annotations

import re
import signal
import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from annvs_msgs_py.params import ParameterError
from annvs_rclpy import environment
from annvs_rclpy.rclpy_internals import RCLError


def spin_node(factory: Callable[[], Node], args: list[str] | None = None,
              before_shutdown: Callable[[Node], None] | None = None) -> None:
    """Init, build the node, spin until SIGINT/SIGTERM, ``before_shutdown(node)``, shut down;
    exit 2 on a bad parameter or bad ROS arguments, with one line naming it. Sets the process's
    ROS environment first (``environment.setup``)."""
    environment.setup()
    options = {}
    if before_shutdown is not None:
        from rclpy.signals import SignalHandlerOptions

        options["signal_handler_options"] = SignalHandlerOptions.NO
        take_signals()
    try:
        rclpy.init(args=args, **options)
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
        if before_shutdown is not None and rclpy.ok():
            for sig in (signal.SIGINT, signal.SIGTERM):  # a second signal: not in the stop
                signal.signal(sig, signal.SIG_IGN)
            before_shutdown(node)
    except RuntimeError:  # rclpy can fail a take that races the SIGINT/SIGTERM shutdown
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def take_signals() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread (rclpy's handler not
    installed): ``rclpy.spin`` returns with the context still up. The executor's wait returns to
    Python at the node's next timer (the controller's watchdog: 20 ms)."""
    def interrupted(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupted)


def ros_error(err: Exception) -> str:
    """An rcl error message without its C source locations (``, at file.c:123``)."""
    text = re.sub(r",? at /?\S+\.c:\d+", "", str(err))
    return text.removeprefix("failed to initialize rcl: ").strip()
