"""The batched hybrid environment: same trajectories as single envs, Gymnasium and SB3 APIs."""

import math

import gymnasium
import numba
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import TimeLimit

import stepstone_gym
from stepstone_gym.envs import RabbitStonesEnv, RabbitStonesVectorEnv
from stepstone_gym.gait import load_gait
from stepstone_gym.model import RabbitModel
from stepstone_gym.stones import (
    RampProfile,
    RandomStoneConfig,
    pack_profiles,
    paper_stones,
    random_stones,
    window_kernel,
)

BARRIER_TOL = 1e-12  # m: numba's hypot is the C library's, CPython's its own (an ulp apart)


@pytest.fixture(scope="module")
def hzd():
    from agents.hzd import HZDConfig, HZDController

    return HZDController(HZDConfig())


def _policy(hzd, layout, obs, rng, k):
    """Walking actions (HZD + noise, a few outside [-1, 1]) or, for robot 0, random ones."""
    if k == 0:
        return rng.uniform(-1.1, 1.1, 4)
    d = layout.decode(obs)
    return np.clip(hzd.control(d.q, d.qd, d.stance).u / 150.0, -1.05, 1.05) + (
        0.02 * rng.standard_normal(4))


def _assert_info_equal(single: dict, batched: dict, k: int, where: str) -> None:
    """Robot k's entries of a batched info equal a single env's info."""
    assert set(batched) == set(single) | {"_" + key for key in single}, where
    for key, value in single.items():
        got, present = batched[key], batched["_" + key][k]
        if isinstance(value, dict):
            assert present, (where, key)
            _assert_info_equal(value, got, k, f"{where}/{key}")
        elif value is None:
            assert not present, (where, key, got[k])
        elif key in ("h1", "h2"):
            assert present and math.isclose(got[k], value, rel_tol=0, abs_tol=BARRIER_TOL)
        else:
            assert present and np.array_equal(got[k], value), (where, key, got[k], value)


def _compare_with_single_envs(hzd, kwargs, n, ticks, seed, max_steps):
    """Step n single envs and the batched env alike; return what the episodes covered."""
    singles = [TimeLimit(RabbitStonesEnv(physics="hybrid", **kwargs), max_steps)
               for _ in range(n)]
    vec = RabbitStonesVectorEnv(n, max_episode_steps=max_steps, physics="hybrid", **kwargs)
    obs, infos = vec.reset(seed=seed)
    for k, env in enumerate(singles):
        o, info = env.reset(seed=seed + k)
        np.testing.assert_array_equal(obs[k], o)
        _assert_info_equal(info, infos, k, "reset")
    rng = np.random.default_rng(seed)
    ended = np.zeros(n, bool)
    seen = {"terminations": set(), "touchdowns": 0, "success": 0, "time_limit": 0,
            "max_stones": 0, "resets": 0}
    for tick in range(ticks):
        actions = np.array([_policy(hzd, vec.layout, obs[k], rng, k) for k in range(n)])
        obs, rewards, terminated, truncated, infos = vec.step(actions)
        for k, env in enumerate(singles):
            if ended[k]:  # Gymnasium's next-step autoreset, by hand
                o, info = env.reset()
                r, te, tr = 0.0, False, False
                seen["resets"] += 1
            else:
                o, r, te, tr, info = env.step(actions[k])
            where = f"tick {tick}, robot {k}"
            np.testing.assert_array_equal(obs[k], o, err_msg=where)
            # The preview rebuilds the episode's stones from the target on, exactly.
            shown, stones = vec.layout.decode(o).preview_stones(), env.unwrapped.stones
            target = info["stone_index"]
            assert shown.steps == stones.steps[target:target + len(shown)], where
            assert len(shown) == min(vec.layout.preview + 1, len(stones) - target), where
            assert (rewards[k], terminated[k], truncated[k]) == (r, te, tr), where
            _assert_info_equal(info, infos, k, where)
            ended[k] = te or tr
            seen["terminations"].add(info["termination"])
            seen["touchdowns"] += info["touchdown"]
            seen["success"] += info["success"]
            seen["time_limit"] += tr and not info["success"]
            seen["max_stones"] = max(seen["max_stones"], len(env.unwrapped.stones))
    return seen


