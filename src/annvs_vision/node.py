"""``annvs-camera``: the eye-in-hand camera of the loop, a thin ROS 2 shell over ``scene.Scene``.

Subscribes ``camera/pose``; at ``rate`` Hz of the poses' stamps (sim time in the loop: the first
pose of each 1/``rate`` period) publishes, for that pose and stamped with its time (the image is
taken where and when the camera was), the features, F, the epipoles, CameraInfo, the target pose
(also on ``/tf``: world -> target), the target points in ``camera_optical`` (metres), the image at
``image_rate`` with the current and desired features as image markers, the desired features once
(latched), and ``/diagnostics`` once a second. With ``feature_source`` image it publishes, every
frame, the image (mono8: what ``annvs-features`` reads), CameraInfo (K and the lens's D), the
target pose and points, and no features, F, epipoles or desired features. The poses are served
on a thread of their own (``threads.ServedApart``) and a frame is built as its pose arrives: no
timer, and the executor serves only the clock, parameters and diagnostics. A malformed or stale
(older than ``pose_timeout`` by the node's clock) pose gives no output and a rate-limited
warning, and so does no pose at all (checked every ``POSE_CHECK`` s of wall time).
"""

from __future__ import annotations

import functools
import math
import threading

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from visualization_msgs.msg import ImageMarker

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.tf import TfPublisher, to_tf_cdr
from annvs_msgs_py.viz import (
    CURRENT,
    DESIRED,
    Diagnostics,
    point_cloud_values,
    to_image_marker,
    to_point_cloud,
)
from annvs_rclpy.rosparams import declare_schema, default_to_sim_time, on_live_change
from annvs_rclpy.spin import spin_node
from annvs_rclpy.threads import PolledClock, ServedApart, locked
from annvs_rclpy.throttle import Throttle
from annvs_vision.camera import CentralCamera
from annvs_vision.lens import lens
from annvs_vision.params import SCHEMA
from annvs_vision.scene import Scene
from annvs_vision.streams import FeatureStreams
from annvs_vision.target import TargetMotion
from annvs_vision.targets import named

POSE_CHECK = 0.1  # s of wall time between two checks that a usable pose came


