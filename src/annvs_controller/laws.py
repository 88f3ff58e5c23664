"""Image-based visual servoing laws behind one interface: ``law.step(obs) -> joint velocity``.

Symbols follow the paper (Al-Junaid 2015) and Corke's book: ``s``/``s_star`` stacked point
features ``[u1, v1, ..., u8, v8]`` (pixels), ``e = s - s*`` (Eq. 3), ``L`` the stacked point
interaction matrix (Eq. 14, pixels per unit camera twist), ``J_c`` the 6x6 manipulator Jacobian
of the camera frame expressed in the camera frame (rows [v; ω]), ``lam`` the gain (1/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from annvs_msgs_py.defaults import GAIN, INTERACTION, JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.topics import CAMERA_FRAME

INTERACTIONS = ("current", "desired", "mean")


@dataclass
class Observation:
    """What a law sees at visual sample k (all arrays in target-point order)."""

    uv: np.ndarray  # 2xN current features, pixels
    uv_star: np.ndarray  # 2xN desired features, pixels
    depth: np.ndarray  # N current point depths, metres (camera frame Z)
    depth_star: np.ndarray  # N desired point depths, metres
    q: np.ndarray  # (6,) joint positions, rad
    dq_prev: np.ndarray  # (6,) previous joint change Δq_{k-1} = q_k - q_{k-1}, rad
    dt: float  # visual sample period, s
    e_dot: np.ndarray | None = None  # (2N,) target-motion term ∂ê/∂t (+ integral), px/s


class Law(Protocol):
    """A visual servoing law: the controller node does not know which one it runs."""

    name: str
    info: dict[str, float | str]

    def step(self, obs: Observation) -> np.ndarray:
        """Joint velocity command (6,) in rad/s for this observation."""
        ...


def feature_error(uv: np.ndarray, uv_star: np.ndarray) -> np.ndarray:
    """Eq. 3: e = f_c - f_d, the stacked 2N feature error [u1, v1, ...] in pixels."""
    return (np.asarray(uv) - np.asarray(uv_star)).T.ravel()


def interaction_matrix(
    camera, uv: np.ndarray, depth: np.ndarray, uv_star: np.ndarray, depth_star: np.ndarray,
    interaction: str = "current",
) -> np.ndarray:
    """Eq. 14: stacked point interaction matrix L (2N x 6, pixels per camera twist [v; ω]).

    ``interaction`` chooses where L is evaluated, as ViSP's vpServo: ``current`` (s, Z),
    ``desired`` (s*, Z*) or ``mean`` ((L + L*)/2).
    """
    if interaction == "current":
        return camera.visjac_p(uv, depth)
    if interaction == "desired":
        return camera.visjac_p(uv_star, depth_star)
    if interaction == "mean":
        return 0.5 * (camera.visjac_p(uv, depth) + camera.visjac_p(uv_star, depth_star))
    raise ValueError(f"interaction {interaction!r}: expected one of {INTERACTIONS}")


def ibvs_velocity(
    uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray, camera, gain: float,
    interaction: str = "current", depth_star: np.ndarray | None = None,
    e_dot: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 4: camera twist v = -λ · L⁺ · e, (6,) [m/s, rad/s] in the camera frame; with the
    target-motion term ``e_dot`` = ∂ê/∂t (2N, px/s) v = -L⁺ · (λ·e + ∂ê/∂t) (Chaumette &
    Hutchinson 2006, moving targets).

    ``depth_star`` (desired depths) is needed for the ``desired`` and ``mean`` interactions.
    """
    if depth_star is None:
        if interaction != "current":
            raise ValueError(f"interaction {interaction!r} needs depth_star")
        depth_star = depth
    L = interaction_matrix(camera, uv, depth, uv_star, depth_star, interaction)
    e = gain * feature_error(uv, uv_star)
    return -np.linalg.pinv(L) @ (e if e_dot is None else e + e_dot)


def adaptive_gain(e_norm: float, lam0: float, lam_inf: float, slope0: float) -> float:
    """ViSP's adaptive gain λ(‖e‖) = (λ0 - λ∞)·exp(-λ'0‖e‖/(λ0 - λ∞)) + λ∞ (1/s).

    λ0 is the gain at ‖e‖ = 0, λ∞ the gain far from the goal, λ'0 the slope at 0 (1/(s·px)).
    """
    if lam0 == lam_inf:
        return lam0
    return (lam0 - lam_inf) * np.exp(-slope0 * e_norm / (lam0 - lam_inf)) + lam_inf


