"""The scalar parts of ``Simulator.step`` compiled with numba: everything between its two
Pinocchio calls (RNEA for the servo, ABA for the plant), two calls a physics step.

Each kernel does, joint by joint, the IEEE operations of the array form in
``annvs_sim.simulator``'s docstring in the same order (numba compiles without fast-math, so no
operation is fused or reordered): trajectories stay bit-identical (``test_simulator_golden``).
Why: in Python these per-joint loops cost several times the two Pinocchio calls of a physics
step (bench/sim_rtf.py); compiled, a kernel call's cost is mostly its arguments' unboxing: so
the state is one (9, n) array ``s`` (rows ``Q`` … ``TAU_F``, n joints), the constants one
(6, n) array ``c`` (rows ``LO`` … ``CD``) and the gains one array ``par`` (``KP`` …
``INV_VC``). Compiled once and cached beside this file (``cache=True``).
Units: rad, rad/s, rad/s^2, N m, s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Q, QD, QDD, TAU, Q_REF, QD_REF, A, U, TAU_F = range(9)
"""Rows of the state ``s``: q, qd, qdd, the servo's torque, q_ref, qd_ref, the servo's
acceleration demand, the plant's torque, the friction torque."""
LO, HI, TAU_MAX, B, CM, CD = range(6)
"""Rows of the constants ``c``: joint limits, torque limits, friction coefficients."""
KP, KD, LAG, DT, INV_VC = range(5)
"""Entries of ``par``: servo gains, ``max_lag``, ``dt``, ``1 / coulomb_velocity``."""


@njit(cache=True)
def demand(s: np.ndarray, moving: bool, still: bool, par: np.ndarray) -> None:
    """Step 2, the servo's acceleration demand ``s[A]`` (in place), and ``q_ref`` updated: q for
    a moving joint, held for a stopped one; ``e = q_ref - q`` clipped to ``lag``."""
    kp, kd, lag = par[KP], par[KD], par[LAG]
    for i in range(s.shape[1]):
        p, r, v = s[Q, i], s[QD_REF, i], s[QD, i]
        if moving:  # every joint moving: velocity loop only
            s[Q_REF, i] = p
            s[A, i] = kd * (r - v)
            continue
        if not still and r != 0.0:  # stopped joints hold q_ref, moving ones follow q
            s[Q_REF, i] = p
        e = s[Q_REF, i] - p
        e = -lag if e < -lag else lag if e > lag else e
        s[A, i] = kp * e - kd * v if still else kp * e + kd * (r - v)


@njit(cache=True)
def torques(s: np.ndarray, rnea: np.ndarray, c: np.ndarray) -> bool:
    """Step 2, the servo's torque ``tau = RNEA - tau_f`` and the plant's ``u = tau + tau_f``
    (in place); True if some ``|tau|`` passes ``tau_max``."""
    over = False
    for i in range(s.shape[1]):
        x = rnea[i] - s[TAU_F, i]
        s[TAU, i] = x
        s[U, i] = x + s[TAU_F, i]
        over = over or abs(x) > c[TAU_MAX, i]
    return over


@njit(cache=True)
def saturate(s: np.ndarray, rnea0: np.ndarray, c: np.ndarray) -> None:
    """Step 2's torque saturation: the servo's demand qdd* scaled as a whole, which keeps the
    direction of the joint motion (clipping joints one by one would let the coupling drive the
    others past their target). With the bias ``b = rnea0 - tau_f`` (``rnea0`` the RNEA at zero
    acceleration: gravity, Coriolis) and ``d = tau - b`` (= M qdd*), the largest ``0 <= s <= 1``
    with ``|b + s d| <= tau_max`` for every joint (the first of the smallest ratios, as Python's
    ``min``; 0 if the bias alone is past a limit); ``tau = clip(b + s d)``, ``u = tau + tau_f``.
    """
    x = np.empty(s.shape[1])
    d = np.empty(s.shape[1])
    lowest = 0.0
    for i in range(s.shape[1]):
        x[i] = rnea0[i] - s[TAU_F, i]
        d[i] = s[TAU, i] - x[i]
        r = (math.copysign(c[TAU_MAX, i], d[i]) - x[i]) / d[i] if d[i] != 0 else math.inf
        if i == 0 or r < lowest:
            lowest = r
    lowest = 0.0 if lowest < 0.0 else lowest  # < 0: the bias alone is past the limit
    lowest = 1.0 if lowest > 1.0 else lowest
    for i in range(s.shape[1]):
        m = c[TAU_MAX, i]
        t = x[i] + lowest * d[i]
        t = -m if t < -m else m if t > m else t
        s[TAU, i] = t
        s[U, i] = t + s[TAU_F, i]


@njit(cache=True)
def integrate(s: np.ndarray, qdd: np.ndarray, c: np.ndarray, par: np.ndarray, friction: bool,
              moving: bool, still: bool, then_demand: bool) -> bool:
    """Steps 4 and 5: ``s[QDD] = qdd``, semi-implicit Euler on q, qd (in place) and, with
    friction, the next step's ``tau_f`` from the new qd; True if some joint is past its limit
    (or NaN). Else, with ``then_demand``, the next step's ``demand`` (its reference done)."""
    dt = par[DT]
    out = False
    for i in range(s.shape[1]):
        s[QDD, i] = qdd[i]
        v = s[QD, i] + qdd[i] * dt
        p = s[Q, i] + v * dt
        s[QD, i], s[Q, i] = v, p
        out = out or not c[LO, i] <= p <= c[HI, i]
    if friction:
        friction_torque(s, c, par)
    if then_demand and not out:
        demand(s, moving, still, par)
    return out


@njit(cache=True)
def friction_torque(s: np.ndarray, c: np.ndarray, par: np.ndarray) -> None:
    """``tau_f = b qd + cm x + cd |x|``, ``x = clip(qd inv_vc, -1, 1)`` (in place)."""
    inv_vc = par[INV_VC]
    for i in range(s.shape[1]):
        x = s[QD, i] * inv_vc
        x = -1.0 if x < -1.0 else 1.0 if x > 1.0 else x
        s[TAU_F, i] = c[B, i] * s[QD, i] + c[CM, i] * x + c[CD, i] * abs(x)
