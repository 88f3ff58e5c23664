"""The ROS loop's achieved rate and camera-frame -> command latency (real processes over DDS).

    .venv/bin/python bench/loop.py                 # camera at 50 and 100 Hz, 10 s each
    .venv/bin/python bench/loop.py --rates 50 --image-rates 0 30   # without, with 30 Hz images
    .venv/bin/python bench/loop.py --rates 100 --baseline /tmp/base/src --repeat 2  # before/after
    .venv/bin/python bench/loop.py --rates 50 --hogs 2           # beside two busy processes

Starts annvs-sim, annvs-camera (``rate`` = 50 or 100 Hz) and annvs-controller in an isolated
graph, servos the default scenario and keeps servoing at the goal. A bench node receives both
/camera/features and /joint_command; a command carries the stamp of the frame it answers, so
latency = (wall time the command arrived) - (wall time that frame arrived), i.e. the controller's
receive + law + publish time (the two DDS hops it adds to the bench's own). Also reported: the
commands per second of sim time (achieved rate) and the controller's own compute_us (its
``Servo.step``, from servo/status) beside the same ``Servo.step`` ROS-free (``run_episode`` of the
same scenario at the same frame rate, in this process, right after the node run), and the CPU
each node used (cores, from /proc). With an image rate > 0 another process subscribes to
/camera/image_raw (1 MB mono8) and counts them. ``--echo`` also runs each case with the
controller replaced by a bare echo of each frame (the floor of the frame path). ``--hogs N``
runs N busy processes (a Python loop each) beside the nodes while they are measured; "frames
answered" is the share of the frames the bench received whose command it received too.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.poses import xyz_rpy
from annvs_rclpy import launch
from annvs_scenarios.scenarios import default_scenario

IMAGE_READER = """
import rclpy
from sensor_msgs.msg import Image
from annvs_msgs_py import qos
rclpy.init()
node = rclpy.create_node("annvs_bench_image_reader")
n = 0
def count(_msg: bytes) -> None:
    global n
    n += 1
