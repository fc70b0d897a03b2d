"""HZD gaits of RABBIT: Bezier virtual constraints on a monotone phase variable.

A gait is the set of virtual constraints ``y = H0 q - h_d(theta(q)) = 0`` on the four
actuated angles in stance order (stance hip, swing hip, stance knee, swing knee), with

* ``theta(q) = c q``, the angle of the stance-foot-to-hip line from vertical
  (see :mod:`stepstone_gym.robot`), increasing through a step;
* ``s = (theta - theta_plus) / (theta_minus - theta_plus)`` in [0, 1];
* ``h_d(theta) = sum_k alpha[:, k] * binom(M, k) s^k (1 - s)^(M - k)``, a degree-M
  Bezier polynomial per output (alpha: (4, M + 1), rad).

This module holds the gait data and the output geometry (``y``, ``y_dot`` and the
input-output linearization ``y_ddot = Lf2_y + LgLf_y u`` from a
:class:`~stepstone_gym.model.StanceDynamics`). Gait design lives in
``agents.gait_design``; the shipped gait is ``data/gait.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from math import comb
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from stepstone_gym import robot
from stepstone_gym.model import StanceDynamics
from stepstone_gym.robot import Leg

GAIT_FILE = "gait.json"


def bezier_basis(s: float, M: int, order: int = 0) -> np.ndarray:
    """Derivatives of the degree-M Bernstein basis at s, shape (M + 1,).

    Args:
        s: curve parameter (unbounded: the polynomial extrapolates outside [0, 1]).
        M: degree.
        order: 0, 1 or 2 (d^order / ds^order).
    """
    if order == 0:
        return np.array([comb(M, k) * s**k * (1 - s) ** (M - k) for k in range(M + 1)])
    # d/ds of a degree-M curve is a degree-(M-1) curve on the coefficient differences.
    lower = bezier_basis(s, M - 1, order - 1)
    out = np.zeros(M + 1)
    out[1:] += M * lower
    out[:-1] -= M * lower
    return out


@dataclass(frozen=True)
class Gait:
    """A periodic HZD gait.

    Attributes:
        alpha: Bezier coefficients, (4, M + 1), rad, rows in stance order
            (stance hip, swing hip, stance knee, swing knee).
        theta_plus: phase at the start of a step, rad.
        theta_minus: phase at the end of a step, rad.
        info: design metadata and verified figures (step length, speed, ...).
    """

    alpha: np.ndarray
    theta_plus: float
    theta_minus: float
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        alpha = np.asarray(self.alpha, dtype=float)
        if alpha.ndim != 2 or alpha.shape[0] != robot.NU or alpha.shape[1] < 3:
            raise ValueError(f"alpha must have shape (4, M + 1) with M >= 2, got {alpha.shape}")
        if not np.all(np.isfinite(alpha)):
            raise ValueError("alpha must be finite")
        if not self.theta_minus > self.theta_plus:
            raise ValueError("theta_minus must exceed theta_plus (monotone phase)")
        object.__setattr__(self, "alpha", alpha)
        # Power-basis coefficients of h_d and its theta-derivatives, computed once: the
        # controller evaluates them every tick.
        M = alpha.shape[1] - 1
        to_power = np.array(
            [[comb(M, k) * comb(M - k, j - k) * (-1) ** (j - k) if j >= k else 0.0
              for k in range(M + 1)] for j in range(M + 1)]
        )
        C0 = alpha @ to_power.T  # h_d(s) = C0 @ s**arange(M+1)
        powers = np.arange(M + 1)
        C1 = (C0 * powers)[:, 1:] / self.dtheta
        C2 = (C1 * powers[:-1])[:, 1:] / self.dtheta
        object.__setattr__(self, "_C", (C0, C1, C2))
        object.__setattr__(
            self, "_stance_maps",
            tuple((np.asarray(robot.actuated_qpos(leg), dtype=np.int64), robot.phase_row(leg),
                   robot.output_matrix(leg)) for leg in Leg),
        )

    @property
    def power_coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h_d and its first two theta-derivatives as power-basis coefficients in s.

        C0 (4, M + 1), C1 (4, M), C2 (4, M - 1), ``h_d = C0 @ s**arange(M + 1)``: what the
        compiled evaluation reads.
        """
        return self._C

    @property
    def degree(self) -> int:
        """Bezier degree M."""
        return self.alpha.shape[1] - 1

    @property
    def dtheta(self) -> float:
        """theta_minus - theta_plus, rad."""
        return self.theta_minus - self.theta_plus

    def phase(self, theta: float) -> float:
        """Normalized phase s (not clipped)."""
        return (theta - self.theta_plus) / self.dtheta

    def desired(self, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h_d, dh_d/dtheta, d2h_d/dtheta2 at theta, each (4,).

        Linear extrapolation along the end tangents outside s in [0, 1].
        """
        return _desired(*self._C, self.theta_plus, self.dtheta, float(theta))

    def outputs(
        self, q: np.ndarray, qd: np.ndarray, stance: Leg
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Outputs and their Jacobian.

        Args:
            q: qpos, (7,).
            qd: qvel, (7,).
            stance: the stance leg.

        Returns:
            y (4,) rad, y_dot (4,) rad/s, J_y (4, 7) with y_dot = J_y qd, the second
            derivative of h_d along theta times theta_dot^2 (4,), and theta (rad).
        """
        return outputs_kernel(*self._C, self.theta_plus, self.dtheta, *self._stance_maps[stance],
                        np.asarray(q, dtype=float), np.asarray(qd, dtype=float))

    def io_linearization(
        self, sd: StanceDynamics, q: np.ndarray, qd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Input-output linearization y_ddot = Lf2_y + LgLf_y u (paper eq. 4).

        Args:
            sd: stance dynamics at (q, qd).
            q: qpos, (7,).
            qd: qvel, (7,).

        Returns:
            y (4,), y_dot (4,), Lf2_y (4,) in rad/s^2, LgLf_y (4, 4) in rad/s^2 per N m.
        """
        return io_linearization_kernel(*self._C, self.theta_plus, self.dtheta,
                                 *self._stance_maps[sd.stance], np.asarray(q, dtype=float),
                                 np.asarray(qd, dtype=float), sd.a, sd.b)

    def configuration(self, theta: float, stance: Leg = Leg.LEFT) -> np.ndarray:
        """Angles on the zero dynamics at phase theta; root at (0, 0). qpos (7,)."""
        T, idx = _zero_dynamics_map(stance)
        h, _, _ = self.desired(theta)
        q = np.zeros(robot.NQ)
        q[idx] = np.linalg.solve(T, np.append(h, theta))
        return q

    def velocity(self, theta: float, theta_dot: float, stance: Leg = Leg.LEFT) -> np.ndarray:
        """Angular rates on the zero dynamics; root rates 0 (pin them). qvel (7,)."""
        T, idx = _zero_dynamics_map(stance)
        _, dh, _ = self.desired(theta)
        qd = np.zeros(robot.NQ)
        qd[idx] = np.linalg.solve(T, np.append(dh, 1.0)) * theta_dot
        return qd

    # --------------------------------------------------------------- storage
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "alpha": self.alpha.tolist(),
            "theta_plus": self.theta_plus,
            "theta_minus": self.theta_minus,
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Gait:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                alpha=np.asarray(data["alpha"], dtype=float),
                theta_plus=float(data["theta_plus"]),
                theta_minus=float(data["theta_minus"]),
                info=dict(data.get("info", {})),
            )
        except KeyError as err:
            raise ValueError(f"gait data lacks {err}") from err

    def save(self, path: str | Path) -> None:
        """Write the gait as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")


def _zero_dynamics_map(stance: Leg) -> tuple[np.ndarray, np.ndarray]:
    """[H0; c] restricted to the five angles, (5, 5), and their qpos indices (5,)."""
    idx = np.array([robot.PITCH, *robot.actuated_qpos(stance)])
    T = np.vstack([robot.output_matrix(stance), robot.phase_row(stance)])[:, idx]
    return T, idx


def load_gait(path: str | Path | None = None) -> Gait:
    """Load a gait file; default the packaged, verified gait."""
    if path is None:
        text = (resources.files("stepstone_gym") / "data" / GAIT_FILE).read_text()
    else:
        text = Path(path).read_text()
    return Gait.from_dict(json.loads(text))


# ------------------------------------------------------------------ compiled evaluation
# The controller evaluates the virtual constraints every tick: compiled, as the model's
# terms are (stepstone_gym.planar), they cost a microsecond instead of ten.
@njit(cache=True)
def _horner(C, i, x):
    acc = 0.0
    for k in range(C.shape[1] - 1, -1, -1):
        acc = acc * x + C[i, k]
    return acc


@njit(cache=True)
def _desired(C0, C1, C2, theta_plus, dtheta, theta):
    """h_d, dh_d/dtheta, d2h_d/dtheta2 (4,) each from the power-basis coefficients."""
    s = (theta - theta_plus) / dtheta
    # Outside [0, 1] (a step shortened or stretched by the footstep constraints) the
    # constraints continue along their end tangent instead of the polynomial, whose
    # extrapolation bends away fast.
    s_in = min(max(s, 0.0), 1.0)
    n = C0.shape[0]
    h, dh, ddh = np.empty(n), np.empty(n), np.zeros(n)
    for i in range(n):
        h[i] = _horner(C0, i, s_in)
        dh[i] = _horner(C1, i, s_in)
        if s_in == s:
            ddh[i] = _horner(C2, i, s_in)
        else:
            h[i] += dh[i] * (theta - theta_plus - s_in * dtheta)
    return h, dh, ddh


@njit(cache=True)
def outputs_kernel(C0, C1, C2, theta_plus, dtheta, idx, c, H0, q, qd):
    """Kernel of :meth:`Gait.outputs` (the arrays of one stance map): y, y_dot, J_y, curv, theta."""
    theta = 0.0
    theta_dot = 0.0
    for k in range(q.shape[0]):
        theta += c[k] * q[k]
        theta_dot += c[k] * qd[k]
    h, dh, ddh = _desired(C0, C1, C2, theta_plus, dtheta, theta)
    n, nq = H0.shape
    J_y = np.empty((n, nq))
    y, y_dot = np.empty(n), np.zeros(n)
    for i in range(n):
        y[i] = q[idx[i]] - h[i]
        for k in range(nq):
            J_y[i, k] = H0[i, k] - dh[i] * c[k]
            y_dot[i] += J_y[i, k] * qd[k]
    return y, y_dot, J_y, ddh * theta_dot**2, theta


@njit(cache=True)
def io_linearization_kernel(C0, C1, C2, theta_plus, dtheta, idx, c, H0, q, qd, a, b):
    """Kernel of :meth:`Gait.io_linearization` for ``qdd = a + b u``."""
    y, y_dot, J_y, curv, _ = outputs_kernel(C0, C1, C2, theta_plus, dtheta, idx, c, H0, q, qd)
    n, nq = J_y.shape
    m = b.shape[1]
    Lf2, LgLf = -curv, np.zeros((n, m))
    for i in range(n):
        for k in range(nq):
            Lf2[i] += J_y[i, k] * a[k]
            for j in range(m):
                LgLf[i, j] += J_y[i, k] * b[k, j]
    return y, y_dot, Lf2, LgLf
