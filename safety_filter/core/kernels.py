"""Compiled inner loops of the QP core (numba).

At 1 kHz the QP data is a few dozen numbers, so numpy's per-call overhead (about 1 us
a call) dominates the arithmetic; these kernels do in one call what took five to ten
numpy calls. Robot-agnostic, like the rest of the core.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


# One compiled kernel: numba takes no record of arrays, so the block's data come one by one.
@njit(cache=True)
def robust_rows(A, l, r0, s0, a, b, w, sign, Delta1_center, Delta2_center, Delta1_max,
                Delta2_max, with_s):
    """Write the worst-case rows of one block into the QP data, in place.

    Rows ``r0 .. r0 + n_g`` of ``a' + b' mu - |w| Delta1_max - (|w| Delta2_max) s >= 0``
    with the box centre's known part ``a' = a + sign w . Delta1_center``, ``b' = b + sign
    w @ Delta2_center`` (see :mod:`safety_filter.core.robust_qp`): ``A[r, :m_in] = b'``,
    ``A[r, s0:s0 + m_in] = -|w| Delta2_max`` (if ``with_s``) and ``l[r] = |w|
    Delta1_max - a'``.

    Args:
        A: QP rows, (m, n), written in place.
        l: lower bounds, (m,), written in place.
        r0: first row of the block.
        s0: first column of the auxiliary variables s.
        a: row offsets, (n_g,).
        b: row gains on mu, (n_g, m_in).
        w: channel weights, (n_g, k).
        sign: sign of the rows' uncertain part ``sign * w . (Delta1 + Delta2 mu)``.
        Delta1_center: centre of the Delta1 box, (k,).
        Delta2_center: centre of the Delta2 box, (k, m_in).
        Delta1_max: radii of Delta1, (k,).
        Delta2_max: radii of Delta2, (k, m_in).
        with_s: whether the block has |mu| terms.
    """
    n_g, m_in = b.shape
    k = w.shape[1]
    for i in range(n_g):
        r = r0 + i
        c1 = 0.0
        known = a[i]
        for j in range(k):
            c1 += abs(w[i, j]) * Delta1_max[j]
            known += sign * w[i, j] * Delta1_center[j]
        l[r] = c1 - known
        for c in range(m_in):
            gain = b[i, c]
            c2 = 0.0
            for j in range(k):
                gain += sign * w[i, j] * Delta2_center[j, c]
                c2 += abs(w[i, j]) * Delta2_max[j, c]
            A[r, c] = gain
            if with_s:
                A[r, s0 + c] = -c2


# One compiled kernel: numba takes no record of arrays, so the block's data come one by one.
@njit(cache=True)
def factor_rows(A, l, r0, t0, a, b, w, sign, C, theta_lo, theta_hi, zeta0, Zeta):
    """Write the worst-case rows of one parametric block into the QP data, in place.

    ``A``, ``l``, ``r0``, ``a``, ``b``, ``w`` and ``sign`` are those of
    :func:`robust_rows`, here with the uncertain part ``sign * w . (z_true - z_nom)``;
    ``C`` (k, n_f) is the channel's sensitivity, ``theta_lo`` and ``theta_hi`` (n_f,)
    the parameter bounds, ``zeta0`` (n_f,) and ``Zeta`` (n_f, m_in) the factors at
    mu = 0 and per unit mu, and ``t0`` the first column of the auxiliary variables t.

    With ``g = sign * w @ C`` (n_g, n_f), the parameters' centre ``c`` and radius ``r``
    and the factors ``zeta(mu) = zeta0 + Zeta mu``, row ``r0 + i`` becomes
    ``a_i + b_i . mu + sum_j c_j g_ij zeta_j(mu) - sum_j r_j |g_ij| t_j >= 0``
    (see :mod:`safety_filter.core.robust_qp`, "Parametric uncertainty").
    """
    n_g, m_in = b.shape
    k, n_f = C.shape
    for i in range(n_g):
        r = r0 + i
        known = a[i]
        for c in range(m_in):
            A[r, c] = b[i, c]
        for j in range(n_f):
            g = 0.0
            for q in range(k):
                g += w[i, q] * C[q, j]
            g *= sign
            centre = 0.5 * (theta_lo[j] + theta_hi[j])
            radius = 0.5 * (theta_hi[j] - theta_lo[j])
            known += centre * g * zeta0[j]
            for c in range(m_in):
                A[r, c] += centre * g * Zeta[j, c]
            A[r, t0 + j] = -radius * abs(g)
        l[r] = -known


@njit(cache=True)
def residuals(H, f, A, l, u, x):
    """Objective ``x'Hx/2 + f.x`` and the largest bound violation of ``A x``.

    Returns:
        (objective, max(0, max(l - A x), max(A x - u))); NaN or inf in x give a
        non-finite objective.
    """
    n, m = x.shape[0], l.shape[0]
    obj = 0.0
    for i in range(n):
        hx = 0.0
        for j in range(n):
            hx += H[i, j] * x[j]
        obj += 0.5 * x[i] * hx + f[i] * x[i]
    worst = 0.0
    for r in range(m):
        ax = 0.0
        for j in range(n):
            ax += A[r, j] * x[j]
        worst = max(worst, l[r] - ax, ax - u[r])
    return obj, worst


@njit(cache=True)
def relative_violation(A, x, l, u):
    """Largest bound violation of ``A x``, each row scaled by ``max(1, |bound|)``.

    Args:
        A: rows, (m, n).
        x: point, (n,), finite.
        l: lower bounds, (m,), finite (infinite bounds clipped to +-1e30 by the caller).
        u: upper bounds, (m,), likewise.

    Returns:
        ``max_r max((l_r - a_r x) / max(1, |l_r|), (a_r x - u_r) / max(1, |u_r|))``.
    """
    worst = -math.inf
    for r in range(l.shape[0]):
        ax = 0.0
        for j in range(x.shape[0]):
            ax += A[r, j] * x[j]
        worst = max(worst, (l[r] - ax) / max(abs(l[r]), 1.0),
                    (ax - u[r]) / max(abs(u[r]), 1.0))
    return worst


@njit(cache=True)
def assembled_ok(H, f, A, u0, l, u, r_in0, r_in1, n_checked):
    """Whether assembled QP data is usable, element by element (no NumPy warnings).

    True iff ``H``, ``f``, ``A``, ``u0`` and ``l[:n_checked]`` are finite and the input
    rows ``r_in0 .. r_in1`` have ``l < inf`` and ``l <= u`` (False on NaN).
    """
    for i in range(H.shape[0]):
        for j in range(H.shape[1]):
            if not math.isfinite(H[i, j]):
                return False
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not math.isfinite(A[i, j]):
                return False
    for i in range(f.shape[0]):
        if not math.isfinite(f[i]):
            return False
    for i in range(u0.shape[0]):
        if not math.isfinite(u0[i]):
            return False
    for i in range(n_checked):
        if not math.isfinite(l[i]):
            return False
    for i in range(r_in0, r_in1):
        if not (l[i] < math.inf and l[i] <= u[i]):
            return False
    return True


# One compiled kernel: numba takes no record of arrays, so the solution's data come one by one.
@njit(cache=True)
def solution_values(x, m_in, s0, with_s, t0, zeta0, Zeta, U, u0, u_min, u_max, A, l,
                    n_rows):
    """What a QP solution means for the filter, in one pass.

    Args:
        x: the QP solution; its first ``m_in`` entries are mu.
        m_in: number of virtual inputs.
        s0: first column of the auxiliary variables s (used if ``with_s``).
        with_s: whether the rows have |mu| terms.
        t0: first column of the auxiliary variables t of the parametric factors.
        zeta0: the factors at mu = 0, (n_f,) (n_f = 0: none).
        Zeta: the factors per unit mu, (n_f, m_in).
        U: physical input per unit mu, (m_u, m_in).
        u0: physical input at mu = 0, (m_u,).
        u_min: lower input bounds, (m_u,).
        u_max: upper input bounds, (m_u,).
        A: QP rows, (m, n).
        l: their lower bounds, (m,).
        n_rows: how many leading rows to evaluate.

    Returns:
        mu (m_in,); u = u0 + U mu clipped to the bounds (m_u,); the row values
        ``A z - l`` at z = [mu, 0, |mu|, |zeta(mu)|] (the worst case at this mu, without
        delta or slack), (n_rows,); and ``min(u - u_min, u_max - u)`` (m_u,).
    """
    mu = x[:m_in].copy()
    n_f = zeta0.shape[0]
    t = np.empty(n_f)
    for j in range(n_f):
        acc = zeta0[j]
        for c in range(m_in):
            acc += Zeta[j, c] * mu[c]
        t[j] = abs(acc)
    m_u = u0.shape[0]
    u = np.empty(m_u)
    input_margin = np.empty(m_u)
    for i in range(m_u):
        acc = 0.0
        for j in range(m_in):
            acc += U[i, j] * mu[j]
        acc = min(max(acc + u0[i], u_min[i]), u_max[i])
        u[i] = acc
        input_margin[i] = min(acc - u_min[i], u_max[i] - acc)
    values = np.empty(n_rows)
    for r in range(n_rows):
        acc = -l[r]
        for j in range(m_in):
            acc += A[r, j] * mu[j]
            if with_s:
                acc += A[r, s0 + j] * abs(mu[j])
        for j in range(n_f):
            acc += A[r, t0 + j] * t[j]
        values[r] = acc
    return mu, u, values, input_margin


@njit(cache=True)
def mu_rows(W, z0, Z, u_star, U, offset):
    """Rows ``a + b mu`` of ``W z + offset`` for ``z = z0 + Z u`` and ``u = u_star + U mu``.

    Args:
        W: row weights, (r, k).
        z0: z at u = 0, (k,).
        Z: z per unit u, (k, n_u).
        u_star: u at mu = 0, (n_u,).
        U: u per unit mu, (n_u, m).
        offset: added to the rows, (r,).

    Returns:
        a = W (z0 + Z u_star) + offset, (r,), and b = W Z U, (r, m).
    """
    z, ZU = _affine(z0, Z, u_star, U)
    return _affine(offset, W, z, ZU)


@njit(cache=True)
def _affine(y0, M, x, X):
    """``y0 + M x`` and ``M X``, each sum accumulated in the order of ``M``'s columns."""
    n, p = M.shape
    m = X.shape[1]
    y = y0.copy()
    MX = np.zeros((n, m))
    for i in range(n):
        for j in range(p):
            y[i] += M[i, j] * x[j]
            for c in range(m):
                MX[i, c] += M[i, j] * X[j, c]
    return y, MX


