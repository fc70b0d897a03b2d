"""Learning wrappers, a tiny PPO run, the learned-agent loader and the shipped policy."""

import json

import numpy as np
import pytest

from agents import hzd_agent, load_agent
from agents.envs import make_env
from agents.learned import LearnedAgent, compose_residual
from agents.training.config import TrainConfig
from agents.training.loading import SHIPPED_POLICY
from agents.training.wrappers import ActionRepeat, Residual
from safety_filter.filter.authority import PredictiveConfig, TubeConfig

SEED = 3


def _raw_ticks(env, policy, seed):
    """Step ``env`` tick by tick with ``policy(obs)`` until it ends; return the ticks."""
    obs, _ = env.reset(seed=seed)
    ticks = []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        ticks.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            return ticks


def test_action_repeat_sums_rewards_and_stops_at_termination():
    zero = np.zeros(4, dtype=np.float32)
    raw = _raw_ticks(make_env(scenario="random", max_seconds=2.0), lambda obs: zero, SEED)
    assert raw[-1][2], "zero torques must fall (terminate) within 2 s"
    env = ActionRepeat(make_env(scenario="random", max_seconds=2.0), repeat=7)
    env.reset(seed=SEED)
    steps = []
    while not steps or not (steps[-1][2] or steps[-1][3]):
        steps.append(env.step(zero))
    assert len(steps) == -(-len(raw) // 7)
    assert [s[4]["ticks"] for s in steps[:-1]] == [7] * (len(steps) - 1)
    assert steps[-1][4]["ticks"] == len(raw) - 7 * (len(steps) - 1)
    assert sum(s[1] for s in steps) == pytest.approx(sum(t[1] for t in raw), abs=1e-12)
    assert sum(s[4]["cost"] for s in steps) == sum(t[4]["cost"] for t in raw)
    np.testing.assert_array_equal(steps[-1][0], raw[-1][0])
    assert steps[-1][4]["termination"] == raw[-1][4]["termination"]


def test_action_repeat_validates_repeat():
    with pytest.raises(ValueError, match="repeat"):
        ActionRepeat(make_env(), repeat=0)


def test_residual_with_zero_action_is_the_hzd_agent_and_keeps_touchdowns():
    hzd = hzd_agent("robust")
    raw = _raw_ticks(make_env(scenario="random", max_seconds=1.2),
                     lambda obs: hzd.predict(obs)[0], SEED)
    raw_touchdowns = [(t[4]["step_index"], t[4]["landing_position"]) for t in raw
                      if t[4]["touchdown"]]
    assert raw_touchdowns, "the HZD agent lands at least once in 1.2 s"
    env = ActionRepeat(Residual(make_env(scenario="random", max_seconds=1.2)), repeat=10)
    env.reset(seed=SEED)
    touchdowns, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(np.zeros(4))
        touchdowns += [(td["step_index"], td["landing_position"]) for td in info["touchdowns"]]
        done = terminated or truncated
    np.testing.assert_array_equal(obs, raw[-1][0])
    assert touchdowns == raw_touchdowns


def test_compose_residual_is_bounded():
    u = np.array([0.95, -0.5, 0.0, 0.2])
    out = compose_residual(u, np.array([1.0, -7.0, 0.5, 0.0]), 0.1)
    np.testing.assert_allclose(out, [1.0, -0.6, 0.05, 0.2], rtol=1e-6)
    assert out.dtype == np.float32


def test_train_config_validates():
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="payload_range"):
        TrainConfig(payload_range=(5.0, 1.0))
    with pytest.raises(ValueError, match="base must be one of"):
        TrainConfig(base="mpc")
    with pytest.raises(ValueError, match="residual_scale must be <= 2"):
        TrainConfig(residual_scale=3.0)
    cfg = TrainConfig(steps=10, payload_range=[0, 15])
    assert TrainConfig.from_dict({**cfg.__dict__, "wall_s": 1.0}) == cfg


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    from agents.training.sb3 import train

    out = tmp_path_factory.mktemp("tiny")
    path = train(out, algo="ppo", mode="residual", filter_on=True, steps=256, n_envs=1,
                 seed=5, n_steps=128, max_seconds=1.0, checkpoint_every=128, progress=False)
    return path


def test_tiny_ppo_run_saves_model_sidecar_logs_and_checkpoints(tiny_policy):
    meta = json.loads(tiny_policy.with_suffix(".json").read_text())
    assert (meta["algo"], meta["mode"], meta["filter_on"]) == ("ppo", "residual", True)
    assert (meta["steps"], meta["seed"], meta["policy_steps_done"]) == (256, 5, 256)
    assert list((tiny_policy.parent / "checkpoints").glob("step_*/model.zip"))
    assert list((tiny_policy.parent / "tensorboard").rglob("events.out.tfevents.*"))


class _CountingModel:
    def __init__(self, model):
        self.model, self.calls = model, 0

    def predict(self, obs, deterministic=True):
        self.calls += 1
        return self.model.predict(obs, deterministic=deterministic)


def test_loaded_agent_holds_the_policy_output_for_repeat_ticks(tiny_policy):
    agent = load_agent(f"ppo:{tiny_policy}")
    assert isinstance(agent, LearnedAgent) and agent.config.repeat == 10
    agent.model = counting = _CountingModel(agent.model)
    env = make_env(scenario="random", max_seconds=1.0)
    obs, _ = env.reset(seed=SEED)
    for tick in range(25):
        action, state = agent.predict(obs, episode_start=tick == 0)
        assert state is None and action.shape == (4,) and np.all(np.abs(action) <= 1.0)
        obs, *_ = env.step(action)
    assert counting.calls == 3  # ticks 0, 10, 20
    with pytest.raises(ValueError, match="one observation"):
        agent.predict(np.stack([obs, obs]))


