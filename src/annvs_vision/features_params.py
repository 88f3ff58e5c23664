"""The ``annvs-features`` node's parameters (ROS-free schema, ``annvs_msgs_py.params``): the
target's geometry and desired pose are the camera's own parameters (the same names, ranges and
defaults), the rest says how the image comes and how the dots are followed."""

from __future__ import annotations

from annvs_msgs_py.params import Param
from annvs_vision.params import SCHEMA as CAMERA_SCHEMA

_CAMERA = {p.name: p for p in CAMERA_SCHEMA}

SCHEMA: list[Param] = [
    *(_CAMERA[name] for name in ("target", "target_size", "target_twist", "dot_radius",
                                 "desired_pose")),
    Param("transport", "raw", "raw: sensor_msgs/Image (mono8, rgb8, bgr8) on image; compressed: "
          "sensor_msgs/CompressedImage on image/compressed", choices=("raw", "compressed")),
    Param("rectified", False, "false: a raw image, undistorted with CameraInfo's K and D; true: "
          "a rectified one, its pixels follow CameraInfo's P and R"),
    Param("desired_image", "", "an image file of the desired view (raw or rectified as the "
          "stream): its dots are the desired features; '' = from desired_pose"),
    Param("gate", 20.0, "how far a dot may move between two images beyond its last motion (px)",
          1.0, 1000.0),
    Param("tolerance", 5.0, "the largest reprojection error of an identification of the dots (px;"
          " a focal length 4 % off leaves 3, a wrong labelling tens)", 0.01, 100.0),
]
