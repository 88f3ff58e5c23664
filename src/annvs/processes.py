"""run_all's child processes: start one node, tell which died and why from its log, wait for a
condition while they live, and linger before stopping them."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from annvs.monitor import SimClock
from annvs.nodes import script as script_of
from annvs_rclpy import launch

STARTUP_TIMEOUT = 30.0  # s of wall time for the nodes to come up and the controller to report
RECORDER_NICE = 10  # the recorder's CPU priority below the loop's: on 2 saturated cores the
# control loop goes first (at equal priority it served half the frames of a moving-target run);
# the recorder buffers, and counts what it drops


def recorder_name() -> str:
    """The recorder's node name in this run: unique, so a killed one's stale match cannot pass."""
    return f"annvs_recorder_{os.getpid()}"


def start_node(args: argparse.Namespace, script: str, params: dict, env: dict) -> launch.Child:
    """Start node ``script`` of this run with ``params``, its log in ``--out``."""
    cmd = launch.node_command(script, params, args.namespace)
    if script == script_of("recorder"):
        cmd += ["-r", f"__node:={recorder_name()}"]
    if args.params_file is not None:
        cmd += ["--params-file", str(args.params_file)]
    return launch.start(cmd, env, args.out / f"{script}.log",
                        nice=RECORDER_NICE if script == script_of("recorder") else 0)


def error_line(log: Path) -> str:
    """The line of a node's log that says why it stopped ('' if none)."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    for pick in (lambda ln: ln.startswith("error:"), lambda ln: "[FATAL]" in ln or
                 "[ERROR]" in ln, lambda ln: True):
        found = [ln for ln in lines if pick(ln)]
        if found:
            return found[-1][:300]
    return ""


def dead(procs: dict) -> str:
    """'' while every child runs, else which one exited, how, and its own error line."""
    for name, p in procs.items():
        if p.poll() is not None:
            why = error_line(p.log) if p.log is not None else ""
            return f"{name} exited with code {p.returncode}" + (f": {why}" if why else "")
    return ""


def wait_for(executor, procs: dict, ready, what: str) -> str:
    """Spin until ``ready()``; '' then, or why not (a child died, STARTUP_TIMEOUT passed)."""
    end = time.monotonic() + STARTUP_TIMEOUT
    while not ready():
        executor.spin_once(timeout_sec=0.05)
        if died := dead(procs):
            return died
        if time.monotonic() > end:
            return f"no {what} within {STARTUP_TIMEOUT:.0f} s"
    return ""


def linger(executor, clock: SimClock, sim_s: float, wall_s: float,
           sim: launch.Child | None = None) -> None:
    """Spin until the sim's clock has advanced ``sim_s`` (a starved sim takes longer than its
    real-time factor says), the sim is gone, or ``wall_s`` of wall time have passed.

    Gone is this run's ``sim`` process exited; a sim run elsewhere (``--nodes``) is gone when its
    /clock has been silent for 1 s. A silence does not tell for this run's own sim: on a loaded
    machine the sim or run_all can stall that long, and the grace must not end early then.
    """
    start, end = clock.now, time.monotonic() + wall_s
    gone = (lambda: sim.poll() is not None) if sim is not None else (
        lambda: time.monotonic() - clock.received > 1.0)
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        if sim_s and (start is None or clock.now - start >= sim_s or gone()):
            return
