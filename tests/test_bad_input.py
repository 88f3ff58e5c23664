"""Bad command lines and parameters for every entry script but annvs-controller: each gives a
non-zero exit and one message naming the problem, never a traceback.

The rows run each script's ``main`` in this process (fast); a few run the installed scripts as
processes, to check what a user sees on the terminal.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import re
import subprocess
import sys
import traceback
from pathlib import Path

import pytest

from annvs_bag.bagfile import BagWriter
from annvs_rclpy import launch

ROOT = Path(__file__).resolve().parents[1]
NOT_FINITE = r"parameter 'rate' = (nan|inf): expected .*<= value <="


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    """Paths the rows refer to as {name}."""
    d = tmp_path_factory.mktemp("bad")
    good = BagWriter(d / "good")
    good.add_topic("/t", "std_msgs/msg/String", "string data\n", [])
    good.write("/t", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", 1, 1)
    good.close()
    binary = d / "binary"
    binary.mkdir()
    (binary / "metadata.yaml").write_bytes(b"\x89\xff\xfe\x00\x01binary")
    (d / "params_binary.yaml").write_bytes(b"\x00\xff\xfe garbage: [")
    (d / "a_file").write_text("not a directory\n")
    (d / "full").mkdir()
    (d / "full" / "x").write_text("x")
    return {"good": str(d / "good"), "binary": str(binary),
            "params_binary": str(d / "params_binary.yaml"), "a_file": str(d / "a_file"),
            "missing": str(d / "missing"), "full": str(d / "full"),
            "unwritable": "/proc/annvs/out", "out": str(d / "out")}


def _node(module: str, script: str):
    def main(argv: list[str]) -> None:
        importlib.import_module(module).main([script, *argv])
    return main


def _cli(module: str):
    def main(argv: list[str]) -> int | None:
        return importlib.import_module(module).main(argv)
    return main


def _run_all(argv: list[str]) -> None:
    importlib.import_module("annvs.cli").parse_args(argv)


SIM, CAMERA = _node("annvs_sim.node", "annvs-sim"), _node("annvs_vision.node", "annvs-camera")
RECORD, REPLAY = _node("annvs_bag.record", "annvs-record"), _node("annvs_bag.replay",
                                                                   "annvs-replay")
INFO, PLOT = _cli("annvs_bag.info"), _cli("annvs_bag.plot")
DATASET, TRAIN = _cli("annvs_learning.dataset"), _cli("annvs_learning.train")
BENCH = _cli("annvs_learning.evaluate")

ROS = "--ros-args"
ROWS = [  # (id, main, argv, what the message must name)
    ("sim-p-without-value", SIM, [ROS, "-p", "rate"], r"bad ROS arguments.*-p rate"),
    ("sim-params-file-missing", SIM, [ROS, "--params-file", "{missing}"],
     r"bad ROS arguments.*params file.*missing"),
    ("sim-params-file-binary", SIM, [ROS, "--params-file", "{params_binary}"],
     r"bad ROS arguments.*params file"),
    ("sim-rate-nan", SIM, [ROS, "-p", "rate:=.nan"], NOT_FINITE),
    ("sim-rate-low", SIM, [ROS, "-p", "rate:=10.0"], r"parameter 'rate'.*500"),
    ("sim-command-timeout-1e9", SIM, [ROS, "-p", "command_timeout:=1e9"],
     r"parameter 'command_timeout'.*<= 1"),
    ("sim-rtf-zero", SIM, [ROS, "-p", "real_time_factor:=0.0"], r"'real_time_factor'"),
    ("sim-rtf-text", SIM, [ROS, "-p", "real_time_factor:=fast"], r"'real_time_factor'"),
    ("sim-initial-q", SIM, [ROS, "-p", "initial_q:=[9.0,0.0,0.0,0.0,0.0,0.0]"], r"'initial_q'"),
    ("sim-initial-q-two", SIM, [ROS, "-p", "initial_q:=[1.0,2.0]"],
     r"'initial_q'.*6 joint angles inside"),
    ("sim-camera-mount", SIM, [ROS, "-p", "camera_mount:=[5.0,0.0,0.0,0.0,0.0,0.0]"],
     r"'camera_mount'"),
    ("camera-rate-1e-300", CAMERA, [ROS, "-p", "rate:=1e-300"], r"parameter 'rate'"),
    ("camera-rate-inf", CAMERA, [ROS, "-p", "rate:=.inf"], NOT_FINITE),
    ("camera-image-rate", CAMERA, [ROS, "-p", "image_rate:=31.0"], r"'image_rate'"),
    ("camera-seed", CAMERA, [ROS, "-p", "seed:=-1"], r"'seed'"),
    ("camera-pose", CAMERA, [ROS, "-p", "target_pose:=[1.0,2.0]"], r"'target_pose'"),
    ("camera-noise", CAMERA, [ROS, "-p", "noise_sigma:=-1.0"], r"'noise_sigma'"),
    ("camera-imagesize", CAMERA, [ROS, "-p", "imagesize:=[0,0]"], r"'imagesize'"),
    ("camera-speed", CAMERA, [ROS, "-p", "target_speed:=1e6"], r"'target_speed'"),
    ("camera-f-nan", CAMERA, [ROS, "-p", "f:=.nan"], r"parameter 'f'"),
    ("record-depth", RECORD, [ROS, "-p", "queue_depth:=0"], r"'queue_depth'"),
    ("record-flush", RECORD, [ROS, "-p", "flush_period:=.inf"], r"'flush_period'"),
    ("record-regex", RECORD, [ROS, "-p", "include:=("], r"'include'"),
    ("record-output-unwritable", RECORD, [ROS, "-p", "output:={unwritable}"], r"'output'"),
    ("record-output-full", RECORD, [ROS, "-p", "output:={full}"], r"'output'.*not empty"),
    ("replay-no-bag", REPLAY, [], r"parameter 'bag'"),
    ("replay-missing", REPLAY, ["{missing}"], r"no such bag"),
    ("replay-binary-metadata", REPLAY, ["{binary}"], r"metadata.yaml: not rosbag2 metadata"),
    ("replay-rate-nan", REPLAY, ["{good}", "--rate", "nan"], r"parameter 'rate'"),
    ("replay-rate-text", REPLAY, ["{good}", "--rate", "x"], r"--rate"),
    ("replay-offset", REPLAY, ["{good}", "--start-offset", "-1"], r"'start_offset'"),
    ("replay-delay", REPLAY, ["{good}", ROS, "-p", "delay:=1e9"], r"'delay'"),
    ("bag-info-missing", INFO, ["{missing}"], r"no such bag"),
    ("bag-info-binary-metadata", INFO, ["{binary}"], r"not rosbag2 metadata"),
    ("bag-info-reindex-unwritable", INFO, ["{good}", "--reindex", "{unwritable}"],
     r"/proc/annvs"),
    ("bag-info-reindex-full", INFO, ["{good}", "--reindex", "{full}"], r"not empty"),
    ("plot-missing", PLOT, ["{missing}"], r"no such bag"),
    ("plot-binary-metadata", PLOT, ["{binary}"], r"not rosbag2 metadata"),
    ("plot-out-file", PLOT, ["{good}", "--out", "{a_file}"], r"--out .* is a file"),
    ("dataset-episodes", DATASET, ["--episodes", "0"], r"--episodes"),
    ("dataset-seed", DATASET, ["--seed-start", "-5"], r"--seed-start"),
    ("dataset-model", DATASET, ["--model", "{a_file}"], r"--model.*a_file"),
    ("dataset-out", DATASET, ["--out", "{unwritable}"], r"--out"),
    ("dataset-family", DATASET, ["--family", "moon"], r"--family.*invalid choice"),
    ("dataset-ray-address", DATASET, ["--ray-address", "head"], r"--ray-address head: expected"),
    ("dataset-ray-unreachable", DATASET, ["--ray-address", "127.0.0.1:1", "--out",
                                          "{out}/p.npz", "--no-progress"],
     r"--ray-address 127.0.0.1:1: cannot reach"),
    ("train-no-data", TRAIN, ["--out", "{out}/m.safetensors"], r"--data"),
    ("train-missing-data", TRAIN, ["--data", "{missing}", "--out", "{out}/m.safetensors"],
     r"pattern file .*missing"),
    ("train-corrupt-data", TRAIN, ["--data", "{a_file}", "--out", "{out}/m.safetensors"],
     r"pattern file .*a_file"),
    ("train-epochs", TRAIN, ["--epochs", "0"], r"--epochs"),
    ("train-out", TRAIN, ["--out", "{a_file}/m"], r"--out"),
    ("train-ray-address", TRAIN, ["--regenerate", "{out}/m", "--ray-address", "x:y", "--out",
                                    "{out}/m.safetensors"],
     r"--ray-address x:y"),
    ("train-ray-without-regenerate", TRAIN, ["--ray-address", "local", "--out",
                                              "{out}/m.safetensors"], r"--regenerate"),
    ("train-teacher-factored", TRAIN, ["--regenerate", "{out}/m", "--teacher", "epipolar"],
     r"--teacher epipolar: .*--structure gain"),
    ("train-true-camera-nominal", TRAIN, ["--regenerate", "{out}/m", "--true-camera"],
     r"--true-camera: .*not 'workspace'"),
    ("bench-starts", BENCH, ["--starts", "0"], r"--starts"),
    ("bench-max-time", BENCH, ["--max-time", "nan"], r"--max-time"),
    ("bench-model", BENCH, ["--model", "{missing}"], r"--model.*missing"),
    ("bench-json", BENCH, ["--json", "{unwritable}"], r"--json"),
    ("bench-family", BENCH, ["--families", "moon"], r"--families.*invalid choice"),
    ("bench-ray-address", BENCH, ["--ray-address", "head"], r"--ray-address head: expected"),
    ("bench-ray-unreachable", BENCH, ["--ray-address", "127.0.0.1:1", "--starts", "1",
                                      "--no-progress"], r"--ray-address 127.0.0.1:1: cannot reach"),
    ("run_all-seed", _run_all, ["--seed", "-1"], r"--seed -1"),
    ("run_all-max-time-nan", _run_all, ["--max-time", "nan"], r"--max-time nan"),
    ("run_all-max-time-inf", _run_all, ["--max-time", "inf"], r"--max-time inf"),
    ("run_all-rtf", _run_all, ["--real-time-factor", "0"], r"--real-time-factor"),
    ("run_all-out-file", _run_all, ["--out", "{a_file}"], r"--out .* is a file"),
    ("run_all-out-unwritable", _run_all, ["--out", "{unwritable}"], r"--out"),
    ("run_all-params-missing", _run_all, ["--params-file", "{missing}"], r"no such file"),
    ("run_all-params-binary", _run_all, ["--params-file", "{params_binary}"], r"--params-file"),
    ("run_all-domain", _run_all, ["--domain-id", "999"], r"--domain-id"),
    ("run_all-target", _run_all, ["--target", "qr"], r"--target: target 'qr': not one of box"),
    ("run_all-target-file", _run_all, ["--target", "{missing}.yaml"], r"--target: target file"),
    ("run_all-law-on-one-tag", _run_all, ["--law", "epipolar", "--target", "apriltag_one"],
     r"--law epipolar --target apriltag_one: the epipolar law needs 8 target points"),
    ("run_all-no-network-for-target", _run_all, ["--law", "ann", "--target", "aruco"],
     r"--law ann: no network for robot puma560, target aruco"),
    ("camera-target", CAMERA, [ROS, "-p", "target:=qr"], r"parameter 'target'"),
    ("camera-target-edges", CAMERA, [ROS, "-p", "target:=apriltag", "-p", "draw_edges:=true"],
     r"draw_edges: the box's edges; target 'apriltag' has none"),
]


NODES = (SIM, CAMERA, RECORD, REPLAY)


def run_row(main, argv: list[str]) -> tuple[int | str | None, str]:
    """Exit code and output of one row's ``main``, run in this process."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code
        except Exception:  # noqa: BLE001 (reported as the traceback a user would see)
            out.write(traceback.format_exc())
            code = "exception"
    return code, out.getvalue()


