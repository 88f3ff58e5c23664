"""Singularity handling by the condition number of the camera Jacobian (MoveIt Servo's rule).

Near a singularity a damped IBVS law does not slow down: the joint velocities it asks for grow
until the servo's saturation (``max_joint_velocity``) scales them, and the arm rushes through
(or flips its wrist) at full speed. MoveIt Servo instead scales the command by how close the
arm is to a singularity, measured by the condition number of its Jacobian
(``velocityScalingFactorForSingularity`` in moveit_servo/src/utils/common.cpp), and halts above
a hard stop. This module is that rule, ROS-free, in two pure functions:

``scaled_jacobian_condition(J, length)``: cond(diag(I3/ℓ, I3) · J) for the camera-frame
Jacobian J = [v; ω] (``Puma560.jacobe(q, CAMERA_FRAME)``). Its linear rows are in m/s per rad/s
and its angular rows in rad/s per rad/s, so the plain condition number depends on the unit of
length; dividing the linear rows by a length ℓ (``singularity_length``, the target's depth:
at depth ℓ a camera translation of ℓ moves the image about as much as a rotation of 1 rad) makes
the rows comparable, and the number a property of the image motion rather than of metres.

``singularity_scale(cond_now, cond_next, lower, hard, multiplier)``: the command's velocity
scale in [0, 1] and its ``StatusCode``. Below ``lower`` the command is untouched. Between
``lower`` and ``hard`` it is scaled by 1 − (c − lower)/(upper − lower), upper = ``hard`` when
the command moves towards the singularity and lower + (hard − lower)·``multiplier`` when it
moves away (leaving is slowed less). Above ``hard`` a command towards the singularity halts.

Two differences from MoveIt, both on purpose:

* The direction. MoveIt takes the last left singular vector u_min of J, fixes its sign by
  stepping along it and checking that the condition number rises, and calls a Cartesian command
  "towards" when it has a positive dot product with that vector. That tests only the command's
  component along one direction of the *linearised* map, and the sign fix is itself a finite
  step along u_min, not along the command. Here the caller evaluates the condition number one
  control period ahead along the actual joint command, cond_next = cond(J(q + q̇·dt)), and
  "towards" means cond_next > cond_now: the quantity the rule is about, along the motion that
  will happen, with no sign ambiguity and no pseudo-inverse.
* Above the hard stop MoveIt halts whatever the direction, so an arm that got there (by
  overshoot, by a target that moved, by a start near the singularity) can never servo out of
  it: its users report being stuck (moveit/moveit2 issues 3288 and 3350). Here a command that
  moves away stays allowed above the hard stop, at the leaving band's value at the hard stop,
  the floor 1 − 1/``multiplier``.

Rank loss (σ_min = 0 to machine precision) gives an infinite condition number. The scale is
continuous in c for either direction; only the direction switch jumps (as MoveIt's).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from annvs_msgs_py.status import StatusCode


def scaled_jacobian_condition(J: np.ndarray, length: float) -> float:
    """σ_max/σ_min of diag(I3/``length``, I3) · ``J`` (J: 6×n, rows [v (m/s); ω (rad/s)], n ≥ 6;
    ``length`` > 0, m); ``inf`` when σ_min vanishes to machine precision (rank loss).

    The SVD's singular values, not ``np.linalg.cond``, so that rank loss is an explicit ``inf``
    rather than a huge finite number or a division warning."""
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != 6 or J.shape[1] < 6:
        raise ValueError(f"J must be 6 x n with n >= 6, got shape {J.shape}")
    if not (length > 0 and math.isfinite(length)):
        raise ValueError(f"length must be positive and finite, got {length}")
    if not np.all(np.isfinite(J)):
        return math.nan
    s = np.linalg.svd(np.vstack((J[:3] / length, J[3:])), compute_uv=False)
    if s[0] == 0.0 or s[-1] <= s[0] * max(J.shape) * np.finfo(float).eps:
        return math.inf
    return float(s[0] / s[-1])


def singularity_scale(
    cond_now: float, cond_next: float, lower: float, hard: float, multiplier: float,
) -> tuple[float, StatusCode]:
    """The velocity scale in [0, 1] for a command at condition number ``cond_now`` that would
    reach ``cond_next`` one period ahead, and its code (module docstring):

    * ``cond_now`` ≤ ``lower``: 1, ``SERVOING``;
    * moving towards (``cond_next`` > ``cond_now``, or ``cond_next`` not finite):
      1 − (c − lower)/(hard − lower), ``DECELERATE_FOR_APPROACHING_SINGULARITY``, below
      ``hard``; 0, ``HALT_FOR_SINGULARITY``, at or above it;
    * moving away (``cond_next`` ≤ ``cond_now``): 1 − (c − lower)/((hard − lower)·multiplier),
      ``DECELERATE_FOR_LEAVING_SINGULARITY``, with c clipped at ``hard``: above the hard stop
      the command keeps the floor 1 − 1/multiplier (MoveIt halts it; its arms get stuck).

    A ``cond_now`` that is NaN (a non-finite Jacobian) halts. Thresholds: 1 ≤ lower < hard,
    multiplier ≥ 1 (1: leaving is slowed as approaching, and halts at the hard stop as well).
    """
    if not (1.0 <= lower < hard and multiplier >= 1.0):
        raise ValueError(f"need 1 <= lower < hard and multiplier >= 1, got lower {lower}, "
                         f"hard {hard}, multiplier {multiplier}")
    if math.isnan(cond_now):
        return 0.0, StatusCode.HALT_FOR_SINGULARITY
    if cond_now <= lower:
        return 1.0, StatusCode.SERVOING
    towards = not math.isfinite(cond_next) or cond_next > cond_now
    if towards:
        if cond_now >= hard:
            return 0.0, StatusCode.HALT_FOR_SINGULARITY
        return (1.0 - (cond_now - lower) / (hard - lower),
                StatusCode.DECELERATE_FOR_APPROACHING_SINGULARITY)
    c = min(cond_now, hard)
    return (1.0 - (c - lower) / ((hard - lower) * multiplier),
            StatusCode.DECELERATE_FOR_LEAVING_SINGULARITY)


HALT_SHARE = 0.01  # above the hard stop, less than this share of the command left: a halt
GRADIENT_STEP = 1e-5  # rad: the finite difference of ``condition_gradient``


def condition_gradient(cond_at: Callable[[np.ndarray], float], q: np.ndarray,
                       cond: float) -> np.ndarray:
    """∂cond/∂q (per rad) at q by forward differences of ``cond_at`` (``cond`` = cond_at(q))."""
    g = np.empty(q.size)
    for i in range(q.size):
        x = q.copy()
        x[i] += GRADIENT_STEP
        g[i] = (cond_at(x) - cond) / GRADIENT_STEP
    return g


def singularity_command(qd: np.ndarray, grad: np.ndarray, cond: float, lower: float,
                        hard: float, multiplier: float) -> tuple[np.ndarray, float, StatusCode]:
    """The joint command ``qd`` near a singularity: (command, its share of ``qd``'s norm, code).

    Splits ``qd`` into its part along ``grad`` = ∂cond/∂q that raises the condition number and
    the rest, which leaves it unchanged to first order, and scales each by
    ``singularity_scale``'s rule: the rising part as approaching (0 above the hard stop), the
    rest as leaving (never below 1 − 1/multiplier). A command whose rising part is all there is
    above the hard stop halts (``HALT_SHARE``). Why not MoveIt's scaling of the whole command:
    a visual servo has no operator to steer it away; at the PUMA's wrist (q5 → 0) the law's
    command is mostly joints 4 and 6 turning against each other (cond does not change with
    them) plus a little of q5 towards 0: with the rising part removed the arm turns its wrist
    around the singularity at |q5| ≈ 0.09 instead of stopping at it (bench/singularity.py)."""
    approach, code = singularity_scale(cond, math.inf, lower, hard, multiplier)
    if code == StatusCode.SERVOING:
        return qd, 1.0, code
    leave, _ = singularity_scale(cond, 0.0, lower, hard, multiplier)
    rate = float(grad @ qd)
    if math.isnan(cond) or not np.isfinite(grad).all():  # at rank loss: no direction known
        return np.zeros_like(qd), 0.0, StatusCode.HALT_FOR_SINGULARITY
    if rate <= 0:
        return qd * leave, leave, StatusCode.DECELERATE_FOR_LEAVING_SINGULARITY
    rising = rate / float(grad @ grad) * grad
    rest = qd - rising
    norm = float(np.linalg.norm(qd))
    if approach == 0 and np.linalg.norm(rest) <= HALT_SHARE * norm:
        return np.zeros_like(qd), 0.0, StatusCode.HALT_FOR_SINGULARITY
    out = approach * rising + leave * rest
    return out, float(np.linalg.norm(out)) / norm, StatusCode.DECELERATE_FOR_APPROACHING_SINGULARITY