def test_paper_stones_match_single_envs(hzd):
    seen = _compare_with_single_envs(hzd, {"payload_offset_range": (-0.02, 0.02)}, n=4,
                                     ticks=2500, seed=11, max_steps=900)
    assert {"missed_stone", "liftoff"} <= seen["terminations"] and seen["touchdowns"] >= 3
    assert seen["resets"] > 10


def test_random_stones_match_single_envs(hzd):
    seen = _compare_with_single_envs(
        hzd, {"scenario": "random", "n_stones": 3, "observe_payload": True, "preview": 3,
              "random_stone_config": RandomStoneConfig(half_width=0.06)},
        n=3, ticks=2500, seed=3, max_steps=700)
    assert seen["touchdowns"] >= 3 and seen["time_limit"] and seen["resets"] > 10


def test_unbounded_random_stones_extend_as_single_envs(hzd):
    """Past 16 stones the sequence grows from the robot's generator, then resets draw on."""
    flat = RandomStoneConfig(nominal=RabbitStonesEnv(physics="hybrid").gait_step_length,
                             max_deviation=0.0, max_rate=0.0, half_width=0.05)
    seen = _compare_with_single_envs(
        hzd, {"scenario": "random", "n_stones": None, "payload_range": (0.0, 3.0),
              "random_stone_config": flat, "preview": 3}, n=2, ticks=7800, seed=1, max_steps=7600)
    assert seen["max_stones"] > 16 and seen["time_limit"] and seen["resets"]


def test_static_stones_success_terminates():
    vec = RabbitStonesVectorEnv(2, physics="hybrid", scenario="static", n_stones=1,
                                payload_range=(0.0, 0.0), reset_noise_scale=0.0)
    from agents.hzd import HZDController

    ctrl = HZDController()
    obs, _ = vec.reset(seed=0)
    for _ in range(600):
        u = [ctrl.control(d.q, d.qd, d.stance).u / 150 for d in map(vec.layout.decode, obs)]
        obs, _, terminated, truncated, infos = vec.step(np.array(u))
        if terminated.all():
            break
    assert terminated.all() and not truncated.any() and infos["success"].all()
    assert not infos["_termination"].any()  # success names no failure
    assert (infos["step_index"] == 1).all() and infos["_landing_position"].all()


# --- registration, spaces, arguments ----------------------------------------------------


def test_make_vec_builds_it_and_the_time_limit_truncates_per_env():
    vec = gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=3,
                             vectorization_mode="vector_entry_point", physics="hybrid",
                             max_episode_steps=4)
    assert isinstance(vec.unwrapped, RabbitStonesVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.single_observation_space.shape == (67,) and vec.observation_space.shape == (3, 67)
    assert vec.single_action_space.shape == (4,) and vec.action_space.shape == (3, 4)
    assert gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=2,
                              physics="hybrid").unwrapped.max_episode_steps == 20000
    obs, _ = vec.reset(seed=0)
    assert obs in vec.observation_space
    zeros = np.zeros((3, 4), np.float32)
    for _ in range(3):
        _, _, terminated, truncated, _ = vec.step(zeros)
        assert not (terminated | truncated).any()
    _, _, terminated, truncated, _ = vec.step(zeros)
    assert truncated.all() and not terminated.any()
    first, rewards, terminated, truncated, infos = vec.step(zeros)  # the autoreset step
    assert not (terminated | truncated).any() and (rewards == 0).all()
    assert not infos["touchdown"].any() and (infos["reward_alive"] == 0).all()
    np.testing.assert_array_equal(first[:, vec.unwrapped.layout.tau], 0.0)
    vec.close()


def test_mujoco_is_refused_and_left_to_sync_vectorization():
    with pytest.raises(ValueError, match="physics='hybrid' only.*'sync' or 'async'"):
        gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=2,
                           vectorization_mode="vector_entry_point")
    sync = gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=2, vectorization_mode="sync",
                              physics="mujoco")
    assert sync.reset(seed=0)[0].shape == (2, 67)
    sync.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"num_envs": 0}, "num_envs"),
    ({"render_mode": "rgb_array"}, "render"),
    ({"max_episode_steps": 0}, "max_episode_steps"),
    ({"autoreset_mode": "Sometimes"}, "Sometimes"),
    ({"payload_range": (3.0, 1.0)}, "payload_range"),
    ({"threads": 0}, "threads"),
    ({"threads": numba.config.NUMBA_NUM_THREADS + 1}, "threads"),
    ({"threads": 1.0}, "threads"),
])
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RabbitStonesVectorEnv(**{"num_envs": 2, "physics": "hybrid", **kwargs})