node.create_subscription(Image, "/camera/image_raw", count, qos.IMAGE, raw=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
print(n)
"""


ECHO = """
import threading

from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import JointState
from annvs_msgs_py import convert, qos, topics
from rclpy.node import Node
from annvs_rclpy.spin import spin_node
from annvs_rclpy.threads import ServedApart

class Echo(Node):
    def __init__(self):
        super().__init__("annvs_bench_echo")
        self.lock = threading.RLock()
        self.pub = self.create_publisher(JointState, topics.JOINT_COMMAND, qos.STREAM)
        self.frames = ServedApart(self, PolygonStamped, topics.FEATURES, self.echo, qos.LATEST,
                                  self.lock, raw=True)

    def echo(self, raw):
        stamp = convert.features_from_cdr(raw, topics.N_POINTS)[1]
        self.pub.publish(convert.joint_state_cdr(None, ZEROS, None, stamp))

    def destroy_node(self):
        self.frames.close()
        super().destroy_node()

ZEROS = (0.0,) * 6
spin_node(Echo)
"""


HOG = "while True:\n    pass\n"


def start_image_reader(env: dict) -> subprocess.Popen:
    """A process subscribing to /camera/image_raw; it prints its count when stopped."""
    return subprocess.Popen([sys.executable, "-c", IMAGE_READER], env=env,
                            stdout=subprocess.PIPE, start_new_session=True, text=True)


def stop_image_reader(proc: subprocess.Popen) -> int:
    """Stop a reader of ``start_image_reader``; the images it received."""
    launch.stop(proc)
    out = proc.stdout.read().strip()
    return int(out) if out.isdigit() else 0


def ros_free_compute(rate: float, seconds: float) -> float:
    """Median ``Servo.step`` time (µs) of the default scenario without ROS, as the node runs it."""
    from annvs_controller.laws import JacobianLaw
    from annvs_scenarios.episodes import run_episode
    from annvs_sim.puma560 import Puma560
    from annvs_vision.camera import CentralCamera

    robot = Puma560()
    r = run_episode(default_scenario(robot), JacobianLaw(robot, CentralCamera()),
                    max_time=seconds, frame_dt=1.0 / rate, until_converged=False)
    return float(np.median(r.compute_us))


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) a process has used so far (``/proc/<pid>/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_loop(rate: float, image_rate: float, src: Path | None, echo: bool,
               env: dict[str, str]) -> list:
    """sim, camera and controller (or ``ECHO``) of the default scenario, as processes."""
    nodes_env = dict(env, PYTHONPATH=str(src)) if src else env
    sc = default_scenario()
    log = Path(tempfile.gettempdir()) / "annvs-bench-loop.log"
    return [
        launch.start(launch.node_command("annvs-sim", {"initial_q": sc.q0.tolist()}), nodes_env,
                     log),
        launch.start(launch.node_command("annvs-camera", {
            "rate": rate, "image_rate": image_rate, "target_pose": xyz_rpy(sc.target_pose),
            "desired_pose": xyz_rpy(sc.desired_pose)}), nodes_env, log),
        launch.start([sys.executable, "-c", ECHO] if echo else
                     launch.node_command("annvs-controller", {}), nodes_env, log),
    ]


class Probe:
    """The bench's node: each frame's stamp and arrival, the command answering it (latency),
    the controller's compute times."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("annvs_bench_loop", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clear()
        self.node.create_subscription(PolygonStamped, topics.FEATURES, self.on_features,
                                      qos.STREAM)
        self.node.create_subscription(JointState, topics.JOINT_COMMAND, self.on_command,
                                      qos.STREAM)
        self.node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, self.on_status,
                                      qos.STREAM)

    def clear(self) -> None:
        self.frames: dict[float, float] = {}
        self.latency, self.stamps, self.compute, self.seen = [], [], [], 0

    def on_features(self, msg) -> None:
        self.frames[convert.from_stamp(msg.header.stamp)] = time.perf_counter()
        self.seen += 1

    def on_command(self, msg) -> None:
        t = convert.from_stamp(msg.header.stamp)
        if t in self.frames:
            self.latency.append(time.perf_counter() - self.frames.pop(t))
            self.stamps.append(t)

    def on_status(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.status[0].values}
        if float(values["compute_us"]) > 0:
            self.compute.append(float(values["compute_us"]))

    def spin(self, seconds: float, until=lambda: False) -> None:
        end = time.monotonic() + seconds
        while not until() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def measure(rate: float, seconds: float, image_rate: float = 0.0, src: Path | None = None,
            echo: bool = False, hogs: int = 0) -> dict:
    """One loop run; the nodes run the code in ``src`` (another checkout's ``src`` folder, for a
    before/after comparison in one run) or this environment's. ``echo``: the controller is
    replaced by ``ECHO``, which answers each frame with a zero command at once (the controller's
    frame path without its servo: the floor of the two DDS hops and rclpy)."""
    env = launch.ros_env(launch.held_domain_id())
    os.environ.update(env)
    procs = start_loop(rate, image_rate, src, echo, env)
    probe = Probe()
    hog_procs: list[subprocess.Popen] = []
    try:
        probe.spin(60, until=lambda: bool(probe.latency))  # start-up, discovery
        hog_procs += [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
        probe.clear()
        reader = start_image_reader(env) if image_rate else None
        cpu0 = [cpu_seconds(p.pid) for p in procs]
        probe.spin(seconds)
        cpu = [(cpu_seconds(p.pid) - c) / seconds for p, c in zip(procs, cpu0, strict=True)]
        answered = len(probe.latency) / max(1, probe.seen)
        images = stop_image_reader(reader) if reader else 0
    finally:
        for h in hog_procs:
            h.kill()
            h.wait()
        for p in reversed(procs):
            launch.stop(p)
        probe.close()
    lat, stamps, compute = np.array(probe.latency) * 1e3, probe.stamps, probe.compute
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else float("nan")
    return {"code": (str(src) if src else "this") + (" (echo)" if echo else ""), "rate": rate,
            "image_rate": image_rate, "hogs": hogs, "answered": answered,
            "images": images / seconds,
            "achieved": (len(stamps) - 1) / span, "n": len(lat),
            "median": np.median(lat), "p99": np.percentile(lat, 99),
            "compute": np.median(compute) if compute else float("nan"),
            "ros_free": float("nan") if echo else ros_free_compute(rate, seconds), "cpu": cpu}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0])
    p.add_argument("--image-rates", type=float, nargs="+", default=[0.0],
                   help="camera image rates (Hz); > 0: the bench node subscribes to the image")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--baseline", type=Path, default=None,
                   help="also run the nodes of this src folder (e.g. from `git archive main src | "
                        "tar -x -C /tmp/base`: /tmp/base/src), alternating with this code")
    p.add_argument("--repeat", type=int, default=1, help="runs of each code")
    p.add_argument("--hogs", type=int, default=0,
                   help="busy processes running beside the nodes while they are measured")
    p.add_argument("--echo", action="store_true",
                   help="also run with the controller replaced by a bare echo of each frame")
    add_json_argument(p)
    args = p.parse_args()
    codes = [args.baseline, None] if args.baseline else [None]
    rows = [measure(rate, args.seconds, image, src, echo, args.hogs) for rate in args.rates
            for image in args.image_rates for _ in range(args.repeat) for src in codes
            for echo in ((False, True) if args.echo else (False,))]
    print()
    rep = Report("loop")
    rep.table("latency", [("code", "s"), ("camera rate (Hz)", ".0f"),
                          ("image subscriber: images/s", "s"),
                          ("busy processes beside", "d"),
                          ("commands/s achieved (sim)", ".1f"), ("frames", "d"),
                          ("frames answered", ".1%"),
                          ("latency median (ms)", ".2f"), ("latency p99 (ms)", ".2f"),
                          ("Servo.step in the node, median (µs)", ".0f"),
                          ("Servo.step ROS-free, median (µs)", ".0f"), ("node / ROS-free", ".2f"),
                          ("CPU (cores): sim, camera, controller", "s")],
              [(r["code"], r["rate"], f"{r['images']:.1f} (image_rate {r['image_rate']:.0f})"
                if r["image_rate"] else "none", r["hogs"], r["achieved"], r["n"], r["answered"],
                r["median"], r["p99"],
                r["compute"], r["ros_free"], r["compute"] / r["ros_free"],
                ", ".join(f"{c:.2f}" for c in r["cpu"])) for r in rows])
    rep.write(args.json)


if __name__ == "__main__":
    main()
