"""The RABBIT safety-filter wrapper (safety_filter.filter.wrapper) on RabbitStones-v1."""

from dataclasses import replace

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from agents import HZDAgent
from safety_filter import (
    FilterConfig,
    FilterResult,
    RabbitSafetyFilter,
    SafetyFilterWrapper,
)
from safety_filter.core.robust_qp import FilterStatus
from safety_filter.exceptions import CertificateMismatchError, SolverError
from safety_filter.filter.authority import ROW_NAMES, PointwiseConfig, TubeConfig
from safety_filter.filter.wrapper import PAPER_BACKUP
from safety_filter.rabbit.controller import HZDConfig
from safety_filter.rabbit.rows import ConstraintSettings, io_map
from stepstone_gym.model import GRAVITY, RabbitModel
from stepstone_gym.stones import static_stones

INFO_KEYS = {"action", "intervened", "delta_u_norm", "status", "certified", "slacks",
             "active", "margins", "solve_time_s", "fallback_used", "reference_gait", "V",
             "verified", "verify_score", "uncertified_reason", "plan_verified",
             "intervention_rate"}


def make_env(**kwargs):
    return gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid", disable_env_checker=True,
                          **kwargs)


@pytest.fixture(scope="module")
def nominal_env():
    """No payload, no reset noise, generous (+/- 0.2 m) static stones."""
    return make_env(stones=static_stones(3, 0.425, 0.2), payload_range=(0.0, 0.0),
                    reset_noise_scale=0.0)


@pytest.fixture(scope="module")
def default_filter():
    return RabbitSafetyFilter()


def nominal_torque(flt, obs):
    """u* of the filter's own IO linearization: the reference gait's torque, N m."""
    d = flt.layout.decode(obs)
    ctrl = flt.library.controller
    sd = ctrl.model.stance_dynamics(d.q, d.qd, d.stance)
    return io_map(sd, ctrl.gait, d.q, d.qd)[2]


# --- configuration ----------------------------------------------------------------------


def test_config_defaults_follow_the_constraint_settings():
    cfg = FilterConfig()
    s, b = ConstraintSettings(), cfg.backup
    assert (b.gamma1, b.gamma, b.R1, b.R2, b.k_f) == (s.gamma1, s.gamma, s.R1, s.R2, s.k_f)
    assert cfg.weights == (1.0, 1.0, 1.0, 1.0) and b.u_max == 150.0
    assert (cfg.authority, b.bounds, b.declared_payload_kg) == (TubeConfig(), "certified",
                                                                (0.0, 15.0))
    assert (b.robust, b.footstep, b.contact, b.torque, b.use_clf) == (True,) * 5
    assert b.contact_model is None and not cfg.calibrated  # the physics' own contact
    assert cfg.fallback == "backup"
    assert (PointwiseConfig().stability, PointwiseConfig().infeasible_policy) == ("off", "relax")
    assert (cfg.authority.level, cfg.authority.torque) == (0.5, 150.0)
    assert FilterConfig(weights=np.array([1, 2, 3, 4])).weights == (1.0, 2.0, 3.0, 4.0)


