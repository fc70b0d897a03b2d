"""Compiled planar rigid-body terms of a MuJoCo model (the per-tick path of the model).

RABBIT moves in the sagittal x-z plane: every hinge turns about y and the only slides
are the root's x and z. For such a tree the rigid-body terms have a short recursion
over the bodies, which this module compiles with numba from the *compiled MJCF's own
arrays* (body tree, body positions, masses, centres of mass, inertias, joint axes,
armature, site positions, actuator gears, gravity): nothing is derived by hand. The
tests check every quantity against MuJoCo's ``mj_fullM``, ``qfrc_bias``,
``mj_jacSite`` and ``mj_jacDot`` on random states.

Conventions (MuJoCo's): a body's angle ``phi`` is its rotation about +y, so a vector
``r`` of the body frame is ``R(phi) r = (cos phi r_x + sin phi r_z,
-sin phi r_x + cos phi r_z)`` in the world. For a point ``p = o + R(phi) r`` of a body
with origin Jacobian ``Jo`` (2, nv), angle Jacobian ``Jphi`` (nv,) and angular velocity
``omega``:

* ``J_p = Jo + perp(w) Jphi`` with ``w = R(phi) r`` and ``perp(w) = (w_z, -w_x)``;
* ``Jdot_p qd = Jdot_o qd - omega^2 w`` (planar: no other velocity product term).

The equations of motion ``M qdd + bias = B u`` then follow from Newton-Euler projected
on the Jacobians: ``M = sum_b m_b Jc_b' Jc_b + I_b Jphi_b' Jphi_b + diag(armature)``
and ``bias = sum_b m_b Jc_b' (Jdot_c qd - g)``, with ``g = (0, gravity_z)``.
Why not MuJoCo's functions: each call from Python costs more than the whole tree
here (the stance dynamics went from 27 us to a few us per tick).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np
from numba import njit

_NONE, _SLIDE, _HINGE = 0, 1, 2
_MAX_JOINTS = 3  # per body: at most the root's slide x, slide z and hinge y


@dataclass(frozen=True, eq=False)
class PlanarTree:
    """The arrays of a planar MuJoCo model that the kernels read (SI units).

    Attributes:
        parent: parent body index, -1 for the world, (nb,) int; parents come first.
        body_pos: body origin in the parent frame (x, z), (nb, 2), m.
        jnt_type: 0 none, 1 slide, 2 hinge per body joint slot, (nb, 3) int.
        jnt_dof: dof index of each slot, (nb, 3) int.
        jnt_axis: slide axis (x, z) or hinge sign (about +y, first entry), (nb, 3, 2).
        mass: body masses, (nb,), kg.
        com: centre of mass in the body frame (x, z), (nb, 2), m.
        inertia: rotational inertia about the centre of mass and the y axis, (nb,),
            kg m^2.
        armature: per-dof armature, (nv,), kg m^2.
        gravity: gravitational acceleration along z, m/s^2 (negative: down).
        nv: number of dofs.
    """

    parent: np.ndarray
    body_pos: np.ndarray
    jnt_type: np.ndarray
    jnt_dof: np.ndarray
    jnt_axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: float
    nv: int

    @classmethod
    def from_mujoco(cls, m: mujoco.MjModel) -> PlanarTree:
        """Read a compiled model; raises ValueError if it is not a planar x-z tree."""
        nb = m.nbody - 1  # body 0 is the world
        if m.nq != m.nv:
            raise ValueError("the planar kernels need slide and hinge joints only")
        parent = m.body_parentid[1:].astype(np.int64) - 1
        jnt_type = np.zeros((nb, _MAX_JOINTS), np.int64)
        jnt_dof = np.full((nb, _MAX_JOINTS), -1, np.int64)
        jnt_axis = np.zeros((nb, _MAX_JOINTS, 2))
        rotated = np.zeros(nb, bool)  # a hinge acts between the world and this body
        for b in range(nb):
            body = b + 1
            if not np.allclose(m.body_quat[body], (1, 0, 0, 0)):
                raise ValueError(f"body {body}: the planar kernels need unrotated bodies")
            if abs(m.body_pos[body, 1]) > 1e-12 or abs(m.body_ipos[body, 1]) > 1e-12:
                raise ValueError(f"body {body} is off the x-z plane")
            rotated[b] = parent[b] >= 0 and rotated[parent[b]]
            first, count = m.body_jntadr[body], m.body_jntnum[body]
            if count > _MAX_JOINTS:
                raise ValueError(f"body {body} has more than {_MAX_JOINTS} joints")
            for slot, j in enumerate(range(first, first + count)):
                axis = m.jnt_axis[j]
                if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                    if rotated[b] or abs(axis[1]) > 1e-12:
                        raise ValueError(f"joint {j}: slides only in-plane and before hinges")
                    jnt_type[b, slot] = _SLIDE
                    jnt_axis[b, slot] = axis[[0, 2]]
                elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                    if not np.allclose(np.abs(axis), (0, 1, 0)) or np.any(m.jnt_pos[j]):
                        raise ValueError(f"joint {j}: hinges about y at the body origin only")
                    jnt_type[b, slot] = _HINGE
                    jnt_axis[b, slot, 0] = np.sign(axis[1])
                    rotated[b] = True
                else:
                    raise ValueError(f"joint {j}: only slide and hinge joints are planar")
                jnt_dof[b, slot] = m.jnt_dofadr[j]
        if abs(m.opt.gravity[0]) > 0 or abs(m.opt.gravity[1]) > 0:
            raise ValueError("gravity must point along z")
        return cls(parent=parent, jnt_type=jnt_type, jnt_dof=jnt_dof, jnt_axis=jnt_axis,
                   nv=int(m.nv), **_parameters(m))

    def refresh(self, m: mujoco.MjModel) -> PlanarTree:
        """This tree with the masses, inertias and body positions of ``m`` re-read.

        For a model of the same structure whose numbers were changed in place (a new
        payload): no validation, so about a tenth of :meth:`from_mujoco`'s cost.
        """
        return replace(self, **_parameters(m))

    def pack(self, B: np.ndarray, sites: tuple[tuple[int, np.ndarray], ...],
             contact_rate: float = 0.0):
        """Everything the entry kernels read, as one int and one float array.

        Calling a numba function from Python costs about 0.2 us per array argument, so
        the entry kernels take two packed arrays rather than a dozen (layout in
        :func:`_unpack`; where each float field lies: :meth:`float_slices`).

        Args:
            B: actuation map, (nv, nu).
            sites: (body index, position (x, z) in the body frame) of each point the
                kernels address by number (here: the feet, in Leg order, then the
                payload).
            contact_rate: the stance contact's settling rate kappa, 1/s (the last
                float; :func:`stance_dynamics`): 0 pins the foot (the rigid model).
        """
        nb = self.parent.shape[0]
        ip = np.concatenate([[nb, self.nv, B.shape[1], len(sites)], self.parent,
                             self.jnt_type.ravel(), self.jnt_dof.ravel(),
                             [b for b, _ in sites]]).astype(np.int64)
        fields = self._float_fields(B, sites, contact_rate)
        fp = np.concatenate([np.ravel(x) for x in fields.values()])
        return ip, fp

    def float_slices(self, B: np.ndarray, sites: tuple[tuple[int, np.ndarray], ...]
                     ) -> dict[str, slice]:
        """Field name -> its slice of :meth:`pack`'s float array (same arguments).

        The 2-D fields are raveled row by row: body ``b``'s (x, z) position is
        ``fp[s.start + 2 b : s.start + 2 b + 2]`` for ``s = slices["body_pos"]``.
        """
        slices, start = {}, 0
        for name, x in self._float_fields(B, sites).items():
            slices[name] = slice(start, start + np.size(x))
            start += np.size(x)
        return slices

    def _float_fields(self, B: np.ndarray, sites: tuple[tuple[int, np.ndarray], ...],
                      contact_rate: float = 0.0) -> dict:
        """The float fields in packing order (the order :func:`_unpack` reads)."""
        return {
            "gravity": [self.gravity], "body_pos": self.body_pos, "jnt_axis": self.jnt_axis,
            "mass": self.mass, "com": self.com, "inertia": self.inertia,
            "armature": self.armature, "B": np.asarray(B, float),
            "site_pos": np.concatenate([np.asarray(p, float) for _, p in sites]),
            "contact_rate": [float(contact_rate)],
        }


def _parameters(m: mujoco.MjModel) -> dict:
    """The numeric fields of :class:`PlanarTree` (all but the joint structure)."""
    inertia = np.empty(m.nbody - 1)
    R = np.empty(9)
    for b in range(1, m.nbody):
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        # I_yy of R diag(I) R' for the principal inertia I in the body frame.
        inertia[b - 1] = R[3:6] ** 2 @ m.body_inertia[b]
    return {
        "body_pos": np.ascontiguousarray(m.body_pos[1:, [0, 2]]),
        "mass": m.body_mass[1:].copy(),
        "com": np.ascontiguousarray(m.body_ipos[1:, [0, 2]]),
        "inertia": inertia,
        "armature": m.dof_armature.copy(),
        "gravity": float(m.opt.gravity[2]),
    }


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _rotate(phi, r):
    c, s = np.cos(phi), np.sin(phi)
    return c * r[0] + s * r[1], -s * r[0] + c * r[1]


@njit(cache=True)
def kinematics(q, qd, parent, body_pos, jnt_type, jnt_dof, jnt_axis):
    """Body frames of the tree at (q, qd).

    Returns:
        Origins (nb, 2), angles (nb,), origin Jacobians (nb, 2, nv), angle Jacobians
        (nb, nv), angular velocities (nb,) and origin ``Jdot qd`` (nb, 2).
    """
    nb, nv = parent.shape[0], q.shape[0]
    o = np.zeros((nb, 2))
    phi = np.zeros(nb)
    Jo = np.zeros((nb, 2, nv))
    Jphi = np.zeros((nb, nv))
    om = np.zeros(nb)
    ao = np.zeros((nb, 2))
    for b in range(nb):
        p = parent[b]
        if p < 0:
            o[b, 0], o[b, 1] = body_pos[b, 0], body_pos[b, 1]
        else:
            wx, wz = _rotate(phi[p], body_pos[b])
            o[b, 0], o[b, 1] = o[p, 0] + wx, o[p, 1] + wz
            phi[b], om[b] = phi[p], om[p]
            for k in range(nv):
                Jphi[b, k] = Jphi[p, k]
                Jo[b, 0, k] = Jo[p, 0, k] + wz * Jphi[p, k]
                Jo[b, 1, k] = Jo[p, 1, k] - wx * Jphi[p, k]
            w2 = om[p] * om[p]
            ao[b, 0], ao[b, 1] = ao[p, 0] - w2 * wx, ao[p, 1] - w2 * wz
        for j in range(jnt_type.shape[1]):
            t, d = jnt_type[b, j], jnt_dof[b, j]
            if t == _SLIDE:  # no hinge before it (checked): the axis is fixed in the world
                ax, az = jnt_axis[b, j, 0], jnt_axis[b, j, 1]
                o[b, 0] += ax * q[d]
                o[b, 1] += az * q[d]
                Jo[b, 0, d] += ax
                Jo[b, 1, d] += az
            elif t == _HINGE:
                sgn = jnt_axis[b, j, 0]
                phi[b] += sgn * q[d]
                om[b] += sgn * qd[d]
                Jphi[b, d] += sgn
    return o, phi, Jo, Jphi, om, ao


@njit(cache=True)
def point(b, r, o, phi, Jo, Jphi, om, ao):
    """Position (2,), Jacobian (2, nv) and ``Jdot qd`` (2,) of point r (2,) of body b."""
    wx, wz = _rotate(phi[b], r)
    nv = Jphi.shape[1]
    J = np.empty((2, nv))
    for k in range(nv):
        J[0, k] = Jo[b, 0, k] + wz * Jphi[b, k]
        J[1, k] = Jo[b, 1, k] - wx * Jphi[b, k]
    w2 = om[b] * om[b]
    pos = np.array((o[b, 0] + wx, o[b, 1] + wz))
    jdqd = np.array((ao[b, 0] - w2 * wx, ao[b, 1] - w2 * wz))
    return pos, J, jdqd


@njit(cache=True)
def mass_bias(q, qd, parent, body_pos, jnt_type, jnt_dof, jnt_axis, mass, com, inertia,
              armature, gravity):
    """Mass matrix (nv, nv) and bias forces (nv,) (Coriolis, centrifugal, gravity).

    Returns the body frames of :func:`kinematics` too.
    """
    kin = kinematics(q, qd, parent, body_pos, jnt_type, jnt_dof, jnt_axis)
    o, phi, Jo, Jphi, om, ao = kin
    nv = q.shape[0]
    M = np.diag(armature.copy())
    bias = np.zeros(nv)
    jx, jz = np.empty(nv), np.empty(nv)
    for b in range(parent.shape[0]):
        m = mass[b]
        if m == 0.0 and inertia[b] == 0.0:
            continue
        # The centre of mass as a point of the body (see point(), inlined).
        wx, wz = _rotate(phi[b], com[b])
        w2 = om[b] * om[b]
        fx, fz = m * (ao[b, 0] - w2 * wx), m * (ao[b, 1] - w2 * wz - gravity)
        I = inertia[b]
        for i in range(nv):
            jx[i] = Jo[b, 0, i] + wz * Jphi[b, i]
            jz[i] = Jo[b, 1, i] - wx * Jphi[b, i]
            bias[i] += jx[i] * fx + jz[i] * fz
        for i in range(nv):
            for k in range(i + 1):
                M[i, k] += m * (jx[i] * jx[k] + jz[i] * jz[k]) + I * Jphi[b, i] * Jphi[b, k]
    for i in range(nv):
        for k in range(i):
            M[k, i] = M[i, k]
    return M, bias, kin


@njit(cache=True)
def _cholesky(M):
    n = M.shape[0]
    L = np.zeros_like(M)
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return L


@njit(cache=True)
def _chol_solve(L, B):
    """Solve L L' X = B for X, B (n, k)."""
    n, k = B.shape
    X = B.copy()
    for c in range(k):
        for i in range(n):
            s = X[i, c]
            for j in range(i):
                s -= L[i, j] * X[j, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for j in range(i + 1, n):
                s -= L[j, i] * X[j, c]
            X[i, c] = s / L[i, i]
    return X


@njit(cache=True)
def mat_mat(A, B):
    """A @ B for small matrices (numba's @ calls BLAS, slower at this size)."""
    n, k = A.shape
    m = B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for r in range(k):
                acc += A[i, r] * B[r, j]
            out[i, j] = acc
    return out


@njit(cache=True)
def mat_vec(A, x):
    """A @ x for a small matrix and vector."""
    n, k = A.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for r in range(k):
            acc += A[i, r] * x[r]
        out[i] = acc
    return out


@njit(cache=True)
def _inv2(A):
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    out = np.empty((2, 2))
    out[0, 0], out[0, 1] = A[1, 1] / det, -A[0, 1] / det
    out[1, 0], out[1, 1] = -A[1, 0] / det, A[0, 0] / det
    return out


@njit(cache=True)
def _eig_sym2(S):
    """Eigen-decomposition ``S = V diag(s) V'`` of the symmetric part of S (2, 2).

    One Jacobi rotation by ``t = atan2(2 S01, S00 - S11) / 2`` diagonalizes it
    exactly; its first column belongs to the larger eigenvalue. Returns s (2,),
    descending, and the orthonormal V (2, 2).
    """
    s00, s11, s01 = S[0, 0], S[1, 1], 0.5 * (S[0, 1] + S[1, 0])
    t = 0.5 * np.arctan2(2.0 * s01, s00 - s11)
    ct, st = np.cos(t), np.sin(t)
    V = np.empty((2, 2))
    V[0, 0], V[0, 1] = ct, -st
    V[1, 0], V[1, 1] = st, ct
    cs2 = 2.0 * ct * st * s01
    s = np.array((ct * ct * s00 + cs2 + st * st * s11, st * st * s00 - cs2 + ct * ct * s11))
    return s, V


# ------------------------------------------------------------------ packed entry points
@njit(cache=True)
def _unpack(ip, fp):
    """Views of the packed arrays of :meth:`PlanarTree.pack`."""
    nb, nv, nu, ns = ip[0], ip[1], ip[2], ip[3]
    i = 4
    parent = ip[i:i + nb]
    i += nb
    jnt_type = ip[i:i + 3 * nb].reshape((nb, 3))
    i += 3 * nb
    jnt_dof = ip[i:i + 3 * nb].reshape((nb, 3))
    i += 3 * nb
    site_body = ip[i:i + ns]
    gravity = fp[0]
    j = 1
    body_pos = fp[j:j + 2 * nb].reshape((nb, 2))
    j += 2 * nb
    jnt_axis = fp[j:j + 6 * nb].reshape((nb, 3, 2))
    j += 6 * nb
    mass = fp[j:j + nb]
    j += nb
    com = fp[j:j + 2 * nb].reshape((nb, 2))
    j += 2 * nb
    inertia = fp[j:j + nb]
    j += nb
    armature = fp[j:j + nv]
    j += nv
    B = fp[j:j + nv * nu].reshape((nv, nu))
    j += nv * nu
    site_pos = fp[j:j + 2 * ns].reshape((ns, 2))
    return (parent, body_pos, jnt_type, jnt_dof, jnt_axis, mass, com, inertia, armature,
            gravity, B, site_body, site_pos)


@njit(cache=True)
def _model(q, qd, ip, fp):
    """Unpacked model data, mass matrix, bias and body frames at (q, qd)."""
    (parent, body_pos, jnt_type, jnt_dof, jnt_axis, mass, com, inertia, armature, gravity,
     B, site_body, site_pos) = _unpack(ip, fp)
    M, bias, kin = mass_bias(q, qd, parent, body_pos, jnt_type, jnt_dof, jnt_axis, mass,
                             com, inertia, armature, gravity)
    return B, site_body, site_pos, M, bias, kin


@njit(cache=True, inline="always")
def _settling(fp, J_st, jd_st, qd):
    """The stance constraint's right-hand side: ``J_st qdd = -(jd_st + kappa (0, v_z))``.

    ``kappa = fp[-1]`` (:meth:`PlanarTree.pack`'s ``contact_rate``) and ``v_z = (J_st
    qd)_z``, the stance foot's vertical speed. kappa = 0 (the rigid model) pins the
    foot: ``J_st qdd + jd_st = 0``. A soft contact that has not settled lets the foot
    move: its vertical acceleration then follows the contact law's slow mode,
    ``p_z'' = -kappa p_z'`` (see :func:`stepstone_gym.envs.world.contact_time_constant`),
    which shifts the contact force by ``(J M^-1 J')^-1 (0, -kappa v_z)``.
    """
    kappa = fp[fp.shape[0] - 1]
    if kappa == 0.0:
        return jd_st
    out = jd_st.copy()
    out[1] += kappa * mat_vec(J_st, qd)[1]
    return out


# Inlined: a numba call that returns six arrays costs stance_dynamics 0.2 us a tick.
@njit(cache=True, inline="always")
def _pinned(M, bias, G, J_st, jd_st, J_rel, jd_rel):
    """Pinned-foot dynamics under the generalized force ``G w``, affine in w (k,).

    Solves ``M qdd + bias = G w + J_st' lam`` with ``J_st qdd + jd_st = 0``: with
    ``A = J_st M^-1 J_st'``, ``lam = A^-1 (J_st M^-1 (bias - G w) - jd_st)`` and
    ``qdd = M^-1 (G w - bias + J_st' lam)``.

    Args:
        M: mass matrix, (nv, nv).
        bias: bias forces, (nv,).
        G: input map, (nv, k).
        J_st: stance foot Jacobian, (2, nv).
        jd_st: its ``Jdot qd``, (2,).
        J_rel: Jacobian of the swing foot relative to the stance foot, (2, nv).
        jd_rel: its ``Jdot qd``, (2,).

    Returns:
        a (nv,), b (nv, k): ``qdd = a + b w``; c (2,), d (2, k): ``lam = c + d w``;
        e (2,), E (2, k): the swing foot's relative acceleration ``e + E w``.
    """
    nv, k = G.shape
    rhs = np.empty((nv, 2 + k + 1))
    rhs[:, :2] = J_st.T
    rhs[:, 2:2 + k] = G
    rhs[:, -1] = bias
    X = _chol_solve(_cholesky(M), rhs)
    MiJt, MiG, Mib = X[:, :2], X[:, 2:2 + k], X[:, -1]
    Lam = _inv2(mat_mat(J_st, MiJt))
    c = mat_vec(Lam, mat_vec(J_st, Mib) - jd_st)
    d = -mat_mat(Lam, mat_mat(J_st, MiG))
    a = mat_vec(MiJt, c) - Mib
    b = MiG + mat_mat(MiJt, d)
    e = mat_vec(J_rel, a) + jd_rel
    E = mat_mat(J_rel, b)
    return a, b, c, d, e, E


@njit(cache=True)
def stance_dynamics(q, qd, stance, swing, ip, fp):
    """Pinned-foot dynamics affine in u (see :mod:`stepstone_gym.model`).

    Args:
        q: qpos, (nv,).
        qd: qvel, (nv,).
        stance: site number of the stance foot.
        swing: site number of the swing foot.
        ip: the packed model's integers (:meth:`PlanarTree.pack`).
        fp: its floats.

    Returns:
        M, bias, a, b, c, d, p_sw, v_sw, e, E as in ``StanceDynamics``.
    """
    B, site_body, site_pos, M, bias, kin = _model(q, qd, ip, fp)
    o, phi, Jo, Jphi, om, ao = kin
    p_st, J_st, jd_st = point(site_body[stance], site_pos[stance], o, phi, Jo, Jphi, om, ao)
    p_sw, J_sw, jd_sw = point(site_body[swing], site_pos[swing], o, phi, Jo, Jphi, om, ao)
    J_rel = J_sw - J_st
    a, b, c, d, e, E = _pinned(M, bias, B, J_st, _settling(fp, J_st, jd_st, qd), J_rel,
                               jd_sw - jd_st)
    return M, bias, a, b, c, d, p_sw - p_st, mat_vec(J_rel, qd), e, E


@njit(cache=True)
def payload_response(q, qd, stance, swing, payload, ip, fp):
    """:func:`stance_dynamics` and its exact response to a point mass added at a site.

    The added mass m >= 0 sits at the point P of site ``payload``, with Jacobian
    ``Jp`` (2, nv) and ``Jdot_p qd = jdp``. It adds ``m Jp' Jp`` to M and
    ``m Jp' (jdp + g~)`` to the bias, ``g~ = (0, -gravity)`` (:func:`mass_bias`
    carries ``-g`` per unit mass). Moved to the right-hand side, these two terms are
    the generalized force ``Jp' F_p`` of the force that the mass exerts on the robot
    at P::

        M qdd + bias = B u + J' lam + Jp' F_p,   F_p = -m (p_ddot + g~),
        J qdd + Jdot qd = 0,                     p_ddot = Jp qdd + jdp,

    J being the stance foot's Jacobian. For a given F_p this is the nominal pinned
    system with two more input columns ``Jp'`` next to B (one :func:`_pinned` solve), so

    * ``qdd = a + b u + R_qdd F_p``, ``R_qdd = N Jp'`` with the constrained inverse
      inertia ``N = M^-1 - M^-1 J' (J M^-1 J')^-1 J M^-1``;
    * ``lam = c + d u + Gamma F_p``, ``Gamma = -(J M^-1 J')^-1 J M^-1 Jp'``;
    * swing foot ``p_ddot = e + E u + R_sw F_p``, ``R_sw = J_rel N Jp'``;
    * at P, ``p_ddot = p_ddot_nom + S F_p`` with ``S = Jp N Jp'`` and the nominal
      acceleration ``p_ddot_nom = Jp (a + b u) + jdp = pdd0 + Pdd u``.

    Substituting the last line into the mass's own law ``F_p = -m (p_ddot + g~)``
    gives ``(I + m S) F_p = -m (p_ddot_nom + g~)``. With ``M = L L'``,
    ``N = L^-T (I - Pi) L^-1`` for the orthogonal projector Pi onto the range of
    ``L^-1 J'``, so N and S are symmetric positive semidefinite and ``I + m S`` is
    invertible for every m >= 0. With ``S = V diag(s) V'`` (V orthonormal),
    ``(I + m S)^-1 = V diag(1 / (1 + m s_i)) V'`` (the Woodbury identity for this
    rank-2 update of the inertia) and, exactly for every m >= 0::

        F_p = -V Phi(m) z,   Phi(m) = diag(phi_1, phi_2),   phi_i(m) = m / (1 + m s_i),
        z = V' (p_ddot_nom + g~),

    affine in u through ``p_ddot_nom``, and in m only through the two increasing
    ``phi_i`` (``dphi_i/dm = 1 / (1 + m s_i)^2``), from 0 at m = 0 towards ``1 / s_i``
    (s in 1/kg, phi in kg).

    S is singular exactly when a force v at P has the generalized force of some force
    at the stance foot (``Jp' v`` in the range of ``J'``): for a point P of the torso,
    a straight stance leg with P on its line. A force along that line goes to the
    ground directly: ``s_i = 0``, ``phi_i = m``, and the formulas above still hold.

    Args:
        q: qpos, (nv,).
        qd: qvel, (nv,).
        stance: site number of the stance foot.
        swing: site number of the swing foot.
        payload: site number of P.
        ip: the packed model's integers (:meth:`PlanarTree.pack`).
        fp: its floats.

    Returns:
        :func:`stance_dynamics`'s ten outputs, then p (2,): P's world position (m);
        Jp (2, nv); jdp (2,); pdd0 (2,), Pdd (2, nu); s (2,), descending; V (2, 2),
        eigenvectors as columns; R_qdd (nv, 2); Gamma (2, 2); R_sw (2, 2).
    """
    B, site_body, site_pos, M, bias, kin = _model(q, qd, ip, fp)
    o, phi, Jo, Jphi, om, ao = kin
    p_st, J_st, jd_st = point(site_body[stance], site_pos[stance], o, phi, Jo, Jphi, om, ao)
    p_sw, J_sw, jd_sw = point(site_body[swing], site_pos[swing], o, phi, Jo, Jphi, om, ao)
    p, Jp, jdp = point(site_body[payload], site_pos[payload], o, phi, Jo, Jphi, om, ao)
    nv, nu = B.shape
    G = np.empty((nv, nu + 2))
    G[:, :nu] = B
    G[:, nu:] = Jp.T
    J_rel = J_sw - J_st
    a, bG, c, dG, e, EG = _pinned(M, bias, G, J_st, _settling(fp, J_st, jd_st, qd), J_rel,
                                  jd_sw - jd_st)
    # Contiguous copies: the same layouts as stance_dynamics' outputs.
    b, R_qdd = np.ascontiguousarray(bG[:, :nu]), np.ascontiguousarray(bG[:, nu:])
    d, Gamma = np.ascontiguousarray(dG[:, :nu]), np.ascontiguousarray(dG[:, nu:])
    E, R_sw = np.ascontiguousarray(EG[:, :nu]), np.ascontiguousarray(EG[:, nu:])
    s, V = _eig_sym2(mat_mat(Jp, R_qdd))
    return (M, bias, a, b, c, d, p_sw - p_st, mat_vec(J_rel, qd), e, E,
            p, Jp, jdp, mat_vec(Jp, a) + jdp, mat_mat(Jp, b), s, V, R_qdd, Gamma, R_sw)


@njit(cache=True)
def acceleration(q, qd, u, stance, ip, fp):
    """Pinned-foot acceleration qdd (nv,) and contact force (F, N) (2,) for torque u (nu,).

    ``stance`` is the site number of the pinned foot.
    """
    B, site_body, site_pos, M, bias, kin = _model(q, qd, ip, fp)
    o, phi, Jo, Jphi, om, ao = kin
    _, J, jd = point(site_body[stance], site_pos[stance], o, phi, Jo, Jphi, om, ao)
    rhs = np.empty((q.shape[0], 3))
    rhs[:, :2] = J.T
    rhs[:, 2] = mat_vec(B, u) - bias
    X = _chol_solve(_cholesky(M), rhs)
    MiJt, x = X[:, :2], X[:, 2]
    lam = mat_vec(_inv2(mat_mat(J, MiJt)), -jd - mat_vec(J, x))
    return x + mat_vec(MiJt, lam), lam


@njit(cache=True)
def sites(q, qd, ip, fp):
    """World positions (ns, 2) and velocities (ns, 2) of the packed sites."""
    (parent, body_pos, jnt_type, jnt_dof, jnt_axis, _, _, _, _, _, _, site_body,
     site_pos) = _unpack(ip, fp)
    o, phi, Jo, Jphi, om, ao = kinematics(q, qd, parent, body_pos, jnt_type, jnt_dof,
                                          jnt_axis)
    ns = site_body.shape[0]
    pos = np.empty((ns, 2))
    vel = np.empty((ns, 2))
    for k in range(ns):
        p, J, _ = point(site_body[k], site_pos[k], o, phi, Jo, Jphi, om, ao)
        pos[k] = p
        vel[k] = mat_vec(J, qd)
    return pos, vel


@njit(cache=True)
def pin(q, qd, stance, foot_x, foot_z, ip, fp):
    """Root slides (dofs 0, 1) placing site ``stance`` at (foot_x, foot_z), at rest.

    The angles and their rates are kept. Returns q, qd (nv,) each.
    """
    q = q.copy()
    qd = qd.copy()
    q[0] = q[1] = qd[0] = qd[1] = 0.0
    pos, vel = sites(q, qd, ip, fp)
    q[0] = foot_x - pos[stance, 0]
    q[1] = foot_z - pos[stance, 1]
    qd[0] = -vel[stance, 0]  # with the root at rest: the foot velocity of the joint rates
    qd[1] = -vel[stance, 1]
    return q, qd


@njit(cache=True)
def flow(q, qd, u, duration, substeps, stance, foot_x, foot_z, ip, fp):
    """RK4 flow of the pinned dynamics under constant u over ``duration``, then pinned.

    Returns q, qd (nv,) each.
    """
    k1, _ = acceleration(q, qd, u, stance, ip, fp)
    return rk4(q, qd, u, k1, duration, substeps, stance, foot_x, foot_z, ip, fp)


@njit(cache=True)
def rk4(q, qd, u, k1, duration, substeps, stance, foot_x, foot_z, ip, fp):
    """:func:`flow` given the acceleration ``k1`` at its start (from :func:`acceleration`)."""
    h = duration / substeps
    for step in range(substeps):
        if step > 0:
            k1, _ = acceleration(q, qd, u, stance, ip, fp)
        qd2 = qd + 0.5 * h * k1
        k2, _ = acceleration(q + 0.5 * h * qd, qd2, u, stance, ip, fp)
        qd3 = qd + 0.5 * h * k2
        k3, _ = acceleration(q + 0.5 * h * qd2, qd3, u, stance, ip, fp)
        qd4 = qd + h * k3
        k4, _ = acceleration(q + h * qd3, qd4, u, stance, ip, fp)
        q = q + h / 6.0 * (qd + 2.0 * qd2 + 2.0 * qd3 + qd4)
        qd = qd + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return pin(q, qd, stance, foot_x, foot_z, ip, fp)


@njit(cache=True)
def impact(q, qd_minus, new, old, ip, fp):
    """Plastic impact of site ``new``: qd_plus (nv,), impulse (2,), site ``old``'s z rate."""
    _, site_body, site_pos, M, _, kin = _model(q, qd_minus, ip, fp)
    o, phi, Jo, Jphi, om, ao = kin
    _, J, _ = point(site_body[new], site_pos[new], o, phi, Jo, Jphi, om, ao)
    _, J_old, _ = point(site_body[old], site_pos[old], o, phi, Jo, Jphi, om, ao)
    MiJt = _chol_solve(_cholesky(M), np.ascontiguousarray(J.T))
    impulse = -mat_vec(_inv2(mat_mat(J, MiJt)), mat_vec(J, qd_minus))
    qd_plus = qd_minus + mat_vec(MiJt, impulse)
    return qd_plus, impulse, mat_vec(J_old, qd_plus)[1]
