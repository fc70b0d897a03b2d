"""RABBIT's constraint set and calibrated uncertainty (safety_filter.rabbit.rows)."""

import numpy as np
import pytest

from safety_filter.core.clf import RESCLF
from safety_filter.core.robust_qp import ConstraintGroup, RobustCBFCLFQP, RobustQPConfig
from safety_filter.rabbit.rows import (
    CHANNELS,
    ConstraintSettings,
    RabbitConstraints,
    RabbitUncertainty,
    Tube,
    calibrate,
    channel_errors,
    io_map,
)
from stepstone_gym import robot
from stepstone_gym.gait import load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg
from stepstone_gym.stones import paper_stones


def _scaled_model(s):
    m = RabbitModel()
    m.mj_model.body_mass[:] *= s
    m.mj_model.body_inertia[:] *= s
    m.reload_parameters()
    return m


def test_uniform_mass_scaling_recovers_delta2():
    """For a uniform mass scaling s, Delta2 = (1/s - 1) I exactly (the output channel)."""
    gait = load_gait()
    nominal = RabbitModel()
    rng = np.random.default_rng(1)
    for s in (0.7, 1.47):
        true = _scaled_model(s)
        for q, qd in Tube().sample(gait, nominal, rng, 5):
            d1, d2 = channel_errors(nominal, true, gait, q, qd, Leg.LEFT)["output"]
            np.testing.assert_allclose(d2, (1 / s - 1) * np.eye(4), atol=1e-9)
            # and Delta1 = (1 - 1/s) Lf2_y of the nominal model
            sd = nominal.stance_dynamics(q, qd, Leg.LEFT)
            _, _, Lf2, _ = gait.io_linearization(sd, q, qd)
            np.testing.assert_allclose(d1, (1 - 1 / s) * Lf2, rtol=1e-7, atol=1e-7)


def test_no_payload_means_no_uncertainty():
    gait = load_gait()
    m = RabbitModel()
    for q, qd in Tube().sample(gait, m, np.random.default_rng(0), 3):
        for d1, d2 in channel_errors(m, RabbitModel(), gait, q, qd, Leg.LEFT).values():
            np.testing.assert_allclose(d1, 0.0, atol=1e-9)
            np.testing.assert_allclose(d2, 0.0, atol=1e-12)


@pytest.fixture(scope="module")
def small_calibration():
    return calibrate(payload_range=(0.0, 15.0), n_states=1300, n_bins=5, seed=3)


def test_calibration_round_trip_and_errors(small_calibration, tmp_path):
    unc = small_calibration
    path = tmp_path / "u.json"
    unc.save(path)
    back = RabbitUncertainty.load(path)
    for a, b in zip(unc.bins, back.bins, strict=True):
        for name in CHANNELS:
            np.testing.assert_allclose(a[name].Delta2_hi, b[name].Delta2_hi)
    assert back.payload_range == (0.0, 15.0)
    path.write_text('{"bins": []}')
    with pytest.raises(ValueError):
        RabbitUncertainty.load(path)
    with pytest.raises(ValueError):
        calibrate(payload_range=(5.0, 1.0))


def test_shipped_calibration_covers_the_default_payload_range():
    unc = RabbitUncertainty.load()
    assert unc.payload_range == (0.0, 15.0)
    assert unc.margin > 0.0


