"""Predictive authority (safety_filter.filter.predictive): the verifier and the filter's blocks."""

import numpy as np
import pytest

from agents.envs import make_env
from agents.factory import make_agent
from safety_filter import FilterConfig, HZDConfig, RabbitSafetyFilter
from safety_filter.filter.authority import PredictiveConfig
from safety_filter.filter.predictive import OPEN_TUBE
from safety_filter.rabbit import fastpath
from safety_filter.rabbit.library import step_rollout


def predictive_env(payload_kg=None, difficulty="hard", hold="action", verify_ticks=10,
                   **kwargs):
    """A filtered hybrid env with predictive authority (payload fixed when given)."""
    extra = {"payload_range": (0.0, 15.0)} if payload_kg is None else {"payload_kg": payload_kg}
    config = FilterConfig(authority=PredictiveConfig(hold=hold, verify_ticks=verify_ticks))
    return make_env("hybrid", scenario="random", difficulty=difficulty, filter_on=True,
                    filter_config=config, **extra, **kwargs)


@pytest.mark.parametrize("kwargs", [
    {"authority": "predictive", "compiled": False},
    {"authority": "predictive", "backup": HZDConfig.paper(bounds="calibrated")},
    {"authority": "predictive", "fallback": "hzd"},
    {"authority": "sometimes"},
])
def test_config_rejects_what_predictive_authority_cannot_run(kwargs):
    with pytest.raises(ValueError):
        FilterConfig(**kwargs)


@pytest.mark.parametrize("kwargs", [
    {"verify_ticks": 0}, {"verify_stones": 1.5}, {"hold": "torque"}, {"hold_tol": 0.0},
    {"accept": "maybe"}, {"margin": -0.01}, {"margin": float("nan")}, {"margin": True},
])
def test_predictive_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        PredictiveConfig(**kwargs)


def test_the_compiled_tick_adds_the_backups_torque_to_a_held_deviation():
    """deviation=True: the filter QP pulls toward the backup's torque of the tick plus the
    deviation, the same solution as the torque itself passed without the flag."""
    env = predictive_env(hold="deviation", n_stones=3)
    obs, _ = env.reset(seed=2)
    flt = env.filter
    flt.filter(obs, np.zeros(4))
    d = flt.layout.decode(obs)
    ctrl, fast = flt.library.controller, flt.compiled_qp
    q, qd, stance = np.array(d.q, dtype=float), np.array(d.qd, dtype=float), int(d.stance)
    window, W = ctrl.window_tuple(d.window), np.ones(4)
    delta = np.array([8.0, -5.0, 3.0, -2.0])
    u_b = ctrl.control(d.q, d.qd, d.stance, d.window).u

    def solve(u, deviation):
        code_b, code_f, _ = fast.tick(ctrl, q, qd, stance, window, u, W, OPEN_TUBE, deviation)
        assert (code_b, code_f) == (fastpath.OPTIMAL, fastpath.OPTIMAL)
        return fast.result(0.0).u

    as_torque = solve(u_b + delta, False)
    np.testing.assert_allclose(solve(delta, True), as_torque, atol=1e-7)
    assert np.max(np.abs(solve(delta, False) - as_torque)) > 1.0   # the flag matters


