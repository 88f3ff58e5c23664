"""The camera's world: camera, target and its motion, desired view, noise, calibration.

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

import numpy as np

from annvs_msgs_py import defaults
from annvs_msgs_py.features import Features
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import epipolar, render
from annvs_vision.camera import CentralCamera
from annvs_vision.epipolar import EpipolarView
from annvs_vision.lens import Lens
from annvs_vision.target import TargetMotion
from annvs_vision.targets import Dots, Target

DESIRED_POSE = pose_from_xyz_rpy(defaults.DESIRED_POSE)
FEATURE_SOURCES = ("projected", "detected", "image")
"""projected: the points' projection; detected: the camera's own images, detected by
the target's detector (what ``annvs-features`` runs); image: the camera publishes images
for ``annvs-features`` and no features (a Scene observes as for detected)."""
FUNDAMENTAL_SOURCES = ("analytic", "estimated")


class Scene:
    """Camera, ``target`` (``targets.Dots`` or a ``fiducials.FiducialTarget``; a 3xN array:
    ``Dots`` on those points, of ``dot_radius`` m, the box edges drawn with ``draw_edges``),
    ``motion`` (target pose in world over time), desired camera pose in the target frame
    (4x4), pixel noise ``noise_sigma`` (px, Gaussian, on visible current features),
    miscalibration, and how features and F are made: ``feature_source`` projected | detected
    (render, then detect), ``fundamental_source`` analytic (from the true poses and true
    intrinsics, paper Sec. 2.2) | estimated (OpenCV 8-point from the current and desired
    features, as the paper's EGT does). ``gate`` (px):
    how far a dot may move between two images. The image: the target's (its discs or tags in
    true perspective, ``target.render``) through the ``lens`` (the true camera's, published with
    its CameraInfo), ``blur`` (px) and ``image_noise`` (grey levels, σ); the target is hidden
    from every view in the times ``occlusion`` (t0, t1 s: nothing in the image, no point
    visible)."""

    def __init__(
        self,
        camera: CentralCamera | None = None,
        motion: TargetMotion | None = None,
        target: Target | np.ndarray | None = None,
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
        lens: Lens = render.NO_LENS,
        blur: float = 0.0,
        image_noise: float = 0.0,
        occlusion: tuple[float, float] = (0.0, 0.0),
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
        if not isinstance(target, Target):
            target = Dots(radius=dot_radius, edges=draw_edges) if target is None else Dots(
                np.asarray(target, dtype=float), dot_radius, draw_edges)
        self.target = target
        self.points = target.points()
        self.desired_pose = np.asarray(desired_pose, dtype=float)
        self.noise_sigma = float(noise_sigma)
        self.feature_source = feature_source
        self.fundamental_source = fundamental_source
        self.gate = float(gate)
        self.min_disparity = float(min_disparity)
        self.rng = np.random.default_rng(seed)
        self.lens, self.blur, self.image_noise = lens, float(blur), float(image_noise)
        if not (np.isfinite(self.blur) and self.blur >= 0 and np.isfinite(self.image_noise)
                and self.image_noise >= 0):
            raise ValueError(f"blur {blur} px and image_noise {image_noise} must be >= 0")
        self.occlusion = (float(occlusion[0]), float(occlusion[1]))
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
        self.detector = None  # the image's, for the sources that detect
        if feature_source != "projected":  # (its set-up, ~60 ms, is not every episode's)
            w, h = self.true_camera.imagesize
            self._image = np.zeros((h, w), np.uint8)
            self.detector = target.detector(self.camera.K, lens, self.camera.imagesize,
                                            self._desired.uv, self.gate)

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

    def occluded(self, t: float) -> bool:
        """Whether the target is hidden at time t (s)."""
        return self.occlusion[0] <= t < self.occlusion[1]

    def render(
        self, camera_pose: np.ndarray, t: float, out: np.ndarray | None = None
    ) -> np.ndarray:
        """mono8 image of the target seen by the true camera at ``camera_pose`` (4x4 in world),
        time t (s): its discs or tags, the lens, blur and noise; ``out``: an image buffer to draw
        into."""
        K, size = self.true_camera.K, self.true_camera.imagesize
        if self.occluded(t):
            img = np.zeros(size[::-1], np.uint8) if out is None else out
            img.fill(0)
        else:
            T = np.linalg.inv(camera_pose) @ self.target_pose(t)
            img = self.target.render(K, size, T, self.lens, out)
        return render.degrade(img, self.blur, self.image_noise, self.rng)

    def observe(
        self, camera_pose: np.ndarray, t: float, rng: np.random.Generator | None = None
    ) -> Features:
        """Current features at ``camera_pose`` (4x4 in world), time t (s): projected, or
        detected in the rendered image (the target's detector: ideal pixels of the assumed
        camera, the depth by its PnP); plus pixel noise on the visible points. A point not
        found, or hidden, is not visible (its uv and depth are then the projection's)."""
        f = self.project(camera_pose, t)
        uv, depth, visible = f.uv, f.depth, f.visible & (not self.occluded(t))
        if self.feature_source != "projected":
            d = self.detector.detect(self.render(camera_pose, t, self._image))
            visible = d.visible
            uv = np.where(visible, d.uv, f.uv)
            depth = np.where(visible, d.depth, f.depth)
        if self.noise_sigma > 0:
            rng = rng or self.rng
            uv = uv + np.where(visible, rng.normal(0.0, self.noise_sigma, uv.shape), 0.0)
        return Features(uv, depth, visible)

    def epipolar(
        self, camera_pose: np.ndarray, t: float, features: Features | None = None
    ) -> EpipolarView:
        """F and epipoles between the current view (1) and the desired view (2) at time t.
        ``estimated`` uses ``features`` (default: ``observe``); it is degenerate unless all points
        are visible and one moved at least ``min_disparity`` px from its desired position."""
        if self.fundamental_source == "estimated":
            f = features or self.observe(camera_pose, t)
            return epipolar.estimated_view(f.uv, f.visible, self._desired.uv,
                                           self.min_disparity)
        R, tr = epipolar.relative_pose(camera_pose, self.desired_camera_pose(t))
        K = self.true_camera.K
        F, degenerate = epipolar.fundamental_matrix(K, K, R, tr)
        return EpipolarView(F, epipolar.epipoles(F), degenerate)
