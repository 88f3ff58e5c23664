"""``annvs-controller``: the ROS 2 shell of ``servo.Servo`` (MoveIt Servo's ``ServoNode``).

Subscribes camera/features, camera/features_desired, camera/camera_info, joint_states and
robot_description; publishes the commands (``command_interface``: annvs's joint_command, stamped
with the camera frame it answers; ros2_control's forward velocity commands or one joint_trajectory
point a frame, ``outputs``) and servo/status. Every hold is a controlled stop (the servo core ramps
the command to zero at ``max_joint_acceleration``); on deactivation and on SIGINT/SIGTERM the node
publishes that ramp, a command a frame period, before it stops commanding (``controlled_stop``).
Every decision (staleness, ordering, time jumps, visibility, holds) is the servo core's; this node
reads parameters, converts messages and publishes. A managed node (rclpy.lifecycle): configure loads
and checks the model and takes the inputs, activate commands; ``lifecycle:=false`` (default) goes
through both at start-up. Services ``~/pause_servo`` (SetBool), ``~/start``, ``~/stop`` (Trigger);
live parameters (``params.SCHEMA``). camera/features is served on a thread of its own
(``threads.ServedApart``): a frame is stepped as it is taken, not after whatever the executor is
doing (clock, services) and its wait-set rebuild; joint_states (raw, read with numpy) and
camera_info are not served at all but taken on each frame and watchdog tick (``threads.Polled``: 200
fewer executor wake-ups a second at 100 Hz); the other callbacks share the servo with that thread
under one lock.
"""

from __future__ import annotations

import functools
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from annvs_controller.ann import MLP, SHIPPED_MODEL
from annvs_controller.description import robot_from_description
from annvs_controller.outputs import TrajectoryStream
from annvs_controller.params import SCHEMA, ServoParams
from annvs_controller.servo import Command, Servo
from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.defaults import FRAME_DT
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.status import StatusCode
from annvs_rclpy.graph import LiveSubscribers, publisher_gid
from annvs_rclpy.rosparams import declare_schema, default_to_sim_time, on_live_change
from annvs_rclpy.spin import spin_node
from annvs_rclpy.threads import Polled, PolledClock, ServedApart, locked, take_waiting
from annvs_rclpy.throttle import Throttle

WATCHDOG_PERIOD = FRAME_DT  # s of wall time: a hold without frames ramps at the frame rate
STOP_WALL_LIMIT = 5.0  # s of wall time a controlled stop may take at most (a clock gone slow)
OK = TransitionCallbackReturn.SUCCESS
COMMAND_TYPES = {"joint_command": JointState, "forward_velocity": Float64MultiArray,
                 "joint_trajectory": JointTrajectory}


