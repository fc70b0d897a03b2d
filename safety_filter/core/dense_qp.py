r"""Exact dense QP solver: the Goldfarb-Idnani dual active-set method, compiled with numba.

Solves::

    minimize    1/2 x' H x + f' x
    subject to  l <= A x <= u

for a small dense symmetric positive definite ``H`` (n up to a few dozen) and a few dozen
rows. A row is one-sided when one bound is absent (``|bound| >= 1e30``, infinities
included), an equality when ``l == u`` (bitwise), and two-sided otherwise; each side
``a_i' x >= l_i`` or ``-a_i' x >= -u_i`` is an inequality ``n' x >= b`` of the method,
and at most one side of a row is active at a time.

Method (Goldfarb and Idnani, Math. Programming 27, 1983; the method of quadprog)
--------------------------------------------------------------------------------
With ``H = L L'`` and the active normals ``N = [n_1 .. n_q]``, the solver keeps the QR
factorisation ``L^-1 N = Q [R; 0]`` in the form ``J = L^-T Q`` (so ``J' H J = I``) and
the upper triangular ``R``, updated by Givens rotations when a row enters or leaves.
With ``J = [J1 J2]`` split after column q, ``J2`` spans the null space of ``N'`` in the
metric of ``H``, and the minimiser on the active manifold and its multipliers are::

    w = R^-T b_W,   x = J1 w - J2 J2' f,   lambda = R^-1 (w + J1' f).

Invariant (an "S-pair"): at the start of every iteration ``x`` is that minimiser for a
linearly independent active set whose inequality multipliers are ``>= 0`` (equality
multipliers are free), i.e. ``(x, lambda)`` is feasible for the dual problem. An
iteration picks the most violated row side ``n+' x >= b+`` (largest violation divided by
``|a_i|``) and moves along the primal direction ``z = J2 J2' n+`` and the dual direction
``r = R^-1 J1' n+`` until either ``n+`` becomes active (full step; it joins the set) or an
inequality multiplier reaches zero (partial step; that row leaves and the same ``n+`` is
tried again). When ``n+`` is (numerically) in the span of the active normals (``z = 0``)
and no inequality multiplier decreases along ``r``, ``n+ = N r`` with ``r <= 0`` on the
inequalities is a Farkas certificate: the problem is infeasible.

Termination: every full step strictly increases the dual objective unless it is
degenerate (step length zero), each S-pair is determined by its active set, and there
are finitely many active sets; partial steps only remove rows, at most q in a row.
Degenerate steps can in principle cycle, so ``max_iter`` bounds the iterations
(status ``MAX_ITER``).

Warm start: the caller's active set (``active``, one entry per row: 0 inactive, -1 lower
side, +1 upper side) is loaded into the factorisation row by row, skipping rows that are
(numerically) linearly dependent on those already loaded or whose side has no bound; the
minimiser on that manifold is then computed directly, and inequality rows with a negative
multiplier are removed one at a time (most negative first) until the pair is an S-pair.
Any active set thus yields a valid starting point, so a wrong warm start costs
iterations, not correctness. Should a warm-started solve still end other than
``SOLVED`` (iteration limit, or an ill-conditioned warm set), it is repeated from a cold
start, so a warm start never changes the reported outcome. Equality rows are always
loaded first, whatever ``active`` says.

Guarantees and limits
---------------------
- ``SOLVED``: ``x`` is the minimiser on the final active manifold, recomputed from the
  factorisation, no row side is violated by more than ``tol * max(1, |bound|)``, and the
  returned multipliers ``y`` satisfy ``H x + f + A' y = 0`` with ``y_i <= 0`` on rows
  active at their lower bound and ``y_i >= 0`` at their upper bound, zero elsewhere.
- ``INFEASIBLE``: ``y`` is a Farkas certificate: ``A' y = 0`` (to round-off) and
  ``sum_{y_i > 0} y_i u_i + sum_{y_i < 0} y_i l_i < 0``, which no feasible ``x`` allows.
  Rows with ``l > u``, ``l = +inf`` or ``u = -inf`` are reported as INFEASIBLE directly,
  with ``y = 0``.
- ``SOLVED`` is never wrong about feasibility: the final ``x`` itself was checked
  against every row. Linear dependence is decided with the threshold
  :data:`DEPENDENCE_TOL`, so rows that are dependent up to about 1e-10 relative are
  treated as exactly dependent, and a problem that is feasible only through such a
  near-degenerate intersection may be reported INFEASIBLE.
- ``H`` must be positive definite: a Cholesky pivot not larger than :data:`PIVOT_TOL`
  times its diagonal entry is rejected with ``NOT_POSITIVE_DEFINITE``. A semidefinite
  ``H`` is not regularised here; add a small multiple of the identity yourself. Only
  the lower triangle of ``H`` enters the factorisation (``H`` is assumed symmetric).
- NaN or inf in the data (or produced by overflow) ends the solve with ``NOT_FINITE``;
  arrays whose shapes do not fit together (n taken from ``x``, m from ``l``) with
  ``BAD_SHAPE``, before anything is read (nothing checks indices in compiled code).
- On every outcome other than ``SOLVED`` the solver fills ``x`` with NaN and sets
  ``active`` to zero, so the next warm start from it is a cold start.

The factorisation of ``H`` is cached in the workspace and reused while ``H`` is unchanged
(the safety filter's Hessian is constant), and no array is allocated per call: all state
lives in the workspace from :func:`make_workspace`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Status codes returned by :func:`solve`.
SOLVED = 1
INFEASIBLE = -1
MAX_ITER = -2
NOT_POSITIVE_DEFINITE = -3
NOT_FINITE = -4
BAD_SHAPE = -5

#: Bounds of at least this magnitude (and infinities) are absent.
INF_BOUND = 1e30

#: A row side ``n+`` counts as linearly dependent on the active sides when its component
#: outside their span, ``|d[q:]|`` with ``d = J' n+``, is at most ``sqrt(DEPENDENCE_TOL)
#: = 1e-10`` times ``sum_k |J[k, :]| |n+_k|``, the size ``d`` would have without
#: cancellation (round-off leaves about 1e-16 of it). The scale is taken from J's rows,
#: not from ``|d|``: a test relative to ``|d|`` (the angle in the metric of H^-1) calls
#: rows dependent that differ only in stiff directions of an ill-conditioned H.
DEPENDENCE_TOL = 1e-20

#: Dual step entries ``r_k`` below this fraction of ``max |r|`` are round-off: they
#: neither limit the step nor let a row be dropped.
DUAL_STEP_TOL = 1e-12

#: Cholesky pivots must exceed this fraction of their diagonal entry of H.
PIVOT_TOL = 1e-12

#: Default relative primal feasibility tolerance of :func:`solve`.
DEFAULT_TOL = 1e-9

#: Default iteration limit of :func:`solve`.
DEFAULT_MAX_ITER = 1000

# Reassociation lets LLVM vectorise the dot products; no flag that assumes finite values
# is set, so the NaN and inf checks keep their meaning.
_FASTMATH = {"reassoc", "contract", "nsz"}

# All float state lives in one (4 n + 7, n) array W, addressed by row offsets, instead of
# a view per quantity: every array a compiled function receives or creates costs two
# atomic reference-count updates, which at these sizes took a fifth of a solve.
#   W[0:n]       J' (row j is column j of J), rotated as rows enter and leave
#   W[n:2n]      L^-1, the J' of the empty active set
#   W[2n:3n]     R, upper triangular in its leading q x q block
#   W[3n:4n]     the H that L^-1 belongs to
#   W[4n + _D]   d = J' n+              W[4n + _R]    r = R^-1 d1, the dual direction
#   W[4n + _LAM] active multipliers     W[4n + _G]    g = J' f
#   W[4n + _W]   w = R^-T b_W           W[4n + _B]    b_W, the bounds of the active sides
#   W[4n + _JN]  row norms of J (those of L^-T: column rotations keep them)
_D, _R, _LAM, _G, _W, _B, _JN = range(7)
_N_VECTORS = 7


def make_workspace(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Allocate the workspace of :func:`solve` for ``n`` variables (any number of rows).

    Args:
        n: Number of variables, >= 1.

    Returns:
        ``(work, iwork)``: float64 of shape (4 n + 7, n) and int64 of shape (n + 1,)
        (the rows of the active sides, and a flag: ``work`` holds a factorised H). Pass
        the same pair to every solve of a problem family: it caches the factorisation.
    """
    work = np.zeros((4 * n + _N_VECTORS, n))
    iwork = np.zeros(n + 1, dtype=np.int64)
    return work, iwork


