"""Start and stop annvs processes in an isolated ROS 2 graph (there is no ros2 launch on PyPI).

``ros_env`` gives a child environment with its own ``ROS_DOMAIN_ID``, localhost-only discovery
and annvs's Fast DDS profile (``fastdds.xml``: shared memory sized for the 1 MB image).
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from annvs_msgs_py import FASTDDS_PROFILE


def free_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..232 drawn from the OS's entropy (parallel runs rarely collide)."""
    return random.SystemRandom().randint(1, 232)


def ros_env(domain_id: int | None = None, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child ROS process in an isolated, localhost-only graph."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(free_domain_id() if domain_id is None else domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)  # one given explicitly wins
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start(
    cmd: Sequence[str], env: dict[str, str], log: Path | None = None
) -> subprocess.Popen:
    """Start ``cmd`` in its own process group, output to ``log`` (or inherited)."""
    out = open(log, "wb") if log is not None else None  # noqa: SIM115 (closed with the child)
    try:
        return subprocess.Popen(
            list(cmd), env=env, stdout=out, stderr=subprocess.STDOUT if out else None,
            start_new_session=True,
        )
    finally:
        if out is not None:
            out.close()


def stop(proc: subprocess.Popen, timeout: float = 5.0) -> int:
    """SIGINT, then SIGTERM, then SIGKILL the process group, ``timeout`` s apart; returncode."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            continue
    with contextlib.suppress(ProcessLookupError, PermissionError):  # the rest of the group
        os.killpg(proc.pid, signal.SIGKILL)
    return proc.wait()


def node_command(script: str, params: dict[str, object] | None = None) -> list[str]:
    """Command line for an annvs entry script of this environment with ``-p name:=value``."""
    exe = Path(sys.executable).with_name(script)
    cmd = [str(exe)]
    if params:
        cmd.append("--ros-args")
        for k, v in params.items():
            cmd += ["-p", f"{k}:={_param_text(v)}"]
    return cmd


def _param_text(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_param_text(x) for x in v) + "]"
    return str(v)
