"""The robot the controller servos, built from the simulator's ``/robot_description`` URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME
from annvs_sim.puma560 import Puma560


def camera_mount_from_urdf(urdf: str) -> np.ndarray:
    """4x4 pose of ``camera_optical`` in ``flange`` as the URDF has it (m)."""
    model = pin.buildModelFromXML(urdf)
    for name in (CAMERA_FRAME, FLANGE_FRAME):
        if not model.existFrame(name):
            raise ValueError(f"robot_description: no frame {name!r} in the URDF")
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    camera = model.frames[model.getFrameId(CAMERA_FRAME)]
    if flange.parentJoint != camera.parentJoint:
        raise ValueError("robot_description: camera_optical is not fixed to the flange")
    return (flange.placement.inverse() * camera.placement).homogeneous


def movable_joints(urdf: str) -> tuple[str, ...]:
    """The URDF's movable joints, in its order (Pinocchio's: fixed joints are frames)."""
    return tuple(pin.buildModelFromXML(urdf).names[1:])


def robot_from_description(urdf: str) -> Puma560:
    """The PUMA 560 model with the camera mount of ``urdf``."""
    return Puma560(camera_mount=camera_mount_from_urdf(urdf))
