"""``annvs-camera``: the eye-in-hand camera of the loop, a thin ROS 2 shell over ``scene.Scene``.

Subscribes ``/camera/pose``; at ``rate`` Hz (node clock, sim time by default) publishes, for the
latest pose and stamped with its time (the image is taken where and when the camera was), the
features, F, the epipoles, CameraInfo and the target pose, the image at ``image_rate``, and the
desired features once (latched). A missing, stale (older than ``pose_timeout``) or malformed pose
gives no output for that frame and a rate-limited warning.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Float64MultiArray

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.features import Features
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.runtime import (
    ParameterError,
    declare_schema,
    default_to_sim_time,
    on_live_change,
    spin_node,
)
from annvs_vision.camera import CentralCamera
from annvs_vision.params import SCHEMA
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion, box_points


class CameraNode(Node):
    def __init__(self):
        super().__init__("annvs_camera")
        default_to_sim_time(self)
        v = self.values = declare_schema(self, SCHEMA)
        rate, image_rate = v["rate"], v["image_rate"]
        self.image_period = 1.0 / image_rate if image_rate > 0 else 0.0
        self.pose_timeout = v["pose_timeout"]
        try:
            camera = CentralCamera(v["f"], v["rho"], tuple(v["imagesize"]), tuple(v["pp"]))
            self.scene = Scene(camera, self.motion(pose_from_xyz_rpy(v["target_pose"]), 0.0),
                               box_points(v["target_size"], v["target_twist"]),
                               pose_from_xyz_rpy(v["desired_pose"]), v["noise_sigma"],
                               v["focal_scale"], tuple(v["pp_offset"]), v["feature_source"],
                               v["fundamental_source"], v["dot_radius"], v["draw_edges"],
                               seed=v["seed"])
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
        on_live_change(self, SCHEMA, self.apply)

    def motion(self, pose0: np.ndarray, t0: float) -> TargetMotion:
        """The target motion of the parameters, from ``pose0`` at time ``t0``."""
        v = self.values
        return TargetMotion(pose0, v["target_motion"], v["target_speed"], v["target_direction"],
                            v["target_radius"], t0)

    def apply(self, changes: dict) -> None:
        """Live parameters: noise, pose timeout, and the target motion, which goes on from
        where the target is now (ValueError refuses them)."""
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
        return convert.to_features(f, topics.CAMERA_FRAME, t)

    def tick(self) -> None:
        t = self.now()
        if self.pose is None or t - self.pose[0] > self.pose_timeout:
            age = "none received" if self.pose is None else f"{t - self.pose[0]:.3f} s old"
            self.get_logger().warning(f"no usable camera pose ({age}): no features",
                                      throttle_duration_sec=1.0)
            return
        t_pose, T = self.pose  # the frame is taken where and when the camera was: at t_pose
        try:  # build every message first: publish all of the frame or none of it
            out = self.frame_msgs(T, t_pose)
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
            (self.pub_epipoles, convert.to_polygon(e, topics.CAMERA_FRAME, t)),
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
