r"""One compiled per-tick path: the robust HZD controller, the safety filter, the rollouts.

:meth:`HZDController.control` spends about 120 us a tick, nearly all of it in the
Python layer between a dozen compiled kernels (model query, IO linearization, rows,
QP, solution values). Here the whole tick is one numba call that runs *the same
kernels* in the same order on the same numbers, so its results equal the Python
path's bit for bit (the tests check it on closed-loop walks and perturbed states):

1. model query: :func:`stepstone_gym.planar.payload_response` (certified bounds) or
   :func:`~stepstone_gym.planar.stance_dynamics` (nominal controller);
2. IO linearization: :func:`stepstone_gym.gait.io_linearization_kernel`,
   :func:`safety_filter.core.kernels.inverse_apply`; certified factors:
   :func:`safety_filter.rabbit.rows.payload_factors`;
3. rows: :func:`~safety_filter.core.kernels.mu_rows`,
   :func:`safety_filter.core.barriers.ecbf_rows_kernel` (footstep ECBFs),
   :func:`safety_filter.core.clf.clf_terms_kernel` (CLF), written into the QP
   core's own layout (:meth:`RobustCBFCLFQP.layout`) by
   :func:`~safety_filter.core.kernels.factor_rows` (the certified worst case) or copied
   (nominal rows), checked by :func:`~safety_filter.core.kernels.assembled_ok`;
4. the "activeset" backend: :func:`safety_filter.core.dense_qp.solve` on bounds clipped to
   +-1e30, its verification (:func:`~safety_filter.core.kernels.residuals`,
   :func:`~safety_filter.core.kernels.relative_violation`), and the infeasibility policy
   "relax" (the relaxed QP with the groups' priority-weighted L1 slacks and the nearly
   free CLF relaxation) or "fail";
5. the result: :func:`~safety_filter.core.kernels.solution_values`, and the saturated u*
   when the QP failed (``HZDOutput.fallback``).

The warm starts are the Python QP's own (:attr:`QPLayout.warm_starts`): a controller
has one active set per QP, whichever path solves its ticks.

The invariant safety filter's tick (:func:`filter_tick`, front door
:class:`CompiledFilterQP`, used by :class:`~safety_filter.filter.wrapper.RabbitSafetyFilter`
where its configuration allows): the backup controller's tick as above, then, where
the backup's QP is OPTIMAL, the filter's QP on the same rows plus the tube rows and the
policy's objective, built by the kernels the Python path uses
(:func:`~safety_filter.core.kernels.weighted_objective`,
:func:`~safety_filter.core.kernels.band_rows`),
so the filter's results equal the Python path's to the bit too.

Closed-loop rollouts (:func:`rollout_step`, the compiled
``safety_filter.rabbit.library._rollout_step``): the controller tick, the hybrid simulator's
tick (:func:`stepstone_gym.hybrid.tick`: RK4 flow, touchdown by bracketed secant,
impact, failure checks) and the stone window (:func:`stepstone_gym.stones.window_kernel`)
in one loop until touchdown, failure or timeout.

Front door: :class:`CompiledHZDController`, a subclass of :class:`HZDController`
rather than a ``fast=True`` flag on it, because

* it *is* an HZDController: built from the same arguments, with the same settings,
  QP object and model query, so it drops in wherever one is used (the gait library,
  the agents, the safety filter, whose :meth:`~HZDController.control_from` stays the
  Python path);
* the Python path stays the reference, one class, untouched by the compiled one, and
  the tests compare the two;
* a configuration the compiled path does not support fails when it is built
  (:class:`UnsupportedConfigError`), not at some tick; :func:`make_controller` picks
  the compiled class where it is supported.

Its :meth:`~CompiledHZDController.control` returns a :class:`CompiledOutput`: the
arrays of the tick, with :class:`~safety_filter.rabbit.controller.HZDOutput`'s fields, where
the typed ones (``qp``, a :class:`QPResult`; ``tick``, the rows) are built only when
read.

Packing. Calling numba from Python costs about 0.05 us per array argument, and a
tuple of arrays the same per element, so the controller's constants and workspaces
travel as one int array ``ii`` and one float array ``ff``: ``ii`` starts with a table
of (offset, rows, columns) per slot (the ``_F_*`` slots index ``ff``, the ``_I_*``
slots ``ii`` itself), and :func:`_vec` / :func:`_mat` return the views.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from safety_filter.core import dense_qp, kernels
from safety_filter.core.barriers import ecbf_rows_kernel
from safety_filter.core.clf import clf_terms_kernel
from safety_filter.core.qp import DEFAULT_FEAS_TOL, INF_BOUND, QPStatus
from safety_filter.core.robust_qp import FilterStatus, QPLayout, QPResult, RobustCBFCLFQP
from safety_filter.rabbit.controller import HZDConfig, HZDController, HZDOutput
from safety_filter.rabbit.rows import (
    RabbitUncertainty,
    TickData,
    contact_rows_matrix,
    payload_factors,
)
from stepstone_gym import hybrid, planar, robot
from stepstone_gym.gait import Gait, io_linearization_kernel, outputs_kernel
from stepstone_gym.model import PAYLOAD_SITE, RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow, window_kernel

NU = robot.NU

# Return codes of control_tick: the FilterStatus (>= 0) or an error (< 0) that the Python
# path raises (the front door re-runs the tick there for its exact exception).
OPTIMAL, RELAXED, FAILED = range(3)
STATUSES = (FilterStatus.OPTIMAL, FilterStatus.RELAXED, FilterStatus.FAILED)
SINGULAR = -1  # LgLf_y is singular (np.linalg.LinAlgError)
INVALID = -2  # the assembled QP data is not finite (InvalidInputError)
BAD_TORQUE = -3  # rollouts: the simulator refuses a non-finite torque (ValueError)

#: QPStatus by code (the result's ``qp_status``).
QP_STATUSES = (QPStatus.SOLVED, QPStatus.INFEASIBLE, QPStatus.INACCURATE, QPStatus.MAX_ITER,
               QPStatus.ERROR)
_SOLVED, _INFEASIBLE, _INACCURATE, _MAX_ITER, _ERROR = range(5)

# Float slots (in ff). Constants: the gait's power coefficients, the phase row (2, 7)
# and the output matrix (8, 7) of both stance legs, the CLF's P_eps and F'P + PF, the
# contact rows' W and offsets, mu_rows' identities, g_tilde, the torque bounds, scalars.
(_F_C0, _F_C1, _F_C2, _F_PHASE_ROW, _F_H0, _F_P_EPS, _F_FP, _F_W_CONTACT, _F_A_CONTACT,
 _F_I2, _F_ZERO2, _F_I3, _F_G_TILDE, _F_U_MIN, _F_U_MAX, _F_SCALARS,
 # The QP (main and relaxed): data, bounds clipped for the solver, solution,
 # multipliers, solver workspace; and the tick's output.
 _F_H, _F_F, _F_A, _F_L, _F_U, _F_LC, _F_UC, _F_X, _F_Y, _F_WORK,
 _F_H2, _F_F2, _F_A2, _F_L2, _F_U2, _F_LC2, _F_UC2, _F_X2, _F_Y2, _F_WORK2,
 _F_OUT) = range(37)
_N_F_SLOTS = 37
# Int slots (in ii): actuated qpos per stance leg (2, 4), the solvers' int workspaces,
# the layout scalars.
_I_IDX, _I_IWORK, _I_IWORK2, _I_LAYOUT = range(4)
_N_I_SLOTS = 4

# _F_SCALARS entries.
(_S_THETA_PLUS, _S_DTHETA, _S_LAM, _S_R1, _S_R2, _S_GAMMA1, _S_GAMMA, _S_M_LO, _S_M_HI,
 _S_TOL, _S_FEAS_TOL) = range(11)
# _I_LAYOUT entries (row numbers -1: the block is absent).
(_L_CERTIFIED, _L_R_FOOT, _L_R_CONTACT, _L_R_CLF, _L_R_TUBE, _L_N, _L_M, _L_I_DELTA,
 _L_S0, _L_NEEDS_S, _L_T0, _L_R_IN, _L_R_T, _L_N_MARGIN, _L_N_GROUP, _L_RELAX,
 _L_ITER_LIMIT) = range(17)

# The output slot: applied torque, mu, the QP's u, delta, V, s, y, y_dot, barriers
# (h1, h2, B1, B2), FilterStatus and QPStatus codes, iterations, then the slacks of the
# group rows and the margins (group rows, CLF row, inputs).
_O_U, _O_MU, _O_QP_U = 0, NU, 2 * NU
_O_DELTA, _O_V, _O_S = 3 * NU, 3 * NU + 1, 3 * NU + 2
_O_Y, _O_Y_DOT = 3 * NU + 3, 4 * NU + 3
_O_BARRIERS = 5 * NU + 3
_O_STATUS, _O_QP_STATUS, _O_ITERATIONS = 5 * NU + 7, 5 * NU + 8, 5 * NU + 9
_O_SLACKS = 5 * NU + 10

_NO_WINDOW = (0.0,) * 6  # what the ECBF rows read when the footstep group is off


class UnsupportedConfigError(ValueError):
    """A controller setting that the compiled path does not implement."""


def unsupported(config: HZDConfig) -> str | None:
    """Why ``config`` has no compiled path, or None when it has one."""
    if config.robust and config.bounds != "certified":
        return ("the compiled controller implements the certified bounds only, not "
                f"bounds={config.bounds!r} (calibrated boxes)")
    if config.backend != "activeset":
        return f"the compiled controller solves with 'activeset', not {config.backend!r}"
    if config.infeasible_policy not in ("relax", "fail"):
        return ("the compiled controller implements infeasible_policy 'relax' and 'fail', "
                f"not {config.infeasible_policy!r}")
    return None


# ----------------------------------------------------------------------------- packing
def _pack(ctrl: HZDController, layout: QPLayout):
    """The controller's constants and workspaces as (ii, ff); see the module docstring."""
    cfg = ctrl.config
    gait = ctrl.gait
    C0, C1, C2 = gait.power_coefficients
    constraints = ctrl.constraints
    settings = constraints.settings
    m_lo, m_hi = constraints.payload_set.payload_range if ctrl.certified else (0.0, 0.0)
    scalars = np.array([  # in the order of the _S_* indices
        gait.theta_plus, gait.dtheta, ctrl.clf.lam, settings.R1, settings.R2,
        settings.gamma1, settings.gamma, m_lo, m_hi, dense_qp.DEFAULT_TOL, DEFAULT_FEAS_TOL])
    relaxed = layout.relaxed
    H2, f2, A2, l2, u2 = relaxed if relaxed is not None else (  # unused placeholders
        np.eye(1), np.zeros(1), np.zeros((1, 1)), np.zeros(1), np.zeros(1))
    m2, n2 = A2.shape
    rows = {g.name: g.r0 for g in layout.groups}
    n_group = sum(g.r1 - g.r0 for g in layout.groups)
    n_out = _O_SLACKS + n_group + layout.n_margin_rows + NU
    floats = [  # in the order of the _F_* slots
        C0, C1, C2, np.array([robot.phase_row(leg) for leg in Leg]),
        np.vstack([robot.output_matrix(leg) for leg in Leg]), ctrl.clf.P_eps, ctrl.clf.FP,
        contact_rows_matrix(settings.k_f), np.array([-settings.delta_N, 0.0, 0.0]),
        np.eye(2), np.zeros(2), np.eye(3), ctrl.model.g_tilde, ctrl.u_bounds[0],
        ctrl.u_bounds[1], scalars,
        layout.H, layout.f, layout.A, layout.l, layout.u, np.zeros(layout.m),
        np.zeros(layout.m), np.zeros(layout.n), np.zeros(layout.m),
        dense_qp.make_workspace(layout.n)[0],
        H2, f2, A2, l2, u2, np.zeros(m2), np.zeros(m2), np.zeros(n2), np.zeros(m2),
        dense_qp.make_workspace(n2)[0], np.zeros(n_out),
    ]
    lay = np.array([  # in the order of the _L_* indices
        ctrl.certified, rows.get("footstep", -1), rows.get("contact", -1),
        layout.clf.r0 if layout.clf is not None else -1, rows.get("tube", -1), layout.n,
        layout.m, layout.i_delta,
        layout.s0, layout.needs_s, layout.t0, layout.r_in, layout.r_t, layout.n_margin_rows,
        n_group,
        cfg.infeasible_policy == "relax" and relaxed is not None, dense_qp.DEFAULT_MAX_ITER,
    ], dtype=np.int64)
    ints = [np.array([robot.actuated_qpos(leg) for leg in Leg]),
            dense_qp.make_workspace(layout.n)[1], dense_qp.make_workspace(n2)[1], lay]
    shapes = [a.shape if a.ndim == 2 else (1, a.size) for a in floats + ints]
    table = np.zeros((_N_F_SLOTS + _N_I_SLOTS, 3), np.int64)
    f_off = np.cumsum([0] + [a.size for a in floats])
    i_off = table.size + np.cumsum([0] + [a.size for a in ints])
    table[:, 0] = np.concatenate([f_off[:-1], i_off[:-1]])
    table[:, 1:] = shapes
    ii = np.concatenate([table.ravel(), *[a.ravel() for a in ints]]).astype(np.int64)
    ff = np.concatenate([np.asarray(a, float).ravel() for a in floats])
    out = ff[f_off[_F_OUT]:f_off[_F_OUT] + n_out]
    return ii, ff, out


