"""The paper's own servo (Sec. 3, Eq. 13): the epipolar hybrid task function, rotation first.

Al-Junaid follows Mariottini et al.'s Epipolar Geometry Toolbox and Rives (IROS 2000): the task
is done "over two stages ϕ1 and ϕ2": ϕ1 rotates the camera until the orientation of the
desired view is reached, ϕ2 then closes the distance, combined in Samson's hybrid task function
(Samson, Le Borgne, Espiau 1991) ϕ = Z⁺ϕ1 + γ(I6 − Z⁺Z)·∂ϕ2/∂Xᵀ (Eq. 13). Here:

- ϕ1 = θu of the rotation between the current and the desired view, from the epipolar geometry
  of the two images: the essential matrix of the 8 point pairs with the assumed intrinsics
  (``annvs_vision.epipolar.essential_matrix``, E = KᵀHK), the decomposition in front of both
  cameras (``decompose_essential``); where the two views nearly share a centre (the baseline
  vanishes near the goal and E with it) the rotation of the rays (``rotation_from_rays``);
- ϕ2 = the image-point error, its Gauss-Newton step in the null space of ϕ1 (translation only);
- γ, the switching weight, 0 while the rotation error is large (the translation then only keeps
  the image still), 1 once it is small: the two phases of the paper's Fig. 6;
- the last pixels by point IBVS (Eq. 12), which converges to 0.5 px whatever the bias of the
  rotation estimate (a miscalibrated camera, pixel noise).

Frames: the camera twist [v; ω] in the current camera frame (m/s, rad/s), as Eq. 4's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from annvs_controller.laws import (
    LAW_POINTS,
    JacobianLaw,
    LawStep,
    Observation,
    feature_error,
    interaction_matrix,
)
from annvs_msgs_py.defaults import GAIN, JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.status import StatusCode
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_vision import epipolar

ROTATION, TRANSLATION, FINAL = 0, 1, 2
"""The phase of a step (``LawStep.values['phase']``): ϕ1 leads, ϕ2 leads, point IBVS."""


RAYS, ESSENTIAL, POINTS = 0, 1, 2
"""Where ϕ1's rotation came from (``LawStep.values['rotation_source']``)."""


def view_rotation(uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray,
                  depth_star: np.ndarray, K: np.ndarray, parallax_px: float = 1.0,
                  critical_tol: float = 1e-3) -> tuple[np.ndarray, int]:
    """The rotation c*Rc between the current and the desired camera (X* = R·X + t, X in the
    current camera frame, m) from the features uv (current) and uv_star (desired), 2xN px,
    with the assumed intrinsics K; and its source:

    - ``RAYS`` where the baseline has (nearly) vanished (near the goal): the rotation of the
      rays (``rotation_from_rays``), when the parallax it leaves is below ``parallax_px`` px at
      the focal length; E is undefined there;
    - ``POINTS`` where the points are (nearly) a critical configuration of the 8-point method
      (``quadric_family_dim`` of the current 3-D points Z·x > 2 at ``critical_tol``; the
      vertices of a box are one): the essential matrices consistent with the images then form
      a pencil, which only noise-free data resolve (with σ = 0.5 px on the box its rotation is
      off by degrees, docs/benchmarks.md); the two views' 3-D points
      (the depths the interaction matrix uses too) give it instead (``rotation_from_points``);
    - ``ESSENTIAL`` otherwise: the decomposition of the essential matrix of the 8 pairs
      (``essential_matrix``, ``decompose_essential``), from the images alone.
    """
    x1, x2 = epipolar.normalised_points(uv, K), epipolar.normalised_points(uv_star, K)
    R, parallax = epipolar.rotation_from_rays(x1, x2)
    if parallax * K[0, 0] < parallax_px:
        return R, RAYS
    X1, X2 = x1 * depth, x2 * depth_star
    if epipolar.quadric_family_dim(X1, critical_tol) > 2:
        return epipolar.rotation_from_points(X1, X2), POINTS
    E = epipolar.essential_matrix(x1, x2)
    return epipolar.decompose_essential(E, x1, x2)[0], ESSENTIAL


def rotation_task(R: np.ndarray) -> np.ndarray:
    """ϕ1 of Eq. 13: θu (3,), rad, the axis-angle of c*Rc in the current camera frame. Its
    Jacobian is Z = J1 = [0 | L_θu] (Malis, Chaumette, Boudet 1999), and L_θu·θu = θu, so
    Z⁺ϕ1 = [0; θu]: the primary task ϕ̇1 = −λϕ1 asks ω = −λθu (rad/s)."""
    return pin.log3(R)


def switching_weight(theta: float, on: float, off: float, floor: float = 0.0) -> float:
    """γ of Eq. 13: 1 for a rotation error θ ≤ ``on`` (rad), ``floor`` for θ ≥ ``off``, linear
    between."""
    return float(min(1.0, max(floor, (off - theta) / (off - on))))


