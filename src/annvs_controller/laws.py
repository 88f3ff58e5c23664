"""Image-based visual servoing laws behind one interface: ``law.step(obs) -> LawStep``.

Symbols follow the paper (Al-Junaid 2015) and Corke's book: ``s``/``s_star`` stacked point
features ``[u1, v1, ..., u8, v8]`` (pixels), ``e = s - s*`` (Eq. 3), ``L`` the stacked point
interaction matrix (Eq. 14, pixels per unit camera twist), ``J_c`` the 6x6 manipulator Jacobian
of the camera frame expressed in the camera frame (rows [v; ω]), ``lam`` the gain (1/s).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol

import numpy as np

from annvs_controller import kernels
from annvs_controller.kernels import NONE, adaptive_gain, contiguous
from annvs_controller.limits import JointLimits, joint_limit_avoidance, towards_limit
from annvs_controller.tracking import own_motion_change
from annvs_msgs_py.defaults import GAIN, INTERACTION, JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.status import StatusCode
from annvs_msgs_py.topics import CAMERA_FRAME, N_POINTS

INTERACTIONS = ("current", "desired", "mean")
MIN_POINTS = 4
"""The fewest image points a law servos on: L (2N x 6) has rank 6 from 3 points, but 3 points
have up to 4 poses that image them alike (P3P); a square's 4 corners (one tag) are the fewest in
use."""
LAW_POINTS: dict[str, int | None] = {"jacobian": None, "epipolar": 8, "ann": N_POINTS}
"""The image points each law servos on (``Law.points``; None: any from ``MIN_POINTS``): the
epipolar law's 8-point geometry and the network's inputs take 8, not coplanar."""
NEEDS = {"epipolar": "the 8-point fundamental matrix", "ann": "the network's input"}


def law_refusal(law: str, points: np.ndarray) -> str:
    """Why ``law`` (``LAW_POINTS``) cannot servo on a target of these points (3xN, target
    frame), '' if it can: what a start-up tool, which knows the target, refuses in one line (the
    servo, which sees features only, refuses another count, ``Servo.set_desired``)."""
    n, need = points.shape[1], LAW_POINTS[law]
    if n < MIN_POINTS:
        return f"{n} target points: every law needs {MIN_POINTS} or more"
    centred = points - points.mean(axis=1, keepdims=True)
    flat = bool(np.linalg.svd(centred, compute_uv=False)[2] < 1e-6)  # on one plane, to 1 µm
    if need is None or (n == need and not flat):
        return ""
    return (f"the {law} law needs {need} target points, not coplanar ({NEEDS[law]}); this "
            f"target has {n} {'coplanar points' if flat else 'points'}: use the jacobian law")


@dataclass
class Observation:
    """What a law sees at visual sample k (all arrays in target-point order)."""

    uv: np.ndarray  # 2xN current features, pixels
    uv_star: np.ndarray  # 2xN desired features, pixels
    depth: np.ndarray  # N current point depths, metres (camera frame Z)
    depth_star: np.ndarray  # N desired point depths, metres
    q: np.ndarray  # (n,) joint positions, rad
    dq_prev: np.ndarray  # (n,) previous joint change Δq_{k-1} = q_k - q_{k-1}, rad
    dt: float  # visual sample period, s
    e_dot: np.ndarray | None = None  # (2N,) target-motion term ∂ê/∂t (+ integral), px/s
    gain: float | None = None  # λ (1/s) for this step instead of the law's own (tracking_gain)


class LawStep(NamedTuple):
    """What a law returns for one observation: the joint velocity ``qd`` (n,) rad/s, ``code``
    (``SERVOING``, or ``LAW_REFUSED`` with ``reason`` when it refuses its inputs: the servo then
    holds), ``source`` (the law that computed ``qd``: its own name, or "fallback") and the
    numbers it reports on the status (``values``: error_px, and e.g. gain, cond, damping).
    A NamedTuple: immutable, and made in a fraction of a frozen dataclass's time, which counts
    against a compiled step."""

    qd: np.ndarray
    source: str
    values: dict[str, float]
    code: StatusCode = StatusCode.SERVOING
    reason: str = ""


class Law(Protocol):
    """A visual servoing law: the controller node does not know which one it runs.
    ``feature_motion(uv, depth, q, dq)`` is the law's own model of Eq. 2 over one frame, the
    feature change δe (2N, px) that a joint change dq (n, rad) makes about that state (the
    servo passes the mean of the two frames' features, depths and joint positions), or None
    where it has none: the servo's target-motion estimate (``tracking``) subtracts it. A law
    without it (or None) has no such model: the servo's estimate of ∂e/∂t then stays zero.
    ``camera_jacobian(q)`` is its model of the camera Jacobian J_c (6 x n, camera frame), which the
    servo's singularity handling conditions; without it (or None) the servo takes the robot
    model's. ``points``: the number of image points it servos on (None: any, from
    ``MIN_POINTS``): the epipolar law's 8-point geometry and the network's inputs take 8."""

    name: str
    points: ClassVar[int | None]
    feature_motion: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                             np.ndarray | None]
    camera_jacobian: Callable[[np.ndarray], np.ndarray] | None

    def step(self, obs: Observation) -> LawStep:
        """The joint velocity command for this observation, and why it holds if it does."""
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


def dls_solve(
    J: np.ndarray, v: np.ndarray, eps: float, lam_max: float
) -> tuple[np.ndarray, float, float]:
    """Damped least squares q̇ = Jᵀ(JJᵀ + λ²I)⁻¹v near singularities; (q̇, λ, cond(J)). J is
    m x n, n ≥ m: the least-norm q̇ for a redundant arm (J⁺v where undamped).

    Damping follows Nakamura & Hanafusa (1986) / Chiaverini (1997): λ² = 0 while the smallest
    singular value σ_min ≥ ε, else λ² = (1 - (σ_min/ε)²)·λ_max²: the exact inverse away from
    singularities and, for λ_max ≥ ε/√2 (the defaults), ‖q̇‖ ≤ ‖v‖/ε everywhere, at σ_min = 0 too.
    """
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    s_min = S[-1]
    lam2 = 0.0 if s_min >= eps else (1.0 - (s_min / eps) ** 2) * lam_max**2
    qd = Vt.T @ ((S / (S**2 + lam2)) * (U.T @ v))
    return qd, float(np.sqrt(lam2)), float(S[0] / max(s_min, 1e-300))


def dls_inverse(J: np.ndarray, eps: float, lam_max: float) -> np.ndarray:
    """The matrix of ``dls_solve``: J⁺_λ = V·diag(σ/(σ² + λ²))·Uᵀ (the exact inverse for a
    well-conditioned square J), λ as in ``dls_solve``; J (n, n) or a stack (K, n, n)."""
    U, S, Vt = np.linalg.svd(J)
    s_min = S[..., -1:]
    lam2 = np.where(s_min >= eps, 0.0, (1.0 - (s_min / eps) ** 2) * lam_max**2)
    return (np.swapaxes(Vt, -1, -2) * (S / (S**2 + lam2))[..., None, :]) @ np.swapaxes(U, -1, -2)


def joint_velocity(
    J_c: np.ndarray, v_c: np.ndarray, eps: float = 0.05, lam_max: float = 0.1
) -> tuple[np.ndarray, float, float]:
    """Eq. 12 (outer part): q̇ = J_θ(θ)⁻¹ · v_c, by damped least squares near singularities.

    ``J_c`` is the 6 x n Jacobian of the camera frame in the camera frame (rows [v; ω]; J⁻¹ is
    J⁺ for a redundant arm, n > 6),
    ``v_c`` the camera twist from Eq. 4 in the same frame; returns (q̇ rad/s, damping λ, cond).
    """
    return dls_solve(J_c, v_c, eps, lam_max)


AVOIDANCE = (0.1, 0.3, 0.7)
"""ViSP's (ρ, ρ1, λ_tune) of ``limits.joint_limit_avoidance``: the safe band 10 % of a joint's
range from each limit, fully active 3 % nearer, 70 % more than the primary's rate."""


