"""The sim and the recorder under a /joint_command flood from other processes.

    .venv/bin/python bench/flood.py [--rate 40000] [--seconds 5] [--publishers 2] [--json F]

Starts annvs-sim (real_time_factor 1) and annvs-record (10 nice levels below, as run_all does)
in a fresh ROS graph, then
``--publishers`` processes that together send ``--rate`` valid zero-velocity JointState commands
per second on /joint_command for ``--seconds`` (serialized once, published as bytes: the
fastest a Python process can send). A bench node follows /joint_states: the sim's
real-time factor during the flood (1 - the sim time lost, from the last /joint_states before the
flood to the first one a second after it, per wall second of flood) and the largest wall-clock
gap between two /joint_states as the bench receives them. Then the bag is read back: commands
sent, recorded, and the drops the recorder itself reported (its end-of-run counts), and the CPU
share of the sim and the recorder during the flood.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from annvs.processes import RECORDER_NICE
from annvs_bag.bagfile import BagReader
from annvs_msgs_py import topics
from annvs_msgs_py.cdr import header_stamp_ns
from annvs_rclpy import launch

COMMAND = topics.resolve(topics.JOINT_COMMAND)  # the recorder matches absolute names


def publish(rate: float, seconds: float, start: float) -> None:
    """Flood process: at the common ``start`` (epoch s), ``rate * seconds`` commands."""
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from annvs_msgs_py import qos

    rclpy.init()
    node = rclpy.create_node("bench_flood")
    pub = node.create_publisher(JointState, topics.JOINT_COMMAND, qos.STREAM)
    end = time.monotonic() + 30
    while pub.get_subscription_count() < 2 and time.monotonic() < end:  # sim and recorder
        time.sleep(0.01)
    msg = serialize_message(JointState(name=list(topics.JOINT_NAMES), position=[0.0] * 6,
                                       velocity=[0.0] * 6, effort=[0.0] * 6))  # sent as CDR
    time.sleep(max(0.0, start - time.time()))
    n, total = 0, int(rate * seconds)
    t0 = time.monotonic()
    while n < total:
        due = int((time.monotonic() - t0) * rate) + 1
        while n < min(due, total):
            pub.publish(msg)
            n += 1
        time.sleep(0.001)
    print(f"{n} {time.monotonic() - t0:.6f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def run(rate: float, seconds: float, publishers: int, tmp: Path, src: Path | None = None) -> dict:
    """One flood; the sim and the recorder run the code in ``src`` (a ``src`` folder of another
    checkout, for a before/after comparison in one run) or this environment's."""
    import rclpy
    from sensor_msgs.msg import JointState

    from annvs_msgs_py import qos

    env = launch.ros_env(launch.held_domain_id())
    os.environ.update(env)
    nodes_env = dict(env, PYTHONPATH=str(src)) if src else env
    bag = tmp / "bag"
    rec = launch.start(launch.node_command("annvs-record", {
        "output": str(bag), "include": f"^{re.escape(COMMAND)}$"}), nodes_env, tmp / "rec.log",
        nice=RECORDER_NICE)  # below the sim, as run_all starts it
    sim = launch.start(launch.node_command("annvs-sim"), nodes_env, tmp / "sim.log")
    rclpy.init()
    node = rclpy.create_node("bench_flood_observer")
    seen: list[tuple[float, float]] = []  # (wall s, sim s) of each /joint_states
    node.create_subscription(JointState, topics.JOINT_STATES, lambda raw: seen.append(
        (time.monotonic(), header_stamp_ns(raw) * 1e-9)), qos.STREAM, raw=True)
    start = time.time() + 5.0
    pubs = [subprocess.Popen([sys.executable, __file__, "--publish", str(rate / publishers),
                              str(seconds), str(start)], env=env, stdout=subprocess.PIPE,
                             text=True) for _ in range(publishers)]
    t_start = time.monotonic() + (start - time.time())
    cpu0: dict[str, float] = {}
    while any(p.poll() is None for p in pubs):
        rclpy.spin_once(node, timeout_sec=0.01)
        if not cpu0 and time.monotonic() >= t_start:
            cpu0 = {"sim": cpu_seconds(sim.pid), "recorder": cpu_seconds(rec.pid)}
    t_end = time.monotonic()
    cpu = {"sim": cpu_seconds(sim.pid), "recorder": cpu_seconds(rec.pid)}
    quiet = time.monotonic() + 1.0  # the backlog delivered: stamps arrive on time again
    while time.monotonic() < quiet + 0.2:
        rclpy.spin_once(node, timeout_sec=0.01)
    results = [p.communicate()[0].split() for p in pubs]
    node.destroy_node()
    rclpy.shutdown()
    launch.stop(sim)
    launch.stop(rec)
    during = [(w, s) for w, s in seen if t_start <= w <= t_end]
    gaps = [b[0] - a[0] for a, b in zip(during, during[1:], strict=False)]
    # sim time lost: from the last state before the flood to the first one a second after it
    # (the observer's own delays during the flood do not count)
    before = max((ws for ws in seen if ws[0] < t_start), key=lambda ws: ws[0])
    after = min((ws for ws in seen if ws[0] >= quiet), key=lambda ws: ws[0])
    lost = (after[0] - before[0]) - (after[1] - before[1])
    sent = sum(int(r[0]) for r in results)
    recorded = sum(1 for _ in BagReader(bag).messages())
    log = (tmp / "rec.log").read_text()
    dropped = re.search(rf"{re.escape(COMMAND)}: \d+ recorded, (\d+) dropped", log)
    return {
        "code": str(src) if src else "this",
        "rate_asked": rate, "rate_sent": sum(int(r[0]) / float(r[1]) for r in results),
        "sim_real_time_factor": 1.0 - lost / (t_end - t_start),
        "max_joint_states_gap_s": max(gaps), "sent": sent, "recorded": recorded,
        "recorder_reported_dropped": int(dropped.group(1)) if dropped else None,
        **{f"{k}_cpu_share": (cpu[k] - cpu0[k]) / (t_end - t_start) for k in cpu},
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--publish":
        publish(float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
        return
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rate", type=float, default=40000.0, help="commands/s, all publishers")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--publishers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--baseline", type=Path, default=None,
                   help="also run the sim and recorder of this src folder (e.g. from "
                        "`git archive main src | tar -x -C /tmp/base`: /tmp/base/src), "
                        "alternating with this code")
    p.add_argument("--repeat", type=int, default=1, help="runs of each code")
    p.add_argument("--keep", type=Path, default=None, help="keep the logs and bags here")
    a = p.parse_args()
    rows = []
    codes = [a.baseline, None] if a.baseline else [None]
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeat):
            for k, src in enumerate(codes):
                d = (a.keep or Path(tmp)) / f"run{i}-{k}"
                d.mkdir(parents=True, exist_ok=True)
                rows.append(run(a.rate, a.seconds, a.publishers, d, src))
                print(json.dumps(rows[-1]), flush=True)
    print("| code | sent msg/s | sim real-time factor | largest /joint_states gap (s) | "
          "sim CPU share | recorded / sent | recorder reports dropped |")
    for r in rows:
        print(f"| {r['code']} | {r['rate_sent']:,.0f} | {r['sim_real_time_factor']:.2f} | "
              f"{r['max_joint_states_gap_s']:.2f} | {r['sim_cpu_share']:.2f} | "
              f"{r['recorded'] / r['sent']:.0%} | {r['recorder_reported_dropped']} of "
              f"{r['sent'] - r['recorded']} missing |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
