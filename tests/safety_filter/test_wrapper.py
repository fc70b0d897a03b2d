"""The RABBIT safety-filter wrapper (safety_filter.wrapper) on RabbitStones-v0."""

import math

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from safety_filter import (
    FilterConfig,
    FilterResult,
    RabbitSafetyFilter,
    SafetyFilterWrapper,
)
from safety_filter.exceptions import SolverError
from safety_filter.rabbit import ConstraintSettings, channel_errors, io_map
from safety_filter.robust_qp import FilterStatus
from safety_filter.wrapper import ROW_NAMES
from stepstone_gym.model import GRAVITY, RabbitModel
from stepstone_gym.stones import static_stones

INFO_KEYS = {"intervened", "delta_u_norm", "status", "slacks", "active", "margins",
             "solve_time_s", "fallback_used", "intervention_rate"}
TOL = 1e-6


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
    """u* of the filter's own IO linearization: the nominal gait's torque, N m."""
    d = flt.layout.decode(obs)
    sd = flt.model.stance_dynamics(d.q, d.qd, d.stance)
    return io_map(sd, flt.gait, d.q, d.qd)[2]


# --- configuration ----------------------------------------------------------------------


def test_config_defaults_follow_the_constraint_settings():
    cfg = FilterConfig()
    s = ConstraintSettings()
    assert (cfg.gamma1, cfg.gamma, cfg.R1, cfg.R2, cfg.k_f) == (s.gamma1, s.gamma, s.R1, s.R2,
                                                                 s.k_f)
    assert cfg.weights == (1.0, 1.0, 1.0, 1.0) and cfg.u_max == 150.0
    assert (cfg.stability, cfg.robust, cfg.footstep, cfg.contact, cfg.torque) == (
        "off", True, True, True, True)
    assert (cfg.infeasible_policy, cfg.fallback) == ("relax", "hzd")
    assert FilterConfig(weights=np.array([1, 2, 3, 4])).weights == (1.0, 2.0, 3.0, 4.0)


@pytest.mark.parametrize("kwargs", [
    {"weights": (1.0, 1.0, 1.0)}, {"weights": (1.0, 0.0, 1.0, 1.0)},
    {"weights": (1.0, np.nan, 1.0, 1.0)}, {"stability": "hard"}, {"fallback": "zero"},
    {"infeasible_policy": "ignore"}, {"u_max": 200.0}, {"u_max": -1.0}, {"gamma": 0.0},
    {"delta_N_ratio": 1.5}, {"robust": 1}, {"clf_penalty": math.inf},
])
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        FilterConfig(**kwargs)


def test_delta_N_uses_the_heaviest_declared_robot(default_filter):
    payload_max = default_filter.uncertainty.payload_range[1]
    assert payload_max == 15.0
    assert default_filter.delta_N == pytest.approx(0.1 * (RabbitModel().mass + 15.0) * GRAVITY)


# --- the pure filter --------------------------------------------------------------------


def test_safe_u_des_passes_unchanged(nominal_env):
    """On the nominal gait with generous windows the gait's own torque is not touched."""
    flt = RabbitSafetyFilter(layout=nominal_env.unwrapped.layout)
    obs, _ = nominal_env.reset(seed=0)
    for _ in range(300):
        u_des = nominal_torque(flt, obs) / 150.0
        res = flt.filter(obs, u_des)
        assert isinstance(res, FilterResult)
        assert res.status is FilterStatus.OPTIMAL and res.fallback_used is None
        assert not res.intervened and res.active == ()
        np.testing.assert_allclose(res.action, u_des, rtol=0, atol=1e-9)
        assert min(float(np.min(m)) for m in res.margins.values()) > 1.0
        h1, h2, B1, B2 = res.barriers
        assert min(h1, h2, B1, B2) > 0.0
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