@dataclass
class JacobianLaw:
    """Eq. 12: θ̇ = K_p · J_θ(θ)⁻¹ · L⁺ · (f_d - f_c), the classical joint-space IBVS law.

    ``robot`` provides ``jacobe(q, frame)`` (6 x n, n ≥ 6 joints) and ``qlim``; ``camera``
    provides ``visjac_p``, ``K`` and ``pp`` (read once, at construction). ``gain`` is λ (1/s);
    ``adaptive`` = (λ0, λ∞, λ'0) replaces it by ViSP's adaptive gain; an observation's ``gain``
    replaces both for that step. On a redundant arm (n > 6) J_θ⁻¹ is J_θ⁺ and, with
    ``joint_limit_avoidance``, ``limits.joint_limit_avoidance`` moves it in J_θ's null space
    (``AVOIDANCE``); a 6-joint arm has none. The command gets the joint rules of
    ``limits.JointLimits`` (``joint_margin``, ``max_joint_velocity``); the joints they stop at
    a limit are the status value ``at_limit``.
    """

    robot: object
    camera: object
    gain: float = GAIN
    interaction: str = INTERACTION
    max_joint_velocity: float | np.ndarray = MAX_JOINT_VELOCITY
    adaptive: tuple[float, float, float] | None = None
    joint_margin: float = JOINT_MARGIN
    joint_limit_avoidance: bool = True
    eps: float = 0.05
    lam_max: float = 0.1
    frame: str = CAMERA_FRAME
    name: str = "jacobian"
    points: ClassVar[int | None] = LAW_POINTS["jacobian"]

    def __post_init__(self):
        if self.interaction not in INTERACTIONS:
            raise ValueError(f"interaction {self.interaction!r}: expected one of {INTERACTIONS}")
        self.limits = JointLimits.of(self.robot.qlim, self.joint_margin, self.max_joint_velocity)
        self._avoid = self.joint_limit_avoidance and self.robot.qlim.shape[1] > 6
        # Constants of the compiled step (the camera is read here, once).
        self._twist = kernels.TwistConsts(
            INTERACTIONS.index(self.interaction), rows_map(self.camera),
            np.array(self.adaptive if self.adaptive is not None else (), float))
        self.joint_consts = kernels.JointConsts(
            self.limits.packed, self.eps**2 * (1.0 + 1e-9), contiguous(self.robot.qlim),
            np.array(AVOIDANCE if self._avoid else (), float))
        self.feature_motion = ModelFeatureMotion(self.robot, self.camera)
        self.camera_jacobian = functools.partial(self.robot.jacobe, frame=self.frame)

    def _gain(self, obs: Observation, e_norm: float) -> float:
        """λ of this step (1/s): the observation's, else the constant or the adaptive gain."""
        if obs.gain is not None:
            return obs.gain
        return self.gain if self.adaptive is None else adaptive_gain(e_norm, *self.adaptive)

    def joint_command(self, J: np.ndarray, q: np.ndarray, v_c: np.ndarray
                       ) -> tuple[np.ndarray, float, float, int]:
        """Eq. 12's outer part and the joint rules, readable, for the camera twist ``v_c`` (6,)
        at q: (q̇ rad/s, damping, cond(J), joints stopped at a limit)."""
        qd, damping, cond = joint_velocity(J, v_c, self.eps, self.lam_max)
        if self._avoid:
            qd = qd + joint_limit_avoidance(J, q, qd, self.robot.qlim, *AVOIDANCE)
        held = towards_limit(q, qd, self.limits.lo, self.limits.hi)
        stopped = int(held.sum())
        if 0 < stopped <= J.shape[1] - 6:  # a redundant arm's task without them (clamped)
            qd, damping, _ = joint_velocity(np.where(held, 0.0, J), v_c, self.eps, self.lam_max)
            qd[held] = 0.0  # exactly (the SVD leaves rounding in a zero column's rate)
            stopped += self.limits.stopped(q, qd)
        return self.limits.apply(q, qd), damping, cond, stopped

    def step(self, obs: Observation) -> LawStep:
        """``reference_step`` fused and compiled (``kernels.jacobian_step``), equal to it to
        ~1e-13: [L | e] (Eq. 14, Eq. 3) from per-point monomials; Eq. 4 by a 6x6 solve of the
        normal equations instead of pinv(L); Eq. 12 by a solve with cond(J) from the
        eigenvalues of JJᵀ. Where L is ill-conditioned (cond(L) > 1e3) Eq. 4 is
        ``ibvs_velocity`` itself, where σ_min(J) < ε Eq. 12 is ``joint_velocity`` (damped), both
        followed by the same joint rules. No validation: the inputs must be finite, depths
        > 0 (the servo checks them)."""
        lam = self.gain if obs.gain is None else obs.gain
        J = self.robot.jacobe(obs.q, self.frame)
        qd, v_c = np.empty(J.shape[1]), np.empty(6)
        depth_star = obs.depth if obs.depth_star is None else obs.depth_star
        code, e_norm, lam, cond, stopped = kernels.jacobian_step(
            contiguous(obs.uv), contiguous(obs.uv_star), obs.depth, depth_star,
            NONE if obs.e_dot is None else obs.e_dot, lam,
            obs.gain is None and self.adaptive is not None, J, obs.q, qd, v_c, *self._twist,
            *self.joint_consts)
        damping = 0.0
        if code == kernels.TWIST_ILL:
            v_c = ibvs_velocity(obs.uv, obs.uv_star, obs.depth, self.camera, lam,
                                self.interaction, obs.depth_star, obs.e_dot)
            cond, stopped = kernels.joint_step(J, v_c, obs.q, qd, *self.joint_consts)
        if not cond > 0:  # σ_min(J) < ε
            qd, damping, cond, stopped = self.joint_command(J, obs.q, v_c)
        return LawStep(qd, self.name, {"error_px": e_norm, "gain": lam, "damping": damping,
                                       "cond": cond, "at_limit": float(stopped)})

    def reference_step(self, obs: Observation) -> LawStep:
        """Eq. 12 as the composition of the named functions (Eq. 3, 4, 14, DLS, the null-space
        task, limits)."""
        e = feature_error(obs.uv, obs.uv_star)
        e_norm = float(np.linalg.norm(e))
        lam = self._gain(obs, e_norm)
        v_c = ibvs_velocity(obs.uv, obs.uv_star, obs.depth, self.camera, lam,
                            self.interaction, obs.depth_star, obs.e_dot)
        J_c = self.robot.jacobe(obs.q, frame=self.frame)
        qd, damping, cond, stopped = self.joint_command(J_c, obs.q, v_c)
        return LawStep(qd, self.name, {"error_px": e_norm, "gain": lam, "damping": damping,
                                       "cond": cond, "at_limit": float(stopped)})


