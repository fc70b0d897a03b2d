r"""Unified robust time-varying CBF-CLF-QP (paper eq. 18, 26, 31 and 36).

The filter knows nothing about any robot. Each control tick the caller hands it affine
constraint rows in the virtual input ``mu`` (m_in,) and the map to the physical input,
``u = u0 + U @ mu`` (for input-output linearisation ``u0 = u*`` and ``U = (Lg Lf y)^-1``,
eq. 5-6), and the filter solves

    minimize    1/2 mu' H mu + f . mu + p delta^2  (+ slack penalties, see below)
    subject to  robust CLF:         max_Delta V_dot + lambda V <= delta
                robust constraints: min_Delta (a_g + b_g . mu) >= 0   for every group g
                input bounds:       u_min <= u0 + U mu <= u_max

with ``H = 2 I, f = 0`` giving the paper's ``mu' mu + p delta^2``.

Uncertainty model
-----------------
A *channel* is a vector quantity ``z`` in R^k that the nominal model predicts affinely in
``mu`` (the outputs' second derivative, a task acceleration, ...). The true value is::

    z_true(mu) = z_nom(mu) + Delta1 + Delta2 @ mu,
    |Delta1_i - C1_i| <= Delta1_max_i,   |Delta2_ij - C2_ij| <= Delta2_max_ij    (boxes)

which is eq. (29)-(30) (and (35) for the virtual-input constraints) with the unknown
matrices bounded entry-wise, in boxes of centres ``C1 = Delta1_center``, ``C2 =
Delta2_center`` (zero by default: symmetric boxes; a calibrated model error is rarely
centred on zero). A constraint row whose uncertain part is ``w . (z_true - z_nom)``
reads ``r(mu) = a + b . mu + w . (Delta1 + Delta2 mu) >= 0``. The centre's part is
known, ``a' = a + w . C1``, ``b' = b + w @ C2``; over the rest of the box the worst case
is attained entry by entry, ``Delta1_i - C1_i = -sign(w_i) Delta1_max_i`` and
``Delta2_ij - C2_ij = -sign(w_i mu_j) Delta2_max_ij``::

    min_Delta r(mu) = a' + b' . mu - |w| . Delta1_max - (|w| @ Delta2_max) . |mu|.

The last term is concave in ``mu``; since its coefficient ``c = |w| @ Delta2_max`` is
>= 0, introducing auxiliary variables ``s`` (m_in,) with ``s >= mu, s >= -mu`` and
requiring ``a' + b' . mu - |w| . Delta1_max - c . s >= 0`` is an exact linear
representation: for a given ``mu`` such an ``s`` exists iff the robust condition holds
(take ``s = |mu|``; a larger ``s`` only hurts). So the robust problem is still a QP
(Remark 2). The variables ``s`` exist only if some channel in use has a nonzero
``Delta2_max``.

Parametric uncertainty
----------------------
Boxes on Delta1, Delta2 are bounds that must be estimated. When the uncertainty is a
few unknown constant parameters, the error of a channel is often known *exactly* up to
them: ``z_true(mu) - z_nom(mu) = C diag(theta) zeta(mu)`` with ``n_f`` unknown scalars
``theta_j`` in known intervals ``[theta_lo_j, theta_hi_j]``, and a sensitivity ``C``
(k, n_f) and *factors* ``zeta(mu) = zeta0 + Zeta @ mu`` (n_f,) that are known at the
current state (for a payload of unknown mass, :mod:`safety_filter.rabbit.rows` derives them
exactly from the Woodbury identity). A row's uncertain part is then ``w . (z_true -
z_nom) = sum_j theta_j g_j zeta_j(mu)`` with ``g = w @ C``. With ``theta_j = c_j + r_j
xi_j``, ``|xi_j| <= 1`` (centre ``c``, radius ``r``), its worst case is attained
factor by factor, ``xi_j = -sign(g_j zeta_j(mu))``::

    min_theta r(mu) = a + b . mu + sum_j c_j g_j zeta_j(mu) - sum_j r_j |g_j| |zeta_j(mu)|.

As for ``s``, auxiliary variables ``t`` (n_f,) with ``t >= zeta(mu)``, ``t >= -zeta(mu)``
and the row ``... - sum_j r_j |g_j| t_j >= 0`` represent this exactly (the coefficients
of ``t`` are <= 0, so a larger ``t`` only hurts): still a QP, and the bound holds for
every parameter of the box at *every* state where C, zeta0 and Zeta are exact, with no
sampling. The factors are shared by all rows of all parametric channels; the caller
hands them over every tick (:class:`Factors`). A channel is either a box channel
(:class:`Uncertainty`) or a parametric one (``RobustQPConfig.factor_channels``).

The CLF (eq. 13-17): ``V_dot = Lf_V + Lg_V . (mu + Delta1 + Delta2 mu)`` on the output
channel (k = m_in), so the condition ``V_dot + lambda V <= delta`` is passed as the row
``a = -(Lf_V + lambda V)``, ``b = -Lg_V``, ``w = Lg_V``, ``a + b . mu + delta >= 0``,
whose uncertain part is ``-w . (Delta1 + Delta2 mu)`` (the centre enters with a minus).
The input bounds carry no uncertainty: ``u`` is what we command. The explicit-time terms
of time-varying barriers carry none either (Remark 3, see :mod:`safety_filter.core.ecbf`).

Callers always pass rows in this robust-ready ``(a, b, w)`` form; with
``RobustQPConfig.robust`` False the same rows are enforced nominally (no robust terms).

Infeasibility
-------------
With ``infeasible_policy="raise"`` an infeasible QP raises
:class:`~safety_filter.exceptions.InfeasibleQPError`; with ``"fail"`` the result says
FAILED (for a caller with a fallback of its own). With ``"relax"`` (default) the QP
is solved once more with a nonnegative slack ``sigma`` on every row of every group,
``a + b . mu - ... + sigma >= 0``, penalised by the exact (L1) penalty ``rho_g sum(sigma)``
(exact: no slack is used when the original QP is feasible and the weights exceed its
multipliers). The weights follow the groups' priorities: ``rho_g = relax_weight_base *
relax_weight_ratio ** rank(priority_g)`` where rank 0 is the lowest distinct priority, so
a higher-priority group is relaxed only if that is ``relax_weight_ratio`` times cheaper
per unit of violation; the lowest-priority groups give way first. The input bounds are
never relaxed (they are physical). The CLF yields before any group: in the relaxed QP its
relaxation ``delta`` costs ``1e-6 p delta^2`` (kept positive for conditioning), so
stability is not bought with a safety slack. If the
relaxed QP fails too (or the backend errors) the result has status ``FAILED`` and carries
NaN inputs; the caller must decide what to do.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal, NamedTuple

import numpy as np

from safety_filter.core import kernels
from safety_filter.core.qp import (
    DEFAULT_BACKEND,
    QPBackend,
    QPSolution,
    QPStatus,
    available_backends,
    make_backend,
)
from safety_filter.exceptions import InfeasibleQPError, InvalidInputError, SolverError

#: Margin keys that :class:`QPResult` adds next to the group names.
RESERVED_NAMES = ("clf", "input")

_F64 = np.dtype(np.float64)


class FilterStatus(enum.Enum):
    """Outcome of one filter tick.

    OPTIMAL: the QP was solved as posed. RELAXED: it was not (infeasible or unsolved) and
    the relaxed QP with penalised slacks was solved; see ``QPResult.slacks``. FAILED: no
    usable input.
    """

    OPTIMAL = "optimal"
    RELAXED = "relaxed"
    FAILED = "failed"


def _frozen_array(name: str, value: object, ndim: int) -> np.ndarray:
    array = np.array(value, dtype=np.float64)
    if array.ndim != ndim:
        raise InvalidInputError(f"{name} must be {ndim}-dimensional, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise InvalidInputError(f"{name} must be finite")
    if (array < 0).any():
        raise InvalidInputError(f"{name} must be >= 0")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)  # arrays: identity, not element-wise, equality
class Uncertainty:
    """Box bounds on the uncertainty of one channel ``z`` in R^k.

    ``z_true = z_nom + Delta1 + Delta2 @ mu`` with ``|Delta1_i - Delta1_center_i| <=
    Delta1_max_i`` and ``|Delta2_ij - Delta2_center_ij| <= Delta2_max_ij``.

    Attributes:
        Delta1_max: Radii of the input-independent error, shape (k,), finite, >= 0.
        Delta2_max: Radii of the input-gain error, shape (k, m_in), finite, >= 0.
        Delta1_center: Centre of the Delta1 box, shape (k,), finite; default zeros.
        Delta2_center: Centre of the Delta2 box, shape (k, m_in), finite; default zeros.
    """

    Delta1_max: np.ndarray
    Delta2_max: np.ndarray
    Delta1_center: np.ndarray | None = None
    Delta2_center: np.ndarray | None = None

    def __post_init__(self) -> None:
        Delta1_max = _frozen_array("Delta1_max", self.Delta1_max, 1)
        Delta2_max = _frozen_array("Delta2_max", self.Delta2_max, 2)
        if Delta2_max.shape[0] != Delta1_max.shape[0]:
            raise InvalidInputError(
                f"Delta2_max must have {Delta1_max.shape[0]} rows like Delta1_max, "
                f"got shape {Delta2_max.shape}"
            )
        centres = []
        for name, value, radius in (("Delta1_center", self.Delta1_center, Delta1_max),
                                    ("Delta2_center", self.Delta2_center, Delta2_max)):
            centre = np.zeros(radius.shape) if value is None else np.array(value, dtype=float)
            if centre.shape != radius.shape:
                raise InvalidInputError(
                    f"{name} must have the shape of its radii {radius.shape}, got {centre.shape}"
                )
            if not np.isfinite(centre).all():
                raise InvalidInputError(f"{name} must be finite")
            centre.setflags(write=False)
            centres.append(centre)
        object.__setattr__(self, "Delta1_max", Delta1_max)
        object.__setattr__(self, "Delta2_max", Delta2_max)
        object.__setattr__(self, "Delta1_center", centres[0])
        object.__setattr__(self, "Delta2_center", centres[1])

    @property
    def k(self) -> int:
        """Dimension of the channel."""
        return self.Delta1_max.shape[0]


class Factors(NamedTuple):
    """One tick's parametric uncertainty (module docstring, "Parametric uncertainty").

    Attributes:
        theta_lo: lower bounds of the unknown parameters, (n_f,).
        theta_hi: upper bounds, (n_f,), >= theta_lo.
        zeta0: the factors at mu = 0, (n_f,).
        Zeta: the factors per unit mu, (n_f, m_in).
        sensitivity: parametric channel name -> C, (k, n_f), with ``z_true - z_nom =
            C diag(theta) (zeta0 + Zeta mu)``.
    """

    theta_lo: np.ndarray
    theta_hi: np.ndarray
    zeta0: np.ndarray
    Zeta: np.ndarray
    sensitivity: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class ConstraintGroup:
    """A named block of constraint rows ``a + b . mu >= 0``.

    Attributes:
        name: Unique name, used as key of the per-tick rows, slacks and margins; not one
            of :data:`RESERVED_NAMES`.
        n_rows: Number of rows, >= 1, fixed for the filter's lifetime.
        channel: Name of the uncertainty channel the rows' ``w`` refers to, or None for
            rows without model uncertainty.
        priority: Relaxation priority; a higher value is relaxed later (larger weight).
    """

    name: str
    n_rows: int
    channel: str | None = None
    priority: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInputError(f"group name must be a non-empty string, got {self.name!r}")
        if self.name in RESERVED_NAMES:
            raise InvalidInputError(f"group name {self.name!r} is reserved {RESERVED_NAMES}")
        if isinstance(self.n_rows, bool) or not isinstance(self.n_rows, int) or self.n_rows < 1:
            raise InvalidInputError(f"group {self.name!r}: n_rows must be an int >= 1")
        if self.channel is not None and (not isinstance(self.channel, str) or not self.channel):
            raise InvalidInputError(f"group {self.name!r}: channel must be None or a name")
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            raise InvalidInputError(f"group {self.name!r}: priority must be an int")


def _positive(name: str, value: float, minimum: float = 0.0) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > minimum):
        raise InvalidInputError(f"{name} must be a finite number > {minimum}, got {value!r}")


@dataclass(frozen=True)
class RobustQPConfig:
    """Structure and parameters of a :class:`RobustCBFCLFQP`, validated at construction.

    Attributes:
        m_in: Dimension of the virtual input ``mu``.
        m_u: Dimension of the physical input ``u``.
        groups: Constraint groups, in row order.
        uncertainty: Box uncertainty per channel name; each ``Delta2_max`` has m_in
            columns.
        factor_channels: Parametric channels: name -> dimension k (their bounds come
            every tick as :class:`Factors`; not also in ``uncertainty``).
        n_factors: Number ``n_f`` of unknown parameters of the parametric channels
            (>= 1 when there are any).
        use_clf: Include the (relaxed) CLF row and its relaxation variable ``delta``.
        clf_channel: Channel of the CLF's ``w = Lg_V`` (k = m_in), or None for a CLF
            without uncertainty. Only allowed with ``use_clf``.
        clf_penalty: ``p`` of the objective term ``p delta^2``. The default 1e3 makes a
            unit CLF relaxation cost as much as a virtual input of norm ~30 with ``H =
            2 I``, so the CLF gives way mainly where constraints or input bounds demand
            it, while the Hessian stays well conditioned.
        robust: Add the worst-case terms of the uncertainty (False: nominal QP with the
            same rows).
        backend: QP backend name, one of :func:`safety_filter.core.qp.available_backends`.
        backend_options: Keyword arguments of the backend constructor.
        infeasible_policy: ``"relax"`` (re-solve with penalised slacks), ``"fail"`` (return
            a FAILED result) or ``"raise"``.
        relax_weight_base: Exact-penalty weight of the lowest-priority groups.
        relax_weight_ratio: Factor between consecutive distinct priorities, >= 1.
        aux_regularization: Quadratic weight on ``s`` and on the slacks. It makes the
            Hessian positive definite, so every backend (quadprog needs it) solves the
            same strictly convex QP; since the optimum has ``s = |mu|``, its only effect
            on ``mu`` is an extra ``aux_regularization / 2 * |mu|^2`` in the objective.
    """

    m_in: int
    m_u: int
    groups: Sequence[ConstraintGroup] = ()
    uncertainty: Mapping[str, Uncertainty] = field(default_factory=dict)
    factor_channels: Mapping[str, int] = field(default_factory=dict)
    n_factors: int = 0
    use_clf: bool = True
    clf_channel: str | None = None
    clf_penalty: float = 1e3
    robust: bool = True
    backend: str = DEFAULT_BACKEND
    backend_options: Mapping[str, object] = field(default_factory=dict)
    infeasible_policy: Literal["relax", "fail", "raise"] = "relax"
    relax_weight_base: float = 1e3
    relax_weight_ratio: float = 1e3
    aux_regularization: float = 1e-8

    def __post_init__(self) -> None:
        for name in ("m_in", "m_u"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{name} must be an int >= 1, got {value!r}")
        groups = tuple(self.groups)
        if not all(isinstance(group, ConstraintGroup) for group in groups):
            raise InvalidInputError("groups must be ConstraintGroup instances")
        names = [group.name for group in groups]
        if len(set(names)) != len(names):
            raise InvalidInputError(f"group names must be unique, got {names}")
        object.__setattr__(self, "groups", groups)
        uncertainty = dict(self.uncertainty)
        for channel, box in uncertainty.items():
            if not isinstance(box, Uncertainty):
                raise InvalidInputError(f"uncertainty[{channel!r}] must be an Uncertainty")
            if box.Delta2_max.shape[1] != self.m_in:
                raise InvalidInputError(
                    f"uncertainty[{channel!r}].Delta2_max must have m_in={self.m_in} "
                    f"columns, got shape {box.Delta2_max.shape}"
                )
        object.__setattr__(self, "uncertainty", MappingProxyType(uncertainty))
        factor_channels = dict(self.factor_channels)
        for channel, k in factor_channels.items():
            if isinstance(k, bool) or not isinstance(k, int) or k < 1:
                raise InvalidInputError(f"factor_channels[{channel!r}] must be an int >= 1")
            if channel in uncertainty:
                raise InvalidInputError(f"channel {channel!r} is both a box and a parametric "
                                        "channel")
        object.__setattr__(self, "factor_channels", MappingProxyType(factor_channels))
        if isinstance(self.n_factors, bool) or not isinstance(self.n_factors, int) or (
                self.n_factors < (1 if factor_channels else 0)):
            raise InvalidInputError("n_factors must be an int, >= 1 with factor_channels, "
                                    f"got {self.n_factors!r}")
        object.__setattr__(self, "backend_options", MappingProxyType(dict(self.backend_options)))
        if self.clf_channel is not None:
            if not self.use_clf:
                raise InvalidInputError("clf_channel is given but use_clf is False")
            box = uncertainty.get(self.clf_channel)
            k = box.k if box is not None else factor_channels.get(self.clf_channel)
            if k is not None and k != self.m_in:
                raise InvalidInputError(
                    f"the CLF channel {self.clf_channel!r} must have k = m_in = {self.m_in}, "
                    f"got k = {k}"
                )
        if self.robust:
            missing = sorted(set(self.channels_in_use()) - set(uncertainty)
                             - set(factor_channels))
            if missing:
                raise InvalidInputError(f"robust QP: no uncertainty given for channels {missing}")
        _positive("clf_penalty", self.clf_penalty)
        if self.backend not in available_backends():
            raise InvalidInputError(
                f"backend {self.backend!r} is not available; available: {available_backends()}"
            )
        if self.infeasible_policy not in ("relax", "fail", "raise"):
            raise InvalidInputError(
                "infeasible_policy must be 'relax', 'fail' or 'raise', got "
                f"{self.infeasible_policy!r}"
            )
        _positive("relax_weight_base", self.relax_weight_base)
        if not (math.isfinite(self.relax_weight_ratio) and self.relax_weight_ratio >= 1):
            raise InvalidInputError(
                f"relax_weight_ratio must be finite and >= 1, got {self.relax_weight_ratio!r}"
            )
        _positive("aux_regularization", self.aux_regularization)

    def channels_in_use(self) -> tuple[str, ...]:
        """Names of the channels referenced by the groups and the CLF.

        Returns:
            Channel names without repetition, in order of first use.
        """
        used = [group.channel for group in self.groups] + [self.clf_channel]
        return tuple(dict.fromkeys(channel for channel in used if channel is not None))

    @property
    def relax_weights(self) -> dict[str, float]:
        """Exact-penalty weight of each group's slacks under the ``"relax"`` policy."""
        ranks = {p: r for r, p in enumerate(sorted({g.priority for g in self.groups}))}
        return {
            g.name: self.relax_weight_base * self.relax_weight_ratio ** ranks[g.priority]
            for g in self.groups
        }


