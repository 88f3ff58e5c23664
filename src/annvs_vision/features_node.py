"""``annvs-features``: features from any camera's images, a thin ROS 2 shell over
``image_features.ImageFeatures``.

Subscribes ``camera/image_raw`` (sensor_msgs/Image mono8, rgb8 or bgr8; with ``transport``
compressed, ``camera/image_raw/compressed``, sensor_msgs/CompressedImage) and
``camera/camera_info``; remap them to a camera's own (``--ros-args -r
camera/image_raw:=/my_camera/image_raw``). For every image it publishes, stamped with the
image's stamp, what ``annvs-camera`` publishes from its projection: ``camera/features`` (u, v in
ideal pixels of the CameraInfo's K, the depth by PnP), ``camera/epipoles`` and
``camera/fundamental`` (estimated from the detected and the desired features), and
``camera/features_desired`` (latched) once the camera is known. A frame whose target is lost or
partly seen has those points not visible (the servo holds on that frame, no command comes from
an old detection), and ``/diagnostics`` says why. The image is served on a thread of its own
(``threads.ServedApart``, taken raw: its bytes are read with numpy, not decoded by rclpy); the
CameraInfo is taken raw on each image and checked when more than its stamp changed: one that
cannot be used (``convert.camera_model``), or whose desired image shows no target, is refused
with one line and the last usable one stays; before any, and for an image of another size than
the CameraInfo's, images give no features (one line, throttled).
"""

from __future__ import annotations

import threading
import time

import cv2
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.params import ParameterError
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.viz import Diagnostics
from annvs_rclpy.rosparams import declare_schema, default_to_sim_time
from annvs_rclpy.spin import spin_node
from annvs_rclpy.threads import Polled, PolledClock, ServedApart, locked, take_waiting
from annvs_rclpy.throttle import Throttle
from annvs_vision import image
from annvs_vision.features_params import SCHEMA
from annvs_vision.image_features import ImageFeatures
from annvs_vision.streams import FeatureStreams
from annvs_vision.targets import named

COMPRESSED = "/compressed"  # image_transport's suffix of a compressed stream


class FeaturesNode(Node):
    def __init__(self):
        super().__init__("annvs_features")
        self.clock = PolledClock(self)
        default_to_sim_time(self)
        v = self.values = declare_schema(self, SCHEMA)
        self.throttle = Throttle(self.get_logger())
        try:
            target = named(v["target"], v["target_size"], v["target_twist"], v["dot_radius"])
        except ValueError as err:
            raise ParameterError(f"target parameters: {err}") from err
        self.desired_image = None
        if v["desired_image"]:
            self.desired_image = cv2.imread(v["desired_image"], cv2.IMREAD_GRAYSCALE)
            if self.desired_image is None:
                raise ParameterError(f"parameter 'desired_image': {v['desired_image']!r} is not "
                                     "an image file OpenCV reads")
        self.core = ImageFeatures(target, pose_from_xyz_rpy(v["desired_pose"]), v["gate"],
                                  v["tolerance"], v["rectified"])
        cv2.setNumThreads(1)
        self.lock = threading.RLock()
        self.info = b""  # the last CameraInfo taken, but its stamp
        self.streams = FeatureStreams(self)
        self.info_sub = self.create_subscription(CameraInfo, topics.CAMERA_INFO, lambda _: None,
                                                 qos.LATEST, callback_group=Polled(), raw=True)
        self.frames = self.lost = self.refused = 0  # since the last diagnostics
        self.reason, self.cpu = "", 0.0
        Diagnostics(self, "annvs_features", self.report)
        compressed = v["transport"] == "compressed"
        self.images = ServedApart(self, CompressedImage if compressed else Image,
                                  topics.IMAGE_RAW + COMPRESSED * compressed, self.on_image,
                                  qos.IMAGE_LATEST, self.lock, raw=True)

    def now(self) -> float:
        self.clock.poll()
        return self.get_clock().now().nanoseconds * 1e-9

    def take_camera_info(self) -> None:
        """The CameraInfo messages that came since the last image, checked when more than
        their stamp changed."""
        for raw in take_waiting(self.info_sub):
            content = raw[:4] + raw[12:]
            if content == self.info:
                continue
            self.info = content
            try:
                camera = convert.camera_model(deserialize_message(raw, CameraInfo),
                                              self.values["rectified"])
                core = self.core.with_camera(camera, self.desired_image)
            except (ValueError, RuntimeError) as err:  # the last usable one stays
                self.throttle.warning("camera_info", f"refused camera/camera_info: {err}")
                continue
            self.core = core
            self.streams.publish_desired(core.desired, self.now())

    def on_image(self, raw: bytes) -> None:
        """An image, raw (CDR; on the thread serving it): its frame's messages."""
        t0 = time.thread_time()
        self.clock.poll()  # sim time moves on: the diagnostics' timer
        self.take_camera_info()
        try:
            if self.values["transport"] == "compressed":
                data, fmt, stamp, _ = convert.compressed_image_from_cdr(raw)
                img = image.decompress(data, fmt)
            else:
                pixels, encoding, stamp, _ = convert.image_from_cdr(raw)
                img = image.mono8(pixels, encoding)
            f, detection = self.core.frame(img)
        except ValueError as err:
            self.refused += 1
            self.throttle.warning("image", f"image gives no features: {err}")
            return
        if detection.reason:
            self.lost += 1
            self.reason = detection.reason
            self.throttle.warning("lost", f"target: {detection.reason}")
        for pub, msg in self.streams.messages(f, self.core.epipolar(f), stamp):
            pub.publish(msg)
        self.frames += 1
        self.cpu += time.thread_time() - t0

    @locked
    def report(self):
        """Diagnostics of the last second: frames, those with the target lost or partly seen
        (and the last reason), images refused, the CPU time a frame took."""
        values = {"frames": self.frames, "target_lost": self.lost, "refused": self.refused,
                  "last_reason": self.reason or "-", "camera_info": "usable" if
                  self.core.detector is not None else "none usable",
                  "cpu_ms_per_frame": f"{1e3 * self.cpu / max(self.frames, 1):.2f}"}
        ok = self.frames > 0 and not (self.lost or self.refused)
        message = "ok" if ok else (f"{self.lost} of {self.frames} frames with the target lost "
                                   f"or partly seen, {self.refused} images refused")
        self.frames = self.lost = self.refused = 0
        self.cpu = 0.0
        return DiagnosticStatus.OK if ok else DiagnosticStatus.WARN, message, values

    def destroy_node(self) -> None:
        self.images.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    spin_node(FeaturesNode, args)
