"""Any arm from its URDF (ROS-free): a robot is a URDF and three frames, the base (the URDF's
root), the tip (``tip_frame``) and the camera on the tip (``camera_mount``).

The model is the base-to-tip chain of the URDF on Pinocchio: every joint that does not move the
tip is locked (a gripper's fingers, a mimic joint) at its neutral position clipped into its
limits, with ``pin.buildReducedModel``; the chain's joints must be revolute. Position, velocity
and effort limits come from the URDF (a clear error names a joint that has none). ``ROBOTS``
names the arms of Pinocchio's robot collection (``example-robot-data``) with their tips.
"""

from __future__ import annotations

import hashlib
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME

ROBOTS = {  # name: (URDF in example-robot-data's robots folder, the tip frame: the flange)
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
}


def collection_urdf(name: str) -> tuple[str, str]:
    """(URDF text, tip frame) of the arm ``name`` of ``ROBOTS``; ValueError naming the known
    ones, or the missing package."""
    if name not in ROBOTS:
        raise ValueError(f"robot {name!r}: expected one of {', '.join(ROBOTS)} or a URDF path")
    try:
        root = Path(str(distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots")))
    except PackageNotFoundError:
        raise ValueError(f"robot {name!r}: the package example-robot-data is not installed") \
            from None
    rel, tip = ROBOTS[name]
    return (root / rel).read_text(), tip


REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def chain_model(full: pin.Model, tip_frame: str) -> pin.Model:
    """``full`` reduced to the joints that move ``tip_frame`` (the others locked at their
    neutral position clipped into their limits); ValueError unless they are revolute."""
    if not full.existFrame(tip_frame):
        raise ValueError(f"tip_frame {tip_frame!r}: no such frame in the URDF")
    chain = set(full.supports[full.frames[full.getFrameId(tip_frame)].parentJoint]) - {0}
    if not chain:
        raise ValueError(f"tip_frame {tip_frame!r}: no joint moves it")
    for j in sorted(chain):
        if full.joints[j].shortname() not in REVOLUTE:
            raise ValueError(f"joint {full.names[j]!r} ({full.joints[j].shortname()}): the "
                             "chain to the tip must be revolute joints")
    locked = [j for j in range(1, full.njoints) if j not in chain]
    if not locked:
        return full
    q_lock = np.clip(pin.neutral(full), full.lowerPositionLimit, full.upperPositionLimit)
    return pin.buildReducedModel(full, locked, q_lock)


class Kinematics:
    """Corke's kinematics names on a Pinocchio ``model`` / ``data`` (the PUMA's and any
    ``Arm``'s)."""

    model: pin.Model
    data: pin.Data

    def fkine(self, q: np.ndarray, frame: str = FLANGE_FRAME) -> np.ndarray:
        """4x4 pose of ``frame`` in the base (m) at joint angles q (rad)."""
        fid = self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def _jacobian(self, q: np.ndarray, frame: str, ref: pin.ReferenceFrame) -> np.ndarray:
        fid = self.model.getFrameId(frame)
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float), fid, ref)

    def jacob0(self, q: np.ndarray, frame: str = FLANGE_FRAME) -> np.ndarray:
        """6 x n Jacobian of ``frame``: rows [v; w] of its origin, in the base's axes (m/s,
        rad/s)."""
        return self._jacobian(q, frame, pin.LOCAL_WORLD_ALIGNED)

    def jacobe(self, q: np.ndarray, frame: str = FLANGE_FRAME) -> np.ndarray:
        """6 x n Jacobian of ``frame``: rows [v; w] in the frame's own axes (m/s, rad/s)."""
        return self._jacobian(q, frame, pin.LOCAL)

    @property
    def chain_hash(self) -> str:
        """The kinematic chain's identity, 16 hex digits of a SHA-256: each joint's type,
        placement in its parent (to 1e-9 m and rad) and limits, then the flange's placement on
        the tip; not the URDF's text (whitespace, an appended camera frame, the camera mount,
        the links' inertias leave it as it is). A network's model card names its arm by it."""
        rows = [(self.model.joints[j].shortname(),
                 np.round(self.model.jointPlacements[j].homogeneous, 9) + 0.0,
                 np.round(self.qlim[:, j - 1], 9) + 0.0) for j in range(1, self.model.njoints)]
        flange = self.model.frames[self.model.getFrameId(FLANGE_FRAME)]
        rows.append((int(flange.parentJoint), np.round(flange.placement.homogeneous, 9) + 0.0))
        text = repr([(r[0], *(a.tolist() for a in r[1:])) for r in rows])
        return hashlib.sha256(text.encode()).hexdigest()[:16]


