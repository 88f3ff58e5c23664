"""The Unimation PUMA 560 as a Pinocchio model, from the table of Corke's Robotics Toolbox.

One table (``LINKS``) holds what ``roboticstoolbox.models.DH.Puma560()`` holds: standard DH
parameters (with the 26.45 in pedestal, d1 = 0.67183 m), link masses, centres of mass and inertias
(in the DH frame of the link), motor inertia ``Jm``, gear ratio ``G``, viscous ``B`` and Coulomb
``Tc`` friction (motor side; ``Tc[0]`` acts for qd > 0, ``Tc[1]`` for qd < 0) and joint limits.
Both the Pinocchio model and the URDF are built from it.

Frames: joint i rotates about the z axis of DH frame i-1 (``T_i = Rz(q_i) Tz(d_i) Tx(a_i)
Rx(alpha_i)``). Pinocchio's joint frame i (and the URDF link ``link<i>``) is DH frame i-1 turned
by q_i; ``flange`` is DH frame 6 (no tool); ``camera_optical`` is the flange times the camera mount.
Units: m, rad, kg, kg m^2, N m, N m s/rad.

References: P. Corke, B. Armstrong-Helouvry, "A search for consensus among model parameters
reported for the PUMA 560 robot", ICRA 1994 (all table values, as in the Toolbox);
B. Armstrong, O. Khatib, J. Burdick, "The explicit dynamic model and inertial parameters of the
PUMA 560 arm", ICRA 1986, Table 7 (maximum joint torques ``TAU_MAX``); P. Corke, "Visual Control
of Robots", 1996, Table 2.21 (load-referenced maximum joint speeds ``QD_MAX``).
"""

from __future__ import annotations

from math import pi
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME, JOINT_NAMES, WORLD_FRAME
from annvs_sim.arm import Kinematics


class Link(NamedTuple):
    """One row of the table: standard DH, dynamics as ``roboticstoolbox.RevoluteDH``."""

    d: float
    a: float
    alpha: float
    m: float
    r: tuple[float, float, float]  # centre of mass in the link's DH frame
    I_com: tuple[float, float, float, float, float, float]  # Ixx Iyy Izz Ixy Iyz Ixz at the COM
    Jm: float  # motor inertia
    G: float  # gear ratio
    B: float  # motor viscous friction
    Tc: tuple[float, float]  # motor Coulomb friction for qd > 0, qd < 0
    qlim: tuple[float, float]  # joint limits, rad


deg = pi / 180
LINKS: tuple[Link, ...] = (
    Link(26.45 * 0.0254, 0, pi / 2, 0, (0, 0, 0), (0, 0.35, 0, 0, 0, 0),
         200e-6, -62.6111, 1.48e-3, (0.395, -0.435), (-160 * deg, 160 * deg)),
    Link(0, 0.4318, 0, 17.4, (-0.3638, 0.006, 0.2275), (0.13, 0.524, 0.539, 0, 0, 0),
         200e-6, 107.815, 0.817e-3, (0.126, -0.071), (-110 * deg, 110 * deg)),
    Link(0.15005, 0.0203, -pi / 2, 4.8, (-0.0203, -0.0141, 0.070), (0.066, 0.086, 0.0125, 0, 0, 0),
         200e-6, -53.7063, 1.38e-3, (0.132, -0.105), (-135 * deg, 135 * deg)),
    Link(0.4318, 0, pi / 2, 0.82, (0, 0.019, 0), (1.8e-3, 1.3e-3, 1.8e-3, 0, 0, 0),
         33e-6, 76.0364, 71.2e-6, (11.2e-3, -16.9e-3), (-266 * deg, 266 * deg)),
    Link(0, 0, -pi / 2, 0.34, (0, 0, 0), (0.3e-3, 0.4e-3, 0.3e-3, 0, 0, 0),
         33e-6, 71.923, 82.6e-6, (9.26e-3, -14.5e-3), (-100 * deg, 100 * deg)),
    Link(0, 0, 0, 0.09, (0, 0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3, 0, 0, 0),
         33e-6, 76.686, 36.7e-6, (3.96e-3, -10.5e-3), (-266 * deg, 266 * deg)),
)
TAU_MAX = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])  # N m, Armstrong et al. 1986 Table 7
QD_MAX = np.array([1.92, 1.51, 2.40, 5.34, 5.09, 5.74])  # rad/s, Corke 1996 Table 2.21
GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s^2 in world, as the Toolbox


def dh_transform(L: Link) -> pin.SE3:
    """Tz(d) Tx(a) Rx(alpha): DH frame i in joint frame i (the part of T_i after Rz(q_i))."""
    c, s = np.cos(L.alpha), np.sin(L.alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return pin.SE3(R, np.array([L.a, 0.0, L.d]))


def link_inertia(L: Link) -> pin.Inertia:
    """Spatial inertia of the link about the origin of its DH frame, in that frame."""
    Ixx, Iyy, Izz, Ixy, Iyz, Ixz = L.I_com
    Ic = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]], dtype=float)
    return pin.Inertia(L.m, np.array(L.r, dtype=float), Ic)


