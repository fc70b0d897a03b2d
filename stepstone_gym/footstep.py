"""The paper's footstep barriers (eq. 40): where the swing foot may be during a step.

With the swing foot at ``(l_f, h_f)`` relative to the stance foot (m) and the landing
window ``[l_min, l_max]``, the two-circle construction keeps the foot inside circle O1
(centre ``R1`` behind the stance foot, radius ``R1 + l_max``) and outside circle O2
(centre ``R2`` below ``l_min / 2``, through the stance foot and ``(l_min, 0)``)::

    h1 = R1 + l_max - sqrt((R1 + l_f)^2 + h_f^2)                     >= 0
    h2 = sqrt((R2 + h_f)^2 + (l_f - l_min/2)^2) - sqrt(R2^2 + (l_min/2)^2) >= 0

so that a touchdown (``h_f = 0``) lands in the window. The environment reports these
values; :mod:`safety_filter.core.barriers` enforces them as exponential CBFs.
"""

from __future__ import annotations

import math

R1_DEFAULT = 1.0  # m: large, so h1 is nearly the wall l_f <= l_max
R2_DEFAULT = 0.5  # m: the O2 arc rises ~4 cm above the ground midway over a 0.4 m gap


def footstep_barriers(
    l_f: float, h_f: float, l_min: float, l_max: float,
    R1: float = R1_DEFAULT, R2: float = R2_DEFAULT,
) -> tuple[float, float]:
    """(h1, h2) of paper eq. 40, m (>= 0: inside the safe set).

    Args:
        l_f: swing foot ahead of the stance foot, m.
        h_f: swing foot height above the stance foot, m.
        l_min: window lower edge, m.
        l_max: window upper edge, m.
        R1: radius offset of O1, m.
        R2: depth of O2's centre, m.
    """
    half = 0.5 * l_min
    return (
        R1 + l_max - math.hypot(R1 + l_f, h_f),
        math.hypot(R2 + h_f, l_f - half) - math.hypot(R2, half),
    )
