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
    annvs-run --robot ur5 --law epipolar   # another arm (its scenario; the sim's robot:=ur5)
    annvs-run --target-motion circular --target-speed 0.05 --max-time 20
    annvs-run --nodes sim --discovery-range SUBNET --domain-id 7  # host A
    annvs-run --nodes camera,controller --discovery-range SUBNET --domain-id 7
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

from annvs.cli import node_params, parse_args
from annvs.monitor import Monitor, SimClock, live_subscribers
from annvs.nodes import script as script_of
from annvs.processes import STARTUP_TIMEOUT, dead, linger, recorder_name, start_node, wait_for
from annvs.report import print_table, summarise
from annvs_msgs_py import topics
from annvs_rclpy import launch
from annvs_scenarios.scenarios import Scenario, default_scenario, random_scenario, robot_named

LINGER = 0.3  # s of wall time before stopping: the last messages reach the recorder
FAILURE_GRACE = 1.0  # sim s the others keep running after a child died: the sim halts the arm
                     # (command timeout 0.1 s), the recorder records it


def run(args: argparse.Namespace, scenario: Scenario, env: dict, monitor: Monitor, executor,
        procs: dict, clock: SimClock) -> str:
    """Start the nodes in stages, servo, and return the outcome as a word.

    The recorder starts first; the controller last, once the camera's features and the sim's
    /clock flow, and it holds until the sim and the recorder listen to its commands, so the
    whole servo run is seen and recorded from its first step. run_all itself waits for live
    subscribers: the sim (its /clock flows) and this run's recorder (a node name of its own)
    subscribed to the command topic and /servo/status, every child alive; a stale match left by a
    killed process does not count. ``--max-time`` runs from the controller's start, in sim time.
    """
    params = node_params(args, scenario)
    for script in params:
        if script != script_of("controller"):
            procs[script] = start_node(args, script, params[script], env)
    why = wait_for(executor, procs, lambda: monitor.features and clock.now is not None,
                   f"{topics.FEATURES} and /clock")
    if why:
        return why
    monitor.node.destroy_subscription(monitor.features_sub)  # seen: 50 callbacks/s less
    if script_of("controller") in params:
        procs[script_of("controller")] = start_node(args, script_of("controller"),
                                               params[script_of("controller")], env)
    t_start = clock.now
    ns = monitor.namespace
    command = topics.resolve(topics.COMMAND_TOPICS[args.command_interface], ns)
    need = {command: {"annvs_sim"}}
    if not args.no_record:
        need[command].add(recorder_name())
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
                   procs.get(script_of("sim")))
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
    robot = robot_named(args.robot)
    scenario = default_scenario(robot, args.target_object) if args.seed is None else \
        random_scenario(args.seed, robot, target=args.target_object)

    def interrupted(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, interrupted)
    laws = args.laws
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
