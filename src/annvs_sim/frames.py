"""The transforms of the PUMA 560's URDF tree (robot_state_publisher's, from the Pinocchio model).

Moving: ``world -> link1 -> ... -> link6``, one per revolute joint, at joint angles q.
Fixed: ``link6 -> flange -> camera_optical``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME, WORLD_FRAME
from annvs_sim.puma560 import Puma560

LINK_FRAMES: tuple[str, ...] = tuple(f"link{i}" for i in range(1, 7))


def joint_transforms(robot: Puma560, q: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """(parent, child, 4x4 child in parent) of each revolute joint at q (rad); uses robot.data."""
    data = robot.data
    pin.forwardKinematics(robot.model, data, np.asarray(q, float))
    parents = (WORLD_FRAME, *LINK_FRAMES[:-1])
    return [(p, c, data.liMi[i + 1].homogeneous)
            for i, (p, c) in enumerate(zip(parents, LINK_FRAMES, strict=True))]


def static_transforms(robot: Puma560) -> list[tuple[str, str, np.ndarray]]:
    """(parent, child, 4x4) of the fixed joints: the flange on link6, the camera on the flange."""
    flange = robot.model.frames[robot.model.getFrameId(FLANGE_FRAME)].placement
    return [(LINK_FRAMES[-1], FLANGE_FRAME, flange.homogeneous),
            (FLANGE_FRAME, CAMERA_FRAME, robot.camera_mount.copy())]
