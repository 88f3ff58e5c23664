"""The control steps compiled with numba: the Jacobian law's Eq. 14, 4 and 12 in one call
(``jacobian_step``), the factored ANN's Eq. 15 in one (``factored_step``, with a vectorizing
``tanh``), the joint rules (``limit_and_saturate``), the target-motion filter's step
(``alpha_beta``), and the servo's elementwise helpers (``monomials`` for
``laws.InteractionRows``, ``in_image``).

Why: on 6x6 and 16x7 arrays a numpy or LAPACK call costs microseconds of dispatch for well
under a microsecond of arithmetic, so a numpy step is its calls' overhead (bench/peers.py,
docs/benchmarks.md). Here the same arithmetic is plain loops (6x6 Cholesky, LU with partial
pivoting, tridiagonal QL eigenvalues: textbook algorithms, Golub & Van Loan 4.2, 3.4, 8.3),
compiled once and cached beside this file (``cache=True``, no fast-math). Each kernel is the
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

import numpy as np
from numba import njit

L_COND2 = 1e-6
"""λ_min(LᵀL) / λ_max(LᵀL) above which Eq. 4 is solved by the normal equations (cond(L) < 1e3)."""
TWIST_OK, TWIST_ILL, JOINT_SINGULAR = 0, 1, 2  # codes of ``jacobian_step``
NONE = np.zeros(0)
"""An absent ``e_dot`` or adaptive gain: a kernel's array argument cannot be None."""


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
    """JᵀJ (n x n) of J (m x n)."""
    n = J.shape[1]
    G = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(J.shape[0]):
                s += J[k, i] * J[k, j]
            G[i, j] = G[j, i] = s
    return G


