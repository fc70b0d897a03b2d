"""RABBIT's rigid-body model from the MJCF, through MuJoCo's own algorithms.

Everything here is computed from ``assets/rabbit.xml`` with MuJoCo's functions
(``mj_fwdPosition``/``mj_fwdVelocity`` for the mass matrix factor and the bias
forces, ``mj_fullM``, ``mj_solveM``, ``mj_jacSite``, ``mj_jacDot``): no hand-derived
symbolic equations. The same class, instantiated with a payload, is the "true" robot;
with the default zero payload it is a controller's nominal model.

Stance phase (one foot pinned). With the floating-base coordinates q (7,), the
equations of motion are ``M qdd + bias = B u + J_st' lam`` with the pinned-foot
condition ``J_st qdd + Jdot_st qd = 0``. Eliminating ``lam`` gives the affine forms

* ``qdd = a + b u``                              (a: (7,), b: (7, 4))
* ``lam = (F, N) = c + d u``                     (c: (2,), d: (2, 4)), the force of the
  ground on the stance foot: F tangential (+x), N normal (+z), in N.
* swing foot relative to the stance foot, ``p = (l_f, h_f)`` (m), ``p_dot`` (m/s) and
  ``p_ddot = e + E u`` (e: (2,), E: (2, 4)), in m/s^2.

Impact (Westervelt et al.): rigid, plastic, instantaneous; the swing foot sticks with
an impulse ``Lambda`` and the old stance foot leaves the ground. The state is kept in
leg-fixed coordinates, so "relabeling" is the stance flag flipping; the stance-ordered
views (outputs, Westervelt coordinates) follow the flag.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from stepstone_gym import robot
from stepstone_gym.robot import Leg

GRAVITY = 9.81  # m/s^2, as in the MJCF
ROTOR_INERTIA = 50.0**2 * 3.32e-4  # kg m^2, reflected through the harmonic drive


class StanceDynamics(NamedTuple):
    """The stance-constrained dynamics of one state, all affine in the torque u (4,).

    A NamedTuple: built every control tick, where a frozen dataclass costs 4x more.

    Attributes:
        stance: the stance leg.
        M: mass matrix, (7, 7), kg / kg m^2.
        bias: Coriolis, centrifugal and gravity forces, (7,).
        B: actuation map, (7, 4).
        a, b: ``qdd = a + b @ u``, (7,), (7, 4).
        c, d: stance contact force ``(F, N) = c + d @ u``, (2,), (2, 4), N.
        p_sw: swing foot position relative to the stance foot ``(l_f, h_f)``, (2,), m.
        v_sw: its velocity, (2,), m/s.
        e, E: its acceleration ``p_ddot = e + E @ u``, (2,), (2, 4), m/s^2.

    """

    stance: Leg
    M: np.ndarray
    bias: np.ndarray
    B: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    p_sw: np.ndarray
    v_sw: np.ndarray
    e: np.ndarray
    E: np.ndarray


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of the plastic impact of the swing foot.

    Attributes:
        qd_plus: post-impact velocity, (7,).
        impulse: impulse of the ground on the new stance foot (tangential, normal),
            (2,), N s.
        lifting_velocity: vertical velocity of the old stance foot after impact, m/s
            (must be > 0 for a valid single-support transition).

    """

    qd_plus: np.ndarray
    impulse: np.ndarray
    lifting_velocity: float


