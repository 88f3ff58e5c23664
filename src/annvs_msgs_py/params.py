"""Declarative node parameters (ROS-free): one ``Param`` list per node is the single source of
the node's declarations (type, range, read-only, description), of its start-up and live checks,
and (through ``annvs.paramdocs``) of the README's parameter tables and of the shipped
``config/annvs.yaml``.

A parameter is either ``live`` (a running node validates and applies a new value) or read-only
(fixed at start-up): none is accepted and then ignored. Float parameters take integers at
start-up and live (``rate:=500``); every other type mismatch is refused.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any


class ParameterError(ValueError):
    """A node parameter with a value the node cannot use."""


@dataclass(frozen=True)
class Param:
    """One parameter: ``lo``/``hi`` an inclusive range (per element for a list; ROS
    FloatingPointRange / IntegerRange for a scalar), ``check`` a further test that ``expect``
    words (it defaults to the range), ``live`` whether a running node applies a new value."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    check: Callable[[Any], bool] | None = None
    expect: str = ""
    live: bool = False
    choices: tuple[str, ...] = ()
    of: type | None = None  # a list's element type where its default is empty

    @property
    def kind(self) -> type:
        """The element type: float, int, str or bool."""
        if self.of is not None:
            return self.of
        v = self.default[0] if self.is_list else self.default
        return type(v)

    @property
    def is_list(self) -> bool:
        return isinstance(self.default, list | tuple)

    @property
    def constraint(self) -> str:
        """What a valid value is, in words."""
        if self.expect:
            return self.expect
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.kind is bool:
            return "true or false"
        lo = "" if self.lo is None else f"{self.lo:g} <= "
        hi = "" if self.hi is None else f" <= {self.hi:g}"
        each = "each " if self.is_list else ""
        return f"{each}{lo}value{hi}" if lo or hi else ""

    def coerce(self, value: Any) -> Any:
        """``value`` as this parameter's type (integers become floats for a float parameter);
        ParameterError naming the parameter for any other type."""
        items = list(value) if self.is_list and isinstance(value, list | tuple | array.array) \
            else None
        if self.is_list and items is None or not self.is_list and isinstance(
                value, list | tuple | array.array):
            raise self.error(value, f"a {'list' if self.is_list else 'single value'}")
        out = []
        for v in items if self.is_list else [value]:
            if self.kind is float and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            if type(v) is not self.kind:
                raise self.error(value, f"type {self.kind.__name__}")
            out.append(v)
        return out if self.is_list else out[0]

    def validate(self, value: Any) -> Any:
        """The coerced value if it passes the range, the choices and ``check``; else a
        ParameterError naming the parameter and what is expected."""
        value = self.coerce(value)
        items = value if self.is_list else [value]
        ok = all(self._in_range(v) for v in items)
        if ok and self.choices:
            ok = value in self.choices
        if ok and self.check is not None:
            try:
                ok = bool(self.check(value))
            except (TypeError, ValueError, IndexError):
                ok = False
        if not ok:
            raise self.error(value, self.constraint or "valid")
        return value

    def _in_range(self, v: Any) -> bool:
        if self.kind not in (float, int):
            return True
        if isinstance(v, float) and not math.isfinite(v):
            return False
        return (self.lo is None or v >= self.lo) and (self.hi is None or v <= self.hi)

    def error(self, value: Any, expect: str) -> ParameterError:
        return ParameterError(f"parameter '{self.name}' = {value!r}: expected {expect}")


def validate_all(schema: Sequence[Param], values: dict[str, Any]) -> dict[str, Any]:
    """Every value of ``values`` validated against its Param (ParameterError on the first bad
    one, or an unknown name)."""
    by_name = {p.name: p for p in schema}
    out = {}
    for name, value in values.items():
        if name not in by_name:
            raise ParameterError(f"parameter '{name}': unknown")
        out[name] = by_name[name].validate(value)
    return out


def defaults(schema: Sequence[Param]) -> dict[str, Any]:
    return {p.name: list(p.default) if p.is_list else p.default for p in schema}