@njit(cache=True)
def inverse_apply(M, v):
    """``M^-1`` and ``-M^-1 v`` by Gauss-Jordan elimination with partial pivoting.

    Args:
        M: square matrix, (n, n).
        v: vector, (n,).

    Returns:
        (M^-1 (n, n), -M^-1 v (n,), ok); ok is False (and the rest undefined) when a
        pivot is exactly zero or not finite.
    """
    n = M.shape[0]
    aug = np.zeros((n, 2 * n))
    aug[:, :n] = M
    for i in range(n):
        aug[i, n + i] = 1.0
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(aug[r, col]) > abs(aug[piv, col]):
                piv = r
        p = aug[piv, col]
        if p == 0.0 or not math.isfinite(p):
            return aug[:, n:].copy(), np.zeros(n), False
        if piv != col:
            for c in range(2 * n):
                tmp = aug[col, c]
                aug[col, c] = aug[piv, c]
                aug[piv, c] = tmp
        for c in range(2 * n):
            aug[col, c] /= p
        for r in range(n):
            if r != col:
                factor = aug[r, col]
                if factor != 0.0:
                    for c in range(2 * n):
                        aug[r, c] -= factor * aug[col, c]
    inv = aug[:, n:].copy()
    x = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += inv[i, j] * v[j]
        x[i] = -acc
    return inv, x, True


