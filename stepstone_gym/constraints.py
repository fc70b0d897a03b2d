"""The one definition of a constraint violation, used by every count in the project.

The environment's ``info["cost_breakdown"]`` is computed here, and ``reproduce``,
``sweep``, ``evaluate``, the filter's tests and the README tables count with it. Per
control tick, on the TRUE robot (payload included):

* ``normal_force``: ``N < 0.1 m g (1 - 1e-6)``, m the true mass (robot + payload);
* ``friction``: ``|F| > k_f N (1 + 1e-6) + 1e-6 N``; on MuJoCo also when the contact is
  on its friction cone, ``|F| >= mu N (1 - 1e-3)``: MuJoCo's elliptic cone caps ``|F|``
  at ``mu N``, so a contact there is sliding even though ``|F/N|`` reads ``mu``;
* ``torque``: the commanded action outside [-1, 1] (x 150 N m) before the clip;
* ``footstep``: a touchdown outside the stone's window.

The 1e-6 relative tolerance admits a controller that holds a row exactly at its bound
(its QP solves to ~1e-9); it is far below any physical margin. ``k_f`` is the
environment's friction coefficient (the paper's 0.8).

Contact forces (``N``, ``F``): the ground's force on the stance foot at the tick
(hybrid: at the tick's start, the rigid model's; MuJoCo: the mean over the tick's
physics steps). While both feet touch the ground on MuJoCo (the soft contact's impact
transient, 1-2 ms: the old stance foot unloads while the new one loads), they are the
*total* ground reaction on both feet: the robot stands on both, and the constraints
are about whether it can (slip of a single foot ends the episode as ``"slip"``). The
rigid model's impact is instantaneous, so it has no double support.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepstone_gym.model import GRAVITY

NORMAL_FORCE_RATIO = 0.1  # N >= 0.1 m g, m the true mass (paper sec. 6)
RELATIVE_TOL = 1e-6  # a row held at its bound by a QP is not a violation
ABSOLUTE_FORCE_TOL = 1e-6  # N
CONE_TOL = 1e-3  # MuJoCo: |F| within 0.1 % of mu N lies on the cone (sliding)
NAMES = ("normal_force", "friction", "torque", "footstep")


class Violations(NamedTuple):
    """Which constraints one tick violates (see the module docstring).

    bools for one robot, or (n,) bool arrays for a batch (:func:`violations` of arrays).
    """

    normal_force: bool
    friction: bool
    torque: bool
    footstep: bool

    @property
    def any(self) -> bool | np.ndarray:
        """Whether any constraint is violated (the Safety-Gymnasium cost is 1)."""
        return self.normal_force | self.friction | self.torque | self.footstep


def violations(N: float, F: float, true_mass: float, friction: float, saturated: bool,
               landed_outside: bool, soft_contact: bool) -> Violations:
    """The violations of one tick, or of one tick of each robot of a batch.

    Every argument but ``friction`` and ``soft_contact`` may be an (n,) array (bools
    for the flags); the result then holds (n,) bool arrays, elementwise the same.

    Args:
        N: normal ground force (stance foot, or both feet in MuJoCo's double support), N.
        F: tangential ground force, N.
        true_mass: the robot's mass with the payload, kg.
        friction: the friction coefficient ``k_f`` (= ``mu``), > 0.
        saturated: the action left [-1, 1] before the clip.
        landed_outside: a touchdown outside the stone's window happened this tick.
        soft_contact: MuJoCo physics (its cone caps ``|F|`` at ``mu N``).
    """
    # & and |, not and / or: the same expressions evaluate batches elementwise.
    on_cone = soft_contact & (N > 0.0) & (abs(F) >= (1.0 - CONE_TOL) * friction * N)
    return Violations(
        normal_force=N < NORMAL_FORCE_RATIO * true_mass * GRAVITY * (1.0 - RELATIVE_TOL),
        friction=on_cone | (abs(F) > friction * N * (1.0 + RELATIVE_TOL) + ABSOLUTE_FORCE_TOL),
        torque=saturated,
        footstep=landed_outside,
    )