class RabbitModel:
    """RABBIT's rigid-body model, built from the MJCF, with an optional torso payload.

    Args:
        payload_mass: point mass welded to the torso, kg (>= 0).
        payload_pos: its position in the torso frame (x, z), m; default the torso's
            centre of mass (0.24 m above the hip).
        rotor_inertia: add the reflected rotor inertia (0.83 kg m^2) to each actuated
            joint as armature.
        xml_path: MJCF file, default the packaged ``rabbit.xml``.

    """

    def __init__(
        self,
        payload_mass: float = 0.0,
        payload_pos: Sequence[float] = (0.0, robot.TORSO_COM_HEIGHT),
        rotor_inertia: bool = False,
        xml_path: str | None = None,
    ) -> None:
        self.mj_model = mujoco.MjModel.from_xml_path(xml_path or robot.XML_PATH)
        self.rotor_inertia = bool(rotor_inertia)
        self.set_payload(payload_mass, payload_pos)
        # The model layer evaluates rigid-body terms only: no contacts, no constraints.
        self.mj_model.opt.disableflags |= (
            mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        )
        self.mj_data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        self._foot_site = tuple(
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in robot.FOOT_SITE
        )
        self._tibia_body = tuple(
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in robot.TIBIA_BODY
        )
        self.B = np.zeros((robot.NQ, robot.NU))
        for i in range(m.nu):
            self.B[m.jnt_dofadr[m.actuator_trnid[i, 0]], i] = m.actuator_gear[i, 0]
        # Views into MjData resolved once: attribute access builds a new view per call.
        self._qpos, self._qvel = self.mj_data.qpos, self.mj_data.qvel
        self._site_xpos, self._qfrc_bias = self.mj_data.site_xpos, self.mj_data.qfrc_bias
        self._jacp = np.zeros((3, robot.NQ))
        self._jacdot = np.zeros((3, robot.NQ))
        self._M = np.zeros((robot.NQ, robot.NQ))
        self._rhs = np.zeros((2 + robot.NU + 1, robot.NQ))
        self._sol = np.zeros_like(self._rhs)
        self._rhs3 = np.zeros((3, robot.NQ))
        self._sol3 = np.zeros_like(self._rhs3)

    def set_payload(
        self, mass: float, pos: Sequence[float] = (0.0, robot.TORSO_COM_HEIGHT)
    ) -> None:
        """Change the payload in place (no MJCF re-parse: 1.7 ms saved per change).

        Args:
            mass: payload mass, kg (>= 0).
            pos: its position in the torso frame (x, z), m.
        """
        mass = float(mass)
        if not np.isfinite(mass) or mass < 0.0:
            raise ValueError(f"payload_mass must be finite and >= 0 kg, got {mass}")
        p = np.asarray(pos, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"payload_pos must be two finite numbers (x, z) in m, got {p}")
        apply_robot_options(self.mj_model, mass, p, self.rotor_inertia)
        self.payload_mass, self.payload_pos = mass, p
        self.mass = float(np.sum(self.mj_model.body_mass))

    # ------------------------------------------------------------------ queries
    def _set_state(self, q: np.ndarray, qd: np.ndarray | None) -> None:
        d = self.mj_data
        self._qpos[:] = q
        self._qvel[:] = 0.0 if qd is None else qd
        mujoco.mj_fwdPosition(self.mj_model, d)
        if qd is not None:
            mujoco.mj_fwdVelocity(self.mj_model, d)

    def _foot_jacobians(self, leg: Leg, with_dot: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Planar (x, z) Jacobian of a foot, (2, 7), and d/dt(J) qd, (2,)."""
        m, d = self.mj_model, self.mj_data
        mujoco.mj_jacSite(m, d, self._jacp, None, self._foot_site[leg])
        J = self._jacp[::2].copy()  # rows x and z
        if not with_dot:
            return J, None
        mujoco.mj_jacDot(
            m, d, self._jacdot, None, self._site_xpos[self._foot_site[leg]], self._tibia_body[leg]
        )
        return J, self._jacdot[::2] @ self._qvel

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        """World (x, z) of the left and right foot points, (2, 2), m."""
        self._set_state(q, None)
        return self.mj_data.site_xpos[list(self._foot_site)][:, [0, 2]].copy()

    def stance_dynamics(self, q: np.ndarray, qd: np.ndarray, stance: Leg) -> StanceDynamics:
        """Affine stance dynamics, contact force and swing-foot motion at (q, qd).

        Args:
            q: qpos, (7,), m and rad.
            qd: qvel, (7,), m/s and rad/s.
            stance: the pinned leg.

        Returns:
            The affine forms at this state.
        """
        self._set_state(q, qd)
        m, d = self.mj_model, self.mj_data
        J_st, Jd_st_qd = self._foot_jacobians(stance, True)
        J_sw, Jd_sw_qd = self._foot_jacobians(stance.other, True)
        mujoco.mj_fullM(m, d, self._M)
        bias = self._qfrc_bias.copy()
        rhs = self._rhs
        rhs[:2] = J_st
        rhs[2 : 2 + robot.NU] = self.B.T
        rhs[-1] = bias
        mujoco.mj_solveM(m, d, self._sol, rhs)
        Minv_Jt = self._sol[:2].T  # (7, 2)
        Minv_B = self._sol[2 : 2 + robot.NU].T  # (7, 4)
        Minv_bias = self._sol[-1]
        Lam = _inv2(J_st @ Minv_Jt)  # (2, 2) operational-space inertia
        c = Lam @ (J_st @ Minv_bias - Jd_st_qd)
        dmat = -Lam @ (J_st @ Minv_B)
        a = Minv_Jt @ c - Minv_bias
        b = Minv_B + Minv_Jt @ dmat
        xpos = self._site_xpos
        p_sw = (xpos[self._foot_site[stance.other]] - xpos[self._foot_site[stance]])[::2]
        J_rel = J_sw - J_st
        v_sw = J_rel @ self._qvel
        e = J_rel @ a + (Jd_sw_qd - Jd_st_qd)
        E = J_rel @ b
        return StanceDynamics(
            stance=stance, M=self._M.copy(), bias=bias, B=self.B, a=a, b=b, c=c, d=dmat,
            p_sw=p_sw, v_sw=v_sw, e=e, E=E,
        )

    def acceleration(
        self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, stance: Leg
    ) -> tuple[np.ndarray, np.ndarray]:
        """Stance-constrained acceleration and contact force for a given torque.

        The lean path of :meth:`stance_dynamics` for integrators: only the stance
        foot's Jacobian and one combined right-hand side.

        Args:
            q: qpos, (7,).
            qd: qvel, (7,).
            u: actuator torques, (4,), N m.
            stance: the pinned leg.

        Returns:
            qdd (7,) and the contact force (F, N) (2,), N.
        """
        self._set_state(q, qd)
        m, d = self.mj_model, self.mj_data
        J, Jd_qd = self._foot_jacobians(stance, True)
        rhs = self._rhs3
        rhs[:2] = J
        rhs[2] = self.B @ u - self._qfrc_bias
        mujoco.mj_solveM(m, d, self._sol3, rhs)
        Minv_Jt = self._sol3[:2].T
        lam = _inv2(J @ Minv_Jt) @ (-Jd_qd - J @ self._sol3[2])
        return self._sol3[2] + Minv_Jt @ lam, lam

    def swing_foot(self, q: np.ndarray, qd: np.ndarray, stance: Leg):
        """Swing foot position and velocity relative to the stance foot, (2,), (2,)."""
        self._set_state(q, None)
        fp = self.mj_data.site_xpos
        p = fp[self._foot_site[stance.other], [0, 2]] - fp[self._foot_site[stance], [0, 2]]
        J_st, _ = self._foot_jacobians(stance, False)
        J_sw, _ = self._foot_jacobians(stance.other, False)
        return p, (J_sw - J_st) @ np.asarray(qd, dtype=float)

    def impact(self, q: np.ndarray, qd_minus: np.ndarray, new_stance: Leg) -> ImpactResult:
        """Rigid plastic impact of ``new_stance``'s foot (the swing foot before impact).

        Solves ``M (qd+ - qd-) = J' Lambda``, ``J qd+ = 0`` for the foot's Jacobian J.

        Args:
            q: configuration at impact, (7,).
            qd_minus: pre-impact velocity, (7,).
            new_stance: the leg whose foot strikes the ground.

        """
        self._set_state(q, None)
        m, d = self.mj_model, self.mj_data
        J, _ = self._foot_jacobians(new_stance, False)
        sol = np.zeros((2, robot.NQ))
        mujoco.mj_solveM(m, d, sol, np.ascontiguousarray(J))
        Minv_Jt = sol.T
        qd_minus = np.asarray(qd_minus, dtype=float)
        impulse = -np.linalg.solve(J @ Minv_Jt, J @ qd_minus)
        qd_plus = qd_minus + Minv_Jt @ impulse
        J_old, _ = self._foot_jacobians(new_stance.other, False)
        return ImpactResult(qd_plus=qd_plus, impulse=impulse,
                            lifting_velocity=float((J_old @ qd_plus)[1]))

    def pin(self, q: np.ndarray, qd: np.ndarray, stance: Leg, foot_xz: Sequence[float]):
        """Project a state onto the stance manifold: stance foot at ``foot_xz``, at rest.

        The angles and angular rates are kept; the root position and velocity are
        recomputed. Returns (q, qd), (7,) each.
        """
        q = np.array(q, dtype=float)
        qd = np.array(qd, dtype=float)
        q[[robot.ROOT_X, robot.ROOT_Z]] = 0.0
        self._set_state(q, None)
        foot = self.mj_data.site_xpos[self._foot_site[stance], [0, 2]]
        q[[robot.ROOT_X, robot.ROOT_Z]] = np.asarray(foot_xz, dtype=float) - foot
        J, _ = self._foot_jacobians(stance, False)
        # The root Jacobian block is the identity for the slide joints.
        qd[[robot.ROOT_X, robot.ROOT_Z]] = -J[:, 2:] @ qd[2:]
        return q, qd

    def energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """Total mechanical energy (kinetic + gravitational), J."""
        self._set_state(q, qd)
        mujoco.mj_fullM(self.mj_model, self.mj_data, self._M)
        qd = np.asarray(qd, dtype=float)
        z_com = self.mj_data.subtree_com[0, 2]
        return float(0.5 * qd @ self._M @ qd + self.mass * GRAVITY * z_com)

    def angular_momentum_about(self, q: np.ndarray, qd: np.ndarray, point_xz) -> float:
        """Angular momentum about the y axis through a world point, kg m^2/s."""
        self._set_state(q, qd)
        m, d = self.mj_model, self.mj_data
        mujoco.mj_subtreeVel(m, d)
        # subtree_angmom is about the whole body's COM; add the COM's orbital term.
        com = d.subtree_com[0]
        L_com = d.subtree_angmom[0, 1]
        v_com = d.subtree_linvel[0]
        r = com - np.array([point_xz[0], 0.0, point_xz[1]])
        return float(L_com + self.mass * (r[2] * v_com[0] - r[0] * v_com[2]))


def _inv2(A: np.ndarray) -> np.ndarray:
    """Inverse of a 2 x 2 matrix (closed form; numpy's general inverse is 10x slower)."""
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = a * d - b * c
    return np.array([[d, -b], [-c, a]]) / det


def apply_robot_options(
    mj_model: mujoco.MjModel, payload_mass: float, payload_pos: np.ndarray, rotor_inertia: bool
) -> None:
    """Write the run-time options (payload, rotor inertia) into a compiled model."""
    pid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
    mj_model.body_mass[pid] = payload_mass
    mj_model.body_pos[pid] = (payload_pos[0], 0.0, payload_pos[1])
    if rotor_inertia:
        for leg in Leg:
            for idx in (robot.HIP_QPOS[leg], robot.KNEE_QPOS[leg]):
                mj_model.dof_armature[idx] = ROTOR_INERTIA
