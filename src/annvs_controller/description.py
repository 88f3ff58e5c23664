"""The robot the controller servos, from ``/robot_description`` alone: the URDF's chain to its
``flange``, with its ``camera_optical`` (``annvs_sim.arm.Arm``); no arm is named here."""

from __future__ import annotations

from annvs_sim.arm import Arm


def robot_from_description(urdf: str) -> Arm:
    """The arm of ``urdf``: its n joints in the URDF's order, J_c (6 x n) from Pinocchio;
    ValueError for one the laws cannot servo (the chain, the camera, fewer than 6 joints)."""
    arm = Arm.from_description(urdf)
    if arm.n < 6:
        raise ValueError(f"{arm.n} joints ({', '.join(arm.joint_names)}): an 8-point task "
                         "takes the camera's 6 degrees of freedom, at least 6 joints")
    return arm
