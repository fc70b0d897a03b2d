"""The falsification campaign of the robust rows' bounds (``stepstone check-bounds``)."""

import json

import pytest

from agents.cli import main
from safety_filter.certify import ROWS, SOURCES, check_bounds


@pytest.fixture(scope="module")
def certified():
    return check_bounds(samples=800, seed=1)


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


def test_check_bounds_cli(tmp_path):
    out = tmp_path / "cb.json"
    assert main(["check-bounds", "--samples", "40", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    for key in ("samples", "rows_checked", "exceedances", "max_exceedance", "by_row"):
        assert key in report
    assert set(report["by_row"]) == set(ROWS)