def dls_solve(
    J: np.ndarray, v: np.ndarray, eps: float, lam_max: float
) -> tuple[np.ndarray, float, float]:
    """Damped least squares q̇ = Jᵀ(JJᵀ + λ²I)⁻¹v near singularities; (q̇, λ, cond(J)).

    Damping follows Nakamura & Hanafusa (1986) / Chiaverini (1997): λ² = 0 while the smallest
    singular value σ_min ≥ ε, else λ² = (1 - (σ_min/ε)²)·λ_max²: the exact inverse away from
    singularities and, for λ_max ≥ ε/√2 (the defaults), ‖q̇‖ ≤ ‖v‖/ε everywhere, at σ_min = 0 too.
    """
    U, S, Vt = np.linalg.svd(J)
    s_min = S[-1]
    lam2 = 0.0 if s_min >= eps else (1.0 - (s_min / eps) ** 2) * lam_max**2
    qd = Vt.T @ ((S / (S**2 + lam2)) * (U.T @ v))
    return qd, float(np.sqrt(lam2)), float(S[0] / max(s_min, 1e-300))


def saturate(qd: np.ndarray, qd_max: np.ndarray) -> np.ndarray:
    """Scale the whole joint-velocity vector so that |q̇_i| ≤ q̇max_i (direction is kept)."""
    ratio = np.max(np.abs(qd) / qd_max)
    return qd / ratio if ratio > 1.0 else qd


def limit_margin(q: np.ndarray, qd: np.ndarray, qlim: np.ndarray, margin: float) -> np.ndarray:
    """Zero the velocity of joints within ``margin`` rad of a limit that move towards it."""
    towards = ((q < qlim[0] + margin) & (qd < 0)) | ((q > qlim[1] - margin) & (qd > 0))
    return np.where(towards, 0.0, qd)


def joint_velocity(
    J_c: np.ndarray, v_c: np.ndarray, eps: float = 0.05, lam_max: float = 0.1
) -> tuple[np.ndarray, float, float]:
    """Eq. 12 (outer part): q̇ = J_θ(θ)⁻¹ · v_c, by damped least squares near singularities.

    ``J_c`` is the 6x6 Jacobian of the camera frame in the camera frame (rows [v; ω]),
    ``v_c`` the camera twist from Eq. 4 in the same frame; returns (q̇ rad/s, damping λ, cond).
    """
    return dls_solve(J_c, v_c, eps, lam_max)


@dataclass
class JacobianLaw:
    """Eq. 12: θ̇ = K_p · J_θ(θ)⁻¹ · L⁺ · (f_d - f_c), the classical joint-space IBVS law.

    ``robot`` provides ``jacobe(q, frame)`` and ``qlim``; ``camera`` provides ``visjac_p``.
    ``gain`` is λ (1/s); ``adaptive`` = (λ0, λ∞, λ'0) replaces it by ViSP's adaptive gain.
    The command is saturated as a whole vector to ``max_joint_velocity`` and joints within
    ``joint_margin`` of a limit do not move further towards it.
    """

    robot: object
    camera: object
    gain: float = GAIN
    interaction: str = INTERACTION
    max_joint_velocity: float | np.ndarray = MAX_JOINT_VELOCITY
    adaptive: tuple[float, float, float] | None = None
    joint_margin: float = JOINT_MARGIN
    eps: float = 0.05
    lam_max: float = 0.1
    frame: str = CAMERA_FRAME
    name: str = "jacobian"
    info: dict[str, float | str] = field(default_factory=dict)

    def __post_init__(self):
        if self.interaction not in INTERACTIONS:
            raise ValueError(f"interaction {self.interaction!r}: expected one of {INTERACTIONS}")
        self.qd_max = np.broadcast_to(np.asarray(self.max_joint_velocity, dtype=float), (6,))

    def step(self, obs: Observation) -> np.ndarray:
        e = feature_error(obs.uv, obs.uv_star)
        e_norm = float(np.linalg.norm(e))
        lam = self.gain if self.adaptive is None else adaptive_gain(e_norm, *self.adaptive)
        v_c = ibvs_velocity(obs.uv, obs.uv_star, obs.depth, self.camera, lam,
                            self.interaction, obs.depth_star, obs.e_dot)
        J_c = self.robot.jacobe(obs.q, frame=self.frame)
        qd, damping, cond = joint_velocity(J_c, v_c, self.eps, self.lam_max)
        qd = saturate(limit_margin(obs.q, qd, self.robot.qlim, self.joint_margin), self.qd_max)
        self.info = {"error_px": e_norm, "gain": lam, "damping": damping,
                     "cond": cond}
        return qd