def hybrid_velocity(e: np.ndarray, L: np.ndarray, theta_u: np.ndarray, lam: float, gamma: float,
                    e_dot: np.ndarray | None = None) -> np.ndarray:
    """Eq. 13 as a velocity: the camera twist [v; ω] (m/s, rad/s, current camera frame) of the
    hybrid task, in its task-priority form (Siciliano & Slotine 1991, Samson's W = Z): the
    primary task ω = −λθu (``rotation_task``), then the secondary task, the point error e (2N,
    px), in the null space of the first (I6 − Z⁺Z = diag(I3, 0): translation only):
    v = −L_v⁺(γ·(λe + ∂ê/∂t) + L_ω·ω), with L = [L_v | L_ω] (Eq. 14, 2N x 6). With γ = 0 the
    translation only cancels the image motion of the rotation; with γ = 1 it also closes e."""
    omega = -lam * theta_u
    rate = lam * e if e_dot is None else lam * e + e_dot
    v = -np.linalg.lstsq(L[:, :3], gamma * rate + L[:, 3:] @ omega, rcond=None)[0]
    return np.concatenate([v, omega])


@dataclass
class EpipolarLaw:
    """The paper's servo (Eq. 13) in joint space: the hybrid camera twist, then Eq. 12's
    q̇ = J_θ(θ)⁻¹·v_c (damped near singularities) and the joint rules
    (``JacobianLaw.joint_command``'s).

    ``gain`` λ (1/s); ``gamma_on``/``gamma_off`` (rad) the rotation errors between which γ goes
    from 1 to 0; ``final_px``: below this feature error (‖e‖, px) the step is point IBVS
    (``JacobianLaw``, the same gain and rules); ``parallax_px``: see ``view_rotation``.
    """

    robot: object
    camera: object
    gain: float = GAIN
    max_joint_velocity: float | np.ndarray = MAX_JOINT_VELOCITY
    joint_margin: float = JOINT_MARGIN
    joint_limit_avoidance: bool = True
    gamma_on: float = math.radians(5.0)
    gamma_off: float = math.radians(20.0)
    gamma_floor: float = 0.1
    final_px: float = 20.0
    parallax_px: float = 1.0
    eps: float = 0.05
    lam_max: float = 0.1
    name: str = "epipolar"
    points: ClassVar[int | None] = LAW_POINTS["epipolar"]

    def __post_init__(self):
        if not 0 <= self.gamma_on < self.gamma_off:
            raise ValueError(f"gamma_on {self.gamma_on}, gamma_off {self.gamma_off}: expected "
                             "0 <= gamma_on < gamma_off (rad)")
        self.ibvs = JacobianLaw(self.robot, self.camera, self.gain, "current",
                                self.max_joint_velocity, None, self.joint_margin,
                                self.joint_limit_avoidance, self.eps, self.lam_max)
        self.feature_motion = self.ibvs.feature_motion  # the model's Eq. 2 (laws.Law)
        self.camera_jacobian = self.ibvs.camera_jacobian

    def step(self, obs: Observation) -> LawStep:
        """The epipolar law's step (there is no compiled form: it runs at the frame rate)."""
        return self.reference_step(obs)

    def reference_step(self, obs: Observation) -> LawStep:
        """Eq. 3, the rotation ϕ1 from the two views' epipolar geometry, γ, Eq. 13, Eq. 12."""
        lam = self.gain if obs.gain is None else obs.gain
        e = feature_error(obs.uv, obs.uv_star)
        e_norm = float(np.linalg.norm(e))
        if e_norm < self.final_px:
            final = self.ibvs.reference_step(obs)
            return LawStep(final.qd, self.name, {**final.values, "phase": FINAL})
        depth_star = obs.depth if obs.depth_star is None else obs.depth_star
        try:
            R, source = view_rotation(obs.uv, obs.uv_star, obs.depth, depth_star,
                                      self.camera.K, self.parallax_px)
        except np.linalg.LinAlgError as err:
            return self._refused(obs, e_norm, f"epipolar geometry: {err}")
        theta_u = rotation_task(R)
        theta = float(np.linalg.norm(theta_u))
        gamma = switching_weight(theta, self.gamma_on, self.gamma_off, self.gamma_floor)
        L = interaction_matrix(self.camera, obs.uv, obs.depth, obs.uv_star, obs.depth_star)
        v_c = hybrid_velocity(e, L, theta_u, lam, gamma, obs.e_dot)
        if not np.isfinite(v_c).all():
            return self._refused(obs, e_norm, "non-finite camera twist (features or depths)")
        J_c = self.robot.jacobe(obs.q, frame=CAMERA_FRAME)
        qd, damping, cond, stopped = self.ibvs.joint_command(J_c, obs.q, v_c)
        return LawStep(qd, self.name,
                       {"error_px": e_norm, "gain": lam, "damping": damping, "cond": cond,
                        "at_limit": float(stopped),
                        "rotation_deg": math.degrees(theta), "gamma": gamma,
                        "phase": ROTATION if gamma < 0.5 else TRANSLATION,
                        "rotation_source": source})

    def _refused(self, obs: Observation, e_norm: float, reason: str) -> LawStep:
        """No command from these inputs: the servo holds with LAW_REFUSED and ``reason``."""
        return LawStep(np.zeros_like(obs.q), self.name, {"error_px": e_norm},
                       StatusCode.LAW_REFUSED, reason)
