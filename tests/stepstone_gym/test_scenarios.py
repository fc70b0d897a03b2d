"""Scenario families: the difficulty envelopes, paper-jitter bounds, determinism, the env."""

import math

import numpy as np
import pytest

from stepstone_gym.envs.config import EnvConfig
from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.scenarios import (
    DIFFICULTIES,
    HALF_WIDTH,
    JITTER_DISTANCE,
    JITTER_PHASE,
    JITTER_RELATIVE,
    JITTER_TAU,
    LANDING_WINDOW,
    SCENARIOS,
    SHORT_STEP,
    WIDE_MAX_CHANGE,
    WIDE_RANGE,
    difficulty_config,
    make_stones,
    paper_jitter_stones,
    touchdown_summary,
    wide_stones,
)
from stepstone_gym.stones import (
    ConstantProfile,
    LinearProfile,
    RampProfile,
    RandomStoneConfig,
    SineProfile,
    StoneSequence,
    paper_stones,
    random_stones,
)

STEP = 0.425  # m, about the shipped gait's step
TOUCHDOWN = 0.473  # s, its step duration
DRAWS = 150


def _draws(difficulty: str, n: int = 10, seeds: int = DRAWS) -> list[StoneSequence]:
    return [make_stones("random", np.random.default_rng(seed), n, step_length=STEP,
                        difficulty=difficulty) for seed in range(seeds)]


@pytest.fixture(scope="module")
def samples():
    return {d: _draws(d) for d in DIFFICULTIES}


@pytest.mark.parametrize("difficulty", DIFFICULTIES)
def test_every_stone_stays_in_its_difficulty_envelope(samples, difficulty):
    """Over the landing window: centre within the spread of the long or short centre,
    speed within the peak speed."""
    config = difficulty_config(difficulty, STEP)
    taus = np.linspace(*LANDING_WINDOW, 201)
    centres = (STEP, SHORT_STEP) if config.short_share > 0 else (STEP,)
    for stones in samples[difficulty]:
        assert stones.half_widths == (HALF_WIDTH,) * len(stones)
        for profile in stones.steps:
            values, rates = profile.value(taus), profile.rate(taus)
            dev = min(np.max(np.abs(values - c)) for c in centres)
            assert dev <= config.max_deviation + 1e-12
            assert np.max(np.abs(rates)) <= config.max_rate + 1e-12


def test_easy_stones_all_hold_the_shipped_step_early_or_late(samples):
    """Easy: the gait's own step lies in every window anywhere in the landing window."""
    taus = np.linspace(*LANDING_WINDOW, 201)
    for stones in samples["easy"]:
        for profile in stones.steps:
            assert np.all(np.abs(profile.value(taus) - STEP) <= HALF_WIDTH + 1e-12)


def test_the_difficulties_grade_spread_speed_and_short_stones(samples):
    summaries = {d: [touchdown_summary(s, STEP, TOUCHDOWN) for s in samples[d]]
                 for d in DIFFICULTIES}
    spread = {d: np.std(np.concatenate([t.centres for t in ts])) for d, ts in summaries.items()}
    speed = {d: np.percentile(np.concatenate([t.speeds for t in ts]), 90)
             for d, ts in summaries.items()}
    share = {d: np.mean([t.short_share for t in ts]) for d, ts in summaries.items()}
    run = {d: np.mean([t.longest_short_run for t in ts]) for d, ts in summaries.items()}
    assert spread["easy"] < spread["medium"] < spread["hard"]
    assert speed["easy"] < speed["medium"] < speed["hard"]
    assert share["easy"] == 0.0 and run["easy"] == 0.0
    # 1500 stones: the share is within a few standard errors of the configured one.
    assert share["medium"] == pytest.approx(1 / 3, abs=0.05)
    assert share["hard"] == pytest.approx(0.5, abs=0.06)
    assert run["medium"] < run["hard"]
    # Paper-like speeds: some medium stones, more hard ones, none easy.
    fast = {d: np.mean(np.concatenate([t.speeds for t in ts]) > 0.3)
            for d, ts in summaries.items()}
    assert fast["easy"] == 0.0 < fast["medium"] < fast["hard"]