@njit(cache=True, inline="always")
def _vec(ii, ff, k):
    """Float slot k as a flat view."""
    o, r, c = ii[3 * k], ii[3 * k + 1], ii[3 * k + 2]
    return ff[o:o + r * c]


@njit(cache=True, inline="always")
def _mat(ii, ff, k):
    """Float slot k as a (rows, columns) view."""
    o, r, c = ii[3 * k], ii[3 * k + 1], ii[3 * k + 2]
    return ff[o:o + r * c].reshape((r, c))


@njit(cache=True, inline="always")
def _ivec(ii, k):
    """Int slot k as a flat view."""
    j = 3 * (_N_F_SLOTS + k)
    o, r, c = ii[j], ii[j + 1], ii[j + 2]
    return ii[o:o + r * c]


@njit(cache=True, inline="always")
def _imat(ii, k):
    """Int slot k as a (rows, columns) view."""
    j = 3 * (_N_F_SLOTS + k)
    o, r, c = ii[j], ii[j + 1], ii[j + 2]
    return ii[o:o + r * c].reshape((r, c))


# ----------------------------------------------------------------------------- kernels
# One compiled kernel: numba takes no record of arrays, so the QP and its buffers come one by one.
@njit(cache=True)
def _backend_solve(H, f, A, l, u, lc, uc, active, x, y, work, iwork, iter_limit, tol,
                   feas_tol):
    """The "activeset" backend's solve and verification (:class:`QPBackend.solve`).

    Returns:
        (QPStatus code, iterations, raised): ``raised`` where the backend raises
        SolverError (H not positive definite).
    """
    for i in range(l.shape[0]):  # +-inf onto the solver's "infinite" (NaN stays NaN)
        lc[i] = -INF_BOUND if l[i] < -INF_BOUND else l[i]
        uc[i] = INF_BOUND if u[i] > INF_BOUND else u[i]
    code, iterations = dense_qp.solve(H, f, A, lc, uc, active, x, y, work, iwork, iter_limit,
                                      tol)
    if code == dense_qp.NOT_POSITIVE_DEFINITE:
        return _ERROR, iterations, True
    if code == dense_qp.SOLVED:
        status = _SOLVED
    elif code == dense_qp.INFEASIBLE:
        status = _INFEASIBLE
    elif code == dense_qp.MAX_ITER:
        status = _MAX_ITER
    else:
        status = _ERROR
    objective, max_violation = kernels.residuals(H, f, A, lc, uc, x)
    if not math.isfinite(objective):
        if status == _SOLVED:
            status = _ERROR
    elif (status == _SOLVED and max_violation > feas_tol
          and kernels.relative_violation(A, x, lc, uc) > feas_tol):
        status = _INACCURATE
    return status, iterations, False


