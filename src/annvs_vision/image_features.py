"""Features from a camera's images: what ``annvs-features`` computes, ROS-free.

``ImageFeatures`` takes the camera (``convert.CameraModel``, from its CameraInfo) and each
image (mono8), and gives what the camera node publishes from its own projection: the features
(``camera/features``), the desired ones and the estimated F and epipoles. The features are in
ideal pixels of CameraInfo's K in the camera's optical frame, whatever the image:

- a **raw** image (``rectified`` false) is distorted by the lens of K and D: its dots are found
  in it and undistorted (``lens.undistort``), the pose solved with K;
- a **rectified** image (``rectified`` true, image_proc's ``image_rect``) has no distortion
  left and its pixels follow P (and R, the rectification's rotation): its dots are found with
  P's camera matrix, then their rays turned back by Rᵀ and projected with K.

So a controller that reads K from the same CameraInfo, as ``annvs-controller`` does, and
assumes no distortion has the features' camera exactly. The depth of each point is the
target's PnP pose's (its detector's: ``detection.DotDetector`` for the dots,
``fiducials.TagDetector`` for tags). A point not seen is not visible, with u = v = 0
and depth 1 on the wire (``convert.join_features``: z = -1).
"""

from __future__ import annotations

import numpy as np

from annvs_msgs_py.convert import CameraModel
from annvs_msgs_py.features import Features
from annvs_vision import epipolar
from annvs_vision.camera import in_image
from annvs_vision.detection import Detection
from annvs_vision.lens import Lens, lens
from annvs_vision.targets import Target


class ImageFeatures:
    """The ``target`` (``targets.Dots`` or a ``fiducials.FiducialTarget``) and the desired
    camera pose in the target frame (4x4); ``gate`` and ``tolerance`` as its detector's;
    ``rectified``: the images' kind (module docstring)."""

    def __init__(self, target: Target, desired_pose: np.ndarray, gate: float = 20.0,
                 tolerance: float = 5.0, rectified: bool = False):
        self.target, self.points = target, target.points()
        self.desired_pose = np.asarray(desired_pose, dtype=float)
        self.gate, self.tolerance, self.rectified = gate, tolerance, rectified
        self.camera: CameraModel | None = None
        self.detector = None
        self.desired: Features | None = None
        self.R = np.eye(3)  # rectified frame <- optical frame
        self.K_image = np.eye(3)  # the camera matrix of the image's pixels

    def with_camera(self, camera: CameraModel, desired_image: np.ndarray | None = None
                    ) -> ImageFeatures:
        """A copy of these features for a (checked) camera: the desired features are its
        projection of the points at ``desired_pose`` (ValueError naming it when one falls
        outside this camera's image: the servo could never reach it), or the points seen in
        ``desired_image`` (mono8, the camera's size; ValueError when not all are seen)."""
        out = ImageFeatures(self.target, self.desired_pose, self.gate, self.tolerance,
                            self.rectified)
        if self.rectified:
            out.K_image, out.R, D = camera.P[:, :3], camera.R, Lens()
        else:
            out.K_image, out.R = camera.K, np.eye(3)
            D = lens(camera.distortion_model, camera.D)
        T = np.linalg.inv(self.desired_pose)  # the target in the desired camera's frame
        Pc = T[:3, :3] @ self.points + T[:3, 3:]
        out.camera = camera
        out.desired = Features((camera.K @ Pc)[:2] / Pc[2], Pc[2], np.ones(Pc.shape[1], bool))
        outside = ~(in_image(out.desired.uv, camera.imagesize) & (Pc[2] > 0))
        if desired_image is None and outside.any():
            w, h = camera.imagesize
            raise ValueError(f"desired_pose: target points {np.flatnonzero(outside).tolist()} "
                             f"outside the camera's {w}x{h} image")
        P_image = out.R @ Pc
        out.detector = self.target.detector(out.K_image, D, camera.imagesize,
                                            (out.K_image @ P_image)[:2] / P_image[2],
                                            self.gate, self.tolerance)
        if desired_image is not None:
            features, detection = out.frame(desired_image)
            out.detector.reset()
            if not features.visible.all():
                raise ValueError(f"desired image: {detection.reason}")
            out.desired = features
        return out

    def frame(self, image: np.ndarray) -> tuple[Features, Detection]:
        """The features of one mono8 image and the detection they come from (ValueError for an
        image of another size than the camera's)."""
        if self.detector is None:
            raise ValueError("no usable camera/camera_info yet")
        w, h = self.camera.imagesize
        if image.shape[:2] != (h, w):
            raise ValueError(f"image {image.shape[1]}x{image.shape[0]}, CameraInfo {w}x{h}")
        d = self.detector.detect(image)
        visible = d.visible
        uv, depth = np.zeros((2, self.points.shape[1])), np.ones(self.points.shape[1])
        if d.pose is not None:
            rays = self.R.T @ np.linalg.solve(self.K_image, np.vstack([np.nan_to_num(d.uv),
                                                                       np.ones(d.uv.shape[1])]))
            ideal = (self.camera.K @ rays)[:2] / rays[2]
            Pc = self.R.T @ (d.pose[:3, :3] @ self.points + d.pose[:3, 3:])
            uv = np.where(visible, ideal, 0.0)
            depth = np.where(visible, Pc[2], 1.0)
        return Features(uv, depth, visible), d

    def epipolar(self, features: Features) -> epipolar.EpipolarView:
        """F and epipoles estimated from the current and the desired features."""
        return epipolar.estimated_view(features.uv, features.visible, self.desired.uv)

