"""The 8-point target: the vertices of a box, and its motion in ``world`` (paper Fig. 1).

Target frame ``target``: origin at the box centre, axes along the box edges. Eight coplanar
points would make the fundamental matrix degenerate, so the points are not coplanar; for the
8-point *estimate* of F the box must also be twisted (``box_points``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from annvs_msgs_py.defaults import BOX_SIZE

MOTIONS = ("static", "linear", "circular")


def box_points(size: Sequence[float] = BOX_SIZE, twist: float = 0.0) -> np.ndarray:
    """3x8 box vertices in the target frame (m). Order: the z = -c/2 face counter-clockwise
    about +z from (-a/2, -b/2), then the z = +c/2 face in the same order.

    ``twist`` (rad) turns the z = +c/2 face about z. With no twist the 8 vertices and *any* two
    camera centres lie on one quadric (x^2, y^2, z^2 are constant on them), a critical
    configuration for the 8-point estimate of F; a twist of 20 degrees removes it.
    """
    a, b, c = (float(s) / 2 for s in size)
    if min(a, b, c) <= 0:
        raise ValueError(f"box_points: box size {list(size)} must be > 0 on every axis")
    square = np.array([[-a, a, a, -a], [-b, -b, b, b]])
    cz, sz = np.cos(twist), np.sin(twist)
    top = np.array([[cz, -sz], [sz, cz]]) @ square
    return np.vstack([np.hstack([square, top]), np.repeat([-c, c], 4)])


class TargetMotion:
    """Target pose in ``world`` at time t (s): ``static``; ``linear`` along ``direction`` (world,
    normalised) at ``speed`` (m/s); ``circular`` in the world xy plane, radius ``radius`` (m), at
    ``speed`` (m/s) along the circle, starting at the initial pose and turning counter-clockwise
    about +z. The orientation stays that of ``pose0``; the motion runs from t = ``t0`` to
    ``t1`` (s; default: for ever), the target stands still before and after."""

    def __init__(
        self,
        pose0: np.ndarray,
        kind: str = "static",
        speed: float = 0.0,
        direction: Sequence[float] = (1.0, 0.0, 0.0),
        radius: float = 0.1,
        t0: float = 0.0,
        t1: float = np.inf,
    ):
        if kind not in MOTIONS:
            raise ValueError(f"TargetMotion: kind {kind!r} not one of {MOTIONS}")
        d = np.asarray(direction, dtype=float)
        if kind == "linear" and (d.shape != (3,) or not np.linalg.norm(d) > 0):
            raise ValueError(f"TargetMotion: direction {d.tolist()} must be a non-zero 3-vector")
        if kind == "circular" and not radius > 0:
            raise ValueError(f"TargetMotion: radius {radius} must be > 0")
        if not np.isfinite(speed):
            raise ValueError(f"TargetMotion: speed {speed} must be finite")
        self.pose0 = np.array(pose0, dtype=float)
        self.kind = kind
        self.speed = float(speed)
        self.direction = d / np.linalg.norm(d) if kind == "linear" else d
        self.radius = float(radius)
        self.t0 = float(t0)
        self.t1 = float(t1)
        if not self.t1 >= self.t0:
            raise ValueError(f"TargetMotion: stop time t1={t1} before start time t0={t0}")

    def pose(self, t: float) -> np.ndarray:
        """4x4 target pose in ``world`` at time t (s)."""
        if self.kind == "static" or self.speed == 0.0:
            return self.pose0
        s = self.speed * (min(t, self.t1) - self.t0 if t > self.t0 else 0.0)
        T = self.pose0.copy()
        if self.kind == "linear":
            T[:3, 3] += s * self.direction
        else:
            phi = s / self.radius
            T[:3, 3] += self.radius * np.array([np.cos(phi) - 1.0, np.sin(phi), 0.0])
        return T
