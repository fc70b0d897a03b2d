"""The report's intervals against known values and direct computations."""

import numpy as np
import pytest
from scipy import stats as sps

from agents.experiments.stats import (
    bootstrap_interval,
    iqm,
    stratified_bootstrap_interval,
    t_interval,
    wilson_interval,
)


def test_t_interval_uses_the_t_quantile_not_1_96():
    values = [1.0, 2.0, 3.0, 4.0, 5.0]  # s = sqrt(2.5)
    # t_{0.975, 4} = 2.7764451 (tables), against the normal's 1.96.
    assert t_interval(values) == pytest.approx(2.7764451 * np.sqrt(2.5) / np.sqrt(5), rel=1e-6)
    assert t_interval([3.0]) is None
    assert t_interval([2.0, 2.0, 2.0]) == 0.0


def test_wilson_interval_at_the_ends_and_inside():
    lo, hi = wilson_interval(0, 5)
    assert lo == 0.0 and hi == pytest.approx(0.43448, abs=1e-5)   # z^2 / (n + z^2)
    lo, hi = wilson_interval(5, 5)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.43448, abs=1e-5)
    for k, n in ((46, 50), (1, 5), (3, 7)):  # scipy's own Wilson interval
        ci = sps.binomtest(k, n).proportion_ci(method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    with pytest.raises(ValueError, match="successes must be <= 5"):
        wilson_interval(6, 5)
    with pytest.raises(ValueError, match="confidence must be < 1"):
        wilson_interval(1, 5, confidence=1.0)


def test_iqm_of_a_known_array_and_against_scipy():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)   # mean of 3, 4, 5, 6
    rng = np.random.default_rng(3)
    m = rng.normal(size=(7, 3))
    assert iqm(m) == pytest.approx(sps.trim_mean(m, 0.25, axis=None))
    with pytest.raises(ValueError, match="no scores"):
        iqm([])


def test_bootstrap_is_deterministic_per_seed_and_covers_the_estimate():
    x = np.random.default_rng(0).uniform(size=40)
    a = bootstrap_interval(x, seed=1)
    assert a == bootstrap_interval(x, seed=1) and a != bootstrap_interval(x, seed=2)
    assert a[0] < x.mean() < a[1]
    # Close to the t interval for a mean of 40 uniform draws.
    half = t_interval(x)
    assert a[1] - a[0] == pytest.approx(2 * half, rel=0.2)


def test_stratified_bootstrap_resamples_runs_within_each_task():
    # Task 0's runs all score 0, task 1's all 1: a resample within each column keeps the
    # column means, so the mean over the matrix never moves.
    m = np.array([[0.0, 1.0]] * 5)
    assert stratified_bootstrap_interval(m, np.mean, n_boot=200) == (0.5, 0.5)
    # Mixing the columns (an unstratified bootstrap of entries) would spread it.
    scores = np.random.default_rng(2).uniform(size=(6, 3))
    lo, hi = stratified_bootstrap_interval(scores, seed=4)
    assert lo < iqm(scores) < hi
    assert (lo, hi) == stratified_bootstrap_interval(scores, seed=4)
    with pytest.raises(ValueError, match="runs, tasks"):
        stratified_bootstrap_interval(np.zeros(3))
