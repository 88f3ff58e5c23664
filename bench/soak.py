"""Soak: the whole loop for N sim-minutes with a moving target; memory slope of every node.

    .venv/bin/python bench/soak.py [--minutes 10] [--real-time-factor 4] [--warmup 1] [--json F]

Starts annvs-record, annvs-sim, annvs-camera (``target_motion:=circular``,
``target_speed:=0.05``) and annvs-controller in a fresh ROS graph, servos and tracks for
``--minutes`` of sim time, sampling each node's RSS once per wall second. After ``--warmup``
sim-minutes it fits a line to each node's RSS: MB per 10 sim-minutes, and the growth from the
end of the warm-up to the end. Also counts the controller's holding statuses after it first
servoed, and the feature frames missing from /camera/features (gaps in their stamps).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from annvs_msgs_py import topics
from annvs_msgs_py.cdr import header_stamp_ns
from annvs_msgs_py.poses import xyz_rpy
from annvs_rclpy import launch
from annvs_scenarios.scenarios import default_scenario

FRAME_RATE = 50.0  # camera rate, Hz of sim time


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def slope(samples: list[tuple[float, float]]) -> tuple[float, float]:
    """(MB per 10 sim-minutes of a least-squares line, last - first MB) of (sim s, MB)."""
    t, m = np.array(samples).T
    return float(np.polyfit(t, m, 1)[0] * 600.0), float(m[-1] - m[0])


def soak(minutes: float, rtf: float, warmup: float, out: Path) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PolygonStamped
    from rosgraph_msgs.msg import Clock

    from annvs_msgs_py import qos

    env = launch.ros_env(launch.held_domain_id())
    os.environ.update(env)
    sc = default_scenario()
    procs = {
        "annvs-record": launch.start(launch.node_command("annvs-record", {
            "output": str(out / "bag"), "exclude": f"^{topics.IMAGE_RAW}$"}), env,
            out / "record.log"),
        "annvs-sim": launch.start(launch.node_command("annvs-sim", {
            "initial_q": [float(v) for v in sc.q0], "real_time_factor": rtf}), env,
            out / "sim.log"),
        "annvs-camera": launch.start(launch.node_command("annvs-camera", {
            "target_pose": xyz_rpy(sc.target_pose), "desired_pose": xyz_rpy(sc.desired_pose),
            "target_motion": "circular", "target_speed": 0.05, "image_rate": 0.0}), env,
            out / "camera.log"),
    }
    time.sleep(3.0)
    procs["annvs-controller"] = launch.start(launch.node_command("annvs-controller", {
        "wait_for_subscribers": 2}), env, out / "controller.log")
    rclpy.init()
    node = rclpy.create_node("annvs_soak")
    now = [None]
    stamps: list[int] = []
    status = {"servoing": False, "holds": 0, "statuses": 0}

    def on_status(msg) -> None:
        s = msg.status[0].message
        status["statuses"] += 1
        if s.startswith("holding"):
            status["holds"] += status["servoing"]
        else:
            status["servoing"] = True

    node.create_subscription(Clock, topics.CLOCK, lambda raw: now.__setitem__(
        0, header_stamp_ns(raw) * 1e-9), qos.STREAM, raw=True)
    node.create_subscription(PolygonStamped, topics.FEATURES, lambda raw: stamps.append(
        header_stamp_ns(raw)), qos.STREAM, raw=True)
    node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, on_status, qos.STREAM)
    rss: dict[str, list[tuple[float, float]]] = {name: [] for name in procs}
    try:
        while now[0] is None:
            rclpy.spin_once(node, timeout_sec=0.05)
        t0, next_sample = now[0], time.monotonic()
        while now[0] - t0 < minutes * 60:
            rclpy.spin_once(node, timeout_sec=0.05)
            if dead := [n for n, p in procs.items() if p.poll() is not None]:
                raise RuntimeError(f"{dead[0]} exited with code {procs[dead[0]].returncode}")
            if time.monotonic() >= next_sample:
                next_sample += 1.0
                for name, p in procs.items():
                    rss[name].append((now[0] - t0, rss_mb(p.pid)))
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for p in reversed(procs.values()):
            launch.stop(p)
    steps = np.diff(np.array(stamps, dtype=np.int64)) * 1e-9 * FRAME_RATE
    nodes = {}
    for name, samples in rss.items():
        after = [(t, m) for t, m in samples if t >= warmup * 60]
        per10, growth = slope(after)
        nodes[name] = {"rss_mb_start": after[0][1], "rss_mb_end": after[-1][1],
                       "slope_mb_per_10_sim_min": per10, "growth_after_warmup_mb": growth}
    return {"sim_minutes": minutes, "real_time_factor": rtf, "warmup_sim_minutes": warmup,
            "nodes": nodes, "holds_after_servo_start": status["holds"],
            "statuses": status["statuses"], "frames": len(stamps),
            "frames_missing": int(np.sum(np.maximum(np.round(steps) - 1, 0)))}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="sim minutes")
    p.add_argument("--real-time-factor", type=float, default=4.0)
    p.add_argument("--warmup", type=float, default=1.0, help="sim minutes not fitted")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    a = p.parse_args()
    if not 0 <= a.warmup < a.minutes <= 600 or not 0.1 <= a.real_time_factor <= 10:
        p.error("expected 0 <= --warmup < --minutes <= 600, 0.1 <= --real-time-factor <= 10")
    with tempfile.TemporaryDirectory() as tmp:
        result = soak(a.minutes, a.real_time_factor, a.warmup, Path(tmp))
    print(json.dumps(result, indent=1))
    if a.json:
        a.json.write_text(json.dumps(result, indent=1) + "\n")
    worst = max(n["growth_after_warmup_mb"] for n in result["nodes"].values())
    print(f"largest growth after warm-up: {worst:.2f} MB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