@pytest.mark.parametrize("kwargs", [
    {"weights": (1.0, 1.0, 1.0)}, {"weights": (1.0, 0.0, 1.0, 1.0)},
    {"weights": (1.0, np.nan, 1.0, 1.0)}, {"fallback": "zero"},
    {"authority": "strict"}, {"authority": 0.5}, {"on_mismatch": "ignore"},
    {"backup": "paper"}, {"backup": None}, {"intervention_tol": 0.0}, {"compiled": 1},
])
def test_config_validation(kwargs):
    with pytest.raises(ValueError) as err:
        FilterConfig(**kwargs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("changes", [
    {"u_max": 200.0}, {"u_max": -1.0}, {"gamma": 0.0}, {"R2": np.nan}, {"k_f": True},
    {"delta_N_ratio": 1.5}, {"robust": 1}, {"bounds": "guessed"},
    {"declared_payload_kg": (5.0, 1.0)}, {"declared_payload_kg": (-1.0, 1.0)},
    {"footstep": False}, {"use_clf": False}, {"infeasible_policy": "raise"},
])
def test_the_backup_settings_are_validated_where_they_nest(changes):
    """A bad value of the nested backup config: refused by HZDConfig or by FilterConfig."""
    with pytest.raises(ValueError) as err:
        FilterConfig(backup=replace(PAPER_BACKUP, **changes))
    assert "\n" not in str(err.value)


def test_the_filter_uses_its_backup_config_as_it_is(default_filter):
    """No field copied: the backup controllers hold the filter's own backup settings."""
    backup = replace(PAPER_BACKUP, epsilon=0.04, gamma=80.0)
    flt = RabbitSafetyFilter(FilterConfig(backup=backup))
    assert all(c.config is backup for c in flt.library.controllers)
    assert flt.library.controllers[0].clf.epsilon == 0.04
    assert default_filter.library.controllers[0].config is default_filter.config.backup


def test_delta_N_uses_the_heaviest_declared_robot(default_filter):
    assert default_filter.config.backup.declared_payload_kg == (0.0, 15.0)
    assert default_filter.delta_N == pytest.approx(0.1 * (RabbitModel().mass + 15.0) * GRAVITY)
    heavier = RabbitSafetyFilter(FilterConfig(
        backup=replace(PAPER_BACKUP, declared_payload_kg=(0.0, 25.0))))
    assert heavier.delta_N == pytest.approx(0.1 * (RabbitModel().mass + 25.0) * GRAVITY)


# --- the pure filter --------------------------------------------------------------------


def test_safe_u_des_passes_unchanged(nominal_env):
    """Pointwise mode, the nominal gait with generous windows: its own torque passes."""
    flt = RabbitSafetyFilter(FilterConfig(authority="pointwise"),
                             layout=nominal_env.unwrapped.layout)
    obs, _ = nominal_env.reset(seed=0)
    flt.reset()
    for _ in range(300):
        u_des = nominal_torque(flt, obs) / 150.0
        res = flt.filter(obs, u_des)
        assert isinstance(res, FilterResult)
        assert res.status is FilterStatus.OPTIMAL and res.fallback_used is None
        assert res.certified
        assert not res.intervened and res.active == ()
        np.testing.assert_allclose(res.action, u_des, rtol=0, atol=1e-9)
        assert min(float(np.min(m)) for m in res.margins.values()) > 1.0
        h1, h2, B1, B2 = res.barriers
        assert min(h1, h2, B1, B2) > 0.0
        obs, *_ = nominal_env.step(res.action)


def test_the_backup_controllers_own_action_passes_the_invariant_filter(nominal_env):
    """Invariant mode: the paper's robust controller (the backup's gait) is not overridden."""
    flt = RabbitSafetyFilter(layout=nominal_env.unwrapped.layout)
    agent = HZDAgent()
    obs, _ = nominal_env.reset(seed=0)
    flt.reset(nominal_env.unwrapped.stones)
    for _ in range(300):
        u_des, _ = agent.predict(obs)
        res = flt.filter(obs, u_des)
        assert res.reference_gait == 0 and res.fallback_used is None and res.certified
        assert res.delta_u_norm < 1e-3 * 150.0, res.delta_u_norm
        obs, *_ = nominal_env.step(res.action)


def test_unsafe_u_des_is_modified_and_reported(default_filter, nominal_env):
    obs, _ = nominal_env.reset(seed=0)
    for _ in range(50):
        obs, *_ = nominal_env.step(nominal_torque(default_filter, obs) / 150.0)
    u_des = np.array([-1.0, 1.0, -1.0, 1.0])
    res = default_filter.filter(obs, u_des)
    assert res.intervened and res.delta_u_norm > 1.0
    assert res.delta_u_norm == pytest.approx(np.linalg.norm(res.u - 150.0 * u_des))
    np.testing.assert_allclose(res.u_des, 150.0 * u_des)
    np.testing.assert_allclose(res.action, res.u / 150.0)
    assert set(res.active) <= {name for names in ROW_NAMES.values() for name in names}
    assert res.active, "a modified command ends on a constraint"
    assert res.solve_time_s > 0 and res.filter_time_s >= res.solve_time_s
    assert res.iterations >= 1


@pytest.mark.parametrize("u_des", [np.zeros(3), np.zeros((4, 1)), np.zeros((2, 4)), 0.5,
                                   [0.0, np.nan, 0.0, 0.0], [0.0, 0.0, np.inf, 0.0]])
def test_bad_u_des_raises(default_filter, nominal_env, u_des):
    obs, _ = nominal_env.reset(seed=0)
    with pytest.raises(ValueError, match="u_des"):
        default_filter.filter(obs, u_des)


def test_bad_observation_raises(default_filter):
    with pytest.raises(ValueError, match="observation"):
        default_filter.filter(np.zeros(25), np.zeros(4))


class _BrokenBackend:
    """A backend whose every solve fails: the QP then FAILS even after relaxation."""

    def solve(self, *args, **kwargs):
        raise SolverError("broken on purpose")

    def cold_start(self):
        pass


@pytest.mark.parametrize("fallback", ["hzd", "passthrough", "raise"])
def test_pointwise_fallback_when_the_qp_fails(nominal_env, fallback):
    flt = RabbitSafetyFilter(FilterConfig(authority="pointwise", fallback=fallback))
    flt.qp._backend = _BrokenBackend()
    obs, _ = nominal_env.reset(seed=0)
    u_des = np.array([2.0, -0.5, 0.3, -3.0])  # beyond the actuators on two joints
    if fallback == "raise":
        with pytest.raises(SolverError):
            flt.filter(obs, u_des)
        return
    res = flt.filter(obs, u_des)
    assert res.status is FilterStatus.FAILED and res.fallback_used == fallback
    assert not res.certified
    expected = nominal_torque(flt, obs) if fallback == "hzd" else 150.0 * u_des
    np.testing.assert_allclose(res.u, np.clip(expected, -150.0, 150.0))
    assert res.intervened
    assert all(np.isnan(v).all() for v in res.slacks.values())


def test_invariant_filter_applies_the_backup_when_its_qp_fails(nominal_env):
    """Never the raw policy action: the backup controller's torque, reported."""
    flt = RabbitSafetyFilter(FilterConfig(compiled=False))  # the Python QP's backend breaks
    flt.qp._backend = _BrokenBackend()
    obs, _ = nominal_env.reset(seed=0)
    flt.reset(nominal_env.unwrapped.stones)
    u_des = np.array([1.0, -1.0, 1.0, -1.0])
    res = flt.filter(obs, u_des)
    d = flt.layout.decode(obs)
    backup = flt.library.controller.control(d.q, d.qd, d.stance, d.window)
    assert res.fallback_used == "backup" and res.status is backup.qp.status
    np.testing.assert_allclose(res.u, backup.u, atol=1e-6)
    assert res.certified is (backup.qp.status is FilterStatus.OPTIMAL)
    assert res.intervened and not np.allclose(res.u, 150.0 * u_des)


def _filtered_results(compiled, seed, ticks, difficulty, policy):
    """FilterResults of a policy on random stones: ``"bang_bang"`` holds each +-1 action
    50 ticks, ``"uniform"`` draws every tick in [-1, 1]."""
    env = SafetyFilterWrapper(make_env(scenario="random", difficulty=difficulty),
                              FilterConfig(compiled=compiled))
    assert (env.filter.compiled_qp is not None) is compiled
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    results = []
    for k in range(ticks):
        if policy == "uniform":
            a = rng.uniform(-1.0, 1.0, 4)
        elif k % 50 == 0:
            a = np.sign(rng.uniform(-1.0, 1.0, 4))
        _, _, terminated, truncated, _ = env.step(a)
        results.append(env.last_result)
        if terminated or truncated:
            break
    return results


@pytest.mark.parametrize(("seed", "difficulty", "policy", "with_fallbacks"),
                         [(3, "hard", "bang_bang", True), (0, "medium", "uniform", False)])
def test_compiled_filter_gives_the_python_paths_results_to_the_bit(seed, difficulty, policy,
                                                                   with_fallbacks):
    """fastpath.filter_tick against the Python path: every field of every tick.

    The hard episode has ticks where the backup's QP relaxes (the backup's action
    applied) and ticks where the filter's QP is solved.
    """
    compiled, python = (_filtered_results(c, seed, 3000, difficulty, policy)
                        for c in (True, False))
    assert len(compiled) == len(python)
    if with_fallbacks:
        assert 0 < sum(r.fallback_used == "backup" for r in compiled) < len(compiled)
    for k, (a, b) in enumerate(zip(compiled, python, strict=True)):
        for name in ("action", "u", "u_des"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert (a.status, a.certified, a.fallback_used, a.active, a.iterations,
                a.reference_gait, a.intervened, a.delta_u_norm) == (
            b.status, b.certified, b.fallback_used, b.active, b.iterations,
            b.reference_gait, b.intervened, b.delta_u_norm), k
        assert a.V == b.V and a.barriers == b.barriers, k
        assert a.margins.keys() == b.margins.keys() and a.slacks.keys() == b.slacks.keys()
        for key in a.margins:
            np.testing.assert_array_equal(a.margins[key], b.margins[key], err_msg=key)
        for key in a.slacks:
            np.testing.assert_array_equal(a.slacks[key], b.slacks[key], err_msg=key)


def test_calibrated_bounds_are_never_certified(nominal_env):
    flt = RabbitSafetyFilter(FilterConfig(backup=HZDConfig.paper(bounds="calibrated")))
    obs, _ = nominal_env.reset(seed=0)
    flt.reset(nominal_env.unwrapped.stones)
    res = flt.filter(obs, np.zeros(4))
    assert res.status is FilterStatus.OPTIMAL and not res.certified


# --- the wrapper ------------------------------------------------------------------------


def test_wrapper_runs_with_defaults_on_hybrid():
    env = SafetyFilterWrapper(make_env())
    assert env.action_space == env.env.action_space
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4))
    rng = np.random.default_rng(0)
    for episode in range(2):
        env.reset(seed=episode)
        interventions = 0
        for k in range(200):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 4))
            f = info["filter"]
            assert set(f) == INFO_KEYS
            assert f["status"] in {s.value for s in FilterStatus}
            assert f["fallback_used"] in (None, "backup")
            assert f["reference_gait"] in (0, 1, 2)
            interventions += f["intervened"]
            assert f["intervention_rate"] == pytest.approx(interventions / (k + 1))
            assert info["cost_breakdown"]["torque"] == 0.0
            assert env.last_result.intervened == f["intervened"]
            np.testing.assert_array_equal(f["action"], env.last_result.action)
            if terminated or truncated:
                break
    assert env.filter_time_s > 0
    with pytest.raises(ValueError, match="u_des"):
        env.step(np.zeros(5))


