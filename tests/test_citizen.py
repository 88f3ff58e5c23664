"""A good ROS 2 citizen, through real processes: live parameters, services, the managed
controller, the sim's one commander, namespaces."""

import json
import re
import subprocess
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from annvs_bag.bagfile import counts
from annvs_msgs_py import convert, topics
from annvs_msgs_py.status import StatusCode
from annvs_rclpy import launch

ROOT = Path(__file__).resolve().parents[1]


def call(ros, srv_type, name: str, request, timeout: float = 20.0):
    client = ros.node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=timeout), name
    for _ in range(3):  # a request sent as the reply path is still matching can be lost (the
        future = client.call_async(request)  # server logs "failed to send response")
        if ros.spin_until(future.done, timeout / 3):
            break
    assert future.done(), name
    return future.result()


def statuses(ros) -> list:
    """Decoded /servo/status, with the wall time each arrived."""
    box: list = []
    ros.node.create_subscription(
        DiagnosticArray, topics.SERVO_STATUS,
        lambda m: box.append((time.monotonic(), convert.from_status(m))), 100)
    return box


def gain(status: list) -> float:
    """The gain of the newest status that reports one (a hold on stale input does not)."""
    return next(s.value("gain") for _, s in reversed(status) if "gain" in s.values)


def start_loop(ros, **controller) -> None:
    """Sim (half real time: 4 processes on 2 slow cores), camera and controller."""
    ros.spawn("annvs-sim", {"commander": "annvs_controller", "real_time_factor": 0.5})
    ros.spawn("annvs-camera")
    ros.spawn("annvs-controller", {"wait_for_status_subscribers": 1, **controller})


def test_live_parameters_apply_within_half_a_second_and_bad_ones_are_refused(ros):
    status = statuses(ros)
    start_loop(ros, gain=0.3)
    assert ros.spin_until(lambda: status and status[-1][1].code == StatusCode.SERVOING, 60)
    assert status[-1][1].value("gain") == 0.3
    t0 = time.monotonic()
    [ok] = ros.set_params("/annvs_controller", gain=5.0)
    assert ok.successful, ok.reason
    assert ros.spin_until(lambda: gain(status) == 5.0, 5.0)
    latency = next(t for t, s in status if t > t0 and s.value("gain") == 5.0) - t0
    print(f"live gain change seen in /servo/status after {latency * 1000:.0f} ms")
    assert latency < 0.5
    bad = ros.set_params("/annvs_controller", gain="abc", law="foo", interaction="sideways")
    bad += ros.set_params("/annvs_controller", gain=-1.0)
    bad += ros.set_params("/annvs_controller", gain=0.0)
    assert [r.successful for r in bad] == [False] * 5
    assert "type" in bad[0].reason and "read-only" in bad[1].reason
    assert "interaction" in bad[2].reason and "0 < value <= 100" in bad[4].reason
    ros.spin_for(0.3)
    assert gain(status) == 5.0  # unchanged by the refusals
    [ok] = ros.set_params("/annvs_controller", gain=4)  # an integer for a float: taken
    assert ok.successful and ros.spin_until(lambda: gain(status) == 4.0, 5.0)
    camera = ros.set_params("/annvs_camera", image_rate=500.0, noise_sigma=-1.0,
                        target_motion="zigzag")
    assert [r.successful for r in camera] == [False] * 3
    assert "read-only" in camera[0].reason
    [ok] = ros.set_params("/annvs_camera", noise_sigma=0.2)
    assert ok.successful
    [sim] = ros.set_params("/annvs_sim", rate=2000.0)
    assert not sim.successful and "read-only" in sim.reason


