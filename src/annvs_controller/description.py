"""The robot the controller servos, from ``/robot_description`` alone: the URDF's chain to its
``flange``, with its ``camera_optical`` (``annvs_sim.arm.Arm``); no arm is named here."""

from __future__ import annotations

from annvs_sim.arm import Arm

JOINTS = 6  # the laws' compiled steps are 6x6 today (issue 36: n joints)


def robot_from_description(urdf: str) -> Arm:
    """The arm of ``urdf``: its joints in the URDF's order, J_c from Pinocchio; ValueError for
    one the laws cannot servo (the chain, the camera or the joint count)."""
    arm = Arm.from_description(urdf)
    if arm.n != JOINTS:
        raise ValueError(f"{arm.n} joints ({', '.join(arm.joint_names)}): the laws servo "
                         f"{JOINTS}-joint arms")
    return arm
