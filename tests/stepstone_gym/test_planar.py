"""The compiled planar kernels against MuJoCo's own algorithms."""

import mujoco
import numpy as np
import pytest

from stepstone_gym import planar, robot
from stepstone_gym.model import RabbitModel


def _mujoco_terms(model: RabbitModel, q, qd):
    """M, bias, and per packed site (position, Jacobian, Jdot qd) from MuJoCo.

    The sites: the feet, then the payload body's centre of mass.
    """
    m, d = model.mj_model, model.mj_data
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    M = np.zeros((robot.NQ, robot.NQ))
    mujoco.mj_fullM(m, d, M)
    points = []
    for name, body in zip(robot.FOOT_SITE, robot.TIBIA_BODY, strict=True):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        points.append((d.site_xpos[sid], bid))
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.PAYLOAD_BODY)
    points.append((d.xipos[pid], pid))
    terms = []
    for pos, bid in points:
        jac, jdot = np.zeros((3, robot.NQ)), np.zeros((3, robot.NQ))
        mujoco.mj_jac(m, d, jac, None, pos, bid)
        mujoco.mj_jacDot(m, d, jdot, None, pos, bid)
        terms.append((pos[[0, 2]].copy(), jac[[0, 2]], (jdot @ qd)[[0, 2]]))
    return M, d.qfrc_bias.copy(), terms


@pytest.mark.parametrize("payload,rotor", [(0.0, False), (12.0, True)])
def test_kernels_match_mujoco(payload, rotor):
    model = RabbitModel(payload_mass=payload, payload_pos=(0.07, 0.3), rotor_inertia=rotor)
    tree = planar.PlanarTree.from_mujoco(model.mj_model)
    rng = np.random.default_rng(3)
    for _ in range(25):
        q, qd = rng.normal(size=robot.NQ), 2.0 * rng.normal(size=robot.NQ)
        M_ref, bias_ref, points = _mujoco_terms(model, q, qd)
        M, bias, kin = planar.mass_bias(q, qd, tree.parent, tree.body_pos, tree.jnt_type,
                                        tree.jnt_dof, tree.jnt_axis, tree.mass, tree.com,
                                        tree.inertia, tree.armature, tree.gravity)
        np.testing.assert_allclose(M, M_ref, atol=1e-12)
        np.testing.assert_allclose(bias, bias_ref, atol=1e-10)
        for (pos_ref, J_ref, jd_ref), (body, r) in zip(points, model._sites, strict=True):
            pos, J, jd = planar.point(body, r, *kin)
            np.testing.assert_allclose(pos, pos_ref, atol=1e-12)
            np.testing.assert_allclose(J, J_ref, atol=1e-12)
            np.testing.assert_allclose(jd, jd_ref, atol=1e-10)


def test_payload_change_reaches_the_kernels():
    model = RabbitModel()
    q = np.zeros(robot.NQ)
    q[robot.ROOT_Z] = 0.8
    m0 = model.stance_dynamics(q, np.zeros(robot.NQ), robot.Leg.LEFT).M[robot.ROOT_X, 0]
    model.set_payload(10.0)
    m1 = model.stance_dynamics(q, np.zeros(robot.NQ), robot.Leg.LEFT).M[robot.ROOT_X, 0]
    assert m0 == pytest.approx(32.0)
    assert m1 == pytest.approx(42.0)


def test_non_planar_model_is_refused():
    spec = mujoco.MjSpec.from_file(robot.XML_PATH)
    spec.joint("left_knee").axis = [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="hinges about y"):
        planar.PlanarTree.from_mujoco(spec.compile())


def test_refresh_equals_a_full_read():
    """set_payload's cheap re-read gives the kernels the same numbers as from_mujoco."""
    model = RabbitModel()
    model.set_payload(7.0, (0.05, 0.3))
    full = planar.PlanarTree.from_mujoco(model.mj_model)
    ip, fp = full.pack(model.B, model._sites)
    np.testing.assert_array_equal(ip, model._ip)
    np.testing.assert_array_equal(fp, model._fp)
