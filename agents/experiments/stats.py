"""Interval estimates of the evaluation report: Student-t, Wilson, bootstrap, IQM.

* Means over episodes (stones crossed, relaxed ticks, cost of transport, ...):
  :func:`t_interval`, the 95 % Student-t half width ``t_{0.975, n-1} s / sqrt(n)``
  (``t_{0.975, 4} = 2.776`` for n = 5, not the normal 1.96).
* Success rates (k successes in n episodes): :func:`wilson_interval`, the Wilson score
  interval, which stays inside [0, 1] and is not degenerate at 0/n or n/n (where the
  normal approximation gives a zero width).
* Any statistic of a sample: :func:`bootstrap_interval`, the percentile bootstrap.
* Two agents on the same episodes (paired successes): :func:`mcnemar_exact`, the exact
  McNemar test, a two-sided binomial test on the discordant pairs (the episodes only
  one of the two succeeds in): under the null of equal success rates each discordant
  pair falls either way with probability 1/2, whatever the episodes' difficulty. It
  is exact for any n (the chi-square form needs about 10 or more discordant pairs).
* Agents trained with several seeds (Agarwal et al. 2021, "Deep RL at the edge of the
  statistical precipice", the method of ``rliable``): :func:`iqm`, the interquartile
  mean of a (runs, tasks) score matrix (the mean of the middle 50 % of all scores), and
  :func:`stratified_bootstrap_interval`, which resamples the runs with replacement
  independently within each task (column).

Every bootstrap draws from ``numpy.random.default_rng(seed)``: the same seed gives
the same interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

from stepstone_gym.validation import check_int, check_number

#: Bootstrap resamples unless told otherwise.
N_BOOTSTRAP = 2000


def _confidence(confidence: float) -> float:
    """The level as a float in the open interval (0, 1), else ValueError."""
    confidence = check_number("confidence", confidence, minimum=0.0, strict=True)
    if confidence >= 1.0:
        raise ValueError(f"confidence must be < 1, got {confidence!r}")
    return confidence


def t_interval(values: Sequence[float], confidence: float = 0.95) -> float | None:
    """Half width ``t_{(1+c)/2, n-1} s / sqrt(n)`` of the Student-t interval of the mean.

    Args:
        values: (n,) the sample.
        confidence: the interval's level c, in (0, 1).

    Returns:
        The half width, or None for fewer than two values.
    """
    confidence = _confidence(confidence)
    n = len(values)
    if n < 2:
        return None
    q = stats.t.ppf(0.5 + 0.5 * confidence, n - 1)
    return float(q * np.std(values, ddof=1) / math.sqrt(n))


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success probability from k successes in n trials.

    Args:
        successes: k, 0 <= k <= n.
        n: trials, >= 1.
        confidence: the interval's level, in (0, 1).

    Returns:
        (low, high) in [0, 1].
    """
    n = check_int("n", n, minimum=1)
    successes = check_int("successes", successes, minimum=0, maximum=n)
    z = stats.norm.ppf(0.5 + 0.5 * _confidence(confidence))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # At k = 0 (k = n) the low (high) end is exactly 0 (1); clip the round-off.
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_interval(values: Sequence[float], statistic: Callable[[np.ndarray], float]
                       = np.mean, n_boot: int = N_BOOTSTRAP, confidence: float = 0.95,
                       seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over a sample.

    The one-task case of :func:`stratified_bootstrap_interval`: ``values`` is the (n,)
    sample, n >= 1, ``statistic`` a function of a (n,) array; the other arguments and
    the returned (low, high) are those of :func:`stratified_bootstrap_interval`.
    """
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"values must be a non-empty 1-D sample, got shape {x.shape}")
    return stratified_bootstrap_interval(x[:, None], lambda m: statistic(m[:, 0]), n_boot,
                                         confidence, seed)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided p-value of the exact McNemar test on paired successes.

    ``p = min(1, 2 P(X <= min(b, c)))`` with ``X ~ Binomial(b + c, 1/2)``.

    Args:
        only_a: discordant pairs where only the first agent succeeds (b), >= 0.
        only_b: discordant pairs where only the second succeeds (c), >= 0.

    Returns:
        The p-value in (0, 1]; 1.0 without a discordant pair.
    """
    b = check_int("only_a", only_a, minimum=0)
    c = check_int("only_b", only_b, minimum=0)
    if b + c == 0:
        return 1.0
    return float(min(1.0, 2.0 * stats.binom.cdf(min(b, c), b + c, 0.5)))


def iqm(scores: np.ndarray | Sequence[float]) -> float:
    """Interquartile mean: the mean of the scores left after cutting 25 % at each end.

    Args:
        scores: any shape (all entries together, as rliable's ``aggregate_iqm``).

    Returns:
        The mean of the sorted scores ``[floor(n / 4), n - floor(n / 4))``.
    """
    x = np.sort(np.asarray(scores, dtype=float), axis=None)
    if x.size == 0:
        raise ValueError("iqm of no scores")
    cut = x.size // 4
    return float(x[cut:x.size - cut].mean())


def stratified_bootstrap_interval(
    scores: np.ndarray, statistic: Callable[[np.ndarray], float] = iqm,
    n_boot: int = N_BOOTSTRAP, confidence: float = 0.95, seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap (rliable's).

    Each resample draws, for every task (column) independently, as many runs (rows)
    as there are, with replacement.

    Args:
        scores: (runs, tasks) score matrix, runs >= 1.
        statistic: a function of a (runs, tasks) matrix (default :func:`iqm`).
        n_boot: resamples, >= 1.
        confidence: the interval's level, in (0, 1).
        seed: seeds the resampling.

    Returns:
        (low, high): the (1 - c)/2 and (1 + c)/2 quantiles of the resampled statistic.
    """
    m = np.asarray(scores, dtype=float)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got {m.shape}")
    n_boot = check_int("n_boot", n_boot, minimum=1)
    alpha = 1.0 - _confidence(confidence)
    rng = np.random.default_rng(seed)
    runs, tasks = m.shape
    cols = np.arange(tasks)
    draws = [statistic(m[rng.integers(0, runs, size=(runs, tasks)), cols])
             for _ in range(n_boot)]
    low, high = np.quantile(draws, [0.5 * alpha, 1.0 - 0.5 * alpha])
    return float(low), float(high)
