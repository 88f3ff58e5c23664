"""Throughput and loss of annvs-record at rising aggregate publish rates.

    .venv/bin/python bench/recorder.py [--rates 1000 2500 5000 7500 10000] [--seconds 3]
                                       [--publishers 2]

For each aggregate rate, an annvs-record process and ``--publishers`` publisher processes
(each on its own topic, a fully filled sensor_msgs/JointState of 6 joints, 276 bytes of CDR,
reliable KEEP_LAST 100 as the annvs streams) run in a fresh ROS graph; the bag is then read
back and every topic's count compared with what was sent. Prints a markdown table: rate asked,
rate the publishers achieved, messages recorded per second and MB/s of CDR, lost messages,
recorder CPU (one core = 100 %).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import Report, add_json_argument

from annvs_bag.bagfile import BagReader
from annvs_rclpy import launch

NAMES = [f"joint{i}" for i in range(1, 7)]


def publish(topic: str, rate: float, seconds: float, start: float) -> None:
    """Publisher process: wait for the recorder and the common ``start`` (epoch s), send
    ``rate * seconds`` messages, print the count and the time taken."""
    import rclpy
    from sensor_msgs.msg import JointState

    from annvs_msgs_py import qos

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(JointState, topic, qos.STREAM)
    end = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.01)
    msg = JointState(name=NAMES, position=[0.1] * 6, velocity=[0.2] * 6, effort=[0.3] * 6)
    time.sleep(max(0.0, start - time.time()))
    n, total = 0, int(rate * seconds)
    t0 = time.monotonic()
    while n < total:
        due = int((time.monotonic() - t0) * rate) + 1  # catch up in bursts, 1 ms sleeps
        while n < min(due, total):
            msg.header.stamp.sec = n
            pub.publish(msg)
            n += 1
        time.sleep(0.001)
    elapsed = time.monotonic() - t0
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    print(f"{n} {elapsed:.6f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(rate: float, seconds: float, publishers: int, tmp: Path) -> dict:
    env = launch.ros_env(launch.held_domain_id())
    bag = Path(tempfile.mkdtemp(dir=tmp)) / "bag"
    rec = launch.start(launch.node_command("annvs-record", {
        "output": str(bag), "exclude": "^/(rosout|parameter_events)$"}), env, tmp / "rec.log")
    time.sleep(1.5)  # recorder up before the publishers
    start = time.time() + 4.0  # all publishers at once, after their start-up and discovery
    pubs = [
        subprocess.Popen(
            [sys.executable, __file__, "--publish", f"/bench/topic{k}", str(rate / publishers),
             str(seconds), str(start)], env=env, stdout=subprocess.PIPE, text=True,
        )
        for k in range(publishers)
    ]
    time.sleep(max(0.0, start - time.time()))
    c0, t0 = cpu_seconds(rec.pid), time.monotonic()  # recorder CPU while publishing
    results = [p.communicate(timeout=seconds + 60)[0].split() for p in pubs]
    wall = time.monotonic() - t0
    time.sleep(0.5)
    cpu = cpu_seconds(rec.pid) - c0
    launch.stop(rec)
    sent = sum(int(r[0]) for r in results)
    achieved = sum(int(r[0]) / float(r[1]) for r in results)
    counts: dict[str, int] = {}
    unique: set[tuple[str, int]] = set()  # (topic, header stamp): one per message sent
    nbytes, first, last = 0, None, None
    for m in BagReader(bag).messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
        unique.add((m.topic, m.publish_time))
        nbytes += len(m.data)
        first = m.log_time if first is None else first
        last = m.log_time
    got = sum(counts.values())
    span = max((last - first) / 1e9, 1e-9) if got > 1 else float("nan")
    return {
        "rate": rate, "achieved": achieved, "sent": sent, "recorded": got,
        "lost": sent - len(unique), "duplicated": got - len(unique),
        "msg_s": got / span, "mb_s": nbytes / span / 1e6,
        "cpu": 100 * cpu / wall,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rates", type=float, nargs="+", default=[1000, 2500, 5000, 7500, 10000])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--publishers", type=int, default=2)
    p.add_argument("--publish", nargs=4, metavar=("TOPIC", "RATE", "SECONDS", "START"),
                   help=argparse.SUPPRESS)
    add_json_argument(p)
    args = p.parse_args()
    if args.publish:
        publish(args.publish[0], *map(float, args.publish[1:]))
        return
    rep = Report("recorder")
    rep.note(f"{os.cpu_count()} cores, {args.publishers} publisher processes, "
             f"{args.seconds:g} s per rate, JointState 276 B")
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for rate in args.rates:
            r = run(rate, args.seconds, args.publishers, Path(tmp))
            print(f"  {r['rate']:.0f} msg/s asked: {r['msg_s']:.0f} recorded", flush=True)
            rows.append((r["rate"], r["achieved"], r["msg_s"], r["mb_s"], r["sent"], r["lost"],
                         r["duplicated"], f"{r['cpu']:.0f} %"))
    rep.table("throughput", [("asked msg/s", ".0f"), ("published msg/s", ".0f"),
                             ("recorded msg/s", ".0f"), ("MB/s", ".2f"), ("sent", "d"),
                             ("lost", "d"), ("duplicated", "d"), ("recorder CPU", "s")], rows)
    rep.write(args.json)


if __name__ == "__main__":
    main()
