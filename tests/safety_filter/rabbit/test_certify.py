"""The falsification campaign of the robust rows' bounds (``stepstone check-bounds``)."""

import json

import numpy as np
import pytest

from agents.cli import main
from safety_filter.core.clf import RESCLF
from safety_filter.rabbit.certify import ROWS, SOURCES, MujocoTruth, check_bounds, true_rows
from safety_filter.rabbit.controller import HZDConfig, HZDController
from safety_filter.rabbit.rows import TickRows, assemble_tick
from stepstone_gym import robot
from stepstone_gym.gait import load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import StoneWindow


@pytest.fixture(scope="module")
def certified():
    return check_bounds(samples=800, seed=1)


def _states(n, seed):
    """n (q, qd, stance, u) off the gait, pinned at the origin, with large torques."""
    gait, model = load_gait(), RabbitModel()
    rng = np.random.default_rng(seed)
    for k in range(n):
        stance = Leg(k % 2)
        q = gait.configuration(gait.theta_plus + rng.uniform(0, 1) * gait.dtheta, stance)
        q[2:] += rng.uniform(-0.3, 0.3, robot.NQ - 2)
        qd = np.zeros(robot.NQ)
        qd[2:] = rng.uniform(-3.0, 3.0, robot.NQ - 2)
        yield (*model.pin(q, qd, stance, (0.0, 0.0)), stance, rng.normal(0, 100, robot.NU))


@pytest.mark.parametrize("mass", [0.0, 6.5, 15.0])
def test_the_mujoco_truth_agrees_with_the_rabbit_model(mass):
    """Two independent references (MuJoCo's KKT, the compiled planar recursion) agree."""
    truth, model = MujocoTruth(), RabbitModel(payload_mass=mass)
    truth.set_payload(mass)
    for q, qd, stance, u in _states(4, seed=int(mass)):
        motion = truth.motion(q, qd, stance, u)
        sd = model.stance_dynamics(q, qd, stance)
        for got, want in ((motion.qdd, sd.a + sd.b @ u), (motion.lam, sd.c + sd.d @ u),
                          (motion.p_sw, sd.p_sw), (motion.v_sw, sd.v_sw),
                          (motion.a_sw, sd.e + sd.E @ u)):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    # The payload moves the truth: the agreement is not that of two unloaded models.
    unloaded = RabbitModel().stance_dynamics(q, qd, stance)
    assert (mass == 0.0) == np.allclose(motion.lam, unloaded.c + unloaded.d @ u, atol=1e-6)


def test_the_true_rows_are_the_nominal_rows_of_the_exact_model():
    """Without a payload the controller's model is exact: its rows at u* + U mu are the
    true rows, written independently from their definitions (chain rules, CLF)."""
    ctrl = HZDController(HZDConfig(footstep=True, contact=True))
    truth, clf = MujocoTruth(), RESCLF(robot.NU, ctrl.config.epsilon)
    truth.set_payload(0.0)
    window = StoneWindow(l_min=0.35, l_max=0.4, l_min_dot=0.3, l_max_dot=0.3, l_min_ddot=-2.0,
                         l_max_ddot=-2.0, center=0.375)
    rng = np.random.default_rng(3)
    for q, qd, stance, _ in _states(4, seed=3):
        mu = rng.normal(0, 200, robot.NU)
        sd, _ = ctrl.query(q, qd, stance)
        phase = ctrl.gait.phase(float(robot.phase_row(stance) @ q))
        tick = assemble_tick(ctrl.constraints, ctrl.qp, ctrl.gait, sd, q, qd, phase, window,
                             TickRows(footstep=True, contact=True, clf=clf))
        nominal = [a + b @ mu for a, b, _ in (tick.rows["footstep"], tick.rows["contact"],
                                              tick.clf_row)]
        true = true_rows(truth.motion(q, qd, stance, tick.u_star + tick.U @ mu), q, qd,
                         stance, ctrl.gait, ctrl.constraints.settings, clf, window)
        np.testing.assert_allclose(true, np.hstack(nominal), rtol=1e-9, atol=1e-9)


def test_certified_bounds_hold_on_every_source(certified):
    assert certified["rows_checked"] == 800 * len(ROWS)
    assert certified["exceedances"] == 0
    assert certified["max_exceedance"] <= 1e-9
    for source in SOURCES:
        assert certified["by_source"][source]["rows_checked"] == 200 * len(ROWS)
        assert certified["by_source"][source]["exceedances"] == 0


def test_the_bounds_are_nearly_tight_at_the_declared_ends(certified):
    # At a payload at an end of the set, some row's worst case is attained: the largest
    # excess is round-off below zero, not a comfortable gap (a vacuous bound passes too).
    assert certified["max_exceedance"] > -1e-6


def test_the_campaign_breaks_wrong_bounds():
    """A declared set smaller than the true payloads, and the tube calibration off the tube."""
    small = check_bounds(samples=200, seed=2, payload_range=(0.0, 5.0),
                         true_payload_range=(10.0, 15.0))
    assert small["exceedances"] > 0
    calibrated = check_bounds(samples=400, seed=2, bounds="calibrated")
    assert calibrated["exceedances"] > 0
    assert calibrated["by_source"]["far"]["exceedances"] > 0


def test_the_campaign_catches_an_error_in_the_shared_model(monkeypatch):
    """Femurs 5 % heavier in every RabbitModel (the controller's and the state sampler's
    alike): a truth built from RabbitModel would carry the same error and see nothing."""
    init = RabbitModel.__init__

    def heavier_femurs(self, *args, **kwargs):
        init(self, *args, **kwargs)
        for leg in Leg:
            femur = self.mj_model.body(f"{leg.name_prefix}_femur").id
            self.mj_model.body_mass[femur] *= 1.05
        self.reload_parameters()

    monkeypatch.setattr(RabbitModel, "__init__", heavier_femurs)
    report = check_bounds(samples=80, seed=4)
    assert report["exceedances"] > 0
    assert report["max_exceedance"] > 1e-6


def test_check_bounds_cli(tmp_path):
    out = tmp_path / "cb.json"
    assert main(["check-bounds", "--samples", "40", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    for key in ("samples", "rows_checked", "exceedances", "max_exceedance", "by_row"):
        assert key in report
    assert set(report["by_row"]) == set(ROWS)
