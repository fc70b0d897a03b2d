"""Two-circle stepping-stone barriers for a planar swing foot (paper sec. 5, Fig. 2).

The swing foot position relative to the stance foot is ``p = (l_f, h_f)`` (m): forward
distance and height. A landing window ``[l_min(t), l_max(t)]`` ahead of the stance foot
is enforced during the whole swing by keeping the foot

* inside circle O1, centred ``R1`` behind the stance foot with radius ``R1 + l_max``::

      h1(t, p) = R1 + l_max(t) - sqrt((R1 + l_f)^2 + h_f^2) >= 0

* outside circle O2, centred ``R2`` below the midpoint ``l_min / 2``, through the stance
  foot and the point ``(l_min, 0)``::

      h2(t, p) = sqrt((R2 + h_f)^2 + (l_f - l_min/2)^2) - sqrt(R2^2 + (l_min/2)^2) >= 0

(paper eq. 40). At touchdown (``h_f = 0``, foot ahead) they force
``l_min <= l_f <= l_max`` (eq. 39). ``R1`` large makes h1 almost the vertical wall
``l_f <= l_max``; ``R2`` sets how high the foot must stay while it is over the gap
(the arc rises ``sqrt(R2^2 + (l_min/2)^2) - R2`` above the ground midway). Each barrier
comes with the partial derivatives that :func:`safety_filter.core.ecbf.tv_ecbf_row` needs,
including the explicit time derivatives from the moving window (``l_dot``, ``l_ddot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from safety_filter.exceptions import InvalidInputError
from stepstone_gym.footstep import R1_DEFAULT, R2_DEFAULT, footstep_barriers


@dataclass(frozen=True)
class BarrierPartials:
    """h(t, p) and its partial derivatives at one point.

    Attributes:
        h: value (m). h_t: dh/dt (m/s). h_tt: d2h/dt2 (m/s^2).
        h_p: gradient in p, (2,). h_pt: d/dt of the gradient, (2,) (1/s).
        h_pp: Hessian in p, (2, 2) (1/m).
    """

    h: float
    h_t: float
    h_tt: float
    h_p: np.ndarray
    h_pt: np.ndarray
    h_pp: np.ndarray


@dataclass(frozen=True)
class TwoCircleBarrier:
    """The footstep barriers h1 (upper edge) and h2 (lower edge).

    Attributes:
        R1: radius offset of O1, m (> 0).
        R2: depth of O2's centre below the ground, m (> 0).
    """

    R1: float = R1_DEFAULT
    R2: float = R2_DEFAULT

    def __post_init__(self) -> None:
        for name in ("R1", "R2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidInputError(f"{name} must be a positive length in m, got {value}")

    def upper(self, p: np.ndarray, l_max: float, l_max_dot: float, l_max_ddot: float):
        """h1 and its partials (inside O1: l_f <= l_max at touchdown).

        Args:
            p: swing foot (l_f, h_f), (2,), m.
            l_max: window upper edge, m.
            l_max_dot: its rate, m/s.
            l_max_ddot: its second derivative, m/s^2.
        """
        v = np.array([self.R1 + p[0], p[1]])
        rho = math.hypot(v[0], v[1])
        return BarrierPartials(
            h=footstep_barriers(p[0], p[1], 0.0, l_max, self.R1, self.R2)[0],
            h_t=l_max_dot,
            h_tt=l_max_ddot,
            h_p=-v / rho,
            h_pt=np.zeros(2),
            h_pp=-(np.eye(2) / rho - np.outer(v, v) / rho**3),
        )

    def lower(self, p: np.ndarray, l_min: float, l_min_dot: float, l_min_ddot: float):
        """h2 and its partials (outside O2: l_f >= l_min at touchdown).

        The arguments are those of :meth:`upper`, with the window's lower edge ``l_min``
        and its two derivatives in place of the upper edge's.
        """
        a, a_dot, a_ddot = 0.5 * l_min, 0.5 * l_min_dot, 0.5 * l_min_ddot
        w = np.array([p[0] - a, self.R2 + p[1]])
        rho = math.hypot(w[0], w[1])
        r0 = math.hypot(self.R2, a)
        dh_da = -w[0] / rho - a / r0
        d2h_da2 = w[1] ** 2 / rho**3 - self.R2**2 / r0**3
        dhp_da = np.array([-(w[1] ** 2), w[1] * w[0]]) / rho**3
        return BarrierPartials(
            h=footstep_barriers(p[0], p[1], l_min, 0.0, self.R1, self.R2)[1],
            h_t=dh_da * a_dot,
            h_tt=d2h_da2 * a_dot**2 + dh_da * a_ddot,
            h_p=w / rho,
            h_pt=dhp_da * a_dot,
            h_pp=np.eye(2) / rho - np.outer(w, w) / rho**3,
        )

    def ecbf_rows(
        self,
        p: np.ndarray,
        p_dot: np.ndarray,
        pdd0: np.ndarray,
        Pdd: np.ndarray,
        window: tuple[float, float, float, float, float, float],
        gamma1: float,
        gamma: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float, float]]:
        """Both ECBF rows ``a + b mu >= 0`` in one pass (the 1 kHz path).

        The same chain rule as :func:`safety_filter.core.ecbf.tv_ecbf_row` applied to
        :meth:`upper` and :meth:`lower` (a test checks they agree), as compiled scalar
        arithmetic: two barriers do not amortize numpy's per-call overhead.

        Args:
            p: swing foot (l_f, h_f), (2,), m.
            p_dot: its velocity, (2,), m/s.
            pdd0: its acceleration at mu = 0, (2,), m/s^2.
            Pdd: its acceleration per unit mu, (2, m).
            window: (l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot), SI.
            gamma1: ECBF pole of h, 1/s.
            gamma: ECBF pole of B, 1/s.

        Returns:
            a (2,), b (2, m), w = grad_p h (2, 2) and (h1, h2, B1, B2).
        """
        a, b, w, h1, h2, B1, B2 = ecbf_rows_kernel(
            self.R1, self.R2, p, p_dot, pdd0, Pdd, window, gamma1, gamma)
        return a, b, w, (h1, h2, B1, B2)


@njit(cache=True)
def ecbf_rows_kernel(R1, R2, p, p_dot, pdd0, Pdd, window, gamma1, gamma):
    """Kernel of :meth:`TwoCircleBarrier.ecbf_rows`: a, b, w, h1, h2, B1, B2."""
    l_f, h_f = p[0], p[1]
    vx, vz = p_dot[0], p_dot[1]
    l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot = window
    v2 = vx * vx + vz * vz
    gg, g_sum = gamma * gamma1, gamma + gamma1
    # h1: inside O1.
    ux, uz = R1 + l_f, h_f
    rho1 = math.hypot(ux, uz)
    h1 = R1 + l_max - rho1
    g1x, g1z = -ux / rho1, -uz / rho1
    uv = ux * vx + uz * vz
    h1_dot = l_max_dot + g1x * vx + g1z * vz
    a1 = l_max_ddot - (v2 / rho1 - uv * uv / rho1**3) + (g_sum * h1_dot + gg * h1)
    # h2: outside O2 (centre l_min/2 ahead, R2 below the ground).
    half, half_dot, half_ddot = 0.5 * l_min, 0.5 * l_min_dot, 0.5 * l_min_ddot
    wx, wz = l_f - half, R2 + h_f
    rho2 = math.hypot(wx, wz)
    r0 = math.hypot(R2, half)
    h2 = rho2 - r0
    g2x, g2z = wx / rho2, wz / rho2
    dh_da = -g2x - half / r0
    d2h_da2 = wz * wz / rho2**3 - R2**2 / r0**3
    wv = wx * vx + wz * vz
    h2_dot = dh_da * half_dot + g2x * vx + g2z * vz
    mixed = half_dot * (-wz * wz * vx + wz * wx * vz) / rho2**3  # h_pt . p_dot
    a2 = (d2h_da2 * half_dot**2 + dh_da * half_ddot + 2.0 * mixed
          + (v2 / rho2 - wv * wv / rho2**3) + (g_sum * h2_dot + gg * h2))
    w = np.array([[g1x, g1z], [g2x, g2z]])
    a = np.array([a1 + g1x * pdd0[0] + g1z * pdd0[1], a2 + g2x * pdd0[0] + g2z * pdd0[1]])
    m = Pdd.shape[1]
    b = np.empty((2, m))
    for k in range(m):
        b[0, k] = g1x * Pdd[0, k] + g1z * Pdd[1, k]
        b[1, k] = g2x * Pdd[0, k] + g2z * Pdd[1, k]
    return a, b, w, h1, h2, h1_dot + gamma1 * h1, h2_dot + gamma1 * h2