def test_each_step_says_whether_its_backup_plan_lands_what_it_previews():
    """Paper stones, random torques: every step's plan is verified at its start, and a
    step planned on stones no gait can land (far beyond every step) says it is not."""
    env = SafetyFilterWrapper(make_env(scenario="paper"))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(1500):
        obs, *_, info = env.step(rng.uniform(-1, 1, 4))
        seen.add(info["filter"]["plan_verified"])
    assert seen == {True}
    lib = env.filter.library
    d = env.unwrapped.layout.decode(obs)
    lib.start_step(static_stones(12, 1.2), d.q, d.qd, d.stance)
    assert lib.plan_verified is False


@pytest.mark.slow
def test_the_family_backup_keeps_the_guarantee_and_says_where_it_has_no_plan():
    """FilterConfig(gaits="family"): the gait family's members as the backup, planned on
    the nearest three. Random torques through it on wide stones: every certified tick
    is safe and every all-certified step lands (checked tick by tick in ``_rollout``),
    and an episode that does not reach the last stone is never silent: some tick was
    uncertified or read ``plan_verified=False``."""
    env = SafetyFilterWrapper(make_env(scenario="wide-static"), FilterConfig(gaits="family"))
    assert len(env.filter.library.entries) > 10
    with pytest.raises(ValueError, match="calibrated"):
        FilterConfig(gaits="family", backup=HZDConfig.paper(bounds="calibrated"))
    for seed in (0, 1):
        counts = _rollout(env, "random", seed)
        assert counts["landings"] > 0, counts
        if not counts["success"]:
            assert counts["unverified"] > 0 or counts["certified"] < counts["ticks"], counts