@njit(cache=True)
def _io(q, qd, stance, a, b, ii, ff):
    """y, y_dot, u* (4,), U (4, 4), J_y (4, 7), theta and whether LgLf_y is invertible."""
    sc = _vec(ii, ff, _F_SCALARS)
    C0, C1, C2 = _mat(ii, ff, _F_C0), _mat(ii, ff, _F_C1), _mat(ii, ff, _F_C2)
    idx = _imat(ii, _I_IDX)[stance]
    c = _mat(ii, ff, _F_PHASE_ROW)[stance]
    H0 = _mat(ii, ff, _F_H0)[NU * stance:NU * (stance + 1)]
    tp, dth = sc[_S_THETA_PLUS], sc[_S_DTHETA]
    y, y_dot, Lf2, LgLf = io_linearization_kernel(C0, C1, C2, tp, dth, idx, c, H0, q, qd, a, b)
    _, _, J_y, _, theta = outputs_kernel(C0, C1, C2, tp, dth, idx, c, H0, q, qd)
    U, u_star, ok = kernels.inverse_apply(LgLf, Lf2)
    return y, y_dot, u_star, U, J_y, theta, ok


@njit(cache=True)
def control_tick(q, qd, stance, window, ip, fp, ii, ff, active, active2):
    """One tick of :meth:`HZDController.control`, compiled (module docstring).

    Args:
        q: qpos, (7,).
        qd: qvel, (7,).
        stance: the stance leg (its int).
        window: ``(l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot)``, SI
            (read only by the footstep rows).
        ip: the nominal model's packed integers (:attr:`RabbitModel.packed`).
        fp: its floats.
        ii: the controller's packed ints (:func:`_pack`).
        ff: its packed floats; the tick's output lands in slot ``_F_OUT``.
        active: the main QP's warm start, (m,) int8, updated in place.
        active2: the relaxed QP's, (m2,) int8 (empty without relaxation).

    Returns:
        OPTIMAL, RELAXED or FAILED (the output's status), or an error code < 0.
    """
    fi, ffi, active_f, u_des, W, tube = _no_filter()
    return _tick(q, qd, stance, window, ip, fp, ii, ff, active, active2, fi, ffi, active_f,
                 u_des, False, W, tube)[0]


@njit(cache=True, inline="always")
def _no_filter():
    """``(fi, ffi, active_f, u_des, W, tube)`` of :func:`_tick` for a controller tick alone.

    Empty arrays; the ``deviation`` flag between ``u_des`` and ``W`` is the caller's.
    """
    none = np.zeros(0)
    return np.zeros(0, np.int64), none, np.zeros(0, np.int8), none, none, none


# One compiled kernel: numba takes no record of arrays, so the tick's buffers come one by one.
@njit(cache=True)
def filter_tick(q, qd, stance, window, ip, fp, ii, ff, active, active2, fi, ffi, active_f,
                u_des, deviation, W, tube):
    """One tick of the invariant safety filter (:meth:`RabbitSafetyFilter.filter`), compiled.

    The backup controller's tick (:func:`control_tick`) and, where its QP is OPTIMAL,
    the filter's QP on the same rows: the backup's footstep and contact rows, the
    torque bounds, the tube ``|u - u_b|_j <= tube[0] max(0, 1 - V / tube[1])``
    (:func:`~safety_filter.core.kernels.band_rows`) and the objective ``(u - u_des)' diag(W)
    (u - u_des)`` (:func:`~safety_filter.core.kernels.weighted_objective`), or with
    ``deviation`` toward the backup's torque of the tick plus ``u_des`` (a residual on
    the backup, without a second backup QP to learn its torque first).

    Args:
        q: qpos, (7,).
        qd: qvel, (7,).
        stance: the stance leg (its int).
        window: the target window, as for :func:`control_tick`.
        ip: the backup's nominal model's packed integers.
        fp: its floats.
        ii: the backup controller's packed ints.
        ff: its packed floats; its output lands in slot ``_F_OUT``.
        active: its QP's warm start.
        active2: its relaxed QP's warm start.
        fi: the filter QP's packed ints (:func:`_pack` on its layout, without relaxation).
        ffi: its packed floats; its output lands in slot ``_F_OUT``.
        active_f: its warm start, (m_f,) int8.
        u_des: the desired torque, (4,), N m (with ``deviation``: its deviation from
            the backup's torque).
        deviation: ``u_des`` is a deviation from the backup's torque.
        W: the objective's weights, (4,).
        tube: ``(torque, level)`` (``TubeConfig.packed``), N m and the CLF's unit.

    Returns:
        ``(backup, filter)``: the backup's code (as :func:`control_tick`) and the filter
        QP's status (OPTIMAL or FAILED), or -1 where the filter's QP was not solved
        (the backup's QP was not OPTIMAL, or an error) or an error code < 0.
    """
    return _tick(q, qd, stance, window, ip, fp, ii, ff, active, active2, fi, ffi, active_f,
                 u_des, deviation, W, tube)


