"""Model-layer checks against independent computations (finite differences, energy,
momentum, MuJoCo's own constrained simulation)."""

import mujoco
import numpy as np
import pytest

from stepstone_gym import robot
from stepstone_gym.gait import load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg


@pytest.fixture(scope="module")
def model():
    return RabbitModel()


def _state(model, stance=Leg.LEFT, seed=0):
    rng = np.random.default_rng(seed)
    gait = load_gait()
    theta = rng.uniform(gait.theta_plus, gait.theta_minus)
    q = gait.configuration(theta, stance) + rng.normal(0, 0.05, 7) * (np.arange(7) >= 2)
    qd = gait.velocity(theta, 1.2, stance) + rng.normal(0, 0.3, 7) * (np.arange(7) >= 2)
    return model.pin(q, qd, stance, (0.3, 0.0))


def test_mass_and_parameters(model):
    assert model.mass == pytest.approx(32.0)
    heavy = RabbitModel(payload_mass=15.0)
    assert heavy.mass == pytest.approx(47.0)
    assert RabbitModel(rotor_inertia=True).mj_model.dof_armature[3] == pytest.approx(0.83, 1e-3)


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf])
def test_bad_payload(bad):
    with pytest.raises(ValueError):
        RabbitModel(payload_mass=bad)


@pytest.mark.parametrize("stance", list(Leg))
def test_affine_forms_match_finite_differences(model, stance):
    q, qd = _state(model, stance)
    sd = model.stance_dynamics(q, qd, stance)
    u = np.array([20.0, -10.0, 5.0, 30.0])
    qdd, lam = model.acceleration(q, qd, u, stance)
    np.testing.assert_allclose(qdd, sd.a + sd.b @ u, atol=1e-9)
    np.testing.assert_allclose(lam, sd.c + sd.d @ u, atol=1e-7)
    # b and d are the derivatives of the acceleration and contact force in u.
    h = 1e-3
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        qp, lp = model.acceleration(q, qd, u + e, stance)
        qm, lm = model.acceleration(q, qd, u - e, stance)
        np.testing.assert_allclose((qp - qm) / (2 * h), sd.b[:, i], atol=1e-7)
        np.testing.assert_allclose((lp - lm) / (2 * h), sd.d[:, i], atol=1e-6)
    # Stance foot acceleration is zero; swing-foot position, velocity and acceleration
    # match finite differences along the flow.
    dt = 1e-5

    def swing(qq, vv):
        p, v = model.swing_foot(qq, vv, stance)
        return p, v

    p0, v0 = swing(q, qd)
    np.testing.assert_allclose(p0, sd.p_sw, atol=1e-12)
    np.testing.assert_allclose(v0, sd.v_sw, atol=1e-12)
    a0 = sd.a + sd.b @ u
    p_plus, v_plus = swing(q + dt * qd + 0.5 * dt**2 * a0, qd + dt * a0)
    p_minus, v_minus = swing(q - dt * qd + 0.5 * dt**2 * a0, qd - dt * a0)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * dt), sd.e + sd.E @ u, rtol=1e-4,
                               atol=1e-4)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * dt), v0, atol=1e-8)


def test_outputs_io_linearization_finite_differences(model):
    gait = load_gait()
    q, qd = _state(model, Leg.RIGHT, seed=3)
    sd = model.stance_dynamics(q, qd, Leg.RIGHT)
    y, y_dot, Lf2, LgLf = gait.io_linearization(sd, q, qd)
    u = np.array([-15.0, 8.0, 12.0, -4.0])
    qdd = sd.a + sd.b @ u
    dt = 1e-5
    yp = gait.outputs(q + dt * qd + 0.5 * dt**2 * qdd, qd + dt * qdd, Leg.RIGHT)
    ym = gait.outputs(q - dt * qd + 0.5 * dt**2 * qdd, qd - dt * qdd, Leg.RIGHT)
    np.testing.assert_allclose((yp[0] - ym[0]) / (2 * dt), y_dot, atol=1e-7)
    np.testing.assert_allclose((yp[1] - ym[1]) / (2 * dt), Lf2 + LgLf @ u, rtol=1e-4, atol=1e-4)


