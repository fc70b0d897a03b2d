"""A continuous family of periodic HZD gaits, indexed by step length.

The family's members are periodic gaits designed on a grid of step lengths by
continuation (``stepstone gait family``; :mod:`agents.gait_design.family`), each verified
in closed loop. A gait at any step length in the family's range is interpolated from
its two neighbours:

* Every member is the image of a decision vector ``x = [theta_minus, alpha_M,
  alpha_(M-1), alpha_2 .. alpha_(M-2)]`` under :func:`impact_invariant_gait`, which
  completes ``alpha_0 = R alpha_M`` and ``alpha_1`` from the impact map, so that the
  impact maps the zero dynamics into itself (Westervelt, Grizzle, Koditschek 2003).
* :meth:`GaitFamily.member` interpolates the *decision vectors* linearly in the step
  length and completes the result the same way: an interpolated gait is impact
  invariant by construction, whatever the interpolation weights (interpolating
  ``alpha`` itself would break the ``alpha_1`` condition, which is nonlinear in
  ``alpha_M``).
* Continuation keeps the optimizer on one branch of optima, so the coefficients are
  smooth along the grid; whether an interpolated member keeps the members' margins is
  checked, not assumed (``stepstone gait family --check``, on a grid finer than the
  shipped one; :func:`agents.gait_design.family.check_family`).

Parameter: a member's closed-loop step length under the nominal HZD controller
(``info["verification"]["step_length_m"]``), m; the family is monotone in it.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from stepstone_gym import robot
from stepstone_gym.gait import Gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg

FAMILY_FILE = "gait_family.json"
DESIGN_STANCE = Leg.LEFT  # the stance leg gaits are designed in
SWAP = np.array([1, 0, 3, 2])  # relabeling of the stance-ordered outputs at impact


@cache
def _nominal_model() -> RabbitModel:
    return RabbitModel()


def impact_invariant_gait(x: np.ndarray, degree: int, model: RabbitModel | None = None) -> Gait:
    """The impact-invariant gait of a decision vector.

    Args:
        x: [theta_minus, alpha_M (4), alpha_(M-1) (4), alpha_2..alpha_(M-2) (4 (M-3))],
            rad.
        degree: Bezier degree M.
        model: the model whose impact map completes ``alpha_1`` (default: nominal).
    """
    model = model or _nominal_model()
    x = np.asarray(x, dtype=float)
    M = degree
    if x.shape != (1 + 4 * (M - 1),):
        raise ValueError(f"a degree-{M} decision vector has {1 + 4 * (M - 1)} entries, "
                         f"got shape {x.shape}")
    theta_minus = float(x[0])
    alpha = np.zeros((robot.NU, M + 1))
    alpha[:, M] = x[1:5]
    alpha[:, M - 1] = x[5:9]
    alpha[:, 2 : M - 1] = np.reshape(x[9:], (robot.NU, M - 3), order="F")
    # Pre-impact configuration: outputs alpha_M and phase theta_minus.
    probe = Gait(alpha=alpha, theta_plus=theta_minus - 1.0, theta_minus=theta_minus)
    q_minus = probe.configuration(theta_minus, DESIGN_STANCE)
    theta_plus = float(robot.phase_row(DESIGN_STANCE.other) @ q_minus)
    alpha[:, 0] = alpha[SWAP, M]
    gait = Gait(alpha=alpha, theta_plus=theta_plus, theta_minus=theta_minus)
    qd_minus = gait.velocity(theta_minus, 1.0, DESIGN_STANCE)
    q_minus, qd_minus = model.pin(q_minus, qd_minus, DESIGN_STANCE, (0.0, 0.0))
    imp = model.impact(q_minus, qd_minus, DESIGN_STANCE.other)
    theta_dot_plus = float(robot.phase_row(DESIGN_STANCE.other) @ imp.qd_plus)
    slope = (robot.output_matrix(DESIGN_STANCE.other) @ imp.qd_plus) / theta_dot_plus
    alpha[:, 1] = alpha[:, 0] + (theta_minus - theta_plus) / M * slope  # dh_d/dtheta at s=0
    return Gait(alpha=alpha, theta_plus=theta_plus, theta_minus=theta_minus)


class GaitFamily:
    """Verified periodic gaits on a step-length grid, interpolated between.

    Args:
        members: designed gaits whose ``info`` holds ``decision_vector`` and
            ``verification`` (``stepstone gait family`` writes them), of one degree.
        info: how the family was designed (stored with it).
    """

    def __init__(self, members: list[Gait] | tuple[Gait, ...], info: dict | None = None) -> None:
        if len(members) < 2:
            raise ValueError(f"a family needs at least 2 members, got {len(members)}")
        try:
            L = np.array([float(g.info["verification"]["step_length_m"]) for g in members])
            X = np.array([np.asarray(g.info["decision_vector"], dtype=float) for g in members])
        except (KeyError, ValueError) as err:
            raise ValueError(f"a family member lacks its design data: {err}") from err
        degrees = {g.degree for g in members}
        if len(degrees) != 1:
            raise ValueError(f"the members have different Bezier degrees {sorted(degrees)}")
        order = np.argsort(L)
        if np.any(np.diff(L[order]) <= 0):
            raise ValueError("two members have the same step length")
        self.members: tuple[Gait, ...] = tuple(members[i] for i in order)
        self.step_lengths: np.ndarray = L[order]  # (n,) m
        self._X = X[order]
        self.degree: int = degrees.pop()
        self.info: dict = dict(info or {})

    @property
    def range(self) -> tuple[float, float]:
        """The step lengths the family covers, m."""
        return float(self.step_lengths[0]), float(self.step_lengths[-1])

    def decision_vector(self, step_length: float) -> np.ndarray:
        """The interpolated decision vector at ``step_length`` (m), in the range."""
        lo, hi = self.range
        if not (np.isfinite(step_length) and lo <= step_length <= hi):
            raise ValueError(f"step length {step_length} m is outside the family's range "
                             f"[{lo:.4f}, {hi:.4f}] m")
        k = int(np.clip(np.searchsorted(self.step_lengths, step_length) - 1, 0,
                        len(self.members) - 2))
        w = (step_length - self.step_lengths[k]) / (self.step_lengths[k + 1]
                                                    - self.step_lengths[k])
        return (1.0 - w) * self._X[k] + w * self._X[k + 1]

    def member(self, step_length: float) -> Gait:
        """The family's gait at ``step_length`` (m): a member, or interpolated between two.

        The gait's ``info`` records the parameter and the neighbours it comes from.
        """
        i = np.flatnonzero(self.step_lengths == step_length)
        if i.size:
            return self.members[int(i[0])]
        x = self.decision_vector(step_length)
        g = impact_invariant_gait(x, self.degree)
        k = int(np.searchsorted(self.step_lengths, step_length)) - 1
        info = {"family_step_length_m": float(step_length), "decision_vector": x.tolist(),
                "interpolated_between_m": [float(self.step_lengths[k]),
                                           float(self.step_lengths[k + 1])]}
        return Gait(alpha=g.alpha, theta_plus=g.theta_plus, theta_minus=g.theta_minus,
                    info=info)

    # --------------------------------------------------------------- storage
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {"info": self.info, "members": [g.to_dict() for g in self.members]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GaitFamily:
        """Inverse of :meth:`to_dict`."""
        if "members" not in data:
            raise ValueError("gait family data lacks 'members'")
        return cls([Gait.from_dict(m) for m in data["members"]], info=data.get("info"))

    def save(self, path: str | Path) -> None:
        """Write the family as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")


def load_family(path: str | Path | None = None) -> GaitFamily:
    """Load a gait family file; default the shipped one."""
    text = ((resources.files("stepstone_gym") / "data" / FAMILY_FILE).read_text()
            if path is None else Path(path).read_text())
    return GaitFamily.from_dict(json.loads(text))
