"""A node's parameters as ROS parameters: ``declare_schema`` declares a node's
``annvs_msgs_py.params`` schema (typed, ranged, read-only unless live) and validates the start-up
values; ``on_live_change`` validates live values and hands them to the node; ``declare`` (with
``between``) declares one parameter outside a schema, described and checked. A bad value raises
``ParameterError`` naming it (``spin.spin_node`` turns that into exit 2).
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from annvs_msgs_py.params import Param, ParameterError
from annvs_rclpy.rclpy_internals import drop_override, parameter_override, replace_override

INT_MAX = 2**63 - 1
ARRAY_TYPES = {str: Parameter.Type.STRING_ARRAY, float: Parameter.Type.DOUBLE_ARRAY,
               int: Parameter.Type.INTEGER_ARRAY, bool: Parameter.Type.BOOL_ARRAY}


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
        override = parameter_override(node, p.name)
        if p.is_list and override is not None and override.type_ is Parameter.Type.NOT_SET:
            p.validate([])  # '[]' (a params file's, the command line's) carries no type, and
            drop_override(node, p.name)  # rclpy cannot type it: where valid, the default's
            override = None
        value = p.validate(p.default if override is None else override.value)
        if override is not None:
            replace_override(node, Parameter(p.name, value=value))
        default = list(p.default) if p.is_list else p.default
        if p.is_list and not default:  # an empty default says no type: declare the type
            default = ARRAY_TYPES[p.kind] if override is None else value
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
    if parameter_override(node, "use_sim_time") is None:
        node.set_parameters([Parameter("use_sim_time", value=True)])
