"""Family design: the continuation order, the members' requirements, the interpolation check."""

import json
from importlib import resources

import pytest

from agents.gait_design.family import FamilySpec, check_family, continuation_order
from stepstone_gym.family import GaitFamily
from stepstone_gym.gait import Gait


def test_continuation_walks_outward_from_the_seeds_and_covers_the_grid():
    grid = [0.30, 0.35, 0.40, 0.45, 0.50]
    order = continuation_order(grid, seeds=[0.42, 0.36])
    assert order[:2] == [(2, -1), (1, -2)]  # each seed starts its nearest point
    assert sorted(i for i, _ in order) == list(range(5))
    done = set()
    for i, start in order:
        assert start < 0 or start in done  # a point starts from one designed before it
        assert start < 0 or abs(start - i) == 1
        done.add(i)


def test_member_requirements_hold_the_step_and_duration_bands():
    spec = FamilySpec(step_lengths=(0.3, 0.4), band=0.004, step_duration=(0.44, 0.50))
    member = spec.member_spec(0.4)
    assert member.step_length == pytest.approx((0.396, 0.404))
    assert member.speed == pytest.approx((0.8, 0.4 / 0.44))
    assert member.max_torque == spec.design.max_torque
    for bad in ({"step_lengths": (0.4, 0.3)}, {"step_lengths": (0.4,)},
                {"band": 0.06, "step_lengths": (0.3, 0.4)}, {"step_duration": (0.5, 0.4)}):
        with pytest.raises(ValueError):
            FamilySpec(**bad)


def test_an_interpolated_gait_keeps_the_limits_and_steps_its_parameter():
    """Between the 0.360 and 0.380 m library gaits: the midpoint's orbit steps its
    parameter to 1 mm and keeps the paper's limits in closed loop."""
    gaits = [Gait.from_dict(json.loads((resources.files("stepstone_gym") / "data" / f)
                                       .read_text())) for f in ("gait_l036.json", "gait_l038.json")]
    (row,) = check_family(GaitFamily(gaits), log=lambda line: None)
    assert row["within_limits"] and row["closed_loop_eig_max"] < 1.0
    assert row["orbit_step_m"] == pytest.approx(row["parameter_m"], abs=1e-3)
    assert row["closed_loop_step_m"] == pytest.approx(row["parameter_m"], abs=1e-3)
