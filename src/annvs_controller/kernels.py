"""The control steps compiled with numba: the Jacobian law's Eq. 14, 4 and 12 in one call
(``jacobian_step``), the factored ANN's Eq. 15 in one (``factored_step``, with a vectorizing
``tanh``), the joint rules (``limit_and_saturate``), the target-motion filter's step
(``alpha_beta``), and the servo's elementwise helpers (``monomials`` for
``laws.InteractionRows``, ``in_image``).

Why: on 6x6 and 16x7 arrays a numpy call costs microseconds of dispatch for well under a
microsecond of arithmetic, so a numpy step is its calls' overhead (bench/peers.py,
docs/benchmarks.md). Here the arithmetic is loops and the linear algebra numba's
``np.linalg`` (LAPACK through SciPy: eigvalsh, solve, inv), for a 6 x n Jacobian
(n ≥ 6 joints), with the constants of a step in named structures (``TwistConsts``,
``JointConsts``, ``Net``: namedtuples, which numba caches, unlike a jitclass; the Jacobian
step takes its two's fields, unpacked: a namedtuple argument costs ~0.3 µs a field to unbox),
compiled once and cached beside this file (``cache=True``, no fast-math). One hand-written
routine stays, where the measured step needs it: ``eig_extremes`` (tridiagonal QL, Golub & Van
Loan 8.3) for the Jacobian step's two conditioning tests, LᵀL's and JJᵀ's (and the servo's
``scaled_condition``, each frame), 2.5 µs a step less
than ``np.linalg.eigvalsh``'s, which would put the PUMA's step above 1.25x ViSP's
(docs/benchmarks.md, "Any arm: the compiled steps for n joints"). Each kernel is the
compiled twin of one readable function, tested equal to it: ``jacobian_step`` of
``laws.JacobianLaw.reference_step`` (``tests/test_laws_fast.py``: to 1e-9),
``factored_step`` of ``ann.ANNLaw.reference_step``, ``limit_and_saturate`` of
``limits.JointLimits.apply``, ``alpha_beta`` of the numpy filter (bit for bit). The rare
ill-conditioned cases (cond(L) > 1e3, σ_min(J) < ε) are returned to the caller, which runs the
named functions themselves (pinv, damped least squares). Results come back as returned values
(codes, norms) and in the output arrays the caller passes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

L_COND2 = 1e-6
"""λ_min(LᵀL) / λ_max(LᵀL) above which Eq. 4 is solved by the normal equations (cond(L) < 1e3)."""
TWIST_OK, TWIST_ILL, JOINT_SINGULAR = 0, 1, 2  # codes of ``jacobian_step``
NONE = np.zeros(0)
"""An absent ``e_dot``: a kernel's array argument cannot be None."""


def contiguous(a: np.ndarray) -> np.ndarray:
    """``a`` C-contiguous (copied only if it is not), for a kernel's argument: a kernel compiles
    once per argument layout (~15 s each), and some callers pass transposed feature arrays."""
    return np.ascontiguousarray(a)


@njit(cache=True)
def monomials(pts: np.ndarray, depth: np.ndarray, uv: np.ndarray, uv_star: np.ndarray,
              B: np.ndarray) -> None:
    """Per point i, row i of ``B`` (N x 14): [1,u,v]⊗[1,u,v], [1,u,v]/Z, e_u, e_v at the points
    ``pts`` (2xN, px), depths (N, m), e = uv - uv_star (Eq. 3): times the 14x14 map
    ``laws._monomials_to_rows`` they give [L | e] (Eq. 14)."""
    for i in range(pts.shape[1]):
        u, v, z = pts[0, i], pts[1, i], depth[i]
        B[i, 0], B[i, 1], B[i, 2] = 1.0, u, v
        B[i, 3], B[i, 4], B[i, 5] = u, u * u, u * v
        B[i, 6], B[i, 7], B[i, 8] = v, v * u, v * v
        B[i, 9], B[i, 10], B[i, 11] = 1.0 / z, u / z, v / z
        B[i, 12], B[i, 13] = uv[0, i] - uv_star[0, i], uv[1, i] - uv_star[1, i]


@njit(cache=True)
def rows(pts: np.ndarray, depth: np.ndarray, uv: np.ndarray, uv_star: np.ndarray,
         C: np.ndarray, Le: np.ndarray) -> None:
    """[L | e] (2N x 7, rows u1, v1, u2, ...) into ``Le``: Eq. 14 at the points ``pts`` (2xN,
    px) and depths (N, m), Eq. 3 e = uv - uv_star, from each point's ``monomials`` times the
    14x14 map ``C`` (``laws._monomials_to_rows``)."""
    B = np.empty((pts.shape[1], 14))
    monomials(pts, depth, uv, uv_star, B)
    for i in range(pts.shape[1]):
        m = B[i]
        for c in range(7):
            su = sv = 0.0
            for r in range(14):
                su += m[r] * C[r, c]
                sv += m[r] * C[r, c + 7]
            Le[2 * i, c], Le[2 * i + 1, c] = su, sv


