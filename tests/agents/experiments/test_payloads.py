"""check-payloads (agents.experiments.payloads): the end models' verdict at interior payloads."""

import pytest

from agents.experiments.options import PAYLOAD_SOURCES
from agents.experiments.payloads import SOURCES, check_payloads


def test_a_short_check_reports_every_verified_plans_deficit():
    report = check_payloads(("single-gait",), episodes=1, seed=0, grid=3, max_ticks=800)
    assert tuple(SOURCES) == PAYLOAD_SOURCES
    assert report["payloads_kg"] == [0.0, 7.5, 15.0]
    row = report["by_source"]["single-gait"]
    assert row == report["overall"]
    assert row["step_starts"] >= 2  # the reset and at least one touchdown in 800 ticks
    assert 1 <= row["plans_verified"] <= 9 * row["step_starts"]
    assert 0 <= row["misses_centre_verified"] <= row["interior_misses"] <= row["plans_verified"]
    assert 0.0 <= row["deficit_p99_m"] <= row["deficit_max_m"]
    assert 0.0 <= row["interior_worse_share"] <= 1.0


@pytest.mark.parametrize("kwargs", [
    {"sources": ("mpc",)}, {"episodes": 0}, {"grid": 2}, {"grid": 4}, {"payload_range": (5.0, 1.0)},
])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        check_payloads(**kwargs)