# One compiled kernel: numba takes no record of arrays, so the tick's buffers come one by one.
@njit(cache=True)
def _tick(q, qd, stance, window, ip, fp, ii, ff, active, active2, fi, ffi, active_f, u_des,
          deviation, W, tube):
    """The model query and IO map of a tick, then :func:`_solve_ticks`."""
    certified = _ivec(ii, _I_LAYOUT)[_L_CERTIFIED] == 1
    swing = 1 - stance
    if certified:
        (_, _, a, b, c, d, p_sw, v_sw, e, E, _, _, _, pdd0, Pdd, s, V, R_qdd, Gamma,
         R_sw) = planar.payload_response(q, qd, stance, swing, PAYLOAD_SITE, ip, fp)
        y, y_dot, u_star, U, J_y, theta, ok = _io(q, qd, stance, a, b, ii, ff)
        if not ok:
            return SINGULAR, -1
        sc = _vec(ii, ff, _F_SCALARS)
        theta_lo, theta_hi, zeta0, Zeta, C_output, C_swing, C_contact = payload_factors(
            s, V, pdd0, Pdd, _vec(ii, ff, _F_G_TILDE), R_qdd, R_sw, Gamma, J_y, u_star, U,
            _mat(ii, ff, _F_W_CONTACT), sc[_S_M_LO], sc[_S_M_HI])
        return _solve_ticks(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta,
                            theta_lo, theta_hi, zeta0, Zeta, C_output, C_swing, C_contact, ii,
                            ff, active, active2, fi, ffi, active_f, u_des, deviation, W,
                            tube)
    _, _, a, b, c, d, p_sw, v_sw, e, E = planar.stance_dynamics(q, qd, stance, swing, ip, fp)
    y, y_dot, u_star, U, _, theta, ok = _io(q, qd, stance, a, b, ii, ff)
    if not ok:
        return SINGULAR, -1
    none = np.zeros(0)  # no parametric uncertainty: the QP core's empty factors
    return _solve_ticks(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta, none,
                        none, none, np.zeros((0, NU)), np.zeros((NU, 0)), np.zeros((2, 0)),
                        np.zeros((3, 0)), ii, ff, active, active2, fi, ffi, active_f, u_des,
                        deviation, W, tube)


# One compiled kernel: numba takes no record of arrays, so the model query comes one by one.
@njit(cache=True)
def _solve_ticks(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta, theta_lo,
                 theta_hi, zeta0, Zeta, C_output, C_swing, C_contact, ii, ff, active, active2,
                 fi, ffi, active_f, u_des, deviation, W, tube):
    """The controller's QP, then the filter's where ``fi`` is given (:func:`filter_tick`)."""
    # No tube rows and the packed objective: empty views, no allocation.
    status = _solve_tick(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta,
                         theta_lo, theta_hi, zeta0, Zeta, C_output, C_swing, C_contact, ii, ff,
                         active, active2, u_star[:0], U[:0], U[:0], u_star[:0])
    if fi.shape[0] == 0 or status != OPTIMAL:
        return status, -1
    out = _vec(ii, ff, _F_OUT)
    r = kernels.tube_radius(out[_O_V], tube[0], tube[1])
    a_t, b_t = kernels.band_rows(U, out[_O_MU:_O_MU + NU], r)
    u_obj = out[_O_U:_O_U + NU] + u_des if deviation else u_des
    H_mu, f_mu = kernels.weighted_objective(W, U, u_star, u_obj)
    return status, _solve_tick(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta,
                               theta_lo, theta_hi, zeta0, Zeta, C_output, C_swing, C_contact,
                               fi, ffi, active_f, np.zeros(0, np.int8), a_t, b_t, H_mu, f_mu)


# One compiled kernel: numba takes no record of arrays, so the block's data come one by one.
@njit(cache=True)
def _fill(A, l, r0, t0, a, b, w, sign, C, theta_lo, theta_hi, zeta0, Zeta, robust):
    """A block of rows as RobustCBFCLFQP._fill writes it (certified or nominal)."""
    if robust:
        kernels.factor_rows(A, l, r0, t0, a, b, w, sign, C, theta_lo, theta_hi, zeta0, Zeta)
    else:
        _nominal_rows(A, l, r0, a, b)


@njit(cache=True, inline="always")
def _nominal_rows(A, l, r0, a, b):
    """Rows ``a + b mu >= 0`` without uncertainty from row r0 (``l = -a``)."""
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            A[r0 + i, j] = b[i, j]
        l[r0 + i] = -a[i]


