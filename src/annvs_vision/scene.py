"""The camera's world: camera, 8-point target and its motion, desired view, noise, calibration.

One ``Scene`` does per frame what the ``annvs-camera`` node publishes, without ROS:
``observe`` (current features), ``desired_features``, ``epipolar`` (F and epipoles between the
current and the desired view), ``render`` (the image).

Cameras: ``camera`` is the nominal camera, the one a controller assumes (published as
CameraInfo). The image is made by ``true_camera = camera.miscalibrated(focal_scale, pp_offset)``,
so a controller can be tested on a camera it does not know exactly. The desired features are
what the true camera sees at the desired pose (taught by showing), noise-free.

Default desired pose (``annvs_msgs_py.defaults.DESIRED_POSE``, camera in the target frame):
0.5 m along the target's -z axis, optical axis along the target's +z through the box centre,
image x along target x: the box faces are 0.45 m and 0.55 m away, all 8 points within 180 px of
the image centre.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from annvs_msgs_py import defaults
from annvs_msgs_py.features import Features
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import epipolar, render
from annvs_vision.camera import CentralCamera
from annvs_vision.target import TargetMotion, box_points

DESIRED_POSE = pose_from_xyz_rpy(defaults.DESIRED_POSE)
FEATURE_SOURCES = ("projected", "detected")
FUNDAMENTAL_SOURCES = ("analytic", "estimated")


class EpipolarView(NamedTuple):
    """F (3x3, p_desired^T F p_current = 0, unit norm or zero), its epipoles (e1 in the current
    image, e2 in the desired image) and whether F is degenerate (then zero, epipoles zero)."""

    F: np.ndarray
    epipoles: epipolar.Epipoles
    degenerate: bool


class Scene:
    """Camera, target (3xN ``points`` in the target frame, m), ``motion`` (target pose in world
    over time), desired camera pose in the target frame (4x4), pixel noise ``noise_sigma`` (px,
    Gaussian, on visible current features), miscalibration, and how features and F are made:
    ``feature_source`` projected | detected (render, then detect), ``fundamental_source``
    analytic (from the true poses and true intrinsics, paper Sec. 2.2) | estimated (OpenCV
    8-point from the current and desired features, as the paper's EGT does). ``gate`` (px):
    how far a detected blob may be from the projection it is matched to."""

    def __init__(
        self,
        camera: CentralCamera | None = None,
        motion: TargetMotion | None = None,
        points: np.ndarray | None = None,
        desired_pose: np.ndarray = DESIRED_POSE,
        noise_sigma: float = 0.0,
        focal_scale: float = 1.0,
        pp_offset: tuple[float, float] = (0.0, 0.0),
        feature_source: str = "projected",
        fundamental_source: str = "analytic",
        dot_radius: float = 0.005,
        draw_edges: bool = False,
        gate: float = 20.0,
        min_disparity: float = 1.0,
        seed: int | None = None,
    ):
        if feature_source not in FEATURE_SOURCES:
            raise ValueError(f"feature_source {feature_source!r} not one of {FEATURE_SOURCES}")
        if fundamental_source not in FUNDAMENTAL_SOURCES:
            raise ValueError(
                f"fundamental_source {fundamental_source!r} not one of {FUNDAMENTAL_SOURCES}")
        if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
            raise ValueError(f"noise_sigma {noise_sigma} must be >= 0")
        self.camera = camera or CentralCamera()
        self.true_camera = self.camera.miscalibrated(focal_scale, pp_offset)
        self.motion = motion or TargetMotion(np.eye(4))
        self.points = box_points() if points is None else np.asarray(points, dtype=float)
        self.desired_pose = np.asarray(desired_pose, dtype=float)
        self.noise_sigma = float(noise_sigma)
        self.feature_source = feature_source
        self.fundamental_source = fundamental_source
        self.dot_radius = float(dot_radius)
        self.edges = render.BOX_EDGES if draw_edges else None
        self.gate = float(gate)
        self.min_disparity = float(min_disparity)
        self.rng = np.random.default_rng(seed)
        w, h = self.true_camera.imagesize
        self._buffers = (np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8))  # detection
        if (fundamental_source == "estimated" and self.points.shape[1] == 8
                and epipolar.quadric_family_dim(self.points) > 2):
            raise ValueError(
                "fundamental_source 'estimated': the 8 target points lie on a family of quadrics "
                "(an untwisted box), the 8-point estimate is undetermined from every view; "
                "twist the target (parameter target_twist, box_points(twist=...))")
        self._desired = Features(*self.true_camera.project_point(self.points, self.desired_pose))
        if not np.all(self._desired.visible):
            raise ValueError(
                f"desired_pose: target points {np.flatnonzero(~self._desired.visible).tolist()} "
                "are not visible from it")

    def target_pose(self, t: float) -> np.ndarray:
        """4x4 target pose in world at time t (s)."""
        return self.motion.pose(t)

    def world_points(self, t: float) -> np.ndarray:
        """3xN target points in world at time t (m)."""
        T = self.motion.pose(t)
        return T[:3, :3] @ self.points + T[:3, 3:]

    def camera_points(self, camera_pose: np.ndarray, t: float) -> np.ndarray:
        """3xN target points in the camera frame at ``camera_pose`` (4x4 in world), time t (m)."""
        R, p = camera_pose[:3, :3], camera_pose[:3, 3:]
        return R.T @ (self.world_points(t) - p)

    def desired_camera_pose(self, t: float) -> np.ndarray:
        """4x4 desired camera pose in world at time t (it moves with the target)."""
        return self.motion.pose(t) @ self.desired_pose

    def desired_features(self) -> Features:
        """What the true camera sees from the desired pose (noise-free, time-invariant)."""
        return self._desired

    def project(self, camera_pose: np.ndarray, t: float) -> Features:
        """Noise-free projection by the true camera at ``camera_pose`` (4x4 in world)."""
        return Features(*self.true_camera.project_point(self.world_points(t), camera_pose))

    def render(
        self, camera_pose: np.ndarray, t: float, out: np.ndarray | None = None
    ) -> np.ndarray:
        """mono8 image of the target seen by the true camera (dots scale with depth); ``out``:
        an image buffer to draw into."""
        uv, depth, visible = self.project(camera_pose, t)
        radius = render.dot_radius_px(depth, self.true_camera.K[0, 0], self.dot_radius)
        return render.render(uv, visible, self.true_camera.imagesize, radius, self.edges, out)

    def observe(
        self, camera_pose: np.ndarray, t: float, rng: np.random.Generator | None = None
    ) -> Features:
        """Current features at ``camera_pose`` (4x4 in world), time t (s): projected, or
        detected in the rendered image (matched to the projection); plus pixel noise on the
        visible points. Depth is the true depth; a point not found is not visible."""
        f = self.project(camera_pose, t)
        uv, visible = f.uv, f.visible
        if self.feature_source == "detected":
            image, mask = self._buffers
            self.render(camera_pose, t, image)
            uv_found, found = render.detect(image, f.uv, self.gate, mask)
            visible = visible & found
            uv = np.where(visible, uv_found, f.uv)
        if self.noise_sigma > 0:
            rng = rng or self.rng
            uv = uv + np.where(visible, rng.normal(0.0, self.noise_sigma, uv.shape), 0.0)
        return Features(uv, f.depth, visible)

    def epipolar(
        self, camera_pose: np.ndarray, t: float, features: Features | None = None
    ) -> EpipolarView:
        """F and epipoles between the current view (1) and the desired view (2) at time t.
        ``estimated`` uses ``features`` (default: ``observe``); it is degenerate unless all points
        are visible and one moved at least ``min_disparity`` px from its desired position."""
        if self.fundamental_source == "analytic":
            R, tr = epipolar.relative_pose(camera_pose, self.desired_camera_pose(t))
            K = self.true_camera.K
            F, degenerate = epipolar.fundamental_matrix(K, K, R, tr)
        else:
            f = features or self.observe(camera_pose, t)
            moved = np.max(np.abs(f.uv - self._desired.uv), initial=0.0) >= self.min_disparity
            if np.all(f.visible) and moved:
                F, degenerate = epipolar.estimate_fundamental(f.uv, self._desired.uv)
            else:
                F, degenerate = np.zeros((3, 3)), True
        return EpipolarView(F, epipolar.epipoles(F), degenerate)
