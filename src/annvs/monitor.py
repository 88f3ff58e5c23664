"""run_all's own node (``Monitor``): follows the servo's status and the poses, counts the
messages per topic; and the sim's clock as run_all reads it (``SimClock``)."""

from __future__ import annotations

import math
import time

import numpy as np

from annvs_msgs_py import cdr, convert, qos, schemas, topics
from annvs_msgs_py.status import Status, StatusCode
from annvs_scenarios.episodes import pose_error


class Monitor:
    """run_all's own node: follows /servo/status and the poses, counts messages per topic."""

    def __init__(self, context, count: bool, namespace: str = "", series: bool = False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PolygonStamped, PoseStamped


        self.node = rclpy.create_node("annvs_run_all", context=context,
                                      namespace=namespace or None)
        self.namespace = self.node.get_namespace()
        self.status: Status | None = None
        self.converged_at: float | None = None  # servo time of the first converged status
        self.tracking_at: float | None = None  # servo time of the first tracking status
        self.errors: list[tuple[float, float]] = []  # (servo time s, ‖e‖ px) of each step
        # raw poses per topic, decoded once at the end: every one with ``series`` (the pose lag
        # of a moving target), else the last one
        self.poses: dict[str, list[bytes]] = {topics.CAMERA_POSE: [], topics.TARGET_POSE: []}
        self.series = series
        self.features = False  # the camera's features flow
        self._motion_client = None  # the camera's parameter client, for the target motion
        self.motion_request: tuple | None = None  # (values, sent, future) until answered
        self.counts: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, self.on_status,
                                      qos.STREAM)
        for name in (topics.CAMERA_POSE, topics.TARGET_POSE):
            self.node.create_subscription(PoseStamped, name, self._keep(name), qos.STREAM, raw=True)
        self.features_sub = self.node.create_subscription(  # until features flow
            PolygonStamped, topics.FEATURES, self.on_features, qos.STREAM, raw=True)
        if count:  # without a recorder, whose bag has the counts
            self.node.create_timer(0.5, self.discover)

    def discover(self) -> None:
        """Count every topic of the graph (raw, no decoding) but the images: 1 MB each at up to
        50 Hz, a reader of their own would cost what ``--no-record-images`` saves, and the
        reliable subscription of the other streams is incompatible with their best effort (the
        bag counts them when they are recorded)."""

        for name, types in self.node.get_topic_names_and_types():
            if name in self.counts or name.startswith("/rosout") or name == "/parameter_events" \
                    or types[0].startswith("sensor_msgs/msg/") and "Image" in types[0]:
                continue
            if self.namespace != "/" and not name.startswith(self.namespace + "/"):
                continue  # another system's
            try:
                msg_type = schemas.message_class(types[0])
            except schemas.SchemaError:
                continue  # a foreign type not installed here: not counted
            self.counts[name] = 0
            profile = qos.LATCHED if topics.relative(name, self.namespace) in (
                topics.ROBOT_DESCRIPTION, topics.FEATURES_DESIRED) else qos.STREAM
            self.node.create_subscription(msg_type, name, self._counter(name), profile, raw=True)

    def _counter(self, name: str):
        def count(_msg: bytes) -> None:
            self.counts[name] += 1
        return count

    def on_status(self, msg) -> None:
        try:
            self.status = convert.from_status(msg)
        except ValueError as err:
            self.node.get_logger().warning(f"/servo/status rejected: {err}")
            return
        t = self.status.value("servo_time_s")
        if self.status.code == StatusCode.CONVERGED and self.converged_at is None:
            self.converged_at = t
        if self.status.code == StatusCode.TRACKING and self.tracking_at is None:
            self.tracking_at = t
        if not self.status.holding:
            self.errors.append((t, self.status.value("error_px")))
            self.servo_start = convert.from_stamp(msg.header.stamp) - t

    def on_features(self, _msg: bytes) -> None:
        self.features = True

    def _keep(self, name: str):
        raws = self.poses[name]

        def keep(raw: bytes) -> None:
            if self.series:
                raws.append(raw)
            else:
                raws[:] = [raw]
        return keep

    def start_motion(self, values: dict) -> None:
        """Set the camera node's target motion live (it moves from where the target is), as the
        servo takes its first step: a target that moved while the nodes came up could have left
        the view before the servo began."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        if self._motion_client is None:
            self._motion_client = AsyncParameterClient(self.node, "annvs_camera")
        future = self._motion_client.set_parameters(
            [Parameter(k, value=v) for k, v in values.items()])

        def done(f) -> None:
            bad = [r.reason for r in f.result().results if not r.successful]
            if bad:
                print(f"annvs: target motion refused by the camera: {bad}", flush=True)
        future.add_done_callback(done)
        self.motion_request = (values, time.monotonic(), future)

    def retry_motion(self, after: float = 1.0) -> None:
        """Send the target motion again while its request has no reply after ``after`` s of
        wall time (a request sent while the reply path still matches can be lost: the target
        then never moved)."""
        if self.motion_request is None:
            return
        values, sent, future = self.motion_request
        if future.done():
            self.motion_request = None
        elif time.monotonic() - sent > after:
            self.start_motion(values)

    def tracking(self, desired_pose: np.ndarray) -> dict:
        """Tracking statistics after the transient (from the first tracking status, else the
        second half of the run): mean, median and p95 ‖e‖ px, mean and p95 pose lag mm."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message

        if not self.errors:
            return {}
        t = np.array([e[0] for e in self.errors])
        e = np.array([e[1] for e in self.errors])
        start = self.tracking_at if self.tracking_at is not None else t[-1] / 2
        steady = e[t >= start]

        def series(raws):
            msgs = [deserialize_message(r, PoseStamped) for r in raws]
            return (np.array([convert.from_stamp(m.header.stamp) for m in msgs]),
                    [convert.from_pose_stamped(m) for m in msgs])

        out = {"from_servo_time_s": float(start), "mean_error_px": float(np.mean(steady)),
               "median_error_px": float(np.median(steady)),
               "p95_error_px": float(np.percentile(steady, 95))}
        (tc, cams), (tt, targets) = (series(self.poses[n]) for n in (topics.CAMERA_POSE,
                                                                     topics.TARGET_POSE))
        if len(tt) and len(tc):
            t0 = self.servo_start + start  # sim time of the first steady step
            cam_at = dict(zip(tc.tolist(), cams, strict=True))  # a frame's stamp is its pose's:
            lags = [pose_error(cam_at[ts], T @ desired_pose)[0]  # none where the monitor
                    for ts, T in zip(tt.tolist(), targets, strict=True)  # missed that pose
                    if ts >= t0 and ts in cam_at]
            if lags:
                out |= {"mean_lag_mm": float(np.mean(lags)), "p95_lag_mm":
                        float(np.percentile(lags, 95))}
        return out

    def pose(self, name: str) -> np.ndarray | None:
        """The last pose received on ``name`` (4x4), or None."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.serialization import deserialize_message

        raws = self.poses[name]
        raw = raws[-1] if raws else None
        return None if raw is None else convert.from_pose_stamped(
            deserialize_message(raw, PoseStamped))


class SimClock:
    """The sim's /clock as seen by run_all (raw, the stamp read straight from the CDR bytes); in a
    namespace its remapped ``<ns>/clock``."""

    def __init__(self, node):
        from rosgraph_msgs.msg import Clock


        self.now: float | None = None  # sim s
        self.received = -math.inf  # time.monotonic() of the last /clock
        name = topics.CLOCK if node.get_namespace() == "/" else node.get_namespace() + "/clock"
        node.create_subscription(Clock, name, self.on_clock, qos.STREAM, raw=True)

    def on_clock(self, raw: bytes) -> None:
        ns = cdr.header_stamp_ns(raw)  # Clock is a bare stamp: the same layout as a Header's
        if ns is not None:
            self.now, self.received = ns * 1e-9, time.monotonic()


def live_subscribers(node, need: dict[str, set[str]]) -> bool:
    """Every topic of ``need`` has a subscription by each node named there, present in the graph."""
    present = set(node.get_node_names())
    for name, nodes in need.items():
        subscribed = {i.node_name for i in node.get_subscriptions_info_by_topic(name)}
        if not nodes <= subscribed & present:
            return False
    return True