def test_wrapper_reads_the_observe_payload_layout():
    env = SafetyFilterWrapper(make_env(observe_payload=True))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (68,) and env.filter.layout.size == 68
    _, _, _, _, info = env.step(np.zeros(4))
    assert set(info["filter"]) == INFO_KEYS


def test_wrapper_refuses_other_environments():
    with pytest.raises(ValueError, match="RabbitStones"):
        SafetyFilterWrapper(gymnasium.make("Pendulum-v1"))


# --- an episode is a function of its seed -----------------------------------------------


def _trace(env, seed, ticks):
    """Every observation and safe action of an episode under seeded random torques."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(ticks):
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 4))
        trace += [info["filter"]["action"], obs]
        if terminated or truncated:
            break
    return np.concatenate(trace)


@pytest.mark.parametrize(("config", "ticks"), [
    (FilterConfig(), 400), (FilterConfig(authority="predictive"), 150),
    (FilterConfig(authority="pointwise"), 400),
], ids=["tube", "predictive", "pointwise"])
def test_an_episode_after_others_is_a_fresh_filters_to_the_bit(config, ticks):
    """reset() leaves nothing of the earlier episodes (warm starts, plans, blocks).

    Before reset() started the filter's QP cold, the first safe action already differed.
    """
    used = SafetyFilterWrapper(make_env(scenario="paper"), config)
    for seed in (1, 2):
        _trace(used, seed, ticks)
    after = _trace(used, 3, ticks)
    fresh = _trace(SafetyFilterWrapper(make_env(scenario="paper"), config), 3, ticks)
    assert after.size == fresh.size
    np.testing.assert_array_equal(after, fresh)


# --- the certificate and the environment's settings -------------------------------------


@pytest.mark.parametrize(("env_kwargs", "gap"), [
    ({"payload_range": (16.0, 20.0)}, "payload_range"),
    ({"payload_range": (0.0, 15.5)}, "payload_range"),
    ({"payload_offset_range": (-0.02, 0.02)}, "payload_offset_range"),
    ({"friction": 0.6}, "friction 0.6"),
    ({"control_dt": 2e-3}, "control_dt"),
    ({"physics": "mujoco", "payload_range": (0.0, 20.0)}, "payload_range"),
    ({"physics": "mujoco", "friction": 0.7}, "friction 0.7"),
])
def test_the_wrapper_refuses_an_env_its_certificate_does_not_cover(env_kwargs, gap):
    with pytest.raises(CertificateMismatchError, match=gap) as err:
        SafetyFilterWrapper(gymnasium.make(stepstone_gym.ENV_ID, **{"physics": "hybrid",
                                                                    **env_kwargs}))
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)


def test_an_env_inside_the_certificate_is_certified():
    """Narrower payloads, more friction or a matching declared set are covered."""
    for env, config in [
        (make_env(payload_range=(2.0, 3.0), friction=1.0), FilterConfig()),
        (make_env(payload_range=(16.0, 20.0)), FilterConfig(
            backup=replace(PAPER_BACKUP, declared_payload_kg=(0.0, 20.0)))),
    ]:
        wrapped = SafetyFilterWrapper(env, config)
        assert wrapped.filter.uncertified_reason is None
        assert wrapped.filter.certificate_gaps(env.unwrapped.config) == ()
        wrapped.reset(seed=0)
        info = wrapped.step(np.zeros(4))[-1]["filter"]
        assert info["certified"] and info["uncertified_reason"] is None


def test_on_mujoco_no_tick_is_certified_and_the_filter_says_why():
    """MuJoCo's default env is filtered (not refused), but its soft contact is uncertified."""
    env = gymnasium.make(stepstone_gym.ENV_ID, physics="mujoco")
    wrapped = SafetyFilterWrapper(env)
    assert wrapped.filter.certificate_gaps(env.unwrapped.config) == ()
    wrapped.reset(seed=0)
    for _ in range(20):
        info = wrapped.step(np.zeros(4))[-1]["filter"]
        assert not info["certified"] and "soft contact" in info["uncertified_reason"]