def _rpy(R: np.ndarray) -> str:
    return " ".join(f"{v:.17g}" for v in pin.rpy.matrixToRpy(R))


def _xyz(p: np.ndarray) -> str:
    return " ".join(f"{v:.17g}" for v in p)


LINK_RADIUS = 0.05  # m, the drawn links; joints are drawn as housings of 1.3 x that radius
CAMERA_BOX = (0.05, 0.04, 0.06)  # m, the drawn camera body, behind the optical frame


def _visual(geometry: str, xyz: str, rpy: str = "0 0 0", material: str = "grey") -> list[str]:
    return [
        "    <visual>",
        f'      <origin xyz="{xyz}" rpy="{rpy}"/>',
        f"      <geometry>{geometry}</geometry>",
        f'      <material name="{material}"/>',
        "    </visual>",
    ]


def link_visuals(L: Link) -> list[str]:
    """URDF <visual>s of a link in its joint frame: a housing about the joint axis (z), a
    cylinder along the offset d (z), one along the length a (x, at z = d)."""
    r = LINK_RADIUS
    out = _visual(f'<cylinder radius="{1.3 * r:.4g}" length="{2.6 * r:.4g}"/>', "0 0 0",
                  material="orange")
    if abs(L.d) > 1e-9:
        out += _visual(f'<cylinder radius="{r:.4g}" length="{abs(L.d):.17g}"/>',
                       f"0 0 {L.d / 2:.17g}")
    if abs(L.a) > 1e-9:
        out += _visual(f'<cylinder radius="{r:.4g}" length="{abs(L.a):.17g}"/>',
                       f"{L.a / 2:.17g} 0 {L.d:.17g}", f"0 {pi / 2:.17g} 0")
    return out