class InteractionRows:
    """[L | e] (2N x 7, rows u1, v1, u2, ...) for one camera: Eq. 14 at features uv (2xN, px)
    and depths (N, m), and Eq. 3, by one numpy matmul of the compiled ``kernels.monomials``
    with ``rows_map``. Why a numpy matmul beside ``interaction_matrix`` and the compiled
    ``kernels.rows``: the servo's target-motion term uses it, and its BLAS rounding keeps the
    dataset's patterns bit for bit (the compiled sum moved them by up to 1e-11 px)."""

    def __init__(self, camera):
        self._C = rows_map(camera)
        self._n = 0

    def __call__(self, uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """[L | e], a view of a buffer that the next call overwrites."""
        if uv.shape[1] != self._n:
            self._n = n = uv.shape[1]
            self._B = np.zeros((n, 14))  # per point: [1,u,v]⊗[1,u,v], [1,u,v]/Z, e_u, e_v
            self._A = np.zeros((n, 14))  # per point: L_u (6), e_u, L_v (6), e_v
            self._Le = self._A.reshape(2 * n, 7)
        uv = contiguous(uv)
        kernels.monomials(uv, depth, uv, contiguous(uv_star), self._B)
        np.matmul(self._B, self._C, out=self._A)
        return self._Le


class ModelFeatureMotion:
    """A model-based law's ``feature_motion``: ``tracking.own_motion_change`` with L (Eq. 14)
    at features uv (2xN, px) and depths (N, m) by ``InteractionRows`` and J_c(q) from
    ``robot.jacobe`` (Pinocchio), camera frame. ``ann.NetworkFeatureMotion`` is the network's,
    with neither."""

    def __init__(self, robot, camera):
        self.robot, self._rows = robot, InteractionRows(camera)

    def __call__(self, uv: np.ndarray, depth: np.ndarray, q: np.ndarray,
                 dq: np.ndarray) -> np.ndarray:
        """δe (2N,) px of the joint change ``dq`` (6,) rad at the state (uv, depth, q)."""
        L = self._rows(uv, uv, depth)[:, :6]
        return own_motion_change(L, self.robot.jacobe(q, CAMERA_FRAME), dq)


def rows_map(camera) -> np.ndarray:
    """The 14x14 map from a point's monomials to its rows of [L | e] for ``camera``'s
    intrinsics (``_monomials_to_rows``)."""
    return _monomials_to_rows(camera.K[0, 0], camera.K[1, 1], *camera.pp)


def _monomials_to_rows(fu: float, fv: float, u0: float, v0: float) -> np.ndarray:
    """14x14 map from a point's monomials (``kernels.rows``) to its rows of [L | e].

    Monomials: [1,u,v]⊗[1,u,v] (index 3i+j), then 1/Z, u/Z, v/Z, then e_u, e_v; output: the
    u row of L (6), e_u, the v row of L (6), e_v. L is Eq. 14 (``CentralCamera.visjac_p``) with
    x = (u - u0)/fu, y = (v - v0)/fv expanded into these monomials.
    """
    a, b, c, d = 1.0 / fu, -u0 / fu, 1.0 / fv, -v0 / fv  # x = a u + b, y = c v + d
    one, u, v, uu, uv, vv, iz, uz, vz, eu, ev = 0, 1, 2, 4, 5, 8, 9, 10, 11, 12, 13
    C = np.zeros((14, 14))
    for row, col, k in (
        (iz, 0, -fu),  # -fu/Z
        (uz, 2, fu * a), (iz, 2, fu * b),  # fu x/Z
        (uv, 3, fu * a * c), (u, 3, fu * a * d), (v, 3, fu * b * c), (one, 3, fu * b * d),
        (uu, 4, -fu * a * a), (u, 4, -2 * fu * a * b), (one, 4, -fu * (1 + b * b)),
        (v, 5, fu * c), (one, 5, fu * d),  # fu y
        (eu, 6, 1.0),
        (iz, 8, -fv),  # -fv/Z
        (vz, 9, fv * c), (iz, 9, fv * d),  # fv y/Z
        (vv, 10, fv * c * c), (v, 10, 2 * fv * c * d), (one, 10, fv * (1 + d * d)),
        (uv, 11, -fv * a * c), (u, 11, -fv * a * d), (v, 11, -fv * b * c), (one, 11, -fv * b * d),
        (u, 12, -fv * a), (one, 12, -fv * b),  # -fv x
        (ev, 13, 1.0),
    ):
        C[row, col] = k
    return C
