"""The whole annvs system in one command: sim, camera, controller (and recorder) as processes.

Starts each node as its own OS process in a fresh ROS 2 graph (own reserved ROS_DOMAIN_ID,
localhost discovery), optionally in a namespace or only some of the nodes (the others run on
another host: ``--nodes``, ``--discovery-range SUBNET``), waits until the controller reports,
servos until converged or ``--max-time`` (simulation seconds), stops every child (SIGINT,
SIGTERM, SIGKILL), prints a summary and writes ``--out DIR/summary.json``. A moving target
(``--target-motion``) is tracked until ``--max-time``; the summary then has tracking statistics
after the transient. Exit status 0 if and only if the servo converged (static target) or
tracked (moving target).

    annvs-run                              # default scenario, Jacobian law (= python run_all.py)
    annvs-run --seed 3 --out runs/s3
    annvs-run --target-motion circular --target-speed 0.05 --max-time 20
    annvs-run --nodes sim --discovery-range SUBNET --domain-id 7  # host A
    annvs-run --nodes camera,controller --discovery-range SUBNET --domain-id 7
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import yaml

from annvs_bag import bagfile
from annvs_controller.params import LAWS
from annvs_msgs_py import cdr, convert, schemas, topics
from annvs_msgs_py.poses import xyz_rpy
from annvs_msgs_py.status import Status, StatusCode
from annvs_rclpy import launch
from annvs_scenarios.episodes import pose_error
from annvs_scenarios.scenarios import Scenario, default_scenario, random_scenario
from annvs_vision.target import MOTIONS

STARTUP_TIMEOUT = 30.0  # s of wall time for the nodes to come up and the controller to report
LINGER = 0.3  # s of wall time before stopping: the last messages reach the recorder
FAILURE_GRACE = 1.0  # sim s the others keep running after a child died: the sim halts the arm
                     # (command timeout 0.1 s), the recorder records it
NODES = {"sim": "annvs-sim", "camera": "annvs-camera", "controller": "annvs-controller"}
MAX_TIME = 3600.0  # s, the largest --max-time
RECORDER_NICE = 10  # the recorder's CPU priority below the loop's: on 2 saturated cores the
# control loop goes first (at equal priority it served half the frames of a moving-target run);
# the recorder buffers, and counts what it drops
SEED_MAX = 2**32 - 1


def node_params(args: argparse.Namespace, scenario: Scenario) -> dict[str, dict]:
    """Parameters of each node for this run, in start order (a --params-file overrides them)."""
    record = {} if args.no_record else {"annvs-record": {"output": str(args.out / "bag")}}
    if record and args.no_record_images:
        image = topics.resolve(topics.IMAGE_RAW, args.namespace or "/")
        record["annvs-record"]["exclude"] = f"^{re.escape(image)}$"
    params = {
        **record,
        "annvs-sim": {"initial_q": [float(v) for v in scenario.q0],
                      "real_time_factor": args.real_time_factor,
                      "commander": "annvs_controller"},
        "annvs-camera": {"target_pose": xyz_rpy(scenario.target_pose),
                         "desired_pose": xyz_rpy(scenario.desired_pose),
                         "image_rate": args.image_rate},  # the target moves from the servo's start
        "annvs-controller": {"law": args.law, "wait_for_subscribers": 1 + len(record),
                             "wait_for_status_subscribers": 1 + len(record)},
    }
    return {script: p for script, p in params.items()
            if script == "annvs-record" or script in args.scripts}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, checked (a bad option exits 2 naming it), with ``scripts`` (the nodes
    to start) and ``out`` (made if it is not there)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for add in (_run_options, _graph_options, _output_options, _target_options):
        add(p)
    args = p.parse_args(argv)
    args.scripts = [NODES[n] for n in NODES if n in _node_list(args.nodes)]
    args.out = args.out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    if why := _value_problem(args) or _file_problem(args):
        p.error(why)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        p.error(f"--out {args.out}: {err.strerror or err}")
    return args


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--law", default="jacobian", choices=list(LAWS), help="control law")
    p.add_argument("--compare", action="store_true",
                   help="run every law (jacobian, ann, epipolar) on the same start, side by side")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<time>)")
    p.add_argument("--max-time", type=float, default=30.0,
                   help=f"time limit of the run from the controller's start, sim seconds, "
                        f"0 < value <= {MAX_TIME:g}")
    p.add_argument("--seed", type=int, default=None,
                   help=f"random start from the envelope, 0..{SEED_MAX}")
    p.add_argument("--real-time-factor", type=float, default=1.0,
                   help="sim speed vs wall clock, 0.01..100")
    p.add_argument("--params-file", type=Path, default=None, help="ROS 2 params YAML for all nodes")


def _graph_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID of the run (default: one reserved in 1..100)")
    p.add_argument("--namespace", default="",
                   help="run the system in this ROS namespace (e.g. /robot1; /clock too)")
    p.add_argument("--nodes", default=",".join(NODES),
                   help="start only these of sim,camera,controller (the others run elsewhere)")
    p.add_argument("--discovery-range", default="LOCALHOST", choices=["LOCALHOST", "SUBNET"],
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET for nodes on several hosts")


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--no-record-images", action="store_true",
                   help="leave /camera/image_raw (1 MB each) out of the bag")
    p.add_argument("--image-rate", type=float, default=10.0,
                   help="camera image rate, Hz (0..30, 0 = no image)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _target_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target-motion", default="static", choices=list(MOTIONS),
                   help="target motion (a moving target is tracked until --max-time)")
    p.add_argument("--target-speed", type=float, default=0.05, help="m/s, linear or circular")
    p.add_argument("--target-direction", type=float, nargs=3, default=(0.0, 1.0, 0.0),
                   metavar=("X", "Y", "Z"), help="linear motion direction in world")
    p.add_argument("--target-radius", type=float, default=0.1, help="circular motion radius, m")


def _node_list(nodes: str) -> list[str]:
    """The node names of ``--nodes`` (comma-separated)."""
    return [n.strip() for n in nodes.split(",") if n.strip()]


def _value_problem(args: argparse.Namespace) -> str:
    """The first option with a value out of its range, as an error line ('' if none)."""
    nodes = _node_list(args.nodes)
    checks = (
        (np.isfinite(args.target_speed) and 0 <= args.target_speed <= 1.0,
         "--target-speed must be in 0..1 m/s"),
        (np.all(np.isfinite(args.target_direction)) and any(args.target_direction),
         "--target-direction must be a finite non-zero vector"),
        (np.isfinite(args.target_radius) and args.target_radius > 0,
         "--target-radius must be > 0"),
        (math.isfinite(args.max_time) and 0 < args.max_time <= MAX_TIME,
         f"--max-time {args.max_time}: expected 0 < value <= {MAX_TIME:g} (sim seconds)"),
        (math.isfinite(args.real_time_factor) and 0.01 <= args.real_time_factor <= 100,
         f"--real-time-factor {args.real_time_factor}: expected 0.01..100"),
        (args.seed is None or 0 <= args.seed <= SEED_MAX,
         f"--seed {args.seed}: expected 0..{SEED_MAX}"),
        (0 <= args.image_rate <= 30, "--image-rate must be in 0..30"),
        (args.domain_id is None or 0 <= args.domain_id <= 232, "--domain-id must be in 0..232"),
        (not args.namespace or re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", args.namespace),
         f"--namespace {args.namespace!r}: expected e.g. /robot1"),
        (nodes and all(n in NODES for n in nodes),
         f"--nodes {args.nodes!r}: expected some of {','.join(NODES)}"),
    )
    return next((why for ok, why in checks if not ok), "")


def _file_problem(args: argparse.Namespace) -> str:
    """What is wrong with ``--params-file`` or ``--out`` ('' if nothing)."""
    if args.params_file is not None and (why := params_file_problem(args.params_file)):
        return f"--params-file {args.params_file}: {why}"
    if args.out.exists() and not args.out.is_dir():
        return f"--out {args.out} is a file, not a directory"
    bags = [args.out / law / "bag" for law in LAWS] if args.compare else [
        args.out / "bag"]
    if not args.no_record and any(b.exists() for b in bags):
        return f"{args.out} already holds a bag: choose another --out"
    return ""


def params_file_problem(path: Path) -> str:
    """Why ``path`` is not a ROS 2 parameters YAML ('' if it looks like one)."""
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        return "no such file"
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        return " ".join(str(err).split())
    if not isinstance(data, dict):
        return "expected a mapping of node names to {ros__parameters: {...}}"
    return ""  # the nodes check the rest; run_all prints a failing node's own error line


class Monitor:
    """run_all's own node: follows /servo/status and the poses, counts messages per topic."""

    def __init__(self, context, count: bool, namespace: str = "", series: bool = False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped, PoseStamped

        from annvs_msgs_py import qos

        self.node = rclpy.create_node("annvs_run_all", context=context,
                                      namespace=namespace or None)
        self.namespace = self.node.get_namespace()
        self.status: Status | None = None
        self.converged_at: float | None = None  # servo time of the first converged status
        self.tracking_at: float | None = None  # servo time of the first tracking status
        self.errors: list[tuple[float, float]] = []  # (servo time s, ‖e‖ px) of each step
        # raw poses per topic, decoded once at the end: every one with ``series`` (the pose lag
        # of a moving target), else the last one
        self.poses: dict[str, list[bytes]] = {topics.CAMERA_POSE: [], topics.TARGET_POSE: []}
        self.series = series
        self.features = False  # the camera's features flow
        self._motion_client = None  # the camera's parameter client, for the target motion
        self._motion: tuple | None = None  # (values, sent, future) until the camera replies
        self.counts: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, self.on_status,
                                      qos.STREAM)
        for name in (topics.CAMERA_POSE, topics.TARGET_POSE):
            self.node.create_subscription(PoseStamped, name, self._keep(name), qos.STREAM, raw=True)
        self.features_sub = self.node.create_subscription(  # until features flow
            PolygonStamped, topics.FEATURES, self.on_features, qos.STREAM, raw=True)
        if count:  # without a recorder, whose bag has the counts
            self.node.create_timer(0.5, self.discover)

    def discover(self) -> None:
        """Count every topic of the graph (raw, no decoding)."""
        from annvs_msgs_py import qos

        for name, types in self.node.get_topic_names_and_types():
            if name in self.counts or name.startswith("/rosout") or name == "/parameter_events":
                continue
            if self.namespace != "/" and not name.startswith(self.namespace + "/"):
                continue  # another system's
            try:
                msg_type = schemas.message_class(types[0])
            except schemas.SchemaError:
                continue  # a foreign type not installed here: not counted
            self.counts[name] = 0
            profile = qos.LATCHED if topics.relative(name, self.namespace) in (
                topics.ROBOT_DESCRIPTION, topics.FEATURES_DESIRED) else qos.STREAM
            self.node.create_subscription(msg_type, name, self._counter(name), profile, raw=True)

    def _counter(self, name: str):
        def count(_msg: bytes) -> None:
            self.counts[name] += 1
        return count

    def on_status(self, msg) -> None:
        try:
            self.status = convert.from_status(msg)
        except ValueError as err:
            self.node.get_logger().warning(f"/servo/status rejected: {err}")
            return
        t = self.status.value("servo_time_s")
        if self.status.code == StatusCode.CONVERGED and self.converged_at is None:
            self.converged_at = t
        if self.status.code == StatusCode.TRACKING and self.tracking_at is None:
            self.tracking_at = t
        if not self.status.holding:
            self.errors.append((t, self.status.value("error_px")))
            self.servo_start = convert.from_stamp(msg.header.stamp) - t

    def on_features(self, _msg: bytes) -> None:
        self.features = True

    def _keep(self, name: str):
        raws = self.poses[name]

        def keep(raw: bytes) -> None:
            if self.series:
                raws.append(raw)
            else:
                raws[:] = [raw]
        return keep

    def start_motion(self, values: dict) -> None:
        """Set the camera node's target motion live (it moves from where the target is), as the
        servo takes its first step: a target that moved while the nodes came up could have left
        the view before the servo began."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        if self._motion_client is None:
            self._motion_client = AsyncParameterClient(self.node, "annvs_camera")
        future = self._motion_client.set_parameters(
            [Parameter(k, value=v) for k, v in values.items()])

        def done(f) -> None:
            bad = [r.reason for r in f.result().results if not r.successful]
            if bad:
                print(f"annvs: target motion refused by the camera: {bad}", flush=True)
        future.add_done_callback(done)
        self._motion = (values, time.monotonic(), future)

    def retry_motion(self, after: float = 1.0) -> None:
        """Send the target motion again while its request has no reply after ``after`` s of
        wall time (a request sent while the reply path still matches can be lost: the target
        then never moved)."""
        if self._motion is None:
            return
        values, sent, future = self._motion
        if future.done():
            self._motion = None
        elif time.monotonic() - sent > after:
            self.start_motion(values)

    def tracking(self, desired_pose: np.ndarray) -> dict:
        """Tracking statistics after the transient (from the first tracking status, else the
        second half of the run): mean, median and p95 ‖e‖ px, mean and p95 pose lag mm."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message

        if not self.errors:
            return {}
        t = np.array([e[0] for e in self.errors])
        e = np.array([e[1] for e in self.errors])
        start = self.tracking_at if self.tracking_at is not None else t[-1] / 2
        steady = e[t >= start]

        def series(raws):
            msgs = [deserialize_message(r, PoseStamped) for r in raws]
            return (np.array([convert.from_stamp(m.header.stamp) for m in msgs]),
                    [convert.from_pose_stamped(m) for m in msgs])

        out = {"from_servo_time_s": float(start), "mean_error_px": float(np.mean(steady)),
               "median_error_px": float(np.median(steady)),
               "p95_error_px": float(np.percentile(steady, 95))}
        (tc, cams), (tt, targets) = (series(self.poses[n]) for n in (topics.CAMERA_POSE,
                                                                     topics.TARGET_POSE))
        if len(tt) and len(tc):
            t0 = self.servo_start + start  # sim time of the first steady step
            cam_at = dict(zip(tc.tolist(), cams, strict=True))  # a frame's stamp is its pose's:
            lags = [pose_error(cam_at[ts], T @ desired_pose)[0]  # none where the monitor
                    for ts, T in zip(tt.tolist(), targets, strict=True)  # missed that pose
                    if ts >= t0 and ts in cam_at]
            if lags:
                out |= {"mean_lag_mm": float(np.mean(lags)), "p95_lag_mm":
                        float(np.percentile(lags, 95))}
        return out

    def pose(self, name: str) -> np.ndarray | None:
        """The last pose received on ``name`` (4x4), or None."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message

        raws = self.poses[name]
        raw = raws[-1] if raws else None
        return None if raw is None else convert.from_pose_stamped(
            deserialize_message(raw, PoseStamped))


class SimClock:
    """The sim's /clock as seen by run_all (raw, the stamp read straight from the CDR bytes); in a
    namespace its remapped ``<ns>/clock``."""

    def __init__(self, node):
        from rosgraph_msgs.msg import Clock

        from annvs_msgs_py import qos

        self.now: float | None = None  # sim s
        self.received = -math.inf  # time.monotonic() of the last /clock
        name = topics.CLOCK if node.get_namespace() == "/" else node.get_namespace() + "/clock"
        node.create_subscription(Clock, name, self.on_clock, qos.STREAM, raw=True)

    def on_clock(self, raw: bytes) -> None:
        ns = cdr.header_stamp_ns(raw)  # Clock is a bare stamp: the same layout as a Header's
        if ns is not None:
            self.now, self.received = ns * 1e-9, time.monotonic()


def recorder_name() -> str:
    """The recorder's node name in this run: unique, so a killed one's stale match cannot pass."""
    return f"annvs_recorder_{os.getpid()}"


def live_subscribers(node, need: dict[str, set[str]]) -> bool:
    """Every topic of ``need`` has a subscription by each node named there, present in the graph."""
    present = set(node.get_node_names())
    for name, nodes in need.items():
        subscribed = {i.node_name for i in node.get_subscriptions_info_by_topic(name)}
        if not nodes <= subscribed & present:
            return False
    return True


def start_node(args: argparse.Namespace, script: str, params: dict, env: dict):
    cmd = launch.node_command(script, params, args.namespace)
    if script == "annvs-record":
        cmd += ["-r", f"__node:={recorder_name()}"]
    if args.params_file is not None:
        cmd += ["--params-file", str(args.params_file)]
    proc = launch.start(cmd, env, args.out / f"{script}.log",
                        nice=RECORDER_NICE if script == "annvs-record" else 0)
    proc.log = args.out / f"{script}.log"
    return proc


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
            why = error_line(p.log) if hasattr(p, "log") else ""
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


def run(args: argparse.Namespace, scenario: Scenario, env: dict, monitor: Monitor, executor,
        procs: dict, clock: SimClock) -> str:
    """Start the nodes in stages, servo, and return the outcome as a word.

    The recorder starts first; the controller last, once the camera's features and the sim's
    /clock flow, and it holds until the sim and the recorder listen to its commands, so the
    whole servo run is seen and recorded from its first step. run_all itself waits for live
    subscribers: the sim (its /clock flows) and this run's recorder (a node name of its own)
    subscribed to /joint_command and /servo/status, every child alive; a stale match left by a
    killed process does not count. ``--max-time`` runs from the controller's start, in sim time.
    """
    params = node_params(args, scenario)
    for script in params:
        if script != "annvs-controller":
            procs[script] = start_node(args, script, params[script], env)
    why = wait_for(executor, procs, lambda: monitor.features and clock.now is not None,
                   f"{topics.FEATURES} and /clock")
    if why:
        return why
    monitor.node.destroy_subscription(monitor.features_sub)  # seen: 50 callbacks/s less
    if "annvs-controller" in params:
        procs["annvs-controller"] = start_node(args, "annvs-controller",
                                               params["annvs-controller"], env)
    t_start = clock.now
    ns = monitor.namespace
    need = {topics.resolve(topics.JOINT_COMMAND, ns): {"annvs_sim"}}
    if not args.no_record:
        need[topics.resolve(topics.JOINT_COMMAND, ns)].add(recorder_name())
        need[topics.resolve(topics.SERVO_STATUS, ns)] = {recorder_name()}
    why = wait_for(executor, procs, lambda: monitor.status is not None and
                   time.monotonic() - clock.received < 1.0 and
                   live_subscribers(monitor.node, need),
                   "servo/status with live subscribers (" + ", ".join(
                       f"{t}: {' '.join(sorted(n))}" for t, n in need.items()) + ")")
    return why or servo(args, monitor, procs, executor, clock, t_start)


def servo(args: argparse.Namespace, monitor: Monitor, procs: dict, executor, clock: SimClock,
          t_start: float) -> str:
    """Spin until converged (a static target), ``--max-time`` of sim time since ``t_start``, or
    a child dies.

    The limit counts whatever the servo does (a controller that holds from its first frame
    times out too); a wall-clock limit of twice that (scaled by the real-time factor) catches a
    sim that stops its clock.
    """
    from tqdm import tqdm

    motion = None if args.target_motion == "static" else {
        "target_motion": args.target_motion, "target_speed": args.target_speed,
        "target_direction": [float(v) for v in args.target_direction],
        "target_radius": args.target_radius}
    deadline = time.monotonic() + 2 * args.max_time / args.real_time_factor + STARTUP_TIMEOUT
    bar = tqdm(total=args.max_time, unit="s", disable=args.no_progress, mininterval=0.5,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s sim, {postfix}")
    try:
        while True:
            executor.spin_once(timeout_sec=0.05)
            if died := dead(procs):
                return died
            elapsed = clock.now - t_start
            if motion is not None and not monitor.status.holding:
                monitor.start_motion(motion)
                motion = None
            monitor.retry_motion()
            bar.set_postfix_str(f"error {monitor.status.value('error_px'):.2f} px, "
                                f"{monitor.status.message}", refresh=False)
            bar.update(min(elapsed, args.max_time) - bar.n)
            if monitor.converged_at is not None and args.target_motion == "static":
                return "converged"
            if elapsed > args.max_time:
                return "tracked" if monitor.tracking_at is not None else "timeout"
            if time.monotonic() > deadline:
                return "wall-clock timeout"
    finally:
        bar.close()


def summarise(args, scenario: Scenario, monitor: Monitor, outcome: str) -> dict:
    s = monitor.status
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
        "target_motion": args.target_motion, "time_to_track_s": monitor.tracking_at,
        "tracking": monitor.tracking(scenario.desired_pose)
        if args.target_motion != "static" else None,
        "final_status": s.message if s else None,
        "final_error_px": s.value("error_px") if s and np.isfinite(s.value("error_px")) else None,
        "time_to_converge_s": monitor.converged_at,
        "iterations": int(s.value("iteration", 0)) if s else 0,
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
    if any(s["tracking"] for s in summaries):
        keys = ["time_to_track_s"] + [f"tracking {k}" for k in ("from_servo_time_s",
                "mean_error_px", "median_error_px", "p95_error_px", "mean_lag_mm", "p95_lag_mm")]
        rows += [(k, [s["tracking"].get(k.split()[-1]) if k.startswith("tracking") else s[k]
                      for s in summaries]) for k in keys]
    rows += [(f"count {t}", [s["message_counts"].get(t) for s in summaries]) for t in topics_seen]
    width = max(len(k) for k, _ in rows)
    cell = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    widths = [max(len(cell(vals[i])) for _, vals in rows) for i in range(len(summaries))]
    for k, vals in rows:
        print(f"  {k:<{width}}  " + "  ".join(f"{cell(v):<{w}}" for v, w in zip(vals, widths,
                                                                                strict=True)))


def linger(executor, clock: SimClock, sim_s: float, wall_s: float,
           sim: subprocess.Popen | None = None) -> None:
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


def servo_once(args: argparse.Namespace, scenario: Scenario) -> dict:
    """One run of the whole system with ``args.law`` into ``args.out``; its summary."""
    domain = launch.held_domain_id() if args.domain_id is None else args.domain_id
    env = launch.ros_env(domain, discovery=args.discovery_range)
    os.environ.update(env)  # run_all's own node joins the same isolated graph
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    monitor = Monitor(context, count=args.no_record, namespace=args.namespace,
                      series=args.target_motion != "static")
    clock = SimClock(monitor.node)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    procs: dict = {}
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"annvs: law {args.law}, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, namespace "
          f"{args.namespace or '/'}, nodes {','.join(args.scripts)}, logs in {args.out}",
          flush=True)
    try:
        outcome = run(args, scenario, env, monitor, executor, procs, clock)
        if dead(procs):
            print(f"annvs: {outcome}; stopping the others after {FAILURE_GRACE:.1f} s of sim "
                  "time", flush=True)
            linger(executor, clock, FAILURE_GRACE, FAILURE_GRACE / args.real_time_factor * 10,
                   procs.get(NODES["sim"]))
        else:
            linger(executor, clock, 0.0, LINGER)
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
    laws = list(LAWS) if args.compare else [args.law]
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
    ok = all(s["outcome"] in ("converged", "tracked") for s in summaries)
    return 0 if ok and len(summaries) == len(laws) else 1


if __name__ == "__main__":
    sys.exit(main())
