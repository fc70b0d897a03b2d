"""Pluggable dense QP backends with a common, verified result type.

Every backend solves::

    minimize    1/2 x' H x + f' x
    subject to  l <= A x <= u

with ``n`` variables and ``m`` rows fixed when the backend is constructed, so each backend
can allocate its workspace once and reuse it every control tick. A row is one-sided with
``l = -inf`` or ``u = +inf`` and an equality with ``l = u``. ``H`` must be symmetric and
positive semidefinite (DAQP and OSQP handle a singular ``H``; quadprog and activeset need
it positive definite and report :class:`~safety_filter.exceptions.SolverError`
otherwise).

The solvers' own claims are not trusted: after every solve the base class recomputes the
bound violation of ``A x`` and downgrades a claimed ``SOLVED`` to ``INACCURATE`` when the
violation exceeds ``feas_tol`` relative to ``max(1, |bound|)``. OSQP with loose
tolerances returns "solved" points that violate rows by 1e-2 or more (see
``/work/shared/notes/toolchain.md``), which is exactly what a safety filter must not hide.

The backends run inside a 1 kHz loop, so the per-call path avoids allocating anything
bigger than the returned solution and keeps the number of NumPy calls small.
"""

from __future__ import annotations

import abc
import enum
import math
import time
from dataclasses import dataclass
from typing import ClassVar

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from safety_filter.core import dense_qp, kernels
from safety_filter.exceptions import InvalidInputError, SolverError
from safety_filter.options import (
    DEFAULT_BACKEND,  # noqa: F401 (re-exported)
    QP_BACKENDS,
    installed_backends,
)

try:
    import quadprog
except ImportError:  # quadprog is an optional (dev) dependency
    quadprog = None

#: Magnitude used for "infinite" bounds; DAQP and OSQP both treat +/-1e30 as unbounded.
INF_BOUND = 1e30

#: Default relative bound violation above which a claimed solution is INACCURATE.
DEFAULT_FEAS_TOL = 1e-6

# The ufunc reductions skip the Python-level wrappers of ndarray.max/min/sum (~2x faster on
# the short vectors of this hot loop); max and min propagate NaN.
_max = np.maximum.reduce
_min = np.minimum.reduce
_sum = np.add.reduce