def test_an_uncovered_env_runs_uncertified_when_told_and_is_filtered_the_same():
    """on_mismatch="uncertified": the same safe actions, none certified, the reason given."""
    env = make_env(scenario="paper", friction=0.6, payload_range=(16.0, 20.0))
    wrapped = SafetyFilterWrapper(env, FilterConfig(on_mismatch="uncertified"))
    bare = RabbitSafetyFilter(layout=env.unwrapped.layout)  # no env checked: trusts it
    obs, _ = wrapped.reset(seed=4)
    bare.reset(env.unwrapped.stones)
    rng = np.random.default_rng(4)
    bare_certified = 0
    for _ in range(300):
        action = rng.uniform(-1.0, 1.0, 4)
        expected = bare.filter(obs, action)
        obs, _, terminated, truncated, info = wrapped.step(action)
        f = info["filter"]
        np.testing.assert_array_equal(f["action"], expected.action)
        assert not f["certified"]
        assert "friction 0.6" in f["uncertified_reason"]
        assert "payload_range (16.0, 20.0)" in f["uncertified_reason"]
        bare_certified += expected.certified
        if terminated or truncated:
            break
    assert bare_certified > 0  # the flag, not the filter, is what changed


def test_filters_without_a_certificate_say_why_and_refuse_nothing():
    env = make_env(friction=0.6)
    for config, reason in [
            (FilterConfig(authority="pointwise", backup=HZDConfig.paper("nominal")),
             "robust=False"),
            (FilterConfig(authority="pointwise", backup=HZDConfig.paper(bounds="calibrated")),
             "calibrated")]:
        wrapped = SafetyFilterWrapper(env, config)
        wrapped.reset(seed=0)
        info = wrapped.step(np.zeros(4))[-1]["filter"]
        assert not info["certified"] and reason in info["uncertified_reason"]