@dataclass(frozen=True, eq=False)  # arrays: identity, not element-wise, equality
class QPResult:
    """Result of one filter tick.

    Attributes:
        mu: Virtual input, shape (m_in,); NaN when ``status`` is FAILED.
        u: Physical input ``u0 + U @ mu``, shape (m_u,); NaN when FAILED.
        delta: CLF relaxation (0.0 without a CLF, NaN when FAILED).
        status: OPTIMAL, RELAXED (solved by the relaxed QP, see ``slacks``) or FAILED.
        slacks: Group name -> slack of each row, shape (n_g,); zeros unless RELAXED.
        margins: Group name -> row values at the solution, shape (n_g,), ``>= 0`` meaning
            satisfied: worst case over the uncertainty box when ``robust`` (nominal
            otherwise), without slack. Also ``"clf"`` (shape (1,), the CLF condition
            without ``delta``: ``-(max V_dot + lambda V)``) when a CLF is used, and
            ``"input"`` (shape (m_u,), ``min(u - u_min, u_max - u)``).
        solve_time_s: Wall time of the whole tick (assembly, solves, checks) in seconds.
        backend_time_s: The part of it inside the solver library's call(s), s.
        iterations: Backend iterations, summed over both solves when relaxed.
        backend: Name of the QP backend.
        qp_status: Status of the last backend solve.
    """

    mu: np.ndarray
    u: np.ndarray
    delta: float
    status: FilterStatus
    slacks: Mapping[str, np.ndarray]
    margins: Mapping[str, np.ndarray]
    solve_time_s: float
    backend_time_s: float
    iterations: int
    backend: str
    qp_status: QPStatus

    @property
    def ok(self) -> bool:
        """Whether ``mu`` and ``u`` are usable (status OPTIMAL or RELAXED)."""
        return self.status is not FilterStatus.FAILED