# One compiled kernel: a tick's rows, QP and result stay in one frame, its arrays one by one.
@njit(cache=True)
def _solve_tick(window, c, d, p_sw, v_sw, e, E, y, y_dot, u_star, U, theta, theta_lo,
                theta_hi, zeta0, Zeta, C_output, C_swing, C_contact, ii, ff, active, active2,
                a_tube, b_tube, H_mu, f_mu):
    """Rows, QP (relaxed if need be), result and output of one QP of a tick.

    ``a_tube``, ``b_tube``: the tube group's rows (nominal), written where the layout
    has that group; ``H_mu``, ``f_mu``: this tick's objective in mu, written where given
    (else the packed constant one).
    """
    lay = _ivec(ii, _I_LAYOUT)
    sc = _vec(ii, ff, _F_SCALARS)
    out = _vec(ii, ff, _F_OUT)
    H, f, A = _mat(ii, ff, _F_H), _vec(ii, ff, _F_F), _mat(ii, ff, _F_A)
    l, u = _vec(ii, ff, _F_L), _vec(ii, ff, _F_U)
    u_min, u_max = _vec(ii, ff, _F_U_MIN), _vec(ii, ff, _F_U_MAX)
    robust = lay[_L_CERTIFIED] == 1
    t0 = lay[_L_T0]

    # The rows, as assemble_tick and RobustCBFCLFQP._assemble write them.
    if H_mu.shape[0] > 0:
        for i in range(NU):
            f[i] = f_mu[i]
            for j in range(NU):
                H[i, j] = H_mu[i, j]
    r_in = lay[_L_R_IN]
    for i in range(NU):
        for j in range(NU):
            A[r_in + i, j] = U[i, j]
        l[r_in + i] = u_min[i] - u_star[i]
        u[r_in + i] = u_max[i] - u_star[i]
    n_f, r_t = zeta0.shape[0], lay[_L_R_T]
    for j in range(n_f):
        for k in range(NU):
            A[r_t + j, k] = -Zeta[j, k]
            A[r_t + n_f + j, k] = Zeta[j, k]
        l[r_t + j] = zeta0[j]
        l[r_t + n_f + j] = -zeta0[j]
    barriers = (math.nan, math.nan, math.nan, math.nan)
    if lay[_L_R_FOOT] >= 0:
        pdd0, Pdd = kernels.mu_rows(_mat(ii, ff, _F_I2), e, E, u_star, U,
                                    _vec(ii, ff, _F_ZERO2))
        a_f, b_f, w_f, h1, h2, B1, B2 = ecbf_rows_kernel(
            sc[_S_R1], sc[_S_R2], p_sw, v_sw, pdd0, Pdd, window, sc[_S_GAMMA1], sc[_S_GAMMA])
        barriers = (h1, h2, B1, B2)
        _fill(A, l, lay[_L_R_FOOT], t0, a_f, b_f, w_f, 1.0, C_swing, theta_lo, theta_hi,
              zeta0, Zeta, robust)
    if lay[_L_R_CONTACT] >= 0:
        a_c, b_c = kernels.mu_rows(_mat(ii, ff, _F_W_CONTACT), c, d, u_star, U,
                                   _vec(ii, ff, _F_A_CONTACT))
        _fill(A, l, lay[_L_R_CONTACT], t0, a_c, b_c, _mat(ii, ff, _F_I3), 1.0, C_contact,
              theta_lo, theta_hi, zeta0, Zeta, robust)
    V = 0.0
    if lay[_L_R_CLF] >= 0:
        V, Lf_V, Lg_V = clf_terms_kernel(_mat(ii, ff, _F_P_EPS), _mat(ii, ff, _F_FP), y, y_dot)
        a_clf = np.empty(1)
        a_clf[0] = -(Lf_V + sc[_S_LAM] * V)
        _fill(A, l, lay[_L_R_CLF], t0, a_clf, (-Lg_V).reshape((1, NU)), Lg_V.reshape((1, NU)),
              -1.0, C_output, theta_lo, theta_hi, zeta0, Zeta, robust)
    if lay[_L_R_TUBE] >= 0:  # a group without channel: nominal rows in every mode
        _nominal_rows(A, l, lay[_L_R_TUBE], a_tube, b_tube)
    if not kernels.assembled_ok(H, f, A, u_star, l, u, r_in, r_in + NU, lay[_L_N_MARGIN]):
        return INVALID

    # The backend, then the infeasibility policy (RobustCBFCLFQP.solve).
    x = _vec(ii, ff, _F_X)
    qp_status, iterations, raised = _backend_solve(
        H, f, A, l, u, _vec(ii, ff, _F_LC), _vec(ii, ff, _F_UC), active, x,
        _vec(ii, ff, _F_Y), _mat(ii, ff, _F_WORK), _ivec(ii, _I_IWORK), lay[_L_ITER_LIMIT],
        sc[_S_TOL], sc[_S_FEAS_TOL])
    status = OPTIMAL if qp_status == _SOLVED else FAILED
    if raised:
        iterations = 0
    elif status == FAILED and lay[_L_RELAX] == 1:
        n, m = lay[_L_N], lay[_L_M]
        A2, l2, u2 = _mat(ii, ff, _F_A2), _vec(ii, ff, _F_L2), _vec(ii, ff, _F_U2)
        for r in range(m):
            for j in range(n):
                A2[r, j] = A[r, j]
            l2[r] = l[r]
            u2[r] = u[r]
        x = _vec(ii, ff, _F_X2)
        qp_status2, iterations2, raised = _backend_solve(
            _mat(ii, ff, _F_H2), _vec(ii, ff, _F_F2), A2, l2, u2, _vec(ii, ff, _F_LC2),
            _vec(ii, ff, _F_UC2), active2, x, _vec(ii, ff, _F_Y2), _mat(ii, ff, _F_WORK2),
            _ivec(ii, _I_IWORK2), lay[_L_ITER_LIMIT], sc[_S_TOL], sc[_S_FEAS_TOL])
        if raised:
            qp_status = _ERROR
        else:
            qp_status = qp_status2
            iterations += iterations2
            if qp_status == _SOLVED:
                status = RELAXED

    # The result (RobustCBFCLFQP._result / _failed) and the controller's output.
    n_group, n_margin = lay[_L_N_GROUP], lay[_L_N_MARGIN]
    slacks = out[_O_SLACKS:_O_SLACKS + n_group]
    margins = out[_O_SLACKS + n_group:]
    if status == FAILED:
        out[_O_MU:_O_DELTA + 1] = math.nan  # mu, the QP's u and delta
        slacks[:] = math.nan
        margins[:] = math.nan
        for i in range(NU):  # the saturated u*
            out[_O_U + i] = min(max(u_star[i], u_min[i]), u_max[i])
    else:
        mu, u_qp, values, input_margin = kernels.solution_values(
            x, NU, lay[_L_S0], lay[_L_NEEDS_S] == 1, t0, zeta0, Zeta, U, u_star, u_min,
            u_max, A, l, n_margin)
        out[_O_MU:_O_MU + NU] = mu
        out[_O_QP_U:_O_QP_U + NU] = u_qp
        out[_O_U:_O_U + NU] = u_qp
        out[_O_DELTA] = x[lay[_L_I_DELTA]] if lay[_L_I_DELTA] >= 0 else 0.0
        n = lay[_L_N]
        for r in range(n_group):
            slacks[r] = x[n + r] if status == RELAXED else 0.0
        margins[:n_margin] = values
        margins[n_margin:] = input_margin
    out[_O_V] = V
    out[_O_S] = (theta - sc[_S_THETA_PLUS]) / sc[_S_DTHETA]
    out[_O_Y:_O_Y + NU] = y
    out[_O_Y_DOT:_O_Y_DOT + NU] = y_dot
    for k in range(4):
        out[_O_BARRIERS + k] = barriers[k]
    out[_O_STATUS] = status
    out[_O_QP_STATUS] = qp_status
    out[_O_ITERATIONS] = iterations
    return status