def test_passive_swing_conserves_energy(model):
    """Unactuated stance phase: the pinned foot does no work, energy is constant."""
    from stepstone_gym.hybrid import HybridConfig, HybridSimulator

    q, qd = _state(model, Leg.LEFT, seed=1)
    sim = HybridSimulator(model, HybridConfig(dt=5e-4, min_hip_height=0.0, max_pitch=10,
                                              scuff_tolerance=10.0, min_step_time=10.0))
    sim.reset(q, qd, Leg.LEFT, 0.3)
    E0 = model.energy(sim.q, sim.qd)
    for _ in range(300):
        sim.step(np.zeros(4))
    assert sim.failure is None
    assert abs(model.energy(sim.q, sim.qd) - E0) < 1e-6 * abs(E0)


def test_impact_map_properties(model):
    gait = load_gait()
    q = gait.configuration(gait.theta_minus, Leg.LEFT)
    qd = gait.velocity(gait.theta_minus, 1.1, Leg.LEFT)
    q, qd = model.pin(q, qd, Leg.LEFT, (0.0, 0.0))
    imp = model.impact(q, qd, Leg.RIGHT)
    feet = model.foot_positions(q)
    assert abs(feet[Leg.RIGHT, 1]) < 1e-9  # the gait's touchdown is on the ground
    assert imp.lifting_velocity > 0.0
    assert imp.impulse[1] > 0.0
    # Angular momentum about the impact point is conserved (the impulse acts there).
    L_minus = model.angular_momentum_about(q, qd, feet[Leg.RIGHT])
    L_plus = model.angular_momentum_about(q, imp.qd_plus, feet[Leg.RIGHT])
    assert L_plus == pytest.approx(L_minus, rel=1e-9, abs=1e-9)
    # The new stance foot is at rest in the world frame after the impact.
    m, d = model.mj_model, model.mj_data
    d.qpos[:] = q
    d.qvel[:] = imp.qd_plus
    mujoco.mj_forward(m, d)
    jac = np.zeros((3, 7))
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.FOOT_SITE[Leg.RIGHT])
    mujoco.mj_jacSite(m, d, jac, None, sid)
    np.testing.assert_allclose(jac @ imp.qd_plus, 0.0, atol=1e-12)


def test_constrained_dynamics_match_mujoco_welded_foot(model):
    """MuJoCo with the stance foot held by a (nearly hard) equality constraint."""
    stance = Leg.LEFT
    q, qd = _state(model, stance, seed=2)
    spec = mujoco.MjSpec.from_file(robot.XML_PATH)
    foot = model.foot_positions(q)[stance]
    eq = spec.add_equality()
    eq.type = mujoco.mjtEq.mjEQ_CONNECT
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1 = robot.TIBIA_BODY[stance]
    eq.name2 = "world"
    eq.data[:3] = [0.0, 0.0, -robot.TIBIA_LENGTH]
    eq.solref = [0.0005, 1.0]
    eq.solimp = [0.99999, 0.99999, 0.001, 0.5, 2.0]
    m = spec.compile()
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    # The connect anchor's world target is the current foot position (data[3:6]).
    m.eq_data[0, 3:6] = [foot[0], 0.0, foot[1]]
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = qd
    u = np.array([25.0, -12.0, 6.0, 18.0])
    d.ctrl[:] = u
    mujoco.mj_forward(m, d)
    sd = model.stance_dynamics(q, qd, stance)
    np.testing.assert_allclose(d.qacc, sd.a + sd.b @ u, rtol=2e-3, atol=2e-2)


def test_westervelt_coordinates_round_trip():
    q = np.array([0.1, 0.8, 0.05, -0.2, 0.3, 0.25, 0.6])
    for stance in Leg:
        qW = robot.to_westervelt(q, stance)
        theta = np.array([-1, 0, -0.5, 0, -1]) @ qW
        assert theta == pytest.approx(robot.phase_row(stance) @ q)
        back = robot.from_westervelt(qW, stance, (0.1, 0.8))
        np.testing.assert_allclose(back, q)


def test_gait_power_basis_matches_bernstein_definition():
    from stepstone_gym.gait import bezier_basis

    gait = load_gait()
    M = gait.degree
    for theta in np.linspace(gait.theta_plus, gait.theta_minus, 9):
        s = gait.phase(theta)
        h, dh, ddh = gait.desired(theta)
        np.testing.assert_allclose(h, gait.alpha @ bezier_basis(s, M), atol=1e-12)
        np.testing.assert_allclose(dh, gait.alpha @ bezier_basis(s, M, 1) / gait.dtheta,
                                   atol=1e-11)
        np.testing.assert_allclose(ddh, gait.alpha @ bezier_basis(s, M, 2) / gait.dtheta**2,
                                   atol=1e-10)