class Puma560(Kinematics):
    """PUMA 560 (Corke's Toolbox table) with a flange frame and a camera frame on it.

    ``camera_mount``: 4x4 pose of ``camera_optical`` in ``flange``; the default is the identity,
    the optical axis (z) along the approach axis (z) at the flange origin.
    """

    def __init__(self, camera_mount: np.ndarray | None = None):
        self.camera_mount = np.eye(4) if camera_mount is None else np.asarray(camera_mount, float)
        if self.camera_mount.shape != (4, 4) or not np.all(np.isfinite(self.camera_mount)):
            raise ValueError("camera_mount: expected a finite 4x4 homogeneous transform")
        self.links = LINKS
        self.G = np.array([L.G for L in LINKS])
        self.Jm = np.array([L.Jm for L in LINKS])
        self.B = np.array([L.B for L in LINKS])
        self.Tc = np.array([L.Tc for L in LINKS])  # 6x2: [qd > 0, qd < 0]
        self.qlim = np.array([L.qlim for L in LINKS]).T  # 2x6: [min; max]
        # friction = nBv qd + nCm s + nCd |s| (s = sign(qd)) is -(G^2 B qd + |G| Tc[0 or 1])
        Cp, Cn = np.abs(self.G) * self.Tc[:, 0], -np.abs(self.G) * self.Tc[:, 1]
        self.nBv, self.nCm, self.nCd = -self.G**2 * self.B, -(Cp + Cn) / 2, -(Cp - Cn) / 2
        self.tau_max = TAU_MAX.copy()
        self.qd_max = QD_MAX.copy()
        self.joint_names, self.n, self.name = JOINT_NAMES, 6, "puma560"
        self.qz = np.zeros(6)  # zero angles, 'L' shaped pose
        self.qr = np.array([0, pi / 2, -pi / 2, 0, 0, 0])  # ready pose, arm up
        self.qs = np.array([0, 0, -pi / 2, 0, 0, 0])  # straight and horizontal
        self.qn = np.array([0, pi / 4, pi, 0, pi / 4, 0])  # nominal table top picking pose
        self.model = self._build()
        self.data = self.model.createData()

    def _build(self) -> pin.Model:
        model = pin.Model()
        model.name = "puma560"
        model.gravity.linear = GRAVITY
        parent, placement = 0, pin.SE3.Identity()
        for i, L in enumerate(LINKS):
            jid = model.addJoint(
                parent, pin.JointModelRZ(), placement, JOINT_NAMES[i],
                np.array([TAU_MAX[i]]), np.array([QD_MAX[i]]),
                np.array([L.qlim[0]]), np.array([L.qlim[1]]),
            )
            A = dh_transform(L)
            model.appendBodyToJoint(jid, A.act(link_inertia(L)), pin.SE3.Identity())
            model.addFrame(pin.Frame(f"link{i + 1}", jid, pin.SE3.Identity(), pin.FrameType.BODY))
            parent, placement = jid, A
        model.addFrame(pin.Frame(FLANGE_FRAME, parent, placement, pin.FrameType.OP_FRAME))
        model.addFrame(pin.Frame(
            CAMERA_FRAME, parent, placement * pin.SE3(self.camera_mount), pin.FrameType.OP_FRAME
        ))
        model.armature = self.G**2 * self.Jm
        return model

    # --- dynamics -----------------------------------------------------------------------------

    def friction(self, qd: np.ndarray, coulomb_velocity: float = 0.0) -> np.ndarray:
        """Joint friction torque (N m, opposing motion) at joint rates qd (rad/s), as RTB.

        Viscous -G^2 B qd plus Coulomb -|G| Tc; with ``coulomb_velocity`` > 0 the Coulomb term
        grows linearly up to full strength at that speed (a regularisation for simulation).
        """
        qd = np.asarray(qd, float)
        if coulomb_velocity > 0:
            s = qd * (1.0 / coulomb_velocity)
            s = np.minimum(np.maximum(s, -1.0), 1.0)
        else:
            s = np.sign(qd)
        return self.nBv * qd + self.nCm * s + self.nCd * np.abs(s)

    def rne(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        motor_inertia: bool = True,
        friction: bool = True,
    ) -> np.ndarray:
        """Inverse dynamics: joint torques (N m) for q, qd, qdd (rad, rad/s, rad/s^2), as RTB.

        Rigid body and gravity, plus armature G^2 Jm qdd and viscous G^2 B qd and Coulomb |G| Tc.
        """
        qdd = np.asarray(qdd, float)
        tau = pin.rnea(self.model, self.data, np.asarray(q, float), np.asarray(qd, float), qdd)
        if not motor_inertia:  # Pinocchio's RNEA includes the armature
            tau -= self.model.armature * qdd
        if friction:
            tau -= self.friction(qd)
        return tau

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """6x6 joint-space inertia matrix (kg m^2) with the motor inertia G^2 Jm, as RTB."""
        M = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def gravload(self, q: np.ndarray) -> np.ndarray:
        """Joint torques (N m) that hold the arm still against gravity at q (rad)."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    # --- description --------------------------------------------------------------------------

    def urdf(self) -> str:
        """URDF of the arm, the flange and the camera frame, generated from ``LINKS``, with
        visuals (cylinders along the DH offsets and lengths, the camera as a box) for viewers."""
        out = ['<?xml version="1.0"?>', '<robot name="puma560">',
               '  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>',
               '  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>',
               '  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>',
               f'  <link name="{WORLD_FRAME}"/>']
        parent, placement = WORLD_FRAME, pin.SE3.Identity()
        for i, L in enumerate(LINKS):
            name, A = f"link{i + 1}", dh_transform(L)
            Ic = np.array(L.I_com)
            com = A.act(np.array(L.r, dtype=float))
            out += [
                f'  <joint name="{JOINT_NAMES[i]}" type="revolute">',
                f'    <parent link="{parent}"/>',
                f'    <child link="{name}"/>',
                f'    <origin xyz="{_xyz(placement.translation)}"'
                f' rpy="{_rpy(placement.rotation)}"/>',
                '    <axis xyz="0 0 1"/>',
                f'    <limit lower="{L.qlim[0]:.17g}" upper="{L.qlim[1]:.17g}"'
                f' effort="{TAU_MAX[i]:.17g}" velocity="{QD_MAX[i]:.17g}"/>',
                '  </joint>',
                f'  <link name="{name}">',
                *link_visuals(L),
                '    <inertial>',
                f'      <origin xyz="{_xyz(com)}" rpy="{_rpy(A.rotation)}"/>',
                f'      <mass value="{L.m:.17g}"/>',
                f'      <inertia ixx="{Ic[0]:.17g}" iyy="{Ic[1]:.17g}" izz="{Ic[2]:.17g}"'
                f' ixy="{Ic[3]:.17g}" iyz="{Ic[4]:.17g}" ixz="{Ic[5]:.17g}"/>',
                '    </inertial>',
                '  </link>',
            ]
            parent, placement = name, A
        mount = pin.SE3(self.camera_mount)
        for name, frame_parent, M in (
            (FLANGE_FRAME, parent, placement), (CAMERA_FRAME, FLANGE_FRAME, mount)
        ):
            out += [
                f'  <joint name="{name}_joint" type="fixed">',
                f'    <parent link="{frame_parent}"/>',
                f'    <child link="{name}"/>',
                f'    <origin xyz="{_xyz(M.translation)}" rpy="{_rpy(M.rotation)}"/>',
                '  </joint>',
                f'  <link name="{name}"/>',
            ]
        bx, by, bz = CAMERA_BOX  # the camera body behind the optical frame (z forward)
        out[-1:] = [f'  <link name="{CAMERA_FRAME}">',
                    *_visual(f'<box size="{bx} {by} {bz}"/>', f"0 0 {-bz / 2}", material="black"),
                    "  </link>"]
        out.append("</robot>")
        return "\n".join(out) + "\n"