@njit(cache=True)
def in_image(uv: np.ndarray, depth: np.ndarray, visible: np.ndarray, w: float, h: float,
             seen: np.ndarray) -> bool:
    """Per point into ``seen``: visible, not behind (depth > 0, or NaN: unknown, a camera
    without depth) and inside the image w x h (px; NaN: False); True if every point is
    (``servo.in_image``)."""
    every = True
    for i in range(uv.shape[1]):
        u, v = uv[0, i], uv[1, i]
        seen[i] = visible[i] and not depth[i] <= 0 and 0 <= u < w and 0 <= v < h
        every = every and seen[i]
    return every


@njit(cache=True)
def law_rows(mode: int, uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray,
             depth_star: np.ndarray, C: np.ndarray, Le: np.ndarray) -> None:
    """[L | e] (``rows``) with L where ``interaction`` ``INTERACTIONS[mode]`` puts it: at
    (s, Z) (``current``), (s*, Z*) (``desired``) or their mean (``mean``)."""
    if mode == 0:
        rows(uv, depth, uv, uv_star, C, Le)
        return
    rows(uv_star, depth_star, uv, uv_star, C, Le)
    if mode == 2:
        tmp = np.empty_like(Le)
        rows(uv, depth, uv, uv_star, C, tmp)
        for r in range(Le.shape[0]):
            for c in range(6):
                Le[r, c] = 0.5 * (Le[r, c] + tmp[r, c])


@njit(cache=True)
def _householder(a: np.ndarray, e: np.ndarray, i: int) -> None:
    """Row i of ``tred2``: the Householder reflection that zeroes a[i, :i-1], accumulated into
    a, its off-diagonal element into e[i]."""
    h = scale = 0.0
    if i > 1:
        for k in range(i):
            scale += abs(a[i, k])
    if i == 1 or scale == 0.0:
        e[i] = a[i, i - 1]
        return
    for k in range(i):
        a[i, k] /= scale
        h += a[i, k] * a[i, k]
    f = a[i, i - 1]
    g = -math.sqrt(h) if f >= 0.0 else math.sqrt(h)
    e[i] = scale * g
    h -= f * g
    a[i, i - 1] = f - g
    f = 0.0
    for j in range(i):
        g = 0.0
        for k in range(j + 1):
            g += a[j, k] * a[i, k]
        for k in range(j + 1, i):
            g += a[k, j] * a[i, k]
        e[j] = g / h
        f += e[j] * a[i, j]
    hh = f / (h + h)
    for j in range(i):
        f = a[i, j]
        g = e[j] - hh * f
        e[j] = g
        for k in range(j + 1):
            a[j, k] -= f * e[k] + g * a[i, k]


@njit(cache=True)
def _ql_step(d: np.ndarray, e: np.ndarray, l: int, m: int) -> None:  # noqa: E741 (the book's)
    """One implicit QL step with a Wilkinson shift on the block l..m of the tridiagonal
    matrix (diagonal d, off-diagonal e; ``tqli``'s inner sweep)."""
    g = (d[l + 1] - d[l]) / (2.0 * e[l])
    r = math.hypot(g, 1.0)
    g = d[m] - d[l] + e[l] / (g + (r if g >= 0.0 else -r))
    s = c = 1.0
    p = 0.0
    for i in range(m - 1, l - 1, -1):
        f, b = s * e[i], c * e[i]
        r = math.hypot(f, g)
        e[i + 1] = r
        if r == 0.0:  # recover from underflow
            d[i + 1] -= p
            e[m] = 0.0
            return
        s, c = f / r, g / r
        g = d[i + 1] - p
        r = (d[i] - g) * s + 2.0 * c * b
        p = s * r
        d[i + 1] = g + p
        g = c * r - b
    d[l] -= p
    e[l] = g
    e[m] = 0.0


@njit(cache=True)
def eig_extremes(S: np.ndarray) -> tuple[float, float]:
    """(λ_min, λ_max) of a symmetric n x n matrix (on a copy): Householder reduction to
    tridiagonal form, then the implicit QL algorithm (Numerical Recipes' ``tred2`` and ``tqli``
    without eigenvectors, the method of LAPACK's dsterf): backward stable, every eigenvalue
    within a few ε‖S‖."""
    a = S.copy()
    n = a.shape[0]
    d, e = np.empty(n), np.empty(n)
    for i in range(n - 1, 0, -1):  # tred2
        _householder(a, e, i)
    for i in range(n):
        d[i] = a[i, i]
    for i in range(1, n):  # tqli
        e[i - 1] = e[i]
    e[n - 1] = 0.0
    eps = np.finfo(np.float64).eps
    for l in range(n):  # noqa: E741 (the book's name)
        for _iteration in range(60):
            m = l
            while m < n - 1 and abs(e[m]) > eps * (abs(d[m]) + abs(d[m + 1])):
                m += 1
            if m == l:
                break
            _ql_step(d, e, l, m)
    lo = hi = d[0]
    for i in range(1, n):
        lo, hi = min(lo, d[i]), max(hi, d[i])
    return lo, hi


