"""The ``annvs-camera`` node's parameters (ROS-free schema, ``annvs_msgs_py.params``)."""

from __future__ import annotations

from annvs_msgs_py import defaults
from annvs_msgs_py.params import Param
from annvs_vision.scene import FEATURE_SOURCES, FUNDAMENTAL_SOURCES
from annvs_vision.target import MOTIONS

_POSITIVE = "value > 0"


def _n(n: int):
    return lambda v: len(v) == n


def _positive(v) -> bool:
    return v > 0 if not isinstance(v, list) else min(v) > 0


SCHEMA: list[Param] = [
    Param("rate", defaults.FRAME_RATE, "feature rate (Hz, node clock)", 0.0, 1000.0, _positive,
          "0 < value <= 1000"),
    Param("image_rate", 10.0, "image rate (Hz), 0 = off", 0.0, 30.0),
    Param("pose_timeout", 0.1, "a camera pose older than this (s) gives no features", 0.0, 10.0,
          _positive, "0 < value <= 10", live=True),
    Param("f", defaults.FOCAL_LENGTH, "focal length (m)", 0.0, None, _positive, _POSITIVE),
    Param("rho", defaults.PIXEL_SIZE, "pixel size (m)", 0.0, None, _positive, _POSITIVE),
    Param("imagesize", list(defaults.IMAGE_SIZE), "image width, height (px)", 1, 100_000,
          _n(2), "2 integers in 1..100000"),
    Param("pp", list(defaults.PRINCIPAL_POINT), "principal point u0, v0 (px)", check=_n(2),
          expect="2 finite values"),
    Param("target_size", list(defaults.BOX_SIZE), "box size x, y, z (m)", 0.0, None,
          lambda v: len(v) == 3 and _positive(v), "3 values > 0"),
    Param("target_twist", 0.0, "rotation of the box's +z face about z (rad); must be != 0 for "
          "fundamental_source estimated"),
    Param("target_pose", list(defaults.TARGET_POSE), "target in world at t = 0: x y z (m) "
          "roll pitch yaw (rad)", check=_n(6), expect="6 finite values"),
    Param("target_motion", "static", "target motion; a live change starts from the target's "
          "pose at that time", choices=MOTIONS, live=True),
    Param("target_speed", 0.0, "target speed (m/s)", -10.0, 10.0, live=True),
    Param("target_direction", [1.0, 0.0, 0.0], "linear motion direction (world)",
          check=lambda v: len(v) == 3 and any(v), expect="a non-zero 3-vector", live=True),
    Param("target_radius", 0.1, "circular motion radius (m)", 0.0, 100.0, _positive,
          "0 < value <= 100", live=True),
    Param("desired_pose", list(defaults.DESIRED_POSE), "desired camera pose in the target "
          "frame: x y z (m) roll pitch yaw (rad)", check=_n(6), expect="6 finite values"),
    Param("noise_sigma", 0.0, "Gaussian pixel noise (px)", 0.0, 100.0, live=True),
    Param("focal_scale", 1.0, "true focal length / assumed (CameraInfo has the assumed one)",
          0.0, 10.0, _positive, "0 < value <= 10"),
    Param("pp_offset", [0.0, 0.0], "true principal point - assumed (px)", check=_n(2),
          expect="2 finite values"),
    Param("feature_source", "projected", "projected, or detected (render, then detect, every "
          "frame)", choices=FEATURE_SOURCES),
    Param("fundamental_source", "analytic", "analytic (true poses) or estimated (OpenCV "
          "8-point)", choices=FUNDAMENTAL_SOURCES),
    Param("dot_radius", 0.005, "rendered dot radius (m)", 0.0, None, _positive, _POSITIVE),
    Param("draw_edges", False, "draw the box edges in the image"),
    Param("seed", 0, "noise seed", 0, None),
]
