"""The gait family: impact-invariant assembly and interpolation between members."""

import numpy as np
import pytest

from stepstone_gym.family import GaitFamily, impact_invariant_gait, load_family
from stepstone_gym.gait import Gait, load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.robot import Leg


@pytest.fixture(scope="module")
def model():
    return RabbitModel()


@pytest.fixture(scope="module")
def pair():
    """A family of two shipped library gaits (0.360 and 0.380 m): data of its own."""
    import json
    from importlib import resources

    gaits = [Gait.from_dict(json.loads((resources.files("stepstone_gym") / "data" / f)
                                       .read_text())) for f in ("gait_l036.json", "gait_l038.json")]
    return GaitFamily(gaits)


def impact_residual(gait: Gait, model: RabbitModel) -> tuple[float, float]:
    """|y| and |y_dot| just after the impact of the gait's pre-impact state on Z.

    Independent of the assembly: the impact map is MuJoCo's model (``model.impact``) and
    the outputs the gait's own Bezier evaluation.
    """
    q = gait.configuration(gait.theta_minus, Leg.LEFT)
    qd = gait.velocity(gait.theta_minus, 1.0, Leg.LEFT)
    q, qd = model.pin(q, qd, Leg.LEFT, (0.0, 0.0))
    imp = model.impact(q, qd, Leg.RIGHT)
    y, y_dot, *_ = gait.outputs(q, imp.qd_plus, Leg.RIGHT)
    return float(np.abs(y).max()), float(np.abs(y_dot).max())


def test_the_assembly_rebuilds_the_shipped_gaits_from_their_decision_vectors():
    g = load_gait()
    rebuilt = impact_invariant_gait(np.asarray(g.info["decision_vector"]), g.degree)
    np.testing.assert_allclose(rebuilt.alpha, g.alpha, atol=1e-12)
    assert rebuilt.theta_plus == pytest.approx(g.theta_plus, abs=1e-12)


def test_interpolated_members_are_impact_invariant_where_interpolated_coefficients_are_not(
        pair, model):
    a, b = pair.members
    for w in (0.25, 0.5, 0.75):
        L = (1 - w) * pair.step_lengths[0] + w * pair.step_lengths[1]
        y, y_dot = impact_residual(pair.member(L), model)
        assert y < 1e-9 and y_dot < 1e-9
    # Interpolating alpha itself breaks the alpha_1 condition (nonlinear in alpha_M).
    naive = Gait(alpha=0.5 * (a.alpha + b.alpha), theta_plus=0.5 * (a.theta_plus + b.theta_plus),
                 theta_minus=0.5 * (a.theta_minus + b.theta_minus))
    assert impact_residual(naive, model)[1] > 1e-6


def test_members_come_back_at_their_own_step_lengths_and_the_range_is_enforced(pair):
    assert pair.member(pair.step_lengths[1]) is pair.members[1]
    mid = pair.member(float(pair.step_lengths.mean()))
    assert mid.info["interpolated_between_m"] == pytest.approx(list(pair.step_lengths))
    lo, hi = pair.range
    for bad in (lo - 1e-3, hi + 1e-3, float("nan")):
        with pytest.raises(ValueError, match="outside the family's range"):
            pair.member(bad)


def test_a_family_needs_two_designed_members_of_one_degree(pair):
    with pytest.raises(ValueError, match="at least 2"):
        GaitFamily(pair.members[:1])
    with pytest.raises(ValueError, match="design data"):
        GaitFamily([pair.members[0], Gait(alpha=pair.members[1].alpha, theta_plus=0.1,
                                          theta_minus=0.5)])
    with pytest.raises(ValueError, match="same step length"):
        GaitFamily([pair.members[0], pair.members[0]])


def test_the_shipped_family_covers_the_step_lengths_it_declares():
    family = load_family()
    lo, hi = family.range
    assert lo <= 0.26 and hi >= 0.59
    assert np.all(np.diff(family.step_lengths) > 0)
    for g in family.members:
        v = g.info["verification"]
        assert v["poincare_eig_max"] < 1.0 and v["fixed_point_residual"] < 1e-6
        assert v["peak_torque_Nm"] <= 150.0 and v["max_F_over_N"] <= 0.8


def test_a_family_survives_its_file(pair, tmp_path):
    pair.save(tmp_path / "f.json")
    again = load_family(tmp_path / "f.json")
    np.testing.assert_array_equal(again.step_lengths, pair.step_lengths)
    np.testing.assert_array_equal(again.member(0.37).alpha, pair.member(0.37).alpha)
