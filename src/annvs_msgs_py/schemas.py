"""Message schemas for MCAP / rosbag2: the full ``ros2msg`` definition text of a ROS 2 type.

rosbag2 (``LocalMessageDefinitionSource``) stores a type as its ``.msg`` text followed by each
dependency, depth first in sorted order, each once, after a two-line delimiter: 80 ``=`` and
``MSG: pkg/Type``. The ``.msg`` files come from ``<share>/<pkg>/msg/`` of the installed
wheels, located with ament_index. The type hash (``RIHS01_...``) comes from the ``.json`` type
description shipped beside each ``.msg``.
"""

from __future__ import annotations

import importlib
import json
import os
import re
from functools import cache
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

DELIMITER = "=" * 80
PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")


class SchemaError(LookupError):
    """A type whose ``.msg`` definition cannot be found or understood."""


def split_type(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (``pkg``, ``Type``)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg" or len(parts) == 2:
        return parts[0], parts[-1]
    raise SchemaError(f"not a message type name: {type_name!r}")


def _share_file(type_name: str, suffix: str) -> Path:
    pkg, name = split_type(type_name)
    try:
        share = Path(get_package_share_directory(pkg))
    except (PackageNotFoundError, ValueError) as err:
        hint = "" if os.environ.get("AMENT_PREFIX_PATH") else (
            " (AMENT_PREFIX_PATH is unset: annvs_rclpy.environment.setup() sets it)")
        raise SchemaError(f"package of {type_name!r} not found in the ament index{hint}") \
            from err
    path = share / "msg" / f"{name}{suffix}"
    if not path.is_file():
        raise SchemaError(f"no {path.name} for {type_name!r} in {share / 'msg'}")
    return path


@cache
def msg_text(type_name: str) -> str:
    """The ``.msg`` file of a type, verbatim."""
    return _share_file(type_name, ".msg").read_text(encoding="utf-8")


def dependencies(text: str, package: str) -> list[str]:
    """Sorted non-primitive field types of a ``.msg`` text as ``pkg/Type``."""
    deps = set()
    for field_type in _FIELD_TYPE.findall(text):
        if field_type in PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


@cache
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition of ``type_name`` with its dependencies, as rosbag2 writes it."""
    seen: set[str] = set()

    def append(name: str) -> str:
        text = msg_text(name)
        out = text
        for dep in dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{DELIMITER}\nMSG: {dep}\n" + append(dep)
        return out

    return append(type_name)


@cache
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of a type, "" when no ``.json`` is shipped."""
    pkg, name = split_type(type_name)
    try:
        path = _share_file(type_name, ".json")
    except SchemaError:
        return ""
    full = f"{pkg}/msg/{name}"
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


@cache
def has_header(type_name: str) -> bool:
    """True when the first field of the type is a ``std_msgs/Header`` (its stamp leads the CDR)."""
    pkg = split_type(type_name)[0]
    for line in msg_text(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if "=" in line.split(None, 1)[-1]:  # a constant, not a field
            continue
        full = field_type if "/" in field_type else f"{pkg}/{field_type}"
        return full == "std_msgs/Header"
    return False


def message_class(type_name: str) -> type:
    """The Python message class of ``pkg/msg/Type`` (``importlib`` of ``pkg.msg``)."""
    pkg, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as err:
        raise SchemaError(f"message type {type_name!r} is not installed") from err
