"""Real-time factor of the ROS-free simulator and the /joint_states rate of the annvs-sim node.

    .venv/bin/python bench/sim_rtf.py [--seconds 3] [--node-seconds 4] [--no-node]

Prints two markdown tables. The simulator runs full dynamics (one RNEA for the servo, one ABA
for the plant, friction, hard stops) at 1 kHz; the node is started as a separate process in an
isolated ROS graph and its /joint_states are counted by a subscriber in this process.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_sim.simulator import Simulator


def sim_rtf(scenario: str, seconds: float, repeats: int = 3) -> tuple[float, float, float]:
    """(CPU µs per physics step, best wall µs per step, real-time factor at that best).

    Best of ``repeats`` runs of ``seconds`` sim time each (other processes share the cores).
    """
    runs = [_sim_run(scenario, seconds) for _ in range(repeats)]
    cpu, wall = min(r[0] for r in runs), min(r[1] for r in runs)
    return cpu, wall, 1e3 / wall  # 1 ms of sim time per step


def _sim_run(scenario: str, seconds: float) -> tuple[float, float]:
    sim = Simulator()
    rng = np.random.default_rng(0)
    ticks = int(seconds * 50)  # a controller at 50 Hz: 20 physics steps per command
    t = np.arange(ticks)[:, None] / 50.0
    cmds = {
        "hold (no command)": np.zeros((ticks, 6)),
        "smooth 50 Hz commands (0.5 Hz sines)": 0.3 * sim.robot.qd_max
        * np.sin(2 * np.pi * 0.5 * t + rng.uniform(0, 2 * np.pi, 6)),
        "random full-speed steps every 20 ms (torque-saturated)":
        rng.choice([-1.0, 1.0], (ticks, 6)) * 100.0,
    }[scenario]
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(ticks):
        if cmds[k].any():
            sim.command(cmds[k])
        sim.step(20)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return cpu / (ticks * 20) * 1e6, wall / (ticks * 20) * 1e6


def node_rate(params: dict, seconds: float) -> tuple[float, float]:
    """(/joint_states per wall second, sim seconds per wall second) of a running annvs-sim."""
    from annvs_rclpy import launch

    env = launch.ros_env(launch.held_domain_id())
    os.environ.update(env)
    import rclpy
    from sensor_msgs.msg import JointState

    from annvs_msgs_py import convert, qos, topics

    log = Path(tempfile.mkdtemp()) / "annvs-sim.log"
    proc = launch.start(launch.node_command("annvs-sim", params), env, log)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_sim_rtf", context=context)
    box: list = []
    node.create_subscription(JointState, topics.JOINT_STATES,
                             lambda m: box.append((time.monotonic(), m.header.stamp)), qos.STREAM)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        end = time.monotonic() + 20
        while len(box) < 20 and time.monotonic() < end:  # started and discovered
            executor.spin_once(timeout_sec=0.05)
        start = len(box)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        (w0, s0), (w1, s1) = box[start], box[-1]
        n = len(box) - 1 - start
        return n / (w1 - w0), (convert.from_stamp(s1) - convert.from_stamp(s0)) / (w1 - w0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        launch.stop(proc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="sim seconds per scenario")
    ap.add_argument("--node-seconds", type=float, default=4.0, help="wall seconds per node run")
    ap.add_argument("--no-node", action="store_true", help="skip the ROS node runs")
    add_json_argument(ap)
    args = ap.parse_args()

    rep = Report("sim_rtf")
    rep.note(f"load average {rep.data['load_average_1min']:.2f} on {os.cpu_count()} cores\n")
    rows = []
    for scenario in ("hold (no command)", "smooth 50 Hz commands (0.5 Hz sines)",
                     "random full-speed steps every 20 ms (torque-saturated)"):
        cpu, wall, rtf = sim_rtf(scenario, args.seconds)
        rows.append((scenario, cpu, wall, f"{rtf:.0f}x"))
    rep.table("simulator", [("simulator scenario (1 kHz, full dynamics)", "s"),
                            ("CPU µs / step", ".1f"), ("wall µs / step", ".1f"),
                            ("real-time factor", "s")], rows)
    if not args.no_node:
        rows = []
        for rate, rtf in ((250.0, 1.0), (500.0, 1.0), (250.0, 4.0)):
            hz, got = node_rate({"publish_rate": rate, "real_time_factor": rtf},
                                args.node_seconds)
            rows.append((f"publish_rate {rate:.0f}, real_time_factor {rtf:g}", rate * rtf, hz,
                         hz / got, got))
        rep.table("node", [("annvs-sim node", "s"), ("/joint_states target (Hz wall)", ".0f"),
                           ("achieved (Hz wall)", ".0f"), ("achieved (per sim s)", ".0f"),
                           ("achieved real-time factor", ".2f")], rows)
    rep.write(args.json)


if __name__ == "__main__":
    main()
