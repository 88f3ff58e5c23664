"""``annvs-controller``: the ROS 2 shell of ``servo.Servo`` (MoveIt Servo's ``ServoNode``).

Subscribes /camera/features, /camera/features_desired, /camera/camera_info, /joint_states and
/robot_description; publishes /joint_command (velocity) and /servo/status, both stamped with the
camera frame they answer. Every decision (staleness, ordering, time jumps, visibility, holds) is
the servo core's; this node reads parameters, converts messages and publishes.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String

from annvs_controller.ann import MLP, SHIPPED_MODEL
from annvs_controller.description import robot_from_description
from annvs_controller.laws import INTERACTIONS
from annvs_controller.servo import FALLBACKS, LAWS, Command, Servo, ServoParams
from annvs_msgs_py import convert, defaults, qos, topics
from annvs_msgs_py.runtime import ParameterError, declare, default_to_sim_time, spin_node
from annvs_msgs_py.status import StatusCode

WATCHDOG_PERIOD = 0.05  # s of wall time


def _positive(v: float) -> bool:
    return 0 < v < float("inf")


def declare_params(node: Node) -> tuple[ServoParams, str, int, int]:
    """The node's parameters: (servo parameters, model path, command and status subscribers to
    wait for)."""
    d = lambda *a: declare(node, *a)  # noqa: E731
    adaptive = d("adaptive_gain", [0.0], "ViSP adaptive gain [l0, l_inf, slope0] or [0.0] for "
                 "the constant gain", lambda v: v == [0.0] or (len(v) == 3 and all(
                     map(_positive, v))), "[0.0] or three finite values > 0")
    p = ServoParams(
        law=d("law", "jacobian", "control law: jacobian (Eq. 12) or ann (Eq. 15)",
              lambda v: v in LAWS, f"one of {LAWS}"),
        fallback=d("fallback", "jacobian", "law ann, inputs outside the training range: "
                   "jacobian (use that law) or hold", lambda v: v in FALLBACKS,
                   f"one of {FALLBACKS}"),
        gain=d("gain", defaults.GAIN, "IBVS gain lambda (1/s)", lambda v: 0 < v <= 100,
               "0 < gain <= 100"),
        interaction=d("interaction", defaults.INTERACTION, "interaction matrix at current, "
                      "desired or mean features", lambda v: v in INTERACTIONS,
                      f"one of {INTERACTIONS}"),
        max_joint_velocity=d("max_joint_velocity", defaults.MAX_JOINT_VELOCITY,
                             "joint velocity saturation (rad/s, whole vector scaled)",
                             lambda v: 0 < v <= 10, "0 < value <= 10"),
        converge_threshold=d("converge_threshold", defaults.CONVERGE_PX,
                             "converged when the feature error norm is below (px)",
                             _positive, "a finite value > 0"),
        input_timeout=d("input_timeout", defaults.INPUT_TIMEOUT, "hold when features or joint "
                        "states are older than (s)", lambda v: 0 < v <= 10, "0 < value <= 10"),
        adaptive_gain=tuple(adaptive) if len(adaptive) == 3 else None,
        target_compensation=d("target_compensation", defaults.TARGET_COMPENSATION,
                              "estimate the target's motion and feed it forward (moving "
                              "targets)"),
        tracking_alpha=d("tracking_alpha", defaults.TRACKING_ALPHA, "alpha of the target-motion "
                         "filter", lambda v: 0 < v <= 1, "0 < value <= 1"),
        tracking_beta=d("tracking_beta", defaults.TRACKING_BETA, "its beta (rate gain)",
                        lambda v: 0 < v < 1, "0 < value < 1"),
        tracking_gamma=d("tracking_gamma", defaults.TRACKING_GAMMA, "its gamma (acceleration "
                         "gain), 0 = alpha-beta", lambda v: 0 <= v < 1, "0 <= value < 1"),
        integral_gain=d("integral_gain", defaults.INTEGRAL_GAIN, "integral term gain (1/s), "
                        "0 = off", lambda v: 0 <= v <= 100, "0 <= value <= 100"),
        tracking_rate=d("tracking_rate", defaults.TRACKING_RATE, "px/s: converged with the "
                        "target-motion estimate above this is 'tracking'", _positive,
                        "a finite value > 0"),
    )
    model = d("model_path", str(SHIPPED_MODEL), "law ann: the model file (safetensors)")
    listeners = d("wait_for_subscribers", 1, "hold until this many subscribers listen to "
                  "/joint_command (the sim; run_all adds its recorder)", lambda v: v >= 0, ">= 0")
    watchers = d("wait_for_status_subscribers", 0, "and this many to /servo/status (run_all: "
                 "itself, its recorder)", lambda v: v >= 0, ">= 0")
    return p, model, listeners, watchers


class ControllerNode(Node):
    def __init__(self):
        super().__init__("annvs_controller")
        default_to_sim_time(self)
        params, model_path, self.listeners, self.watchers = declare_params(self)
        mlp = None
        if params.law == "ann":
            try:
                mlp = MLP.load(model_path)
            except (FileNotFoundError, ValueError) as err:
                raise ParameterError(f"parameter 'model_path': {err}") from err
        try:
            self.servo = Servo(params, mlp=mlp, log=self.get_logger().warning)
        except ValueError as err:  # parameters valid one by one, not together
            raise ParameterError(f"parameters tracking_alpha/beta/gamma: {err}") from err
        self.cmd_pub = self.create_publisher(JointState, topics.JOINT_COMMAND, qos.STREAM)
        self.status_pub = self.create_publisher(DiagnosticArray, topics.SERVO_STATUS, qos.STREAM)
        self.create_subscription(PolygonStamped, topics.FEATURES, self.on_features, qos.STREAM)
        self.create_subscription(PolygonStamped, topics.FEATURES_DESIRED, self.on_desired,
                                 qos.LATCHED)
        self.create_subscription(JointState, topics.JOINT_STATES, self.on_joints, qos.STREAM)
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self.on_camera_info, qos.STREAM)
        self.create_subscription(String, topics.ROBOT_DESCRIPTION, self.on_description,
                                 qos.LATCHED)
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1)),
            post_callback=lambda _jump: self.servo.clock_jumped(self.now()))
        self.create_timer(WATCHDOG_PERIOD, self.watchdog, clock=Clock(
            clock_type=ClockType.STEADY_TIME))

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _rejected(self, what: str, err: Exception, stream: bool = True) -> None:
        """Log a rejected message: once a second for a stream, every time for a latched topic
        (rclpy throttles per call site)."""
        if stream:
            self.get_logger().warning(f"{what} rejected: {err}", throttle_duration_sec=1.0)
        else:
            self.get_logger().error(f"{what} rejected: {err}")

    def on_description(self, msg: String) -> None:
        try:
            self.servo.set_robot(robot_from_description(msg.data))
        except (ValueError, RuntimeError) as err:
            self._rejected("robot_description", err, stream=False)

    def on_camera_info(self, msg: CameraInfo) -> None:
        try:
            self.servo.set_camera(*convert.from_camera_info(msg))
        except ValueError as err:
            self._rejected("camera_info", err)

    def on_desired(self, msg: PolygonStamped) -> None:
        try:
            self.servo.set_desired(convert.from_features(msg, topics.N_POINTS))
        except ValueError as err:
            self._rejected("desired features", err, stream=False)

    def on_joints(self, msg: JointState) -> None:
        try:
            self.servo.set_joints(convert.from_joint_state(msg), self.now(),
                                  convert.from_stamp(msg.header.stamp))
        except ValueError as err:
            self._rejected("joint_states", err)

    def on_features(self, msg: PolygonStamped) -> None:
        now = self.now()
        try:
            frame = convert.from_features(msg, topics.N_POINTS)
        except ValueError as err:
            self._rejected("features", err)
            return self.publish(self.servo.hold(StatusCode.MALFORMED_FEATURES, now))
        if self.servo.iteration == 0:
            for pub, n in ((self.cmd_pub, self.listeners), (self.status_pub, self.watchers)):
                if pub.get_subscription_count() < n:
                    return self.publish(self.servo.hold(
                        StatusCode.WAITING_FOR_SUBSCRIBERS, now,
                        f"waiting for {n} subscribers on {pub.topic_name}"))
        cmd = self.servo.step(frame, convert.from_stamp(msg.header.stamp), now)
        if cmd is not None:
            self.publish(cmd)

    def watchdog(self) -> None:
        cmd = self.servo.watchdog(self.now())
        if cmd is not None:
            self.publish(cmd)

    def publish(self, cmd: Command) -> None:
        # position: the q the command was computed at; effort: zeros, unused (a trailing empty
        # float64[] would make the message unreadable by rosbags)
        self.cmd_pub.publish(convert.to_joint_state(cmd.q, cmd.qd, [0.0] * 6, cmd.stamp))
        self.status_pub.publish(convert.to_status(cmd.status, "annvs_controller", "puma560",
                                                  cmd.stamp))


def main(args: list[str] | None = None) -> None:
    spin_node(ControllerNode, args)


if __name__ == "__main__":
    main()
