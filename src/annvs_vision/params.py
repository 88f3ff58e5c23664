"""The ``annvs-camera`` node's parameters (ROS-free schema, ``annvs_msgs_py.params``)."""

from __future__ import annotations

import math

from annvs_msgs_py import defaults
from annvs_msgs_py.convert import DISTORTION_MODELS
from annvs_msgs_py.params import Param
from annvs_vision.scene import FEATURE_SOURCES, FUNDAMENTAL_SOURCES
from annvs_vision.target import MOTIONS
from annvs_vision.targets import TARGET_NAMES

_POSITIVE = "value > 0"
_POSE = "6 values, |x y z| <= 10 m, |roll pitch yaw| <= 2 pi"


def _n(n: int):
    return lambda v: len(v) == n


def _positive(v) -> bool:
    return v > 0 if not isinstance(v, list) else min(v) > 0


def _pose(v) -> bool:
    return len(v) == 6 and all(abs(x) <= 10 for x in v[:3]) and all(
        abs(x) <= 2 * math.pi for x in v[3:])


SCHEMA: list[Param] = [
    Param("rate", defaults.FRAME_RATE, "feature rate (Hz of the poses' stamps)", 1.0, 1000.0),
    Param("image_rate", 10.0, "image rate (Hz), 0 = off", 0.0, 30.0),
    Param("pose_timeout", 0.1, "a camera pose older than this (s) gives no features", 0.001,
          10.0, live=True),
    Param("f", defaults.FOCAL_LENGTH, "focal length (m)", 1e-4, 1.0),
    Param("rho", defaults.PIXEL_SIZE, "pixel size (m)", 1e-7, 1e-3),
    Param("imagesize", list(defaults.IMAGE_SIZE), "image width, height (px)", 1, 10_000,
          _n(2), "2 integers in 1..10000"),
    Param("pp", list(defaults.PRINCIPAL_POINT), "principal point u0, v0 (px)", -1e5, 1e5,
          _n(2), "2 values, |value| <= 1e5"),
    Param("target", "box", "what the camera sees: box (white discs on the box's vertices: "
          "target_size, target_twist, dot_radius), a shipped fiducial target (apriltag, aruco, "
          "apriltag_one) or a target .yaml file (config/targets/apriltag.yaml)",
          check=lambda v: v in TARGET_NAMES or v.endswith((".yaml", ".yml")),
          expect=f"one of {', '.join(TARGET_NAMES)} or a .yaml file"),
    Param("target_size", list(defaults.BOX_SIZE), "box size x, y, z (m)", 1e-3, 10.0, _n(3),
          "3 values in 0.001..10"),
    Param("target_twist", 0.0, "rotation of the box's +z face about z (rad); must be != 0 for "
          "fundamental_source estimated", -math.pi, math.pi),
    Param("target_pose", list(defaults.TARGET_POSE), "target in world at t = 0: x y z (m) "
          "roll pitch yaw (rad)", check=_pose, expect=_POSE),
    Param("target_motion", "static", "target motion; a live change starts from the target's "
          "pose at that time", choices=MOTIONS, live=True),
    Param("target_speed", 0.0, "target speed (m/s)", -10.0, 10.0, live=True),
    Param("target_direction", [1.0, 0.0, 0.0], "linear motion direction (world)", -1.0, 1.0,
          check=lambda v: len(v) == 3 and any(v), expect="a non-zero 3-vector in [-1, 1]",
          live=True),
    Param("target_radius", 0.1, "circular motion radius (m)", 1e-3, 10.0, live=True),
    Param("desired_pose", list(defaults.DESIRED_POSE), "desired camera pose in the target "
          "frame: x y z (m) roll pitch yaw (rad)", check=_pose, expect=_POSE),
    Param("noise_sigma", 0.0, "Gaussian pixel noise (px)", 0.0, 100.0, live=True),
    Param("focal_scale", 1.0, "true focal length / assumed (CameraInfo has the assumed one)",
          0.5, 2.0),
    Param("pp_offset", [0.0, 0.0], "true principal point - assumed (px)", -1000.0, 1000.0,
          _n(2), "2 values, |value| <= 1000"),
    Param("feature_source", "projected", "projected; detected (render, then detect, every "
          "frame); or image (images at rate for annvs-features, no features)",
          choices=FEATURE_SOURCES),
    Param("fundamental_source", "analytic", "analytic (true poses) or estimated (OpenCV "
          "8-point)", choices=FUNDAMENTAL_SOURCES),
    Param("dot_radius", 0.005, "radius of the target's printed discs (m)", 1e-4, 0.1),
    Param("draw_edges", False, "draw the box edges in the image"),
    Param("distortion_model", "plumb_bob", "the lens's model (CameraInfo's)",
          choices=tuple(DISTORTION_MODELS)),
    Param("distortion", [], "the lens's coefficients (k1 k2 p1 p2 k3 [k4 k5 k6]; [] = none); the "
          "image is distorted, CameraInfo says it", -10.0, 10.0, of=float),
    Param("blur", 0.0, "Gaussian blur of the image (px, sigma)", 0.0, 10.0),
    Param("image_noise", 0.0, "Gaussian noise of the image (grey levels, sigma)", 0.0, 100.0),
    Param("occlusion", [0.0, 0.0], "from, to (s of the camera's clock): the target is hidden "
          "(nothing in the image, no point visible)", 0.0, 1e6,
          check=lambda v: len(v) == 2 and v[0] <= v[1], expect="2 times, from <= to",
          live=True),
    Param("seed", 0, "noise seed", 0, 2**31 - 1),
]