def test_bad_actions_and_order_raise():
    vec = RabbitStonesVectorEnv(2, physics="hybrid")
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 4)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(4))
    with pytest.raises(ValueError, match="finite.*\\[1\\]"):
        vec.step(np.array([[0.0] * 4, [np.nan] * 4]))
    with pytest.raises(ValueError, match="one seed per environment"):
        vec.reset(seed=[1, 2, 3])


def test_seeds_per_env_and_list():
    vec = RabbitStonesVectorEnv(3, physics="hybrid", scenario="random")
    obs, infos = vec.reset(seed=[7, None, 9])
    single = RabbitStonesEnv(physics="hybrid", scenario="random")
    for k in (0, 2):
        np.testing.assert_array_equal(obs[k], single.reset(seed=7 + k)[0])
        assert infos["payload_kg"][k] == single.payload_kg
    again, _ = vec.reset(seed=[7, None, 9])
    np.testing.assert_array_equal(obs[[0, 2]], again[[0, 2]])


def _assert_batched_infos_equal(a: dict, b: dict, where: str) -> None:
    """Two batched infos hold the same keys and the same bits."""
    assert set(a) == set(b), where
    for key, value in a.items():
        if isinstance(value, dict):
            _assert_batched_infos_equal(value, b[key], f"{where}/{key}")
        elif value.dtype == object:
            assert all(x is None and y is None or np.array_equal(x, y)
                       for x, y in zip(value, b[key], strict=True)), (where, key)
        else:
            np.testing.assert_array_equal(value, b[key], err_msg=f"{where}/{key}")


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_threads_give_the_same_bits(hzd, mode):
    n, kwargs = 3, {"physics": "hybrid", "scenario": "random", "n_stones": 2,
                    "random_stone_config": RandomStoneConfig(half_width=0.06),
                    "autoreset_mode": mode, "max_episode_steps": 500}
    one, two = (RabbitStonesVectorEnv(n, threads=k, **kwargs) for k in (1, 2))
    assert (one.threads, two.threads) == (1, 2)
    obs, _ = one.reset(seed=3)
    np.testing.assert_array_equal(obs, two.reset(seed=3)[0])
    rng = np.random.default_rng(3)
    touchdowns = ends = 0
    for tick in range(1200):  # walking robots (touchdowns, the goal, time limits), a random one
        actions = np.array([_policy(hzd, one.layout, obs[k], rng, k) for k in range(n)])
        obs, *rest, info = one.step(actions)
        obs_two, *rest_two, info_two = two.step(actions)
        np.testing.assert_array_equal(obs, obs_two, err_msg=f"tick {tick}")
        for x, y in zip(rest, rest_two, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"tick {tick}")
        _assert_batched_infos_equal(info, info_two, f"tick {tick}")
        touchdowns += info["touchdown"].sum()
        ends += (rest[1] | rest[2]).sum()
    assert touchdowns >= 3 and ends > 4, (touchdowns, ends)
    # The caller's thread setting is left as it was.
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS


# --- autoreset modes --------------------------------------------------------------------


def _uniform_actions(n, steps, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, 4)).astype(np.float32)