def test_robust_rows_hold_for_every_sampled_uncertainty(small_calibration):
    """Property: at the robust solution, each row holds for Delta1, Delta2 sampled in
    the calibrated boxes (including their vertices), with the true mu."""
    unc = small_calibration
    gait = load_gait()
    model = RabbitModel()
    settings = ConstraintSettings(delta_N=0.1 * 47 * 9.81)
    cons = RabbitConstraints(settings, unc)
    clf = RESCLF(4, 0.05)
    qp = RobustCBFCLFQP(RobustQPConfig(
        m_in=4, m_u=4,
        groups=[ConstraintGroup("footstep", 2, "swing", 1),
                ConstraintGroup("contact", 3, "contact", 2)],
        uncertainty=unc.cores(), clf_channel="output", robust=True))
    rng = np.random.default_rng(7)
    stones = paper_stones()
    checked = 0
    for q, qd in Tube(angle_noise=0.03, rate_noise=0.3).sample(gait, model, rng, 30):
        sd = model.stance_dynamics(q, qd, Leg.LEFT)
        y, y_dot, u_star, U = io_map(sd, gait, q, qd)
        phase = gait.phase(float(robot.phase_row(Leg.LEFT) @ q))
        for ch, box in cons.set_phase(phase).items():
            qp.update_uncertainty(ch, box)
        window = stones.window(3, 0.3)
        rows = {"footstep": cons.footstep(sd, u_star, U, window)[0],
                "contact": cons.contact(sd, u_star, U)}
        cv = clf(y, y_dot)
        res = qp.solve(2 * np.eye(4), np.zeros(4), u_star, U, -150 * np.ones(4),
                       150 * np.ones(4), rows, cons.clf(cv.Lf_V, cv.Lg_V, cv.V, cv.lam))
        if res.status.value != "optimal":
            continue
        checked += 1
        b = unc.bins[unc.bin_index(phase)]
        # Nominal rows (no centre shift) from a constraint set without uncertainty.
        nominal_cons = RabbitConstraints(settings)
        for name, (a0, b0, w) in (("footstep", nominal_cons.footstep(sd, u_star, U, window)[0]),
                                  ("contact", nominal_cons.contact(sd, u_star, U))):
            ch = {"footstep": "swing", "contact": "contact"}[name]
            box = b[ch]
            for k in range(200):
                if k < 2:  # two vertices
                    d1 = box.Delta1_lo if k == 0 else box.Delta1_hi
                    d2 = box.Delta2_lo if k == 0 else box.Delta2_hi
                else:
                    d1 = rng.uniform(box.Delta1_lo, box.Delta1_hi)
                    d2 = rng.uniform(box.Delta2_lo, box.Delta2_hi)
                true_rows = a0 + b0 @ res.mu + w @ (d1 + d2 @ res.mu)
                assert np.all(true_rows >= -1e-6), (name, true_rows)
    assert checked >= 10


def test_constraint_rows_need_matching_friction_for_calibration(small_calibration):
    with pytest.raises(ValueError):
        RabbitConstraints(ConstraintSettings(k_f=0.6), small_calibration)


def test_fast_footstep_rows_match_the_generic_ecbf():
    from safety_filter.core.barriers import TwoCircleBarrier
    from safety_filter.core.ecbf import tv_ecbf_row

    bar = TwoCircleBarrier(1.0, 0.5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.uniform([-0.4, 0.0], [0.5, 0.2])
        v = rng.normal(0, 1, 2)
        pdd0 = rng.normal(0, 5, 2)
        Pdd = rng.normal(0, 1, (2, 4))
        win = (0.35, 0.40, 0.2, 0.2, -1.0, -1.0)
        a, b, w, (h1, h2, B1, B2) = bar.ecbf_rows(p, v, pdd0, Pdd, win, 30.0, 50.0)
        up = bar.upper(p, win[1], win[3], win[5])
        lo = bar.lower(p, win[0], win[2], win[4])
        for k, part in enumerate((up, lo)):
            ref = tv_ecbf_row(part.h, part.h_t, part.h_tt, part.h_p, part.h_pt, part.h_pp,
                              v, pdd0, Pdd, 30.0, 50.0)
            assert a[k] == pytest.approx(ref.a, rel=1e-10, abs=1e-10)
            np.testing.assert_allclose(b[k], ref.b, atol=1e-12)
            np.testing.assert_allclose(w[k], ref.w, atol=1e-12)
            assert (h1, h2)[k] == pytest.approx(ref.h) and (B1, B2)[k] == pytest.approx(ref.B)