def test_short_labels_persist_as_a_markov_chain():
    """Runs of short stones last 1 / ((1 - s)(1 - rho)) stones on average."""
    config = RandomStoneConfig(nominal=0.425, short_share=0.5, short_offset=0.1,
                               short_persistence=0.5, max_deviation=0.0, max_rate=0.0)
    stones = random_stones(np.random.default_rng(0), 4000, config)
    short = np.array([p.value(0.4) < 0.4 for p in stones.steps])
    starts = np.flatnonzero(short[1:] & ~short[:-1]) + 1
    ends = np.flatnonzero(~short[1:] & short[:-1]) + 1
    runs = [e - s for s, e in zip(starts, ends[ends > starts[0]], strict=False)]
    assert short.mean() == pytest.approx(0.5, abs=0.05)
    assert np.mean(runs) == pytest.approx(4.0, rel=0.15)


def test_without_short_stones_the_draws_are_unchanged():
    """short_share 0 draws no label: the same stones as a configuration without the fields."""
    plain = random_stones(np.random.default_rng(5), 12, RandomStoneConfig())
    same = random_stones(np.random.default_rng(5), 12, RandomStoneConfig(short_offset=0.1))
    assert plain == same


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"short_share": 1.5}, "short_share must be in"),
    ({"short_share": -0.1}, "short_share must be in"),
    ({"short_offset": 0.5}, "short_offset must be in"),
    ({"short_persistence": 1.0}, "short_persistence must be in"),
    ({"short_share": float("nan")}, "short_share must be finite"),
])
def test_short_stone_fields_are_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomStoneConfig(**kwargs)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_same_seed_same_stones(scenario):
    a = make_stones(scenario, np.random.default_rng(11), 6, step_length=STEP, difficulty="hard")
    b = make_stones(scenario, np.random.default_rng(11), 6, step_length=STEP, difficulty="hard")
    c = make_stones(scenario, np.random.default_rng(12), 6, step_length=STEP, difficulty="hard")
    assert a == b and len(a) == 6
    assert (a != c) == (scenario in ("paper-jitter", "random", "wide", "wide-static"))


def test_paper_and_static_families():
    assert make_stones("paper", None, 10, step_length=STEP) == paper_stones()
    static = make_stones("static", None, 3, step_length=0.41)
    assert static.steps == (ConstantProfile(0.41),) * 3 and static.half_widths == (0.025,) * 3


def _check_jitter(original, jittered):
    assert type(jittered) is type(original)
    if isinstance(original, ConstantProfile):
        assert abs(jittered.level - original.level) <= JITTER_DISTANCE
    elif isinstance(original, LinearProfile):
        assert abs(jittered.offset - original.offset) <= JITTER_DISTANCE
        assert abs(jittered.slope / original.slope - 1.0) <= JITTER_RELATIVE
    elif isinstance(original, SineProfile):
        assert abs(jittered.offset - original.offset) <= JITTER_DISTANCE
        assert abs(jittered.amplitude / original.amplitude - 1.0) <= JITTER_RELATIVE
        assert abs(jittered.omega / original.omega - 1.0) <= JITTER_RELATIVE
        assert abs(jittered.phase - original.phase) <= JITTER_PHASE
    else:
        assert len(jittered.knots) == len(original.knots)
        for (t0, v0), (t1, v1) in zip(original.knots, jittered.knots, strict=True):
            assert abs(t1 - t0) <= JITTER_TAU and abs(v1 - v0) <= JITTER_DISTANCE
        taus = [t for t, _ in jittered.knots]
        assert all(b > a for a, b in zip(taus, taus[1:], strict=False))


def test_paper_jitter_stays_within_its_bounds_and_keeps_ramps_ordered():
    paper = paper_stones()
    seen = set()
    for seed in range(200):
        stones = paper_jitter_stones(np.random.default_rng(seed), 10)
        assert stones.half_widths == paper.half_widths
        for original, jittered in zip(paper.steps, stones.steps, strict=True):
            _check_jitter(original, jittered)
        seen.add(stones.steps[3].slope)
    assert len(seen) == 200  # every draw differs


def test_jitter_never_lets_close_ramp_knots_cross():
    """Knots 0.01 s apart (closer than twice JITTER_TAU) stay ordered."""
    from stepstone_gym.scenarios import jitter_profile

    ramp = RampProfile(knots=((0.1, 0.3), (0.11, 0.35), (0.3, 0.4)))
    for seed in range(300):
        knots = jitter_profile(np.random.default_rng(seed), ramp).knots
        assert knots[0][0] < knots[1][0] < knots[2][0]


