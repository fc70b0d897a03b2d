"""Rapidly exponentially stabilizing control Lyapunov function (Ames et al., TAC 2014).

For an input-output linearized system with outputs ``y`` (m,) and ``y_ddot = mu``, the
transverse state is ``eta = (y, y_dot)`` and ``eta_dot = F eta + G mu`` with
``F = [[0, I], [0, 0]]``, ``G = [[0], [I]]`` (paper eq. 8-10). With a Hurwitz
``A = F - G K`` for ``K = [I, 2I]`` (critically damped in the scaled time),
``P`` solves ``A' P + P A = -Q`` (paper eq. 14) and the RES-CLF is
``V = eta' P_eps eta`` with ``P_eps = I_eps P I_eps``, ``I_eps = diag(I / eps, I)``.
Its derivative is ``V_dot = Lf_V + Lg_V mu`` with ``Lf_V = eta'(F' P_eps + P_eps F) eta``
and ``Lg_V = 2 eta' P_eps G`` (eq. 15-16); the CLF condition
``V_dot + lambda V <= delta`` uses ``lambda = c3 / eps``, ``c3 = min eig(Q) / max eig(P)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import solve_continuous_lyapunov

from safety_filter.exceptions import InvalidInputError


@dataclass(frozen=True)
class CLFValue:
    """The CLF at one state.

    Attributes:
        V: value (scalar). Lf_V: drift term (scalar). Lg_V: input row, (m,).
        lam: the required decay rate lambda, 1/s.
    """

    V: float
    Lf_V: float
    Lg_V: np.ndarray
    lam: float


class RESCLF:
    """RES-CLF of an m-output double-integrator chain.

    Args:
        m: number of outputs.
        epsilon: time scale, s (smaller = faster convergence, larger gains).
        Q: positive-definite weight of the Lyapunov equation, (2m, 2m); default I.

    Attributes:
        P_eps: the scaled Lyapunov matrix, (2m, 2m).
        FP: ``F' P_eps + P_eps F``, (2m, 2m) (``Lf_V = eta' FP eta``).
        lam: the required decay rate lambda, 1/s.
    """

    def __init__(self, m: int, epsilon: float, Q: np.ndarray | None = None) -> None:
        if m < 1:
            raise InvalidInputError("m must be >= 1")
        if not (np.isfinite(epsilon) and epsilon > 0.0):
            raise InvalidInputError(f"epsilon must be a positive number of seconds, got {epsilon}")
        I, Z = np.eye(m), np.zeros((m, m))
        self.m, self.epsilon = m, float(epsilon)
        self.F = np.block([[Z, I], [Z, Z]])
        self.G = np.vstack([Z, I])
        A = self.F - self.G @ np.hstack([I, 2.0 * I])
        Q = np.eye(2 * m) if Q is None else np.asarray(Q, dtype=float)
        if Q.shape != (2 * m, 2 * m) or np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) <= 0.0):
            raise InvalidInputError("Q must be symmetric positive definite of shape (2m, 2m)")
        self.P = solve_continuous_lyapunov(A.T, -Q)
        I_eps = np.diag(np.r_[np.full(m, 1.0 / epsilon), np.ones(m)])
        self.P_eps = I_eps @ self.P @ I_eps
        self.FP = self.F.T @ self.P_eps + self.P_eps @ self.F
        c3 = float(np.min(np.linalg.eigvalsh(Q)) / np.max(np.linalg.eigvalsh(self.P)))
        self.lam = c3 / epsilon

    def __call__(self, y: np.ndarray, y_dot: np.ndarray) -> CLFValue:
        """Evaluate the CLF.

        Args:
            y: outputs, (m,).
            y_dot: their rates, (m,).
        """
        y = np.asarray(y, dtype=float)
        y_dot = np.asarray(y_dot, dtype=float)
        if y.shape != (self.m,) or y_dot.shape != (self.m,):
            raise InvalidInputError(f"y and y_dot must have shape ({self.m},), got {y.shape} "
                                    f"and {y_dot.shape}")
        V, Lf_V, Lg_V = clf_terms_kernel(self.P_eps, self.FP, y, y_dot)
        return CLFValue(V=V, Lf_V=Lf_V, Lg_V=Lg_V, lam=self.lam)


@njit(cache=True)
def clf_terms_kernel(P_eps, FP, y, y_dot):
    """V = eta' P_eps eta, Lf_V = eta' FP eta and Lg_V = 2 (P_eps eta)[m:] for eta = (y, y_dot).

    Compiled: at 1 kHz the eight-dimensional products cost less than NumPy's call
    overhead.
    """
    m = y.shape[0]
    eta = np.empty(2 * m)
    eta[:m] = y
    eta[m:] = y_dot
    V = 0.0
    Lf_V = 0.0
    Lg_V = np.empty(m)
    for i in range(2 * m):
        p_i = 0.0
        f_i = 0.0
        for j in range(2 * m):
            p_i += P_eps[i, j] * eta[j]
            f_i += FP[i, j] * eta[j]
        V += eta[i] * p_i
        Lf_V += eta[i] * f_i
        if i >= m:
            Lg_V[i - m] = 2.0 * p_i
    return V, Lf_V, Lg_V
