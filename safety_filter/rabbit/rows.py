"""RABBIT's constraint set and its model-uncertainty bounds, for the robust QP core.

This is the one place where the (robot-agnostic) QP core meets RABBIT: the controller
(``agents.hzd``) and the safety-filter wrapper build their rows here.

Virtual input and channels. With the nominal model's IO linearization
``u = u* + U mu`` (``U = (LgLf_y)^-1``), three vector quantities are affine in ``mu``,
nominally and truly:

============  ====  =========================================  ==========
channel       k     quantity                                   unit
============  ====  =========================================  ==========
``output``    4     ``y_ddot`` of the virtual constraints        rad/s^2
``swing``     2     swing-foot acceleration ``(l_f, h_f)_ddot``  m/s^2
``contact``   3     contact rows ``(N, k_f N - F, k_f N + F)``   N
============  ====  =========================================  ==========

The contact channel is the three constraint rows themselves (as the paper's per-
constraint virtual inputs ``mu_c``), not ``(F, N)``: F and N errors are strongly
correlated (both scale with the payload), and a box on the rows keeps that.

For each, ``z_true(mu) = z_nom(mu) + Delta1 + Delta2 mu`` (paper eq. 29-30, and their
analogues for the CBF and contact constraints, eq. 35-36). For the outputs
``z_nom = mu``, so ``Delta1 = Lf2_y,true + LgLf_y,true u*`` and
``Delta2 = LgLf_y,true U - I`` exactly as in eq. (30).

Certified bounds (the default). The uncertainty is parametric: a point payload of
unknown mass ``m`` in a declared interval ``[m_lo, m_hi]``, welded to the torso at the
model's payload point P. The payload's force on the robot at P is exactly
``F_p(u) = -V Phi(m) z(u)`` with ``z(u) = V' (p_ddot_nom(u) + g_tilde)``,
``Phi = diag(phi_i)``, ``phi_i(m) = m / (1 + m s_i)`` (Woodbury identity on the pinned
dynamics; :class:`~stepstone_gym.model.PayloadResponse`), and every channel responds to
it linearly: ``z_true - z_nom = R F_p`` with ``R = J_y R_qdd`` (outputs), ``R_sw``
(swing foot), ``W Gamma`` (contact rows). So with ``u = u* + U mu``::

    z_true(mu) - z_nom(mu) = C diag(phi) zeta(mu),   C = -R V,
    zeta(mu) = V' (pdd0 + Pdd (u* + U mu) + g_tilde),

which is the QP core's parametric form with the two parameters ``phi_i`` (the
"factors"): each ``phi_i`` increases with ``m``, so ``m in [m_lo, m_hi]`` gives
``phi_i in [phi_i(m_lo), phi_i(m_hi)]`` exactly, and the core enforces the worst case
over that box. Why the bound holds: at the current state the nominal terms, ``R``,
``V``, ``s`` and ``zeta`` are computed, not estimated; the only unknown is ``m``; the
box over ``(phi_1, phi_2)`` contains the curve ``m -> (phi_1(m), phi_2(m))``; the core's
worst case over the box is exact. So every robust row is a lower bound of the true row
for every payload of the declared set, at every state (on the gait or far from it),
up to floating-point round-off (:func:`check_bounds` falsifies this). What it does not
cover: a payload elsewhere than P (an uncertain offset, :class:`PayloadSet`), a payload
with rotational inertia, a model error other than the payload (e.g. unmodelled joint
friction), and the zero-order hold between ticks (the rows hold at the tick's start).
The box over the two ``phi_i`` is conservative where the two are tied by the same
``m``: the bound is exact at the box's vertices only.

Calibrated bounds (``bounds="calibrated"``, the earlier method, kept as an option).
:func:`calibrate` evaluates ``Delta1, Delta2`` between the true robot (payload sampled
over the declared range, and its position if randomized) and the nominal model on states
sampled in a tube around the gait, and stores for every entry the box ``[lo, hi]``
widened by a relative margin. A box is split into a centre ``c`` (a known bias, added to
the nominal rows exactly) and a radius ``r`` (handed to the QP core as a symmetric
:class:`~safety_filter.core.robust_qp.Uncertainty`). The worst case over the box is then
still enforced exactly, ``min_{|xi|<=1} w.(c + r xi) = w.c - |w|.r``, but the box itself
is an estimate: states outside the tube, or samples the calibration missed, can exceed
it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from safety_filter.core import kernels
from safety_filter.core.barriers import TwoCircleBarrier
from safety_filter.core.clf import RESCLF
from safety_filter.core.robust_qp import (
    ConstraintGroup,
    Factors,
    RobustCBFCLFQP,
    RobustQPConfig,
    Uncertainty,
)
from safety_filter.options import BOUNDS  # noqa: F401 (re-exported)
from stepstone_gym import robot
from stepstone_gym.footstep import R1_DEFAULT, R2_DEFAULT
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.model import PayloadResponse, RabbitModel, StanceDynamics, payload_phi
from stepstone_gym.planar import mat_mat, mat_vec
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow
from stepstone_gym.validation import check_payload_range

CHANNELS = {"output": robot.NU, "swing": 2, "contact": 3}
N_FACTORS = 2  # the certified bounds' parameters phi_1, phi_2
K_F = 0.8  # friction coefficient of the contact rows (paper sec. 6)


def contact_rows_matrix(k_f: float = K_F) -> np.ndarray:
    """W such that W (F, N) = (N, k_f N - F, k_f N + F), the contact rows, (3, 2)."""
    return np.array([[0.0, 1.0], [-1.0, k_f], [1.0, k_f]])
UNCERTAINTY_FILE = "rabbit_uncertainty.json"


@dataclass(frozen=True)
class ChannelBounds:
    """Box bounds of one channel, entry by entry.

    Delta1 in [Delta1_lo, Delta1_hi] (k,), Delta2 in [Delta2_lo, Delta2_hi] (k, 4).
    """

    Delta1_lo: np.ndarray
    Delta1_hi: np.ndarray
    Delta2_lo: np.ndarray
    Delta2_hi: np.ndarray

    def __post_init__(self) -> None:
        for name in ("Delta1_lo", "Delta1_hi", "Delta2_lo", "Delta2_hi"):
            arr = np.array(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.Delta1_lo > self.Delta1_hi) or np.any(self.Delta2_lo > self.Delta2_hi):
            raise ValueError("lower bounds must not exceed upper bounds")

    @property
    def Delta1_center(self) -> np.ndarray:
        """Centre of the Delta1 box, (k,)."""
        return 0.5 * (self.Delta1_lo + self.Delta1_hi)

    @property
    def Delta2_center(self) -> np.ndarray:
        """Centre of the Delta2 box, (k, 4)."""
        return 0.5 * (self.Delta2_lo + self.Delta2_hi)

    def box(self) -> Uncertainty:
        """The same box as centre and radii, for the QP core."""
        return Uncertainty(
            Delta1_max=0.5 * (self.Delta1_hi - self.Delta1_lo),
            Delta2_max=0.5 * (self.Delta2_hi - self.Delta2_lo),
            Delta1_center=self.Delta1_center,
            Delta2_center=self.Delta2_center,
        )


@dataclass(frozen=True)
class RabbitUncertainty:
    """Calibrated uncertainty of RABBIT's channels for a declared payload set.

    The boxes depend on the gait phase s: ``bins[i][channel]`` holds for states with
    ``s_edges[i] <= s < s_edges[i + 1]`` (the end bins extend to +/- infinity), which is
    much tighter than one box for a whole step (the errors vary along the step).

    Attributes:
        s_edges: phase bin edges, (n_bins + 1,), increasing.
        bins: per bin, channel name -> bounds.
        payload_range: declared payload mass range, kg.
        payload_x_range: declared payload x offset range in the torso frame, m.
        margin: relative widening applied to the sampled boxes.
        info: how the bounds were obtained (samples, tube, seed).
    """

    s_edges: np.ndarray
    bins: Sequence[Mapping[str, ChannelBounds]]
    payload_range: tuple[float, float]
    payload_x_range: tuple[float, float] = (0.0, 0.0)
    margin: float = 0.1
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        edges = np.asarray(self.s_edges, dtype=float)
        if edges.ndim != 1 or len(edges) != len(self.bins) + 1 or np.any(np.diff(edges) <= 0):
            raise ValueError("s_edges must be increasing with one more entry than bins")
        for i, b in enumerate(self.bins):
            missing = set(CHANNELS) - set(b)
            if missing:
                raise ValueError(f"bin {i} lacks channels {sorted(missing)}")
        object.__setattr__(self, "s_edges", edges)
        object.__setattr__(self, "bins", tuple(dict(b) for b in self.bins))

    def bin_index(self, s: float) -> int:
        """Bin of phase s (clipped to the end bins)."""
        i = int(np.searchsorted(self.s_edges, s, side="right")) - 1
        return min(max(i, 0), len(self.bins) - 1)

    def envelope(self) -> dict[str, ChannelBounds]:
        """Channel -> the union of all bins' boxes (phase-independent bounds)."""
        out = {}
        for name in CHANNELS:
            bs = [b[name] for b in self.bins]
            out[name] = ChannelBounds(
                np.min([b.Delta1_lo for b in bs], 0), np.max([b.Delta1_hi for b in bs], 0),
                np.min([b.Delta2_lo for b in bs], 0), np.max([b.Delta2_hi for b in bs], 0))
        return out

    def cores(self) -> dict[str, Uncertainty]:
        """Channel -> the envelope's box (configures the QP core's structure)."""
        return {name: b.box() for name, b in self.envelope().items()}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        keys = ("Delta1_lo", "Delta1_hi", "Delta2_lo", "Delta2_hi")
        return {
            "payload_range_kg": list(self.payload_range),
            "payload_x_range_m": list(self.payload_x_range),
            "margin": self.margin,
            "s_edges": self.s_edges.tolist(),
            "bins": [{name: {k: getattr(b, k).tolist() for k in keys}
                      for name, b in bin_.items()} for bin_ in self.bins],
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RabbitUncertainty:
        """Inverse of :meth:`to_dict`; raises ValueError on malformed data."""
        try:
            bins = [{name: ChannelBounds(**{k: np.asarray(v) for k, v in b.items()})
                     for name, b in bin_.items()} for bin_ in data["bins"]]
            return cls(s_edges=np.asarray(data["s_edges"]), bins=bins,
                       payload_range=tuple(data["payload_range_kg"]),
                       payload_x_range=tuple(data.get("payload_x_range_m", (0.0, 0.0))),
                       margin=float(data["margin"]), info=dict(data.get("info", {})))
        except (KeyError, TypeError) as err:
            raise ValueError(f"malformed uncertainty data: {err}") from err

    def save(self, path: str | Path) -> None:
        """Write JSON."""
        Path(path).write_text(json.dumps(self.to_dict()) + "\n")

    @classmethod
    def load(cls, path: str | Path | None = None) -> RabbitUncertainty:
        """Load a calibration; default the shipped one (payload 0 to 15 kg)."""
        if path is None:
            text = (resources.files("safety_filter.rabbit") / "data" / UNCERTAINTY_FILE).read_text()
        else:
            text = Path(path).read_text()
        return cls.from_dict(json.loads(text))


# ------------------------------------------------------------------ channel errors
def io_map(sd: StanceDynamics, gait: Gait, q: np.ndarray, qd: np.ndarray):
    """Nominal IO linearization: y, y_dot, u* (4,) and U = (LgLf_y)^-1 (4, 4)."""
    y, y_dot, Lf2, LgLf = gait.io_linearization(sd, q, qd)
    U, u_star, ok = kernels.inverse_apply(LgLf, Lf2)
    if not ok:
        raise np.linalg.LinAlgError("LgLf_y is singular: the outputs lose relative degree 2")
    return y, y_dot, u_star, U


def channel_errors(
    nominal: RabbitModel, true: RabbitModel, gait: Gait, q: np.ndarray, qd: np.ndarray,
    stance: Leg,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Delta1 (k,), Delta2 (k, 4) of every channel at one state (eq. 30 and analogues)."""
    sn = nominal.stance_dynamics(q, qd, stance)
    st = true.stance_dynamics(q, qd, stance)
    _, _, u_star, U = io_map(sn, gait, q, qd)
    _, _, Lf2_t, LgLf_t = gait.io_linearization(st, q, qd)
    out = {"output": (Lf2_t + LgLf_t @ u_star, LgLf_t @ U - np.eye(robot.NU))}
    W = contact_rows_matrix()
    for name, (z0_n, Z_n, z0_t, Z_t) in {
        "swing": (sn.e, sn.E, st.e, st.E),
        "contact": (W @ sn.c, W @ sn.d, W @ st.c, W @ st.d),
    }.items():
        dZ = Z_t - Z_n
        out[name] = (z0_t - z0_n + dZ @ u_star, dZ @ U)
    return out


@dataclass(frozen=True)
class Tube:
    """States sampled around the gait's orbit (stance: left leg).

    Attributes:
        angle_noise: uniform noise on the five angles, rad.
        rate_noise: uniform noise on the five angular rates, rad/s.
        speed_scale: range of the factor on the orbit's theta_dot.
        phase_range: range of the phase s sampled.
    """

    angle_noise: float = 0.1
    rate_noise: float = 1.0
    # The phase rate varies along a step: this range of theta_dot / theta_dot_minus
    # covers what the stepping-stone walks visit.
    speed_scale: tuple[float, float] = (0.2, 1.2)
    phase_range: tuple[float, float] = (-0.25, 1.15)

    def sample(self, gait: Gait, model: RabbitModel, rng: np.random.Generator, n: int):
        """Yield n pinned states (q, qd), (7,) each."""
        theta_dot_minus = np.sqrt(2.0 * float(gait.info["zeta_minus"]))
        for _ in range(n):
            s = rng.uniform(*self.phase_range)
            theta = gait.theta_plus + s * gait.dtheta
            q = gait.configuration(theta, Leg.LEFT)
            qd = gait.velocity(theta, theta_dot_minus * rng.uniform(*self.speed_scale), Leg.LEFT)
            q[2:] += rng.uniform(-self.angle_noise, self.angle_noise, robot.NQ - 2)
            qd[2:] += rng.uniform(-self.rate_noise, self.rate_noise, robot.NQ - 2)
            yield model.pin(q, qd, Leg.LEFT, (0.0, 0.0))


def calibrate(
    payload_range: tuple[float, float] = (0.0, 15.0),
    payload_x_range: tuple[float, float] = (0.0, 0.0),
    n_states: int = 8000,
    n_bins: int = 14,
    margin: float = 0.1,
    seed: int = 0,
    tube: Tube | None = None,
    gait: Gait | None = None,
) -> RabbitUncertainty:
    """Calibrate the channels' uncertainty boxes over a payload set, per phase bin.

    Args:
        payload_range: payload mass range, kg (the upper end is sampled for a third of
            the states: the errors grow with the mass).
        payload_x_range: payload x offset range in the torso frame, m.
        n_states: number of sampled (state, payload) pairs.
        n_bins: number of phase bins over ``tube.phase_range``.
        margin: relative widening of each box about its centre.
        seed: random seed.
        tube: the sampled state set; default :class:`Tube`.
        gait: the gait whose tube is sampled; default the shipped gait.
    """
    lo_m, hi_m = check_payload_range(payload_range)
    if margin < 0.0 or n_bins < 1 or n_states < 10 * n_bins:
        raise ValueError("need margin >= 0, n_bins >= 1 and n_states >= 10 n_bins")
    gait = gait or load_gait()
    tube = tube or Tube()
    rng = np.random.default_rng(seed)
    nominal = RabbitModel()
    true = RabbitModel()
    edges = np.linspace(*tube.phase_range, n_bins + 1)
    phases, samples = [], {c: ([], []) for c in CHANNELS}
    c_row = robot.phase_row(Leg.LEFT)
    for i, (q, qd) in enumerate(tube.sample(gait, nominal, rng, n_states)):
        mass = hi_m if i % 3 == 0 else rng.uniform(lo_m, hi_m)
        x_off = rng.uniform(*payload_x_range)
        true.set_payload(mass, (x_off, robot.TORSO_COM_HEIGHT))
        phases.append(gait.phase(float(c_row @ q)))
        for name, (d1, d2) in channel_errors(nominal, true, gait, q, qd, Leg.LEFT).items():
            samples[name][0].append(d1)
            samples[name][1].append(d2)
    phases = np.array(phases)
    idx = np.clip(np.searchsorted(edges, phases, side="right") - 1, 0, n_bins - 1)
    arrays = {name: (np.array(d1), np.array(d2)) for name, (d1, d2) in samples.items()}
    bins = []
    for k in range(n_bins):
        sel = idx == k
        bins.append({
            name: ChannelBounds(*_widen(d1[sel].min(0), d1[sel].max(0), margin),
                                *_widen(d2[sel].min(0), d2[sel].max(0), margin))
            for name, (d1, d2) in arrays.items()
        })
    return RabbitUncertainty(
        s_edges=edges, bins=bins, payload_range=(float(lo_m), float(hi_m)),
        payload_x_range=tuple(float(v) for v in payload_x_range), margin=margin,
        info={"n_states": n_states, "seed": seed, "tube": asdict(tube),
              "samples_per_bin": np.bincount(idx, minlength=n_bins).tolist()},
    )


def _widen(lo: np.ndarray, hi: np.ndarray, margin: float):
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo) * (1.0 + margin)
    return c - r, c + r


# ------------------------------------------------------------------ certified bounds
@dataclass(frozen=True)
class PayloadSet:
    """The declared uncertainty of the certified bounds (module docstring).

    A point mass of unknown mass in ``payload_range`` added at the nominal model's
    payload point P (the torso's centre of mass by default). A payload whose position is
    uncertain too is not covered: use the calibrated bounds for it.

    Attributes:
        payload_range: (m_lo, m_hi), kg.
    """

    payload_range: tuple[float, float] = (0.0, 15.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "payload_range", check_payload_range(self.payload_range))

    def factors(self, response: PayloadResponse, J_y: np.ndarray, u_star: np.ndarray,
                U: np.ndarray, W_contact: np.ndarray) -> Factors:
        """The parametric uncertainty of one tick, for :meth:`RobustCBFCLFQP.solve`.

        Args:
            response: the nominal model's payload response at the state.
            J_y: the outputs' Jacobian, (4, 7) (``y_dot = J_y qd``).
            u_star: IO-linearizing torque, (4,), N m.
            U: (LgLf_y)^-1, (4, 4).
            W_contact: the contact rows on (F, N), (3, 2).

        Returns:
            ``phi`` bounds (2,) kg, ``zeta(mu) = zeta0 + Zeta mu`` (m/s^2) and the
            sensitivities ``C = -R V`` of the three channels.
        """
        r = response
        phi_lo, phi_hi, zeta0, Zeta, C_output, C_swing, C_contact = payload_factors(
            r.s, r.V, r.pdd0, r.Pdd, r.g_tilde, r.R_qdd, r.R_sw, r.Gamma, J_y, u_star, U,
            W_contact, *self.payload_range)
        return Factors(theta_lo=phi_lo, theta_hi=phi_hi, zeta0=zeta0, Zeta=Zeta,
                       sensitivity={"output": C_output, "swing": C_swing,
                                    "contact": C_contact})


# One compiled kernel: numba takes no record of arrays, so the model terms come one by one.
@njit(cache=True)
def payload_factors(s, V, pdd0, Pdd, g_tilde, R_qdd, R_sw, Gamma, J_y, u_star, U, W_contact,
                    m_lo, m_hi):
    """Kernel of :meth:`PayloadSet.factors` (the compiled controller calls it too).

    Args:
        s: :class:`~stepstone_gym.model.PayloadResponse`'s s, (2,), 1/kg.
        V: its V, (2, 2).
        pdd0: its pdd0, (2,), m/s^2.
        Pdd: its Pdd, (2, 4).
        g_tilde: its g_tilde, (2,), m/s^2.
        R_qdd: its R_qdd, (7, 2).
        R_sw: its R_sw, (2, 2).
        Gamma: its Gamma, (2, 2).
        J_y: the outputs' Jacobian, (4, 7).
        u_star: IO-linearizing torque, (4,), N m.
        U: (LgLf_y)^-1, (4, 4).
        W_contact: the contact rows on (F, N), (3, 2).
        m_lo: smallest declared payload, kg.
        m_hi: largest, kg.

    Returns:
        phi_lo, phi_hi (2,) kg; zeta0 (2,) m/s^2, Zeta (2, 4); the sensitivities
        ``C = -R V`` of the output (4, 2), swing (2, 2) and contact (3, 2) channels.
    """
    Vt = np.ascontiguousarray(V.T)
    zeta0 = mat_vec(Vt, pdd0 + mat_vec(Pdd, u_star) + g_tilde)
    Zeta = mat_mat(Vt, mat_mat(Pdd, U))
    return (payload_phi(m_lo, s), payload_phi(m_hi, s), zeta0, Zeta,
            -mat_mat(J_y, mat_mat(R_qdd, V)), -mat_mat(R_sw, V),
            -mat_mat(W_contact, mat_mat(Gamma, V)))


# ------------------------------------------------------------------ constraint rows
@dataclass(frozen=True)
class ConstraintSettings:
    """RABBIT's constraint set (paper sec. 5-6), SI units.

    Attributes:
        gamma1, gamma: ECBF poles of the footstep barriers, 1/s.
        R1, R2: two-circle radii, m (see :class:`TwoCircleBarrier`).
        delta_N: minimum normal force, N.
        k_f: friction coefficient bound |F/N| <= k_f.
    """

    gamma1: float = 100.0
    gamma: float = 100.0
    R1: float = R1_DEFAULT
    R2: float = R2_DEFAULT
    delta_N: float = 0.1 * 32.0 * 9.81
    k_f: float = 0.8


class RabbitConstraints:
    """Builds RABBIT's constraint rows ``a + b mu >= 0`` from a nominal model query.

    Footstep ECBFs, contact and CLF rows, each with its channel weights w.

    Args:
        settings: the constraint parameters.
        bounds: the robust rows' uncertainty: a :class:`PayloadSet` (certified, per
            state), calibrated :class:`RabbitUncertainty` boxes (handed to the QP core
            bin by bin), or None (nominal rows only).
    """

    def __init__(self, settings: ConstraintSettings,
                 bounds: PayloadSet | RabbitUncertainty | None = None) -> None:
        if bounds is not None and not isinstance(bounds, (PayloadSet, RabbitUncertainty)):
            raise ValueError("bounds must be a PayloadSet, a RabbitUncertainty or None, got "
                             f"{type(bounds).__name__}")
        self.settings = settings
        self.barrier = TwoCircleBarrier(settings.R1, settings.R2)
        self.bounds = bounds
        self.payload_set = bounds if isinstance(bounds, PayloadSet) else None
        self.uncertainty = bounds if isinstance(bounds, RabbitUncertainty) else None
        self._bin = -1  # none selected yet: the first set_phase returns every box
        self._boxes = [] if self.uncertainty is None else [
            {name: b.box() for name, b in bin_.items()} for bin_ in self.uncertainty.bins
        ]
        if self.uncertainty is not None and settings.k_f != K_F:
            raise ValueError(f"the calibrated contact channel is for k_f = {K_F}")
        # Rows on lam = (F, N): N - delta_N >= 0, k_f N - F >= 0, k_f N + F >= 0.
        self._W_contact = contact_rows_matrix(settings.k_f)
        self._I3 = np.eye(3)
        self._I2 = np.eye(2)
        self._zero2 = np.zeros(2)
        self._a_contact = np.array([-settings.delta_N, 0.0, 0.0])

    def factors(self, response: PayloadResponse, J_y: np.ndarray, u_star: np.ndarray,
                U: np.ndarray) -> Factors:
        """The certified bounds' parametric uncertainty of one tick (see PayloadSet)."""
        return self.payload_set.factors(response, J_y, u_star, U, self._W_contact)

    def box(self, channel: str, s: float) -> Uncertainty:
        """The calibrated box of ``channel`` at phase s (calibrated bounds only)."""
        return self._boxes[self.uncertainty.bin_index(s)][channel]

    def set_phase(self, s: float) -> dict[str, Uncertainty]:
        """Select the uncertainty bin of phase s.

        Returns:
            Channel -> the box to hand to the QP core from this tick on; empty when the
            bin is unchanged (or without uncertainty).
        """
        if self.uncertainty is None:
            return {}
        k = self.uncertainty.bin_index(s)
        if k == self._bin:
            return {}
        self._bin = k
        return self._boxes[k]

    def footstep(self, sd: StanceDynamics, u_star: np.ndarray, U: np.ndarray,
                 window: StoneWindow):
        """Rows of the ECBFs B1, B2 (2 rows) and (h1, h2, B1, B2).

        Args:
            sd: nominal stance dynamics.
            u_star: IO-linearizing torque, (4,), N m.
            U: (LgLf_y)^-1, (4, 4).
            window: landing window relative to the stance foot, with derivatives.
        """
        s = self.settings
        pdd0, Pdd = kernels.mu_rows(self._I2, sd.e, sd.E, u_star, U, self._zero2)
        a, b, w, values = self.barrier.ecbf_rows(
            sd.p_sw, sd.v_sw, pdd0, Pdd,
            (window.l_min, window.l_max, window.l_min_dot, window.l_max_dot,
             window.l_min_ddot, window.l_max_ddot),
            s.gamma1, s.gamma,
        )
        return (a, b, w), values

    def contact(self, sd: StanceDynamics, u_star: np.ndarray, U: np.ndarray):
        """Rows of N >= delta_N and |F| <= k_f N (3 rows).

        Args:
            sd: nominal stance dynamics.
            u_star: IO-linearizing torque, (4,), N m.
            U: (LgLf_y)^-1, (4, 4).
        """
        a, b = kernels.mu_rows(self._W_contact, sd.c, sd.d, u_star, U, self._a_contact)
        return a, b, self._I3

    def clf(self, Lf_V: float, Lg_V: np.ndarray, V: float, lam: float):
        """The CLF row ``-(V_dot + lambda V) + delta >= 0`` with its output-channel weight.

        The row's uncertain part is ``-Lg_V . (Delta1 + Delta2 mu)`` (the QP core's CLF
        convention).
        """
        return -(Lf_V + lam * V), -Lg_V, Lg_V


@dataclass(frozen=True)
class TickData:
    """One tick's QP data in the virtual input mu (shared by controller and filter).

    Attributes:
        y, y_dot: outputs and rates, (4,) each.
        u_star: IO-linearizing torque, (4,), N m.
        U: (LgLf_y)^-1, (4, 4).
        rows: group name -> (a, b, w) rows for :meth:`RobustCBFCLFQP.solve`.
        clf_row: (a, b, w) of the CLF, or None without a CLF.
        V: CLF value (0 without a CLF).
        barriers: (h1, h2, B1, B2), or None without footstep rows.
        factors: the certified bounds' parametric uncertainty, or None.
    """

    y: np.ndarray
    y_dot: np.ndarray
    u_star: np.ndarray
    U: np.ndarray
    rows: dict
    clf_row: tuple | None
    V: float
    barriers: tuple[float, float, float, float] | None
    factors: Factors | None = None


@dataclass(frozen=True)
class TickRows:
    """Which rows a tick holds (:func:`assemble_tick`): a QP's fixed choice.

    Attributes:
        footstep: include the footstep ECBF rows.
        contact: include the contact rows.
        clf: a :class:`~safety_filter.core.clf.RESCLF`, or None for no CLF row.
        robust: pass the CLF's uncertainty weight (robust QP).
    """

    footstep: bool
    contact: bool
    clf: RESCLF | None = None
    robust: bool = False


def assemble_tick(
    constraints: RabbitConstraints, qp, gait: Gait, sd: StanceDynamics, q: np.ndarray,
    qd: np.ndarray, phase: float, window: StoneWindow | None, which: TickRows,
    response: PayloadResponse | None = None,
) -> TickData:
    """Build the rows of one tick from a nominal model query and select its uncertainty.

    Args:
        constraints: the row builder.
        qp: the :class:`~safety_filter.core.robust_qp.RobustCBFCLFQP` that will solve the tick
            (its uncertainty boxes are switched to the phase's bin).
        gait: the gait whose virtual constraints define mu.
        sd: nominal stance dynamics at (q, qd).
        q: qpos, (7,).
        qd: qvel, (7,).
        phase: gait phase s.
        window: the landing window (needed with ``which.footstep``).
        which: the rows the tick holds.
        response: the nominal model's payload response at (q, qd); needed by robust
            rows with certified bounds.
    """
    y, y_dot, u_star, U = io_map(sd, gait, q, qd)
    factors = None
    if which.robust and constraints.payload_set is not None:
        if response is None:
            raise ValueError("certified bounds need the payload response of the state")
        factors = constraints.factors(response, gait.outputs(q, qd, sd.stance)[2], u_star, U)
    for channel, box in constraints.set_phase(phase).items():
        qp.update_uncertainty(channel, box)
    rows = {}
    barriers = None
    if which.footstep:
        if window is None:
            raise ValueError("the footstep constraints need the stone window")
        rows["footstep"], barriers = constraints.footstep(sd, u_star, U, window)
    if which.contact:
        rows["contact"] = constraints.contact(sd, u_star, U)
    clf_row, V = None, 0.0
    if which.clf is not None:
        cv = which.clf(y, y_dot)
        V = cv.V
        a, b, w = constraints.clf(cv.Lf_V, cv.Lg_V, cv.V, cv.lam)
        clf_row = (a, b, w if which.robust else None)
    return TickData(y=y, y_dot=y_dot, u_star=u_star, U=U, rows=rows, clf_row=clf_row, V=V,
                    barriers=barriers, factors=factors)


def rabbit_qp(bounds: PayloadSet | RabbitUncertainty | None, *, footstep: bool,
              contact: bool, use_clf: bool, clf_penalty: float, backend: str,
              infeasible_policy: str, tube: bool = False) -> RobustCBFCLFQP:
    """The QP core for RABBIT's rows, robust when ``bounds`` is given.

    Groups: ``footstep`` (2 rows, swing channel, priority 1), ``contact`` (3 rows,
    contact channel, priority 2: relaxed after the footstep rows) and the safety
    filter's ``tube`` (8 rows without uncertainty, priority 0); the CLF on the output
    channel. Certified bounds make the three channels parametric (two factors).
    """
    groups = []
    if footstep:
        groups.append(ConstraintGroup("footstep", 2, channel="swing", priority=1))
    if contact:
        groups.append(ConstraintGroup("contact", 3, channel="contact", priority=2))
    if tube:
        groups.append(ConstraintGroup("tube", 2 * robot.NU, channel=None, priority=0))
    robust = bounds is not None
    certified = isinstance(bounds, PayloadSet)
    return RobustCBFCLFQP(RobustQPConfig(
        m_in=robot.NU, m_u=robot.NU, groups=groups,
        uncertainty=bounds.cores() if robust and not certified else {},
        factor_channels=CHANNELS if certified else {}, n_factors=N_FACTORS if certified else 0,
        use_clf=use_clf, clf_channel="output" if use_clf and robust else None,
        clf_penalty=clf_penalty, robust=robust, backend=backend,
        infeasible_policy=infeasible_policy,
    ))
