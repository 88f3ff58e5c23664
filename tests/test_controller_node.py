"""The annvs-controller node as a real process: commands match the ROS-free law, bad input holds."""

import os
import re
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, String

from annvs_controller.ann import save_model
from annvs_controller.laws import JacobianLaw, Observation
from annvs_msgs_py import convert, defaults, qos, topics
from annvs_msgs_py.features import Features
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera


def _status(msg: DiagnosticArray) -> dict:
    s = msg.status[0]
    return {"message": s.message, **{kv.key: kv.value for kv in s.values}}


class Feeder:
    """Publishes what the sim and the camera node would, from the test process."""

    def __init__(self, ros):
        self.ros, n = ros, ros.node
        self.robot, self.camera, self.sc = Puma560(), CentralCamera(), default_scenario()
        self.feat = n.create_publisher(PolygonStamped, topics.FEATURES, qos.STREAM)
        self.joints = n.create_publisher(JointState, topics.JOINT_STATES, qos.STREAM)
        self.urdf = n.create_publisher(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
        self.urdf.publish(String(data=self.robot.urdf()))
        self.sim_time: float | None = None  # set: publish /clock, stamp with it (sim time)
        self.clock = n.create_publisher(Clock, topics.CLOCK, qos.STREAM)
        self.info = n.create_publisher(CameraInfo, topics.CAMERA_INFO, qos.STREAM)
        uv_s, d_s, vis_s = self.camera.project_point(self.sc.points, self.sc.desired_pose)
        self.star = (uv_s, d_s)
        n.create_publisher(PolygonStamped, topics.FEATURES_DESIRED, qos.LATCHED).publish(
            convert.to_features(Features(uv_s, d_s, vis_s), topics.CAMERA_FRAME))
        self.commands = ros.collect(JointState, topics.JOINT_COMMAND)
        self.status = ros.collect(DiagnosticArray, topics.SERVO_STATUS)

    def now(self) -> float:
        if self.sim_time is not None:
            return self.sim_time
        return self.ros.node.get_clock().now().nanoseconds * 1e-9

    def send(self, q: np.ndarray, uvz: np.ndarray | None = None) -> None:
        if self.sim_time is not None:
            self.sim_time += 0.02
            self.clock.publish(Clock(clock=convert.to_stamp(self.sim_time)))
        t = self.now()
        self.info.publish(convert.to_camera_info(self.camera.K, self.camera.imagesize,
                                                 topics.CAMERA_FRAME, t))
        self.joints.publish(convert.to_joint_state(q, np.zeros(6), np.zeros(6), t))
        self.ros.spin_for(0.05)  # joint states first, as at 250 Hz in the real loop
        if uvz is not None:
            self.feat.publish(convert.to_polygon(uvz, topics.CAMERA_FRAME, t))

    def features(self, q: np.ndarray) -> tuple:
        P = self.sc.target_pose[:3, :3] @ self.sc.points + self.sc.target_pose[:3, 3:]
        uv, depth, vis = self.camera.project_point(P, self.robot.fkine(q, "camera_optical"))
        return uv, depth, vis, convert.join_features(Features(uv, depth, vis))

    def check_command(self, law, q: np.ndarray, uv: np.ndarray, depth: np.ndarray) -> None:
        """The last servo command equals ``law`` on the same observation (float32 features, as
        Point32 carries them; Δq_{k-1} = 0, as the same q was sent before every frame)."""
        f32 = lambda a: a.astype(np.float32).astype(float)  # noqa: E731
        uv_s, d_s = self.star
        expected = law.step(Observation(f32(uv), f32(uv_s), f32(depth), f32(d_s), q,
                                        np.zeros(6), 0.02)).qd
        cmd = next(m for m in reversed(self.commands) if any(m.velocity))
        np.testing.assert_allclose(convert.from_joint_state(cmd, "velocity"), expected, atol=1e-9)

    def send_until(self, q, uvz, pred, timeout=20.0) -> dict | None:
        """Send a frame every 0.2 s until a status satisfies ``pred`` (discovery takes a while)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.send(q, uvz)
            status = self.wait_status(pred, 0.2)
            if status is not None:
                return status
        return None

    def wait_status(self, pred, timeout=10.0) -> dict | None:
        start = len(self.status)
        ok = self.ros.spin_until(lambda: any(pred(_status(m)) for m in self.status[start:]),
                                 timeout)
        return next((_status(m) for m in self.status[start:] if pred(_status(m))), None) if ok \
            else None


def test_command_equals_the_ros_free_law_and_bad_input_holds(ros):
    feeder = Feeder(ros)
    ros.spawn("annvs-controller", {"use_sim_time": False, "gain": 2.0,
                                   "max_joint_acceleration": [0.0]})
    q = feeder.sc.q0
    uv, depth, _, uvz = feeder.features(q)
    # first, a good frame: the command must equal the ROS-free law on the same observation
    state = ros.collect(Float64MultiArray, topics.SERVO_STATE)
    assert feeder.send_until(q, uvz, lambda s: s["message"] == "servoing")
    feeder.check_command(JacobianLaw(feeder.robot, feeder.camera, gain=2.0), q, uv, depth)
    assert ros.spin_until(lambda: any(m.data[0] == 0 for m in state), 5)  # the numbers too
    numbers = next(m for m in state if m.data[0] == 0)
    assert numbers.data[1] > 10 and numbers.data[2] >= 1  # error_px, iteration

    # a NaN in the features: holding, logged, node alive
    msg = convert.to_polygon(uvz, topics.CAMERA_FRAME, feeder.now())
    msg.polygon.points[2].x = float("nan")
    feeder.send(q)
    feeder.feat.publish(msg)
    s = feeder.wait_status(lambda s: s["message"] == "holding: malformed features")
    assert s is not None
    # wrong count
    msg = convert.to_polygon(uvz[:7], topics.CAMERA_FRAME, feeder.now())
    feeder.feat.publish(msg)
    assert feeder.wait_status(lambda s: s["message"] == "holding: malformed features")
    # a point not visible
    hidden = uvz.copy()
    hidden[3, 2] = -hidden[3, 2]
    feeder.send(q, hidden)
    assert feeder.wait_status(lambda s: s["message"] == "holding: points [3] not visible")
    # no more features: the watchdog holds the arm with zero velocity
    s = feeder.wait_status(lambda s: s["message"] == "holding: stale features")
    assert s is not None
    assert not any(feeder.commands[-1].velocity)
    # a frame newer than the last one served, but already old when it arrives, is not acted on
    t_served = max(convert.from_stamp(m.header.stamp) for m in feeder.status
                   if m.status[0].message == "servoing")
    feeder.send(q)
    feeder.feat.publish(convert.to_polygon(uvz, topics.CAMERA_FRAME, t_served + 0.001))
    assert feeder.wait_status(lambda s: s["message"].startswith("holding: old features"))
    # and it still servos after all that
    feeder.send(q, uvz)
    assert feeder.wait_status(lambda s: s["message"] == "servoing"), feeder.status[-3:]


def test_a_killed_recorder_does_not_satisfy_the_wait_for_subscribers(ros, tmp_path):
    feeder = Feeder(ros)  # this test's node subscribes to the commands: one live subscriber
    command = topics.resolve(topics.JOINT_COMMAND)
    ros.node.create_publisher(JointState, command, qos.STREAM)  # the recorder subscribes to it
    record = {"include": f"^{re.escape(command)}$"}

    def subscribed(name):
        return any(i.node_name == name for i in ros.node.get_subscriptions_info_by_topic(command))

    # the controller runs before the recorder dies: a participant started later never hears of
    # a dead one, this one keeps its subscription matched for its DDS lease (20 s)
    ros.spawn("annvs-controller", {"use_sim_time": False, "wait_for_subscribers": 2})
    q = feeder.sc.q0
    uvz = feeder.features(q)[3]
    assert feeder.send_until(q, None, lambda s: s["message"] == "holding: no features", 30)
    rec = ros.spawn("annvs-record", {"output": str(tmp_path / "bag1"), **record})
    assert ros.spin_until(lambda: subscribed("annvs_recorder"), 30), rec.log.read_text()
    ros.spin_for(1.0)  # the controller's participant learns of it too
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(5)
    # restarted under its name, recording another topic: it answers for the dead one's
    # subscription, which must still not count
    again = ros.spawn("annvs-record", {"output": str(tmp_path / "bag0"), "include": "^/clock$"})
    assert ros.spin_until(lambda: ros.node.get_node_names().count("annvs_recorder") == 2, 30), \
        again.log.read_text()
    assert feeder.send_until(q, uvz, lambda s: s["message"].startswith(
        f"holding: waiting for 2 live subscribers on {command} (/annvs_recorder: a name "
        "shared"), timeout=30), sorted({_status(m)["message"] for m in feeder.status})
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        feeder.send(q, uvz)
    # get_subscription_count() would say 2, and the old rule (its node answers) too
    assert subscribed("annvs_recorder") and "annvs_recorder" in ros.node.get_node_names()
    assert not any(_status(m)["message"] == "servoing" for m in feeder.status)
    assert not any(any(m.velocity) for m in feeder.commands)
    # a live recorder (another name) ends the wait
    ros.spawn("annvs-record", {"output": str(tmp_path / "bag2"), **record},
              ["-r", "__node:=annvs_recorder_live"])
    assert feeder.send_until(q, uvz, lambda s: s["message"] == "servoing", timeout=60)


def test_bad_parameter_fails_at_start_up_naming_it(ros):
    proc = ros.spawn("annvs-controller", {"law": "fuzzy"})
    assert proc.wait(timeout=20) == 2
    assert "parameter 'law'" in proc.log.read_text()
    proc = ros.spawn("annvs-controller", {"gain": -1.0})
    assert proc.wait(timeout=20) == 2
    assert "parameter 'gain'" in proc.log.read_text()
    missing = ros.tmp_path / "no_such_model.safetensors"
    proc = ros.spawn("annvs-controller", {"law": "ann", "model_path": str(missing)})
    assert proc.wait(timeout=20) == 2
    assert f"parameter 'model_path': ANN model file {missing}: no such file" in proc.log.read_text()
    corrupt = ros.tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"not a model")
    proc = ros.spawn("annvs-controller", {"law": "ann", "model_path": str(corrupt)})
    assert proc.wait(timeout=20) == 2
    assert f"ANN model file {corrupt}: not a readable safetensors file" in proc.log.read_text()
    direct = ros.tmp_path / "direct.safetensors"  # the paper's structure: no M(x) to refine with
    rng = np.random.default_rng(0)
    shapes = {"W1": (4, 60), "b1": (4,), "W2": (4, 4), "b2": (4,), "W3": (6, 4), "b3": (6,),
              "x_mean": (60,), "x_min": (60,), "y_mean": (6,)}
    tensors = {k: rng.normal(size=s) for k, s in shapes.items()}
    tensors.update(x_std=np.ones(60), x_max=tensors["x_min"] + 1.0, y_std=np.ones(6))
    save_model(direct, tensors, "direct", 0.02, 2.0)
    proc = ros.spawn("annvs-controller", {"law": "ann", "model_path": str(direct),
                                          "ann_refine": 1})
    assert proc.wait(timeout=20) == 2
    assert "parameter 'ann_refine':" in proc.log.read_text()
    proc = ros.spawn("annvs-controller", {"law": "ann", "model_path": str(direct)})
    assert proc.wait(timeout=20) == 2  # nor a tracking gain to scale (the defaults)
    assert "parameter 'tracking_gain':" in proc.log.read_text()


@pytest.mark.parametrize("refine", [None, 2])
def test_ann_law_runs_the_shipped_model_like_the_ros_free_law(ros, refine):
    """With the default ``ann_refine`` (the network alone) and with two corrections."""
    from annvs_controller.ann import SHIPPED_MODEL, ANNLaw

    feeder = Feeder(ros)
    extra = {} if refine is None else {"ann_refine": refine}
    ros.spawn("annvs-controller", {"use_sim_time": False, "law": "ann",
                                   "max_joint_acceleration": [0.0], **extra})
    q = feeder.sc.q0
    uv, depth, _, uvz = feeder.features(q)
    status = feeder.send_until(q, uvz, lambda s: s["message"] == "servoing")
    assert status is not None and status["law"] == "ann" and status["source"] == "ann"
    feeder.check_command(ANNLaw.load(SHIPPED_MODEL, feeder.robot, feeder.camera,
                                     refine=defaults.ANN_REFINE if refine is None else refine),
                         q, uv, depth)


def test_time_and_input_faults_hold_log_and_recover(ros):
    """Through the process: a frame from the future, a clock that stops and one that jumps back,
    implausible camera_info, bad desired features, a camera mount changed while servoing."""
    feeder = Feeder(ros)
    feeder.sim_time = 300.0
    proc = ros.spawn("annvs-controller")  # sim time (the default), /clock from the feeder
    q = feeder.sc.q0
    _, _, _, uvz = feeder.features(q)
    servoing = lambda s: s["message"] == "servoing"  # noqa: E731
    assert feeder.send_until(q, uvz, servoing)
    log = lambda: proc.log.read_text()  # noqa: E731

    feeder.feat.publish(convert.to_polygon(uvz, topics.CAMERA_FRAME, feeder.now() + 1000.0))
    assert ros.spin_until(lambda: "ahead of the clock: rejected" in log(), timeout=5)
    feeder.send(q, uvz)  # the next real frame is served: nothing was stored
    assert feeder.wait_status(servoing, 2.0)

    start = len(feeder.status)  # the clock stops: "no clock" at >= 5 Hz of wall time
    ros.spin_for(1.6)
    no_clock = [m for m in feeder.status[start:]
                if m.status[0].message.startswith("holding: no clock")]
    assert len(no_clock) >= 5, [m.status[0].message for m in feeder.status[start:]]

    feeder.sim_time = 0.5  # the sim restarted: its clock jumps back
    feeder.send(q)
    feeder.send(q, uvz)
    assert feeder.wait_status(servoing, 2.0), [m.status[0].message for m in feeder.status[-5:]]
    assert "clock jumped back" in log()

    nan_q = convert.to_joint_state(q, np.zeros(6), np.zeros(6), feeder.now())
    nan_q.position[3] = float("nan")  # taken raw: refused with its reason, nothing stored
    feeder.joints.publish(nan_q)
    feeder.send(q, uvz)
    assert ros.spin_until(lambda: "joint_states rejected: JointState.position: non-finite"
                          in log(), timeout=5)
    assert feeder.wait_status(servoing, 2.0)

    bad = convert.to_camera_info(np.diag([1e-300, 800.0, 1.0]), (1000, 1000), "camera_optical")
    feeder.info.publish(bad)
    assert ros.spin_until(lambda: "camera_info rejected: fx=1e-300" in log(), timeout=5)
    star = convert.to_features(Features(*feeder.camera.project_point(
        feeder.sc.points, feeder.sc.desired_pose)), topics.CAMERA_FRAME)
    star.polygon.points[1].z = -0.5
    ros.node.create_publisher(PolygonStamped, topics.FEATURES_DESIRED, qos.LATCHED).publish(star)
    assert ros.spin_until(lambda: "desired features rejected" in log(), timeout=5)

    moved = Puma560(camera_mount=np.diag([1.0, 1.0, 1.0, 1.0]) + np.eye(4, k=3) * 100.0)
    feeder.urdf.publish(String(data=moved.urdf()))
    assert ros.spin_until(lambda: "camera mount changed while servoing" in log(), timeout=5)
    feeder.send(q, uvz)
    s = feeder.wait_status(lambda s: s["message"] == "holding: camera mount changed while "
                           "servoing", 2.0)
    assert s is not None and proc.poll() is None and "Traceback" not in log()