# --- property: what the filter guarantees on the true robot -----------------------------


def _policy(kind, flt, rng):
    """Desired actions: random, bang-bang, or adversarial against one constraint."""
    def stance_dynamics(obs):
        d = flt.layout.decode(obs)
        return flt.library.controller.model.stance_dynamics(d.q, d.qd, d.stance)

    if kind == "random":
        return lambda obs: rng.uniform(-1.0, 1.0, 4)
    if kind == "bang_bang":  # each joint +-1, switching at random every 20-100 ms
        state = {"a": np.ones(4), "hold": 0}

        def bang(obs):
            if state["hold"] <= 0:
                state["a"] = np.sign(rng.uniform(-1.0, 1.0, 4))
                state["hold"] = int(rng.integers(20, 101))
            state["hold"] -= 1
            return state["a"]
        return bang
    if kind == "swing_down_forward":  # drive the swing foot into the ground, ahead
        return lambda obs: np.sign(stance_dynamics(obs).E.T @ np.array([1.0, -1.0]))
    if kind == "unload_stance":  # minimize the normal force: lift-off
        return lambda obs: np.sign(-stance_dynamics(obs).d[1])
    if kind == "slip_forward":  # maximize F - k_f N: slip
        return lambda obs: np.sign(stance_dynamics(obs).d[0] - 0.8 * stance_dynamics(obs).d[1])
    pattern = np.array(kind, dtype=float)
    return lambda obs: pattern


def _rollout(env, kind, seed, max_ticks=20000):
    """One filtered episode, checked tick by tick against the one violation definition.

    A certified tick (every safety row held without slack, certified bounds) must not
    violate the contact or torque constraints on the true robot, and a step whose ticks
    were all certified must land inside its window.
    """
    rng = np.random.default_rng(seed)
    policy = _policy(kind, env.filter, rng)
    obs, info = env.reset(seed=seed)
    counts = dict(ticks=0, certified=0, backup=0, violations=0, landings=0,
                  certified_steps=0, unverified=0)
    step_certified = True
    for _ in range(max_ticks):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        res = env.last_result
        broken = info["cost_breakdown"]
        counts["ticks"] += 1
        counts["certified"] += res.certified
        counts["backup"] += res.fallback_used == "backup"
        counts["unverified"] += res.plan_verified is False
        counts["violations"] += info["cost"] > 0
        assert broken["torque"] == 0.0 and np.all(np.abs(res.action) <= 1.0)
        if res.certified:
            assert broken["normal_force"] == 0.0 and broken["friction"] == 0.0, (
                kind, seed, info["N"], info["F"])
        step_certified &= res.certified
        if info["touchdown"]:
            counts["landings"] += 1
            counts["certified_steps"] += step_certified
            if step_certified:
                assert info["landing_margin"] >= 0.0, (kind, seed, counts)
            step_certified = True
        if terminated or truncated:
            counts["termination"] = info["termination"]
            counts["success"] = info["success"]
            break
    return counts


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["random", "bang_bang"])
def test_random_and_bang_bang_policies_walk_the_paper_stones_safely(kind):
    """The issue's target, two episodes each: the filter carries any policy to stone 10."""
    env = SafetyFilterWrapper(make_env(scenario="paper"))
    for seed in (0, 1):
        counts = _rollout(env, kind, seed)
        assert counts["success"], counts
        assert counts["landings"] == 10 and counts["violations"] == 0, counts
        assert counts["certified"] > 0.95 * counts["ticks"], counts


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["swing_down_forward", "unload_stance", "slip_forward",
                                  (1, 1, 1, 1), (-1, 1, -1, 1)])
def test_property_certified_ticks_are_safe_under_adversaries(kind):
    """Adversarial u_des, payloads sampled in 0-15 kg, the env's random stones."""
    env = SafetyFilterWrapper(make_env(scenario="random", n_stones=None))
    counts = _rollout(env, kind, seed=7, max_ticks=3000)
    assert counts["certified"] > 0.9 * counts["ticks"], counts
