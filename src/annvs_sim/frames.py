"""The transforms of an arm's URDF tree (robot_state_publisher's, from the Pinocchio model).

Moving: one per revolute joint, from its parent's link to its child link (the PUMA 560's
``world -> link1 -> ... -> link6``), at joint angles q. Fixed: the tip's link ``-> flange ->
camera_optical``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME, WORLD_FRAME


def link_frames(model: pin.Model) -> tuple[str, ...]:
    """Per joint (0 the base), its child link: the first body frame on it (the base's: the
    URDF's root link, or ``world`` for a model built without one)."""
    names = []
    for j in range(model.njoints):
        body = next((f for f in model.frames if f.parentJoint == j
                     and f.type == pin.FrameType.BODY), None)
        names.append(body.name if body is not None else WORLD_FRAME)
    return tuple(names)


def _body_placement(model: pin.Model, name: str) -> pin.SE3:
    return model.frames[model.getFrameId(name, pin.FrameType.BODY)].placement \
        if model.existFrame(name, pin.FrameType.BODY) else pin.SE3.Identity()


def joint_transforms(robot, q: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """(parent link, child link, 4x4 child in parent) of each revolute joint at q (rad); uses
    robot.data."""
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, np.asarray(q, float))
    links = link_frames(model)
    out = []
    for j in range(1, model.njoints):
        parent = links[model.parents[j]]
        T = _body_placement(model, parent).inverse() * data.liMi[j] * \
            _body_placement(model, links[j])
        out.append((parent, links[j], T.homogeneous))
    return out


def static_transforms(robot) -> list[tuple[str, str, np.ndarray]]:
    """(parent, child, 4x4) of the fixed joints: the flange on the tip's link, the camera on the
    flange."""
    model = robot.model
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    tip_link = link_frames(model)[flange.parentJoint]
    placement = _body_placement(model, tip_link).inverse() * flange.placement
    return [(tip_link, FLANGE_FRAME, placement.homogeneous),
            (FLANGE_FRAME, CAMERA_FRAME, robot.camera_mount.copy())]
