"""The ROS loop's achieved rate and camera-frame -> command latency (real processes over DDS).

    .venv/bin/python bench/loop.py                 # camera at 50 and 100 Hz, 10 s each

Starts annvs-sim, annvs-camera (``rate`` = 50 or 100 Hz) and annvs-controller in an isolated
graph, servos the default scenario and keeps servoing at the goal. A bench node receives both
/camera/features and /joint_command; a command carries the stamp of the frame it answers, so
latency = (wall time the command arrived) - (wall time that frame arrived), i.e. the controller's
receive + law + publish time (the two DDS hops it adds to the bench's own). Also reported: the
commands per second of sim time (achieved rate) and the controller's own compute_us.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_controller.scenarios import default_scenario
from annvs_msgs_py import convert, launch, qos, topics
from annvs_vision.target import xyz_rpy


def measure(rate: float, seconds: float) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PolygonStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    env = launch.ros_env()
    os.environ.update(env)
    sc = default_scenario()
    log = Path(tempfile.gettempdir()) / "annvs-bench-loop.log"
    procs = [
        launch.start(launch.node_command("annvs-sim", {"initial_q": sc.q0.tolist()}), env, log),
        launch.start(launch.node_command("annvs-camera", {
            "rate": rate, "image_rate": 0.0, "target_pose": xyz_rpy(sc.target_pose),
            "desired_pose": xyz_rpy(sc.desired_pose)}), env, log),
        launch.start(launch.node_command("annvs-controller", {}), env, log),
    ]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("annvs_bench_loop", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    frames: dict[float, float] = {}
    latency, stamps, compute = [], [], []

    def on_features(msg: PolygonStamped) -> None:
        frames[convert.from_stamp(msg.header.stamp)] = time.perf_counter()

    def on_command(msg: JointState) -> None:
        t = convert.from_stamp(msg.header.stamp)
        if t in frames:
            latency.append(time.perf_counter() - frames.pop(t))
            stamps.append(t)

    def on_status(msg: DiagnosticArray) -> None:
        values = {kv.key: kv.value for kv in msg.status[0].values}
        if float(values["compute_us"]) > 0:
            compute.append(float(values["compute_us"]))

    node.create_subscription(PolygonStamped, topics.FEATURES, on_features, qos.STREAM)
    node.create_subscription(JointState, topics.JOINT_COMMAND, on_command, qos.STREAM)
    node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, on_status, qos.STREAM)
    try:
        end = time.monotonic() + 60
        while not latency and time.monotonic() < end:  # start-up, discovery
            executor.spin_once(timeout_sec=0.05)
        latency.clear(), stamps.clear(), compute.clear()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        for p in reversed(procs):
            launch.stop(p)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    lat = np.array(latency) * 1e3
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else float("nan")
    return {"rate": rate, "achieved": (len(stamps) - 1) / span, "n": len(lat),
            "median": np.median(lat), "p99": np.percentile(lat, 99),
            "compute": np.median(compute) if compute else float("nan")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0])
    p.add_argument("--seconds", type=float, default=10.0)
    add_json_argument(p)
    args = p.parse_args()
    rows = [measure(rate, args.seconds) for rate in args.rates]
    print()
    rep = Report("loop")
    rep.table("latency", [("camera rate (Hz)", ".0f"), ("commands/s achieved (sim)", ".1f"),
                          ("frames", "d"), ("latency median (ms)", ".2f"),
                          ("latency p99 (ms)", ".2f"), ("law compute median (µs)", ".0f")],
              [(r["rate"], r["achieved"], r["n"], r["median"], r["p99"], r["compute"])
               for r in rows])
    rep.write(args.json)


if __name__ == "__main__":
    main()
