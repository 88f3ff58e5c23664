"""Two-view epipolar geometry (paper Sec. 2.2): fundamental matrix, epipoles, 8-point estimate.

Convention (DESIGN.md §3): X2 = R X1 + t maps camera-1 coordinates to camera-2 coordinates (m),
pixels p = (u, v, 1) satisfy p2^T F p1 = 0. e1 is camera 2's centre seen in image 1
(F e1 = 0), e2 camera 1's centre seen in image 2 (F^T e2 = 0). F is returned with unit
Frobenius norm and its largest-magnitude entry positive; an all-zero F means *undefined*.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

MIN_BASELINE = 1e-6
"""Baselines shorter than this (m) have no epipolar geometry (reached exactly at the goal)."""


class Epipoles(NamedTuple):
    """e1, e2: homogeneous 3-vectors, (u, v, 1) in pixels when finite, else (dx, dy, 0) a unit
    direction at infinity, or (0, 0, 0) when F is undefined. finite1, finite2: flags."""

    e1: np.ndarray
    e2: np.ndarray
    finite1: bool
    finite2: bool


def skew(t: np.ndarray) -> np.ndarray:
    """[t]x, the 3x3 skew-symmetric matrix with [t]x a = t x a."""
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def normalise_fundamental(F: np.ndarray) -> np.ndarray:
    """F / ||F||_Fro with the largest-magnitude entry made positive (first in row-major order on
    ties); a zero F stays zero (undefined)."""
    F = np.asarray(F, dtype=float)
    n = np.linalg.norm(F)
    if not (np.isfinite(n) and n > 0):
        return np.zeros((3, 3))
    F = F / n
    return -F if F.flat[np.argmax(np.abs(F))] < 0 else F


def fundamental_matrix(
    K1: np.ndarray, K2: np.ndarray, R: np.ndarray, t: np.ndarray, min_baseline: float = MIN_BASELINE
) -> tuple[np.ndarray, bool]:
    """Paper Sec. 2.2 (Eq. 5, the number is lost in the paper's text between Eq. 4 and Eq. 6):
    H = K2^-T [t]x R K1^-1, the fundamental matrix of two views.

    K1, K2: 3x3 intrinsics (pixels); R (3x3), t (3, m): X2 = R X1 + t. Returns (F normalised
    as in the module docstring, degenerate): degenerate is True, and F zero, when the baseline
    |t| < ``min_baseline`` (m), where the two views share a centre and F is undefined.
    """
    t = np.asarray(t, dtype=float)
    if not np.linalg.norm(t) >= min_baseline:
        return np.zeros((3, 3)), True
    F = np.linalg.solve(K2.T, skew(t) @ R) @ np.linalg.inv(K1)
    return normalise_fundamental(F), False


def _homogeneous_point(e: np.ndarray, eps: float) -> tuple[np.ndarray, bool]:
    if abs(e[2]) > eps * np.linalg.norm(e):
        return np.array([e[0] / e[2], e[1] / e[2], 1.0]), True
    d = np.linalg.norm(e[:2])
    return (np.array([e[0] / d, e[1] / d, 0.0]) if d > 0 else np.zeros(3)), False


def epipoles(F: np.ndarray, eps: float = 1e-7) -> Epipoles:
    """Epipoles of F: e1 the right null vector (F e1 = 0, camera 2's centre in image 1), e2 the
    left null vector (F^T e2 = 0, camera 1's centre in image 2), in pixels.

    An epipole whose homogeneous scale is below ``eps`` of its norm (farther than ~1/eps pixels
    from the origin) is at infinity: returned as a unit direction with z = 0 and flagged not
    finite. For a zero (undefined) F both are (0, 0, 0), not finite.
    """
    F = np.asarray(F, dtype=float)
    if not np.any(F):
        return Epipoles(np.zeros(3), np.zeros(3), False, False)
    U, _, Vt = np.linalg.svd(F)
    e1, f1 = _homogeneous_point(Vt[2], eps)
    e2, f2 = _homogeneous_point(U[:, 2], eps)
    return Epipoles(e1, e2, f1, f2)


def relative_pose(T_w_1: np.ndarray, T_w_2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X2 = R X1 + t from two camera poses in ``world`` (4x4 each)."""
    R1, R2 = T_w_1[:3, :3], T_w_2[:3, :3]
    R = R2.T @ R1
    t = R2.T @ (T_w_1[:3, 3] - T_w_2[:3, 3])
    return R, t


def estimate_fundamental(
    uv1: np.ndarray, uv2: np.ndarray, rank_tol: float = 1e-6
) -> tuple[np.ndarray, bool]:
    """Fundamental matrix from N >= 8 correspondences by OpenCV's normalised 8-point method
    (the paper estimates H from the two 8-point feature sets U1, U2, Eq. 17).

    uv1, uv2: 2xN pixels in image 1 and 2. Returns (F normalised, degenerate): degenerate (and
    F zero) with fewer than 8 finite points, when the correspondences leave F undetermined
    (coplanar points, or no motion: the smallest two singular values of the normalised
    8-point system are both below ``rank_tol`` of the largest), or when OpenCV finds none.
    """
    uv1 = np.asarray(uv1, dtype=float).reshape(2, -1)
    uv2 = np.asarray(uv2, dtype=float).reshape(2, -1)
    ok = np.all(np.isfinite(uv1), axis=0) & np.all(np.isfinite(uv2), axis=0)
    p1, p2 = uv1[:, ok].T, uv2[:, ok].T
    if len(p1) < 8 or _underdetermined(p1, p2, rank_tol):
        return np.zeros((3, 3)), True
    F, _ = cv2.findFundamentalMat(p1, p2, cv2.FM_8POINT)
    if F is None or F.shape != (3, 3) or not np.all(np.isfinite(F)):
        return np.zeros((3, 3)), True
    return normalise_fundamental(F), False


class EpipolarView(NamedTuple):
    """F (3x3, p_desired^T F p_current = 0, unit norm or zero), its epipoles (e1 in the current
    image, e2 in the desired image) and whether F is degenerate (then zero, epipoles zero)."""

    F: np.ndarray
    epipoles: Epipoles
    degenerate: bool


def estimated_view(uv: np.ndarray, visible: np.ndarray, uv_star: np.ndarray,
                   min_disparity: float = 1.0) -> EpipolarView:
    """F and epipoles estimated from the current features ``uv`` (2xN px) and the desired
    ``uv_star`` (``estimate_fundamental``): degenerate unless every point is visible and one
    moved at least ``min_disparity`` px from its desired position."""
    moved = np.max(np.abs(uv - uv_star), initial=0.0) >= min_disparity
    if np.all(visible) and moved:
        F, degenerate = estimate_fundamental(uv, uv_star)
    else:
        F, degenerate = np.zeros((3, 3)), True
    return EpipolarView(F, epipoles(F), degenerate)


def quadric_family_dim(P: np.ndarray, tol: float = 1e-9) -> int:
    """Dimension of the linear space of quadrics through the 3xN points P (m). With N = 8 it is
    2 for general points; 3 or more (e.g. the vertices of a box) means a quadric through the
    points and any two camera centres exists: the 8-point estimate of F is then undetermined."""
    x, y, z = np.asarray(P, dtype=float).reshape(3, -1)
    M = np.column_stack([x * x, y * y, z * z, x * y, y * z, z * x, x, y, z, np.ones_like(x)])
    s = np.linalg.svd(M / np.linalg.norm(M, axis=0), compute_uv=False)
    return 10 - int(np.sum(s > tol * s[0]))


def _underdetermined(p1: np.ndarray, p2: np.ndarray, rank_tol: float) -> bool:
    """True when the (Hartley-normalised) 8-point system has a null space of dimension > 1."""
    def normalised(p: np.ndarray) -> np.ndarray:
        c = p - p.mean(axis=0)
        s = np.sqrt(2) / max(np.mean(np.linalg.norm(c, axis=1)), 1e-12)
        return np.column_stack([c * s, np.ones(len(p))])

    a, b = normalised(p1), normalised(p2)
    A = (b[:, :, None] * a[:, None, :]).reshape(len(a), 9)
    s = np.linalg.svd(A, compute_uv=False)
    s = np.concatenate([s, np.zeros(9 - len(s))]) if len(s) < 9 else s
    return bool(s[7] < rank_tol * s[0])


def normalised_points(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """3xN normalised image coordinates K⁻¹·(u, v, 1) of 2xN pixels (the rays of the points in
    the camera frame, at depth 1)."""
    uv = np.asarray(uv, dtype=float).reshape(2, -1)
    return np.linalg.solve(K, np.vstack([uv, np.ones(uv.shape[1])]))


def _project_essential(E: np.ndarray) -> np.ndarray:
    """The nearest essential matrix (singular values 1, 1, 0) to E (Frobenius)."""
    U, _, Vt = np.linalg.svd(E)
    return U @ np.diag([1.0, 1.0, 0.0]) @ Vt


def _sampson(E: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> float:
    """Sum of the squared Sampson distances of the pairs (x1, x2) to x2ᵀ E x1 = 0."""
    Ex1, Etx2 = E @ x1, E.T @ x2
    r = np.einsum("in,in->n", x2, Ex1)
    d = Ex1[0] ** 2 + Ex1[1] ** 2 + Etx2[0] ** 2 + Etx2[1] ** 2
    return float(np.sum(r * r / np.maximum(d, 1e-300)))


def essential_matrix(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Paper Sec. 2.2 with the camera calibrated: E = K2ᵀ·H·K1 = [t]x R, from N >= 8 pairs of
    normalised points x1 (view 1), x2 (view 2), 3xN, with x2ᵀ E x1 = 0 (X2 = R X1 + t).

    The 8-point system A·vec(E) = 0 (Eq. 17's U1, U2 in normalised coordinates). For points in
    general position its null space is one vector; for the vertices of a box (our default target)
    it is two (a critical configuration of the uncalibrated 8-point method, see
    ``quadric_family_dim``), and the calibration picks the one member of that pencil that is an
    essential matrix. So: over the pencil of the two smallest singular vectors E(a) =
    cos a·E1 + sin a·E2, the real roots of det E(a) = 0 (a cubic in tan a), each projected onto
    the essential matrices (singular values 1, 1, 0), the one with the least Sampson error on all
    pairs. Returns E with unit singular values (its sign and t's scale are not observable).
    """
    A = np.einsum("in,jn->nij", x2, x1).reshape(x1.shape[1], 9)
    _, _, Vt = np.linalg.svd(A)
    E1, E2 = Vt[-1].reshape(3, 3), Vt[-2].reshape(3, 3)
    # det(c·E1 + s·E2) = s³·det(E2)·p(c/s) for the cubic p; sampled at four points, fitted exactly
    ts = np.array([-1.0, 0.0, 1.0, 2.0])
    dets = [np.linalg.det(E1 * t + E2) for t in ts]
    roots = np.roots(np.polyfit(ts, dets, 3))
    candidates = [E1] + [E1 * r.real + E2 for r in roots if abs(r.imag) < 1e-9 * (1 + abs(r))]
    projected = [_project_essential(E) for E in candidates]
    return min(projected, key=lambda E: _sampson(E, x1, x2))


def decompose_essential(E: np.ndarray, x1: np.ndarray, x2: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X2 = R X1 + t, |t| = 1, from the essential matrix E = [t]x R and the pairs
    (x1, x2) (3xN normalised): of the four decompositions (R = U W Vᵀ or U Wᵀ Vᵀ, t = ±u3; Hartley
    & Zisserman, Result 9.19) the one that puts the most points in front of both cameras
    (cheirality; OpenCV's ``recoverPose`` does the same)."""
    U, _, Vt = np.linalg.svd(E)
    U = U * np.sign(np.linalg.det(U))
    Vt = Vt * np.sign(np.linalg.det(Vt))
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    best, best_n = None, -1
    for R in (U @ W @ Vt, U @ W.T @ Vt):
        for t in (U[:, 2], -U[:, 2]):
            n = int(np.sum(_in_front(R, t, x1, x2)))
            if n > best_n:
                best, best_n = (R, t), n
    return best


def _in_front(R: np.ndarray, t: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Per pair: the point triangulated (midpoint of the two rays) lies in front of both cameras."""
    # depths z1, z2 minimising |z1·R·x1 + t - z2·x2| per point (2x2 normal equations)
    a, b = R @ x1, x2
    aa, bb, ab = (a * a).sum(0), (b * b).sum(0), (a * b).sum(0)
    at, bt = t @ a, t @ b
    det = aa * bb - ab * ab
    z = np.array([(ab * bt - bb * at), (aa * bt - ab * at)]) / np.where(det > 0, det, np.inf)
    return (z[0] > 0) & (z[1] > 0)


def _kabsch(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The rotation R minimising Σ|R·a_k − b_k|² over the columns of A, B (3xN; Wahba's
    problem, by the SVD of B·Aᵀ)."""
    U, _, Vt = np.linalg.svd(B @ A.T)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def rotation_from_points(X1: np.ndarray, X2: np.ndarray) -> np.ndarray:
    """R of X2 = R·X1 + t from the same 3xN points in two camera frames (m), about their
    centroids (Kabsch)."""
    return _kabsch(X1 - X1.mean(axis=1, keepdims=True), X2 - X2.mean(axis=1, keepdims=True))


def rotation_from_rays(x1: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, float]:
    """The rotation R that best maps the rays of view 1 onto those of view 2 (both 3xN
    normalised points, made unit), as if the two views shared their centre (t = 0: the
    infinite homography K2·R·K1⁻¹ relates the images), by the Kabsch/Wahba SVD; and the RMS
    angle (rad) between R·x1 and x2, which is the parallax that a baseline adds. Exact at the
    goal, where the baseline vanishes and E is undefined."""
    b1 = x1 / np.linalg.norm(x1, axis=0)
    b2 = x2 / np.linalg.norm(x2, axis=0)
    R = _kabsch(b1, b2)
    Rb1 = R @ b1
    angles = np.arctan2(np.linalg.norm(np.cross(Rb1, b2, axis=0), axis=0),
                        np.einsum("in,in->n", Rb1, b2))
    return R, float(np.sqrt(np.mean(angles**2)))
