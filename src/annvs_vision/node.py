"""``annvs-camera``: the eye-in-hand camera of the loop, a thin ROS 2 shell over ``scene.Scene``.

Subscribes ``/camera/pose``; at ``rate`` Hz (node clock, sim time by default) publishes the
features, F, the epipoles, CameraInfo, the target pose (also on ``/tf``: world -> target), the
target points in ``camera_optical`` (metres), the image at ``image_rate`` with the current and
desired features as image markers, the desired features once (latched), and ``/diagnostics``
once a second. A missing, stale (older than
``pose_timeout``) or malformed pose gives no output for that frame and a rate-limited warning.
"""

from __future__ import annotations

import math
from functools import partial

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import ImageMarker

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.runtime import ParameterError, declare, default_to_sim_time, spin_node
from annvs_msgs_py.tf import TfPublisher, to_tf_cdr
from annvs_msgs_py.viz import CURRENT, DESIRED, Diagnostics, to_image_marker, to_point_cloud
from annvs_vision.camera import CentralCamera
from annvs_vision.scene import FEATURE_SOURCES, FUNDAMENTAL_SOURCES, Features, Scene
from annvs_vision.target import BOX_SIZE, MOTIONS, TargetMotion, box_points, pose_from_xyz_rpy

TARGET_POSE = [1.1, -0.15, 0.6, -math.pi / 2, 0.0, -math.pi / 2]
DESIRED_POSE = [0.0, 0.0, -0.5, 0.0, 0.0, 0.0]


def _positive(v) -> bool:
    return math.isfinite(v) and v > 0


def _finite_list(n: int):
    return lambda v: len(v) == n and all(math.isfinite(x) for x in v)


