"""``annvs-sim``: the PUMA 560 simulator as a ROS 2 node, and the clock of the system.

A physics thread ticks every ``1 / publish_rate / real_time_factor`` s of wall time; each tick
advances the Simulator by as many ``1 / rate`` physics steps as the wall clock (scaled by
real_time_factor) asks for, then publishes ``/clock``, ``/joint_states``, ``/camera/pose`` and
``/tf`` (world -> link1 ... link6) stamped with sim time; ``/tf_static`` (link6 -> flange ->
camera_optical) is latched; ``/diagnostics`` once a second (wall clock).
``/joint_command`` (JointState, velocity field) sets the velocity target; commands older than
``command_timeout`` bring the arm to a smooth halt. With ``command_interface`` forward_velocity
or joint_trajectory the sim takes ros2_control's topic instead and drives the arm as that
controller would (``annvs_sim.controllers``), its velocity commanded every tick's period of
physics steps. ``/robot_description`` is latched. Commands
are taken on the tick (``threads.Polled``), not by the executor: a flood wakes nothing. The
executor serves only the services, parameters and diagnostics: a tick costs no wait-set rebuild
(that was half the node's CPU time), and the two threads share the simulator under one lock. The
DDS threads run ``DDS_NICE`` below the physics thread, so that input (a flood) cannot take the
cores the clock needs.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from annvs_msgs_py import cdr, convert, defaults, qos, topics
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.tf import TfPublisher
from annvs_msgs_py.viz import Diagnostics
from annvs_rclpy import graph, rosparams, spin, threads
from annvs_rclpy.throttle import Throttle
from annvs_sim import frames
from annvs_sim.arm import ROBOTS, Arm
from annvs_sim.commander import Commander, CommandError, SolePublisher
from annvs_sim.controllers import ForwardVelocity, TrajectoryFollower
from annvs_sim.params import SCHEMA
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator

MAX_CATCH_UP = 0.1  # s of sim time: a longer stall (a paused process) is skipped, not replayed
DDS_NICE = 10  # the DDS threads' niceness: below the physics thread's (0)
MAX_COMMAND_BYTES = {  # larger commands are not decoded
    "joint_command": 4096,  # a 6-joint JointState is ~300 B of CDR
    "forward_velocity": 4096,  # 6 values: ~60 B
    "joint_trajectory": 65536,  # a point of 6 positions and velocities: ~110 B
}
MESSAGE_TYPES = {"joint_command": JointState, "forward_velocity": Float64MultiArray,
                 "joint_trajectory": JointTrajectory}


def make_robot(robot: str, tip_frame: str, mount: np.ndarray) -> Puma560 | Arm:
    """The arm of the ``robot`` parameter: the PUMA 560, a named arm of ``arm.ROBOTS``, or a
    URDF file with ``tip_frame``; ParameterError naming the parameter that is wrong."""
    try:
        if robot == "puma560":
            return Puma560(camera_mount=mount)
        if robot in ROBOTS:
            return Arm.named(robot, mount)
        if not robot.endswith(".urdf"):
            raise ParameterError(f"parameter 'robot' = {robot!r}: expected puma560, "
                                 f"{', '.join(ROBOTS)} or the path of a .urdf file")
        if not tip_frame:
            raise ParameterError(f"parameter 'tip_frame': needed with robot:={robot} (a URDF)")
        return Arm(Path(robot).read_text(), tip_frame, mount)
    except ParameterError:
        raise
    except OSError as err:
        raise ParameterError(f"parameter 'robot' = {robot!r}: {err.strerror or err}") from None
    except ValueError as err:
        raise ParameterError(f"parameter 'robot' = {robot!r}: {err}") from None


class SimNode(Node):
    def __init__(self):
        super().__init__("annvs_sim")
        v = rosparams.declare_schema(self, SCHEMA)
        mount = v["camera_mount"]
        M = pin.SE3(pin.rpy.rpyToMatrix(*mount[3:]), np.array(mount[:3])).homogeneous
        robot = make_robot(v["robot"], v["tip_frame"], M)
        self.names = robot.joint_names
        lo, hi = robot.qlim
        rate, self.rtf, timeout = v["rate"], v["real_time_factor"], v["command_timeout"]
        q0 = np.array(v["initial_q"] or (defaults.INITIAL_Q if isinstance(robot, Puma560)
                                         else robot.qlim.mean(axis=0)))
        self.publish_rate = v["publish_rate"]
        for name, ok, expect in (
                ("initial_q", q0.shape == (robot.n,) and np.all((lo <= q0) & (q0 <= hi)),
                 f"{robot.n} joint angles inside qlim {np.round(robot.qlim, 3).tolist()}"),
                ("publish_rate", self.publish_rate <= rate, f"<= rate ({rate:g})")):
            if not ok:
                raise ParameterError(f"parameter '{name}' = {v[name]!r}: expected {expect}")
        self.sim = Simulator(robot, q0=q0, dt=1.0 / rate, command_timeout=timeout)
        self.tick_steps = max(1, round(rate / self.publish_rate))
        self.interface = v["command_interface"]
        self.allow_nonzero_end = v["allow_nonzero_velocity_at_trajectory_end"]
        try:  # the index in a command of each of the sim's joints
            self.order = np.array(topics.joint_indices(self.names, v["joints"] or self.names))
        except ValueError as err:
            raise ParameterError(f"parameter 'joints': {err}") from None
        self.check_timeout(timeout, ParameterError)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.STREAM)
        self.pub_joints = self.create_publisher(JointState, topics.JOINT_STATES, qos.STREAM)
        self.pub_pose = self.create_publisher(PoseStamped, topics.CAMERA_POSE, qos.STREAM)
        self.pose_cdr = convert.Serialized()
        self.pub_urdf = self.create_publisher(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
        self.sub_cmd = self.create_subscription(
            MESSAGE_TYPES[self.interface], v["command_topic"] or
            topics.COMMAND_TOPICS[self.interface], self.obey, qos.POLLED,
            callback_group=threads.Polled(), raw=True)  # taken by take_commands
        name = v["commander"] and self.resolve_node_name(v["commander"])
        self.commander = Commander(lambda: graph.publisher_gids(self, self.sub_cmd.topic_name),
                                   robot.qd_max, v["command_max_age"], name)
        self.sole = SolePublisher(
            lambda: len(graph.publisher_gids(self, self.sub_cmd.topic_name)),
            self.commander.counts)
        self.controller = self.make_controller()
        self.throttle = Throttle(self.get_logger())  # not rclpy's: ~1 ms per call
        rosparams.on_live_change(self, SCHEMA, self.apply)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.pub_urdf.publish(String(data=self.sim.robot.urdf()))
        self.tf = TfPublisher(self, frames.static_transforms(robot), self.sim.t)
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
            self.advance(due)
            self.steps += due
            self.publish_state()

    def make_controller(self) -> ForwardVelocity | TrajectoryFollower | None:
        """The model of the controller the command interface goes through (None: joint_command,
        the sim's own), as activated: a JTC holds the arm's position."""
        if self.interface == "forward_velocity":
            return ForwardVelocity(len(self.names))
        if self.interface == "joint_trajectory":
            return TrajectoryFollower(self.sim.q.copy(), self.tick_steps * self.sim.dt,
                                      self.names, self.allow_nonzero_end)
        return None

    def check_timeout(self, timeout: float, error: type[ValueError]) -> None:
        """Through a controller model the Simulator gets a command every ``tick_steps`` steps:
        its ``command_timeout`` must not fire in between."""
        period = self.tick_steps * self.sim.dt
        if self.interface != "joint_command" and timeout < period:
            raise error(f"parameter 'command_timeout' = {timeout!r}: expected >= the controller "
                        f"period {period:g} s (1 / publish_rate) with {self.interface}")

    def advance(self, due: int) -> None:
        """``due`` physics steps; through a controller model, one update of it (its velocity
        commanded, or zero while the topic has more than one publisher) every ``tick_steps``
        steps, as ros2_control updates at its own rate however late the tick."""
        if self.controller is None:
            self.sim.step(due)
            return
        sim = self.sim
        while due > 0:
            n = min(due, self.tick_steps)
            qd = np.zeros(len(self.names)) if self.sole.held else \
                self.controller.velocity(sim.t, sim.q, sim.qd)
            sim.command(qd, sim.t)
            sim.step(n)
            due -= n

    def publish_state(self) -> None:
        """/clock, /joint_states, /camera/pose (as CDR: ``convert``'s packers) and /tf."""
        sim, t = self.sim, self.sim.t
        T = sim.camera_pose()
        self.pub_clock.publish(convert.clock_cdr(t))
        self.pub_joints.publish(convert.joint_state_cdr(sim.q, sim.qd, sim.tau, t, "",
                                                        self.names))
        self.pub_pose.publish(self.pose_cdr(
            lambda: convert.to_pose_stamped(T, topics.WORLD_FRAME, t), convert.pose_values(T), t))
        self.tf.send(frames.joint_transforms(sim.robot, sim.q), t)

    def report(self):
        """Diagnostics of the last second: sim time, achieved real-time factor, command state."""
        threads.lower_dds_threads(DDS_NICE)  # any started since
        with self.lock:
            t, (commanded, state) = self.sim.t, self.command_state()
        (wall0, t0), wall = self.last_report, time.monotonic()
        self.last_report = (wall, t)
        rtf = (t - t0) / (wall - wall0)
        ok = abs(rtf - self.rtf) <= 0.1 * self.rtf
        values = {"sim_time_s": f"{t:.3f}", "real_time_factor": f"{rtf:.3f}",
                  "commanded": commanded, "command_interface": self.interface,
                  "command_state": state}
        if ok:
            return DiagnosticStatus.OK, "ok", values
        return DiagnosticStatus.WARN, f"real-time factor {rtf:.2f}, asked {self.rtf:.2f}", values

    def command_state(self) -> tuple[bool, str]:
        """Whether a command drives the arm, and in words."""
        sim, sole = self.sim, self.sole
        if self.controller is None:
            return sim.commanded, "fresh command" if sim.commanded else "no fresh command"
        if sole.held:
            return False, (f"held: {sole.count} publishers on the command topic" if sole.count > 1
                           else "held since a second publisher appeared, until the next command")
        return self.controller.commanded, self.controller.state(sim.t)

    def resolve_node_name(self, name: str) -> str:
        return name if name.startswith("/") else \
            self.get_namespace().rstrip("/") + "/" + name

    def apply(self, changes: dict) -> None:
        """Live parameters: the command timeout, the largest command age, a JTC's
        allow_nonzero_velocity_at_trajectory_end (ValueError: refused)."""
        with self.lock:
            self.check_timeout(changes.get("command_timeout", self.sim.command_timeout),
                               ValueError)
            self.sim.command_timeout = changes.get("command_timeout", self.sim.command_timeout)
            self.commander.timeout = changes.get("command_max_age", self.commander.timeout)
            self.allow_nonzero_end = changes.get("allow_nonzero_velocity_at_trajectory_end",
                                                 self.allow_nonzero_end)
            if isinstance(self.controller, TrajectoryFollower):
                self.controller.allow_nonzero_end = self.allow_nonzero_end

    def take_commands(self) -> None:
        """On each tick, before the physics steps: take the commands waiting (at most the QoS
        depth, the newest; DDS drops older ones unread) and obey the newest one the commander
        accepts. The physics steps only on the tick, so a command is obeyed at the same sim time
        as if it had been taken on arrival; a flood costs at most ``qos.POLLED.depth`` takes a
        tick and no wake-ups. Through a controller model the graph is looked at first (the
        one-publisher rule) and the newest command the model accepts replaces the last."""
        take = self.obey
        if self.controller is not None:
            self.watch_publishers()
            take = self.accept
        for raw in reversed(threads.take_waiting(self.sub_cmd)):
            if take(raw):
                return

    def watch_publishers(self) -> None:
        """Hold the arm while more than one publisher is on a headerless command topic."""
        change, topic = self.sole.update(), self.sub_cmd.topic_name
        if change == "contested":
            self.throttle.warning("contested", f"a second publisher appeared on {topic} "
                                  f"({self.sole.count}): holding the arm until one is left and "
                                  "it commands again")
        elif change == "alone":
            self.get_logger().info(f"one publisher left on {topic}: the arm stays held until "
                                   "its next command")

    def obey(self, raw: bytes) -> bool:
        """Check one raw command and, if the commander accepts it, set the velocity target."""
        commander = self.commander.node
        try:
            self.check_size(raw)
            stamp, gid, _ = cdr.read_header(raw)  # identity and age before decoding (a flood)
            self.commander.admit(gid, stamp, self.sim.t)
            msg = deserialize_message(raw, JointState)
            qd = self.commander.limit(convert.from_joint_state(msg, "velocity", self.names))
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

    def check_size(self, raw: bytes) -> None:
        limit = MAX_COMMAND_BYTES[self.interface]
        if len(raw) > limit:
            raise ValueError(f"{len(raw)} bytes, expected at most {limit}")

    def accept(self, raw: bytes) -> bool:
        """Check one raw command of a ros2_control topic and hand it to the controller model;
        an accepted one ends a hold of the one-publisher rule."""
        try:
            self.check_size(raw)
            self.sole.admit()
            if self.interface == "forward_velocity":
                msg = deserialize_message(raw, Float64MultiArray)
                values = convert.from_forward_command(msg, len(self.order))
                self.controller.accept(self.commander.limit(values[self.order]))
            else:
                trajectory = self.trajectory(deserialize_message(raw, JointTrajectory))
                self.controller.accept(*trajectory, self.sim.t)
                self.commander.counts["accepted"] += 1
        except CommandError as err:
            refused = err.kind == "refused"  # a controller's refusal: an error, as the JTC logs
            self.commander.counts["refused"] += refused  # the other kinds: counted where raised
            self.throttle.log(err.kind, f"command rejected ({err.kind}): {err}",
                              "error" if refused else "warning")
            return False
        except Exception as err:  # noqa: BLE001 (any malformed bytes: drop, log, stay up)
            self.commander.counts["malformed"] += 1
            self.throttle.warning("malformed", f"command ignored: {err}")
            return False
        self.sole.held = False
        return True

    def trajectory(self, msg: JointTrajectory) -> tuple:
        """(positions, velocities, times, stamp) of a JointTrajectory in the sim's joint order,
        or an error: CommandError for velocities beyond the reject factor and for efforts (a JTC
        on velocity interfaces refuses them), ValueError for accelerations (a quintic spline:
        not modelled) and what ``convert.from_joint_trajectory`` refuses."""
        if any(len(point.effort) for point in msg.points):
            raise CommandError("refused", "Trajectories with effort fields are only supported "
                               "for controllers using the 'effort' command interface.")
        if any(len(point.accelerations) for point in msg.points):
            raise ValueError("JointTrajectory accelerations: not modelled by the sim")
        positions, velocities, times, stamp = convert.from_joint_trajectory(msg, self.names)
        if velocities is not None:
            self.commander.ratio(np.max(np.abs(velocities), axis=0))
        return positions, velocities, times, stamp

    def destroy_node(self) -> None:
        self.physics.stop()
        print(f"annvs-sim: commands {dict(self.commander.counts)}", flush=True)
        super().destroy_node()

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            self.sim.reset()
            self.controller = self.make_controller()
            response.success, response.message = True, f"reset to {self.sim.q.round(4).tolist()}"
        return response


def main(args: list[str] | None = None) -> None:
    spin.spin_node(SimNode, args)
