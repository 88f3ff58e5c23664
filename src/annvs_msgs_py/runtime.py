"""What every annvs node's ``main()`` shares: declared, validated parameters and a clean spin.

A bad parameter raises ``ParameterError`` naming it; ``spin_node`` prints that and exits 2, so
``annvs-sim --ros-args -p rate:=-5`` fails at start-up with a message naming ``rate``. Every
float parameter must be finite; ``between`` gives the check of a documented range. Bad ROS
arguments (``-p rate`` without a value, a missing or unparsable ``--params-file``) also exit 2
with one line.
"""

from __future__ import annotations

import array
import math
import re
import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter


class ParameterError(ValueError):
    """A node parameter with a value the node cannot use."""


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
    them, and must be finite; any other type than the default's is a ParameterError naming the
    parameter.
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


def ros_error(err: Exception) -> str:
    """An rcl error message without its C source locations (``, at file.c:123``)."""
    text = re.sub(r",? at /?\S+\.c:\d+", "", str(err))
    return text.removeprefix("failed to initialize rcl: ").strip()