class CameraNode(Node):
    def __init__(self):
        super().__init__("annvs_camera")
        default_to_sim_time(self)
        d = partial(declare, self)
        rate = d("rate", 50.0, "feature rate (Hz, node clock)", _positive, "> 0")
        image_rate = d("image_rate", 10.0, "image rate (Hz), 0 = off", lambda v: 0 <= v <= 30,
                       "0..30")
        self.image_period = 1.0 / image_rate if image_rate > 0 else 0.0
        self.pose_timeout = d("pose_timeout", 0.1, "camera pose older than this is stale (s)",
                              _positive, "> 0")
        f = d("f", 8e-3, "focal length (m)", _positive, "> 0")
        rho = d("rho", 10e-6, "pixel size (m)", _positive, "> 0")
        size = d("imagesize", [1000, 1000], "image width, height (px)",
                 lambda v: len(v) == 2 and min(v) > 0, "2 positive integers")
        pp = d("pp", [500.0, 500.0], "principal point u0, v0 (px)", _finite_list(2), "2 floats")
        box = d("target_size", list(BOX_SIZE), "box size x, y, z (m)",
                lambda v: len(v) == 3 and min(v) > 0, "3 positive floats")
        twist = d("target_twist", 0.0, "rotation of the box's +z face about z (rad)",
                  math.isfinite, "finite")
        T0 = d("target_pose", TARGET_POSE, "target in world at t=0: x y z (m) roll pitch yaw "
               "(rad)", _finite_list(6), "6 floats")
        kind = d("target_motion", "static", "static | linear | circular",
                 lambda v: v in MOTIONS, " | ".join(MOTIONS))
        speed = d("target_speed", 0.0, "target speed (m/s)", math.isfinite, "finite")
        direction = d("target_direction", [1.0, 0.0, 0.0], "linear motion direction (world)",
                      lambda v: _finite_list(3)(v) and any(v), "non-zero 3-vector")
        radius = d("target_radius", 0.1, "circular motion radius (m)", _positive, "> 0")
        desired = d("desired_pose", DESIRED_POSE, "desired camera pose in the target frame: "
                    "x y z (m) roll pitch yaw (rad)", _finite_list(6), "6 floats")
        sigma = d("noise_sigma", 0.0, "pixel noise std (px)", lambda v: v >= 0, ">= 0")
        scale = d("focal_scale", 1.0, "true focal length / assumed", _positive, "> 0")
        offset = d("pp_offset", [0.0, 0.0], "true principal point - assumed (px)",
                   _finite_list(2), "2 floats")
        source = d("feature_source", "projected", "projected | detected",
                   lambda v: v in FEATURE_SOURCES, " | ".join(FEATURE_SOURCES))
        fsource = d("fundamental_source", "analytic", "analytic | estimated",
                    lambda v: v in FUNDAMENTAL_SOURCES, " | ".join(FUNDAMENTAL_SOURCES))
        dot = d("dot_radius", 0.005, "rendered dot radius (m)", _positive, "> 0")
        edges = d("draw_edges", False, "draw the box edges in the image")
        seed = d("seed", 0, "noise seed")
        try:
            camera = CentralCamera(f, rho, tuple(size), tuple(pp))
            motion = TargetMotion(pose_from_xyz_rpy(T0), kind, speed, direction, radius)
            self.scene = Scene(camera, motion, box_points(box, twist),
                               pose_from_xyz_rpy(desired), sigma, scale, tuple(offset), source,
                               fsource, dot, edges, seed=seed)
        except ValueError as err:
            raise ParameterError(f"camera/target parameters: {err}") from err
        cv2.setNumThreads(1)  # on cores shared with sim and controller, threads only wait
        self.pose: tuple[float, np.ndarray] | None = None
        self.last_image = -math.inf
        self.pub_features = self.create_publisher(PolygonStamped, topics.FEATURES, qos.STREAM)
        self.pub_desired = self.create_publisher(PolygonStamped, topics.FEATURES_DESIRED,
                                                 qos.LATCHED)
        self.pub_epipoles = self.create_publisher(PolygonStamped, topics.EPIPOLES, qos.STREAM)
        self.pub_f = self.create_publisher(Float64MultiArray, topics.FUNDAMENTAL, qos.STREAM)
        self.pub_info = self.create_publisher(CameraInfo, topics.CAMERA_INFO, qos.STREAM)
        self.pub_target = self.create_publisher(PoseStamped, topics.TARGET_POSE, qos.STREAM)
        self.pub_image = self.create_publisher(Image, topics.IMAGE_RAW, qos.IMAGE)
        self.pub_markers = self.create_publisher(ImageMarker, topics.IMAGE_MARKERS, qos.STREAM)
        self.pub_points = self.create_publisher(PointCloud2, topics.POINTS, qos.STREAM)
        self.tf = TfPublisher(self)
        self.frames, self.dropped, self.visible = 0, 0, 0  # since the last diagnostics
        Diagnostics(self, "annvs_camera", self.report)
        self.create_subscription(PoseStamped, topics.CAMERA_POSE, self.on_pose, qos.STREAM)
        self.create_timer(1.0 / rate, self.tick)
        self.pub_desired.publish(self.features_msg(self.scene.desired_features(), self.now()))

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_pose(self, msg: PoseStamped) -> None:
        try:
            if msg.header.frame_id != topics.WORLD_FRAME:
                raise ValueError(f"frame_id {msg.header.frame_id!r}, expected 'world'")
            self.pose = (convert.from_stamp(msg.header.stamp), convert.from_pose_stamped(msg))
        except ValueError as err:
            self.pose = None
            self.get_logger().warning(f"rejected /camera/pose: {err}", throttle_duration_sec=1.0)

    def features_msg(self, f: Features, t: float) -> PolygonStamped:
        uvz = convert.join_features(f.uv, f.depth, f.visible)
        return convert.to_features(uvz, topics.CAMERA_FRAME, t)

    def tick(self) -> None:
        t = self.now()
        if self.pose is None or t - self.pose[0] > self.pose_timeout:
            age = "none received" if self.pose is None else f"{t - self.pose[0]:.3f} s old"
            self.get_logger().warning(f"no usable camera pose ({age}): no features",
                                      throttle_duration_sec=1.0)
            self.dropped += 1
            return
        T = self.pose[1]
        try:  # build every message first: publish all of the frame or none of it
            out = self.frame_msgs(T, t)
        except ValueError as err:
            self.get_logger().warning(f"frame dropped: {err}", throttle_duration_sec=1.0)
            self.dropped += 1
            return
        for pub, msg in out:
            pub.publish(msg)
        self.frames += 1

    def frame_msgs(self, T: np.ndarray, t: float) -> list:
        """(publisher, message) pairs of one frame at camera pose T (4x4 in world), time t."""
        f = self.scene.observe(T, t)
        view = self.scene.epipolar(T, t, f)
        e = np.array([view.epipoles.e1, view.epipoles.e2])
        cam = self.scene.camera
        target = self.scene.target_pose(t)
        self.visible = int(f.visible.sum())
        out = [
            (self.pub_features, self.features_msg(f, t)),
            (self.pub_epipoles, convert.to_features(e, topics.CAMERA_FRAME, t)),
            (self.pub_f, convert.to_multiarray(view.F, ["rows", "cols"])),
            (self.pub_info, convert.to_camera_info(cam.K, cam.imagesize, topics.CAMERA_FRAME, t)),
            (self.pub_target, convert.to_pose_stamped(target, topics.WORLD_FRAME, t)),
            (self.tf.pub, to_tf_cdr([(topics.WORLD_FRAME, topics.TARGET_FRAME, target)], t)),
            (self.pub_points, to_point_cloud(self.scene.camera_points(T, t), topics.CAMERA_FRAME,
                                             t)),
        ]
        if self.image_period and t - self.last_image >= self.image_period - 1e-9:
            self.last_image = t
            out.append((self.pub_image, self.image_msg(self.scene.render(T, t), t)))
            d, frame = self.scene.desired_features(), topics.CAMERA_FRAME
            out += [
                (self.pub_markers, to_image_marker(f.uv, f.visible, "features", CURRENT, frame, t)),
                (self.pub_markers, to_image_marker(d.uv, d.visible, "desired", DESIRED, frame, t)),
            ]
        return out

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

    def image_msg(self, img: np.ndarray, t: float) -> Image:
        msg = Image(height=img.shape[0], width=img.shape[1], encoding="mono8", step=img.shape[1])
        msg.header.frame_id, msg.header.stamp = topics.CAMERA_FRAME, convert.to_stamp(t)
        msg.data = img.tobytes()
        return msg


def main(args: list[str] | None = None) -> None:
    spin_node(CameraNode, args)