@njit(cache=True)
def gram(J: np.ndarray) -> np.ndarray:
    """JᵀJ (n x n) of J (m x n); J·Jᵀ is ``gram(J.T)``."""
    n = J.shape[1]
    G = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(J.shape[0]):
                s += J[k, i] * J[k, j]
            G[i, j] = G[j, i] = s
    return G


@njit(cache=True)
def adaptive_gain(e_norm: float, lam0: float, lam_inf: float, slope0: float) -> float:
    """ViSP's adaptive gain λ(‖e‖) = (λ0 - λ∞)·exp(-λ'0‖e‖/(λ0 - λ∞)) + λ∞ (1/s).

    λ0 is the gain at ‖e‖ = 0, λ∞ the gain far from the goal, λ'0 the slope at 0 (1/(s·px)).
    """
    if lam0 == lam_inf:
        return lam0
    return (lam0 - lam_inf) * math.exp(-slope0 * e_norm / (lam0 - lam_inf)) + lam_inf


@njit(cache=True)
def limit_and_saturate(q: np.ndarray, qd: np.ndarray, limits: np.ndarray) -> int:
    """``limits.JointLimits.apply`` on qd in place, ``limits`` its ``packed`` rows (lo, hi,
    q̇max): joints below lo moving down or above hi moving up stop, then the vector is scaled
    to |q̇_i| ≤ q̇max_i; returns how many joints stopped (``JointLimits.stopped``)."""
    lo, hi, qd_max = limits[0], limits[1], limits[2]
    ratio, stopped = 0.0, 0
    for i in range(qd.shape[0]):
        if (q[i] < lo[i] and qd[i] < 0.0) or (q[i] > hi[i] and qd[i] > 0.0):
            qd[i] = 0.0
            stopped += 1
        ratio = max(ratio, abs(qd[i]) / qd_max[i])
    if ratio > 1.0:
        for i in range(qd.shape[0]):
            qd[i] = qd[i] / ratio
    return stopped


class JointConsts(NamedTuple):
    """The joint side of a compiled step, fixed for a law: ``limits`` (3 x n,
    ``JointLimits.packed``), ``eps2`` (ε², rad²: below it σ_min(J)² is the damped case),
    ``qlim`` (2 x n, rad, the arm's limits) and ``avoidance`` ((ρ, ρ1, λ_tune) of
    ``limits.joint_limit_avoidance``, or empty: none)."""

    limits: np.ndarray
    eps2: float
    qlim: np.ndarray
    avoidance: np.ndarray


@njit(cache=True)
def _sigmoid(x: float) -> float:
    """ViSP's activation 1/(1 + exp(-12x + 6)) of x in [0, 1]."""
    return 1.0 / (1.0 + math.exp(-12.0 * x + 6.0))


@njit(cache=True)
def joint_limit_avoidance(J: np.ndarray, S: np.ndarray, q: np.ndarray, qd: np.ndarray,
                          qlim: np.ndarray, rho: float, rho1: float, lam_tune: float
                          ) -> np.ndarray:
    """``limits.joint_limit_avoidance``'s compiled twin, its null-space projector
    P = I - Jᵀ(JJᵀ)⁻¹J from ``S`` = JJᵀ (6x6) by a solve."""
    n = J.shape[1]
    P = np.eye(n) - J.T @ np.linalg.solve(S, J)
    q2 = np.zeros(n)
    for i in range(n):
        span = qlim[1, i] - qlim[0, i]
        l0_lo, l0_hi = qlim[0, i] + rho * span, qlim[1, i] - rho * span
        l1_lo, l1_hi = l0_lo - rho * rho1 * span, l0_hi + rho * rho1 * span
        if l0_lo <= q[i] <= l0_hi:
            continue
        g = -1.0 if q[i] < l0_lo else 1.0
        if not abs(P[i, i]) > 0.0:  # the joint does not move in the null space
            continue
        b = min(abs(qd[i]) / abs(P[i, i]), 1.0)
        if q[i] < l1_lo or q[i] > l1_hi:
            w = 1.0
        elif q[i] > l0_hi:
            w = _sigmoid((q[i] - l0_hi) / (l1_hi - l0_hi))
        else:
            w = _sigmoid((q[i] - l0_lo) / (l1_lo - l0_lo))
        for k in range(n):
            q2[k] -= w * (1.0 + lam_tune) * b * g * P[k, i]
    return q2