class CameraNode(Node):
    def __init__(self):
        super().__init__("annvs_camera")
        self.clock = PolledClock(self)  # before sim time comes on: its /clock subscription
        default_to_sim_time(self)
        v = self.values = declare_schema(self, SCHEMA)
        self.throttle = Throttle(self.get_logger())
        image_rate = v["image_rate"]
        self.rate = v["rate"]
        self.image_period = 1.0 / image_rate if image_rate > 0 else 0.0
        self.pose_timeout = v["pose_timeout"]
        try:
            camera = CentralCamera(v["f"], v["rho"], tuple(v["imagesize"]), tuple(v["pp"]))
            self.lens = lens(v["distortion_model"], v["distortion"])
            target = named(v["target"], v["target_size"], v["target_twist"], v["dot_radius"],
                           v["draw_edges"])
            self.scene = Scene(camera, self.motion(pose_from_xyz_rpy(v["target_pose"]), 0.0),
                               target, pose_from_xyz_rpy(v["desired_pose"]), v["noise_sigma"],
                               v["focal_scale"], tuple(v["pp_offset"]), v["feature_source"],
                               v["fundamental_source"], seed=v["seed"], lens=self.lens,
                               blur=v["blur"],
                               image_noise=v["image_noise"], occlusion=tuple(v["occlusion"]))
        except ValueError as err:
            raise ParameterError(f"camera/target parameters: {err}") from err
        self.images_only = v["feature_source"] == "image"  # annvs-features makes the features
        cv2.setNumThreads(1)  # on cores shared with sim and controller, threads only wait
        self.lock = threading.RLock()  # shared with the thread serving camera/pose
        self.pose: tuple[float, np.ndarray] | None = None
        self.slot: int | None = None  # the 1/rate period of the last frame published
        self.checked: int | None = None  # the 1/rate period of the node's clock at the last check
        self.last_image = -math.inf
        self.image = np.zeros(self.scene.camera.imagesize[::-1], np.uint8)  # reused
        pub = functools.partial(self.create_publisher, event_callbacks=qos.NO_PUB_EVENTS)
        self.streams = FeatureStreams(self)
        self.pub_info = pub(CameraInfo, topics.CAMERA_INFO, qos.STREAM)
        self.pub_target = pub(PoseStamped, topics.TARGET_POSE, qos.STREAM)
        self.pub_image = pub(Image, topics.IMAGE_RAW, qos.IMAGE)
        self.pub_markers = pub(ImageMarker, topics.IMAGE_MARKERS, qos.STREAM)
        self.pub_points = pub(PointCloud2, topics.POINTS, qos.STREAM)
        self.tf = TfPublisher(self)
        # CameraInfo's values are its stamp only: the intrinsics are fixed for the node's life
        self.cdr = {topic: convert.Serialized() for topic in (
            topics.CAMERA_INFO, topics.TARGET_POSE, topics.POINTS)}
        self.frames, self.dropped, self.visible = 0, 0, 0  # since the last diagnostics
        Diagnostics(self, "annvs_camera", self.report)
        if not self.images_only:
            self.streams.publish_desired(self.scene.desired_features(), self.now())
        on_live_change(self, SCHEMA, self.apply)
        self.create_timer(POSE_CHECK, self.check_pose, clock=Clock(
            clock_type=ClockType.STEADY_TIME))
        self.poses = ServedApart(self, PoseStamped, topics.CAMERA_POSE, self.on_pose,
                                 qos.LATEST, self.lock, raw=True)

    def motion(self, pose0: np.ndarray, t0: float) -> TargetMotion:
        """The target motion of the parameters, from ``pose0`` at time ``t0``."""
        v = self.values
        return TargetMotion(pose0, v["target_motion"], v["target_speed"], v["target_direction"],
                            v["target_radius"], t0)

    @locked
    def apply(self, changes: dict) -> None:
        """Live parameters: noise, pose timeout, occlusion, and the target motion, which goes
        on from where the target is now (ValueError refuses them)."""
        old, self.values = self.values, {**self.values, **changes}
        try:
            if any(k.startswith("target_") for k in changes):
                t = self.now()
                self.scene.motion = self.motion(self.scene.target_pose(t), t)
        except ValueError:
            self.values = old
            raise
        self.scene.noise_sigma, self.pose_timeout = self.values["noise_sigma"], \
            self.values["pose_timeout"]
        self.scene.occlusion = tuple(self.values["occlusion"])

    def now(self) -> float:
        self.clock.poll()
        return self.get_clock().now().nanoseconds * 1e-9

    def on_pose(self, raw: bytes) -> None:
        """A camera pose, raw (CDR; on the thread serving camera/pose): the frame of its stamp
        when it is the first pose of a new 1/``rate`` period."""
        try:
            T, stamp, frame_id = convert.pose_stamped_from_cdr(raw)
            if frame_id != topics.WORLD_FRAME:
                raise ValueError(f"frame_id {frame_id!r}, expected 'world'")
            self.pose = (stamp, T)
        except ValueError as err:
            self.pose = None
            self.throttle.warning("pose", f"rejected /camera/pose: {err}")
            return
        t_pose, T = self.pose  # the frame is taken where and when the camera was: at t_pose
        slot = self.period(t_pose)
        if slot == self.slot or not self.usable(self.now()):
            return
        try:  # build every message first: publish all of the frame or none of it
            out = self.frame_msgs(T, t_pose)
        except ValueError as err:
            self.throttle.warning("frame", f"frame dropped: {err}")
            self.dropped += 1
            return
        for pub, msg in out:
            pub.publish(msg)
        self.slot = slot
        self.frames += 1

    def period(self, t: float) -> int:
        """The 1/``rate`` period that time t (s) falls in."""
        return math.floor(t * self.rate + 1e-6)

    def usable(self, t: float) -> bool:
        """Whether the latest pose is no older than ``pose_timeout`` at time t; else a
        rate-limited warning."""
        if self.pose is not None and t - self.pose[0] <= self.pose_timeout:
            return True
        age = "none received" if self.pose is None else f"{t - self.pose[0]:.3f} s old"
        self.throttle.warning("no pose", f"no usable camera pose ({age}): no features")
        return False

    @locked
    def check_pose(self) -> None:
        """Every ``POSE_CHECK`` s of wall time: the frame periods of the node's clock since the
        last check count as dropped when no usable pose is there (none while the clock stands)."""
        now = self.now()
        checked, self.checked = self.checked, self.period(now)
        if not self.usable(now) and checked is not None:
            self.dropped += max(self.checked - checked, 0)

    def frame_msgs(self, T: np.ndarray, t: float) -> list:
        """(publisher, message or its CDR) pairs of one frame at camera pose T (4x4 in world),
        time t: the streams of every frame as CDR (``convert.Serialized``), the image and its
        markers as messages."""
        cam, frame, cdr = self.scene.camera, topics.CAMERA_FRAME, self.cdr
        target = self.scene.target_pose(t)
        points = self.scene.camera_points(T, t)
        out = [
            (self.pub_info, cdr[topics.CAMERA_INFO](
                lambda: convert.to_camera_info(cam.K, cam.imagesize, frame, t, self.lens.model,
                                               self.lens.D or (0.0,) * 5), b"", t)),
            (self.pub_target, cdr[topics.TARGET_POSE](
                lambda: convert.to_pose_stamped(target, topics.WORLD_FRAME, t),
                convert.pose_values(target), t)),
            (self.tf.pub, to_tf_cdr([(topics.WORLD_FRAME, topics.TARGET_FRAME, target)], t)),
            (self.pub_points, cdr[topics.POINTS](
                lambda: to_point_cloud(points, frame, t), point_cloud_values(points), t)),
        ]
        if self.images_only:  # every frame's image, for annvs-features
            self.visible = int(self.scene.project(T, t).visible.sum())
            return out + [(self.pub_image, self.image_cdr(T, t))]
        f = self.scene.observe(T, t)
        self.visible = int(f.visible.sum())
        out += self.streams.messages(f, self.scene.epipolar(T, t, f), t)
        if self.image_period and t - self.last_image >= self.image_period - 1e-9:
            self.last_image = t
            out.append((self.pub_image, self.image_cdr(T, t)))
            d = self.scene.desired_features()
            out += [
                (self.pub_markers, to_image_marker(f.uv, f.visible, "features", CURRENT, frame, t)),
                (self.pub_markers, to_image_marker(d.uv, d.visible, "desired", DESIRED, frame, t)),
            ]
        return out

    @locked
    def report(self):
        """Diagnostics of the last second: frames published and dropped, pose age."""
        age = self.now() - self.pose[0] if self.pose is not None else float("nan")
        values = {"frames": self.frames, "dropped": self.dropped, "visible_points": self.visible,
                  "pose_age_s": f"{age:.3f}", "image_rate_hz": 1 / self.image_period
                  if self.image_period else 0.0}
        ok = self.frames > 0 and self.dropped == 0
        message = "ok" if ok else f"{self.dropped} frames dropped, {self.frames} published"
        self.frames = self.dropped = 0
        return DiagnosticStatus.OK if ok else DiagnosticStatus.WARN, message, values

    def destroy_node(self) -> None:
        self.poses.close()  # the thread serving camera/pose first (not under the lock)
        super().destroy_node()

    def image_cdr(self, T: np.ndarray, t: float) -> bytes:
        """The image at camera pose T, time t, as sensor_msgs/Image CDR (mono8)."""
        return convert.image_cdr(self.scene.render(T, t, self.image), "mono8",
                                 topics.CAMERA_FRAME, t)


def main(args: list[str] | None = None) -> None:
    spin_node(CameraNode, args)
