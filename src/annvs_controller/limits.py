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


def towards_limit(q: np.ndarray, qd: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The joints below ``lo`` moving down or above ``hi`` moving up (rad; the joint limits
    less a margin), a mask."""
    return ((q < lo) & (qd < 0)) | ((q > hi) & (qd > 0))


def limit_margin(q: np.ndarray, qd: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Zero the velocity of the joints ``towards_limit``."""
    return np.where(towards_limit(q, qd, lo, hi), 0.0, qd)


def joint_limit_avoidance(J: np.ndarray, q: np.ndarray, qd: np.ndarray, qlim: np.ndarray,
                          rho: float = 0.1, rho1: float = 0.3, lam_tune: float = 0.7
                          ) -> np.ndarray:
    """ViSP's joint-limit avoidance (``vpServo::secondaryTaskJointLimitAvoidance``, Marey &
    Chaumette 2010) in the null space of J (6 x n camera-frame Jacobian, n > 6), the joint
    velocity (n,) rad/s to add to the primary command ``qd`` at q (rad), ``qlim`` (2 x n).

    A joint outside its safe band [min + ρ·range, max - ρ·range] gets the column i of the
    projector P = I - J⁺J, signed away from its limit, scaled by b = |q̇_i|/|P_ii| (its own
    primary rate: the task cancels it, and ``lam_tune`` more), fully from the outer band
    ρ·ρ1·range nearer the limit, by ViSP's sigmoid in between. Where b ≥ 1 ViSP leaves the
    joint alone; here b is capped at 1, the most the null space gives, so a joint moving fast
    towards its limit is slowed too (the Panda's "joint limit" family: 97.5 → 99.0 % with the
    Jacobian law, docs/benchmarks.md). With the classic projector
    (ViSP's large one also acts on a task that takes every joint): the primary task is left as
    it is, and a 6-joint arm, which an 8-point task leaves no null space, gets nothing.
    ``kernels.joint_limit_avoidance`` is its compiled twin."""
    n = J.shape[1]
    P = np.eye(n) - np.linalg.pinv(J) @ J
    span = qlim[1] - qlim[0]
    l0 = np.array([qlim[0] + rho * span, qlim[1] - rho * span])
    l1 = np.array([l0[0] - rho * rho1 * span, l0[1] + rho * rho1 * span])
    q2 = np.zeros(n)
    for i in np.flatnonzero((q < l0[0]) | (q > l0[1])):
        side = 0 if q[i] < l0[0, i] else 1
        if not abs(P[i, i]) > 0.0:  # the joint does not move in the null space
            continue
        b = min(abs(qd[i]) / abs(P[i, i]), 1.0)
        x = (q[i] - l0[side, i]) / (l1[side, i] - l0[side, i])
        w = 1.0 if x > 1.0 else 1.0 / (1.0 + np.exp(-12.0 * x + 6.0))
        q2 -= w * (1.0 + lam_tune) * b * (1.0 if side else -1.0) * P[:, i]
    return q2


@dataclass(frozen=True)
class JointLimits:
    """Joints within ``margin`` rad of a limit of ``qlim`` (2 x n, rad) do not move further
    towards it; then the command is scaled as a whole to ``max_joint_velocity`` (rad/s, one or
    n)."""

    lo: np.ndarray
    hi: np.ndarray
    qd_max: np.ndarray

    @classmethod
    def of(cls, qlim: np.ndarray, margin: float, max_joint_velocity: float | np.ndarray
           ) -> JointLimits:
        qd_max = np.broadcast_to(np.asarray(max_joint_velocity, dtype=float), qlim.shape[1:])
        if not np.all(qd_max > 0):
            raise ValueError(f"max_joint_velocity {max_joint_velocity}: must be > 0")
        return cls(qlim[0] + margin, qlim[1] - margin, qd_max)

    @property
    def packed(self) -> np.ndarray:
        """Rows lo, hi, q̇max (3 x n): the argument of ``kernels.limit_and_saturate``."""
        return np.array([self.lo, self.hi, self.qd_max])

    def apply(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``limit_margin`` then ``saturate``: the command (n,) rad/s a law sends at q (rad)."""
        return saturate(limit_margin(q, qd, self.lo, self.hi), self.qd_max)

    def stopped(self, q: np.ndarray, qd: np.ndarray) -> int:
        """How many joints of the command ``qd`` at q ``limit_margin`` stops at a limit."""
        return int(np.count_nonzero(towards_limit(q, qd, self.lo, self.hi)))
