"""Time-varying exponential control barrier functions of relative degree two.

A position-level barrier ``h(t, p) >= 0`` on a task position ``p`` in R^k (a foot
position, a joint angle, ...) has relative degree two with respect to the virtual input
``mu`` when the task acceleration is affine in it::

    p_ddot = pdd0 + Pdd @ mu

(for input-output linearisation of a robot with ``p = p(q)``: ``pdd0 = J q_ddot(u*) +
J_dot q_dot`` and ``Pdd = J (dq_ddot/dmu)``). Following the paper, sec. 3.2, eq. (23)-(25),
the exponential CBF is

    B = h_dot + gamma1 h,                                   (23)
    B_dot + gamma B >= 0,                                   (24)

which is ``(d/dt + gamma1)(d/dt + gamma) h >= 0`` (25): ``gamma1`` and ``gamma`` are the
poles of the constraint dynamics, and enforcing (24) keeps ``B >= 0`` and hence ``h >= 0``
for all time if it holds initially. The chain rule along ``p(t)`` gives::

    h_dot  = h_t + h_p . p_dot
    h_ddot = h_tt + 2 h_pt . p_dot + p_dot' h_pp p_dot + h_p . (pdd0 + Pdd mu)

so that (24) is the affine row ``a + b . mu >= 0`` with::

    a = h_tt + 2 h_pt . p_dot + p_dot' h_pp p_dot + h_p . pdd0
        + (gamma1 + gamma) h_dot + gamma gamma1 h
    b = h_p @ Pdd

This is the time-varying CBF condition (22) written for the ECBF; its explicit-time terms
``h_t``, ``h_tt`` and ``h_pt`` are the ``dB/dt`` of eq. (33).

Robustness (paper, Remark 3): the time derivatives of ``h`` describe how the constraint
set moves and do not depend on the dynamics, so they carry no model uncertainty. The
only uncertain quantity in the row is the task acceleration, ``p_ddot_true = p_ddot_nom +
Delta1 + Delta2 mu``, which enters through ``h_p``; the row therefore reports ``w = h_p``
as the weight mapping that uncertainty onto it, for use with a task-acceleration channel
of :class:`safety_filter.core.robust_qp.RobustCBFCLFQP`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_filter.exceptions import InvalidInputError


@dataclass(frozen=True, eq=False)  # arrays: identity, not element-wise, equality
class ECBFRow:
    """One ECBF condition ``a + b . mu >= 0`` and the barrier values it came from.

    Attributes:
        a: Constant part of the row.
        b: Coefficients on the virtual input, shape (m_in,).
        w: Weight of the task-acceleration uncertainty on the row, ``h_p``, shape (k,).
        h: Barrier value ``h(t, p)``.
        h_dot: Total time derivative of ``h`` along the current velocity.
        B: Exponential CBF value ``h_dot + gamma1 h``.
    """

    a: float
    b: np.ndarray
    w: np.ndarray
    h: float
    h_dot: float
    B: float


def _vector(name: str, value: object, k: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (k,):
        raise InvalidInputError(f"{name} must have shape ({k},), got {array.shape}")
    return array


def tv_ecbf_row(
    h: float,
    h_t: float,
    h_tt: float,
    h_p: np.ndarray,
    h_pt: np.ndarray,
    h_pp: np.ndarray,
    p_dot: np.ndarray,
    pdd0: np.ndarray,
    Pdd: np.ndarray,
    gamma1: float,
    gamma: float,
) -> ECBFRow:
    """Build the time-varying ECBF row of a relative-degree-two position barrier.

    Args:
        h: Barrier value ``h(t, p)``; the safe set is ``h >= 0``.
        h_t: Partial derivative ``dh/dt`` at fixed ``p``.
        h_tt: Second partial derivative ``d2h/dt2`` at fixed ``p``.
        h_p: Gradient ``dh/dp``, shape (k,).
        h_pt: Mixed partial ``d/dt (dh/dp)``, shape (k,).
        h_pp: Hessian ``d2h/dp2``, shape (k, k), symmetric.
        p_dot: Task velocity, shape (k,).
        pdd0: Task acceleration at ``mu = 0``, shape (k,).
        Pdd: Sensitivity of the task acceleration to ``mu``, shape (k, m_in).
        gamma1: ECBF pole on ``h`` (eq. 23), > 0.
        gamma: ECBF pole on ``B`` (eq. 24), > 0.

    Returns:
        The row ``a + b . mu >= 0`` together with ``w = h_p``, ``h``, ``h_dot`` and ``B``.

    Raises:
        InvalidInputError: On a wrong shape, a non-finite value or a non-positive pole.
    """
    h_p = np.asarray(h_p, dtype=np.float64)
    if h_p.ndim != 1:
        raise InvalidInputError(f"h_p must be one-dimensional, got shape {h_p.shape}")
    k = h_p.shape[0]
    h_pt = _vector("h_pt", h_pt, k)
    p_dot = _vector("p_dot", p_dot, k)
    pdd0 = _vector("pdd0", pdd0, k)
    h_pp = np.asarray(h_pp, dtype=np.float64)
    if h_pp.shape != (k, k):
        raise InvalidInputError(f"h_pp must have shape ({k}, {k}), got {h_pp.shape}")
    Pdd = np.asarray(Pdd, dtype=np.float64)
    if Pdd.ndim != 2 or Pdd.shape[0] != k:
        raise InvalidInputError(f"Pdd must have shape ({k}, m_in), got {Pdd.shape}")
    for name, pole in (("gamma1", gamma1), ("gamma", gamma)):
        if not (math.isfinite(pole) and pole > 0):
            raise InvalidInputError(f"{name} must be finite and > 0, got {pole!r}")
    h, h_t, h_tt = float(h), float(h_t), float(h_tt)

    h_dot = h_t + float(h_p @ p_dot)
    # The drift of h_ddot: everything except the h_p . Pdd mu term.
    h_ddot_0 = h_tt + 2.0 * float(h_pt @ p_dot) + float(p_dot @ h_pp @ p_dot) + float(h_p @ pdd0)
    a = h_ddot_0 + (gamma1 + gamma) * h_dot + gamma * gamma1 * h
    b = h_p @ Pdd
    if not (math.isfinite(a) and np.isfinite(b).all()):
        raise InvalidInputError("ECBF row is not finite; check the barrier data for NaN/inf")
    return ECBFRow(a=a, b=b, w=h_p.copy(), h=h, h_dot=h_dot, B=h_dot + gamma1 * h)
