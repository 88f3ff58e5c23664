"""Start and stop annvs processes in an isolated ROS 2 graph (there is no ros2 launch on PyPI).

``reserved_domain_id`` locks a ``ROS_DOMAIN_ID`` for a run; ``ros_env`` gives a child environment
with that id, localhost-only discovery (or the subnet's, for several hosts) and annvs's Fast DDS
profile (``fastdds.xml``: shared memory sized for the 1 MB image).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import domain_coordinator

from annvs_rclpy import environment


@contextlib.contextmanager
def reserved_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID in 1..100 that no other annvs run or test on this machine (network
    namespace) holds while the context lasts: ``domain_coordinator`` (ros-jazzy-domain-coordinator,
    as ROS 2's own tests use it) binds TCP port 32768 + id as the lock. The search starts at a
    random id, so successive runs rarely reuse one another's id right away."""
    first = random.SystemRandom().randrange(100)
    count = itertools.count(first)
    with domain_coordinator.domain_id(lambda: next(count) % 100 + 1) as domain_id:
        yield domain_id


_HELD: list = []


def held_domain_id() -> int:
    """A ``reserved_domain_id`` held until this process exits (scripts, run_all)."""
    reservation = reserved_domain_id()
    _HELD.append(reservation)
    return reservation.__enter__()


def ros_env(domain_id: int, base: dict[str, str] | None = None,
            discovery: str = "LOCALHOST") -> dict[str, str]:
    """Environment for a child ROS process in graph ``domain_id``, discovery range
    ``discovery`` (LOCALHOST: this host only; SUBNET: other hosts too)."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    environment.setup(env)  # a value given explicitly wins
    env["PYTHONUNBUFFERED"] = "1"
    return env


def lower_priority(nice: int) -> None:
    """Add ``nice`` to this process's niceness and to its session's scheduling group's.

    With the kernel's autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``, on in
    most distributions) each session is one group and the groups share the CPUs equally whatever
    their processes' niceness: a niced process in a session of its own would still take a full
    group's share. Measured under a command flood on 2 cores: the recorder at nice 10 took
    0.67 cores, the sim 0.33."""
    os.nice(nice)
    with contextlib.suppress(OSError):  # no autogroup (disabled, or not Linux): nice suffices
        group = Path("/proc/self/autogroup")
        now = int(group.read_text().split("nice")[1])
        group.write_text(str(min(19, now + nice)))


class Child(subprocess.Popen):
    """A child process of ``start``: in its own session and process group, its output in
    ``log`` (None: inherited)."""

    def __init__(self, cmd: Sequence[str], env: dict[str, str], log: Path | None = None,
                 nice: int = 0):
        out = open(log, "wb") if log is not None else None  # noqa: SIM115 (closed with the child)
        try:
            super().__init__(list(cmd), env=env, stdout=out,
                             stderr=subprocess.STDOUT if out else None, start_new_session=True,
                             preexec_fn=(lambda: lower_priority(nice)) if nice else None)
        finally:
            if out is not None:
                out.close()
        self.log = log


def start(cmd: Sequence[str], env: dict[str, str], log: Path | None = None,
          nice: int = 0) -> Child:
    """Start ``cmd`` (a ``Child``), output to ``log`` (or inherited), ``nice`` added to its
    niceness (> 0: a lower CPU priority), see ``lower_priority``."""
    return Child(cmd, env, log, nice)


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


def node_command(script: str, params: dict[str, object] | None = None,
                 namespace: str = "") -> list[str]:
    """Command line for an annvs entry script of this environment with ``-p name:=value``; in
    ``namespace`` (``/clock`` remapped into it too, so each system keeps its own clock)."""
    exe = Path(sys.executable).with_name(script)
    cmd = [str(exe)]
    if params or namespace:
        cmd.append("--ros-args")
    for k, v in (params or {}).items():
        cmd += ["-p", f"{k}:={_param_text(v)}"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}", "-r", f"/clock:={namespace}/clock"]
    return cmd


def _param_text(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_param_text(x) for x in v) + "]"
    return str(v)