class QPStatus(enum.Enum):
    """Outcome of one backend solve."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    INACCURATE = "inaccurate"
    MAX_ITER = "max_iter"
    ERROR = "error"


@dataclass(frozen=True, eq=False)  # arrays: identity, not element-wise, equality
class QPSolution:
    """Result of one backend solve.

    Attributes:
        x: Primal solution, shape (n,), read-only. NaN where the solver gave none.
        status: Outcome, after our own feasibility check.
        iterations: Iterations reported by the solver.
        solve_time_s: Wall time of the backend call (data transfer plus solve) in seconds.
        max_violation: ``max_i max(l_i - (A x)_i, (A x)_i - u_i, 0)``, computed by us for
            every solution (``inf`` when ``x`` is not finite).
        objective: ``1/2 x' H x + f' x`` at ``x``, computed by us (NaN when ``x`` is not
            finite).
    """

    x: np.ndarray
    status: QPStatus
    iterations: int
    solve_time_s: float
    max_violation: float
    objective: float

    @property
    def solved(self) -> bool:
        """Whether the solution is optimal and verified feasible."""
        return self.status is QPStatus.SOLVED


def _check_size(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise InvalidInputError(f"{name} must be a finite positive number, got {value!r}")
    return float(value)


def _as_float_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise InvalidInputError(f"{name} must have shape {shape}, got {array.shape}")
    return array


class QPBackend(abc.ABC):
    """Common interface and result verification of the dense QP backends.

    Subclasses implement :meth:`_solve`; :meth:`solve` validates the data, clips infinite
    bounds to :data:`INF_BOUND`, times the backend call and verifies the answer.

    Attributes:
        name: Registry name of the backend.
        n: Number of variables.
        m: Number of constraint rows.
        feas_tol: Relative feasibility tolerance of the verification.
    """

    name: ClassVar[str]

    def __init__(self, n: int, m: int, *, feas_tol: float = DEFAULT_FEAS_TOL) -> None:
        """Allocate the buffers shared by all backends.

        Args:
            n: Number of variables, >= 1.
            m: Number of constraint rows, >= 1.
            feas_tol: Relative bound violation above which a claimed solution is reported
                as ``INACCURATE``.

        Raises:
            InvalidInputError: On a bad size or tolerance.
        """
        self.n = _check_size("n", n, 1)
        self.m = _check_size("m", m, 1)
        self.feas_tol = _check_positive("feas_tol", feas_tol)
        self._shape_H = (self.n, self.n)
        self._shape_f = (self.n,)
        self._shape_A = (self.m, self.n)
        self._shape_b = (self.m,)
        # Work buffers reused every call, so the hot path allocates only the solution.
        self._l = np.empty(self.m)
        self._u = np.empty(self.m)
        self._tmp = np.empty(self.m)

    @abc.abstractmethod
    def cold_start(self) -> None:
        """Forget the warm start: the next solve starts as the first one did.

        A solve's result then depends on its data alone, not on the solves before it.
        """

    def solve(
        self,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        l: np.ndarray,
        u: np.ndarray,
        *,
        check: bool = True,
    ) -> QPSolution:
        """Solve the QP and verify the answer.

        Args:
            H: Hessian, shape (n, n), symmetric positive semidefinite.
            f: Linear cost, shape (n,).
            A: Constraint matrix, shape (m, n).
            l: Lower bounds, shape (m,); ``-inf`` for none.
            u: Upper bounds, shape (m,); ``+inf`` for none.
            check: Validate shapes and values. A caller that assembles the data itself
                and has already checked it (as :class:`RobustCBFCLFQP` does) may pass
                False to skip the redundant work; it must then pass float64 arrays of the
                right shapes with finite ``H``, ``f``, ``A`` and no NaN bounds.

        Returns:
            The verified solution.

        Raises:
            InvalidInputError: Wrong shape, NaN/inf in ``H``, ``f``, ``A``, NaN in a bound,
                ``l = +inf``, ``u = -inf`` or ``l > u`` (only when ``check``).
            SolverError: The solver library failed.
        """
        if check:
            H, f, A, l, u = self._validated(H, f, A, l, u)
        # Clipping maps +/-inf onto the solvers' "infinite" value and keeps the relative
        # violation below free of inf/inf.
        np.maximum(l, -INF_BOUND, out=self._l)
        np.minimum(u, INF_BOUND, out=self._u)
        start = time.perf_counter()
        x, status, iterations = self._solve(H, f, A, self._l, self._u)
        solve_time_s = time.perf_counter() - start
        return self._verified(x, status, iterations, solve_time_s, H, f, A)

    @abc.abstractmethod
    def _solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, QPStatus, int]:
        """Run the solver on validated data with bounds clipped to +/-:data:`INF_BOUND`.

        Returns:
            A fresh primal array of shape (n,) that the caller may keep, the solver's own
            status and its iteration count.
        """

    def _validated(
        self, H: object, f: object, A: object, l: object, u: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        H = _as_float_array("H", H, self._shape_H)
        f = _as_float_array("f", f, self._shape_f)
        A = _as_float_array("A", A, self._shape_A)
        l = _as_float_array("l", l, self._shape_b)
        u = _as_float_array("u", u, self._shape_b)
        # One reduction per array detects any NaN/inf (they propagate through the sum);
        # only on a hit do we pay for the element-wise test, which also rules out the
        # harmless case of finite entries whose sum overflows.
        if not math.isfinite(_sum(H, None) + _sum(f) + _sum(A, None)):
            for name, array in (("H", H), ("f", f), ("A", A)):
                if not np.isfinite(array).all():
                    raise InvalidInputError(f"{name} contains NaN or inf")
        l_max = _max(l)
        u_min = _min(u)
        # max/min propagate NaN, so these two scalars catch a NaN anywhere in the bounds.
        if math.isnan(l_max) or math.isnan(u_min):
            raise InvalidInputError("l and u must not contain NaN")
        if l_max == math.inf or u_min == -math.inf:
            raise InvalidInputError("l must be < +inf and u must be > -inf in every row")
        np.subtract(u, l, out=self._tmp)
        if _min(self._tmp) < 0.0:
            rows = np.flatnonzero(self._tmp < 0.0)
            raise InvalidInputError(f"l > u in rows {rows.tolist()}")
        return H, f, A, l, u

    def _verified(
        self,
        x: np.ndarray,
        status: QPStatus,
        iterations: int,
        solve_time_s: float,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
    ) -> QPSolution:
        objective, max_violation = kernels.residuals(H, f, A, self._l, self._u, x)
        # NaN/inf anywhere in x reaches the objective (0 * nan is nan), so this one
        # scalar test replaces a pass over x.
        if not math.isfinite(objective):
            if status is QPStatus.SOLVED:
                status = QPStatus.ERROR
            max_violation = math.inf
            objective = math.nan
        else:
            # The absolute violation bounds the relative one (scale >= 1), so the scaled
            # test is needed only on the rare ticks where the absolute one fails.
            if (
                status is QPStatus.SOLVED
                and max_violation > self.feas_tol
                and self._relative_violation(A, x) > self.feas_tol
            ):
                status = QPStatus.INACCURATE
        x.setflags(write=False)
        return QPSolution(
            x=x,
            status=status,
            iterations=int(iterations),
            solve_time_s=solve_time_s,
            max_violation=float(max_violation),
            objective=objective,
        )

    def _relative_violation(self, A: np.ndarray, x: np.ndarray) -> float:
        """Max bound violation of ``A x``, each row scaled by max(1, |bound|)."""
        return kernels.relative_violation(A, x, self._l, self._u)

    def _no_solution(self) -> np.ndarray:
        return np.full(self.n, np.nan)


# DAQP exit flags (daqp/include/constants.h): 1 optimal, 2 soft-optimal, -1 infeasible,
# -2 cycling, -3 unbounded, -4 iteration limit, -5 non-convex, -6 overdetermined initial
# active set, -7 time limit.
_DAQP_STATUS = {
    1: QPStatus.SOLVED,
    2: QPStatus.SOLVED,
    -1: QPStatus.INFEASIBLE,
    -4: QPStatus.MAX_ITER,
    -7: QPStatus.MAX_ITER,
}


class DAQPBackend(QPBackend):
    """Dual active-set solver DAQP through a persistent ``daqp.Model``.

    The model is set up at the first solve and afterwards only updated, which keeps the
    workspace and warm-starts from the previous active set. After any unsuccessful solve
    the active set is reset (cold start), so one bad tick cannot poison the next.
    A singular ``H`` is handled by DAQP's automatic proximal-point regularisation.
    """

    name = "daqp"

    def __init__(
        self,
        n: int,
        m: int,
        *,
        feas_tol: float = DEFAULT_FEAS_TOL,
        primal_tol: float = 1e-9,
        iter_limit: int = 1000,
    ) -> None:
        """Create the DAQP workspace.

        Args:
            n: Number of variables, >= 1.
            m: Number of constraint rows, >= 1.
            feas_tol: Relative feasibility tolerance of the verification.
            primal_tol: DAQP's primal feasibility tolerance; tighter than DAQP's 1e-6
                default because inactive rows may be violated by up to this much.
            iter_limit: Maximum active-set iterations per solve.

        Raises:
            InvalidInputError: On a bad size or parameter.
        """
        super().__init__(n, m, feas_tol=feas_tol)
        self._model = daqp.Model()
        # Settings given before setup() survive it (the wrapper restores them).
        self._model.settings = {
            "primal_tol": _check_positive("primal_tol", primal_tol),
            "iter_limit": _check_size("iter_limit", iter_limit, 1),
        }
        self._is_setup = False
        self._cold_start = True

    def cold_start(self) -> None:
        """Start the next solve from an empty active set."""
        self._cold_start = True

    def _solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, QPStatus, int]:
        if not self._is_setup:
            flag, _ = self._model.setup(H, f, A, u, l, np.zeros(self.m, dtype=np.intc))
            if flag < 0:
                return self._no_solution(), _DAQP_STATUS.get(flag, QPStatus.ERROR), 0
            self._is_setup = True
        elif self._cold_start:
            # A fresh all-inactive sense array discards the previous active set.
            flag = self._model.update(
                H=H, f=f, A=A, bupper=u, blower=l, sense=np.zeros(self.m, dtype=np.intc)
            )
        else:
            flag = self._model.update(H=H, f=f, A=A, bupper=u, blower=l)
        if flag < 0:
            self._cold_start = True
            return self._no_solution(), _DAQP_STATUS.get(flag, QPStatus.ERROR), 0
        x, _, exitflag, info = self._model.solve()
        status = _DAQP_STATUS.get(exitflag, QPStatus.ERROR)
        self._cold_start = status is not QPStatus.SOLVED
        return x, status, info["iterations"]


_OSQP_STATUS = {
    osqp.SolverStatus.OSQP_SOLVED: QPStatus.SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE: QPStatus.INACCURATE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: QPStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QPStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED: QPStatus.MAX_ITER,
}


class OSQPBackend(QPBackend):
    """ADMM solver OSQP 1.x with a fixed dense sparsity pattern.

    The problem is set up once, at the first solve, with every upper-triangle entry of
    ``H`` and every entry of ``A`` stored explicitly (zeros included), so that each later
    tick only calls ``update(q=, l=, u=, Px=, Ax=)`` with data arrays in that fixed order;
    no scipy matrix is built per tick and the warm start is kept. After an unsuccessful
    solve the warm start is reset to zero, since an infeasible run leaves diverging
    iterates behind.
    """

    name = "osqp"

    def __init__(
        self,
        n: int,
        m: int,
        *,
        feas_tol: float = DEFAULT_FEAS_TOL,
        eps_abs: float = 1e-7,
        eps_rel: float = 1e-7,
        max_iter: int = 10000,
        polishing: bool = True,
    ) -> None:
        """Precompute the fixed sparsity pattern.

        Args:
            n: Number of variables, >= 1.
            m: Number of constraint rows, >= 1.
            feas_tol: Relative feasibility tolerance of the verification.
            eps_abs: OSQP absolute tolerance (OSQP's 1e-3 default is far too loose for a
                safety constraint).
            eps_rel: OSQP relative tolerance.
            max_iter: Maximum ADMM iterations per solve.
            polishing: Run OSQP's active-set polishing step after ADMM.

        Raises:
            InvalidInputError: On a bad size or parameter.
        """
        super().__init__(n, m, feas_tol=feas_tol)
        self._settings = {
            # OSQP 1.x still prints "Polishing not needed ..." to stdout on solves with
            # no active constraint, whatever verbose says (osqp/osqp#785).
            "verbose": False,
            "eps_abs": _check_positive("eps_abs", eps_abs),
            "eps_rel": _check_positive("eps_rel", eps_rel),
            "max_iter": _check_size("max_iter", max_iter, 1),
            "polishing": bool(polishing),
            "warm_starting": True,
        }
        n, m = self.n, self.m
        # Upper triangle in CSC order: column j holds rows 0..j; index into H.ravel().
        cols = [j for j in range(n) for _ in range(j + 1)]
        rows = [i for j in range(n) for i in range(j + 1)]
        self._P_rows = np.array(rows, dtype=np.int64)
        self._P_indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
        self._P_take = np.array(rows, dtype=np.int64) * n + np.array(cols, dtype=np.int64)
        self._Px = np.empty(len(rows))
        # Dense A in CSC order is A.T in C order: fill a (n, m) view of the data array.
        self._A_rows = np.tile(np.arange(m, dtype=np.int64), n)
        self._A_indptr = np.arange(0, n * m + 1, m, dtype=np.int64)
        self._Adata = np.empty(n * m)
        self._Adata_T = self._Adata.reshape(n, m)
        self._solver: osqp.OSQP | None = None
        self._reset_warm_start = False

    def cold_start(self) -> None:
        """Start the next solve from x = 0, y = 0."""
        self._reset_warm_start = True

    def _solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, QPStatus, int]:
        np.take(H, self._P_take, out=self._Px)
        np.copyto(self._Adata_T, A.T)
        try:
            if self._solver is None:
                self._solver = self._setup(f, l, u)
            else:
                if self._reset_warm_start:
                    self._solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
                self._solver.update(q=f, l=l, u=u, Px=self._Px, Ax=self._Adata)
            result = self._solver.solve(raise_error=False)
        except (ValueError, osqp.OSQPException) as error:
            self._solver = None
            raise SolverError(f"OSQP failed: {error}") from error
        status = _OSQP_STATUS.get(result.info.status_val, QPStatus.ERROR)
        self._reset_warm_start = status is not QPStatus.SOLVED
        # Copy: the wrapper's array may alias solver memory overwritten by the next solve.
        return np.array(result.x, dtype=np.float64), status, result.info.iter

    def _setup(self, f: np.ndarray, l: np.ndarray, u: np.ndarray) -> osqp.OSQP:
        P = sp.csc_matrix((self._Px.copy(), self._P_rows, self._P_indptr), shape=(self.n, self.n))
        A = sp.csc_matrix(
            (self._Adata.copy(), self._A_rows, self._A_indptr), shape=(self.m, self.n)
        )
        solver = osqp.OSQP(algebra="builtin")
        solver.setup(P, f, A, l, u, **self._settings)
        return solver


class QuadprogBackend(QPBackend):
    """Goldfarb-Idnani dual active-set solver ``quadprog`` (optional dependency).

    quadprog minimizes ``1/2 x'Gx - a'x`` subject to ``C'x >= b`` with the first ``meq``
    rows as equalities, so each call rebuilds ``C`` from the finite sides of the two-sided
    rows (equalities first). It has no warm start and needs a positive definite ``H``.
    """

    name = "quadprog"

    def __init__(self, n: int, m: int, *, feas_tol: float = DEFAULT_FEAS_TOL) -> None:
        """Check that quadprog is importable.

        Args:
            n: Number of variables, >= 1.
            m: Number of constraint rows, >= 1.
            feas_tol: Relative feasibility tolerance of the verification.

        Raises:
            InvalidInputError: On a bad size or tolerance.
            SolverError: quadprog is not installed.
        """
        if quadprog is None:
            raise SolverError("the quadprog backend needs `pip install quadprog`")
        super().__init__(n, m, feas_tol=feas_tol)

    def cold_start(self) -> None:
        """Nothing to forget: quadprog has no warm start."""

    def _solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, QPStatus, int]:
        equal = l == u
        lower = (l > -INF_BOUND) & ~equal
        upper = (u < INF_BOUND) & ~equal
        C = np.concatenate((A[equal], A[lower], -A[upper])).T
        b = np.concatenate((l[equal], l[lower], -u[upper]))
        try:
            if b.size == 0:
                x, _, _, iterations, _, _ = quadprog.solve_qp(H, -f)
            else:
                x, _, _, iterations, _, _ = quadprog.solve_qp(
                    H, -f, C, b, int(np.count_nonzero(equal))
                )
        except ValueError as error:
            if "inconsistent" in str(error):
                return self._no_solution(), QPStatus.INFEASIBLE, 0
            raise SolverError(f"quadprog failed: {error}") from error
        return x, QPStatus.SOLVED, int(iterations[0])


# Kernel status codes of safety_filter.core.dense_qp; NOT_POSITIVE_DEFINITE raises instead.
_ACTIVESET_STATUS = {
    dense_qp.SOLVED: QPStatus.SOLVED,
    dense_qp.INFEASIBLE: QPStatus.INFEASIBLE,
    dense_qp.MAX_ITER: QPStatus.MAX_ITER,
    dense_qp.NOT_FINITE: QPStatus.ERROR,
    dense_qp.BAD_SHAPE: QPStatus.ERROR,
}


class ActiveSetBackend(QPBackend):
    """The project's own compiled Goldfarb-Idnani solver, :mod:`safety_filter.core.dense_qp`.

    Exact (active set) and allocation-free apart from the returned solution. The final
    active set of a solve is the warm start of the next; the kernel clears it after any
    unsuccessful solve, so the tick after a failure starts cold (as with
    :class:`DAQPBackend`). The factorisation of ``H`` is reused while ``H`` is unchanged.
    Like quadprog it needs a positive definite ``H`` and raises
    :class:`~safety_filter.exceptions.SolverError` otherwise.

    Attributes:
        active: The current warm start, (m,) int8: 0 inactive, -1 lower bound active,
            +1 upper bound active.
        y: Multipliers of the last solve, (m,) (``H x + f + A' y = 0``; see
            :func:`safety_filter.core.dense_qp.solve`), overwritten by the next solve.
    """

    name = "activeset"

    def __init__(
        self,
        n: int,
        m: int,
        *,
        feas_tol: float = DEFAULT_FEAS_TOL,
        primal_tol: float = dense_qp.DEFAULT_TOL,
        iter_limit: int = dense_qp.DEFAULT_MAX_ITER,
    ) -> None:
        """Allocate the solver workspace.

        Args:
            n: Number of variables, >= 1.
            m: Number of constraint rows, >= 1.
            feas_tol: Relative feasibility tolerance of the verification.
            primal_tol: The kernel's relative primal feasibility tolerance (a row side
                counts as violated beyond ``primal_tol * max(1, |bound|)``).
            iter_limit: Maximum active-set iterations per solve attempt.

        Raises:
            InvalidInputError: On a bad size or parameter.
        """
        super().__init__(n, m, feas_tol=feas_tol)
        self._primal_tol = _check_positive("primal_tol", primal_tol)
        self._iter_limit = _check_size("iter_limit", iter_limit, 1)
        self._work, self._iwork = dense_qp.make_workspace(self.n)
        self.active = np.zeros(self.m, dtype=np.int8)
        self.y = np.zeros(self.m)

    def cold_start(self) -> None:
        """Start the next solve from an empty active set."""
        self.active[:] = 0

    def _solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray, l: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, QPStatus, int]:
        x = np.empty(self.n)
        code, iterations = dense_qp.solve(
            H, f, A, l, u, self.active, x, self.y, self._work, self._iwork,
            self._iter_limit, self._primal_tol,
        )
        if code == dense_qp.NOT_POSITIVE_DEFINITE:
            raise SolverError("activeset: H is not positive definite")
        return x, _ACTIVESET_STATUS[code], iterations


#: Registry of backend classes by name; :func:`make_backend` looks names up here.
BACKENDS: dict[str, type[QPBackend]] = {
    backend.name: backend
    for backend in (DAQPBackend, OSQPBackend, QuadprogBackend, ActiveSetBackend)
}


def available_backends() -> tuple[str, ...]:
    """Names of the registered backends whose solver library is importable.

    Returns:
        Backend names, in registry order.
    """
    installed = installed_backends()
    return tuple(name for name in BACKENDS if name in installed or name not in QP_BACKENDS)


def make_backend(name: str, n: int, m: int, **kwargs: object) -> QPBackend:
    """Construct a registered backend.

    Args:
        name: Registry name, one of :data:`BACKENDS`.
        n: Number of variables, >= 1.
        m: Number of constraint rows, >= 1.
        **kwargs: Backend-specific keyword arguments (e.g. ``feas_tol``, ``max_iter``).

    Returns:
        The backend instance.

    Raises:
        InvalidInputError: Unknown name, bad size or parameter.
        SolverError: The backend's library is not installed.
    """
    try:
        backend = BACKENDS[name]
    except (KeyError, TypeError):
        raise InvalidInputError(
            f"unknown QP backend {name!r}; registered: {sorted(BACKENDS)}"
        ) from None
    return backend(n, m, **kwargs)
