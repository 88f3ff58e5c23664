"""Poses as parameters: ``[x, y, z, roll, pitch, yaw]`` <-> 4x4 homogeneous transforms."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin


def pose_from_xyz_rpy(xyz_rpy: Sequence[float]) -> np.ndarray:
    """[x, y, z (m), roll, pitch, yaw (rad)] -> 4x4, R = Rz(yaw) Ry(pitch) Rx(roll) (REP 103)."""
    v = np.asarray(xyz_rpy, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ValueError(f"pose: expected 6 finite values [x y z roll pitch yaw], got {v.tolist()}")
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(v[3], v[4], v[5])
    T[:3, 3] = v[:3]
    return T


def xyz_rpy(T: np.ndarray) -> list[float]:
    """4x4 -> [x, y, z (m), roll, pitch, yaw (rad)], the inverse of ``pose_from_xyz_rpy``."""
    return [float(v) for v in T[:3, 3]] + [float(v) for v in pin.rpy.matrixToRpy(T[:3, :3])]
