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
comes with the partial derivatives that :func:`safety_filter.ecbf.tv_ecbf_row` needs,
including the explicit time derivatives from the moving window (``l_dot``, ``l_ddot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safety_filter.exceptions import InvalidInputError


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

    R1: float = 1.0
    R2: float = 0.5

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
            h=self.R1 + l_max - rho,
            h_t=l_max_dot,
            h_tt=l_max_ddot,
            h_p=-v / rho,
            h_pt=np.zeros(2),
            h_pp=-(np.eye(2) / rho - np.outer(v, v) / rho**3),
        )

    def lower(self, p: np.ndarray, l_min: float, l_min_dot: float, l_min_ddot: float):
        """h2 and its partials (outside O2: l_f >= l_min at touchdown).

        Args:
            p: swing foot (l_f, h_f), (2,), m.
            l_min: window lower edge, m.
            l_min_dot: its rate, m/s.
            l_min_ddot: its second derivative, m/s^2.
        """
        a, a_dot, a_ddot = 0.5 * l_min, 0.5 * l_min_dot, 0.5 * l_min_ddot
        w = np.array([p[0] - a, self.R2 + p[1]])
        rho = math.hypot(w[0], w[1])
        r0 = math.hypot(self.R2, a)
        dh_da = -w[0] / rho - a / r0
        d2h_da2 = w[1] ** 2 / rho**3 - self.R2**2 / r0**3
        dhp_da = np.array([-(w[1] ** 2), w[1] * w[0]]) / rho**3
        return BarrierPartials(
            h=rho - r0,
            h_t=dh_da * a_dot,
            h_tt=d2h_da2 * a_dot**2 + dh_da * a_ddot,
            h_p=w / rho,
            h_pt=dhp_da * a_dot,
            h_pp=np.eye(2) / rho - np.outer(w, w) / rho**3,
        )