@pytest.mark.parametrize("fallback", ["hzd", "passthrough", "raise"])
def test_fallback_when_the_qp_fails(nominal_env, fallback):
    flt = RabbitSafetyFilter(FilterConfig(fallback=fallback))
    flt.qp._backend = _BrokenBackend()
    obs, _ = nominal_env.reset(seed=0)
    u_des = np.array([2.0, -0.5, 0.3, -3.0])  # beyond the actuators on two joints
    if fallback == "raise":
        with pytest.raises(SolverError):
            flt.filter(obs, u_des)
        return
    res = flt.filter(obs, u_des)
    assert res.status is FilterStatus.FAILED and res.fallback_used == fallback
    expected = nominal_torque(flt, obs) if fallback == "hzd" else 150.0 * u_des
    np.testing.assert_allclose(res.u, np.clip(expected, -150.0, 150.0))
    assert res.intervened
    assert all(np.isnan(v).all() for v in res.slacks.values())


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
            assert f["fallback_used"] is None or f["fallback_used"] in ("hzd", "passthrough")
            interventions += f["intervened"]
            assert f["intervention_rate"] == pytest.approx(interventions / (k + 1))
            assert info["cost_breakdown"]["torque"] == 0.0
            assert env.last_result.intervened == f["intervened"]
            if terminated or truncated:
                break
    assert env.filter_time_s > 0
    with pytest.raises(ValueError, match="u_des"):
        env.step(np.zeros(5))


def test_wrapper_reads_the_observe_payload_layout():
    env = SafetyFilterWrapper(make_env(observe_payload=True))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (25,) and env.filter.layout.size == 25
    _, _, _, _, info = env.step(np.zeros(4))
    assert set(info["filter"]) == INFO_KEYS


def test_wrapper_refuses_other_environments():
    with pytest.raises(ValueError, match="RabbitStones"):
        SafetyFilterWrapper(gymnasium.make("Pendulum-v1"))


# --- property: what the filter guarantees on the true robot -----------------------------


def _policy(kind, flt, rng):
    """Desired actions: random, or adversarial full-saturation patterns."""
    def stance_dynamics(obs):
        d = flt.layout.decode(obs)
        return flt.model.stance_dynamics(d.q, d.qd, d.stance)

    if kind == "random":
        return lambda obs: rng.uniform(-1.0, 1.0, 4)
    if kind == "swing_down_forward":  # drive the swing foot into the ground, ahead
        return lambda obs: np.sign(stance_dynamics(obs).E.T @ np.array([1.0, -1.0]))
    if kind == "unload_stance":  # minimize the normal force: lift-off
        return lambda obs: np.sign(-stance_dynamics(obs).d[1])
    if kind == "slip_forward":  # maximize F - k_f N: slip
        return lambda obs: np.sign(stance_dynamics(obs).d[0] - 0.8 * stance_dynamics(obs).d[1])
    pattern = np.array(kind, dtype=float)
    return lambda obs: pattern


def _in_box(errors, bounds):
    d1, d2 = errors
    return bool(np.all(d1 >= bounds.Delta1_lo) and np.all(d1 <= bounds.Delta1_hi)
                and np.all(d2 >= bounds.Delta2_lo) and np.all(d2 <= bounds.Delta2_hi))