def test_same_step_autoreset_matches_sync_vector_env():
    n, kwargs = 3, {"physics": "hybrid", "scenario": "random"}
    vec = RabbitStonesVectorEnv(n, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    sync = gymnasium.vector.SyncVectorEnv([lambda: RabbitStonesEnv(**kwargs)] * n,
                                          autoreset_mode=AutoresetMode.SAME_STEP)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    np.testing.assert_array_equal(vec.reset(seed=4)[0], sync.reset(seed=4)[0])
    ends = 0
    for actions in _uniform_actions(n, 60):
        obs, rew, term, trunc, info = vec.step(actions)
        obs_s, rew_s, term_s, trunc_s, info_s = sync.step(actions)
        np.testing.assert_array_equal(obs, obs_s)
        np.testing.assert_array_equal(rew, rew_s)
        np.testing.assert_array_equal(term | trunc, term_s | trunc_s)
        ended = term | trunc
        ends += ended.sum()
        if ended.any():
            np.testing.assert_array_equal(info["_final_obs"], ended)
            for k in np.flatnonzero(ended):
                np.testing.assert_array_equal(info["final_obs"][k], info_s["final_obs"][k])
                assert (info["final_info"]["termination"][k]
                        == info_s["final_info"]["termination"][k])
            np.testing.assert_array_equal(info["payload_kg"], info_s["payload_kg"])
            assert not info["touchdown"][ended].any() and (info["cost"][ended] == 0).all()
    assert ends > 10


def test_disabled_autoreset_needs_a_masked_reset():
    vec = RabbitStonesVectorEnv(2, physics="hybrid", autoreset_mode="Disabled")
    vec.reset(seed=0)
    ended = np.zeros(2, bool)
    for actions in _uniform_actions(2, 50):
        actions[1] = 0.0  # robot 1 stands for a while
        last, _, terminated, truncated, _ = vec.step(actions)
        ended = terminated | truncated
        if ended.any():
            break
    assert ended[0] and not ended[1]
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(np.zeros((2, 4)))
    obs, infos = vec.reset(options={"reset_mask": ended})
    np.testing.assert_array_equal(infos["_payload_kg"], ended)
    np.testing.assert_array_equal(obs[1], last[1])  # the other robot is untouched
    assert obs[0, vec.layout.tau] == 0.0
    vec.step(np.zeros((2, 4)))


# --- the shared pieces ------------------------------------------------------------------


def test_packed_profiles_evaluate_to_the_same_bits():
    rng = np.random.default_rng(0)
    steps = (*paper_stones().steps, *random_stones(rng, 60).steps,
             RampProfile(((0.0, 0.1), (0.1, 0.3), (0.25, 0.2), (0.4, 0.5))))
    rows = pack_profiles(steps)  # padded to the ramp's width, as the vector env's table
    for profile, row in zip(steps, rows, strict=True):
        taus = [*rng.uniform(-0.1, 0.8, 20), 0.0, 0.1, 0.15, 0.25, 0.3, 0.4]
        for tau in map(float, taus):
            center, rate, accel = profile.value(tau), profile.rate(tau), profile.accel(tau)
            assert window_kernel(row, 0.025, tau) == (center - 0.025, center + 0.025, rate,
                                                      rate, accel, accel, center)
    with pytest.raises(ValueError, match="width"):
        pack_profiles(steps, width=3)


def test_payload_floats_are_the_repacked_models():
    masses = np.array([0.0, 4.2, 15.0])
    positions = np.array([[0.0, 0.24], [0.03, 0.24], [-0.02, 0.3]])
    rows = RabbitModel().payload_floats(masses, positions)
    for row, mass, pos in zip(rows, masses, positions, strict=True):
        np.testing.assert_array_equal(row, RabbitModel(mass, pos).packed[1])
    with pytest.raises(ValueError, match=">= 0"):
        RabbitModel().payload_floats(np.array([-1.0]), np.zeros((1, 2)))


def test_custom_gait_and_fixed_stones():
    gait = load_gait()
    vec = RabbitStonesVectorEnv(2, physics="hybrid", gait=gait, stones=paper_stones())
    obs, _ = vec.reset(seed=0)
    assert vec.task.gait is gait and len(vec.stones[0]) == 10
    assert np.isfinite(obs).all()


# --- stable-baselines3 ------------------------------------------------------------------


def test_sb3_adapter_infos_and_ppo_trains():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from stepstone_gym.envs.sb3 import SB3VecEnv, make_sb3_vec_env

    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(RabbitStonesVectorEnv(2, physics="hybrid"))
    env = make_sb3_vec_env(4, max_episode_steps=50, scenario="random")
    env.seed(3)
    obs = env.reset()
    assert obs.shape == (4, 67) and env.reset_infos[2]["step_index"] == 0
    dones = np.zeros(4, bool)
    for _ in range(60):
        obs, rewards, dones, infos = env.step(np.zeros((4, 4), np.float32))
        if dones.any():
            break
    k = int(np.flatnonzero(dones)[0])
    tau = env.env.layout.tau
    assert infos[k]["terminal_observation"].shape == (67,) and obs[k, tau] == 0.0
    assert infos[k]["termination"] is not None or infos[k]["TimeLimit.truncated"]
    assert rewards.dtype == np.float32 and set(infos[k]["cost_breakdown"]) >= {"torque"}
    model = PPO("MlpPolicy", VecMonitor(env), n_steps=64, batch_size=128, n_epochs=2,
                seed=0, verbose=0)
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    env.close()
