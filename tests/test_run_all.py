"""End to end: run_all.py servos the real processes to convergence, and fails loudly when a
node dies (the sim halts the arm within its command timeout)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

from annvs_msgs_py import convert, topics
from annvs_msgs_py.status import HOLDING

ROOT = Path(__file__).resolve().parents[1]
COMMAND, STATUS = topics.resolve(topics.JOINT_COMMAND), topics.resolve(topics.SERVO_STATUS)


def run_all(ros, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, str(ROOT / "run_all.py"), "--out", str(out), "--no-progress",
           "--domain-id", ros.env["ROS_DOMAIN_ID"], *extra]
    return subprocess.Popen(cmd, env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def children(pid: int) -> dict[str, int]:
    """Command name -> pid of the direct children of ``pid`` (from /proc)."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                argv = [Path(a.decode()).name for a in
                        (stat.parent / "cmdline").read_bytes().split(b"\0")]
                out[argv[1] if argv[0].startswith("python") else argv[0]] = int(stat.parent.name)
        except (OSError, IndexError, ValueError):
            continue
    return out


def test_importing_the_wrapper_runs_nothing_and_the_script_runs_main():
    # an option main would refuse: were the import to run it, it would exit 2, not start a run
    imported = subprocess.run([sys.executable, "-c", (
        f"import sys; sys.path.insert(0, {str(ROOT)!r}); sys.argv = ['run_all.py', '--bad']\n"
        "import annvs.run_all, run_all\nassert run_all.main is annvs.run_all.main")],
        capture_output=True, text=True, timeout=60)
    assert (imported.returncode, imported.stdout, imported.stderr) == (0, "", "")
    script = subprocess.run([sys.executable, str(ROOT / "run_all.py"), "--bad"],
                            capture_output=True, text=True, timeout=60)
    assert script.returncode == 2 and "unrecognized arguments: --bad" in script.stderr