def test_gait_extrapolates_linearly_outside_the_step():
    gait = load_gait()
    h1, dh1, _ = gait.desired(gait.theta_minus)
    for extra in (0.01, 0.1):
        h, dh, ddh = gait.desired(gait.theta_minus + extra)
        np.testing.assert_allclose(h, h1 + dh1 * extra, atol=1e-12)
        np.testing.assert_allclose(dh, dh1)
        np.testing.assert_allclose(ddh, 0.0)
    h0, dh0, _ = gait.desired(gait.theta_plus)
    h, _, _ = gait.desired(gait.theta_plus - 0.05)
    np.testing.assert_allclose(h, h0 - 0.05 * dh0, atol=1e-12)


def _settling_kkt(q, qd, u, stance, kappa):
    """(qdd, (F, N)) from MuJoCo's own dynamics under ``J qdd + Jdot qd = (0, -kappa v_z)``.

    The stance constraint of a contact settling on its slow mode, solved as one KKT
    system with MuJoCo's mass matrix, Jacobian and ``Jdot`` (not the planar kernels).
    """
    m = mujoco.MjModel.from_xml_path(robot.XML_PATH)
    m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_CONTACT
                           | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, u
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, robot.FOOT_SITE[stance])
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jac, None, site)
    J = jac[[0, 2]].copy()
    mujoco.mj_jacDot(m, d, jac, None, d.site_xpos[site], m.site_bodyid[site])
    jd = jac[[0, 2]] @ qd
    a_c = np.array([0.0, -kappa * (J @ qd)[1]])
    K = np.block([[M, -J.T], [J, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.concatenate([d.qfrc_smooth, a_c - jd]))
    return sol[:m.nv], sol[m.nv:]


@pytest.mark.parametrize("stance", list(Leg))
def test_settling_contact_matches_mujoco_kkt(model, stance):
    """With a foot still moving, the rows' dynamics are the settling contact's."""
    q, qd = _state(model, stance, seed=3)
    qd = qd.copy()
    qd[robot.ROOT_Z] += 0.05  # the whole robot, stance foot included, rises at 5 cm/s
    u = np.array([40.0, -25.0, 60.0, 10.0])
    kappa = 126.0
    soft = RabbitModel(contact_rate=kappa)
    for m, k in ((model, 0.0), (soft, kappa)):
        qdd_ref, lam_ref = _settling_kkt(q, qd, u, stance, k)
        sd = m.stance_dynamics(q, qd, stance)
        np.testing.assert_allclose(sd.c + sd.d @ u, lam_ref, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(sd.a + sd.b @ u, qdd_ref, rtol=1e-9, atol=1e-7)
        # The certified bounds' query writes the same stance constraint.
        sp, _ = m.stance_and_payload(q, qd, stance)
        np.testing.assert_allclose(sp.c + sp.d @ u, lam_ref, rtol=1e-9, atol=1e-7)
    # A foot decelerating upward is pushed less than one held at rest.
    rigid, settling = (m.stance_dynamics(q, qd, stance) for m in (model, soft))
    assert (rigid.c + rigid.d @ u)[1] - (settling.c + settling.d @ u)[1] > 20.0


def test_settling_contact_is_the_rigid_one_for_a_foot_at_rest(model):
    q, qd = _state(model, Leg.RIGHT, seed=4)  # pinned: the stance foot at rest
    rigid = model.stance_dynamics(q, qd, Leg.RIGHT)
    soft = RabbitModel(contact_rate=126.0).stance_dynamics(q, qd, Leg.RIGHT)
    for name in ("a", "b", "c", "d", "e", "E"):
        np.testing.assert_allclose(getattr(soft, name), getattr(rigid, name), atol=1e-9)
    # The flows and the impact stay the rigid model's whatever the rate.
    u = np.array([10.0, 0.0, -5.0, 3.0])
    soft_model = RabbitModel(contact_rate=126.0)
    for rigid_out, soft_out in zip(model.acceleration(q, qd, u, Leg.RIGHT),
                                   soft_model.acceleration(q, qd, u, Leg.RIGHT), strict=True):
        np.testing.assert_array_equal(soft_out, rigid_out)


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf])
def test_bad_contact_rate(bad):
    with pytest.raises(ValueError, match="contact_rate"):
        RabbitModel(contact_rate=bad)
