"""The scalar parts of ``Simulator.step`` compiled with numba: everything between its two
Pinocchio calls (RNEA for the servo, ABA for the plant).

Each kernel does, joint by joint, the IEEE operations of the array form in
``annvs_sim.simulator``'s docstring in the same order (numba compiles without fast-math, so no
operation is fused or reordered): trajectories stay bit-identical (``test_simulator_golden``).
Why: in Python these six-joint loops cost ~29 µs a physics step against 6 µs for the two
Pinocchio calls (2026-12-17); compiled, a kernel call costs under a microsecond. Compiled once
and cached beside this file (``cache=True``). Units: rad, rad/s, rad/s^2, N m, s.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def demand(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, moving: bool,
           still: bool, kp: float, kd: float, lag: float, a: np.ndarray) -> None:
    """Step 2, the servo's acceleration demand ``a`` (in place), and ``q_ref`` updated: q for
    a moving joint, held for a stopped one; ``e = q_ref - q`` clipped to ``lag``."""
    for i in range(6):
        p, r, v = q[i], qd_ref[i], qd[i]
        if moving:  # every joint moving: velocity loop only
            q_ref[i] = p
            a[i] = kd * (r - v)
            continue
        if not still and r != 0.0:  # stopped joints hold q_ref, moving ones follow q
            q_ref[i] = p
        e = q_ref[i] - p
        e = -lag if e < -lag else lag if e > lag else e
        a[i] = kp * e - kd * v if still else kp * e + kd * (r - v)


@njit(cache=True)
def torques(rnea: np.ndarray, tau_f: np.ndarray, tau_max: np.ndarray, tau: np.ndarray,
            u: np.ndarray) -> bool:
    """Step 2, the servo's torque ``tau = RNEA - tau_f`` and the plant's ``u = tau + tau_f``
    (in place); True if some ``|tau|`` passes ``tau_max``."""
    over = False
    for i in range(6):
        x = rnea[i] - tau_f[i]
        tau[i] = x
        u[i] = x + tau_f[i]
        over = over or abs(x) > tau_max[i]
    return over


@njit(cache=True)
def integrate(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, dt: float, lo: np.ndarray,
              hi: np.ndarray, friction: bool, b: np.ndarray, cm: np.ndarray, cd: np.ndarray,
              inv_vc: float, tau_f: np.ndarray) -> bool:
    """Steps 4 and 5: semi-implicit Euler on q, qd (in place) and, with friction, the next
    step's ``tau_f`` from the new qd; True if some joint is past its limit (or NaN)."""
    out = False
    for i in range(6):
        v = qd[i] + qdd[i] * dt
        p = q[i] + v * dt
        qd[i], q[i] = v, p
        out = out or not lo[i] <= p <= hi[i]
        if friction:
            c = v * inv_vc
            c = -1.0 if c < -1.0 else 1.0 if c > 1.0 else c
            tau_f[i] = b[i] * v + cm[i] * c + cd[i] * abs(c)
    return out


@njit(cache=True)
def friction_torque(qd: np.ndarray, b: np.ndarray, cm: np.ndarray, cd: np.ndarray,
                    inv_vc: float, tau_f: np.ndarray) -> None:
    """``tau_f = b qd + cm c + cd |c|``, ``c = clip(qd inv_vc, -1, 1)`` (in place)."""
    for i in range(6):
        c = qd[i] * inv_vc
        c = -1.0 if c < -1.0 else 1.0 if c > 1.0 else c
        tau_f[i] = b[i] * qd[i] + cm[i] * c + cd[i] * abs(c)