def test_pause_start_stop_and_the_managed_controller(ros):
    status = statuses(ros)
    commands = ros.collect(JointState, topics.JOINT_COMMAND)
    start_loop(ros, lifecycle=True)
    state = lambda: call(ros, GetState, "/annvs_controller/get_state",  # noqa: E731
                         GetState.Request()).current_state.id
    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    refused = call(ros, Trigger, "/annvs_controller/start", Trigger.Request())
    assert not refused.success and "not active" in refused.message
    change = lambda t: call(ros, ChangeState, "/annvs_controller/change_state",  # noqa: E731
                            ChangeState.Request(transition=Transition(id=t))).success
    assert change(Transition.TRANSITION_CONFIGURE) and state() == State.PRIMARY_STATE_INACTIVE
    assert ros.spin_until(lambda: status and status[-1][1].code == StatusCode.STOPPED, 30)
    assert not commands  # inactive: no command at all
    assert change(Transition.TRANSITION_ACTIVATE) and state() == State.PRIMARY_STATE_ACTIVE
    servoing = lambda: status[-1][1].code == StatusCode.SERVOING  # noqa: E731
    assert ros.spin_until(servoing, 30)

    assert call(ros, SetBool, "/annvs_controller/pause_servo", SetBool.Request(data=True)).success
    assert ros.spin_until(lambda: status[-1][1].code == StatusCode.PAUSED, 10)
    ros.spin_for(0.5)
    assert all(s.code == StatusCode.PAUSED for _, s in status[-10:])
    assert not any(commands[-1].velocity)
    assert call(ros, SetBool, "/annvs_controller/pause_servo", SetBool.Request(data=False)).success
    assert ros.spin_until(servoing, 10)
    paused_at = status[-1][1].value("iteration")
    assert paused_at > 1  # resumed, the same run

    assert call(ros, Trigger, "/annvs_controller/stop", Trigger.Request()).success
    assert ros.spin_until(lambda: status[-1][1].code == StatusCode.STOPPED, 10)
    assert call(ros, Trigger, "/annvs_controller/start", Trigger.Request()).success
    assert ros.spin_until(servoing, 10)
    assert status[-1][1].value("iteration") < paused_at  # a new run
    assert ros.spin_until(lambda: status[-1][1].code == StatusCode.CONVERGED, 60)

    assert change(Transition.TRANSITION_DEACTIVATE) and state() == State.PRIMARY_STATE_INACTIVE
    ros.spin_for(0.3)
    n = len(commands)
    assert not any(commands[-1].velocity)  # the last command held the arm
    ros.spin_for(1.0)
    assert len(commands) == n and status[-1][1].code == StatusCode.STOPPED