class BlockLayout(NamedTuple):
    """Where one block of rows sits in the QP (:meth:`RobustCBFCLFQP.layout`).

    Attributes:
        name: the group name, or "clf".
        r0: first row.
        r1: one past the last row.
        robust: its worst-case terms: "none", "factor" (parametric channel) or "box".
        sign: sign of its uncertain part (-1 for the CLF).
    """

    name: str
    r0: int
    r1: int
    robust: str
    sign: float


class QPLayout(NamedTuple):
    """A :class:`RobustCBFCLFQP`'s layout and data, for a caller that fills them itself.

    A compiled controller (:mod:`safety_filter.rabbit.fastpath`) assembles and solves the very
    QP of :meth:`RobustCBFCLFQP.solve` from these, without the Python layer.

    Attributes:
        n: QP variables (without slacks).
        m: QP rows (without slack rows).
        i_delta: column of the CLF relaxation delta; -1 without a CLF.
        s0: first column of the auxiliary variables s.
        needs_s: whether the QP has the variables s.
        t0: first column of the auxiliary variables t.
        n_f: number of parametric factors (0: no t).
        r_in: first input row (m_u rows).
        r_t: first ``|zeta(mu)| <= t`` row (2 n_f rows).
        n_margin_rows: the group rows and the CLF row, which carry margins.
        groups: the groups' blocks, in row order.
        clf: the CLF's block, or None without a CLF.
        H: Hessian (n, n) with the constant objective given to :meth:`layout`.
        f: linear cost (n,), likewise.
        A: rows (m, n): the static entries (per-tick entries are overwritten).
        l: lower bounds (m,), likewise.
        u: upper bounds (m,), likewise.
        relaxed: ``(H2, f2, A2, l2, u2)`` of the relaxed QP with H and f in place (the
            block ``[:m, :n]`` of A2 and ``[:m]`` of l2, u2 are the main QP's, per
            tick), or None without relaxation.
        warm_starts: the "activeset" backends' warm starts (main, relaxed), shared
            with this QP (None where there is no such backend).
    """

    n: int
    m: int
    i_delta: int
    s0: int
    needs_s: bool
    t0: int
    n_f: int
    r_in: int
    r_t: int
    n_margin_rows: int
    groups: tuple[BlockLayout, ...]
    clf: BlockLayout | None
    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    relaxed: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
    warm_starts: tuple[np.ndarray | None, np.ndarray | None]


