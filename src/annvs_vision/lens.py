"""Lens distortion: ROS CameraInfo's ``plumb_bob`` and ``rational_polynomial`` models (OpenCV's).

Pixels: *ideal* pixels are the pinhole projection ``K·(x, y, 1)`` of the normalised coordinates
(what ``CentralCamera.project_point`` gives and the controller assumes), *image* pixels are
where the lens puts them: ``K·distort(x, y)``. ``distort`` makes the image (the camera node),
``undistort`` reads it (the features node), by OpenCV: ``cv2.projectPoints`` and
``cv2.undistortPoints`` with a termination criterion (OpenCV 5 folded 4.x's
``undistortPointsIter`` into it): its default 5 iterations left 0.16 px (plumb_bob, k1 = -0.25)
and 1.3 px (a rational lens) at the corners of a 1000 x 1000 image, ``ITERATIONS`` at
``EPSILON`` leave less than 1e-6 px (tests/test_render.py).
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from annvs_msgs_py.convert import DISTORTION_MODELS as MODELS

ITERATIONS = 100
EPSILON = 1e-12  # of the normalised coordinates' change per iteration


class Lens(NamedTuple):
    """A distortion model (``MODELS``) and its coefficients D; no coefficient, or all zero,
    is no distortion."""

    model: str = "plumb_bob"
    D: tuple[float, ...] = ()

    @property
    def distorted(self) -> bool:
        return any(self.D)


def lens(model: str, D) -> Lens:
    """A checked ``Lens``: the model's name and its coefficients (ValueError naming them)."""
    if model not in MODELS:
        raise ValueError(f"distortion_model {model!r} not one of {sorted(MODELS)}")
    D = tuple(float(d) for d in D)
    if len(D) not in (0, MODELS[model]):
        raise ValueError(
            f"distortion_model {model!r} takes {MODELS[model]} coefficients, got {len(D)}")
    if not all(np.isfinite(D)):
        raise ValueError(f"distortion coefficients {list(D)} must be finite")
    return Lens(model, D)


def distort(uv: np.ndarray, K: np.ndarray, D: Lens) -> np.ndarray:
    """Image pixels (2xN) of the ideal pixels ``uv`` (2xN) through lens D (camera matrix K)."""
    uv = np.asarray(uv, dtype=float).reshape(2, -1)
    if not D.distorted or uv.shape[1] == 0:
        return uv.copy()
    x = np.linalg.solve(K, np.vstack([uv, np.ones(uv.shape[1])]))
    pts, _ = cv2.projectPoints(x.T.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                               np.asarray(D.D))
    return pts.reshape(-1, 2).T


def undistort(uv: np.ndarray, K: np.ndarray, D: Lens) -> np.ndarray:
    """Ideal pixels (2xN, camera matrix K) of the image pixels ``uv`` (2xN) through lens D."""
    uv = np.asarray(uv, dtype=float).reshape(2, -1)
    if not D.distorted or uv.shape[1] == 0:
        return uv.copy()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, ITERATIONS, EPSILON)
    out = cv2.undistortPoints(uv.T.reshape(-1, 1, 2), K, np.asarray(D.D), P=K,
                              criteria=criteria)
    return out.reshape(-1, 2).T