@njit(cache=True, error_model="numpy")
def cholesky(S: np.ndarray, shift: float, R: np.ndarray) -> bool:
    """The Cholesky factor R (upper, n x n, zeros below) of S - shift·I, S symmetric: RᵀR;
    returns whether every pivot was > 0 (S - shift·I positive definite; NaN: False). A pivot
    <= 0 leaves NaN or inf in R (numpy's error model: no exception)."""
    n = S.shape[0]
    definite = True
    for j in range(n):
        d = S[j, j] - shift
        for k in range(j):
            d -= R[k, j] * R[k, j]
        definite = definite and d > 0.0
        R[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = S[j, i]
            for k in range(j):
                s -= R[k, j] * R[k, i]
            R[j, i] = s / R[j, j]
    return definite


@njit(cache=True)
def cholesky_columns(R: np.ndarray, X: np.ndarray) -> None:
    """X = (RᵀR)⁻¹X in place for every column of X (n x m), R ``cholesky``'s factor: RᵀY = X,
    then RX = Y, row by row (the inner loops run along the columns)."""
    n, m = X.shape
    for i in range(n):
        for k in range(i):
            f = R[k, i]
            for j in range(m):
                X[i, j] -= f * X[k, j]
        for j in range(m):
            X[i, j] /= R[i, i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            f = R[i, k]
            for j in range(m):
                X[i, j] -= f * X[k, j]
        for j in range(m):
            X[i, j] /= R[i, i]


@njit(cache=True)
def cholesky_solve(S: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = S⁻¹b for a symmetric positive definite S (n x n) by Cholesky S = RᵀR."""
    n = S.shape[0]
    R = np.zeros((n, n))
    cholesky(S, 0.0, R)
    x[:] = b
    cholesky_columns(R, x.reshape(n, 1))


@njit(cache=True)
def _pivot_row(a: np.ndarray, j: int) -> int:
    """Partial pivoting at column j: the row p >= j of the largest |a[p, j]| (the first of
    equals)."""
    p = j
    for i in range(j + 1, a.shape[0]):
        if abs(a[i, j]) > abs(a[p, j]):
            p = i
    return p


@njit(cache=True)
def _pivot(a: np.ndarray, x: np.ndarray, j: int) -> None:
    """Partial pivoting at column j: the ``_pivot_row`` swapped into row j of a and x."""
    p = _pivot_row(a, j)
    if p != j:
        for k in range(a.shape[0]):
            a[j, k], a[p, k] = a[p, k], a[j, k]
        x[j], x[p] = x[p], x[j]


@njit(cache=True)
def lu_solve(M: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = M⁻¹b (n x n) by Gaussian elimination with partial pivoting (LAPACK's dgesv)."""
    n = M.shape[0]
    a = M.copy()
    for i in range(n):
        x[i] = b[i]
    for j in range(n):
        _pivot(a, x, j)
        for i in range(j + 1, n):
            f = a[i, j] / a[j, j]
            for k in range(j + 1, n):
                a[i, k] -= f * a[j, k]
            x[i] -= f * x[j]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= a[i, k] * x[k]
        x[i] = s / a[i, i]


@njit(cache=True)
def adaptive_gain(e_norm: float, lam0: float, lam_inf: float, slope0: float) -> float:
    """ViSP's adaptive gain λ(‖e‖) = (λ0 - λ∞)·exp(-λ'0‖e‖/(λ0 - λ∞)) + λ∞ (1/s).

    λ0 is the gain at ‖e‖ = 0, λ∞ the gain far from the goal, λ'0 the slope at 0 (1/(s·px)).
    """
    if lam0 == lam_inf:
        return lam0
    return (lam0 - lam_inf) * math.exp(-slope0 * e_norm / (lam0 - lam_inf)) + lam_inf


@njit(cache=True)
def limit_and_saturate(q: np.ndarray, qd: np.ndarray, limits: np.ndarray) -> None:
    """``limits.JointLimits.apply`` on qd in place, ``limits`` its ``packed`` rows (lo, hi,
    q̇max): joints below lo moving down or above hi moving up stop, then the vector is scaled
    to |q̇_i| ≤ q̇max_i."""
    lo, hi, qd_max = limits[0], limits[1], limits[2]
    ratio = 0.0
    for i in range(qd.shape[0]):
        if (q[i] < lo[i] and qd[i] < 0.0) or (q[i] > hi[i] and qd[i] > 0.0):
            qd[i] = 0.0
        ratio = max(ratio, abs(qd[i]) / qd_max[i])
    if ratio > 1.0:
        for i in range(qd.shape[0]):
            qd[i] = qd[i] / ratio


@njit(cache=True)
def joint_step(J: np.ndarray, v_c: np.ndarray, q: np.ndarray, limits: np.ndarray, eps2: float,
               qd: np.ndarray) -> float:
    """Eq. 12's outer part, q̇ = J⁻¹v_c (J the 6x6 camera-frame Jacobian, rows [v; ω]) into
    ``qd``, then ``limit_and_saturate``; returns cond(J), or 0.0 (nothing written) where
    σ_min(J)² < eps2 (``laws.dls_solve``'s case)."""
    w_lo, w_hi = eig_extremes(gram(J))
    if not w_lo >= eps2:
        return 0.0
    lu_solve(J, v_c, qd)
    limit_and_saturate(q, qd, limits)
    return math.sqrt(w_hi / w_lo)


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


@njit(cache=True)
def jacobian_step(mode: int, uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray,
                  depth_star: np.ndarray, C: np.ndarray, e_dot: np.ndarray, lam: float,
                  adaptive: np.ndarray, J: np.ndarray, q: np.ndarray, limits: np.ndarray,
                  eps2: float, qd: np.ndarray, v_c: np.ndarray) -> tuple[int, float, float, float]:
    """Eq. 12 with Eq. 4 and Eq. 14 (``laws.JacobianLaw.step``): [L | e] (``law_rows``), then
    v_c = -(LᵀL)⁻¹Lᵀ(λe + ∂ê/∂t) (``e_dot``, px/s, empty for none) by the normal equations
    into ``v_c`` (camera frame, m/s and rad/s) and q̇ = J⁻¹v_c (``joint_step``) into ``qd``
    (rad/s).

    λ is ``lam``, or ViSP's adaptive gain of ‖e‖ when ``adaptive`` = (λ0, λ∞, λ'0) is given.
    Returns (code, ‖e‖ px, λ, cond(J)): ``TWIST_OK`` (all written), ``TWIST_ILL`` (cond(L) >
    1e3: nothing written; Eq. 4 is the caller's, by ``ibvs_velocity``) or ``JOINT_SINGULAR``
    (σ_min(J)² < eps2: q̇ not written, cond 0; the caller's, by ``dls_solve``).
    """
    Le = np.empty((2 * uv.shape[1], 7))
    law_rows(mode, uv, uv_star, depth, depth_star, C, Le)
    G, b = np.zeros((6, 6)), np.zeros(6)
    e_norm = normal_equations(Le, G, b)
    if adaptive.size == 3:
        lam = adaptive_gain(e_norm, adaptive[0], adaptive[1], adaptive[2])
    w_lo, w_hi = eig_extremes(G)
    if not w_lo > L_COND2 * w_hi:
        return TWIST_ILL, e_norm, lam, 0.0
    for i in range(6):
        b[i] *= lam
    if e_dot.size:
        for r in range(Le.shape[0]):
            for i in range(6):
                b[i] += Le[r, i] * e_dot[r]
    cholesky_solve(G, b, v_c)
    for i in range(6):
        v_c[i] = -v_c[i]
    cond = joint_step(J, v_c, q, limits, eps2, qd)
    return (TWIST_OK if cond > 0 else JOINT_SINGULAR), e_norm, lam, cond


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


def pack(layers: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Tensors (2-D weights stored (inputs, outputs), 1-D biases) as one flat array and their
    shapes (k x 2, 0 columns for a vector), for ``mlp``: one argument instead of many (a
    kernel's call costs ~0.2 µs per argument)."""
    shapes = np.array([(w.shape[0], w.shape[1] if w.ndim == 2 else 0) for w in layers])
    return np.concatenate([w.ravel() for w in layers]), shapes


@njit(cache=True)
def _tensor(flat: np.ndarray, shapes: np.ndarray, k: int) -> np.ndarray:
    """Tensor k of ``pack``'s flat array (a view)."""
    start = 0
    for i in range(k):
        start += shapes[i, 0] * max(shapes[i, 1], 1)
    r, c = shapes[k, 0], shapes[k, 1]
    return flat[start:start + r * max(c, 1)].reshape(r, max(c, 1))


@njit(cache=True)
def mlp(flat: np.ndarray, shapes: np.ndarray, k: int, x: np.ndarray, y: np.ndarray) -> None:
    """y = W3ᵀ·tanh(W2ᵀ·tanh(W1ᵀ·x + b1) + b2) + b3 with (W1, b1, W2, b2, W3, b3) the tensors
    k..k+5 of ``pack``: the four layers of Eq. 15 (``ann.MLP.factor``)."""
    h1 = _tensor(flat, shapes, k + 1)[:, 0].copy()
    h2 = _tensor(flat, shapes, k + 3)[:, 0].copy()
    _layer(_tensor(flat, shapes, k), x, h1)
    tanh(h1)
    _layer(_tensor(flat, shapes, k + 2), h1, h2)
    tanh(h2)
    y[:] = _tensor(flat, shapes, k + 5)[:, 0]
    _layer(_tensor(flat, shapes, k + 4), h2, y)


@njit(cache=True)
def jacobe_features(q: np.ndarray) -> np.ndarray:
    """``ann.jacobe_features`` of one q (6,), rad: (1, sin q2, cos q2) ⊗ ... ⊗ (1, sin q6, cos q6)
    (243,), q6's factor fastest."""
    f = np.empty(243)
    f[0] = 1.0
    n = 1
    for j in range(1, 6):
        sj, cj = math.sin(q[j]), math.cos(q[j])
        for i in range(n - 1, -1, -1):  # in place, from the end: f[3i + k] = f[i]·(1, s, c)[k]
            fi = f[i]
            f[3 * i], f[3 * i + 1], f[3 * i + 2] = fi, fi * sj, fi * cj
        n *= 3
    return f


@njit(cache=True)
def lu_inverse(M: np.ndarray) -> np.ndarray:
    """M⁻¹ (n x n) by one Gaussian elimination with partial pivoting of [M | I] (``lu_solve``'s,
    all columns at once), then back substitution."""
    n = M.shape[0]
    a, X = M.copy(), np.eye(n)
    for j in range(n):
        p = _pivot_row(a, j)
        if p != j:
            for k in range(n):
                a[j, k], a[p, k] = a[p, k], a[j, k]
                X[j, k], X[p, k] = X[p, k], X[j, k]
        for i in range(j + 1, n):
            f = a[i, j] / a[j, j]
            for k in range(j + 1, n):
                a[i, k] -= f * a[j, k]
            for k in range(n):
                X[i, k] -= f * X[j, k]
    for i in range(n - 1, -1, -1):
        for c in range(n):
            acc = X[i, c]
            for k in range(i + 1, n):
                acc -= a[i, k] * X[k, c]
            X[i, c] = acc / a[i, i]
    return X


@njit(cache=True)
def dls_inverse(J: np.ndarray, eps: float, lam_max: float) -> np.ndarray:
    """``laws.dls_inverse`` of a square J: ``lu_inverse`` where σ_min(J) > ε (JᵀJ - ε²I has a
    ``cholesky`` factor: a tenth of ``eig_extremes``'s cost), else (JᵀJ + λ²I)⁻¹Jᵀ
    (= V·diag(σ/(σ² + λ²))·Uᵀ), λ from σ_min² = JᵀJ's smallest ``eig_extremes``, by
    ``cholesky`` and ``cholesky_columns``."""
    n = J.shape[0]
    G = gram(J)
    if cholesky(G, eps * eps, np.zeros((n, n))):
        return lu_inverse(J)
    w_lo, _ = eig_extremes(G)
    lam2 = (1.0 - max(w_lo, 0.0) / (eps * eps)) * lam_max * lam_max
    R, A = np.zeros((n, n)), J.T.copy()
    cholesky(G, -lam2, R)
    cholesky_columns(R, A)
    return A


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
    """``ann.roll_canonical`` of the stacked features s (2N, px) about ``axis`` (3 x 1: u0, v0,
    and 1, or 0 for s as it is), into a new array."""
    out = s.copy()
    n = s.shape[0] // 2
    if axis[2, 0] == 0.0:
        return out
    cu, cv = 0.0, 0.0
    for i in range(n):
        cu += s[2 * i]
        cv += s[2 * i + 1]
    du, dv = s[0] - cu / n, s[1] - cv / n
    r = math.sqrt(du * du + dv * dv)
    if not r > 0.0:
        return out
    c, sn, u0, v0 = du / r, dv / r, axis[0, 0], axis[1, 0]
    for i in range(n):
        u, v = s[2 * i] - u0, s[2 * i + 1] - v0
        out[2 * i] = (c * u + sn * v) + u0
        out[2 * i + 1] = (c * v - sn * u) + v0
    return out


@njit(cache=True)
def learned_jacobe(q: np.ndarray, net: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """The ``factored`` network's learned camera-frame Jacobian Ĵ_θ(q) (36,, row-major 6x6):
    tensor 0 of ``net`` over the ``jacobe_features`` indexed by tensor 1
    (``ann.FactoredMLP.jacobe``)."""
    f, kept = jacobe_features(q), _tensor(net, shapes, 1)
    g = np.empty(kept.shape[0])
    for i in range(g.shape[0]):
        g[i] = f[int(kept[i, 0])]
    J = np.zeros(36)
    _layer(_tensor(net, shapes, 0), g, J)
    return J


@njit(cache=True)
def scaled_condition(J: np.ndarray, length: float) -> float:
    """``singularity.scaled_jacobian_condition``'s compiled twin: σ_max/σ_min of
    diag(I3/``length``, I3)·J (6 x n, n ≥ 6) as √(λ_max/λ_min) of its 6x6 Gram matrix
    J_s·J_sᵀ (full rank for any n ≥ 6 joints: JᵀJ is singular for n = 7), by ``eig_extremes``;
    NaN for a non-finite J, inf where λ_min is not above its rounding (6ε·λ_max: a condition
    number beyond ~10⁷, far past any threshold)."""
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
def factors(q: np.ndarray, s: np.ndarray, net: np.ndarray,
            shapes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``factored`` network's A(q) = Ĵ_θ(q)⁻¹ (6x6: ``dls_inverse`` of the learned Jacobian,
    tensor 0 of ``net`` over the ``jacobe_features`` indexed by tensor 1, damping (ε, λ_max)
    tensor 2) and B(s) = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ (6 x 2N, of the stacked features s, px: ρ̂ the
    MLP of tensors 3-8 at the features ``roll_canonical`` by tensor 11, L̂ its ``interaction``
    by tensor 9, (-λ·dt, μ) tensor 10, one ``cholesky`` and ``cholesky_columns``), ``shapes``
    (``mlp``): ``ann.MLP.factors_at``."""
    J, rho = learned_jacobe(q, net, shapes), np.empty(s.shape[0] // 2)
    dls = _tensor(net, shapes, 2)
    mlp(net, shapes, 3, roll_canonical(s, _tensor(net, shapes, 11)), rho)
    L = interaction(s, rho, _tensor(net, shapes, 9))
    c = _tensor(net, shapes, 10)
    R, B = np.zeros((6, 6)), L.T.copy()
    cholesky(gram(L), -c[1, 0], R)  # L̂ᵀL̂ + μI
    cholesky_columns(R, B)
    for i in range(6):
        for j in range(s.shape[0]):
            B[i, j] *= c[0, 0]
    return dls_inverse(J.reshape(6, 6), dls[0, 0], dls[1, 0]), B


@njit(cache=True)
def factored_step(uv: np.ndarray, uv_star: np.ndarray, depth: np.ndarray, q: np.ndarray,
                  dq_prev: np.ndarray, e_dot: np.ndarray, bounds: np.ndarray, net: np.ndarray,
                  shapes: np.ndarray, lam: float, g: float, rate: float, refine: int,
                  lam_dt: float, C: np.ndarray, J: np.ndarray, limits: np.ndarray,
                  x: np.ndarray, qd: np.ndarray) -> tuple[bool, float]:
    """Eq. 15 with the ``factored`` network (``ann.ANNLaw.step``): q̇ (rad/s) into ``qd``;
    returns (whether every input lies in ``bounds``, ‖e‖ px). An input is out of bounds
    (``ann.MLP.outside``, q̇ not written) unless |x - mid| <= half, ``bounds`` = (mid, half).

    x (60,) = [s, s - s*, q, Δq_{k-1}, ∂ê/∂t] (``ann.pattern_input``; ``e_dot`` empty for zeros),
    Δq = g·A(q)·B(s)·z with z = e + ∂ê/∂t/λ (the factors A and B of ``net``, ``shapes``:
    ``factors``),
    then ``refine`` corrections Δq += g·A·B·(z + L·J·Δq/(λ·dt)) (``ann.model_residual``; L from
    ``rows`` at the features and ``depth``, J the camera-frame Jacobian), q̇ = Δq·``rate``,
    then ``limit_and_saturate`` (``limits``: ``limits.JointLimits.packed``).
    """
    n = uv.shape[1]
    nf = 2 * n
    e_norm = 0.0
    for i in range(n):
        for k in range(2):
            x[2 * i + k] = uv[k, i]
            e = uv[k, i] - uv_star[k, i]
            x[nf + 2 * i + k] = e
            e_norm += e * e
    x[2 * nf:2 * nf + 6] = q
    x[2 * nf + 6:2 * nf + 12] = dq_prev
    if e_dot.size:
        x[2 * nf + 12:] = e_dot
    else:
        x[2 * nf + 12:] = 0.0
    e_norm = math.sqrt(e_norm)
    for i in range(x.shape[0]):
        if not abs(x[i] - bounds[0, i]) <= bounds[1, i]:  # NaN: outside
            return False, e_norm
    A, B = factors(q, x[:nf], net, shapes)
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
def factored_motion(uv: np.ndarray, q: np.ndarray, dq: np.ndarray, net: np.ndarray,
                    shapes: np.ndarray, lam_dt: float, min_ratio: float,
                    out: np.ndarray) -> bool:
    """Eq. 2 as the ``factored`` network models it (``ann.NetworkFeatureMotion.reference``):
    δe = -λ·dt·M⁺·δq into ``out`` (2N, px) for the joint change ``dq`` (6, rad), M = A(q)·B(s)
    (6 x 2N, the factors of ``net``, ``shapes`` as in ``factored_step``) and M⁺ = Mᵀ(MMᵀ)⁻¹
    by a Cholesky solve; False (``out`` not written) where MMᵀ's eigenvalues lie further apart
    than 1/``min_ratio``, or are not finite."""
    nf = 2 * uv.shape[1]
    s = np.empty(nf)
    for i in range(uv.shape[1]):
        s[2 * i], s[2 * i + 1] = uv[0, i], uv[1, i]
    A, B = factors(q, s, net, shapes)
    M = np.zeros((6, nf))
    for i in range(6):
        for k in range(6):
            for j in range(nf):
                M[i, j] += A[i, k] * B[k, j]
    S = gram(M.T)  # M·Mᵀ
    lo, hi = eig_extremes(S)
    if not lo > min_ratio * hi:  # NaN: False
        return False
    y = np.empty(6)
    cholesky_solve(S, dq, y)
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