# One compiled kernel: numba takes no record of arrays, so the loop's state comes one by one.
@njit(cache=True, nogil=True)  # the planning models' rollouts run in threads
def rollout_step(q, qd, stance, t, step_start, foot_x, row, half_width, max_step_time,
                 failed, penalty, sim_config, sim_ip, sim_fp, ip, fp, ii, ff, active, active2):
    """One step of the closed loop on the hybrid simulator (``library._rollout_step``).

    The controller (:func:`control_tick`) and the simulator's tick
    (:func:`stepstone_gym.hybrid.tick`, the one :meth:`HybridSimulator.step` runs)
    alternate, from the simulator's state, until the swing foot lands, the robot fails,
    or ``max_step_time`` has passed in the step (:func:`_closed_loop`).

    The arguments are :func:`_closed_loop`'s for the controller alone, and ``failed``,
    the score of a failure, and ``penalty``, subtracted from the margin of a landing
    after a tick that relaxed.

    Returns:
        ``(code, score, q, qd, stance, t, step_start, foot_x, landed, failure)``: 0 or a
        :func:`control_tick` error code; the score (the landing margin, less
        ``penalty`` if a tick relaxed; ``failed``); the simulator's state after the step;
        whether it landed; its failure code (:func:`stepstone_gym.hybrid.tick`).
    """
    (code, certified, q, qd, stance, t, step_start, foot_x, landed, failure,
     margin) = _closed_loop(q, qd, stance, t, step_start, foot_x, row, half_width,
                            np.iinfo(np.int64).max, max_step_time, False, sim_config, sim_ip,
                            sim_fp, ip, fp, ii, ff, active, active2, *_no_filter())
    if code < 0:
        return code, failed, q, qd, stance, t, step_start, foot_x, False, 0
    if failure != hybrid.NO_FAILURE or not landed:  # fell, failed, or did not land in time
        return 0, failed, q, qd, stance, t, step_start, foot_x, landed, failure
    score = margin if certified else margin - penalty
    return 0, score, q, qd, stance, t, step_start, foot_x, True, 0


# One compiled kernel: numba takes no record of arrays, so the loop's state comes one by one.
@njit(cache=True, nogil=True)  # the planning models' verifications run in threads
def policy_ticks(q, qd, stance, t, step_start, foot_x, row, half_width, n_ticks, deviation,
                 sim_config, sim_ip, sim_fp, ip, fp, ii, ff, active, active2, fi, ffi,
                 active_f, u_des, W, tube):
    """Up to ``n_ticks`` ticks of the safety filter on a held policy, on the hybrid simulator.

    Each tick is the live filter's (:func:`filter_tick`): the filter QP's solution where
    it is OPTIMAL, else the backup's action. The policy's desired torque is held:
    ``u_des`` itself, or with ``deviation`` the backup's torque of the tick plus
    ``u_des`` (a residual on the backup). The ticks stop early at a touchdown or a
    failure (:func:`_closed_loop`, whose arguments these are, without a step timeout).

    Returns:
        ``(code, certified, q, qd, stance, t, step_start, foot_x, landed, failure,
        margin)`` (:func:`_closed_loop`).
    """
    return _closed_loop(q, qd, stance, t, step_start, foot_x, row, half_width, n_ticks,
                        math.inf, deviation, sim_config, sim_ip, sim_fp, ip, fp, ii, ff,
                        active, active2, fi, ffi, active_f, u_des, W, tube)


# One compiled kernel: numba takes no record of arrays, so the loop's state comes one by one.
@njit(cache=True)
def _closed_loop(q, qd, stance, t, step_start, foot_x, row, half_width, n_ticks,
                 max_step_time, deviation, sim_config, sim_ip, sim_fp, ip, fp, ii, ff, active,
                 active2, fi, ffi, active_f, u_des, W, tube):
    """The backup's ticks, or the filter's on a held policy, on the hybrid simulator.

    Without a filter QP (``fi`` empty) each tick applies the backup's torque
    (:func:`control_tick`); with one, the filter QP's solution where it is OPTIMAL,
    else the backup's (:func:`filter_tick`). Stops at a touchdown, a failure, after
    ``n_ticks`` ticks, or once ``max_step_time`` has passed in the step.

    Args:
        q: the simulator's qpos, (7,).
        qd: its qvel, (7,).
        stance: its stance leg (int).
        t: its time, s.
        step_start: the time its step started, s.
        foot_x: world x of its stance foot, m.
        row: the step's packed stone profile (:meth:`PackedStones.step`).
        half_width: its window half width, m.
        n_ticks: the most ticks to run.
        max_step_time: time in the step after which no tick runs, s.
        deviation: ``u_des`` is a deviation from the backup's torque (else the torque).
        sim_config: the simulator's :attr:`HybridConfig.packed`.
        sim_ip: the simulated model's packed integers (:attr:`RabbitModel.packed`).
        sim_fp: its floats.
        ip: the backup's nominal model's packed integers.
        fp: its floats.
        ii: the backup controller's packed ints (:attr:`CompiledHZDController.packed`).
        ff: its packed floats.
        active: its QP's warm start.
        active2: its relaxed QP's warm start.
        fi: the filter QP's packed ints (:attr:`CompiledFilterQP.packed`; empty: none).
        ffi: its packed floats.
        active_f: its warm start.
        u_des: the held desired torque (or deviation), (4,), N m.
        W: the filter objective's weights, (4,).
        tube: ``(torque, level)`` (``TubeConfig.packed``) of the filter's tube rows.

    Returns:
        ``(code, certified, q, qd, stance, t, step_start, foot_x, landed, failure,
        margin)``: 0 or an error code < 0; whether every applied torque satisfied the
        rows without slack; the simulator's state after the ticks; whether the swing
        foot landed; the failure code (:func:`stepstone_gym.hybrid.tick`); the landing's
        window margin, m (NaN without a landing).
    """
    u_b = _vec(ii, ff, _F_OUT)[_O_U:_O_U + NU]
    filtered = fi.shape[0] > 0
    u_f = _vec(fi, ffi, _F_OUT)[_O_U:_O_U + NU] if filtered else u_b
    no_fi, no_ffi, no_active_f, no_u, no_W, no_tube = _no_filter()  # once, not every tick
    certified = True
    ticks = 0
    while ticks < n_ticks and t - step_start < max_step_time:
        ticks += 1
        w = window_kernel(row, half_width, t - step_start)
        if filtered:
            code_b, code_f = _tick(q, qd, stance, w[:6], ip, fp, ii, ff, active, active2, fi,
                                   ffi, active_f, u_des, deviation, W, tube)
        else:
            code_b, code_f = _tick(q, qd, stance, w[:6], ip, fp, ii, ff, active, active2,
                                   no_fi, no_ffi, no_active_f, no_u, False, no_W, no_tube)
        if code_b < 0 or code_f < -1:
            return (min(code_b, code_f), False, q, qd, stance, t, step_start, foot_x, False, 0,
                    math.nan)
        u = u_f if code_f == OPTIMAL else u_b
        certified &= code_f == OPTIMAL or code_b == OPTIMAL
        for i in range(NU):
            if not math.isfinite(u[i]):
                return BAD_TORQUE, False, q, qd, stance, t, step_start, foot_x, False, 0, math.nan
        start = step_start
        (code, _, q, qd, t, step_start, stance, foot_x, landed, _, _, _, _,
         step_length) = hybrid.tick(q, qd, u, stance, t, step_start, foot_x, sim_config,
                                    sim_ip, sim_fp)
        if code != hybrid.NO_FAILURE:  # fell (after the impact when landed), or failed
            return 0, certified, q, qd, stance, t, step_start, foot_x, landed, code, math.nan
        if landed:
            w = window_kernel(row, half_width, t - start)
            margin = min(step_length - w[0], w[1] - step_length)
            return 0, certified, q, qd, stance, t, step_start, foot_x, True, 0, margin
    return 0, certified, q, qd, stance, t, step_start, foot_x, False, 0, math.nan