def test_a_zero_deviation_block_scores_the_backups_own_closed_loop():
    """A block holding the backup's torque is the backup: the verifier's score is the
    planner's rollouts of the step's gait and the plan's next gait (to round-off: the
    filter's QP returns the backup's torque to its tolerance)."""
    env = predictive_env(hold="deviation", n_stones=6)
    obs, _ = env.reset(seed=4)
    flt = env.filter
    flt.filter(obs, np.zeros(4))  # the first tick plans step 0
    lib, d = flt.library, flt.layout.decode(obs)
    verifier = flt.authority.verifier
    W = np.ones(4)
    score = verifier.score(d.q, d.qd, d.stance, d.tau, flt.stones, np.zeros(4), True, 10, W)
    gait, gait2 = lib.active, verifier.next_gait()
    rollout = step_rollout(lib.plan_controllers[0])
    assert verifier.verify_stones == lib.planner.horizon  # the default
    expected = np.inf
    for sim, ctrls in zip(lib.simulators, lib.plan_controllers, strict=True):
        sim.reset(d.q, d.qd, d.stance)
        sim.t = d.tau
        for j in range(verifier.verify_stones):
            expected = min(expected, rollout(ctrls[gait if j == 0 else gait2], sim, flt.stones,
                                             j, lib.planner))
    assert score == pytest.approx(expected, abs=1e-6)
    assert score >= 0.0  # a step the backup lands: the policy gets its block
    # the backup alone (no policy tick) scores the same
    alone = verifier.score(d.q, d.qd, d.stance, d.tau, flt.stones, np.zeros(4), True, 0, W)
    assert alone == pytest.approx(expected, abs=1e-6)


def test_a_harmful_block_is_rejected_and_the_backup_applied():
    """Full torque on every joint for 0.1 s cannot be followed by a landing."""
    env = predictive_env(n_stones=6, verify_ticks=100)
    obs, _ = env.reset(seed=4)
    res = env.filter.filter(obs, np.ones(4))
    assert res.verified is False and res.fallback_used == "backup"
    assert res.verify_score < 0.0
    backup = env.filter.library.controller
    assert res.intervened and np.all(np.abs(res.u) <= backup.config.u_max + 1e-9)


def test_a_rejected_block_is_not_an_error_with_fallback_raise():
    """fallback="raise" raises where no safe action is usable, not where the backup's
    own (optimal) torque replaces a rejected block."""
    env = predictive_env(n_stones=6, verify_ticks=100)
    obs, _ = env.reset(seed=4)
    flt = RabbitSafetyFilter(FilterConfig(authority=PredictiveConfig(verify_ticks=100),
                                          fallback="raise"))
    flt.reset(env.unwrapped.stones)
    res = flt.filter(obs, np.ones(4))
    assert res.verified is False and res.certified and res.fallback_used == "backup"


def test_blocks_are_committed_and_checks_bounded():
    """One check per verify_ticks ticks at most; a verified block runs its ticks with
    the verified deviation even where the policy changes its own."""
    flt = RabbitSafetyFilter(FilterConfig(authority=PredictiveConfig(
        verify_ticks=5, hold="deviation", accept="lands")))
    env = make_env("hybrid", scenario="static", payload_kg=0.0, n_stones=4)
    obs, _ = env.reset(seed=0)
    flt.reset(env.unwrapped.stones)
    base = make_agent("hzd-library", preview=env.unwrapped.layout.preview)  # the backup's torque
    base.reset()
    calls = []  # the blocks' checks (not the backup's own score, n_ticks = 0)
    score = flt.authority.verifier.score
    flt.authority.verifier.score = lambda *a, **k: (
        k["n_ticks"] > 0 and calls.append(len(calls))) or score(*a, **k)
    results = []
    for k in range(15):
        u_base, _ = base.predict(obs)
        deviation = 0.05 if k == 2 else 0.0  # the policy changes what it holds at tick 2
        results.append(flt.filter(obs, np.asarray(u_base, float) + deviation))
        obs, *_ = env.step(results[-1].action)
    assert len(calls) == 3  # ticks 0, 5 and 10
    assert all(r.verified for r in results)
    assert [r.intervened for r in results[:4]] == [False, False, True, False]
    np.testing.assert_allclose(results[2].u, results[2].u_des - 0.05 * 150.0, atol=1e-3)


