"""``annvs-sim``: the PUMA 560 simulator as a ROS 2 node, and the clock of the system.

A wall timer ticks every ``1 / publish_rate / real_time_factor`` s; each tick advances the
Simulator by as many ``1 / rate`` physics steps as the wall clock (scaled by real_time_factor)
asks for, then publishes ``/clock``, ``/joint_states``, ``/camera/pose`` and ``/tf`` (world -> link1
... link6) stamped with sim time; ``/tf_static`` (link6 -> flange -> camera_optical) is latched;
``/diagnostics`` once a second (wall clock).
``/joint_command`` (JointState, velocity field) sets the velocity target; commands older than
``command_timeout`` bring the arm to a smooth halt. ``/robot_description`` is latched.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from annvs_msgs_py import convert, qos, runtime, topics
from annvs_msgs_py.tf import TfPublisher
from annvs_msgs_py.viz import Diagnostics
from annvs_sim import frames
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Q_HOME, Simulator

MAX_CATCH_UP = 0.1  # s of sim time: a longer stall (a paused process) is skipped, not replayed


def _finite(v, n: int | None = None) -> bool:
    a = np.asarray(v, dtype=float)
    return bool(np.all(np.isfinite(a)) and (n is None or a.shape == (n,)))


class SimNode(Node):
    def __init__(self):
        super().__init__("annvs_sim")
        d = runtime.declare
        mount = d(self, "camera_mount", [0.0] * 6,
                  "camera_optical in flange: x y z (m) roll pitch yaw (rad)",
                  lambda v: _finite(v, 6), "6 finite values [x, y, z, roll, pitch, yaw]")
        M = pin.SE3(pin.rpy.rpyToMatrix(*mount[3:]), np.array(mount[:3])).homogeneous
        robot = Puma560(camera_mount=M)
        lo, hi = robot.qlim
        q0 = d(self, "initial_q", Q_HOME.tolist(), "start joint angles, rad (6)",
               lambda v: _finite(v, 6) and np.all((lo <= v) & (v <= hi)),
               f"6 finite joint angles inside qlim {np.round(robot.qlim, 3).tolist()}")
        rate = d(self, "rate", 1000.0, "physics rate, Hz of sim time",
                 lambda v: _finite(v) and 500.0 <= v <= 100_000.0, "500 <= rate <= 100000")
        self.publish_rate = d(
            self, "publish_rate", 250.0, "/clock, /joint_states, /camera/pose rate, Hz of sim time",
            lambda v: _finite(v) and 100.0 <= v <= rate, "100 <= publish_rate <= rate")
        self.rtf = d(self, "real_time_factor", 1.0, "sim seconds per wall second",
                     lambda v: _finite(v) and 0.01 <= v <= 100.0, "0.01 <= value <= 100")
        timeout = d(self, "command_timeout", 0.1, "s of sim time after which commands are stale",
                    lambda v: _finite(v) and v > 0, "a value > 0")
        self.sim = Simulator(robot, q0=np.array(q0), dt=1.0 / rate, command_timeout=timeout)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.STREAM)
        self.pub_joints = self.create_publisher(JointState, topics.JOINT_STATES, qos.STREAM)
        self.pub_pose = self.create_publisher(PoseStamped, topics.CAMERA_POSE, qos.STREAM)
        self.pub_urdf = self.create_publisher(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
        self.create_subscription(JointState, topics.JOINT_COMMAND, self.on_command, qos.STREAM)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.pub_urdf.publish(String(data=self.sim.robot.urdf()))
        self.tf = TfPublisher(self, frames.static_transforms(robot), self.sim.t)
        self.tick_steps = max(1, round(rate / self.publish_rate))
        self.wall0, self.steps = time.monotonic(), 0
        self.create_timer(1.0 / self.publish_rate / self.rtf, self.on_tick)
        self.last_report = (self.wall0, self.sim.t)
        Diagnostics(self, "annvs_sim", self.report)
        self.publish_state()

    def on_tick(self) -> None:
        due = int((time.monotonic() - self.wall0) * self.rtf / self.sim.dt) - self.steps
        if due * self.sim.dt > MAX_CATCH_UP:  # stalled: skip the lost wall time
            self.steps += due - self.tick_steps
            due = self.tick_steps
        if due > 0:
            self.sim.step(due)
            self.steps += due
            self.publish_state()

    def publish_state(self) -> None:
        sim, t = self.sim, self.sim.t
        self.pub_clock.publish(Clock(clock=convert.to_stamp(t)))
        self.pub_joints.publish(convert.to_joint_state(sim.q, sim.qd, sim.tau, t))
        self.pub_pose.publish(
            convert.to_pose_stamped(sim.camera_pose(), topics.WORLD_FRAME, t)
        )
        self.tf.send(frames.joint_transforms(sim.robot, sim.q), t)

    def report(self):
        """Diagnostics of the last second: sim time, achieved real-time factor, command state."""
        (wall0, t0), wall, t = self.last_report, time.monotonic(), self.sim.t
        self.last_report = (wall, t)
        rtf = (t - t0) / (wall - wall0)
        ok = abs(rtf - self.rtf) <= 0.1 * self.rtf
        values = {"sim_time_s": f"{t:.3f}", "real_time_factor": f"{rtf:.3f}",
                  "commanded": self.sim.commanded}
        if ok:
            return DiagnosticStatus.OK, "ok", values
        return DiagnosticStatus.WARN, f"real-time factor {rtf:.2f}, asked {self.rtf:.2f}", values

    def on_command(self, msg: JointState) -> None:
        try:
            self.sim.command(convert.from_joint_state(msg, "velocity"))
        except ValueError as err:
            self.get_logger().warning(f"command ignored: {err}", throttle_duration_sec=1.0)

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.reset()
        response.success, response.message = True, f"reset to {self.sim.q.round(4).tolist()}"
        return response


def main(args: list[str] | None = None) -> None:
    runtime.spin_node(SimNode, args)