@pytest.mark.parametrize(("call", "match"), [
    (lambda: make_stones("stairs", None, 3, step_length=STEP), "scenario must be one of"),
    (lambda: make_stones("random", np.random.default_rng(0), 3, step_length=STEP,
                         difficulty="brutal"), "difficulty must be one of"),
    (lambda: make_stones("paper-jitter", np.random.default_rng(0), 11, step_length=STEP),
     "n must be <= 10"),
    (lambda: make_stones("static", None, 0, step_length=STEP), "n must be >= 1"),
    (lambda: difficulty_config("medium", 0.35), "step_length must be > 0.36"),
])
def test_bad_arguments_are_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_touchdown_summary_counts_short_stones_and_runs():
    centres = (0.425, 0.39, 0.38, 0.42, 0.36, 0.37, 0.35, 0.43)
    stones = StoneSequence(steps=tuple(ConstantProfile(c) for c in centres),
                           half_widths=(0.025,) * len(centres))
    summary = touchdown_summary(stones, 0.425, 0.47)
    assert summary.short.tolist() == [False, True, True, False, True, True, True, False]
    assert summary.short_share == pytest.approx(5 / 8)
    assert summary.longest_short_run == 3
    assert np.all(summary.speeds == 0.0)
    moving = StoneSequence(steps=(LinearProfile(0.3, -0.4),), half_widths=(0.025,))
    assert touchdown_summary(moving, 0.425, 0.5).speeds[0] == pytest.approx(0.4)


def test_the_env_draws_its_difficulty_around_its_gait():
    env = RabbitStonesEnv(physics="hybrid", scenario="random", difficulty="easy", n_stones=5)
    for seed in range(5):
        env.reset(seed=seed)
        centres = [p.value(TOUCHDOWN) for p in env.stones.steps]
        assert np.all(np.abs(np.array(centres) - env.gait_step_length) <= 0.02 + 1e-12)
    env.reset(seed=3)
    first = env.stones
    env.reset(seed=3)
    assert env.stones == first


def test_the_env_redraws_paper_jitter_and_keeps_the_paper_fixed():
    jitter = RabbitStonesEnv(physics="hybrid", scenario="paper-jitter", n_stones=4)
    jitter.reset(seed=0)
    a = jitter.stones
    jitter.reset(seed=1)
    assert a != jitter.stones and len(a) == 4
    paper = RabbitStonesEnv(physics="hybrid", scenario="paper")
    paper.reset(seed=0)
    assert paper.stones == paper_stones()


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"difficulty": "brutal"}, "difficulty must be one of"),
    ({"scenario": "paper-jitter", "n_stones": 11}, "'paper-jitter' has 10 stones"),
    ({"scenario": "paper-jitter", "n_stones": None}, "'paper-jitter' has 10 stones"),
])
def test_env_config_checks_the_new_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


def test_unbounded_random_stones_keep_growing_from_the_difficulty():
    env = RabbitStonesEnv(physics="hybrid", scenario="random", difficulty="hard", n_stones=None)
    env.reset(seed=0)
    grown = env.task.extended(env.np_random, env.stones)
    assert len(grown) == 2 * len(env.stones)
    assert all(math.isfinite(p.value(0.5)) for p in grown.steps)


def test_wide_stones_walk_the_family_range_in_bounded_changes():
    lo, hi = WIDE_RANGE
    for seed in range(20):
        still = wide_stones(np.random.default_rng(seed), 30, 0.425, moving=False)
        c = np.array([p.value(0.0) for p in still.steps])
        assert np.all((c >= lo) & (c <= hi))
        assert abs(c[0] - 0.425) <= WIDE_MAX_CHANGE
        assert np.all(np.abs(np.diff(c)) <= WIDE_MAX_CHANGE)
        assert np.all(np.asarray(still.half_widths) == HALF_WIDTH)
        moving = wide_stones(np.random.default_rng(seed), 30, 0.425)
        tau = np.linspace(*LANDING_WINDOW, 15)
        v = np.array([[p.value(t) for t in tau] for p in moving.steps])
        r = np.array([[p.rate(t) for t in tau] for p in moving.steps])
        assert np.all((v >= lo - 0.025 - 1e-9) & (v <= hi + 0.025 + 1e-9))
        assert np.abs(r).max() <= 0.35 + 1e-9
    # Over many draws the centres reach both ends of the range.
    c = np.concatenate([[p.value(0.0) for p in wide_stones(np.random.default_rng(s), 30,
                                                             0.425, moving=False).steps]
                        for s in range(20)])
    assert c.min() < lo + 0.02 and c.max() > hi - 0.02