# ----------------------------------------------------------------------------- front door
class CompiledHZDController(HZDController):
    """:class:`HZDController` whose :meth:`control` is one compiled call.

    Same arguments, settings and results (to the bit) as HZDController; the
    configurations it does not implement (:func:`unsupported`) raise
    :class:`UnsupportedConfigError`. :meth:`control_from` (a model query given) stays
    the Python path; both share the QP's warm starts.

    Args:
        config: controller settings (default :class:`HZDConfig`).
        gait: the periodic gait; default the packaged one.
        model: the controller's nominal model; default RABBIT without payload, with the
            config's contact model's settling rate.
        uncertainty: as for HZDController (its payload range sets delta_N).
    """

    def __init__(self, config: HZDConfig | None = None, gait: Gait | None = None,
                 model: RabbitModel | None = None,
                 uncertainty: RabbitUncertainty | None = None) -> None:
        reason = unsupported(config or HZDConfig())
        if reason is not None:
            raise UnsupportedConfigError(reason)
        super().__init__(config, gait, model, uncertainty)
        self.layout = self.qp.layout(self._H, self._f)
        self._ii, self._ff, self._out = _pack(self, self.layout)
        active, active2 = self.layout.warm_starts
        self._active = active
        self._active2 = active2 if active2 is not None else np.zeros(0, np.int8)

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(ii, ff, active, active2)``, the controller arguments of the kernels."""
        return self._ii, self._ff, self._active, self._active2

    def window_tuple(self, window: StoneWindow | None) -> tuple[float, ...]:
        """The kernels' window argument (zeros without the footstep rows).

        Raises:
            ValueError: the footstep rows need a window and ``window`` is None.
        """
        if not self.config.footstep:
            return _NO_WINDOW
        if window is None:
            raise ValueError("the footstep constraints need the stone window")
        return (window.l_min, window.l_max, window.l_min_dot, window.l_max_dot,
                window.l_min_ddot, window.l_max_ddot)

    def control(self, q: np.ndarray, qd: np.ndarray, stance: Leg,
                window: StoneWindow | None = None) -> CompiledOutput:
        """:meth:`HZDController.control` in one compiled call.

        Args:
            q: qpos, (7,) (the root x is irrelevant).
            qd: qvel, (7,).
            stance: the stance leg.
            window: the target stone's landing window now (needed with ``footstep``).

        Returns:
            The tick, with the fields of :class:`HZDOutput`.

        Raises:
            ValueError: the footstep rows are on and ``window`` is None.
            numpy.linalg.LinAlgError: LgLf_y is singular at the state (as the Python
                path, which is run again there for its exception).
            InvalidInputError: the tick's QP data is not finite (likewise).
        """
        q = np.array(q, dtype=float)
        qd = np.array(qd, dtype=float)
        w = self.window_tuple(window)
        ip, fp = self.model.packed
        start = time.perf_counter()
        status = control_tick(q, qd, int(stance), w, ip, fp, self._ii, self._ff, self._active,
                              self._active2)
        elapsed = time.perf_counter() - start
        if status < 0:
            self.raise_error(status, q, qd, stance, window)
        return self.output(q, qd, stance, window, elapsed)

    def output(self, q: np.ndarray, qd: np.ndarray, stance: Leg, window: StoneWindow | None,
               solve_time_s: float) -> CompiledOutput:
        """The last compiled tick's output (a copy), for the state it was run on."""
        return CompiledOutput(self, self._out.copy(), q, qd, int(stance), window, solve_time_s)

    def raise_error(self, code: int, q: np.ndarray, qd: np.ndarray, stance: Leg,
                    window: StoneWindow | None) -> None:
        """Raise the Python path's exception for a kernel's error code at a state.

        The Python path runs the tick again and raises its own, precise, exception.
        """
        if code == BAD_TORQUE:  # what HybridSimulator.step says
            u = self._out[_O_U:_O_U + NU]
            raise ValueError(f"u must be a finite array of shape (4,), got {u}")
        HZDController.control(self, q, qd, stance, window)
        raise RuntimeError(f"the compiled tick failed ({code}), the Python path did not")


def make_controller(config: HZDConfig | None = None, gait: Gait | None = None,
                    model: RabbitModel | None = None,
                    uncertainty: RabbitUncertainty | None = None,
                    compiled: bool = True) -> HZDController:
    """A :class:`CompiledHZDController` where ``compiled`` and supported, else Python's."""
    if compiled and unsupported(config or HZDConfig()) is None:
        return CompiledHZDController(config, gait, model, uncertainty)
    return HZDController(config, gait, model, uncertainty)