class _Inputs(NamedTuple):
    """A tick's physical inputs ``u = u0 + U mu`` and their bounds, as float arrays."""

    u0: np.ndarray
    U: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray


@dataclass
class _RowBlock:
    """Position of a block of rows (a group or the CLF) and its robust terms.

    ``k`` is the channel dimension (None without channel or when nominal mode names a
    channel without bounds). ``box`` is the block's box uncertainty, ``factor`` whether
    its channel is parametric (worst case over :class:`Factors`); a block with neither
    has no robust terms. ``with_s`` says whether it has ``|mu|`` terms. ``sign`` is that
    of its uncertain part, ``sign * w . (z_true - z_nom)`` (-1 for the CLF).
    """

    name: str
    label: str  # how error messages name the block's data
    r0: int
    r1: int
    channel: str | None
    k: int | None
    sign: float = 1.0
    box: Uncertainty | None = None
    factor: bool = False
    with_s: bool = False

    @property
    def robust(self) -> bool:
        """Whether the rows carry worst-case terms."""
        return self.box is not None or self.factor


def _as_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    # The 1 kHz path passes float64 arrays: accept them without a conversion call.
    if type(value) is np.ndarray and value.dtype == _F64 and value.shape == shape:
        return value
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise InvalidInputError(f"{name} must have shape {shape}, got {array.shape}")
    return array


def _unpack(name: str, value: object) -> tuple[object, object, object]:
    try:
        a, b, w = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a tuple (a, b, w)") from None
    return a, b, w