@njit(cache=True, fastmath=_FASTMATH)
def _factor(H, W, iwork, n):
    """Cholesky ``H = L L'``, then ``L^-1`` and the row norms of ``L^-T`` into ``W``.

    Skipped while ``H`` equals the copy kept with the factorisation (``iwork[n] == 1``).

    Returns:
        SOLVED, NOT_POSITIVE_DEFINITE or NOT_FINITE.
    """
    hc = 3 * n  # L, then the copy of H
    li = n  # L^-1
    if iwork[n] == 1:
        changed = False
        for i in range(n):
            for j in range(n):
                changed |= H[i, j] != W[hc + i, j]
        if not changed:
            return SOLVED
    iwork[n] = 0
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= W[hc + j, k] * W[hc + j, k]
        if not (H[j, j] > 0.0 and s > PIVOT_TOL * H[j, j]):
            for i in range(n):
                for k in range(i + 1):
                    if not math.isfinite(H[i, k]):
                        return NOT_FINITE
            return NOT_POSITIVE_DEFINITE
        W[hc + j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= W[hc + i, k] * W[hc + j, k]
            W[hc + i, j] = s / W[hc + j, j]
    # L^-1 column by column: forward substitution on the unit vectors.
    for j in range(n):
        for i in range(j):
            W[li + i, j] = 0.0
        W[li + j, j] = 1.0 / W[hc + j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= W[hc + i, k] * W[li + k, j]
            W[li + i, j] = s / W[hc + i, i]
    jn = 4 * n + _JN
    for k in range(n):
        s = 0.0
        for j in range(n):
            s += W[li + j, k] * W[li + j, k]
        W[jn, k] = math.sqrt(s)
    for i in range(n):
        for j in range(n):
            W[hc + i, j] = H[i, j]
    iwork[n] = 1
    return SOLVED


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _rotate(W, i, j, c, s, n):
    """Rotate columns i and j of J (rows of ``W``) and entries i and j of ``g = J' f``."""
    for k in range(n):
        a = W[i, k]
        b = W[j, k]
        W[i, k] = c * a + s * b
        W[j, k] = c * b - s * a
    g = 4 * n + _G
    a = W[g, i]
    b = W[g, j]
    W[g, i] = c * a + s * b
    W[g, j] = c * b - s * a


@njit(cache=True, fastmath=_FASTMATH)
def _direction(W, A, row, sigma, q, n):
    """``d = J' n+`` for the row side ``n+ = sigma * A[row]``.

    Returns:
        ``(|d[q:]|^2, noise^2)`` with ``noise = sum_k |J[k, :]| |n+_k|``, a bound on the
        entries of ``d`` without cancellation: round-off leaves about ``eps`` times it in
        every entry, whatever the scaling of ``H``, so it is the scale against which a
        row side is judged linearly dependent.
    """
    d = 4 * n + _D
    jn = 4 * n + _JN
    noise = 0.0
    for k in range(n):
        noise += W[jn, k] * abs(A[row, k])
    tail = 0.0
    for j in range(n):
        s = 0.0
        for k in range(n):
            s += W[j, k] * A[row, k]
        W[d, j] = sigma * s
        if j >= q:
            tail += s * s
    return tail, noise * noise


@njit(cache=True, fastmath=_FASTMATH)
def _add(W, q, n):
    """Append the side with ``d = J' n+`` as column q of R, rotating ``d[q:]`` onto q."""
    d = 4 * n + _D
    for j in range(n - 1, q, -1):
        b = W[d, j]
        if b != 0.0:
            a = W[d, j - 1]
            h = math.sqrt(a * a + b * b)
            W[d, j - 1] = h
            W[d, j] = 0.0
            _rotate(W, j - 1, j, a / h, b / h, n)
    for i in range(q + 1):
        W[2 * n + i, q] = W[d, i]


@njit(cache=True, fastmath=_FASTMATH)
def _drop(W, rows, k, q, n):
    """Remove active position k of q: shift R's columns, re-triangularise by rotations."""
    r0 = 2 * n
    lam = 4 * n + _LAM
    b_W = 4 * n + _B
    for j in range(k, q - 1):
        for i in range(j + 2):
            W[r0 + i, j] = W[r0 + i, j + 1]
        W[lam, j] = W[lam, j + 1]
        W[b_W, j] = W[b_W, j + 1]
        rows[j] = rows[j + 1]
    # Columns k .. q-2 now carry one subdiagonal entry each; rotating rows (j, j+1) of R
    # together with columns (j, j+1) of J keeps R = J1' N.
    for j in range(k, q - 1):
        a = W[r0 + j, j]
        b = W[r0 + j + 1, j]
        if b != 0.0:
            h = math.sqrt(a * a + b * b)
            c = a / h
            s = b / h
            W[r0 + j, j] = h
            W[r0 + j + 1, j] = 0.0
            for col in range(j + 1, q - 1):
                a = W[r0 + j, col]
                b = W[r0 + j + 1, col]
                W[r0 + j, col] = c * a + s * b
                W[r0 + j + 1, col] = c * b - s * a
            _rotate(W, j, j + 1, c, s, n)


@njit(cache=True, fastmath=_FASTMATH)
def _minimiser(W, x, q, n):
    """The minimiser ``x`` on the active manifold and its multipliers (module docstring)."""
    r0 = 2 * n
    w = 4 * n + _W
    g = 4 * n + _G
    lam = 4 * n + _LAM
    b_W = 4 * n + _B
    for i in range(q):
        s = W[b_W, i]
        for k in range(i):
            s -= W[r0 + k, i] * W[w, k]
        W[w, i] = s / W[r0 + i, i]
    for k in range(n):
        x[k] = 0.0
    for j in range(n):
        c = W[w, j] if j < q else -W[g, j]
        for k in range(n):
            x[k] += c * W[j, k]
    for i in range(q - 1, -1, -1):
        s = W[w, i] + W[g, i]
        for k in range(i + 1, q):
            s -= W[r0 + i, k] * W[lam, k]
        W[lam, i] = s / W[r0 + i, i]


# One compiled kernel: the active-set iterations run in one frame on the shared workspace.
@njit(cache=True, fastmath=_FASTMATH)
def _attempt(H, f, A, l, u, active, x, y, W, rows, max_iter, tol):
    """One solve from the start given by ``active``; see :func:`solve`."""
    n = x.shape[0]
    m = l.shape[0]
    r0 = 2 * n
    d = 4 * n + _D
    r = 4 * n + _R
    lam = 4 * n + _LAM
    g = 4 * n + _G
    b_W = 4 * n + _B

    for i in range(n):
        for k in range(n):
            W[i, k] = W[n + i, k]
    for j in range(n):
        s = 0.0
        for k in range(n):
            s += W[j, k] * f[k]
        W[g, j] = s

    # Warm start: equality rows first (always), then the caller's inequality sides.
    q = 0
    for phase in range(2):
        for i in range(m):
            if phase == 0:
                if l[i] != u[i]:
                    continue
                sigma = 1.0
            else:
                if l[i] == u[i] or active[i] == 0:
                    continue
                sigma = 1.0 if active[i] < 0 else -1.0
            bound = l[i] if sigma > 0 else -u[i]
            d2sq, noise2 = _direction(W, A, i, sigma, q, n)
            if abs(bound) >= INF_BOUND or not (d2sq > DEPENDENCE_TOL * noise2):
                active[i] = 0
                continue
            _add(W, q, n)
            rows[q] = i
            W[b_W, q] = bound
            active[i] = -1 if sigma > 0 else 1
            q += 1

    iterations = 0
    _minimiser(W, x, q, n)
    while True:
        worst = 0.0
        k_worst = -1
        for k in range(q):
            row = rows[k]
            if l[row] != u[row] and W[lam, k] < worst:
                worst = W[lam, k]
                k_worst = k
        if k_worst < 0:
            break
        active[rows[k_worst]] = 0
        _drop(W, rows, k_worst, q, n)
        q -= 1
        iterations += 1
        _minimiser(W, x, q, n)

    while True:
        # Step 1: the most violated side of an inactive row, scaled by the row norm.
        p = -1
        sigma = 0.0
        best = 0.0
        for i in range(m):
            if active[i] != 0:
                continue
            ax = 0.0
            norm2 = 0.0
            for k in range(n):
                ax += A[i, k] * x[k]
                norm2 += A[i, k] * A[i, k]
            if not math.isfinite(ax):
                return NOT_FINITE, iterations
            for side in (1.0, -1.0):
                bound = l[i] if side > 0 else u[i]
                if abs(bound) >= INF_BOUND:
                    continue
                violation = side * (bound - ax)
                if violation > tol * max(1.0, abs(bound)):
                    score = violation / math.sqrt(norm2) if norm2 > 0.0 else math.inf
                    if score > best:
                        best = score
                        p = i
                        sigma = side
        if p < 0:
            for k in range(n):
                if not math.isfinite(x[k]):
                    return NOT_FINITE, iterations
            for i in range(m):
                y[i] = 0.0
            for k in range(q):
                row = rows[k]
                # y = -sigma lambda: H x + f + A'y = 0 with y <= 0 at lower bounds. An
                # inequality multiplier is >= 0 but for round-off in its recomputation.
                lam_k = W[lam, k] if l[row] == u[row] else max(W[lam, k], 0.0)
                y[row] = lam_k if active[row] > 0 else -lam_k
            return SOLVED, iterations

        b_plus = l[p] if sigma > 0 else -u[p]
        while True:
            # Step 2: primal direction z = J2 d2, dual direction r = R^-1 d1.
            if iterations >= max_iter:
                return MAX_ITER, iterations
            iterations += 1
            d2sq, noise2 = _direction(W, A, p, sigma, q, n)
            r_max = 0.0
            for i in range(q - 1, -1, -1):
                s = W[d, i]
                for k in range(i + 1, q):
                    s -= W[r0 + i, k] * W[r, k]
                W[r, i] = s / W[r0 + i, i]
                r_max = max(r_max, abs(W[r, i]))
            t1 = math.inf
            k_drop = -1
            for k in range(q):
                if W[r, k] > DUAL_STEP_TOL * r_max and l[rows[k]] != u[rows[k]]:
                    t = max(W[lam, k], 0.0) / W[r, k]
                    if t < t1:
                        t1 = t
                        k_drop = k
            dependent = not (d2sq > DEPENDENCE_TOL * noise2)
            if dependent and k_drop < 0:
                # n+ = N r with r <= 0 on the inequalities: Farkas certificate
                # n+ - N r = 0 with weights 1 on n+ and -r_k >= 0 on the active sides
                # (round-off entries r_k > 0 below the dual step tolerance are dropped).
                for i in range(m):
                    y[i] = 0.0
                y[p] = -sigma
                for k in range(q):
                    row = rows[k]
                    r_k = W[r, k] if l[row] == u[row] else min(W[r, k], 0.0)
                    y[row] = -r_k if active[row] > 0 else r_k
                return INFEASIBLE, iterations
            t2 = math.inf
            if not dependent:
                s = -b_plus
                for k in range(n):
                    s += sigma * A[p, k] * x[k]
                t2 = max(-s / d2sq, 0.0)
            if t2 <= t1:
                # Full step: n+ joins; x and lambda follow from the new factorisation.
                _add(W, q, n)
                rows[q] = p
                W[b_W, q] = b_plus
                active[p] = -1 if sigma > 0 else 1
                q += 1
                _minimiser(W, x, q, n)
                break
            # Partial step: the multiplier of k_drop reaches zero first; that row leaves.
            if not dependent:
                for k in range(n):
                    s = 0.0
                    for j in range(q, n):
                        s += W[d, j] * W[j, k]
                    x[k] += t1 * s
            for k in range(q):
                W[lam, k] -= t1 * W[r, k]
            active[rows[k_drop]] = 0
            _drop(W, rows, k_drop, q, n)
            q -= 1


@njit(cache=True, fastmath=_FASTMATH)
def solve(H, f, A, l, u, active, x, y, work, iwork, max_iter=DEFAULT_MAX_ITER,
          tol=DEFAULT_TOL):
    """Solve ``min 1/2 x'Hx + f'x  s.t.  l <= A x <= u`` (callable from numba code).

    Args:
        H: Hessian, (n, n), symmetric positive definite; only its lower triangle enters
            the factorisation.
        f: Linear cost, (n,).
        A: Constraint rows, (m, n).
        l: Lower bounds, (m,); ``<= -1e30`` (or ``-inf``) for none.
        u: Upper bounds, (m,); ``>= 1e30`` (or ``inf``) for none; ``l == u`` is an
            equality.
        active: Integer array (m,), read as the warm start and overwritten with the
            final active set: 0 inactive, -1 at the lower bound, +1 at the upper bound
            (either for an equality row). All zero (cold start) after a failed solve.
        x: Output, (n,): the solution, NaN unless SOLVED.
        y: Output, (m,): multipliers when SOLVED (``H x + f + A' y = 0``), the Farkas
            certificate when INFEASIBLE (see the module docstring), else undefined.
        work: Float workspace of :func:`make_workspace` for this n.
        iwork: Integer workspace of :func:`make_workspace` for this n.
        max_iter: Iteration limit of each attempt (a warm and, if needed, a cold one).
        tol: Relative primal feasibility tolerance: a side is violated when it misses
            its bound by more than ``tol * max(1, |bound|)``.

    Returns:
        ``(status, iterations)``: one of SOLVED, INFEASIBLE, MAX_ITER,
        NOT_POSITIVE_DEFINITE, NOT_FINITE, BAD_SHAPE, and the iterations of all
        attempts. After BAD_SHAPE no argument has been touched.
    """
    n = x.shape[0]
    m = l.shape[0]
    if (H.shape != (n, n) or f.shape[0] != n or A.shape != (m, n) or u.shape[0] != m
            or active.shape[0] != m or y.shape[0] != m
            or work.shape != (4 * n + _N_VECTORS, n) or iwork.shape[0] != n + 1):
        return BAD_SHAPE, 0
    status = _factor(H, work, iwork, n)
    iterations = 0
    if status == SOLVED:
        for i in range(m):
            if not (l[i] <= u[i]):
                status = INFEASIBLE if l[i] == l[i] and u[i] == u[i] else NOT_FINITE
            elif l[i] >= INF_BOUND or u[i] <= -INF_BOUND:
                status = INFEASIBLE
            if status != SOLVED:
                for k in range(m):
                    y[k] = 0.0
                break
    if status == SOLVED:
        warm = False
        for i in range(m):
            warm |= active[i] != 0 and l[i] != u[i]
        status, iterations = _attempt(H, f, A, l, u, active, x, y, work, iwork, max_iter, tol)
        if status != SOLVED and warm:
            for i in range(m):
                active[i] = 0
            status, cold = _attempt(H, f, A, l, u, active, x, y, work, iwork, max_iter, tol)
            iterations += cold
    if status != SOLVED:
        for i in range(m):
            active[i] = 0
        for k in range(n):
            x[k] = np.nan
    return status, iterations