class CompiledOutput:
    """One compiled tick with the fields of :class:`HZDOutput`.

    The arrays are views of one copy of the tick's output; ``qp`` (a
    :class:`QPResult`) and ``tick`` (the rows, recomputed on the Python path) are built
    when first read, :meth:`typed` gives the HZDOutput itself.

    Attributes:
        solve_time_s: wall time of the compiled call (model query included), s.
    """

    __slots__ = ("_ctrl", "_out", "_q", "_qd", "_stance", "_window", "solve_time_s", "_qp",
                 "_tick")

    def __init__(self, ctrl: CompiledHZDController, out: np.ndarray, q: np.ndarray,
                 qd: np.ndarray, stance: int, window: StoneWindow | None,
                 solve_time_s: float) -> None:
        self._ctrl = ctrl
        self._out = out
        self._q, self._qd, self._stance, self._window = q, qd, stance, window
        self.solve_time_s = solve_time_s
        self._qp: QPResult | None = None
        self._tick: TickData | None = None

    @property
    def u(self) -> np.ndarray:
        """Torques in actuator order, (4,), N m (the saturated u* when the QP failed)."""
        return self._out[_O_U:_O_U + NU]

    @property
    def status(self) -> FilterStatus:
        """The QP's status (``qp.status`` without building the QPResult)."""
        return STATUSES[int(self._out[_O_STATUS])]

    @property
    def fallback(self) -> bool:
        """Whether the QP failed and the saturated u* was applied."""
        return self._out[_O_STATUS] == FAILED

    @property
    def y(self) -> np.ndarray:
        """Outputs, (4,), rad."""
        return self._out[_O_Y:_O_Y + NU]

    @property
    def y_dot(self) -> np.ndarray:
        """Output rates, (4,), rad/s."""
        return self._out[_O_Y_DOT:_O_Y_DOT + NU]

    @property
    def V(self) -> float:
        """CLF value (0 without a CLF)."""
        return float(self._out[_O_V])

    @property
    def s(self) -> float:
        """Gait phase."""
        return float(self._out[_O_S])

    @property
    def barriers(self) -> tuple[float, float, float, float] | None:
        """(h1, h2, B1, B2) when the footstep group is on, else None."""
        if not self._ctrl.config.footstep:
            return None
        return tuple(self._out[_O_BARRIERS:_O_BARRIERS + 4].tolist())

    @property
    def qp(self) -> QPResult:
        """The QP result (as :meth:`RobustCBFCLFQP.solve` returns it)."""
        if self._qp is None:
            self._qp = self._qp_result()
        return self._qp

    @property
    def tick(self) -> TickData:
        """The tick's QP data (recomputed on the Python path: the same kernels)."""
        if self._tick is None:
            ctrl = self._ctrl
            self._tick = ctrl.tick_data(*ctrl.query(self._q, self._qd, Leg(self._stance)),
                                        self._q, self._qd, self._window, self.s)
        return self._tick

    def typed(self) -> HZDOutput:
        """The tick as an :class:`HZDOutput`."""
        return HZDOutput(u=self.u, qp=self.qp, y=self.y, y_dot=self.y_dot, V=self.V,
                         s=self.s, fallback=self.fallback, barriers=self.barriers,
                         tick=self.tick)

    def _qp_result(self) -> QPResult:
        return qp_result(self._out, self._ctrl.layout, self.solve_time_s)


def qp_result(out: np.ndarray, layout: QPLayout, solve_time_s: float) -> QPResult:
    """A compiled QP's output slot as :meth:`RobustCBFCLFQP.solve` returns it.

    Args:
        out: a copy of the output slot (``_F_OUT``) of the QP's packed floats.
        layout: the QP's layout (its groups' and margins' rows).
        solve_time_s: the wall time to report, s.
    """
    n_group = sum(g.r1 - g.r0 for g in layout.groups)
    values = out[_O_SLACKS + n_group:]
    slacks = {g.name: out[_O_SLACKS + g.r0:_O_SLACKS + g.r1] for g in layout.groups}
    margins = {g.name: values[g.r0:g.r1] for g in layout.groups}
    if layout.clf is not None:
        margins["clf"] = values[layout.clf.r0:layout.clf.r1]
    margins["input"] = values[layout.n_margin_rows:]
    return QPResult(
        mu=out[_O_MU:_O_MU + NU], u=out[_O_QP_U:_O_QP_U + NU],
        delta=float(out[_O_DELTA]), status=STATUSES[int(out[_O_STATUS])], slacks=slacks,
        margins=margins, solve_time_s=solve_time_s, backend_time_s=math.nan,
        iterations=int(out[_O_ITERATIONS]), backend="activeset",
        qp_status=QP_STATUSES[int(out[_O_QP_STATUS])])


class CompiledFilterQP:
    """The invariant safety filter's QP on the compiled path (:func:`filter_tick`).

    Packs the filter's QP core (its layout and its warm start, shared with the Python
    path) once; :meth:`tick` runs the backup controller's tick and this QP in one call.
    The constants its rows read (ECBF poles and radii, contact rows, torque bounds,
    payload set) are the controller's settings, the same for every gait of a library.

    Args:
        qp: the filter's QP core: the backup's groups plus ``tube``, certified bounds,
            ``infeasible_policy="fail"`` (the filter falls back to the backup instead).
        ctrl: a compiled controller with the filter's settings.

    Raises:
        UnsupportedConfigError: ``qp`` relaxes, has no tube group, or ``ctrl`` is not
            certified.
    """

    def __init__(self, qp: RobustCBFCLFQP, ctrl: CompiledHZDController) -> None:
        layout = qp.layout(np.eye(NU), np.zeros(NU))  # the objective is written per tick
        if layout.relaxed is not None or "tube" not in {g.name for g in layout.groups}:
            raise UnsupportedConfigError("the compiled filter QP has the tube rows and does "
                                         "not relax (infeasible_policy='fail')")
        if not ctrl.certified:
            raise UnsupportedConfigError("the compiled filter QP has the certified bounds")
        self.layout = layout
        self._qp = qp
        self._ii, self._ff, self._out = _pack(ctrl, layout)
        self._active = layout.warm_starts[0]

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(fi, ffi, active_f)``, the filter QP's arguments of the kernels."""
        return self._ii, self._ff, self._active

    def cold_start(self) -> None:
        """Forget the QP's warm start (:meth:`RobustCBFCLFQP.cold_start`)."""
        self._qp.cold_start()

    def tick(self, ctrl: CompiledHZDController, q: np.ndarray, qd: np.ndarray, stance: int,
             window: tuple[float, ...], u_des: np.ndarray, W: np.ndarray,
             tube: np.ndarray, deviation: bool = False) -> tuple[int, int, float]:
        """The backup's tick and this QP (:func:`filter_tick`).

        Args:
            ctrl: the backup controller of the step (one of the library's).
            q: qpos, (7,), float64.
            qd: qvel, (7,), float64.
            stance: the stance leg's int.
            window: :meth:`CompiledHZDController.window_tuple` of the target window.
            u_des: desired torque, (4,), N m (with ``deviation``: from the backup's).
            W: objective weights, (4,).
            tube: ``(torque, level)`` (``TubeConfig.packed``), (2,).
            deviation: ``u_des`` is a deviation from the backup's torque of the tick.

        Returns:
            ``(backup code, filter code, wall time s)`` as :func:`filter_tick`; the
            outputs are read with :meth:`CompiledHZDController.output` and
            :meth:`result`.
        """
        ip, fp = ctrl.model.packed
        ii, ff, active, active2 = ctrl.packed
        start = time.perf_counter()
        code_b, code_f = filter_tick(q, qd, stance, window, ip, fp, ii, ff, active, active2,
                                     self._ii, self._ff, self._active, u_des, deviation, W,
                                     tube)
        return code_b, code_f, time.perf_counter() - start

    def result(self, solve_time_s: float) -> QPResult:
        """The filter QP's last result (after a :meth:`tick` whose filter code is >= 0)."""
        return qp_result(self._out.copy(), self.layout, solve_time_s)
