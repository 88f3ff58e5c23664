"""The joint rules every law applies to its command, once: joint margins, then whole-vector
saturation. ``JointLimits.apply`` is the readable rule; ``kernels.limit_and_saturate`` is its
compiled twin (the same operations, ``tests/test_laws_fast.py``), called by the fused steps.
``limit_acceleration`` is the servo core's, applied after the law to every command it sends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def saturate(qd: np.ndarray, qd_max: np.ndarray) -> np.ndarray:
    """Scale the whole joint-velocity vector so that |q̇_i| ≤ q̇max_i (direction is kept)."""
    ratio = np.max(np.abs(qd) / qd_max)
    return qd / ratio if ratio > 1.0 else qd


def limit_acceleration(qd: np.ndarray, qd_last: np.ndarray, a_max: np.ndarray,
                       dt: float) -> np.ndarray:
    """The command ``qd`` (rad/s) within ``a_max``·``dt`` (rad/s², s) of the last one,
    ``qd_last``: the change is scaled as a whole, so every joint reaches its share of it at the
    same time (a stop ramps every joint to zero together, the direction of motion kept)."""
    ratio = np.max(np.abs(qd - qd_last) / (a_max * dt)) if dt > 0 else np.inf
    if ratio <= 1.0:
        return qd
    return qd_last + (qd - qd_last) / ratio if np.isfinite(ratio) else qd_last.copy()


def limit_margin(q: np.ndarray, qd: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Zero the velocity of joints below ``lo`` moving down or above ``hi`` moving up (rad; the
    joint limits less a margin)."""
    towards = ((q < lo) & (qd < 0)) | ((q > hi) & (qd > 0))
    return np.where(towards, 0.0, qd)


@dataclass(frozen=True)
class JointLimits:
    """Joints within ``margin`` rad of a limit of ``qlim`` (2x6, rad) do not move further towards
    it; then the command is scaled as a whole to ``max_joint_velocity`` (rad/s, one or six)."""

    lo: np.ndarray
    hi: np.ndarray
    qd_max: np.ndarray

    @classmethod
    def of(cls, qlim: np.ndarray, margin: float, max_joint_velocity: float | np.ndarray
           ) -> JointLimits:
        qd_max = np.broadcast_to(np.asarray(max_joint_velocity, dtype=float), (6,))
        if not np.all(qd_max > 0):
            raise ValueError(f"max_joint_velocity {max_joint_velocity}: must be > 0")
        return cls(qlim[0] + margin, qlim[1] - margin, qd_max)

    @property
    def packed(self) -> np.ndarray:
        """Rows lo, hi, q̇max (3x6): the argument of ``kernels.limit_and_saturate``."""
        return np.array([self.lo, self.hi, self.qd_max])

    def apply(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``limit_margin`` then ``saturate``: the command (6,) rad/s a law sends at q (rad)."""
        return saturate(limit_margin(q, qd, self.lo, self.hi), self.qd_max)
