"""``annvs-run``'s command line: the options, their checks (a bad one exits 2 naming it) and
the parameters each node of a run gets from them."""

from __future__ import annotations

import argparse
import math
import re
from datetime import datetime
from pathlib import Path

import numpy as np
import yaml

from annvs.nodes import LOOP
from annvs.nodes import script as script_of
from annvs_controller.laws import law_refusal
from annvs_controller.params import COMMAND_INTERFACES, LAWS
from annvs_msgs_py import topics
from annvs_msgs_py.poses import xyz_rpy
from annvs_scenarios.scenarios import ROBOT_NAMES, Scenario, ann_refusal
from annvs_vision import targets
from annvs_vision.target import MOTIONS
from annvs_vision.targets import TARGET_NAMES

MAX_TIME = 3600.0  # s, the largest --max-time
SEED_MAX = 2**32 - 1


def node_params(args: argparse.Namespace, scenario: Scenario) -> dict[str, dict]:
    """Parameters of each node for this run, in start order (a --params-file overrides them)."""
    record = {} if args.no_record else {script_of("recorder"): {"output": str(args.out / "bag")}}
    if record and args.no_record_images:
        image = topics.resolve(topics.IMAGE_RAW, args.namespace or "/")
        record[script_of("recorder")]["exclude"] = f"^{re.escape(image)}$"
    params = {
        **record,
        script_of("sim"): {"robot": args.robot, "initial_q": [float(v) for v in scenario.q0],
                      "real_time_factor": args.real_time_factor,
                      "commander": "annvs_controller",
                      "command_interface": args.command_interface,
                      # as the README's controller YAML: streaming needs it
                      "allow_nonzero_velocity_at_trajectory_end": True},
        script_of("camera"): {"target": args.target, "target_pose": xyz_rpy(scenario.target_pose),
                         "desired_pose": xyz_rpy(scenario.desired_pose),
                         "image_rate": args.image_rate,  # the target moves from the servo's start
                         **({"feature_source": "image"} if args.features == "image" else {})},
        script_of("features"): {"target": args.target,
                                "desired_pose": xyz_rpy(scenario.desired_pose)},
        script_of("controller"): {"law": args.law, "command_interface": args.command_interface,
                             "wait_for_subscribers": 1 + len(record),
                             "wait_for_status_subscribers": 1 + len(record)},
    }
    if (args.robot, args.target) != ("puma560", "box"):  # the network of this arm and target
        from annvs_controller.ann import shipped_model  # (the node's default: the PUMA's, box)

        params[script_of("controller")]["model_path"] = str(shipped_model(args.robot,
                                                                          args.target))
    return {script: p for script, p in params.items()
            if script == script_of("recorder") or script in args.scripts}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, checked (a bad option exits 2 naming it), with ``scripts`` (the nodes
    to start) and ``out`` (made if it is not there)."""
    p = argparse.ArgumentParser(description="The whole annvs system in one command.")
    for add in (_run_options, _graph_options, _output_options, _target_options):
        add(p)
    args = p.parse_args(argv)
    if args.nodes is None:
        args.nodes = ",".join(n for n in LOOP if n != "features" or args.features == "image")
    args.scripts = [script_of(n) for n in LOOP if n in _node_list(args.nodes)]
    args.out = args.out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    if why := _value_problem(args) or _target_problem(args) or _file_problem(args):
        p.error(why)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        p.error(f"--out {args.out}: {err.strerror or err}")
    return args


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560", choices=ROBOT_NAMES,
                   help="the arm: the sim's robot parameter, its scenario's target placement")
    p.add_argument("--law", default="jacobian", choices=list(LAWS), help="control law")
    p.add_argument("--command-interface", default="joint_command",
                   choices=list(COMMAND_INTERFACES),
                   help="what the controller publishes and the sim takes: annvs's joint_command, "
                        "or ros2_control's forward_velocity or joint_trajectory")
    p.add_argument("--features", default="projected", choices=["projected", "image"],
                   help="projected by the camera node, or image: the camera renders images and "
                        "annvs-features detects the target in them")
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
    p.add_argument("--nodes", default=None,
                   help="start only these of sim,camera,features,controller (the others run "
                        "elsewhere; default the loop's: features with --features image)")
    p.add_argument("--discovery-range", default="LOCALHOST", choices=["LOCALHOST", "SUBNET"],
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET for nodes on several hosts")


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--no-record-images", action="store_true",
                   help="leave /camera/image_raw (1 MB each) out of the bag")
    p.add_argument("--image-rate", type=float, default=10.0,
                   help="camera image rate, Hz (0..30, 0 = no image; with --features image the "
                        "images come at the frame rate)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _target_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", default="box",
                   help=f"what the camera sees: {', '.join(TARGET_NAMES)} (box: the paper's 8 "
                        "dots; apriltag: two tags on a roof) or a target .yaml file")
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
        (nodes and all(n in LOOP for n in nodes),
         f"--nodes {args.nodes!r}: expected some of {','.join(LOOP)}"),
        (args.features == "image" or "features" not in nodes,
         "--nodes features: the features node runs with --features image"),
    )
    return next((why for ok, why in checks if not ok), "")


def _target_problem(args: argparse.Namespace) -> str:
    """What is wrong with ``--target`` for the laws ('' if nothing), with ``target`` (the
    ``targets`` object; a target file's path made absolute, for the nodes) and ``laws`` (those
    to run: with ``--compare`` every law that runs on the target, the others said in a line)."""
    try:
        args.target_object = targets.named(args.target)
    except ValueError as err:
        return f"--target: {err}"
    if args.target not in targets.TARGET_NAMES:
        args.target = str(Path(args.target).resolve())
    points = args.target_object.points()
    args.laws = [law for law in LAWS if not law_refusal(law, points)] if args.compare \
        else [args.law]
    if not args.compare and (why := law_refusal(args.law, points)):
        return f"--law {args.law} --target {args.target}: {why}"
    for law in sorted(set(LAWS) - set(args.laws)) if args.compare else []:
        print(f"--compare: no {law} run: {law_refusal(law, points)}")
    ann = "--compare" if args.compare else "--law ann"
    why = ann_refusal(args.robot, None, args.target) if "ann" in args.laws else ""
    return f"{ann}: {why}" if why else ""


def _file_problem(args: argparse.Namespace) -> str:
    """What is wrong with ``--params-file`` or ``--out`` ('' if nothing)."""
    if args.params_file is not None and (why := params_file_problem(args.params_file)):
        return f"--params-file {args.params_file}: {why}"
    if args.out.exists() and not args.out.is_dir():
        return f"--out {args.out} is a file, not a directory"
    bags = [args.out / law / "bag" for law in args.laws] if args.compare else [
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