@njit(cache=True)
def weighted_objective(W, U, u0, u_des):
    """``(u - u_des)' diag(W) (u - u_des)`` in ``mu`` for ``u = u0 + U mu``.

    Args:
        W: weights, (n_u,), > 0.
        U: u per unit mu, (n_u, m).
        u0: u at mu = 0, (n_u,).
        u_des: the desired u, (n_u,).

    Returns:
        ``H = 2 U' diag(W) U`` (m, m), exactly symmetric, and ``f = 2 U' diag(W) (u0 -
        u_des)`` (m,): the objective is ``mu' H mu / 2 + f' mu`` plus a constant.
    """
    n_u, m = U.shape
    H = np.zeros((m, m))
    f = np.zeros(m)
    for i in range(m):
        acc = 0.0
        for k in range(n_u):
            acc += U[k, i] * W[k] * (u0[k] - u_des[k])
        f[i] = 2.0 * acc
        for j in range(i + 1):
            acc = 0.0
            for k in range(n_u):
                acc += U[k, i] * W[k] * U[k, j]
            H[i, j] = H[j, i] = 2.0 * acc
    return H, f


@njit(cache=True)
def tube_radius(V, r_max, level):
    """``r_max * max(0, 1 - V / level)``: a band that closes as a Lyapunov value rises.

    Args:
        V: the Lyapunov (CLF) value, >= 0.
        r_max: the radius at ``V = 0``, in u's units.
        level: the value of ``V`` at which the radius is zero, > 0.
    """
    return r_max * max(0.0, 1.0 - V / level)


@njit(cache=True)
def band_rows(U, mu_ref, r):
    """Rows ``a + b mu >= 0`` of ``|U (mu - mu_ref)|_j <= r`` for every input j.

    Args:
        U: u per unit mu, (n_u, m).
        mu_ref: the band's centre, (m,).
        r: its half width, >= 0, in u's units.

    Returns:
        ``a = [r + U mu_ref, r - U mu_ref]`` (2 n_u,) and ``b = [-U, U]`` (2 n_u, m): the
        upper sides first.
    """
    n_u, m = U.shape
    a = np.empty(2 * n_u)
    b = np.empty((2 * n_u, m))
    for k in range(n_u):
        acc = 0.0
        for j in range(m):
            acc += U[k, j] * mu_ref[j]
            b[k, j] = -U[k, j]
            b[n_u + k, j] = U[k, j]
        a[k] = r + acc
        a[n_u + k] = r - acc
    return a, b