@njit(cache=True)
def joint_step(J: np.ndarray, v_c: np.ndarray, q: np.ndarray, qd: np.ndarray,
               limits: np.ndarray, eps2: float, qlim: np.ndarray,
               avoidance: np.ndarray) -> tuple[float, int]:
    """Eq. 12's outer part, q̇ = J⁺v_c (J the 6 x n camera-frame Jacobian, rows [v; ω], n ≥ 6:
    J⁻¹ for 6 joints, Jᵀ(JJᵀ)⁻¹ the least-norm solution for more, plus the joint-limit task in
    J's null space where ``avoidance`` asks, and solved again without the joints it would move
    past a limit while 6 others remain: clamped) into ``qd``, then ``limit_and_saturate``;
    returns (cond(J), the joints held at a limit), or (0.0, 0) (``qd`` to be overwritten) where
    σ_min(J)², or the clamped J's, < eps2 (``laws.dls_solve``'s case: the caller's
    ``JacobianLaw.joint_command``). cond from the eigenvalues of JJᵀ (6x6, full rank for any n:
    JᵀJ is singular for 7). The last four arguments are a ``JointConsts``'s
    fields (``*consts``: a namedtuple argument costs ~0.3 µs a field to unbox, its fields
    ~0.1)."""
    S = gram(J.T)
    w_lo, w_hi = eig_extremes(S)
    if not w_lo >= eps2:
        return 0.0, 0
    if J.shape[1] == 6:
        qd[:] = np.linalg.solve(J, v_c)
    else:
        qd[:] = J.T @ np.linalg.solve(S, v_c)
        if avoidance.size:
            qd += joint_limit_avoidance(J, S, q, qd, qlim, avoidance[0], avoidance[1],
                                        avoidance[2])
    held = 0
    if J.shape[1] > 6:
        towards = _towards_limit(q, qd, limits)
        held = towards.sum()
        if not held <= J.shape[1] - 6:
            held = 0  # fewer than 6 left: the margin stops them (limit_and_saturate)
    if held:
        Jc = J.copy()
        Jc[:, towards] = 0.0
        Sc = gram(Jc.T)
        if not np.linalg.eigvalsh(Sc)[0] >= eps2:
            return 0.0, 0
        qd[:] = Jc.T @ np.linalg.solve(Sc, v_c)
    stopped = limit_and_saturate(q, qd, limits)
    return math.sqrt(w_hi / w_lo), stopped + held


