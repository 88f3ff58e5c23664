"""``annvs-sim``: the PUMA 560 simulator as a ROS 2 node, and the clock of the system.

A physics thread ticks every ``1 / publish_rate / real_time_factor`` s of wall time; each tick
advances the Simulator by as many ``1 / rate`` physics steps as the wall clock (scaled by
real_time_factor) asks for, then publishes ``/clock``, ``/joint_states``, ``/camera/pose`` and
``/tf`` (world -> link1 ... link6) stamped with sim time; ``/tf_static`` (link6 -> flange ->
camera_optical) is latched; ``/diagnostics`` once a second (wall clock).
``/joint_command`` (JointState, velocity field) sets the velocity target; commands older than
``command_timeout`` bring the arm to a smooth halt. ``/robot_description`` is latched. Commands
are taken on the tick (``threads.Polled``), not by the executor: a flood wakes nothing. The
executor serves only the services, parameters and diagnostics: a tick costs no wait-set rebuild
(that was half the node's CPU time), and the two threads share the simulator under one lock. The
DDS threads run ``DDS_NICE`` below the physics thread, so that input (a flood) cannot take the
cores the clock needs.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from annvs_msgs_py import cdr, convert, qos, topics
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.tf import TfPublisher
from annvs_msgs_py.viz import Diagnostics
from annvs_rclpy import graph, rosparams, spin, threads
from annvs_rclpy.throttle import Throttle
from annvs_sim import frames
from annvs_sim.commander import Commander, CommandError
from annvs_sim.params import SCHEMA
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator

MAX_CATCH_UP = 0.1  # s of sim time: a longer stall (a paused process) is skipped, not replayed
DDS_NICE = 10  # the DDS threads' niceness: below the physics thread's (0)
MAX_COMMAND_BYTES = 4096  # a 6-joint JointState is ~300 B of CDR; larger ones are not decoded


class SimNode(Node):
    def __init__(self):
        super().__init__("annvs_sim")
        v = rosparams.declare_schema(self, SCHEMA)
        mount = v["camera_mount"]
        M = pin.SE3(pin.rpy.rpyToMatrix(*mount[3:]), np.array(mount[:3])).homogeneous
        robot = Puma560(camera_mount=M)
        lo, hi = robot.qlim
        rate, self.rtf, timeout = v["rate"], v["real_time_factor"], v["command_timeout"]
        q0 = np.array(v["initial_q"])
        self.publish_rate = v["publish_rate"]
        for name, ok, expect in (
                ("initial_q", np.all((lo <= q0) & (q0 <= hi)),
                 f"6 joint angles inside qlim {np.round(robot.qlim, 3).tolist()}"),
                ("publish_rate", self.publish_rate <= rate, f"<= rate ({rate:g})")):
            if not ok:
                raise ParameterError(f"parameter '{name}' = {v[name]!r}: expected {expect}")
        self.sim = Simulator(robot, q0=q0, dt=1.0 / rate, command_timeout=timeout)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.STREAM)
        self.pub_joints = self.create_publisher(JointState, topics.JOINT_STATES, qos.STREAM)
        self.pub_pose = self.create_publisher(PoseStamped, topics.CAMERA_POSE, qos.STREAM)
        self.pose_cdr = convert.Serialized()
        self.pub_urdf = self.create_publisher(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
        self.sub_cmd = self.create_subscription(JointState, topics.JOINT_COMMAND, self.obey,
                                                qos.POLLED, callback_group=threads.Polled(),
                                                raw=True)  # taken by take_commands
        name = v["commander"] and self.resolve_node_name(v["commander"])
        self.commander = Commander(lambda: graph.publisher_gids(self, self.sub_cmd.topic_name),
                                   robot.qd_max, v["command_max_age"], name)
        self.throttle = Throttle(self.get_logger())  # not rclpy's: ~1 ms per call
        rosparams.on_live_change(self, SCHEMA, self.apply)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.pub_urdf.publish(String(data=self.sim.robot.urdf()))
        self.tf = TfPublisher(self, frames.static_transforms(robot), self.sim.t)
        self.tick_steps = max(1, round(rate / self.publish_rate))
        self.wall0, self.steps = time.monotonic(), 0
        self.last_report = (self.wall0, self.sim.t)
        Diagnostics(self, "annvs_sim", self.report)
        self.publish_state()
        self.lock = threading.Lock()
        self.physics = threads.Apart(self, "physics", self.run)

    def run(self, stopping: threading.Event) -> None:
        """The physics thread: a tick every period of wall time (late ticks are not bunched:
        ``on_tick`` catches up on the steps); an error in a tick ends the node (``Apart``)."""
        period = 1.0 / self.publish_rate / self.rtf
        threads.lower_dds_threads(DDS_NICE)
        deadline = time.monotonic()
        while True:
            deadline = max(deadline + period, time.monotonic())
            if stopping.wait(deadline - time.monotonic()):
                return
            with self.lock:
                self.on_tick()

    def on_tick(self) -> None:
        self.take_commands()
        due = int((time.monotonic() - self.wall0) * self.rtf / self.sim.dt) - self.steps
        if due * self.sim.dt > MAX_CATCH_UP:  # stalled: skip the lost wall time
            self.steps += due - self.tick_steps
            due = self.tick_steps
        if due > 0:
            self.sim.step(due)
            self.steps += due
            self.publish_state()

    def publish_state(self) -> None:
        """/clock, /joint_states, /camera/pose (as CDR: ``convert``'s packers) and /tf."""
        sim, t = self.sim, self.sim.t
        T = sim.camera_pose()
        self.pub_clock.publish(convert.clock_cdr(t))
        self.pub_joints.publish(convert.joint_state_cdr(sim.q, sim.qd, sim.tau, t))
        self.pub_pose.publish(self.pose_cdr(
            lambda: convert.to_pose_stamped(T, topics.WORLD_FRAME, t), convert.pose_values(T), t))
        self.tf.send(frames.joint_transforms(sim.robot, sim.q), t)

    def report(self):
        """Diagnostics of the last second: sim time, achieved real-time factor, command state."""
        threads.lower_dds_threads(DDS_NICE)  # any started since
        with self.lock:
            t, commanded = self.sim.t, self.sim.commanded
        (wall0, t0), wall = self.last_report, time.monotonic()
        self.last_report = (wall, t)
        rtf = (t - t0) / (wall - wall0)
        ok = abs(rtf - self.rtf) <= 0.1 * self.rtf
        values = {"sim_time_s": f"{t:.3f}", "real_time_factor": f"{rtf:.3f}",
                  "commanded": commanded}
        if ok:
            return DiagnosticStatus.OK, "ok", values
        return DiagnosticStatus.WARN, f"real-time factor {rtf:.2f}, asked {self.rtf:.2f}", values

    def resolve_node_name(self, name: str) -> str:
        return name if name.startswith("/") else \
            self.get_namespace().rstrip("/") + "/" + name

    def apply(self, changes: dict) -> None:
        """Live parameters: the command timeout and the largest command age."""
        with self.lock:
            self.sim.command_timeout = changes.get("command_timeout", self.sim.command_timeout)
            self.commander.timeout = changes.get("command_max_age", self.commander.timeout)

    def take_commands(self) -> None:
        """On each tick, before the physics steps: take the commands waiting (at most the QoS
        depth, the newest; DDS drops older ones unread) and obey the newest one the commander
        accepts. The physics steps only on the tick, so a command is obeyed at the same sim time
        as if it had been taken on arrival; a flood costs at most ``qos.POLLED.depth`` takes a
        tick and no wake-ups."""
        for raw in reversed(threads.take_waiting(self.sub_cmd)):
            if self.obey(raw):
                return

    def obey(self, raw: bytes) -> bool:
        """Check one raw command and, if the commander accepts it, set the velocity target."""
        commander = self.commander.node
        try:
            if len(raw) > MAX_COMMAND_BYTES:
                raise ValueError(f"{len(raw)} bytes, expected at most {MAX_COMMAND_BYTES}")
            stamp, gid, _ = cdr.read_header(raw)  # identity and age before decoding (a flood)
            self.commander.admit(gid, stamp, self.sim.t)
            msg = deserialize_message(raw, JointState)
            qd = self.commander.limit(convert.from_joint_state(msg, "velocity"))
        except CommandError as err:
            self.throttle.warning(err.kind, f"command rejected ({err.kind}): {err}")
            return False
        except Exception as err:  # noqa: BLE001 (any malformed bytes: drop, log, stay up)
            self.commander.counts["malformed"] += 1
            self.throttle.warning("malformed", f"command ignored: {err}")
            return False
        finally:  # a commander is identified by its first command, even a rejected one
            if self.commander.node != commander:
                self.get_logger().info(f"commander: {self.commander.node}")
        self.sim.command(qd, stamp)
        return True

    def destroy_node(self) -> None:
        self.physics.stop()
        print(f"annvs-sim: commands {dict(self.commander.counts)}", flush=True)
        super().destroy_node()

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            self.sim.reset()
            response.success, response.message = True, f"reset to {self.sim.q.round(4).tolist()}"
        return response


def main(args: list[str] | None = None) -> None:
    spin.spin_node(SimNode, args)