class RobustCBFCLFQP:
    """Robust time-varying CBF-CLF-QP safety filter on a fixed problem structure.

    The variable and row layout and the backend(s) are built once; every tick fills the
    preallocated QP arrays in place. Variables: ``[mu (m_in), delta (1, with a CLF),
    s (m_in, robust with a nonzero Delta2_max)]``, plus one slack per group row in the
    relaxed QP. Rows: ``[group rows, CLF row, input rows (m_u), |mu| <= s rows
    (2 m_in)]``, plus the ``sigma >= 0`` rows in the relaxed QP.

    Attributes:
        config: The validated configuration.
        n: Number of QP variables (without slacks).
        m: Number of QP rows (without slack rows).
    """

    def __init__(self, config: RobustQPConfig) -> None:
        """Build the layout, the static parts of the QP arrays and the backend(s).

        Args:
            config: Filter configuration.

        Raises:
            InvalidInputError: ``config`` is not a RobustQPConfig or ``backend_options``
                are invalid.
        """
        if not isinstance(config, RobustQPConfig):
            raise InvalidInputError("config must be a RobustQPConfig")
        self.config = config
        m_in = config.m_in
        channels = config.channels_in_use() if config.robust else ()
        self._needs_s = any(config.uncertainty[c].Delta2_max.any() for c in channels
                            if c in config.uncertainty)
        self._needs_t = any(c in config.factor_channels for c in channels)
        n_f = config.n_factors if self._needs_t else 0
        self._i_delta = m_in if config.use_clf else -1
        self._s0 = m_in + int(config.use_clf)
        self._t0 = self._s0 + (m_in if self._needs_s else 0)
        self.n = self._t0 + n_f

        row = 0
        self._blocks: list[_RowBlock] = []
        for group in config.groups:
            self._blocks.append(self._row_block(group.name, row, group.n_rows, group.channel))
            row += group.n_rows
        self._n_group_rows = row
        self._clf_block = self._row_block("clf", row, 1, config.clf_channel)
        row += int(config.use_clf)
        self._n_margin_rows = row  # group rows and CLF row: the rows with margins
        self._r_in = slice(row, row + config.m_u)
        row += config.m_u
        r_s = row
        row += 2 * m_in if self._needs_s else 0
        # |zeta(mu)| <= t rows: t - Zeta mu >= zeta0, then t + Zeta mu >= -zeta0 (per tick).
        self._r_t = slice(row, row + 2 * n_f)
        row += 2 * n_f
        self.m = row

        self._build_static_arrays(r_s, n_f)

        self._zero_slacks = {}
        self._nan_slacks = {}
        self._nan_margins = {}
        for block in self._blocks:
            self._zero_slacks[block.name] = _read_only(np.zeros(block.r1 - block.r0))
            self._nan_slacks[block.name] = _read_only(np.full(block.r1 - block.r0, np.nan))
            self._nan_margins[block.name] = self._nan_slacks[block.name]
        if config.use_clf:
            self._nan_margins["clf"] = _read_only(np.full(1, np.nan))
        self._nan_margins["input"] = _read_only(np.full(config.m_u, np.nan))

        self._backend = make_backend(config.backend, self.n, self.m,
                                     **config.backend_options)
        # Stability yields first: in the relaxed QP the CLF relaxation is (nearly) free,
        # so no safety slack is ever traded against tracking the gait.
        self._relaxed_delta_weight = 2e-6 * config.clf_penalty
        self._backend_time = 0.0
        self._relaxed: QPBackend | None = None
        if config.infeasible_policy == "relax" and self._n_group_rows > 0:
            self._relaxed = self._build_relaxed()

    def _build_static_arrays(self, r_s: int, n_f: int) -> None:
        """Allocate the QP arrays and write the parts that no tick changes.

        Those are the CLF's delta (its cost and ``delta >= 0`` row), the ``|mu| <= s``
        rows from row ``r_s`` and the ``t`` columns of the ``n_f`` factors' rows.
        """
        config = self.config
        m_in = config.m_in
        n, m = self.n, self.m
        self._H = np.zeros((n, n))
        self._f = np.zeros(n)
        self._A = np.zeros((m, n))
        self._l = np.full(m, -np.inf)
        self._u = np.full(m, np.inf)
        if config.use_clf:
            self._H[self._i_delta, self._i_delta] = 2.0 * config.clf_penalty
            self._A[self._clf_block.r0, self._i_delta] = 1.0
            self._l[self._clf_block.r0] = 0.0
        if self._needs_s:
            mu = np.arange(m_in)
            s = self._s0 + mu
            self._H[s, s] = config.aux_regularization
            upper = r_s + mu  # mu - s <= 0
            lower = upper + m_in  # mu + s >= 0
            self._A[upper, mu] = 1.0
            self._A[upper, s] = -1.0
            self._u[upper] = 0.0
            self._A[lower, mu] = 1.0
            self._A[lower, s] = 1.0
            self._l[lower] = 0.0
        if n_f:
            t = self._t0 + np.arange(n_f)
            self._H[t, t] = config.aux_regularization
            self._A[self._r_t.start + np.arange(2 * n_f), np.tile(t, 2)] = 1.0
        self._zeta0 = np.zeros(n_f)
        self._Zeta = np.zeros((n_f, m_in))

    def _row_block(self, name: str, r0: int, n_rows: int, channel: str | None) -> _RowBlock:
        config = self.config
        box = None if channel is None else config.uncertainty.get(channel)
        k_factor = None if channel is None else config.factor_channels.get(channel)
        label = "clf" if name == "clf" else f"rows[{name!r}]"
        block = _RowBlock(name, label, r0, r0 + n_rows, channel,
                          box.k if box is not None else k_factor,
                          sign=-1.0 if name == "clf" else 1.0)
        if box is not None and config.robust:
            block.box = box
            block.with_s = self._needs_s and bool(box.Delta2_max.any())
        block.factor = k_factor is not None and config.robust
        return block

    def layout(self, H_mu: np.ndarray, f_mu: np.ndarray) -> QPLayout:
        """This QP's structure and data with a constant objective (copies of the arrays).

        Args:
            H_mu: Hessian of the objective in ``mu``, (m_in, m_in), as :meth:`solve`
                would be given every tick.
            f_mu: its linear cost, (m_in,).
        """
        m_in = self.config.m_in
        H, f = self._H.copy(), self._f.copy()
        H[:m_in, :m_in] = H_mu
        f[:m_in] = f_mu

        def block(b: _RowBlock) -> BlockLayout:
            robust = "box" if b.box is not None else "factor" if b.factor else "none"
            return BlockLayout(b.name, b.r0, b.r1, robust, b.sign)

        relaxed = None
        if self._relaxed is not None:
            H2 = self._H2.copy()
            H2[:self.n, :self.n] = H
            if self._i_delta >= 0:
                H2[self._i_delta, self._i_delta] = self._relaxed_delta_weight
            f2 = self._f2.copy()
            f2[:self.n] = f
            relaxed = (H2, f2, self._A2.copy(), self._l2.copy(), self._u2.copy())
        return QPLayout(
            n=self.n, m=self.m, i_delta=self._i_delta, s0=self._s0, needs_s=self._needs_s,
            t0=self._t0, n_f=(self._r_t.stop - self._r_t.start) // 2, r_in=self._r_in.start,
            r_t=self._r_t.start, n_margin_rows=self._n_margin_rows,
            groups=tuple(block(b) for b in self._blocks),
            clf=block(self._clf_block) if self.config.use_clf else None,
            H=H, f=f, A=self._A.copy(), l=self._l.copy(), u=self._u.copy(), relaxed=relaxed,
            warm_starts=tuple(getattr(b, "active", None) for b in (self._backend,
                                                                    self._relaxed)),
        )

    def cold_start(self) -> None:
        """Forget the backends' warm starts (main and relaxed QP).

        The next tick's result then depends on its data alone (:meth:`QPBackend.cold_start`).
        """
        self._backend.cold_start()
        if self._relaxed is not None:
            self._relaxed.cold_start()

    def update_uncertainty(self, channel: str, box: Uncertainty) -> None:
        """Replace one channel's bounds for the following ticks (state-dependent bounds).

        The problem structure stays fixed: the new box must have the configured shape,
        and a channel configured without ``|mu|`` terms (zero ``Delta2_max``) must keep
        a zero ``Delta2_max``.

        Args:
            channel: a configured channel name.
            box: its bounds from now on.

        Raises:
            InvalidInputError: unknown channel, wrong shape, or a structure change.
        """
        old = self.config.uncertainty.get(channel)
        if old is None or not isinstance(box, Uncertainty):
            raise InvalidInputError(f"no configured uncertainty channel {channel!r}")
        if box.Delta2_max.shape != old.Delta2_max.shape:
            raise InvalidInputError(
                f"uncertainty[{channel!r}] must keep shape {old.Delta2_max.shape}, "
                f"got {box.Delta2_max.shape}"
            )
        blocks = [b for b in (*self._blocks, self._clf_block)
                  if b.channel == channel and b.box is not None]
        if any(not b.with_s for b in blocks) and box.Delta2_max.any():
            raise InvalidInputError(f"uncertainty[{channel!r}] was configured without Delta2 terms")
        for block in blocks:
            block.box = box

    def _build_relaxed(self) -> QPBackend:
        """Allocate the relaxed QP: the main QP plus one penalised slack per group row."""
        config = self.config
        n, m, n_sigma = self.n, self.m, self._n_group_rows
        n2, m2 = n + n_sigma, m + n_sigma
        self._H2 = np.zeros((n2, n2))
        self._f2 = np.zeros(n2)
        self._A2 = np.zeros((m2, n2))
        self._l2 = np.zeros(m2)  # rows m.. are sigma >= 0
        self._u2 = np.full(m2, np.inf)
        sigma = np.arange(n, n2)
        self._H2[sigma, sigma] = config.aux_regularization
        weights = config.relax_weights
        for block in self._blocks:
            self._f2[n + block.r0 : n + block.r1] = weights[block.name]
        self._A2[np.arange(n_sigma), sigma] = 1.0  # a + b . mu - ... + sigma >= 0
        self._A2[m + np.arange(n_sigma), sigma] = 1.0  # sigma >= 0
        return make_backend(config.backend, n2, m2, **config.backend_options)

    def solve(
        self,
        H_mu: np.ndarray,
        f_mu: np.ndarray,
        u0: np.ndarray,
        U: np.ndarray,
        u_min: np.ndarray,
        u_max: np.ndarray,
        rows: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]],
        clf: tuple[float, np.ndarray, np.ndarray | None] | None = None,
        factors: Factors | None = None,
    ) -> QPResult:
        """Solve one tick of the safety filter.

        Args:
            H_mu: Hessian of the objective in ``mu``, shape (m_in, m_in), symmetric
                positive definite (not checked per tick).
            f_mu: Linear cost in ``mu``, shape (m_in,); ``-H_mu @ mu_des`` tracks a
                desired ``mu_des``.
            u0: Physical input at ``mu = 0``, shape (m_u,).
            U: Physical input per unit ``mu``, shape (m_u, m_in).
            u_min: Lower input bounds, shape (m_u,); ``-inf`` allowed.
            u_max: Upper input bounds, shape (m_u,); ``+inf`` allowed.
            rows: For every configured group and no other key, ``(a, b, w)`` of the rows
                ``a + b . mu >= 0``: ``a`` (n_g,), ``b`` (n_g, m_in) and ``w`` (n_g, k),
                the weights of the group's channel uncertainty, or None for a group
                without channel. ``w`` is ignored in nominal mode.
            clf: ``(a, b, w)`` of the CLF row ``a + b . mu + delta >= 0``:
                ``a = -(Lf_V + lambda V)`` (scalar), ``b = -Lg_V`` (m_in,) and
                ``w = Lg_V`` (m_in,), or None without ``clf_channel``. Required iff
                ``use_clf``.
            factors: this tick's parametric uncertainty; required iff robust rows use a
                parametric channel.

        Returns:
            The filter result; check ``result.ok`` before using ``result.u``.

        Raises:
            InvalidInputError: Wrong shapes, missing/unknown groups, NaN/inf data or
                ``u_min > u_max``.
            InfeasibleQPError: The QP is infeasible and the policy is ``"raise"``.
            SolverError: The backend failed and the policy is ``"raise"``.
        """
        start = time.perf_counter()
        inputs = self._assemble(H_mu, f_mu, u0, U, u_min, u_max, rows, clf, factors)
        config = self.config
        H, f, A, l, u = self._H, self._f, self._A, self._l, self._u

        self._backend_time = 0.0  # summed over this tick's solves for the result
        try:
            solution = self._backend.solve(H, f, A, l, u, check=False)
        except SolverError:
            if config.infeasible_policy == "raise":
                raise
            return self._failed(QPStatus.ERROR, 0, start)
        self._backend_time = solution.solve_time_s
        if solution.status is QPStatus.SOLVED:
            return self._result(solution.x, FilterStatus.OPTIMAL, solution.status,
                                solution.iterations, inputs, start)
        if config.infeasible_policy == "raise":
            result = self._failed(solution.status, solution.iterations, start)
            if solution.status is QPStatus.INFEASIBLE:
                raise InfeasibleQPError("the safety QP is infeasible", result)
            raise SolverError(f"backend {config.backend!r} returned {solution.status.value}")
        if config.infeasible_policy == "fail":
            return self._failed(solution.status, solution.iterations, start)
        return self._solve_relaxed(solution, inputs, start)

    def _assemble(
        self,
        H_mu: object,
        f_mu: object,
        u0: object,
        U: object,
        u_min: object,
        u_max: object,
        rows: Mapping[str, tuple[object, object, object]],
        clf: tuple[object, object, object] | None,
        factors: Factors | None = None,
    ) -> _Inputs:
        """Validate the tick's data and write it into the preallocated QP arrays.

        Returns:
            ``u0``, ``U``, ``u_min`` and ``u_max`` as float arrays.
        """
        config = self.config
        m_in, m_u = config.m_in, config.m_u
        H, f, A, l, u = self._H, self._f, self._A, self._l, self._u
        H_mu = _as_array("H_mu", H_mu, (m_in, m_in))
        f_mu = _as_array("f_mu", f_mu, (m_in,))
        u0 = _as_array("u0", u0, (m_u,))
        U = _as_array("U", U, (m_u, m_in))
        u_min = _as_array("u_min", u_min, (m_u,))
        u_max = _as_array("u_max", u_max, (m_u,))
        H[:m_in, :m_in] = H_mu
        f[:m_in] = f_mu
        r_in = self._r_in
        A[r_in, :m_in] = U
        np.subtract(u_min, u0, out=l[r_in])
        np.subtract(u_max, u0, out=u[r_in])

        self._factors = self._set_factors(factors)
        if len(rows) != len(self._blocks):
            self._raise_group_mismatch(rows)
        for block in self._blocks:
            try:
                value = rows[block.name]
            except KeyError:
                self._raise_group_mismatch(rows)
            n_g = block.r1 - block.r0
            a, b, w = _unpack(block.label, value)
            a = _as_array(f"{block.label}: a", a, (n_g,))
            b = _as_array(f"{block.label}: b", b, (n_g, m_in))
            self._fill(block, a, b, self._weights(block, w, n_g))
        if config.use_clf:
            if clf is None:
                raise InvalidInputError("use_clf is True: pass clf=(a, b, w)")
            a, b, w = _unpack("clf", clf)
            a = _as_array("clf: a", a, ()).reshape(1)
            b = _as_array("clf: b", b, (m_in,)).reshape(1, m_in)
            if w is not None:
                w = _as_array("clf: w", w, (m_in,)).reshape(1, m_in)
            self._fill(self._clf_block, a, b, self._weights(self._clf_block, w, 1))
        elif clf is not None:
            raise InvalidInputError("use_clf is False: clf must be None")

        # One compiled pass over the assembled data; the diagnosis runs only on failure.
        if not kernels.assembled_ok(H, f, A, u0, l, u, r_in.start, r_in.stop,
                                    self._n_margin_rows):
            self._raise_invalid({"H_mu": H_mu, "f_mu": f_mu, "u0": u0, "U": U}, u_min, u_max,
                                rows, clf)
        return _Inputs(u0, U, u_min, u_max)

    def _set_factors(self, factors: Factors | None) -> Factors | None:
        """Validate the tick's factors and write the ``|zeta(mu)| <= t`` rows."""
        if not self._needs_t:
            if factors is not None:
                raise InvalidInputError("no robust parametric channel: factors must be None")
            return None
        if not isinstance(factors, Factors):
            raise InvalidInputError("robust rows on a parametric channel need factors="
                                    "Factors(...)")
        n_f, m_in = self.config.n_factors, self.config.m_in
        theta_lo = _as_array("factors.theta_lo", factors.theta_lo, (n_f,))
        theta_hi = _as_array("factors.theta_hi", factors.theta_hi, (n_f,))
        zeta0 = _as_array("factors.zeta0", factors.zeta0, (n_f,))
        Zeta = _as_array("factors.Zeta", factors.Zeta, (n_f, m_in))
        if not (np.isfinite(theta_lo).all() and np.isfinite(theta_hi).all()
                and (theta_lo <= theta_hi).all()):
            raise InvalidInputError("factors need finite theta_lo <= theta_hi")
        # zeta0 and Zeta are checked with the assembled data (they enter A and l).
        r = self._r_t.start
        self._A[r:r + n_f, :m_in] = -Zeta
        self._l[r:r + n_f] = zeta0
        self._A[r + n_f:r + 2 * n_f, :m_in] = Zeta
        self._l[r + n_f:r + 2 * n_f] = -zeta0
        self._zeta0, self._Zeta = zeta0, Zeta
        return factors

    def _weights(self, block: _RowBlock, w: object, n_g: int) -> np.ndarray | None:
        """Validate a block's uncertainty weights; None when they are not used."""
        if block.channel is None:
            if w is not None:
                raise InvalidInputError(f"{block.label}: no uncertainty channel, w must be None")
            return None
        if w is None:
            if block.robust:
                raise InvalidInputError(f"{block.label}: robust rows need w, got None")
            return None
        if block.k is not None:
            w = _as_array(f"{block.label}: w", w, (n_g, block.k))
        return w if block.robust else None

    def _fill(self, block: _RowBlock, a: np.ndarray, b: np.ndarray, w: np.ndarray | None) -> None:
        """Write one block of rows, with its robust terms when ``w`` is given."""
        r0, r1 = block.r0, block.r1
        if w is None:
            self._A[r0:r1, : self.config.m_in] = b
            np.negative(a, out=self._l[r0:r1])
            return
        if block.factor:
            fac = self._factors
            C = fac.sensitivity.get(block.channel)
            if C is None:
                raise InvalidInputError(f"factors.sensitivity lacks channel {block.channel!r}")
            C = _as_array(f"factors.sensitivity[{block.channel!r}]", C,
                          (block.k, self.config.n_factors))
            kernels.factor_rows(self._A, self._l, r0, self._t0, a, b, w, block.sign, C,
                                fac.theta_lo, fac.theta_hi, self._zeta0, self._Zeta)
            return
        box = block.box
        kernels.robust_rows(self._A, self._l, r0, self._s0, a, b, w, block.sign,
                            box.Delta1_center, box.Delta2_center, box.Delta1_max,
                            box.Delta2_max, block.with_s)

    def _solve_relaxed(self, first: QPSolution, inputs: _Inputs, start: float) -> QPResult:
        """Second solve with penalised slacks on all group rows ("relax" policy)."""
        if self._relaxed is None:  # no groups: only the (hard) input bounds can conflict
            return self._failed(first.status, first.iterations, start)
        n, m = self.n, self.m
        self._H2[:n, :n] = self._H
        if self._i_delta >= 0:
            self._H2[self._i_delta, self._i_delta] = self._relaxed_delta_weight
        self._f2[:n] = self._f
        self._A2[:m, :n] = self._A
        self._l2[:m] = self._l
        self._u2[:m] = self._u
        try:
            solution = self._relaxed.solve(
                self._H2, self._f2, self._A2, self._l2, self._u2, check=False
            )
        except SolverError:
            return self._failed(QPStatus.ERROR, first.iterations, start)
        self._backend_time += solution.solve_time_s
        iterations = first.iterations + solution.iterations
        if solution.status is not QPStatus.SOLVED:
            return self._failed(solution.status, iterations, start)
        return self._result(solution.x, FilterStatus.RELAXED, solution.status, iterations,
                            inputs, start)

    def _result(
        self,
        x: np.ndarray,
        status: FilterStatus,
        qp_status: QPStatus,
        iterations: int,
        inputs: _Inputs,
        start: float,
    ) -> QPResult:
        config = self.config
        m_in = config.m_in
        # The input bounds are hard: u is clipped to them, removing the solver's round-off
        # (within its feasibility tolerance, or the solve would not count as solved)
        # instead of passing it on. Margins use |mu| rather than s: the true worst case
        # at this mu (s >= |mu|).
        mu, u_cmd, values, input_margin = kernels.solution_values(
            x, m_in, self._s0, self._needs_s, self._t0, self._zeta0, self._Zeta, inputs.U,
            inputs.u0, inputs.u_min, inputs.u_max, self._A, self._l, self._n_margin_rows)
        margins = {block.name: values[block.r0 : block.r1] for block in self._blocks}
        if config.use_clf:
            r_clf = self._clf_block.r0
            margins["clf"] = values[r_clf : r_clf + 1]
        margins["input"] = input_margin
        if status is FilterStatus.RELAXED:
            sigma = x[self.n :]
            slacks = {block.name: sigma[block.r0 : block.r1].copy() for block in self._blocks}
        else:
            slacks = dict(self._zero_slacks)
        return QPResult(
            mu=mu,
            u=u_cmd,
            delta=float(x[self._i_delta]) if config.use_clf else 0.0,
            status=status,
            slacks=slacks,
            margins=margins,
            solve_time_s=time.perf_counter() - start,
            backend_time_s=self._backend_time,
            iterations=iterations,
            backend=config.backend,
            qp_status=qp_status,
        )

    def _failed(self, qp_status: QPStatus, iterations: int, start: float) -> QPResult:
        config = self.config
        return QPResult(
            mu=np.full(config.m_in, np.nan),
            u=np.full(config.m_u, np.nan),
            delta=math.nan,
            status=FilterStatus.FAILED,
            slacks=dict(self._nan_slacks),
            margins=dict(self._nan_margins),
            solve_time_s=time.perf_counter() - start,
            backend_time_s=self._backend_time,
            iterations=iterations,
            backend=config.backend,
            qp_status=qp_status,
        )

    def _raise_group_mismatch(self, rows: Mapping[str, object]) -> None:
        expected = {block.name for block in self._blocks}
        given = set(rows)
        raise InvalidInputError(
            f"rows must have exactly the groups {sorted(expected)}; "
            f"missing {sorted(expected - given)}, unknown {sorted(given - expected)}"
        )

    def _raise_invalid(
        self,
        finite: Mapping[str, np.ndarray],
        u_min: np.ndarray,
        u_max: np.ndarray,
        rows: Mapping[str, tuple[object, object, object]],
        clf: tuple[object, object, object] | None,
    ) -> None:
        """Name the argument that failed the aggregated check of :meth:`solve`.

        ``finite`` holds, by name and in the order checked, the arrays of :meth:`solve`
        that must be finite; the other arguments are those of :meth:`solve`.
        """
        named = list(finite.items())
        for block in self._blocks:
            a, b, w = rows[block.name]
            named += [(f"{block.label}: a", a), (f"{block.label}: b", b)]
            if block.robust:
                named.append((f"{block.label}: w", w))
        if clf is not None:
            named += [("clf: a", clf[0]), ("clf: b", clf[1])]
            if self._clf_block.robust:
                named.append(("clf: w", clf[2]))
        for name, value in named:
            if not np.isfinite(np.asarray(value, dtype=np.float64)).all():
                raise InvalidInputError(f"{name} contains NaN or inf")
        if np.isnan(u_min).any() or np.isnan(u_max).any():
            raise InvalidInputError("u_min and u_max must not contain NaN")
        if (u_min > u_max).any() or (u_min == np.inf).any() or (u_max == -np.inf).any():
            raise InvalidInputError("input bounds must satisfy -inf <= u_min <= u_max <= inf")
        raise InvalidInputError("QP data is not finite (entries too large?)")


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array