def _rollout(env, kind, seed, max_ticks=1500):
    """One filtered episode, checked tick by tick; returns counts of what happened.

    The filter's guarantee on a tick holds for the true robot when (i) the QP enforced
    the rows (no slack, not FAILED: margins >= 0) and (ii) the true model error at this
    state lies in the calibrated box of the tick's phase bin (the calibration covers a
    tube around the gait only). Each tick is classified; every violation must fall on a
    tick where (i) or (ii) fails.
    """
    flt = env.filter
    unc = flt.uncertainty
    rng = np.random.default_rng(seed)
    policy = _policy(kind, flt, rng)
    obs, info = env.reset(seed=seed)
    true = RabbitModel(info["payload_kg"])
    mg = true.mass * GRAVITY
    counts = dict(ticks=0, intervened=0, relaxed=0, failed=0, contact_guaranteed=0,
                  contact_not_enforced=0, contact_outside_box=0, violations_not_enforced=0,
                  violations_outside_box=0, landings=0, missed_after_slack=0,
                  missed_outside_box=0)
    step_enforced = step_in_box = True
    for _ in range(max_ticks):
        d = flt.layout.decode(obs)
        errors = channel_errors(flt.model, true, flt.gait, d.q, d.qd, d.stance)
        box = unc.bins[unc.bin_index(d.phase)]
        a = policy(obs)
        obs, _, terminated, truncated, info = env.step(a)
        res = env.last_result
        counts["ticks"] += 1
        counts["intervened"] += res.intervened
        counts["relaxed"] += res.status is FilterStatus.RELAXED
        counts["failed"] += res.status is FilterStatus.FAILED

        # Torques: hard bounds, always.
        assert info["cost_breakdown"]["torque"] == 0.0
        assert np.all(np.abs(res.action) <= 1.0)

        # Contact: N >= 0.1 m_true g and |F/N| <= 0.8 whenever guaranteed.
        N, F = info["N"], info["F"]
        violated = N < 0.1 * mg or abs(F) > 0.8 * N * (1.0 + 1e-7) + 1e-9
        enforced = bool(np.all(res.margins["contact"] >= -TOL))
        in_box = _in_box(errors["contact"], box["contact"])
        if enforced and in_box:
            counts["contact_guaranteed"] += 1
            assert not violated, (kind, seed, counts, N, F)
        counts["contact_not_enforced"] += not enforced
        counts["contact_outside_box"] += enforced and not in_box
        counts["violations_not_enforced"] += violated and not enforced
        counts["violations_outside_box"] += violated and enforced and not in_box

        # Footstep: a landing outside the window only after a step with an unguaranteed tick.
        step_enforced &= bool(np.all(res.margins["footstep"] >= -TOL))
        step_in_box &= _in_box(errors["swing"], box["swing"])
        if info["touchdown"]:
            counts["landings"] += 1
            if info["termination"] == "missed_stone":
                assert not (step_enforced and step_in_box), (kind, seed, counts)
                counts["missed_after_slack"] += not step_enforced
                counts["missed_outside_box"] += step_enforced
            step_enforced = step_in_box = True
        if terminated or truncated:
            counts["termination"] = info["termination"]
            break
    return counts


ADVERSARIAL = ["random", "swing_down_forward", "unload_stance", "slip_forward",
               (1, 1, 1, 1), (-1, 1, -1, 1), (1, -1, 1, -1), (-1, -1, -1, -1)]


@pytest.mark.parametrize("scenario", ["paper", "random"])
def test_property_safety_only_filter(scenario):
    """Stability off: random and adversarial u_des, payloads sampled in 0-15 kg."""
    env = SafetyFilterWrapper(make_env(scenario=scenario,
                                       n_stones=10 if scenario == "paper" else None))
    total = {}
    for i, kind in enumerate(ADVERSARIAL):
        counts = _rollout(env, kind, seed=10 * i + (scenario == "random"))
        for key, value in counts.items():
            if key != "termination":
                total[key] = total.get(key, 0) + value
    # The property is exercised: most ticks are guaranteed and the filter acts.
    assert total["contact_guaranteed"] > 0.5 * total["ticks"], total
    assert total["intervened"] > 0.5 * total["ticks"], total


@pytest.mark.parametrize("kind", ["random", "swing_down_forward", "unload_stance",
                                  (1, 1, 1, 1)])
def test_property_with_soft_stability(kind):
    """Soft RES-CLF: longer episodes (several steps), heaviest and random payloads."""
    env = SafetyFilterWrapper(make_env(scenario="paper", payload_range=(5.0, 15.0)),
                              FilterConfig(stability="soft"))
    counts = _rollout(env, kind, seed=3)
    assert counts["ticks"] >= 400, counts
    assert counts["contact_guaranteed"] > 0.5 * counts["ticks"], counts