@pytest.mark.parametrize(("accept", "block_scores", "accepted"), [
    # the backup's own score is 0.05 m; the blocks score below it, then above 0.01 m
    ("ratchet", (0.03, 0.02), (False, False)),
    ("margin", (0.03, 0.02), (True, True)),
    ("lands", (0.03, 0.02), (True, True)),
    # below the margin: the margin rule falls no further, "lands" down to 0
    ("margin", (0.03, 0.004), (True, False)),
    ("lands", (0.03, 0.004), (True, True)),
])
def test_the_acceptance_rules_floors(accept, block_scores, accepted):
    """The rules of PredictiveConfig.accept on given scores (the verifier's own scoring
    is tested above): the ratchet refuses any fall of the verified margin within a step,
    the margin rule a fall below min(backup's score, margin), "lands" a score below 0."""
    flt = RabbitSafetyFilter(FilterConfig(authority=PredictiveConfig(
        verify_ticks=1, hold="deviation", accept=accept, margin=0.01)))
    env = make_env("hybrid", scenario="static", payload_kg=0.0, n_stones=4)
    obs, _ = env.reset(seed=0)
    flt.reset(env.unwrapped.stones)
    blocks = iter(block_scores)
    flt.authority.verifier.score = lambda *a, **k: 0.05 if k["n_ticks"] == 0 else next(blocks)
    got = [flt.filter(obs, np.zeros(4)).verified,  # the backup's score, then block 1's
           flt.filter(obs, np.full(4, 0.01)).verified]  # a changed deviation: block 2
    assert tuple(got) == accepted


def test_the_library_through_predictive_authority_walks_as_through_the_tube():
    """The library agent is the backup: its zero deviation is verified or backed up, and
    either way the torque applied is its own (the baseline is the same under both)."""
    torques = []
    for config in (FilterConfig(), FilterConfig(authority=PredictiveConfig(hold="deviation"))):
        env = make_env("hybrid", scenario="random", difficulty="medium", n_stones=3,
                       filter_on=True, filter_config=config)
        agent = make_agent("hzd-library", preview=env.unwrapped.layout.preview)
        obs, _ = env.reset(seed=2)
        agent.reset()
        applied = []
        for _ in range(700):  # two steps
            action, _ = agent.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            applied.append(info["filter"]["action"])
            assert not (terminated or truncated)
        torques.append(np.array(applied))
    np.testing.assert_allclose(torques[0], torques[1], atol=1e-6)


@pytest.mark.slow
def test_steps_with_a_certified_plan_land_whatever_the_policy_falsification():
    """The recursion of the module docstring on the model itself (payload at an end of
    the declared set, hybrid physics): a step whose backup plan was certified at its
    start lands in its window under random held torques through the filter. A verifier
    that accepted unverified blocks would let these torques through and fail here."""
    env = predictive_env(payload_kg=15.0, n_stones=6, max_seconds=5.0, reset_noise_scale=0.05)
    rng = np.random.default_rng(0)
    certified_steps = verified = ticks = 0
    scores = []  # the accepted blocks' scores in the step
    for episode in range(3):
        obs, _ = env.reset(seed=100 + episode)
        lib = env.filter.library
        step_certified = None
        k = 0
        while True:
            if k % 10 == 0:
                a = rng.uniform(-1.0, 1.0, 4)
            steps = len(lib.choices)
            obs, _, terminated, truncated, info = env.step(a)
            k += 1
            verified += bool(info["filter"]["verified"])
            if len(lib.choices) != steps:  # a step starts
                # "ratchet": no accepted block lowered the verified margin in a step
                assert all(y >= x - 1e-6 for x, y in zip(scores, scores[1:], strict=False))
                scores = []
                plan = lib.scores[-1]
                step_certified = bool(np.any(plan >= 0.0))  # NaN: not simulated
            if info["filter"]["verified"]:
                scores.append(info["filter"]["verify_score"])
            if info["touchdown"] or terminated:
                if step_certified:
                    certified_steps += 1
                    assert info["termination"] in (None, "success"), (episode, info["step_index"])
                    assert info["landing_margin"] is None or info["landing_margin"] >= 0.0
            if terminated or truncated:
                break
        ticks += k
    assert certified_steps >= 10
    # Not vacuous: blocks of random torques were accepted (ten blocks at least; random
    # torques seldom keep the ratchet's margin: 661 of 7621 ticks when this was written).
    assert 100 <= verified < ticks