@njit(cache=True)
def _towards_limit(q: np.ndarray, qd: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """``limits.towards_limit``: the joints below lo moving down or above hi moving up
    (``limits``: ``JointLimits.packed``)."""
    return ((q < limits[0]) & (qd < 0.0)) | ((q > limits[1]) & (qd > 0.0))


@njit(cache=True)
def normal_equations(Le: np.ndarray, G: np.ndarray, b: np.ndarray) -> float:
    """LᵀL into G (6x6) and Lᵀe into b (6,) from [L | e] (2N x 7, ``rows``); returns ‖e‖."""
    ee = 0.0
    for r in range(Le.shape[0]):
        er = Le[r, 6]
        ee += er * er
        for i in range(6):
            b[i] += Le[r, i] * er
            for j in range(i, 6):
                G[i, j] += Le[r, i] * Le[r, j]
    for i in range(6):
        for j in range(i):
            G[i, j] = G[j, i]
    return math.sqrt(ee)


class TwistConsts(NamedTuple):
    """The image side of ``jacobian_step``, fixed for a law: ``mode`` (``law_rows``), ``C``
    (14x14, ``laws.rows_map``) and ``adaptive_gains`` ((λ0, λ∞, λ'0), or empty: a constant
    gain)."""

    mode: int
    C: np.ndarray
    adaptive_gains: np.ndarray


@njit(cache=True)
def jacobian_step(uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray,
                  depth_star: np.ndarray, e_dot: np.ndarray, lam: float, adaptive: bool,
                  J: np.ndarray, q: np.ndarray, qd: np.ndarray, v_c: np.ndarray, mode: int,
                  C: np.ndarray, adaptive_gains: np.ndarray, limits: np.ndarray, eps2: float,
                  qlim: np.ndarray, avoidance: np.ndarray
                  ) -> tuple[int, float, float, float, int]:
    """Eq. 12 with Eq. 4 and Eq. 14 (``laws.JacobianLaw.step``): [L | e] (``law_rows``), then
    v_c = -(LᵀL)⁻¹Lᵀ(λe + ∂ê/∂t) (``e_dot``, px/s, empty for none) by the normal equations
    into ``v_c`` (camera frame, m/s and rad/s) and q̇ = J⁺v_c (``joint_step``) into ``qd``
    (rad/s).

    λ is ``lam``, or ViSP's adaptive gain of ‖e‖ with ``adaptive`` (``adaptive_gains``). The
    arguments from ``mode`` on are a ``TwistConsts``'s fields, then a ``JointConsts``'s. Returns
    (code, ‖e‖ px, λ, cond(J), joints stopped at a limit): ``TWIST_OK`` (all written),
    ``TWIST_ILL`` (cond(L) > 1e3: nothing written; Eq. 4 is the caller's, by
    ``ibvs_velocity``) or ``JOINT_SINGULAR`` (σ_min(J)² < eps2: q̇ not written, cond 0; the
    caller's, by ``dls_solve``).
    """
    Le = np.empty((2 * uv.shape[1], 7))
    law_rows(mode, uv, uv_star, depth, depth_star, C, Le)
    G, b = np.zeros((6, 6)), np.zeros(6)
    e_norm = normal_equations(Le, G, b)
    if adaptive:
        lam = adaptive_gain(e_norm, adaptive_gains[0], adaptive_gains[1], adaptive_gains[2])
    w_lo, w_hi = eig_extremes(G)
    if not w_lo > L_COND2 * w_hi:
        return TWIST_ILL, e_norm, lam, 0.0, 0
    for i in range(6):
        b[i] *= lam
    if e_dot.size:
        for r in range(Le.shape[0]):
            for i in range(6):
                b[i] += Le[r, i] * e_dot[r]
    v_c[:] = -np.linalg.solve(G, b)
    cond, stopped = joint_step(J, v_c, q, qd, limits, eps2, qlim, avoidance)
    return (TWIST_OK if cond > 0 else JOINT_SINGULAR), e_norm, lam, cond, stopped


@njit(cache=True)
def _layer(W: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """y += Wᵀx, W stored (inputs, outputs): column by column, so the inner loop vectorizes;
    four columns a pass (y read and written once for four; the additions in the same order)."""
    n, m = W.shape
    j = 0
    while j + 4 <= n:
        x0, x1, x2, x3 = x[j], x[j + 1], x[j + 2], x[j + 3]
        for i in range(m):
            y[i] = (((y[i] + W[j, i] * x0) + W[j + 1, i] * x1)
                    + W[j + 2, i] * x2) + W[j + 3, i] * x3
        j += 4
    for k in range(j, n):
        xk = x[k]
        for i in range(m):
            y[i] += W[k, i] * xk


LN2_HI, LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
"""ln 2 in two parts (fdlibm's): n·LN2_HI is exact for the n of ``tanh``."""
INV_LN2 = 1.44269504088896338700e+00
ROUND = 6755399441055744.0
"""1.5·2⁵²: ``(z + ROUND) - ROUND`` is z rounded to an integer (0 <= z < 2⁵¹), in floats."""
TANH_ONE = 19.1
"""tanh(x) rounds to 1 for x >= 19.1."""
EXPM1 = tuple(1.0 / math.factorial(k) for k in range(13, 0, -1))
"""Taylor coefficients of expm1, highest first: degree 13 is exact to 1e-17 on |r| <= ln2/2."""


@njit(cache=True, error_model="numpy")
def tanh(h: np.ndarray) -> None:
    """h = tanh(h) in place, within 3 ULP of ``np.tanh`` (tested, ``tests/test_ann_fast``);
    NaN, ±inf and ±0 kept. Why not ``math.tanh``: that is a libm call per element, 256 of them
    a ``factored_step`` (its depths' MLP) and a large part of it; this is arithmetic only and
    vectorizes.

    With a = min(|x|, 19.1), m = expm1(-2a) (n = round(2a/ln2), r = -2a + n ln2, expm1(r) by
    its Taylor polynomial, m = 2⁻ⁿ expm1(r) + (2⁻ⁿ - 1)), tanh(a) = -m / (2 + m), no
    cancellation for small a; 2⁻ⁿ (n <= 56) from six exact halvings, no integer conversion.
    """
    c13, c12, c11, c10, c9, c8, c7, c6, c5, c4, c3, c2, c1 = EXPM1
    for i in range(h.shape[0]):
        x = h[i]
        a = abs(x)
        a = TANH_ONE if a > TANH_ONE else a
        n = (2.0 * a * INV_LN2 + ROUND) - ROUND
        r = (-2.0 * a + n * LN2_HI) + n * LN2_LO
        p = c13
        for c in (c12, c11, c10, c9, c8, c7, c6, c5, c4, c3, c2, c1):
            p = c + r * p
        p = r * p
        f = 1.0  # 2⁻ⁿ
        for b in (32.0, 16.0, 8.0, 4.0, 2.0, 1.0):
            big = n >= b
            f = f * (1.0 / 2.0 ** b) if big else f
            n = n - b if big else n
        m = f * p + (f - 1.0)
        h[i] = math.copysign(abs(m) / (2.0 + m), x)


@njit(cache=True)
def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M·v for a small matrix M (r x c) and vector v (c,)."""
    y = np.zeros(M.shape[0])
    for i in range(M.shape[0]):
        s = 0.0
        for j in range(M.shape[1]):
            s += M[i, j] * v[j]
        y[i] = s
    return y


class Net(NamedTuple):
    """The ``factored`` network's tensors for the compiled steps (``ann.MLP.net``), weights
    stored (inputs, outputs) for ``_layer``: Ĵ_θ's ``jacobe_w`` (products x 36, row-major 6x6)
    on the ``jacobe_features`` at ``kept``, its damping ``dls`` (ε, λ_max), ρ̂'s MLP (``W1`` ...
    ``b3``), ``interaction_w`` (9 x 12, ``b.L``: Eq. 14's features to L̂), ``roll`` (u0, v0,
    1, or zeros: no roll, ``roll_canonical``), ``lam_dt`` (-λ·dt) and ``mu`` (L̂ᵀL̂'s damping
    μ)."""

    jacobe_w: np.ndarray
    kept: np.ndarray
    dls: np.ndarray
    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    W3: np.ndarray
    b3: np.ndarray
    interaction_w: np.ndarray
    roll: np.ndarray
    lam_dt: float
    mu: float


@njit(cache=True)
def mlp(net: Net, x: np.ndarray, y: np.ndarray) -> None:
    """y = W3ᵀ·tanh(W2ᵀ·tanh(W1ᵀ·x + b1) + b2) + b3: the four layers of Eq. 15
    (``ann.MLP.factor``), ρ̂ of ``net``."""
    h1, h2 = net.b1.copy(), net.b2.copy()
    _layer(net.W1, x, h1)
    tanh(h1)
    _layer(net.W2, h1, h2)
    tanh(h2)
    y[:] = net.b3
    _layer(net.W3, h2, y)


@njit(cache=True)
def jacobe_features(q: np.ndarray) -> np.ndarray:
    """``ann.jacobe_features`` of one q (n,), rad: (1, sin q2, cos q2) ⊗ ... ⊗ (1, sin qn, cos qn)
    (3^(n-1),), qn's factor fastest."""
    f = np.empty(3 ** (q.shape[0] - 1))
    f[0] = 1.0
    n = 1
    for j in range(1, q.shape[0]):
        sj, cj = math.sin(q[j]), math.cos(q[j])
        for i in range(n - 1, -1, -1):  # in place, from the end: f[3i + k] = f[i]·(1, s, c)[k]
            fi = f[i]
            f[3 * i], f[3 * i + 1], f[3 * i + 2] = fi, fi * sj, fi * cj
        n *= 3
    return f


@njit(cache=True)
def dls_inverse(J: np.ndarray, eps: float, lam_max: float) -> np.ndarray:
    """``laws.dls_inverse`` of a square J: J⁻¹ where σ_min(J) ≥ ε, else (JᵀJ + λ²I)⁻¹Jᵀ
    (= V·diag(σ/(σ² + λ²))·Uᵀ), λ from σ_min² = JᵀJ's smallest eigenvalue."""
    G = gram(J)
    w_lo = np.linalg.eigvalsh(G)[0]
    if w_lo >= eps * eps:
        return np.linalg.inv(J)
    lam2 = (1.0 - max(w_lo, 0.0) / (eps * eps)) * lam_max * lam_max
    return np.linalg.solve(G + lam2 * np.eye(J.shape[0]), J.T)


@njit(cache=True)
def interaction(s: np.ndarray, rho: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``ann.MLP.interaction``: L̂ (2N x 6) = each point's (1, u, v, u², uv, v², ρ, ρu, ρv)
    (``ann.interaction_features``) times W (9 x 12, stored (inputs, outputs)) for the features
    s (2N, px) and inverse depths ρ (N, 1/m)."""
    n = rho.shape[0]
    L, phi = np.zeros((2 * n, 6)), np.empty(9)
    for i in range(n):
        u, v, r = s[2 * i], s[2 * i + 1], rho[i]
        phi[0], phi[1], phi[2], phi[3], phi[4] = 1.0, u, v, u * u, u * v
        phi[5], phi[6], phi[7], phi[8] = v * v, r, r * u, r * v
        for k in range(9):
            f = phi[k]
            for c in range(6):
                L[2 * i, c] += W[k, c] * f
                L[2 * i + 1, c] += W[k, c + 6] * f
    return L


@njit(cache=True)
def roll_canonical(s: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``ann.roll_canonical`` of the stacked features s (2N, px) about ``axis`` (3,: u0, v0, and 1,
    or 0 for s as it is), into a new array."""
    out = s.copy()
    n = s.shape[0] // 2
    if axis[2] == 0.0:
        return out
    cu, cv = 0.0, 0.0
    for i in range(n):
        cu += s[2 * i]
        cv += s[2 * i + 1]
    du, dv = s[0] - cu / n, s[1] - cv / n
    r = math.sqrt(du * du + dv * dv)
    if not r > 0.0:
        return out
    c, sn, u0, v0 = du / r, dv / r, axis[0], axis[1]
    for i in range(n):
        u, v = s[2 * i] - u0, s[2 * i + 1] - v0
        out[2 * i] = (c * u + sn * v) + u0
        out[2 * i + 1] = (c * v - sn * u) + v0
    return out


@njit(cache=True)
def learned_jacobe(q: np.ndarray, net: Net) -> np.ndarray:
    """The ``factored`` network's learned camera-frame Jacobian Ĵ_θ(q) (6n,, row-major 6 x n):
    ``net.jacobe_w`` over the ``jacobe_features`` at ``net.kept`` (``ann.FactoredMLP.jacobe``)."""
    f = jacobe_features(q)
    g = np.empty(net.kept.shape[0])
    for i in range(g.shape[0]):
        g[i] = f[net.kept[i]]
    J = np.zeros(net.jacobe_w.shape[1])
    _layer(net.jacobe_w, g, J)
    return J


@njit(cache=True)
def scaled_condition(J: np.ndarray, length: float) -> float:
    """``singularity.scaled_jacobian_condition``'s compiled twin: σ_max/σ_min of
    diag(I3/``length``, I3)·J (6 x n, n ≥ 6) as √(λ_max/λ_min) of its 6x6 Gram matrix
    J_s·J_sᵀ (full rank for any n ≥ 6 joints: JᵀJ is singular for n = 7); NaN for a non-finite
    J, inf where λ_min is not above its rounding (6ε·λ_max: a condition number beyond ~10⁷, far
    past any threshold)."""
    Js = J.copy()
    for i in range(3):
        for j in range(J.shape[1]):
            Js[i, j] /= length
    if not np.isfinite(Js).all():
        return np.nan
    lo, hi = eig_extremes(gram(Js.T))
    if not hi > 0.0 or lo <= 6.0 * np.finfo(np.float64).eps * hi:
        return np.inf
    return math.sqrt(hi / lo)


@njit(cache=True)
def b_factor(s: np.ndarray, net: Net) -> np.ndarray:
    """The ``factored`` network's B(s) = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ (6 x 2N, of the stacked
    features s, px: ρ̂ the ``mlp`` at the features ``roll_canonical`` by ``net.roll``, L̂ its
    ``interaction`` by ``net.interaction_w``, one solve): ``ann.FactoredMLP.b``."""
    rho = np.empty(s.shape[0] // 2)
    mlp(net, roll_canonical(s, net.roll), rho)
    L = interaction(s, rho, net.interaction_w)
    B = np.linalg.solve(gram(L) + net.mu * np.eye(6), L.T)
    B *= net.lam_dt
    return B


@njit(cache=True)
def factors(q: np.ndarray, s: np.ndarray, net: Net) -> tuple[np.ndarray, np.ndarray]:
    """The ``factored`` network's A(q) = Ĵ_θ(q)⁻¹ (6x6, a 6-joint arm's: ``dls_inverse`` of
    ``learned_jacobe``, damping ``net.dls``) and B(s) (``b_factor``): ``ann.MLP.factors_at``."""
    J = learned_jacobe(q, net)
    B = b_factor(s, net)
    return dls_inverse(J.reshape(6, 6), net.dls[0], net.dls[1]), B


@njit(cache=True)
def pattern_x(uv: np.ndarray, uv_star: np.ndarray, q: np.ndarray, dq_prev: np.ndarray,
              e_dot: np.ndarray, x: np.ndarray) -> float:
    """``ann.pattern_input`` into ``x`` (3·2N + 2n: [s, s - s*, q, Δq_{k-1}, ∂ê/∂t], ``e_dot``
    empty for zeros) of features uv, uv_star (2 x N, px) and q, dq_prev (n, rad); returns ‖e‖."""
    n, nq = uv.shape[1], q.shape[0]
    nf = 2 * n
    e_norm = 0.0
    for i in range(n):
        for k in range(2):
            x[2 * i + k] = uv[k, i]
            e = uv[k, i] - uv_star[k, i]
            x[nf + 2 * i + k] = e
            e_norm += e * e
    x[2 * nf:2 * nf + nq] = q
    x[2 * nf + nq:2 * nf + 2 * nq] = dq_prev
    if e_dot.size:
        x[2 * nf + 2 * nq:] = e_dot
    else:
        x[2 * nf + 2 * nq:] = 0.0
    return math.sqrt(e_norm)


@njit(cache=True)
def in_bounds(x: np.ndarray, bounds: np.ndarray) -> bool:
    """|x - mid| <= half for every input (``ann.MLP.outside``'s test; NaN: outside),
    ``bounds`` = (mid, half)."""
    for i in range(x.shape[0]):  # noqa: SIM110 (a loop, not a generator: compiled)
        if not abs(x[i] - bounds[0, i]) <= bounds[1, i]:
            return False
    return True


@njit(cache=True)
def factored_twist(uv: np.ndarray, uv_star: np.ndarray, q: np.ndarray, dq_prev: np.ndarray,
                   e_dot: np.ndarray, bounds: np.ndarray, net: Net, lam: float, g: float,
                   rate: float, x: np.ndarray, v_c: np.ndarray) -> tuple[bool, float]:
    """The ``factored`` network's step on a redundant arm (n > 6 joints, ``ann.ANNLaw.step``)
    up to its camera twist: x (``pattern_x``), the bounds test (``in_bounds``; False:
    ``v_c`` not written), then v_c = g·B(s)·z·``rate`` (m/s, rad/s; z = e + ∂ê/∂t/λ), which
    the Jacobian law's joint rules turn into q̇ with Ĵ_θ (``joint_step``); returns (in bounds,
    ‖e‖ px)."""
    nf = 2 * uv.shape[1]
    e_norm = pattern_x(uv, uv_star, q, dq_prev, e_dot, x)
    if not in_bounds(x, bounds):
        return False, e_norm
    z = x[nf:2 * nf] + x[x.shape[0] - nf:] / lam
    v_c[:] = matvec(b_factor(x[:nf], net), z)
    v_c *= g * rate
    return True, e_norm


@njit(cache=True)
def factored_step(uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray, q: np.ndarray,
                  dq_prev: np.ndarray, e_dot: np.ndarray, bounds: np.ndarray, net: Net,
                  lam: float, g: float, rate: float, refine: int, lam_dt: float, C: np.ndarray,
                  J: np.ndarray, limits: np.ndarray, x: np.ndarray,
                  qd: np.ndarray) -> tuple[bool, float]:
    """Eq. 15 with the ``factored`` network (``ann.ANNLaw.step``): q̇ (rad/s) into ``qd``;
    returns (whether every input lies in ``bounds``, ‖e‖ px). An input is out of bounds
    (``ann.MLP.outside``, q̇ not written) unless |x - mid| <= half, ``bounds`` = (mid, half).

    x (60,) = [s, s - s*, q, Δq_{k-1}, ∂ê/∂t] (``ann.pattern_input``; ``e_dot`` empty for zeros),
    Δq = g·A(q)·B(s)·z with z = e + ∂ê/∂t/λ (the factors A and B of ``net``:
    ``factors``),
    then ``refine`` corrections Δq += g·A·B·(z + L·J·Δq/(λ·dt)) (``ann.model_residual``; L from
    ``rows`` at the features and ``depth``, J the camera-frame Jacobian), q̇ = Δq·``rate``,
    then ``limit_and_saturate`` (``limits``: ``limits.JointLimits.packed``).
    """
    nf = 2 * uv.shape[1]
    e_norm = pattern_x(uv, uv_star, q, dq_prev, e_dot, x)
    if not in_bounds(x, bounds):
        return False, e_norm
    A, B = factors(q, x[:nf], net)
    z = x[nf:2 * nf] + x[2 * nf + 12:] / lam
    dq = matvec(A, matvec(B, z))
    if g != 1.0:
        dq *= g
    if refine:
        Le = np.empty((nf, 7))
        rows(uv, depth, uv, uv_star, C, Le)
        L = Le[:, :6]
        for _ in range(refine):
            w = z + matvec(L, matvec(J, dq)) / lam_dt
            step = matvec(A, matvec(B, w))
            dq = dq + (step if g == 1.0 else g * step)
    qd[:] = dq * rate
    limit_and_saturate(q, qd, limits)
    return True, e_norm


@njit(cache=True)
def factored_motion(uv: np.ndarray, q: np.ndarray, dq: np.ndarray, net: Net, lam_dt: float,
                    min_ratio: float, out: np.ndarray) -> bool:
    """Eq. 2 as the ``factored`` network models it (``ann.NetworkFeatureMotion.reference``):
    δe = -λ·dt·M⁺·δq into ``out`` (2N, px) for the joint change ``dq`` (6, rad), M = A(q)·B(s)
    (6 x 2N, the factors of ``net`` as in ``factored_step``) and M⁺ = Mᵀ(MMᵀ)⁻¹ by a
    solve; False (``out`` not written) where MMᵀ's eigenvalues lie further apart
    than 1/``min_ratio``, or are not finite."""
    nf = 2 * uv.shape[1]
    s = np.empty(nf)
    for i in range(uv.shape[1]):
        s[2 * i], s[2 * i + 1] = uv[0, i], uv[1, i]
    A, B = factors(q, s, net)
    M = np.zeros((6, nf))
    for i in range(6):
        for k in range(6):
            for j in range(nf):
                M[i, j] += A[i, k] * B[k, j]
    S = gram(M.T)  # M·Mᵀ
    if not np.isfinite(S).all():
        return False
    w = np.linalg.eigvalsh(S)
    if not w[0] > min_ratio * w[-1]:
        return False
    y = np.linalg.solve(S, dq)
    for j in range(nf):
        acc = 0.0
        for i in range(6):
            acc += M[i, j] * y[i]
        out[j] = -lam_dt * acc
    return True


@njit(cache=True)
def alpha_beta(e: np.ndarray, de_own: np.ndarray, dt: float, e_hat: np.ndarray,
               rate: np.ndarray, accel: np.ndarray, alpha: float, beta: float,
               gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of ``tracking.TargetRateEstimator.update``'s α-β(-γ) filter, element by element
    with its operations in its order (bit-identical): the new (ê, ∂ê/∂t, ∂²ê/∂t²), px, px/s,
    px/s²."""
    n = e.shape[0]
    e_new, rate_new, accel_new = np.empty(n), np.empty(n), np.empty(n)
    half_dt2, k_rate, k_accel = 0.5 * dt * dt, beta / dt, 2 * gamma / (dt * dt)
    for i in range(n):
        e_pred = e_hat[i] + de_own[i] + dt * rate[i] + half_dt2 * accel[i]
        innovation = e[i] - e_pred
        e_new[i] = e_pred + alpha * innovation
        rate_new[i] = rate[i] + dt * accel[i] + k_rate * innovation
        accel_new[i] = accel[i] + k_accel * innovation
    return e_new, rate_new, accel_new
