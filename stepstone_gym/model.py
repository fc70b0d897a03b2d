"""RABBIT's rigid-body model from the MJCF.

Everything here is computed from ``assets/rabbit.xml`` as MuJoCo compiles it: the
per-tick terms (mass matrix, bias forces, foot Jacobians and ``Jdot qd``) by the
compiled planar recursion of :mod:`stepstone_gym.planar` over the compiled model's
arrays, which the tests check against MuJoCo's ``mj_fullM``, ``qfrc_bias``,
``mj_jacSite`` and ``mj_jacDot``; energy and momentum by MuJoCo itself. No
hand-derived symbolic equations. The same class, instantiated with a payload, is the
"true" robot; with the default zero payload it is a controller's nominal model.

Stance phase (one foot pinned). With the floating-base coordinates q (7,), the
equations of motion are ``M qdd + bias = B u + J_st' lam`` with the pinned-foot
condition ``J_st qdd + Jdot_st qd = 0``. Eliminating ``lam`` gives the affine forms

* ``qdd = a + b u``                              (a: (7,), b: (7, 4))
* ``lam = (F, N) = c + d u``                     (c: (2,), d: (2, 4)), the force of the
  ground on the stance foot: F tangential (+x), N normal (+z), in N.
* swing foot relative to the stance foot, ``p = (l_f, h_f)`` (m), ``p_dot`` (m/s) and
  ``p_ddot = e + E u`` (e: (2,), E: (2, 4)), in m/s^2.

Unknown payload (:class:`PayloadResponse`): a point mass m >= 0 added at the payload
point P changes these forms exactly through the force ``F_p(u) = -V Phi(m) z(u)`` it
exerts on the robot, with ``z(u)`` affine in u and ``Phi(m) = diag(m / (1 + m s_i))``
(derivation: :func:`stepstone_gym.planar.payload_response`).

Impact (Westervelt et al.): rigid, plastic, instantaneous; the swing foot sticks with
an impulse ``Lambda`` and the old stance foot leaves the ground. The state is kept in
leg-fixed coordinates, so "relabeling" is the stance flag flipping; the stance-ordered
views (outputs, Westervelt coordinates) follow the flag.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from stepstone_gym import planar, robot
from stepstone_gym.robot import Leg

GRAVITY = 9.81  # m/s^2, as in the MJCF
ROTOR_INERTIA = 50.0**2 * 3.32e-4  # kg m^2, reflected through the harmonic drive
_ZERO_QD = np.zeros(robot.NQ)
PAYLOAD_SITE = 2  # the kernels' site number of the payload point (after the two feet)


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


class PayloadResponse(NamedTuple):
    """How the stance dynamics of one state respond to a point mass added at P.

    P is the payload point (the payload body's centre of mass, welded to the torso);
    "nominal" is the model's own dynamics, whatever payload it already carries, and m
    (kg) the mass added at P. With ``z(u) = V' (p_ddot_nom(u) + g_tilde)`` and
    ``Phi(m) = diag(phi_i(m))``, ``phi_i(m) = m / (1 + m s_i)`` (:meth:`phi`), the mass
    pushes on the robot at P with ``F_p(u) = -V Phi(m) z(u)`` (N, :meth:`force`), and
    exactly, for every m >= 0 (derivation: :func:`stepstone_gym.planar.payload_response`):

    * ``qdd = a + b u + R_qdd F_p(u)``;
    * ``(F, N) = c + d u + Gamma F_p(u)``;
    * swing foot ``p_ddot = e + E u + R_sw F_p(u)``

    with the nominal a, ..., E of :class:`StanceDynamics` (:func:`added_mass_dynamics`).

    Attributes:
        stance: the stance leg.
        p: P's world position (x, z), (2,), m.
        Jp: its Jacobian, (2, 7), m per m or rad.
        jdp: its ``Jdot qd``, (2,), m/s^2.
        pdd0, Pdd: its nominal acceleration ``p_ddot_nom = pdd0 + Pdd @ u``, (2,),
            m/s^2, and (2, 4), m/s^2 per N m.
        g_tilde: ``(0, 9.81)``, minus the gravitational acceleration, (2,), m/s^2.
        s: eigenvalues of ``S = Jp N Jp'``, descending, (2,), 1/kg (N: the
            constrained inverse inertia, (7, 7)); positive unless the stance leg is
            straight with P on its line.
        V: orthonormal eigenvectors of S as columns, (2, 2).
        R_qdd: ``N Jp'``, the acceleration per unit force at P, (7, 2), m/s^2 or
            rad/s^2 per N.
        Gamma: ``-(J M^-1 J')^-1 J M^-1 Jp'``, the contact force per unit force at P,
            (2, 2), N per N.
        R_sw: ``J_rel N Jp'``, the swing foot's acceleration per unit force at P,
            (2, 2), m/s^2 per N.

    """

    stance: Leg
    p: np.ndarray
    Jp: np.ndarray
    jdp: np.ndarray
    pdd0: np.ndarray
    Pdd: np.ndarray
    g_tilde: np.ndarray
    s: np.ndarray
    V: np.ndarray
    R_qdd: np.ndarray
    Gamma: np.ndarray
    R_sw: np.ndarray

    def phi(self, mass: float) -> np.ndarray:
        """``phi_i(m) = m / (1 + m s_i)``, (2,), kg, increasing in m; ``1 / s_i`` at inf.

        Args:
            mass: added mass m >= 0, kg (inf: the limit of an arbitrarily heavy load).
        """
        mass = float(mass)
        if not mass >= 0.0:
            raise ValueError(f"the added mass must be >= 0 kg, got {mass}")
        return payload_phi(mass, self.s)

    def phi_bounds(self, m_lo: float, m_hi: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of Phi over added masses in [m_lo, m_hi], kg.

        Each ``phi_i`` increases with m (``dphi_i/dm = 1 / (1 + m s_i)^2 > 0``), so
        ``phi_lo <= phi(m) <= phi_hi`` entrywise for every m in the interval.

        Args:
            m_lo: smallest added mass, kg (>= 0).
            m_hi: largest, kg (>= m_lo; inf allowed).

        Returns:
            phi_lo, phi_hi, (2,) each, kg.
        """
        if not float(m_lo) <= float(m_hi):
            raise ValueError(f"need m_lo <= m_hi, got [{m_lo}, {m_hi}] kg")
        return self.phi(m_lo), self.phi(m_hi)

    def z(self) -> tuple[np.ndarray, np.ndarray]:
        """``z(u) = V' (p_ddot_nom(u) + g_tilde) = z0 + Z @ u``: z0 (2,), Z (2, 4), m/s^2."""
        return self.V.T @ (self.pdd0 + self.g_tilde), self.V.T @ self.Pdd

    def force(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The load's force on the robot at P, ``F_p(u) = -V diag(phi) z(u) = f0 + Fu @ u``.

        Args:
            phi: ``phi_i``, (2,), kg (:meth:`phi` of the added mass).

        Returns:
            f0 (2,), N, and Fu (2, 4), N per N m.
        """
        z0, Z = self.z()
        VPhi = self.V * np.asarray(phi, dtype=float)  # V diag(phi)
        return -VPhi @ z0, -VPhi @ Z


@njit(cache=True)
def payload_phi(mass, s):
    """``phi_i(m) = m / (1 + m s_i)`` (2,), kg, for a mass m >= 0 (inf: ``1 / s_i``).

    The kernel of :meth:`PayloadResponse.phi` (which validates m), callable from numba.

    Args:
        mass: added mass m, kg.
        s: the eigenvalues ``s_i`` of :class:`PayloadResponse`, (2,), 1/kg.
    """
    if math.isinf(mass):
        return 1.0 / s
    return mass / (1.0 + mass * s)


def added_mass_dynamics(
    sd: StanceDynamics, response: PayloadResponse, mass: float
) -> StanceDynamics:
    """The exact stance dynamics with ``mass`` added at P, from the nominal ones.

    M and bias gain the point mass's ``m Jp' Jp`` and ``m Jp' (jdp + g_tilde)``; the
    affine forms gain the response to ``F_p(u)`` (see :class:`PayloadResponse`). The
    kinematics (p_sw, v_sw) do not change.

    Args:
        sd: the nominal dynamics at a state.
        response: the payload response at the same state.
        mass: added mass, kg (finite, >= 0).

    Returns:
        The dynamics of the model with ``mass`` more at P.
    """
    if sd.stance != response.stance:
        raise ValueError("sd and response are for different stance legs")
    mass = float(mass)
    if not np.isfinite(mass):
        raise ValueError(f"the added mass must be finite, got {mass}")
    f0, Fu = response.force(response.phi(mass))
    Jp = response.Jp
    return sd._replace(
        M=sd.M + mass * Jp.T @ Jp,
        bias=sd.bias + mass * Jp.T @ (response.jdp + response.g_tilde),
        a=sd.a + response.R_qdd @ f0, b=sd.b + response.R_qdd @ Fu,
        c=sd.c + response.Gamma @ f0, d=sd.d + response.Gamma @ Fu,
        e=sd.e + response.R_sw @ f0, E=sd.E + response.R_sw @ Fu,
    )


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
        contact_rate: the stance contact's settling rate kappa, 1/s, of
            :meth:`stance_dynamics` and :meth:`stance_and_payload`: 0 (the default, the
            rigid model) pins the stance foot; kappa > 0 lets a foot that is still
            moving vertically settle as ``p_z'' = -kappa p_z'`` (a soft contact's slow
            mode, :func:`stepstone_gym.envs.world.contact_time_constant`). A foot at
            rest reads the same dynamics either way; :meth:`acceleration`, the flows and
            the impact are the rigid model's whatever kappa.

    """

    def __init__(
        self,
        payload_mass: float = 0.0,
        payload_pos: Sequence[float] = (0.0, robot.TORSO_COM_HEIGHT),
        rotor_inertia: bool = False,
        xml_path: str | None = None,
        contact_rate: float = 0.0,
    ) -> None:
        contact_rate = float(contact_rate)
        if not (np.isfinite(contact_rate) and contact_rate >= 0.0):
            raise ValueError(f"contact_rate must be finite and >= 0 1/s, got {contact_rate}")
        self.contact_rate = contact_rate
        self.mj_model = mujoco.MjModel.from_xml_path(xml_path or robot.XML_PATH)
        m = self.mj_model
        # The model layer evaluates rigid-body terms only: no contacts, no constraints.
        m.opt.disableflags |= (
            mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        )
        self.mj_data = mujoco.MjData(m)
        foot_site = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in robot.FOOT_SITE]
        payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
        # The kernels' sites, as body (without the world) and position in the body
        # frame: the feet (Leg order), then the payload's centre of mass. That one is
        # addressed in the payload body, whose position set_payload moves, so the
        # packed site follows every payload change with the body positions.
        feet = tuple((int(m.site_bodyid[s]) - 1, m.site_pos[s, [0, 2]].copy())
                     for s in foot_site)
        self._payload_body = payload - 1  # the kernels' body index (no world body)
        self._sites = (*feet, (self._payload_body, m.body_ipos[payload, [0, 2]].copy()))
        self.B = np.zeros((robot.NQ, robot.NU))
        for i in range(m.nu):
            self.B[m.jnt_dofadr[m.actuator_trnid[i, 0]], i] = m.actuator_gear[i, 0]
        self.B.setflags(write=False)
        self.rotor_inertia = bool(rotor_inertia)
        self._tree: planar.PlanarTree | None = None
        self._payload_slots: tuple[int, int] | None = None  # payload_floats' indices
        self.set_payload(payload_mass, payload_pos)
        self._M = np.zeros((robot.NQ, robot.NQ))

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
        if self._tree is None:
            self.reload_parameters()
        else:  # the structure is unchanged: re-read the numbers only (env resets)
            self._load(self._tree.refresh(self.mj_model))

    def reload_parameters(self) -> None:
        """Re-read ``mj_model`` after its arrays were changed in place.

        The compiled kernels work on a copy of the model's parameters (masses, inertias,
        geometry); :meth:`set_payload` refreshes it itself.
        """
        self._load(planar.PlanarTree.from_mujoco(self.mj_model))

    def _load(self, tree: planar.PlanarTree) -> None:
        self._tree = tree
        self.mass = float(np.sum(self.mj_model.body_mass))
        self._ip, self._fp = tree.pack(self.B, self._sites, self.contact_rate)
        self._g_tilde = np.array((0.0, -tree.gravity))
        self._g_tilde.setflags(write=False)

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """The compiled kernels' model arrays (ip, fp) of :meth:`planar.PlanarTree.pack`.

        The float array carries the payload; :meth:`set_payload` replaces it (not
        changed in place): read them per use. Other payloads: :meth:`payload_floats`.
        """
        return self._ip, self._fp

    @property
    def g_tilde(self) -> np.ndarray:
        """``(0, -gravity)``, minus the gravitational acceleration, (2,), m/s^2."""
        return self._g_tilde

    def payload_floats(self, masses: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """The packed float arrays of this model with other payloads, one row each.

        Row k is bit for bit the array that :meth:`set_payload` ``(masses[k],
        positions[k])`` would pack (only the payload body's mass and position differ),
        for a batch of robots without re-reading the MuJoCo model per robot.

        Args:
            masses: payload masses, (n,), kg (finite, >= 0).
            positions: their positions in the torso frame (x, z), (n, 2), m.

        Returns:
            (n, len(fp)) floats, rows for the kernels' ``fp`` argument.
        """
        masses = np.asarray(masses, dtype=float)
        positions = np.asarray(positions, dtype=float)
        n = masses.shape[0]
        if masses.shape != (n,) or positions.shape != (n, 2):
            raise ValueError(f"need masses (n,) and positions (n, 2), got {masses.shape} and "
                             f"{positions.shape}")
        if not (np.all(np.isfinite(masses)) and np.all(masses >= 0.0)
                and np.all(np.isfinite(positions))):
            raise ValueError("payload masses must be finite and >= 0 kg, positions finite")
        if self._payload_slots is None:  # the structure never changes: found once
            slices = self._tree.float_slices(self.B, self._sites)
            self._payload_slots = (slices["mass"].start + self._payload_body,
                                   slices["body_pos"].start + 2 * self._payload_body)
        mass, pos = self._payload_slots
        out = np.tile(self._fp, (n, 1))
        out[:, mass] = masses
        out[:, pos:pos + 2] = positions
        return out

    # ------------------------------------------------------------------ queries
    def _set_state(self, q: np.ndarray, qd: np.ndarray | None) -> None:
        """Load a state into ``mj_data`` (for the MuJoCo-evaluated quantities)."""
        d = self.mj_data
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qd is None else qd
        mujoco.mj_fwdPosition(self.mj_model, d)
        if qd is not None:
            mujoco.mj_fwdVelocity(self.mj_model, d)

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        """World (x, z) of the left and right foot points, (2, 2), m."""
        return planar.sites(np.asarray(q, dtype=float), _ZERO_QD, self._ip, self._fp)[0][:2]

    def stance_dynamics(self, q: np.ndarray, qd: np.ndarray, stance: Leg) -> StanceDynamics:
        """Affine stance dynamics, contact force and swing-foot motion at (q, qd).

        Args:
            q: qpos, (7,), m and rad.
            qd: qvel, (7,), m/s and rad/s.
            stance: the pinned leg.

        Returns:
            The affine forms at this state.
        """
        M, bias, a, b, c, d, p_sw, v_sw, e, E = planar.stance_dynamics(
            np.asarray(q, dtype=float), np.asarray(qd, dtype=float), int(stance),
            1 - int(stance), self._ip, self._fp)
        return StanceDynamics(stance=stance, M=M, bias=bias, B=self.B, a=a, b=b, c=c, d=d,
                              p_sw=p_sw, v_sw=v_sw, e=e, E=E)

    def stance_and_payload(
        self, q: np.ndarray, qd: np.ndarray, stance: Leg
    ) -> tuple[StanceDynamics, PayloadResponse]:
        """:meth:`stance_dynamics` and :meth:`payload_response` in one compiled call.

        Args:
            q: qpos, (7,), m and rad.
            qd: qvel, (7,), m/s and rad/s.
            stance: the pinned leg.

        Returns:
            The nominal affine forms and their response to a mass added at P.
        """
        (M, bias, a, b, c, d, p_sw, v_sw, e, E, p, Jp, jdp, pdd0, Pdd, s, V, R_qdd, Gamma,
         R_sw) = planar.payload_response(
            np.asarray(q, dtype=float), np.asarray(qd, dtype=float), int(stance),
            1 - int(stance), PAYLOAD_SITE, self._ip, self._fp)
        return (StanceDynamics(stance=stance, M=M, bias=bias, B=self.B, a=a, b=b, c=c, d=d,
                               p_sw=p_sw, v_sw=v_sw, e=e, E=E),
                PayloadResponse(stance=stance, p=p, Jp=Jp, jdp=jdp, pdd0=pdd0, Pdd=Pdd,
                                g_tilde=self._g_tilde, s=s, V=V, R_qdd=R_qdd, Gamma=Gamma,
                                R_sw=R_sw))

    def payload_response(self, q: np.ndarray, qd: np.ndarray, stance: Leg) -> PayloadResponse:
        """The response of the stance dynamics at (q, qd) to a mass added at P.

        Args:
            q: qpos, (7,), m and rad.
            qd: qvel, (7,), m/s and rad/s.
            stance: the pinned leg.
        """
        return self.stance_and_payload(q, qd, stance)[1]

    def acceleration(
        self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, stance: Leg
    ) -> tuple[np.ndarray, np.ndarray]:
        """Stance-constrained acceleration and contact force for a given torque.

        Args:
            q: qpos, (7,).
            qd: qvel, (7,).
            u: actuator torques, (4,), N m.
            stance: the pinned leg.

        Returns:
            qdd (7,) and the contact force (F, N) (2,), N.
        """
        return planar.acceleration(np.asarray(q, dtype=float), np.asarray(qd, dtype=float),
                                   np.asarray(u, dtype=float), int(stance), self._ip, self._fp)

    def flow(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, duration: float,
             substeps: int, stance: Leg, foot_xz: Sequence[float]):
        """RK4 flow of the stance dynamics under a constant torque, then :meth:`pin`.

        Args:
            q: initial qpos, (7,).
            qd: initial qvel, (7,).
            u: torques held over the interval, (4,), N m.
            duration: s.
            substeps: RK4 steps over ``duration``.
            stance: the pinned leg.
            foot_xz: world position of the stance foot, m.

        Returns:
            (q, qd) at the end, (7,) each.
        """
        return planar.flow(np.asarray(q, dtype=float), np.asarray(qd, dtype=float),
                           np.asarray(u, dtype=float), float(duration), int(substeps), int(stance),
                           float(foot_xz[0]), float(foot_xz[1]), self._ip, self._fp)

    def swing_foot(self, q: np.ndarray, qd: np.ndarray, stance: Leg):
        """Swing foot position and velocity relative to the stance foot, (2,), (2,)."""
        pos, vel = planar.sites(np.asarray(q, dtype=float), np.asarray(qd, dtype=float),
                                self._ip, self._fp)
        return pos[stance.other] - pos[stance], vel[stance.other] - vel[stance]

    def impact(self, q: np.ndarray, qd_minus: np.ndarray, new_stance: Leg) -> ImpactResult:
        """Rigid plastic impact of ``new_stance``'s foot (the swing foot before impact).

        Solves ``M (qd+ - qd-) = J' Lambda``, ``J qd+ = 0`` for the foot's Jacobian J.

        Args:
            q: configuration at impact, (7,).
            qd_minus: pre-impact velocity, (7,).
            new_stance: the leg whose foot strikes the ground.

        """
        qd_plus, impulse, lift = planar.impact(
            np.asarray(q, dtype=float), np.asarray(qd_minus, dtype=float), int(new_stance),
            1 - int(new_stance), self._ip, self._fp)
        return ImpactResult(qd_plus=qd_plus, impulse=impulse, lifting_velocity=float(lift))

    def pin(self, q: np.ndarray, qd: np.ndarray, stance: Leg, foot_xz: Sequence[float]):
        """Project a state onto the stance manifold: stance foot at ``foot_xz``, at rest.

        The angles and angular rates are kept; the root position and velocity are
        recomputed. Returns (q, qd), (7,) each.
        """
        return planar.pin(np.asarray(q, dtype=float), np.asarray(qd, dtype=float),
                          int(stance), float(foot_xz[0]), float(foot_xz[1]), self._ip,
                          self._fp)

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
