"""Gait design (HZD optimization) and the closed-loop verification of the shipped gait."""

import numpy as np
import pytest

from agents.gait_design.optimize import (
    STANCE,
    GaitSpec,
    evaluate_orbit,
    initial_guess,
    optimize_gait,
)
from agents.gait_design.verify import verify_gait
from stepstone_gym.family import impact_invariant_gait
from stepstone_gym.gait import load_gait
from stepstone_gym.model import RabbitModel


@pytest.fixture(scope="module")
def gait():
    return load_gait()


def test_impact_invariance_by_construction():
    """Any decision vector gives a gait whose impact maps the zero dynamics into itself."""
    model = RabbitModel()
    spec = GaitSpec()
    rng = np.random.default_rng(0)
    x = initial_guess(spec.degree) + rng.normal(0, 0.02, initial_guess(spec.degree).shape)
    gait = impact_invariant_gait(x, spec.degree, model)
    q = gait.configuration(gait.theta_minus, STANCE)
    qd = gait.velocity(gait.theta_minus, 1.3, STANCE)
    q, qd = model.pin(q, qd, STANCE, (0.0, 0.0))
    imp = model.impact(q, qd, STANCE.other)
    y, y_dot, *_ = gait.outputs(q, imp.qd_plus, STANCE.other)
    np.testing.assert_allclose(y, 0.0, atol=1e-12)
    np.testing.assert_allclose(y_dot, 0.0, atol=1e-9)


def test_shipped_gait_meets_the_design(gait):
    ev = evaluate_orbit(gait, RabbitModel(), GaitSpec().grid)
    assert 0.35 <= ev.step_length <= 0.45
    assert 0.5 <= ev.speed <= 1.0
    assert np.abs(ev.u).max() <= 100.0
    mg = 32.0 * 9.81
    assert ev.N.min() >= 0.2 * mg
    assert np.max(np.abs(ev.F / ev.N)) <= 0.6 + 1e-6
    assert 0.0 < ev.poincare < 1.0


def test_shipped_gait_verifies_in_closed_loop(gait):
    """`stepstone gait verify` reproduces the stored verification (the README's table)."""
    r = verify_gait(gait)
    stored = gait.info["verification"]
    for key in ("poincare_eig_max", "step_length_m", "speed_mps", "step_duration_s",
                "peak_torque_Nm", "min_N_over_mg", "max_F_over_N", "min_swing_clearance_m"):
        assert r[key] == pytest.approx(stored[key], rel=1e-6, abs=1e-9), key
    np.testing.assert_allclose(r["fixed_point"], stored["fixed_point"], rtol=1e-6, atol=1e-9)
    assert r["fixed_point_residual"] < 1e-6 and r["poincare_eig_max"] < 1.0


@pytest.mark.slow
def test_gait_optimization_meets_the_design():
    """`stepstone gait optimize` from scratch: a feasible periodic orbit (about 1-2 min)."""
    spec = GaitSpec()
    gait, ev, ok = optimize_gait(spec)
    assert ok, gait.info["optimizer"]
    assert spec.step_length[0] - 1e-6 <= ev.step_length <= spec.step_length[1] + 1e-6
    assert spec.speed[0] - 1e-6 <= ev.speed <= spec.speed[1] + 1e-6
    assert 0.0 < ev.poincare < spec.max_poincare
    assert np.abs(ev.u).max() <= spec.max_torque + 1e-6


def test_gait_optimize_cli_continues_from_a_feasible_gait(tmp_path):
    """`stepstone gait optimize --start-from`: overrides parsed, the result verified."""
    import json
    from importlib import resources

    from agents.cli import main

    shipped = resources.files("stepstone_gym") / "data" / "gait.json"
    out = tmp_path / "g.json"
    code = main(["gait", "optimize", "--quiet", "--speed", "0.88:0.98", "--max-F-over-N",
                 "0.58", "--start-from", str(shipped), "--out", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["info"]["design"]["speed"] == [0.88, 0.98]
    assert data["info"]["design"]["max_F_over_N"] == 0.58
    assert data["info"]["verification"]["poincare_eig_max"] < 1.0
