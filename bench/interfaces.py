"""The command interfaces through ROS: ``annvs-run --command-interface I --law L`` on the default
scenario (static: time to converge, final error) and on a 5 cm/s circle (mean tracking error
after the transient), and from each run's bag the peak commanded joint acceleration (the largest
change between two consecutive commands over the sim time between them) against
``max_joint_acceleration``. ``--busy N`` runs N busy processes beside (one per core: the loaded
machine of the issue), ``--repeat K`` each run K times.

    .venv/bin/python bench/interfaces.py --json out/interfaces.json
    .venv/bin/python bench/interfaces.py --interfaces forward_velocity --laws jacobian \\
        --motions circular --busy 2 --repeat 4 --json out/interfaces_busy.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from report import Report, add_json_argument

from annvs_bag.bagfile import BagReader
from annvs_bag.plot import COMMANDS, joint_rates, load
from annvs_controller.params import COMMAND_INTERFACES, LAWS
from annvs_msgs_py import topics
from annvs_msgs_py.defaults import MAX_JOINT_ACCELERATION

ROOT = Path(__file__).resolve().parents[1]


def spin(stop) -> None:
    """A busy process: one core's worth of work until ``stop`` is set."""
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def peak_acceleration(bag: str) -> float:
    """max |Δq̇_i| / Δt over consecutive commands of the bag (rad/s²), Δt between the stamps of
    the statuses published right after them (the frame a step answers, the clock's time for a
    hold), not between their receive times (a loaded machine's delivery jitter, which no sender
    can take out): each command is paired with the first status received after it."""
    reader = BagReader(bag)
    commands, statuses = [], []  # (log time ns, index in joint_rates' order) / (log ns, stamp)
    for m in reader.messages():
        if topics.match(m.topic, COMMANDS):
            commands.append(m.log_time)
        elif topics.match(m.topic, (topics.SERVO_STATUS,)):
            msg = deserialize_message(m.data, DiagnosticArray)
            statuses.append((m.log_time, msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))
    _, Q = joint_rates(load(bag))
    log = np.array([s for s, _ in statuses])
    after = np.searchsorted(log, np.array(commands), side="left")
    keep = after < len(statuses)
    t = np.array([statuses[i][1] for i in after[keep]])
    dQ, dt = np.abs(np.diff(Q[keep], axis=0)).max(axis=1), np.diff(t)
    ok = dt > 1e-4  # a status at the same instant: a stop's last zero after its ramp
    return float((dQ[ok] / dt[ok]).max())


def run(interface: str, law: str, motion: str, out: Path) -> dict:
    """One annvs-run and what its summary and bag say."""
    extra = ["--target-motion", "circular", "--target-speed", "0.05", "--max-time", "15"] \
        if motion == "circular" else ["--max-time", "30"]
    t0 = time.perf_counter()
    proc = subprocess.run([str(ROOT / ".venv/bin/annvs-run"), "--law", law, "--command-interface",
                           interface, "--out", str(out), "--no-progress", "--image-rate", "0",
                           *extra], capture_output=True, text=True, timeout=300)
    s = json.loads((out / "summary.json").read_text())
    tracking = s.get("tracking") or {}
    return {"interface": interface, "law": law, "motion": motion, "returncode": proc.returncode,
            "outcome": s["outcome"], "time_to_converge_s": s.get("time_to_converge_s"),
            "final_error_px": s.get("final_error_px"),
            "mean_tracking_error_px": tracking.get("mean_error_px"),
            "peak_acceleration": peak_acceleration(s["bag"]), "wall_s": time.perf_counter() - t0}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--interfaces", nargs="+", choices=COMMAND_INTERFACES,
                   default=list(COMMAND_INTERFACES))
    p.add_argument("--laws", nargs="+", choices=LAWS, default=list(LAWS))
    p.add_argument("--motions", nargs="+", choices=["static", "circular"],
                   default=["static", "circular"])
    p.add_argument("--busy", type=int, default=0, help="busy processes beside the runs")
    p.add_argument("--repeat", type=int, default=1)
    add_json_argument(p)
    a = p.parse_args()
    stop = multiprocessing.Event()
    hogs = [multiprocessing.Process(target=spin, args=(stop,)) for _ in range(a.busy)]
    for h in hogs:
        h.start()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(a.repeat):
                for interface in a.interfaces:
                    for law in a.laws:
                        for motion in a.motions:
                            out = Path(tmp) / f"{interface}-{law}-{motion}-{k}"
                            rows.append(run(interface, law, motion, out))
    finally:
        stop.set()
        for h in hogs:
            h.join()
    rep = Report("interfaces")
    rep.table("runs" if not a.busy else "busy", [
        ("interface", "s"), ("law", "s"), ("target", "s"), ("outcome", "s"),
        ("converged in (s)", "s"), ("final error (px)", ".2f"),
        ("mean tracking error (px)", "s"), ("peak acceleration (rad/s²)", ".2f")],
        [(r["interface"], r["law"], r["motion"], r["outcome"],
          f"{r['time_to_converge_s']:.2f}" if r["time_to_converge_s"] else "—",
          r["final_error_px"], f"{r['mean_tracking_error_px']:.2f}"
          if r["mean_tracking_error_px"] is not None else "—", r["peak_acceleration"])
         for r in rows])
    rep.note(f"max_joint_acceleration {MAX_JOINT_ACCELERATION:g} rad/s^2; {a.busy} busy "
             f"processes beside; default scenario; circle 5 cm/s, 15 s")
    rep.data["extra"]["runs"] = rows
    rep.write(a.json)


if __name__ == "__main__":
    main()
