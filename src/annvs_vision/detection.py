"""The target's features from an image: its dots found, told apart, undistorted, and its pose.

``DotDetector.detect(image)`` is what the ``annvs-features`` node does with every image (and the
``Scene`` with its own renders, ``feature_source`` detected), ROS-free:

1. **Blobs** (``render.blobs``) in a region of interest around the target's last image, or in
   the whole image when the target was lost: sub-pixel centroids in image pixels.
2. **Which dot is which.** Tracking: each dot takes the blob nearest where its last motion
   takes it (within ``gate`` px), then those left the blob nearest where the pose so found puts
   them (a start at full speed moves the dots 8 px a frame, and two dots 17 px apart had
   swapped).
   Acquiring (no track, or the track fails the check below): P3P (OpenCV) of three of the
   target's points (``BASIS``) on every ordered triple of blobs; a pose that puts every point
   within ``gate`` px of a blob (two on one: merged) is an assignment, checked by PnP (below).
   The box is symmetric (``symmetries``: its square faces give 8 rotations that map its points
   onto its points), so 8 labellings explain an image exactly; the one whose pose is the least
   rotation from the desired pose is taken (the labelling that needs the least motion).
3. **Pose and undistortion.** OpenCV's PnP (``SOLVEPNP_SQPNP``, then Levenberg-Marquardt) on
   the undistorted centroids (``lens.undistort``) gives the target's pose; a disc's centroid is
   not the image of its centre (``render.centroid_bias``, from that pose), so the bias is taken
   off the image centroids and the pose solved again (twice). An assignment is accepted when
   every dot's reprojection error is below ``tolerance`` px. Dots whose predicted images meet
   another's (near and far corners in line) are not measured: their blobs merged; their
   features are
   where their discs, moved from where the pose from the others puts them, render their blob
   as it is in the image (render and compare, ``_fitted``: with the focal length 4 % off the
   pose alone put them 0.5–0.7 px off, which the servo's 0.5 px does not forgive).
4. **Features** in ideal pixels of K (undistorted: what a pinhole camera K would see, the
   controller's model), depth of each point along the optical axis by the pose. A dot neither
   found nor merged is not visible: the servo holds (a partly seen target), and a frame with
   fewer than ``MIN_POINTS`` dots found gives no pose and no visible point.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import cv2
import numpy as np

from annvs_vision import render
from annvs_vision.camera import in_image
from annvs_vision.lens import Lens, undistort

MIN_POINTS = 4  # dots measured for a pose (the others merged: PnP from their pose guess)
BASIS = (0, 1, 2)  # acquisition: the points whose images P3P hypothesises


class Detection(NamedTuple):
    """One image's features: ``uv`` 2xN ideal pixels (NaN where unknown), ``depth`` N m (NaN
    where unknown), ``visible`` N, ``merged`` N (features fitted to a merged blob), ``pose`` the 4x4
    target pose in the camera frame (None when not found), ``rms`` the reprojection RMS (px),
    ``reason`` why a dot is not visible ("" when all are)."""

    uv: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
    merged: np.ndarray
    pose: np.ndarray | None
    rms: float
    reason: str


class _Fit(NamedTuple):
    pose: np.ndarray
    uv: np.ndarray  # 2xN ideal px: measured (bias removed) where used, reprojected elsewhere
    used: np.ndarray  # N bool: measured
    merged: np.ndarray  # N bool
    rms: float
    px: np.ndarray  # 2xN image px of the blob assigned each dot (NaN: none)


def _angle(R: np.ndarray) -> float:
    """The rotation angle (rad) of a 3x3 rotation matrix."""
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))


def pose_of(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """The 4x4 pose of OpenCV's rotation vector and translation."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def symmetries(points: np.ndarray, tol: float = 1e-9) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """The rigid rotations S (3x3) of the target that map its points (3xN) onto its points,
    each with its permutation σ (S·p_i = p_σ(i), about the points' centroid; None for the
    identity): a box with square faces has 8."""
    c = points.mean(axis=1, keepdims=True)
    X = points - c
    scale = np.max(np.linalg.norm(X, axis=0))
    out: list[tuple[np.ndarray, np.ndarray | None]] = [(np.eye(3), None)]
    seen = {tuple(range(points.shape[1]))}
    for triple in itertools.permutations(range(points.shape[1]), 3):
        H = X[:, list(BASIS)] @ X[:, list(triple)].T
        U, _, Vt = np.linalg.svd(H)
        S = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
        d = np.linalg.norm((S @ X)[:, :, None] - X[:, None, :], axis=0)
        sigma = np.argmin(d, axis=1)
        if np.all(d[np.arange(points.shape[1]), sigma] < tol * scale) and \
                len(set(sigma.tolist())) == points.shape[1] and tuple(sigma) not in seen:
            seen.add(tuple(sigma))
            out.append((S, sigma))
    return out


class DotDetector:
    """Detector of the discs of ``radius`` (m) on ``points`` (3xN, target frame) for a camera
    of intrinsics K (3x3 px), lens D and ``imagesize`` (width, height); ``desired`` (2xN ideal
    px) decides between the box's symmetric labellings. ``gate`` (px): a dot's motion between
    two images, beyond the last motion; ``tolerance`` (px): the largest reprojection error of
    an identification;
    ``margin`` (px): around a blob for its centroid (a blurred dot's tails); ``background``:
    the grey level under the dots (the box edges' when drawn); ``roi_margin`` (px): around the
    target's last image for the next search."""

    def __init__(
        self, points: np.ndarray, radius: float, K: np.ndarray, D: Lens,
        imagesize: tuple[int, int], desired: np.ndarray, gate: float = 20.0,
        tolerance: float = 5.0, margin: int = 3, background: float = 0.0,
        roi_margin: int = 40,
    ):
        self.points = np.asarray(points, dtype=float)
        self.n = self.points.shape[1]
        self.radius = float(radius)
        self.K, self.D, self.imagesize = np.asarray(K, dtype=float), D, tuple(imagesize)
        self.desired = np.asarray(desired, dtype=float)
        self.gate, self.tolerance = float(gate), float(tolerance)
        self.margin, self.background, self.roi_margin = int(margin), background, roi_margin
        self.outlines = render.disc_outlines(self.points, self.radius)
        self.symmetries = symmetries(self.points)
        desired_rotation = self._pnp(np.ones(self.n, bool), self.desired)[0]
        self.desired_rotation = cv2.Rodrigues(desired_rotation)[0]
        self.last: np.ndarray | None = None  # 2xN image px of the last identification
        self.velocity = np.zeros((2, self.n))  # px a frame: the last identification's motion
        self.roi: tuple[int, int, int, int] | None = None
        self._mask = np.zeros(self.imagesize[::-1], np.uint8)

    def reset(self) -> None:
        """Forget the track: the next image is searched whole and the dots acquired anew."""
        self.last, self.roi = None, None
        self.velocity = np.zeros((2, self.n))

    def blobs(self, image: np.ndarray, roi: tuple[int, int, int, int] | None) -> np.ndarray:
        return render.blobs(image, mask=self._mask, background=self.background,
                            margin=self.margin, roi=roi)

    def detect(self, image: np.ndarray) -> Detection:
        """The features of a mono8 ``image`` of the camera's size (ValueError otherwise)."""
        if image.shape != self.imagesize[::-1] or image.dtype != np.uint8:
            raise ValueError(f"image {image.shape[::-1]} {image.dtype}: expected mono8 "
                             f"{self.imagesize[0]}x{self.imagesize[1]}")
        self._image = image  # merged dots are fitted to it
        found = self.blobs(image, self.roi)
        if self.roi is not None and found.shape[1] < self.n:
            found = self.blobs(image, None)  # left the region: the whole image
        fit = None
        if self.last is not None and found.shape[1]:  # where the last motion takes them
            fit = self._fit(found, render.match_index(found, self.last + self.velocity,
                                                      self.gate))
            if fit is not None and not np.all(fit.used | fit.merged):  # again, by the pose
                again = self._fit(found, render.match_index(found, self._predicted(fit.pose),
                                                            self.gate))
                fit = again if again is not None and again.used.sum() > fit.used.sum() else fit
        if fit is None and found.shape[1] >= MIN_POINTS:
            fit = self._acquire(found)
        if fit is None:
            self.reset()
            nan = np.full(self.n, np.nan)
            return Detection(np.full((2, self.n), np.nan), nan, np.zeros(self.n, bool),
                             np.zeros(self.n, bool), None, math.nan,
                             f"target not found: {found.shape[1]} dots seen of {self.n}")
        return self._result(fit)

    def _result(self, fit: _Fit) -> Detection:
        Pc = fit.pose[:3, :3] @ self.points + fit.pose[:3, 3:]
        visible = (fit.used | fit.merged) & in_image(fit.uv, self.imagesize) & (Pc[2] > 0)
        lost = np.flatnonzero(~visible)
        reason = f"dots {lost.tolist()} not seen" if lost.size else ""
        image_px, front = render.image_outlines(self.K, self.D, fit.pose, self.outlines)
        last = np.where(fit.used, fit.px, render.outline_centroids(image_px))
        self.velocity = np.zeros_like(last) if self.last is None else last - self.last
        self.last = last
        w, h = self.imagesize
        if front.all():
            lo = np.floor(np.nanmin(image_px, axis=(0, 2))).astype(int) - self.roi_margin
            hi = np.ceil(np.nanmax(image_px, axis=(0, 2))).astype(int) + self.roi_margin
            self.roi = (max(lo[0], 0), max(lo[1], 0), min(hi[0], w), min(hi[1], h))
        else:
            self.roi = None
        return Detection(np.where(visible, fit.uv, np.nan), np.where(visible, Pc[2], np.nan),
                         visible, fit.merged & visible, fit.pose, fit.rms, reason)

    def _acquire(self, found: np.ndarray) -> _Fit | None:
        """Identify the dots among ``found`` (2xM image px) without a track (module doc, 2)."""
        ideal = undistort(found, self.K, self.D)
        obj = self.points[:, list(BASIS)].T.copy()
        R, t = [], []
        for triple in itertools.permutations(range(found.shape[1]), 3):
            _, rvecs, tvecs = cv2.solveP3P(obj, ideal[:, triple].T.copy(), self.K, None,
                                           cv2.SOLVEPNP_P3P)
            for rvec, tvec in zip(rvecs, tvecs, strict=True):
                R.append(cv2.Rodrigues(rvec)[0])
                t.append(tvec.ravel())
        if not R:
            return None
        Pc = np.einsum("hij,jn->hin", np.array(R), self.points) + np.array(t)[:, :, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.einsum("ij,hjn->hin", self.K[:2, :2], Pc[:, :2] / Pc[:, 2:]) \
                + self.K[:2, 2][None, :, None]
        d = np.linalg.norm(uv[:, :, :, None] - ideal[None, :, None, :], axis=1)  # (H, N, M)
        nearest = np.argmin(d, axis=2)
        ok = np.all(np.min(d, axis=2) < self.gate, axis=1) & np.all(Pc[:, 2] > 0, axis=1)
        orbits = {self._canonical(a) for a in nearest[ok]}  # one fit per symmetric family
        fits = [f for f in (self._fit(found, np.array(a)) for a in orbits)
                if f is not None]  # two dots on one blob: merged
        if not fits:
            return None
        fit = min(fits, key=lambda f: f.rms)
        # the symmetric labellings explain the image as well: the least rotation from desired
        best = min(self.symmetries, key=lambda s: _angle(
            (fit.pose[:3, :3] @ s[0].T).T @ self.desired_rotation))
        if best[1] is None:
            return fit
        blob_of = np.full(self.n, -1)
        blob_of[best[1]] = np.where(np.isfinite(fit.px[0]), self._blob_index(found, fit.px), -1)
        return self._fit(found, blob_of)

    def _canonical(self, blob_of: np.ndarray) -> tuple[int, ...]:
        """The least of an assignment's symmetric relabellings (``symmetries``): the
        assignments that explain an image equally well have one."""
        out = tuple(blob_of.tolist())
        for _, sigma in self.symmetries[1:]:
            relabelled = np.empty_like(blob_of)
            relabelled[sigma] = blob_of
            out = min(out, tuple(relabelled.tolist()))
        return out

    def _predicted(self, T: np.ndarray) -> np.ndarray:
        """2xN image px: where the dots' centroids are with the target at pose T."""
        uv, _ = render.image_outlines(self.K, self.D, T, self.outlines)
        return render.outline_centroids(uv)

    @staticmethod
    def _blob_index(found: np.ndarray, px: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(px[:, :, None] - found[:, None, :], axis=0)
        return np.argmin(np.nan_to_num(d, nan=np.inf), axis=1)

    def _fit(self, found: np.ndarray, blob_of: np.ndarray) -> _Fit | None:
        """PnP of the dots assigned blobs (``blob_of``: blob index per dot, -1 none), the
        centroid bias removed, merged dots left out; None below ``MIN_POINTS`` or above
        ``tolerance``."""
        has = blob_of >= 0
        if has.sum() < MIN_POINTS:
            return None
        px = np.full((2, self.n), np.nan)
        px[:, has] = found[:, blob_of[has]]
        used, merged = has.copy(), np.zeros(self.n, bool)
        uv = undistort(px[:, used], self.K, self.D)
        rvec, tvec = self._pnp(used, uv)
        for _ in range(2):
            T = pose_of(rvec, tvec)
            meets = self._meets(T)
            merged = np.any(meets, axis=1)
            used = has & ~merged
            if used.sum() < MIN_POINTS:
                return None
            bias = render.centroid_bias(self.K, self.D, T, self.points[:, used], self.radius)
            uv = undistort(px[:, used] - bias, self.K, self.D)
            rvec, tvec = self._pnp(used, uv, (rvec, tvec))
        T = pose_of(rvec, tvec)
        Pc = T[:3, :3] @ self.points + T[:3, 3:]
        with np.errstate(divide="ignore", invalid="ignore"):
            reprojected = (self.K @ Pc)[:2] / Pc[2]
        residual = np.linalg.norm(reprojected[:, used] - uv, axis=0)
        rms = float(np.sqrt(np.mean(residual**2)))
        if not residual.max() <= self.tolerance or not np.all(Pc[2] > 0):
            return None
        out = reprojected.copy()
        out[:, used] = uv
        for group in self._groups(meets):  # merged: fitted to their blob
            out[:, group] = self._fitted(T, group)
        return _Fit(T, out, used, merged, rms, px)

    @staticmethod
    def _groups(meets: np.ndarray) -> list[list[int]]:
        """The merged dots in groups: the connected parts of ``meets``."""
        out, left = [], set(np.flatnonzero(np.any(meets, axis=1)).tolist())
        while left:
            group, todo = [], [left.pop()]
            while todo:
                i = todo.pop()
                group.append(i)
                new = set(np.flatnonzero(meets[i]).tolist()) & left
                left -= new
                todo += new
            out.append(sorted(group))
        return out

    def _fitted(self, T: np.ndarray, group: list[int]) -> np.ndarray:
        """2xG ideal px of a group of merged dots: where their discs, moved in the image from
        where the pose T puts them, render their blob as it is in the image (render and
        compare: Gauss-Newton on the pixels of the blob's patch, the other discs rendered
        where T puts them). With the focal length 4 % off, T alone put merged dots 0.5-0.7 px
        off; the fit takes them back within 0.1 px."""
        outlines, front = render.image_outlines(self.K, self.D, T, self.outlines)
        centre = render.image_outlines(self.K, self.D, T, self.points.T[group][:, :, None])[0]
        centre = centre[:, :, 0].T
        pad = self.margin + 3
        h, w = self._image.shape
        x0, y0 = np.maximum(np.floor(np.nanmin(outlines[group], axis=(0, 2))).astype(int) - pad,
                            0)
        x1, y1 = np.minimum(np.ceil(np.nanmax(outlines[group], axis=(0, 2))).astype(int) + pad,
                            (w, h))
        measured = self._image[y0:y1, x0:x1].astype(float)
        others = [k for k in np.flatnonzero(front) if k not in group and
                  np.nanmax(outlines[k, 0]) > x0 and np.nanmin(outlines[k, 0]) < x1 and
                  np.nanmax(outlines[k, 1]) > y0 and np.nanmin(outlines[k, 1]) < y1]
        offset = np.array([[x0], [y0]])
        fixed = outlines[others] - offset

        def model(shift: np.ndarray) -> np.ndarray:
            moved = outlines[group] - offset + shift.reshape(2, -1).T[:, :, None]
            patch = np.zeros(measured.shape, np.uint8)
            return render.fill(patch, np.concatenate([moved, fixed])).astype(float)

        x, step = np.zeros(2 * len(group)), 0.3
        for _ in range(4):
            r = (measured - model(x)).ravel()
            J = np.column_stack([(model(x + step * e) - model(x - step * e)).ravel() / (2 * step)
                                 for e in np.eye(x.size)])
            dx = np.linalg.lstsq(J, r, rcond=None)[0]
            x += np.clip(dx, -2.0, 2.0)
            if np.max(np.abs(dx)) < 0.01:
                break
        return undistort(centre + x.reshape(2, -1), self.K, self.D)

    def _pnp(self, used: np.ndarray, uv: np.ndarray, guess=None):
        obj = self.points[:, used].T.copy()
        img = uv.T.copy()
        if guess is None:
            ok, rvec, tvec = cv2.solvePnP(obj, img, self.K, None, flags=cv2.SOLVEPNP_SQPNP)
            if not ok:
                raise ValueError("PnP failed")
        else:
            rvec, tvec = guess[0].copy(), guess[1].copy()
        return cv2.solvePnPRefineLM(obj, img, self.K, None, rvec, tvec)

    def _meets(self, T: np.ndarray) -> np.ndarray:
        """N x N bool: the dots whose predicted images come within ``margin`` + 1 px of each
        other along the line between their centres (the separating axis of convex shapes)."""
        uv, front = render.image_outlines(self.K, self.D, T, self.outlines)
        c = np.nanmean(uv, axis=2)  # (N, 2)
        d = c[None, :, :] - c[:, None, :]  # (N, N, 2): i -> j
        axis = d / np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-9)
        near = np.einsum("ijk,ikn->ijn", axis, uv)  # dot i's outline along i -> j
        far = np.einsum("ijk,jkn->ijn", axis, uv)  # dot j's
        gap = np.nanmin(far, axis=2) - np.nanmax(near, axis=2)
        meets = (gap < self.margin + 1) & front[:, None] & front[None, :]
        np.fill_diagonal(meets, False)
        return meets | meets.T