def test_killing_the_controller_halts_the_arm_and_fails_the_run(ros, tmp_path):
    joints = ros.collect(JointState, topics.JOINT_STATES)
    commands = ros.collect(JointState, topics.JOINT_COMMAND)
    # at half speed the servo lasts long enough for a loaded machine's discovery to see it
    proc = run_all(ros, tmp_path / "run", "--max-time", "30", "--real-time-factor", "0.5")
    def moving_fast() -> bool:  # under commands this test sees too
        return bool(joints and commands) and np.abs(
            convert.from_joint_state(joints[-1], "velocity")).max() > 0.2

    assert ros.spin_until(moving_fast, timeout=60), proc.stdout.read() if proc.poll() else ""
    kids = children(proc.pid)
    controller = kids["annvs-controller"]
    nice = lambda pid: int(  # noqa: E731 (field 19 of /proc/<pid>/stat)
        (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[16])
    assert nice(kids["annvs-record"]) == min(nice(kids["annvs-sim"]) + 10, 19)  # the loop first

    os.kill(controller, signal.SIGKILL)
    # from the last command this test saw (the sim may have got one or two more that a killed
    # publisher could not redeliver to us): command timeout 0.1 s + a ramp down at 20 rad/s²
    # from ≤ 1 rad/s, plus a margin for those
    def after() -> list[tuple[float, float]]:
        t_last = max(convert.from_stamp(m.header.stamp) for m in commands)
        return [(convert.from_stamp(m.header.stamp) - t_last,
                 np.abs(convert.from_joint_state(m, "velocity")).max()) for m in joints]

    # the sim lives on for run_all's grace (1 s of sim time, however slow), holding the arm
    held = ros.spin_until(lambda: any(t > 0.8 for t, _ in after()), timeout=30)
    assert held, (max(t for t, _ in after()), proc.communicate(timeout=60)[0][-2000:])
    moving = [(t, v) for t, v in after() if t > 0.4 and v >= 1e-2]
    assert not moving, moving[:5]
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "annvs-controller exited" in output
    assert not children(proc.pid)


class _Stalled:
    """An executor whose spins stall 0.3 s (a loaded machine) while a sim's clock moves
    ``step`` sim s a spin, delivered late; ``sim`` stands for the sim's process."""

    def __init__(self, clock, step: float, exits_after: int | None = None):
        self.clock, self.step, self.spins, self.exits_after = clock, step, 0, exits_after
        self.clock.now, self.clock.received = 0.0, time.monotonic() - 1.5

    def spin_once(self, timeout_sec: float) -> None:
        time.sleep(0.3)
        self.spins += 1
        self.clock.now += self.step  # received long ago: the silence looks like a dead sim

    def poll(self) -> int | None:
        return None if self.exits_after is None or self.spins < self.exits_after else -9


def test_the_grace_after_a_death_lasts_its_sim_time_through_stalls_and_ends_with_the_sim():
    from types import SimpleNamespace

    from annvs.processes import linger

    clock = SimpleNamespace()
    stalled = _Stalled(clock, step=0.25)
    linger(stalled, clock, 1.0, 10.0, sim=stalled)
    assert clock.now >= 1.0 and stalled.spins == 4  # silent for 1 s, but the sim runs
    stalled = _Stalled(clock, step=0.1, exits_after=2)
    linger(stalled, clock, 1.0, 10.0, sim=stalled)
    assert stalled.spins == 2  # the sim exited: no grace left to wait for
    stalled = _Stalled(clock, step=0.1)
    linger(stalled, clock, 1.0, 10.0)
    assert stalled.spins == 1  # a sim run elsewhere: its silence is all run_all can see


def test_run_all_with_the_shipped_ann_converges(ros, tmp_path):
    proc = run_all(ros, tmp_path / "run", "--law", "ann", "--no-record")
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["law"] == "ann" and summary["converged"]
    assert summary["final_error_px"] < 0.5 and summary["bag"] is None
    # without a bag the counts are run_all's own, from when it discovered each topic
    assert summary["iterations"] > 50 and summary["message_counts"][COMMAND] > 50


@pytest.mark.parametrize(("name", "law"), [("ur5", "ann"), ("panda", "jacobian")])
def test_run_all_servos_another_arm_from_its_scenario(ros, tmp_path, name, law):
    """--robot: the sim gets robot:=R and the start of R's default scenario; the controller
    builds the arm from /robot_description alone (the Panda: 7 joints, J⁺ and the null-space
    joint-limit task) and, law ann, loads R's network (models/ur5, its card's chain checked
    against the description's); annvs-plot reads the Panda's seven joints from its bag."""
    from annvs_bag.plot import joint_rates, load
    from annvs_scenarios.scenarios import default_scenario, robot_named

    record = [] if name == "panda" else ["--no-record"]
    proc = run_all(ros, tmp_path / "run", "--robot", name, "--law", law, *record,
                   "--image-rate", "0", "--real-time-factor", "0.5")
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["converged"] and summary["final_pose_error_mm"] < 2.0
    assert summary["initial_q"] == default_scenario(robot_named(name)).q0.tolist()
    if record:
        return
    _, Q = joint_rates(load(next((tmp_path / "run").glob("**/*.mcap"))))
    assert Q.shape[1] == 7 and np.isfinite(Q).all() and np.abs(Q).max() > 0.01


def test_run_all_with_the_epipolar_law_converges_wrist_first_and_writes_a_summary(ros,
                                                                                 tmp_path):
    """run_all converges, writes its summary and leaves no orphans; the bag, read by an
    independent reader, holds the servo from its first step, none lost. The paper's two phases
    through ROS: the wrist's joint rates lead in the first 12 commands of motion (0.25 s at the
    camera's 50 Hz), the arm's in commands 25 to 100 (paper Fig. 6), and annvs-plot draws them
    (phases.png). Counted in commands, not sim time: a loaded machine can stall the loop for a
    while after its first command (a CI run did, for 0.44 s of sim time), and the arm holds
    still meanwhile, so only the time axis stretches. Half real time: on 2 slow cores the 4
    processes at real time can starve (a fresh-clone run served 149 frames in 6 s); the
    assertions are in sim time."""
    from annvs_bag.plot import joint_rates, load

    proc = run_all(ros, tmp_path / "run", "--law", "epipolar", "--image-rate", "0",
                   "--real-time-factor", "0.5")
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["law"] == "epipolar" and summary["converged"]
    assert summary["final_error_px"] < 0.5 and summary["final_pose_error_mm"] < 2.0
    assert not children(proc.pid)  # no orphans left behind
    with AnyReader([Path(summary["bag"])]) as reader:
        msgs = {name: [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(
            [c for c in reader.connections if c.topic == name])]
            for name in (COMMAND, STATUS)}
    assert len(msgs[COMMAND]) == summary["message_counts"][COMMAND]
    values = [{kv.key: kv.value for kv in m.status[0].values} for m in msgs[STATUS]]
    steps = [int(v["iteration"]) for v in values if int(v["code"]) < HOLDING]
    assert steps == list(range(1, len(steps) + 1))  # from step 1, no gap
    assert len(steps) >= summary["iterations"] - 2 > 50  # a message in flight at shutdown
    servo_commands = sum(any(m.velocity) for m in msgs[COMMAND])
    assert abs(servo_commands - len(steps)) <= 1
    _, Q = joint_rates(load(summary["bag"]))
    Q = Q[np.abs(Q).sum(axis=1) > 0]
    first, later = slice(0, 12), slice(25, 100)
    assert np.abs(Q[first, 3:]).sum() > 2 * np.abs(Q[first, :3]).sum()
    assert np.abs(Q[later, :3]).sum() > np.abs(Q[later, 3:]).sum()
    plots = subprocess.run([sys.executable, "-m", "annvs_bag.plot", summary["bag"], "--out",
                            str(tmp_path / "plots")], capture_output=True, text=True, env=ros.env,
                           timeout=120)
    assert plots.returncode == 0 and (tmp_path / "plots" / "phases.png").is_file(), plots


def test_run_all_tracks_a_moving_target_and_plots_it(ros, tmp_path):
    proc = run_all(ros, tmp_path / "run", "--target-motion", "linear", "--target-speed", "0.05",
                   "--max-time", "7", "--image-rate", "0",  # (images: the image tests)
                   "--real-time-factor", "0.5")  # half speed: 3 processes on 2 slow cores
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "tracked" and summary["time_to_track_s"] < 5.0
    tracking = summary["tracking"]
    # median: a process starved of the 2 cores for 0.1-0.3 s now and then lets the arm halt
    assert tracking["median_error_px"] < 1.0 and tracking["mean_lag_mm"] < 5.0, tracking
    assert "tracking mean_error_px" in output  # in the table
    plots = subprocess.run([sys.executable, "-m", "annvs_bag.plot", summary["bag"], "--out",
                            str(tmp_path / "plots")], capture_output=True, text=True, env=ros.env,
                           timeout=120)
    assert plots.returncode == 0 and (tmp_path / "plots" / "tracking.png").is_file(), plots


def test_the_target_motion_is_sent_again_until_the_camera_replies(ros):
    from annvs.monitor import Monitor

    monitor = Monitor(ros.context, count=False)  # no camera node: no reply ever comes
    try:
        monitor.start_motion({"target_motion": "linear"})
        first = monitor.motion_request
        monitor.retry_motion(after=0.2)
        assert monitor.motion_request is first  # not yet
        time.sleep(0.3)
        monitor.retry_motion(after=0.2)
        again = monitor.motion_request
        assert again is not first and not again[2].done()  # sent again
    finally:
        monitor.node.destroy_node()
