"""Central-projection (pinhole) camera with Corke's Machine Vision Toolbox names and defaults.

Frames: a camera pose is the 4x4 transform of the ``camera_optical`` frame (z forward, x right,
y down) in ``world``. Pixels: u right, v down, (0, 0) the centre of the top-left pixel.
"""

from __future__ import annotations

import numpy as np

from annvs_msgs_py import defaults


def in_image(uv: np.ndarray, imagesize: tuple[int, int]) -> np.ndarray:
    """N bool: the points ``uv`` (2xN px) inside an image of ``imagesize`` (width, height):
    0 <= u < width, 0 <= v < height (NaN is outside)."""
    w, h = imagesize
    return (uv[0] >= 0) & (uv[0] < w) & (uv[1] >= 0) & (uv[1] < h)


class CentralCamera:
    """Pinhole camera: focal length ``f`` (m), square pixels of side ``rho`` (m),
    ``imagesize`` (width, height) in pixels, principal point ``pp`` (u0, v0) in pixels.

    ``CentralCamera.miscalibrated(focal_scale, pp_offset)`` builds the same camera with its
    focal length scaled and its principal point shifted: use the nominal camera as the one a
    controller *assumes* and the miscalibrated one as the *true* camera that makes the image.
    """

    def __init__(
        self,
        f: float = defaults.FOCAL_LENGTH,
        rho: float = defaults.PIXEL_SIZE,
        imagesize: tuple[int, int] = defaults.IMAGE_SIZE,
        pp: tuple[float, float] = defaults.PRINCIPAL_POINT,
    ):
        if not (np.isfinite(f) and f > 0 and np.isfinite(rho) and rho > 0):
            raise ValueError(f"CentralCamera: f={f} m and rho={rho} m must be > 0")
        w, h = (int(s) for s in imagesize)
        if w <= 0 or h <= 0:
            raise ValueError(f"CentralCamera: imagesize {imagesize} must be positive")
        if not np.all(np.isfinite(pp)):
            raise ValueError(f"CentralCamera: principal point {pp} must be finite")
        self.f = float(f)
        self.rho = float(rho)
        self.imagesize = (w, h)
        self.pp = (float(pp[0]), float(pp[1]))
        fpx = self.f / self.rho
        self.K = np.array([[fpx, 0.0, self.pp[0]], [0.0, fpx, self.pp[1]], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K: np.ndarray, imagesize: tuple[int, int],
               rho: float = defaults.PIXEL_SIZE) -> CentralCamera:
        """The camera of intrinsics ``K`` (3x3, pixels; CameraInfo's k) exactly, fx and fy may
        differ; ``f = fx * rho`` is only nominal (what the laws use is K)."""
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"CentralCamera.from_K: K must be a finite 3x3, got {K.tolist()}")
        cam = cls(K[0, 0] * rho, rho, imagesize, (K[0, 2], K[1, 2]))
        cam.K = K.copy()
        return cam

    def __repr__(self) -> str:
        return (f"CentralCamera(f={self.f}, rho={self.rho}, imagesize={self.imagesize}, "
                f"pp={self.pp})")

    def miscalibrated(
        self, focal_scale: float = 1.0, pp_offset: tuple[float, float] = (0.0, 0.0)
    ) -> CentralCamera:
        """This camera with focal length ``f * focal_scale`` and principal point ``pp + pp_offset``
        (pixels): a true camera that differs from the one the controller assumes."""
        if not (np.isfinite(focal_scale) and focal_scale > 0):
            raise ValueError(f"CentralCamera.miscalibrated: focal_scale {focal_scale} must be > 0")
        pp = (self.pp[0] + float(pp_offset[0]), self.pp[1] + float(pp_offset[1]))
        return CentralCamera(self.f * focal_scale, self.rho, self.imagesize, pp)

    def project_point(
        self, P: np.ndarray, pose: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project world points into the image: pinhole model, camera coordinates to pixel
        coordinates (u, v) (paper Sec. 3.2).

        P: 3xN points in ``world`` (m); pose: 4x4 camera (``camera_optical``) in ``world``.
        Returns (uv 2xN pixels, depth N m along the optical axis, visible N bool): visible means
        depth > 0 and inside the image, 0 <= u < width, 0 <= v < height. Where depth <= 0 the
        projection is undefined and uv is NaN.
        """
        P = np.asarray(P, dtype=float).reshape(3, -1)
        R, t = pose[:3, :3], pose[:3, 3]
        Pc = R.T @ (P - t[:, None])
        Z = Pc[2]
        front = Z > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            p = self.K @ Pc
            uv = np.where(front, p[:2] / Z, np.nan)
        visible = front & in_image(uv, self.imagesize)
        return uv, Z, visible

    def visjac_p(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Stacked point interaction matrix (paper Eq. 14, camera frame), pixels, 2N x 6.

        Rows (u1, v1, u2, v2, ...); columns the camera twist [vx vy vz wx wy wz] in the camera
        frame (m/s, rad/s), so that d(uv)/dt = L @ v_cam for static points (MVTB ``visjac_p``,
        ViSP ``vpFeaturePoint``). ``depth`` (m) is a scalar or one per point; raises ValueError
        where it is <= 0 or not finite.
        """
        uv = np.asarray(uv, dtype=float).reshape(2, -1)
        n = uv.shape[1]
        Z = np.broadcast_to(np.asarray(depth, dtype=float), (n,))
        if not np.all(np.isfinite(Z) & (Z > 0)):
            raise ValueError(f"visjac_p: depth must be finite and > 0, got {Z.tolist()}")
        if not np.all(np.isfinite(uv)):
            raise ValueError("visjac_p: uv must be finite")
        fu, fv = self.K[0, 0], self.K[1, 1]
        x = (uv[0] - self.pp[0]) / fu
        y = (uv[1] - self.pp[1]) / fv
        iz = 1.0 / Z
        L = np.zeros((2 * n, 6))
        Lu, Lv = L[0::2], L[1::2]
        Lu[:, 0], Lu[:, 2], Lu[:, 3], Lu[:, 4], Lu[:, 5] = -iz, x * iz, x * y, -(1 + x * x), y
        Lv[:, 1], Lv[:, 2], Lv[:, 3], Lv[:, 4], Lv[:, 5] = -iz, y * iz, 1 + y * y, -x * y, -x
        Lu *= fu
        Lv *= fv
        return L
