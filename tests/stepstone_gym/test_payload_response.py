"""The payload response: a mass added at the torso point P, reconstructed exactly from
the nominal model, against models that carry the mass themselves."""

import mujoco
import numpy as np
import pytest

from stepstone_gym import robot
from stepstone_gym.model import RabbitModel, added_mass_dynamics
from stepstone_gym.robot import Leg

MASSES = (0.0, 0.5, 7.3, 15.0, 40.0)  # kg, added at P
# Nominal payloads (mass kg, position in the torso frame m): none at the default point,
# and one already carried at an offset point, to which the mass is added.
BASES = [(0.0, (0.0, robot.TORSO_COM_HEIGHT)), (5.0, (0.06, 0.3))]


def _states(model: RabbitModel, n: int, seed: int):
    """n random pinned states per stance leg: angles within 0.6 rad, rates 3 rad/s."""
    rng = np.random.default_rng(seed)
    out = []
    for stance in Leg:
        for _ in range(n):
            q, qd = np.zeros(robot.NQ), np.zeros(robot.NQ)
            q[robot.PITCH:] = rng.uniform(-0.6, 0.6, robot.NQ - robot.PITCH)
            qd[robot.PITCH:] = rng.uniform(-3.0, 3.0, robot.NQ - robot.PITCH)
            out.append((*model.pin(q, qd, stance, (0.3, 0.0)), stance))
    return out


def _relative_error(x, ref) -> float:
    return float(np.max(np.abs(x - ref)) / max(np.max(np.abs(ref)), 1e-300))


@pytest.mark.parametrize("base_mass,pos", BASES)
def test_reconstruction_equals_the_loaded_model(base_mass, pos):
    nominal = RabbitModel(payload_mass=base_mass, payload_pos=pos)
    loaded = {m: RabbitModel(payload_mass=base_mass + m, payload_pos=pos) for m in MASSES}
    fields = ("M", "bias", "a", "b", "c", "d", "p_sw", "v_sw", "e", "E")
    for q, qd, stance in _states(nominal, 12, seed=11):
        sd, resp = nominal.stance_and_payload(q, qd, stance)
        for m in MASSES:
            true = loaded[m].stance_dynamics(q, qd, stance)
            rec = added_mass_dynamics(sd, resp, m)
            for f in fields:
                err = _relative_error(getattr(rec, f), getattr(true, f))
                assert err < 1e-9, (m, stance, f, err)
            if m >= 7.3:  # the load matters: a model ignoring it fails the check above
                assert _relative_error(sd.a, true.a) > 1e-3
                assert _relative_error(sd.d, true.d) > 1e-3


def test_combined_call_keeps_the_stance_dynamics():
    model = RabbitModel(payload_mass=3.0, payload_pos=(0.04, 0.2))
    for q, qd, stance in _states(model, 3, seed=5):
        sd, resp = model.stance_and_payload(q, qd, stance)
        ref = model.stance_dynamics(q, qd, stance)
        for f in ref._fields[1:]:
            np.testing.assert_allclose(getattr(sd, f), getattr(ref, f), rtol=1e-14,
                                       atol=1e-14 * np.max(np.abs(getattr(ref, f))))
        assert resp.stance is stance and sd.stance is stance
        np.testing.assert_array_equal(model.payload_response(q, qd, stance).s, resp.s)


def _mujoco_reference(model: RabbitModel, q, qd, stance):
    """M, stance foot Jacobian and P's (Jacobian, Jdot qd) from MuJoCo (3-d, x z rows)."""
    m, d = model.mj_model, model.mj_data
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    M = np.zeros((robot.NQ, robot.NQ))
    mujoco.mj_fullM(m, d, M)
    J, Jp, Jdp = (np.zeros((3, robot.NQ)) for _ in range(3))
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.FOOT_SITE[stance])
    mujoco.mj_jacSite(m, d, J, None, sid)
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
    mujoco.mj_jac(m, d, Jp, None, d.xipos[pid], pid)
    mujoco.mj_jacDot(m, d, Jdp, None, d.xipos[pid], pid)
    return M, J[[0, 2]], Jp[[0, 2]], (Jdp @ qd)[[0, 2]]


