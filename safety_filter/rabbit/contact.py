"""The stance contact the rows are written for: rigid, or MuJoCo's soft contact.

The paper's rows (and this package's certificate) are built on the rigid pinned-foot
model: the stance foot is at rest and its contact force is the multiplier that keeps it
there. MuJoCo's contact is soft (``stepstone_gym.envs.world``: ``solref``, ``solimp``),
and it departs from that model in two measured ways, each of which a
:class:`ContactModel` covers with a parameter of the contact law itself (no fitted
number):

1. **The touchdown transient.** The impact pushes the new stance foot 0.1-0.4 mm into
   the ground, and the overdamped contact then recovers on its slow mode (time constant
   :func:`~stepstone_gym.envs.world.contact_time_constant`, 7.9 ms as shipped): for
   about 20 ms the foot rises at a few cm/s while decelerating, ``p_z'' = -kappa p_z'``.
   A foot decelerating upward is pushed less than a foot held at rest, so the rigid
   model over-predicts the normal force by up to 20-30 % there, and a torque it calls
   safe (``|F/N|`` 0.55-0.65) puts the foot on its friction cone: the foot slides and
   the episode ends in a slip. With ``rate = kappa`` the rows are written for the
   stance constraint ``J qdd + Jdot qd = (0, -kappa v_z)`` (:func:`stepstone_gym.planar.
   stance_dynamics`), the foot's own settling, with ``v_z`` its vertical speed read
   from the observation. A foot at rest (``v_z = 0``: always on the rigid model) gets
   the rigid rows exactly.
2. **The cone itself.** A rigid row held at ``|F| = mu N`` is sticking; MuJoCo's
   elliptic cone at ``mu N`` is sliding, and its regularised contact force answers a
   change of torque scaled by its impedance ``d`` (``d_min`` = 0.9 at the surface) and
   not exactly in the rigid ratio. ``friction_scale = d_min`` writes the friction rows
   at ``d_min k_f`` (0.72 for the ground's 0.8), the share of the contact force the
   soft constraint is sure to deliver.

What this covers: on the rigid model, nothing changes (``v_z = 0``, and the rigid
model is what :data:`RIGID` describes). On MuJoCo it is a model of the contact, not a
certificate: the slow-mode law holds once the impact's fast mode has died out (one or
two physics steps) and while the foot sticks, and the impedance scale is an argument
on the regularised solution, not a bound. What it does is measured by ``stepstone
falsify --physics mujoco`` and ``stepstone sweep --physics mujoco`` (README).
"""

from __future__ import annotations

from dataclasses import dataclass

from stepstone_gym.envs.world import FOOT_SOLIMP, contact_time_constant
from stepstone_gym.options import PHYSICS
from stepstone_gym.validation import check_choice


@dataclass(frozen=True)
class ContactModel:
    """The stance contact of the rows.

    Attributes:
        name: "rigid" or the physics it models ("mujoco").
        rate: kappa, the contact's settling rate, 1/s (0: the foot pinned at rest).
        friction_scale: the friction rows hold ``|F| <= friction_scale k_f N``, in (0, 1].
    """

    name: str = "rigid"
    rate: float = 0.0
    friction_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.rate >= 0.0:
            raise ValueError(f"rate must be >= 0 1/s, got {self.rate}")
        if not 0.0 < self.friction_scale <= 1.0:
            raise ValueError(f"friction_scale must be in (0, 1], got {self.friction_scale}")


RIGID = ContactModel()
"""The paper's rigid pinned-foot contact (the hybrid backend's)."""

SOFT = ContactModel(name="mujoco", rate=1.0 / contact_time_constant(),
                    friction_scale=float(FOOT_SOLIMP[0]))
"""MuJoCo's foot contact as ``RabbitStones-v1`` ships it (module docstring)."""


def contact_model(physics: str) -> ContactModel:
    """The contact model of a physics: :data:`RIGID` for "hybrid", :data:`SOFT` for "mujoco"."""
    check_choice("physics", physics, PHYSICS)
    return SOFT if physics == "mujoco" else RIGID
