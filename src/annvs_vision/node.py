"""``annvs-camera``: the eye-in-hand camera of the loop, a thin ROS 2 shell over ``scene.Scene``.

Subscribes ``/camera/pose``; at ``rate`` Hz (node clock, sim time by default) publishes the
features, F, the epipoles, CameraInfo and the target pose, the image at ``image_rate``, and the
desired features once (latched). A missing, stale (older than ``pose_timeout``) or malformed pose
gives no output for that frame and a rate-limited warning.
"""

from __future__ import annotations

import math
from functools import partial

import cv2
import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float64MultiArray

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.runtime import (
    ParameterError,
    between,
    declare,
    default_to_sim_time,
    spin_node,
)
from annvs_vision.camera import CentralCamera
from annvs_vision.scene import FEATURE_SOURCES, FUNDAMENTAL_SOURCES, Features, Scene
from annvs_vision.target import BOX_SIZE, MOTIONS, TargetMotion, box_points, pose_from_xyz_rpy

TARGET_POSE = [1.1, -0.15, 0.6, -math.pi / 2, 0.0, -math.pi / 2]
DESIRED_POSE = [0.0, 0.0, -0.5, 0.0, 0.0, 0.0]


_POSE = "6 values [x, y, z, roll, pitch, yaw], |xyz| <= 10 m, |rpy| <= 2 pi"


def _bounded(n: int, bound: float):
    """Check: n finite values, each within ±bound."""
    return lambda v: len(v) == n and all(math.isfinite(x) and abs(x) <= bound for x in v)


def _pose(v) -> bool:
    return len(v) == 6 and _bounded(3, 10.0)(v[:3]) and _bounded(3, 2 * math.pi)(v[3:])


class CameraNode(Node):
    def __init__(self):
        super().__init__("annvs_camera")
        default_to_sim_time(self)
        d = partial(declare, self)
        rate = d("rate", 50.0, "feature rate (Hz, node clock), 1..1000", *between(1.0, 1000.0))
        image_rate = d("image_rate", 10.0, "image rate (Hz), 0..30, 0 = off",
                       *between(0.0, 30.0))
        self.image_period = 1.0 / image_rate if image_rate > 0 else 0.0
        self.pose_timeout = d("pose_timeout", 0.1, "camera pose older than this is stale (s), "
                              "0.001..10", *between(0.001, 10.0))
        f = d("f", 8e-3, "focal length (m), 1e-4..1", *between(1e-4, 1.0))
        rho = d("rho", 10e-6, "pixel size (m), 1e-7..1e-3", *between(1e-7, 1e-3))
        size = d("imagesize", [1000, 1000], "image width, height (px), each 1..10000",
                 lambda v: len(v) == 2 and all(1 <= x <= 10_000 for x in v),
                 "2 integers in 1..10000")
        pp = d("pp", [500.0, 500.0], "principal point u0, v0 (px), each within 1e5",
               _bounded(2, 1e5), "2 values, |value| <= 1e5")
        box = d("target_size", list(BOX_SIZE), "box size x, y, z (m), each 0.001..10",
                lambda v: len(v) == 3 and all(1e-3 <= x <= 10.0 for x in v),
                "3 values in 0.001..10")
        twist = d("target_twist", 0.0, "rotation of the box's +z face about z (rad), -pi..pi",
                  *between(-math.pi, math.pi))
        T0 = d("target_pose", TARGET_POSE, "target in world at t=0: x y z (m, each within 10) "
               "roll pitch yaw (rad, each within 2 pi)", _pose, _POSE)
        kind = d("target_motion", "static", "static | linear | circular",
                 lambda v: v in MOTIONS, " | ".join(MOTIONS))
        speed = d("target_speed", 0.0, "target speed (m/s), -10..10", *between(-10.0, 10.0))
        direction = d("target_direction", [1.0, 0.0, 0.0],
                      "linear motion direction (world), each -1..1, not all 0",
                      lambda v: _bounded(3, 1.0)(v) and any(v), "non-zero 3-vector in [-1, 1]")
        radius = d("target_radius", 0.1, "circular motion radius (m), 0.001..10",
                   *between(1e-3, 10.0))
        desired = d("desired_pose", DESIRED_POSE, "desired camera pose in the target frame: "
                    "x y z (m, each within 10) roll pitch yaw (rad, each within 2 pi)",
                    _pose, _POSE)
        sigma = d("noise_sigma", 0.0, "pixel noise std (px), 0..100", *between(0.0, 100.0))
        scale = d("focal_scale", 1.0, "true focal length / assumed, 0.5..2",
                  *between(0.5, 2.0))
        offset = d("pp_offset", [0.0, 0.0], "true principal point - assumed (px), each within "
                   "1000", _bounded(2, 1000.0), "2 values, |value| <= 1000")
        source = d("feature_source", "projected", "projected | detected",
                   lambda v: v in FEATURE_SOURCES, " | ".join(FEATURE_SOURCES))
        fsource = d("fundamental_source", "analytic", "analytic | estimated",
                    lambda v: v in FUNDAMENTAL_SOURCES, " | ".join(FUNDAMENTAL_SOURCES))
        dot = d("dot_radius", 0.005, "rendered dot radius (m), 1e-4..0.1", *between(1e-4, 0.1))
        edges = d("draw_edges", False, "draw the box edges in the image")
        seed = d("seed", 0, "noise seed, 0..2^31-1", lambda v: 0 <= v < 2**31, "0..2147483647")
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
            return
        T = self.pose[1]
        try:  # build every message first: publish all of the frame or none of it
            out = self.frame_msgs(T, t)
        except ValueError as err:
            self.get_logger().warning(f"frame dropped: {err}", throttle_duration_sec=1.0)
            return
        for pub, msg in out:
            pub.publish(msg)

    def frame_msgs(self, T: np.ndarray, t: float) -> list:
        """(publisher, message) pairs of one frame at camera pose T (4x4 in world), time t."""
        f = self.scene.observe(T, t)
        view = self.scene.epipolar(T, t, f)
        e = np.array([view.epipoles.e1, view.epipoles.e2])
        cam = self.scene.camera
        out = [
            (self.pub_features, self.features_msg(f, t)),
            (self.pub_epipoles, convert.to_features(e, topics.CAMERA_FRAME, t)),
            (self.pub_f, convert.to_multiarray(view.F, ["rows", "cols"])),
            (self.pub_info, convert.to_camera_info(cam.K, cam.imagesize, topics.CAMERA_FRAME, t)),
            (self.pub_target, convert.to_pose_stamped(
                self.scene.target_pose(t), topics.WORLD_FRAME, t)),
        ]
        if self.image_period and t - self.last_image >= self.image_period - 1e-9:
            self.last_image = t
            out.append((self.pub_image, self.image_msg(self.scene.render(T, t), t)))
        return out

    def image_msg(self, img: np.ndarray, t: float) -> Image:
        msg = Image(height=img.shape[0], width=img.shape[1], encoding="mono8", step=img.shape[1])
        msg.header.frame_id, msg.header.stamp = topics.CAMERA_FRAME, convert.to_stamp(t)
        msg.data = img.tobytes()
        return msg


def main(args: list[str] | None = None) -> None:
    spin_node(CameraNode, args)