class Arm(Kinematics):
    """The base-to-``tip_frame`` chain of ``urdf`` (text) with a ``flange`` frame on the tip and
    ``camera_optical`` at ``camera_mount`` (4x4, in the flange; default the identity):
    ``Kinematics``, ``qlim`` (2 x n), ``qd_max``, ``tau_max`` (n,), ``joint_names``, and
    ``name``: its name in ``ROBOTS`` (``Arm.named``), None for another URDF."""

    def __init__(self, urdf: str, tip_frame: str, camera_mount: np.ndarray | None = None,
                 name: str | None = None):
        mount = np.eye(4) if camera_mount is None else np.asarray(camera_mount, float)
        if mount.shape != (4, 4) or not np.all(np.isfinite(mount)):
            raise ValueError("camera_mount: expected a finite 4x4 homogeneous transform")
        self._urdf = urdf
        self.model = m = chain_model(pin.buildModelFromXML(urdf), tip_frame)
        self.joint_names, self.n = tuple(m.names[1:]), m.nq
        self.qlim = np.array([m.lowerPositionLimit, m.upperPositionLimit])
        self.qd_max, self.tau_max = m.velocityLimit.copy(), m.effortLimit.copy()
        for what, values in (("position limits", self.qlim[1] - self.qlim[0]),
                             ("velocity limit", self.qd_max), ("effort limit", self.tau_max)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~(np.isfinite(values)
                                                                  & (values > 0)))]
            if bad:
                raise ValueError(f"joints {bad}: no {what} in the URDF")
        # friction as the PUMA's (Simulator): nBv qd + nCm c + nCd |c|, from the URDF's
        # <dynamics damping friction> (viscous, symmetric Coulomb); no motor inertia
        self.nBv, self.nCm, self.nCd = -m.damping, -m.friction, np.zeros(self.n)
        self.tip_frame, self.name = tip_frame, name
        self.camera_mount = self._add_frames(None if camera_mount is None else mount, mount)
        self.data = m.createData()

    def _add_frames(self, given: np.ndarray | None, mount: np.ndarray) -> np.ndarray:
        """``flange`` on the tip (unless the URDF has one) and ``camera_optical`` at the mount
        in it, or the URDF's own camera (a robot_description's); the camera mount (4x4)."""
        m = self.model
        tip = m.frames[m.getFrameId(self.tip_frame)]
        self._described = m.existFrame(CAMERA_FRAME)  # the URDF has flange and camera
        if not m.existFrame(FLANGE_FRAME):
            m.addFrame(pin.Frame(FLANGE_FRAME, tip.parentJoint, tip.placement,
                                 pin.FrameType.OP_FRAME))
        if not m.existFrame(CAMERA_FRAME):
            m.addFrame(pin.Frame(CAMERA_FRAME, tip.parentJoint, tip.placement * pin.SE3(mount),
                                 pin.FrameType.OP_FRAME))
            return mount
        if given is not None:
            raise ValueError("camera_mount: the URDF has its own camera_optical frame")
        camera = m.frames[m.getFrameId(CAMERA_FRAME)]
        if camera.parentJoint != tip.parentJoint:
            raise ValueError(f"camera_optical is not fixed to the tip {self.tip_frame!r}")
        return (tip.placement.inverse() * camera.placement).homogeneous

    def urdf(self) -> str:
        """The URDF with the ``flange`` on the tip's link and ``camera_optical`` on it (fixed
        joints appended, unless it has them): the robot_description the sim publishes."""
        if self._described:
            return self._urdf
        tip = self.model.frames[self.model.getFrameId(self.tip_frame)]
        tip_link = next(f.name for f in self.model.frames if f.parentJoint == tip.parentJoint
                        and f.type == pin.FrameType.BODY)
        body = self.model.frames[self.model.getFrameId(tip_link, pin.FrameType.BODY)].placement
        joints = []
        for name, parent, M in ((FLANGE_FRAME, tip_link, body.inverse() * tip.placement),
                                (CAMERA_FRAME, FLANGE_FRAME, pin.SE3(self.camera_mount))):
            rpy = " ".join(f"{x:.17g}" for x in pin.rpy.matrixToRpy(M.rotation))
            xyz = " ".join(f"{x:.17g}" for x in M.translation)
            joints += [f'  <joint name="{name}_joint" type="fixed">',
                       f'    <parent link="{parent}"/>', f'    <child link="{name}"/>',
                       f'    <origin xyz="{xyz}" rpy="{rpy}"/>', '  </joint>',
                       f'  <link name="{name}"/>']
        head, _, _ = self._urdf.rpartition("</robot>")
        return head + "\n".join(joints) + "\n</robot>\n"

    @classmethod
    def from_description(cls, urdf: str) -> Arm:
        """The arm of a ``robot_description``: the chain to its ``flange``, with its
        ``camera_optical`` (as ``annvs-sim`` publishes any arm)."""
        return cls(urdf, FLANGE_FRAME)

    @classmethod
    def named(cls, name: str, camera_mount: np.ndarray | None = None) -> Arm:
        """The arm ``name`` of ``ROBOTS`` (example-robot-data's URDF and tip)."""
        urdf, tip = collection_urdf(name)
        return cls(urdf, tip, camera_mount, name)
