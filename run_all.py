#!/usr/bin/env python3
"""The whole annvs system in one command: sim, camera, controller (and recorder) as processes.

Starts each node as its own OS process in a fresh ROS 2 graph (own ROS_DOMAIN_ID, localhost
discovery), waits until the controller reports, servos until converged or ``--max-time``
(simulation seconds), stops every child (SIGINT, SIGTERM, SIGKILL), prints a summary and writes
``--out DIR/summary.json``. Exit status 0 if and only if the servo converged.

    python run_all.py                      # default scenario, Jacobian law
    python run_all.py --seed 3 --out runs/s3
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from annvs_bag import bagfile
from annvs_controller.episodes import pose_error
from annvs_controller.scenarios import Scenario, default_scenario, random_scenario
from annvs_msgs_py import convert, launch, schemas, topics
from annvs_vision.target import xyz_rpy

STARTUP_TIMEOUT = 30.0  # s of wall time for the nodes to come up and the controller to report
LINGER = 0.3  # s of wall time before stopping: the last messages reach the recorder
FAILURE_GRACE = 1.0  # sim s the others keep running after a child died: the sim halts the arm
                     # (command timeout 0.1 s), the recorder records it


def node_params(args: argparse.Namespace, scenario: Scenario) -> dict[str, dict]:
    """Parameters of each node for this run, in start order (a --params-file overrides them)."""
    record = {} if args.no_record else {"annvs-record": {"output": str(args.out / "bag")}}
    if record and args.no_record_images:
        record["annvs-record"]["exclude"] = f"^{topics.IMAGE_RAW}$"
    return {
        **record,
        "annvs-sim": {"initial_q": [float(v) for v in scenario.q0],
                      "real_time_factor": args.real_time_factor},
        "annvs-camera": {"target_pose": xyz_rpy(scenario.target_pose),
                         "desired_pose": xyz_rpy(scenario.desired_pose),
                         "image_rate": args.image_rate},
        "annvs-controller": {"law": args.law, "wait_for_subscribers": 1 + len(record),
                             "wait_for_status_subscribers": 1 + len(record)},
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--law", default="jacobian", choices=["jacobian", "ann"], help="control law")
    p.add_argument("--compare", action="store_true",
                   help="run the jacobian and the ann law on the same start, side by side")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<time>)")
    p.add_argument("--max-time", type=float, default=30.0, help="servo time limit, sim seconds")
    p.add_argument("--seed", type=int, default=None, help="random start from the envelope")
    p.add_argument("--real-time-factor", type=float, default=1.0, help="sim speed vs wall clock")
    p.add_argument("--params-file", type=Path, default=None, help="ROS 2 params YAML for all nodes")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID of the run (default: a random free one in 1..232)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--no-record-images", action="store_true",
                   help="leave /camera/image_raw (1 MB each) out of the bag")
    p.add_argument("--image-rate", type=float, default=10.0,
                   help="camera image rate, Hz (0..30, 0 = no image)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.max_time <= 0 or args.real_time_factor <= 0:
        p.error("--max-time and --real-time-factor must be > 0")
    if not 0 <= args.image_rate <= 30:
        p.error("--image-rate must be in 0..30")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        p.error("--domain-id must be in 0..232")
    if args.params_file is not None and not args.params_file.is_file():
        p.error(f"--params-file {args.params_file}: no such file")
    args.out = args.out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    bags = [args.out / law / "bag" for law in ("jacobian", "ann")] if args.compare else [
        args.out / "bag"]
    if not args.no_record and any(b.exists() for b in bags):
        p.error(f"{args.out} already holds a bag: choose another --out")
    return args


class Monitor:
    """run_all's own node: follows /servo/status and the poses, counts messages per topic."""

    def __init__(self, context, count: bool):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped, PoseStamped

        from annvs_msgs_py import qos

        self.node = rclpy.create_node("annvs_run_all", context=context)
        self.status: dict[str, str] | None = None
        self.converged_at: float | None = None  # servo time of the first converged status
        self.poses: dict[str, bytes] = {}  # last raw pose per topic, decoded once at the end
        self.features = False  # the camera's features flow
        self.counts: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, self.on_status,
                                      qos.STREAM)
        for name in (topics.CAMERA_POSE, topics.TARGET_POSE):
            self.node.create_subscription(PoseStamped, name, self._keep(name), qos.STREAM, raw=True)
        self.node.create_subscription(PolygonStamped, topics.FEATURES, self.on_features,
                                      qos.STREAM, raw=True)
        if count:  # without a recorder, whose bag has the counts
            self.node.create_timer(0.5, self.discover)

    def discover(self) -> None:
        """Count every topic of the graph (raw, no decoding)."""
        from annvs_msgs_py import qos

        for name, types in self.node.get_topic_names_and_types():
            if name in self.counts or name.startswith("/rosout") or name == "/parameter_events":
                continue
            try:
                msg_type = schemas.message_class(types[0])
            except schemas.SchemaError:
                continue  # a foreign type not installed here: not counted
            self.counts[name] = 0
            profile = qos.LATCHED if name in (topics.ROBOT_DESCRIPTION,
                                              topics.FEATURES_DESIRED) else qos.STREAM
            self.node.create_subscription(msg_type, name, self._counter(name), profile, raw=True)

    def _counter(self, name: str):
        def count(_msg: bytes) -> None:
            self.counts[name] += 1
        return count

    def on_status(self, msg) -> None:
        self.status = {kv.key: kv.value for kv in msg.status[0].values}
        self.status["message"] = msg.status[0].message
        if self.status["message"] == "converged" and self.converged_at is None:
            self.converged_at = float(self.status["servo_time_s"])

    def on_features(self, _msg: bytes) -> None:
        self.features = True

    def _keep(self, name: str):
        def keep(raw: bytes) -> None:
            self.poses[name] = raw
        return keep

    def pose(self, name: str) -> np.ndarray | None:
        """The last pose received on ``name`` (4x4), or None."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message

        raw = self.poses.get(name)
        return None if raw is None else convert.from_pose_stamped(
            deserialize_message(raw, PoseStamped))


def start_node(args: argparse.Namespace, script: str, params: dict, env: dict):
    cmd = launch.node_command(script, params)
    if args.params_file is not None:
        cmd += ["--params-file", str(args.params_file)]
    return launch.start(cmd, env, args.out / f"{script}.log")


def dead(procs: dict) -> str:
    """'' while every child runs, else which one exited and how."""
    for name, p in procs.items():
        if p.poll() is not None:
            return f"{name} exited with code {p.returncode}"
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


def run(args: argparse.Namespace, scenario: Scenario, env: dict, monitor: Monitor, executor,
        procs: dict) -> str:
    """Start the nodes in stages, servo, and return the outcome as a word.

    The recorder starts first; the controller last, once the camera's features flow, and it
    holds until the sim and the recorder listen to its commands, so the whole servo run is
    seen and recorded from its first step.
    """
    params = node_params(args, scenario)
    for script in params:
        if script != "annvs-controller":
            procs[script] = start_node(args, script, params[script], env)
    why = wait_for(executor, procs, lambda: monitor.features, "/camera/features")
    if why:
        return why
    procs["annvs-controller"] = start_node(args, "annvs-controller", params["annvs-controller"],
                                           env)
    why = wait_for(executor, procs, lambda: monitor.status is not None, "/servo/status")
    return why or servo(args, monitor, procs, executor)


def servo(args: argparse.Namespace, monitor: Monitor, procs: dict, executor) -> str:
    """Spin until converged, time out, or a child dies."""
    from tqdm import tqdm

    deadline = time.monotonic() + 2 * args.max_time / args.real_time_factor + STARTUP_TIMEOUT
    bar = tqdm(total=args.max_time, unit="s", disable=args.no_progress, mininterval=0.5,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s sim, {postfix}")
    try:
        while True:
            executor.spin_once(timeout_sec=0.05)
            if died := dead(procs):
                return died
            servo_time = float(monitor.status.get("servo_time_s", 0.0))
            bar.set_postfix_str(f"error {float(monitor.status['error_px']):.2f} px, "
                                f"{monitor.status['message']}", refresh=False)
            bar.update(min(servo_time, args.max_time) - bar.n)
            if monitor.converged_at is not None:
                return "converged"
            if servo_time > args.max_time:
                return "timeout"
            if time.monotonic() > deadline:
                return "wall-clock timeout"
    finally:
        bar.close()


def summarise(args, scenario: Scenario, monitor: Monitor, outcome: str) -> dict:
    s = monitor.status or {}
    bag, counts = None, dict(monitor.counts)
    if not args.no_record:
        try:
            bag, counts = str(args.out / "bag"), bagfile.counts(args.out / "bag")
        except bagfile.BagError as err:
            print(f"annvs: no bag: {err}", file=sys.stderr)
    mm = deg = None
    camera, target = monitor.pose(topics.CAMERA_POSE), monitor.pose(topics.TARGET_POSE)
    if camera is not None and target is not None:
        mm, deg = pose_error(camera, target @ scenario.desired_pose)
    return {
        "law": args.law, "outcome": outcome, "converged": outcome == "converged",
        "final_status": s.get("message"),
        "final_error_px": float(s["error_px"]) if s.get("error_px") not in (None, "nan") else None,
        "time_to_converge_s": monitor.converged_at, "iterations": int(s.get("iteration", 0)),
        "final_pose_error_mm": mm, "final_pose_error_deg": deg, "seed": args.seed,
        "initial_q": [float(v) for v in scenario.q0], "message_counts": counts,
        "bag": bag,
        "logs": {name: str(args.out / f"{name}.log") for name in node_params(args, scenario)},
    }


def print_table(summaries: list[dict]) -> None:
    """The summaries side by side, one column per run."""
    keys = ["law", "outcome", "final_error_px", "time_to_converge_s", "iterations",
            "final_pose_error_mm", "final_pose_error_deg", "bag"]
    topics_seen = sorted({t for s in summaries for t in s["message_counts"]})
    rows = [(k, [s[k] for s in summaries]) for k in keys]
    rows += [(f"count {t}", [s["message_counts"].get(t) for s in summaries]) for t in topics_seen]
    width = max(len(k) for k, _ in rows)
    cell = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    widths = [max(len(cell(vals[i])) for _, vals in rows) for i in range(len(summaries))]
    for k, vals in rows:
        print(f"  {k:<{width}}  " + "  ".join(f"{cell(v):<{w}}" for v, w in zip(vals, widths,
                                                                                strict=True)))


def servo_once(args: argparse.Namespace, scenario: Scenario) -> dict:
    """One run of the whole system with ``args.law`` into ``args.out``; its summary."""
    env = launch.ros_env(args.domain_id)
    os.environ.update(env)  # run_all's own node joins the same isolated graph
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    monitor = Monitor(context, count=args.no_record)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    procs: dict = {}
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"annvs: law {args.law}, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, logs in {args.out}",
          flush=True)
    try:
        outcome = run(args, scenario, env, monitor, executor, procs)
        grace = LINGER
        if dead(procs):
            grace = FAILURE_GRACE / args.real_time_factor
            print(f"annvs: {outcome}; stopping the others in {grace:.1f} s", flush=True)
        end = time.monotonic() + grace
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    except KeyboardInterrupt:
        outcome = "interrupted"
    finally:
        for name in reversed(list(procs)):
            launch.stop(procs[name])
    summary = summarise(args, scenario, monitor, outcome)
    rclpy.try_shutdown(context=context)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    scenario = default_scenario() if args.seed is None else random_scenario(args.seed)

    def interrupted(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, interrupted)
    laws = ["jacobian", "ann"] if args.compare else [args.law]
    summaries = []
    for law in laws:
        run_args = argparse.Namespace(**{**vars(args), "law": law,
                                         "out": args.out / law if args.compare else args.out})
        summaries.append(servo_once(run_args, scenario))
        if summaries[-1]["outcome"] == "interrupted":
            break
    print_table(summaries)
    if args.compare:
        (args.out / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    outcomes = ", ".join(f"{s['law']} {s['outcome']}" for s in summaries)
    print(f"annvs: {outcomes}; summary in {args.out / 'summary.json'}")
    return 0 if all(s["converged"] for s in summaries) and len(summaries) == len(laws) else 1


if __name__ == "__main__":
    sys.exit(main())