def test_loaded_agent_matches_the_training_stack():
    """The loader's composition and hold equal Residual + ActionRepeat."""
    from agents.training.sb3 import make_training_env

    agent = load_agent("ppo")
    cfg = agent.config
    train_env = make_training_env(TrainConfig.from_dict(
        {**cfg.to_dict(), "n_stones": 10, "max_seconds": 1.0}), filter_on=False)
    assert cfg.preview == 0  # the shipped policy reads v0's 24 entries
    obs, _ = train_env.reset(seed=SEED)
    for _ in range(30):
        action, _ = agent.model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = train_env.step(action)
        if terminated or truncated:
            break
    env = make_env(scenario="random", max_seconds=1.0)
    raw_obs, _ = env.reset(seed=SEED)
    for tick in range(30 * cfg.repeat):
        action, _ = agent.predict(raw_obs, episode_start=tick == 0)
        raw_obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    # The agent runs in the default preview's environment and feeds its policy the
    # prefix of the policy's own preview: the same walk.
    assert raw_obs.shape == (67,) and obs.shape == (24,)
    np.testing.assert_array_equal(raw_obs[:24], obs)


def test_shipped_policy_loads_and_predicts():
    meta = json.loads(SHIPPED_POLICY.with_suffix(".json").read_text())
    assert (meta["algo"], meta["mode"], meta["filter_on"]) == ("ppo", "residual", True)
    assert meta["policy_steps_done"] >= meta["steps"] > 10_000
    assert SHIPPED_POLICY.stat().st_size < 2 * 1024 * 1024
    agent = load_agent("ppo")
    obs, _ = make_env(scenario="paper").reset(seed=0)
    action, _ = agent.predict(obs, episode_start=True)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
    with pytest.raises(ValueError, match="trained with 'ppo'"):
        load_agent(f"sac:{SHIPPED_POLICY}")


class _PlantsAFile:
    """Unpickling this writes a file: what a crafted policy zip can do on PPO.load."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_crafted_policy_file_runs_no_code_on_load(tmp_path):
    """The loader reads the weights only: a pickled object in the zip is never opened."""
    import base64
    import pickle
    import shutil
    import zipfile

    marker = tmp_path / "planted.txt"
    crafted = tmp_path / "ppo_residual.zip"
    with zipfile.ZipFile(SHIPPED_POLICY) as src, zipfile.ZipFile(crafted, "w") as dst:
        for item in src.infolist():
            payload = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(payload)
                data["planted"] = {":type:": "<class 'object'>", ":serialized:": base64.b64encode(
                    pickle.dumps(_PlantsAFile(marker))).decode()}
                payload = json.dumps(data).encode()
            dst.writestr(item, payload)
    shutil.copy(SHIPPED_POLICY.with_suffix(".json"), crafted.with_suffix(".json"))
    agent = load_agent(f"ppo:{crafted}")
    assert not marker.exists()
    from stable_baselines3 import PPO

    PPO.load(crafted, device="cpu")  # the unpickling loader: the crafted file does act
    assert marker.exists()
    shipped = load_agent("ppo")
    obs = np.zeros(24)
    obs[10] = 0.76  # a hip height: the decode is irrelevant, the network's output is not
    np.testing.assert_array_equal(agent.model.predict(obs, deterministic=True)[0],
                                  shipped.model.predict(obs, deterministic=True)[0])


def test_sidecar_without_a_preview_is_a_v0_policy():
    assert TrainConfig().preview == 2 and TrainConfig.from_dict({}).preview == 0
    assert TrainConfig.from_dict({"preview": 3}).preview == 3
    with pytest.raises(ValueError, match="preview must be >= 0"):
        TrainConfig(preview=-1)


def test_action_repeat_divides_the_render_rate():
    env = ActionRepeat(make_env(), repeat=20)
    assert env.metadata["render_fps"] == env.unwrapped.metadata["render_fps"] / 20 == 50


def test_the_runs_filter_verifies_what_its_policy_holds():
    """Predictive authority: a residual on the library holds its deviation from the base
    (the filter's backup) for a policy step; a direct policy or a residual on one gait
    holds its torque."""
    residual = TrainConfig(mode="residual", base="library", authority="predictive", repeat=5)
    rule = residual.filter_config().authority
    assert rule == PredictiveConfig(hold="deviation", verify_ticks=5)
    for other in (TrainConfig(mode="direct", authority="predictive"),
                  TrainConfig(mode="residual", base="hzd", authority="predictive")):
        assert other.filter_config().authority.hold == "action"
    assert (rule.verify_stones, rule.accept) == (None, "ratchet")
    earlier = TrainConfig(authority="predictive", verify_stones=2, accept="lands").filter_config()
    assert (earlier.authority.verify_stones, earlier.authority.accept) == (2, "lands")
    assert TrainConfig().filter_config().authority == TubeConfig()
    assert TrainConfig.from_dict({"algo": "ppo"}).authority == "tube"  # older sidecars
    with pytest.raises(ValueError, match="authority"):
        TrainConfig(authority="sometimes")