@pytest.fixture(scope="module")
def node_results(files) -> dict[str, list]:
    """The node rows, run in one child process in a graph of its own: a node made in the test
    process would leave DDS threads behind, and a later fork (dataset workers) could hang."""
    env = launch.ros_env(launch.held_domain_id())
    proc = subprocess.run([sys.executable, __file__, json.dumps(files)], env=env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.timeout(250)
@pytest.mark.parametrize(("main", "argv", "pattern"), [r[1:] for r in ROWS],
                         ids=[r[0] for r in ROWS])
def test_bad_input_fails_with_one_named_line(request, main, argv, pattern, files):
    row = request.node.callspec.id
    if main in NODES:
        code, text = request.getfixturevalue("node_results")[row]
    else:
        code, text = run_row(main, [a.format(**files) for a in argv])
    assert code not in (0, None), text
    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if "error:" in ln]
    assert len(errors) == 1, text
    assert re.search(pattern, errors[0]), errors[0]


PROCESS_ROWS = [  # the installed scripts, as a user runs them
    (["annvs-sim", ROS, "-p", "rate"], r"error: bad ROS arguments"),
    (["annvs-camera", ROS, "-p", "rate:=1e-300"], r"error: parameter 'rate'"),
    (["annvs-bag-info", "{binary}"], r"error: .*not rosbag2 metadata"),
    (["annvs-plot", "{good}", "--out", "{a_file}"], r"error: --out"),
]


@pytest.mark.timeout(120)
def test_entry_scripts_print_one_line_no_traceback(files):
    env = launch.ros_env(launch.held_domain_id())
    procs = [subprocess.Popen(
        [str(Path(sys.executable).with_name(argv[0])), *[a.format(**files) for a in argv[1:]]],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for argv, _ in PROCESS_ROWS]
    for proc, (argv, pattern) in zip(procs, PROCESS_ROWS, strict=True):
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode != 0, (argv, out)
        assert "Traceback" not in out, out
        assert re.search(pattern, out), (argv, out)


if __name__ == "__main__":  # the node rows, for node_results: {row id: [code, output]}
    paths = json.loads(sys.argv[1])
    print(json.dumps({r[0]: run_row(r[1], [a.format(**paths) for a in r[2]])
                      for r in ROWS if r[1] in NODES}))