@pytest.mark.parametrize("base_mass,pos", BASES)
def test_response_matches_its_definition(base_mass, pos):
    """S = Jp N Jp' (symmetric positive definite), R_qdd, Gamma, pdd0, Pdd from NumPy."""
    model = RabbitModel(payload_mass=base_mass, payload_pos=pos)
    for q, qd, stance in _states(model, 8, seed=23):
        sd, resp = model.stance_and_payload(q, qd, stance)
        M, J, Jp, jdp = _mujoco_reference(model, q, qd, stance)
        Mi = np.linalg.inv(M)
        A = J @ Mi @ J.T
        N = Mi - Mi @ J.T @ np.linalg.solve(A, J @ Mi)
        S = Jp @ N @ Jp.T
        np.testing.assert_allclose(S, S.T, atol=1e-12 * np.abs(S).max())
        assert np.all(np.linalg.eigvalsh(S) > 0.0)
        assert resp.s[0] >= resp.s[1] > 0.0
        np.testing.assert_allclose(resp.V.T @ resp.V, np.eye(2), atol=1e-14)
        assert _relative_error(resp.V @ np.diag(resp.s) @ resp.V.T, S) < 1e-10
        assert _relative_error(resp.R_qdd, N @ Jp.T) < 1e-10
        assert _relative_error(resp.Gamma, -np.linalg.solve(A, J @ Mi @ Jp.T)) < 1e-10
        np.testing.assert_allclose(resp.Jp, Jp, atol=1e-12)
        np.testing.assert_allclose(resp.jdp, jdp, atol=1e-10)
        assert _relative_error(resp.pdd0, Jp @ sd.a + jdp) < 1e-10
        assert _relative_error(resp.Pdd, Jp @ sd.b) < 1e-10
        np.testing.assert_array_equal(resp.g_tilde, (0.0, 9.81))


def test_phi_is_monotone_with_limit_one_over_s():
    model = RabbitModel()
    q, qd, stance = _states(model, 1, seed=2)[0]
    resp = model.payload_response(q, qd, stance)
    masses = np.linspace(0.0, 200.0, 401)
    phi = np.array([resp.phi(m) for m in masses])
    np.testing.assert_array_equal(phi[0], 0.0)
    assert np.all(np.diff(phi, axis=0) > 0.0)
    assert np.all(phi < 1.0 / resp.s)
    np.testing.assert_allclose(resp.phi(1e12), 1.0 / resp.s, rtol=1e-9)
    np.testing.assert_array_equal(resp.phi(np.inf), 1.0 / resp.s)
    lo, hi = resp.phi_bounds(2.0, 15.0)
    np.testing.assert_array_equal(lo, resp.phi(2.0))
    np.testing.assert_array_equal(hi, resp.phi(15.0))
    inside = phi[(masses >= 2.0) & (masses <= 15.0)]
    assert np.all((lo <= inside) & (inside <= hi))
    for bad in [(15.0, 2.0), (-1.0, 2.0), (np.nan, 2.0), (0.0, np.nan)]:
        with pytest.raises(ValueError):
            resp.phi_bounds(*bad)


def test_payload_site_follows_set_payload():
    """The packed payload point is MuJoCo's payload body position, after every change."""
    model = RabbitModel()
    pid = mujoco.mj_name2id(model.mj_model, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
    for mass, pos in [(0.0, (0.0, robot.TORSO_COM_HEIGHT)), (9.0, (0.08, 0.35)),
                      (2.0, (-0.05, 0.1))]:
        model.set_payload(mass, pos)
        for q, qd, stance in _states(model, 2, seed=7):
            d = model.mj_data
            d.qpos[:] = q
            mujoco.mj_kinematics(model.mj_model, d)
            np.testing.assert_allclose(model.payload_response(q, qd, stance).p,
                                       d.xpos[pid, [0, 2]], atol=1e-12)


def test_singular_S_straight_leg_with_P_on_its_line():
    """Straight stance leg through P: a force along it goes to the ground, s_2 = 0, and the
    reconstruction stays exact (phi_2 = m)."""
    model = RabbitModel()
    stance = Leg.LEFT
    q, qd = np.zeros(robot.NQ), np.zeros(robot.NQ)
    q[robot.PITCH], q[robot.HIP_QPOS[stance.other]], q[robot.KNEE_QPOS[stance.other]] = \
        0.2, 0.4, 0.3
    qd[robot.PITCH:] = (0.7, -1.0, 0.5, 2.0, -1.5)
    q, qd = model.pin(q, qd, stance, (0.0, 0.0))
    sd, resp = model.stance_and_payload(q, qd, stance)
    assert abs(resp.s[1]) < 1e-14 * resp.s[0]
    leg = resp.p - model.foot_positions(q)[stance]
    assert abs(resp.V[:, 1] @ leg) == pytest.approx(np.linalg.norm(leg), rel=1e-12)
    for m in (7.3, 40.0):
        true = RabbitModel(payload_mass=m).stance_dynamics(q, qd, stance)
        rec = added_mass_dynamics(sd, resp, m)
        for f in ("a", "b", "c", "d", "e", "E"):
            assert _relative_error(getattr(rec, f), getattr(true, f)) < 1e-9, f