class ControllerNode(LifecycleNode):
    def __init__(self):
        super().__init__("annvs_controller")
        self.clock = PolledClock(self)  # before sim time comes on: its /clock subscription
        default_to_sim_time(self)
        self.values = declare_schema(self, SCHEMA)
        self.servo: Servo | None = None
        self.active, self.subs, self.error, self.gid = False, [], "", ""
        self.lock, self.features, self.polled = threading.RLock(), None, []
        self.camera_info = b""  # the last CameraInfo the servo took, but its stamp
        self.state_cdr = convert.Serialized()
        pub = functools.partial(self.create_publisher, event_callbacks=qos.NO_PUB_EVENTS)
        self.interface = self.values["command_interface"]
        self.cmd_pub = pub(COMMAND_TYPES[self.interface], self.values["command_topic"]
                           or topics.COMMAND_TOPICS[self.interface], qos.STREAM)
        self.names = self.order = None  # the arm's joints (robot_description) and the command's
        self.stream, self.forward_cdr = TrajectoryStream(), convert.Serialized()
        self.status_pub = pub(DiagnosticArray, topics.SERVO_STATUS, qos.STREAM)
        self.state_pub = pub(Float64MultiArray, topics.SERVO_STATE, qos.STREAM)
        self.throttle = Throttle(self.get_logger())
        # the start-up wait counts subscribers whose node answers, not stale matches
        self.waits = [(LiveSubscribers(self, pub.topic_name), n) for pub, n in (
            (self.cmd_pub, self.values["wait_for_subscribers"]),
            (self.status_pub, self.values["wait_for_status_subscribers"])) if n > 0]
        self.create_service(SetBool, "~/pause_servo", self.on_pause)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/stop", self.on_stop)
        on_live_change(self, SCHEMA, self.apply)
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1)),
            post_callback=self.on_jump)
        self.create_timer(WATCHDOG_PERIOD, self.watchdog, clock=Clock(
            clock_type=ClockType.STEADY_TIME))
        if not self.values["lifecycle"]:
            if self.trigger_configure() != OK:
                raise ParameterError(self.error)
            self.trigger_activate()

    # --- lifecycle ------------------------------------------------------------------------------

    @locked
    def on_configure(self, _state: LifecycleState) -> TransitionCallbackReturn:
        """Load and check the model, build the servo (stopped) and take its inputs."""
        mlp = None
        if self.values["law"] == "ann":
            path = self.values["model_path"] or str(SHIPPED_MODEL)
            try:
                mlp = MLP.load(path)
            except (FileNotFoundError, ValueError) as err:
                self.error = f"parameter 'model_path': {err}"
                self.get_logger().error(f"configure failed: {self.error}")
                return TransitionCallbackReturn.FAILURE
            for name in ("ann_refine", "tracking_gain"):  # both need the network's M(x)
                if mlp.structure == "direct" and self.values[name]:
                    self.error = (f"parameter '{name}': {path} is a 'direct' network, without "
                                  "the matrix M(x) that the corrections use and a tracking gain "
                                  f"scales: set {name}:=0")
                    self.get_logger().error(f"configure failed: {self.error}")
                    return TransitionCallbackReturn.FAILURE
        try:
            self.servo = Servo(ServoParams(**self.values), mlp=mlp,
                               log=self.get_logger().warning)
        except ValueError as err:  # parameters valid one by one, not together
            self.error = f"parameters: {err}"
            self.get_logger().error(f"configure failed: {self.error}")
            return TransitionCallbackReturn.FAILURE
        self.servo.stop()
        self.camera_info = b""  # a new servo takes the next one
        sub = self.create_subscription
        self.features = ServedApart(self, PolygonStamped, topics.FEATURES, self.on_features,
                                    qos.LATEST, self.lock, raw=True)
        self.polled = [  # taken by take_inputs, in order
            sub(JointState, topics.JOINT_STATES, self.on_joints, qos.POLLED,
                callback_group=Polled(), raw=True),
            sub(CameraInfo, topics.CAMERA_INFO, self.on_camera_info, qos.LATEST,
                callback_group=Polled(), raw=True)]
        self.subs = [
            sub(PolygonStamped, topics.FEATURES_DESIRED, self.on_desired, qos.LATCHED,
                event_callbacks=qos.NO_SUB_EVENTS),
            sub(String, topics.ROBOT_DESCRIPTION, self.on_description, qos.LATCHED,
                event_callbacks=qos.NO_SUB_EVENTS),
            *self.polled]
        return OK

    @locked
    def on_activate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        self.servo.start()
        return OK

    @locked
    def on_deactivate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self.controlled_stop("deactivated")
        self.active = False
        return OK

    @locked
    def controlled_stop(self, reason: str) -> None:
        """Stop the servo and publish its ramp to zero (``Servo.hold``), a command a frame
        period of wall time, until a zero command is out (at most ``STOP_WALL_LIMIT``)."""
        if self.servo is None:
            return
        self.servo.stop()
        deadline = time.monotonic() + STOP_WALL_LIMIT
        while True:
            cmd = self.servo.hold(StatusCode.STOPPED, self.now(), reason)
            self.publish(cmd)
            if not cmd.qd.any() or time.monotonic() > deadline:
                return
            time.sleep(FRAME_DT)

    def on_cleanup(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self.close_features()
        with self.lock:
            for s in self.subs:
                self.destroy_subscription(s)
            self.subs, self.polled, self.servo = [], [], None
        return OK

    def close_features(self) -> None:
        """Stop the thread that serves camera/features (not under the lock: it may wait on it)."""
        if self.features is not None:
            self.features.close()
            self.features = None

    def destroy_node(self) -> None:
        self.close_features()
        super().destroy_node()

    # --- services and live parameters -----------------------------------------------------------

    @locked
    def on_pause(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        res.success, res.message = self._call(lambda: self.servo.pause(req.data),
                                              "paused" if req.data else "resumed")
        return res

    @locked
    def on_start(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        res.success, res.message = self._call(self.servo and self.servo.start, "servoing")
        return res

    def _call(self, action, done: str) -> tuple[bool, str]:
        """(success, message) of a service: refused unless active (lifecycle)."""
        if not self.active:
            return False, "not active (lifecycle): configure and activate first"
        action()
        return True, done

    @locked
    def on_stop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if self.servo is not None:
            self.servo.stop()
        res.success, res.message = True, "stopped"
        return res

    @locked
    def apply(self, changes: dict) -> None:
        """Live parameters: the servo gets them at once (ValueError refuses them)."""
        values = {**self.values, **changes}
        params = ServoParams(**values)
        if self.servo is not None:
            self.servo.set_params(params)
        self.values = values

    # --- inputs and outputs ---------------------------------------------------------------------

    @locked
    def on_jump(self, _jump) -> None:
        if self.servo is not None:
            self.servo.clock_jumped(self.now())

    def now(self) -> float:
        self.clock.poll()
        return self.get_clock().now().nanoseconds * 1e-9

    def _rejected(self, what: str, err: Exception, stream: bool = True) -> None:
        """Log a rejected message: once a second per input for a stream, every time for a
        latched topic."""
        if stream:
            self.throttle.warning(what, f"{what} rejected: {err}")
        else:
            self.get_logger().error(f"{what} rejected: {err}")

    @locked
    def on_description(self, msg: String) -> None:
        """The robot, and the order of the command's joints (``joints``) among its movable
        ones: a ``joints`` that is not a permutation of them refuses the description."""
        try:
            robot = robot_from_description(msg.data)
            try:
                order = np.array(topics.joint_indices(self.values["joints"] or robot.joint_names,
                                                      robot.joint_names))
            except ValueError as err:
                raise ValueError(f"parameter 'joints': {err} (the URDF's movable joints)") \
                    from None
            self.servo.set_robot(robot)
            self.names, self.order = robot.joint_names, order
        except (ValueError, RuntimeError) as err:
            self._rejected("robot_description", err, stream=False)

    @locked
    def on_camera_info(self, raw: bytes) -> None:
        """A CameraInfo, raw (CDR; one with each frame): decoded only when more than its stamp
        differs from the last one the servo took."""
        content = raw[:4] + raw[12:]  # all but the stamp
        if content == self.camera_info:
            return
        try:
            self.servo.set_camera(*convert.from_camera_info(deserialize_message(raw, CameraInfo)))
            self.camera_info = content
        except (ValueError, RuntimeError) as err:  # RuntimeError: rclpy's decoding
            self._rejected("camera_info", err)

    @locked
    def on_desired(self, msg: PolygonStamped) -> None:
        try:
            self.servo.set_desired(convert.from_features(msg))
        except ValueError as err:
            self._rejected("desired features", err, stream=False)

    @locked
    def on_joints(self, raw: bytes) -> None:
        """A joint state, raw (CDR): read with numpy (``convert.joint_state_from_cdr``)."""
        if self.names is None:  # no robot_description yet: the joints are not known
            return
        try:
            q, stamp = convert.joint_state_from_cdr(raw, names=self.names)
            self.servo.set_joints(q, self.now(), stamp)
        except ValueError as err:
            self._rejected("joint_states", err)

    def take_inputs(self) -> None:
        """The joint states and camera infos that arrived since the last take, in order."""
        for sub in self.polled:
            for msg in take_waiting(sub):
                sub.callback(msg)

    def on_features(self, raw: bytes) -> None:
        """A camera frame, raw (CDR): read with numpy, stepped, the command published first."""
        self.take_inputs()
        now = self.now()
        try:
            desired = self.servo.desired  # a frame has the desired features' points
            frame, stamp = convert.features_from_cdr(
                raw, None if desired is None else desired.uv.shape[1])
        except ValueError as err:
            self._rejected("features", err)
            return self.publish(self.servo.hold(StatusCode.MALFORMED_FEATURES, now))
        if self.waits:
            if self.servo.iteration == 0:
                self.servo.set_subscribers(self.missing_subscribers())
            else:  # servoing: the wait is over
                for live, _ in self.waits:
                    live.close()
                self.waits = []
        cmd = self.servo.step(frame, stamp, now)
        if cmd is not None:
            self.publish(cmd)

    def missing_subscribers(self) -> str:
        """The start-up wait's first shortfall in words ('' when none): live subscribers only,
        not a killed recorder's stale match."""
        for live, n in self.waits:
            if live.count() < n:
                return (f"waiting for {n} live subscribers on {live.topic}"
                        + (f" ({', '.join(live.shared)}: a name shared by several DDS "
                           "participants; the newest counts, an older one may be a killed "
                           "process until its lease ends)" if live.shared else ""))
        return ""

    @locked
    def watchdog(self) -> None:
        self.take_inputs()
        for live, _ in self.waits:  # keeps the counters' view of the graph current
            live.count()
        cmd = self.servo.watchdog(self.now()) if self.servo is not None else None
        if cmd is not None:
            self.publish(cmd)

    def publish(self, cmd: Command) -> None:
        """The command as ``command_interface`` (only while active), the status, the state."""
        if self.active:
            self.publish_command(cmd)
        self.status_pub.publish(convert.status_cdr(cmd.status, self.get_name(), "puma560",
                                                   cmd.stamp))
        self.state_pub.publish(self.state_cdr(lambda: convert.to_servo_state(cmd.status),
                                              convert.servo_state_values(cmd.status)))


    def publish_command(self, cmd: Command) -> None:
        """joint_command: position the q the command was computed at, effort zeros (unused: a
        trailing empty float64[] would make the message unreadable by rosbags), frame_id the
        publisher's identity (the sim's one commander). forward_velocity: the velocities in
        ``joints`` order. joint_trajectory: one point (``TrajectoryStream``); none before a
        joint state."""
        if self.order is None:  # no robot_description yet: the joints are unknown
            return
        if self.interface == "joint_command":
            self.gid = self.gid or publisher_gid(self, self.cmd_pub.topic_name)
            self.cmd_pub.publish(convert.joint_state_cdr(cmd.q, cmd.qd, np.zeros(len(cmd.qd)),
                                                         cmd.stamp, self.gid, self.names))
        elif self.interface == "forward_velocity":
            qd = cmd.qd[self.order]
            self.cmd_pub.publish(self.forward_cdr(lambda: convert.to_forward_command(qd),
                                                  convert.multiarray_values(qd)))
        elif cmd.q is not None:
            p, v, horizon, resynced = self.stream.point(cmd.q, cmd.qd, self.now())
            if resynced:
                self.throttle.warning("resync", "joint_trajectory: the commanded position was "
                                      "more than 0.1 rad from the measured one: restarted there")
            names = [self.names[i] for i in self.order]
            self.cmd_pub.publish(convert.to_joint_trajectory(names, p[self.order],
                                                             v[self.order], horizon))


def main(args: list[str] | None = None) -> None:
    spin_node(ControllerNode, args, before_shutdown=lambda node: node.controlled_stop(
        "shutting down"))


if __name__ == "__main__":
    main()