def test_configure_fails_on_a_bad_model_and_the_node_stays_up(ros):
    proc = ros.spawn("annvs-controller", {"lifecycle": True, "law": "ann",
                                          "model_path": str(ros.tmp_path / "none.safetensors")})
    ok = call(ros, ChangeState, "/annvs_controller/change_state",
              ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
    assert not ok.success
    state = call(ros, GetState, "/annvs_controller/get_state", GetState.Request())
    assert state.current_state.id == State.PRIMARY_STATE_UNCONFIGURED and proc.poll() is None
    assert "parameter 'model_path'" in proc.log.read_text()


FOREIGN = """
import signal, sys, time, rclpy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from annvs_msgs_py import convert, qos
from annvs_rclpy import graph
rclpy.init()
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # SIGINT or SIGTERM: say how many
n = rclpy.create_node(sys.argv[1])
pub = n.create_publisher(JointState, 'joint_command', qos.STREAM)
now = [None]
n.create_subscription(Clock, '/clock', lambda m: now.__setitem__(0, m.clock), qos.STREAM)
sent = 0
try:
    while True:
        rclpy.spin_once(n, timeout_sec=0.01)
        if now[0] is None or not pub.get_subscription_count():
            continue
        msg = convert.to_joint_state([0.0] * 6, [1.5] * 6, [0.0] * 6)
        msg.header.stamp = now[0]  # a fresh stamp and a real identity: only not the commander
        msg.header.frame_id = graph.publisher_gid(n, pub.topic_name) if sys.argv[2] == 'gid' \\
            else ''
        pub.publish(msg)
        sent += 1
except BaseException:  # KeyboardInterrupt, or rclpy's shutdown on SIGINT, or SystemExit
    pass
finally:
    print('sent', sent, flush=True)
"""


def test_foreign_publishers_are_rejected_while_the_servo_converges(ros, tmp_path):
    foreign = [ros.spawn_python(FOREIGN, name, kind) for name, kind in (
        ("intruder", "gid"), ("annvs_test_script", "none"))]
    out = tmp_path / "run"
    run = subprocess.run([sys.executable, str(ROOT / "run_all.py"), "--out", str(out),
                          "--no-progress", "--no-record", "--domain-id",
                          ros.env["ROS_DOMAIN_ID"], "--real-time-factor", "0.5"],
                         env=ros.env, capture_output=True, text=True, timeout=240)
    for p in foreign:
        launch.stop(p)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] and summary["final_pose_error_mm"] < 2.0
    log = (out / "annvs-sim.log").read_text()
    assert re.findall(r"commander: (\S+)", log) == ["/annvs_controller"]
    got = {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", log.split("commands")[-1])}
    sent = [int(re.search(r"sent (\d+)", p.log.read_text())[1]) for p in foreign]
    print(f"foreign commands sent {sent}, sim counts {got}")
    assert got.get("foreign", 0) > 100 and got.get("unidentified", 0) > 100
    assert got["foreign"] + got["unidentified"] <= sum(sent)
    assert "command rejected (foreign): from /intruder" in log


def test_two_namespaced_systems_on_one_domain_servo_independently(ros, tmp_path):
    runs = {}
    for ns, seed in (("/robot1", []), ("/robot2", ["--seed", "3"])):
        runs[ns] = subprocess.Popen(
            [sys.executable, str(ROOT / "run_all.py"), "--out", str(tmp_path / ns[1:]),
             "--no-progress", "--namespace", ns, "--domain-id", ros.env["ROS_DOMAIN_ID"],
             "--real-time-factor", "0.25",  # two systems, 8 processes on 2 cores
             *seed], env=ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    outputs = {ns: p.communicate(timeout=400)[0] for ns, p in runs.items()}
    for ns, p in runs.items():
        assert p.returncode == 0, outputs[ns]
        summary = json.loads((tmp_path / ns[1:] / "summary.json").read_text())
        assert summary["converged"] and summary["final_pose_error_mm"] < 2.0
        print(f"{ns}: converged in {summary['time_to_converge_s']:.2f} s")
        bag = counts(tmp_path / ns[1:] / "bag")  # the recorder took its own system only
        assert bag[f"{ns}/joint_command"] > 50 and bag[f"{ns}/clock"] > 100
        assert all(t.startswith(ns + "/") for t in bag), sorted(bag)
        log = (tmp_path / ns[1:] / "annvs-sim.log").read_text()
        assert re.findall(r"commander: (\S+)", log) == [f"{ns}/annvs_controller"]
    assert json.loads((tmp_path / "robot1" / "summary.json").read_text())["initial_q"] != \
        json.loads((tmp_path / "robot2" / "summary.json").read_text())["initial_q"]


def test_the_shipped_params_file_loads_in_a_namespace_and_integers_are_floats(ros):
    from rclpy.parameter_client import AsyncParameterClient

    states = ros.collect(JointState, "/r1/joint_states")
    proc = ros.spawn("annvs-sim", args=["--ros-args", "--params-file", str(
        ROOT / "config" / "annvs.yaml"), "-p", "publish_rate:=500", "-r", "__ns:=/r1"])
    assert ros.spin_until(lambda: len(states) > 5, 30), proc.log.read_text()
    client = AsyncParameterClient(ros.node, "/r1/annvs_sim")
    assert client.wait_for_services(timeout_sec=20.0)
    future = client.get_parameters(["rate", "publish_rate", "commander"])
    assert ros.spin_until(future.done, 10.0)
    rate, publish_rate, commander = (v for v in future.result().values)
    assert (rate.double_value, publish_rate.double_value, commander.string_value) == (
        1000.0, 500.0, "")


CLOCK_PROBE = """
import time, rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
rclpy.init()
node = Node("clock_probe", parameter_overrides=[Parameter("use_sim_time", value=True)])
t0 = time.monotonic()
while node.get_clock().now().nanoseconds == 0 and time.monotonic() - t0 < 10:
    rclpy.spin_once(node, timeout_sec=0.01)
print(time.monotonic() - t0)
"""


def test_a_node_started_beside_running_ones_gets_the_clock_within_a_second(ros):
    """Localhost-only discovery is unicast: a running participant learns of a new one only when
    it next announces itself, every 3 s by Fast DDS's default; the new node then had no /clock
    (the controller's "no clock" hold of the second `make run`) for up to 3 s. annvs's profile
    announces every 0.2 s."""
    from rosgraph_msgs.msg import Clock

    clock = ros.collect(Clock, topics.CLOCK)
    ros.spawn("annvs-sim")
    assert ros.spin_until(lambda: clock, 15.0)
    time.sleep(4.0)  # past the sim's initial announcements
    waits = [float(subprocess.run([sys.executable, "-c", CLOCK_PROBE], env=ros.env,
                                  capture_output=True, text=True, timeout=30).stdout)
             for _ in range(5)]
    assert max(waits) < 1.0, waits
