"""The loader on a plain SB3 save and on bad policy files: one clear line each."""

import json
import zipfile

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from agents import PolicyFileError, load_agent, make_agent, write_sidecar
from agents.training.loading import SHIPPED_POLICY, read_policy

SEED = 4


def _plain_save(path, algo="ppo", **policy_kwargs):
    """An SB3 model on the registered env saved with ``model.save`` (no sidecar)."""
    from stable_baselines3 import PPO, SAC

    env = gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid")
    kw = {"buffer_size": 1} if algo == "sac" else {}
    model = (PPO if algo == "ppo" else SAC)("MlpPolicy", env, seed=SEED, device="cpu",
                                            policy_kwargs=policy_kwargs or None, **kw)
    model.save(path)
    return model, env


def _error(spec) -> str:
    with pytest.raises(PolicyFileError) as caught:
        load_agent(spec)
    message = str(caught.value)
    assert "\n" not in message and "object at 0x" not in message
    return message


def test_a_plain_sb3_save_loads_once_its_sidecar_is_written(tmp_path):
    path = tmp_path / "x.zip"
    model, env = _plain_save(path)
    message = _error(f"ppo:{path}")
    assert message.startswith(f"{path}: no sidecar {tmp_path / 'x.json'}")
    assert "write_sidecar" in message
    assert write_sidecar(path) == path.with_suffix(".json")
    agent = load_agent(f"ppo:{path}")
    assert (agent.config.mode, agent.config.repeat, agent.base) == ("direct", 1, None)
    obs, _ = env.reset(seed=SEED)
    for _ in range(5):
        action, _ = agent.predict(obs)
        np.testing.assert_array_equal(action, model.predict(obs, deterministic=True)[0])
        obs, *_ = env.step(action)
    assert make_agent(f"ppo:{path}").config == agent.config
    with pytest.raises(PolicyFileError, match="x.json: exists already"):
        write_sidecar(path, repeat=10)
    write_sidecar(path, repeat=10, overwrite=True)
    assert load_agent(f"ppo:{path}").config.repeat == 10


def test_a_plain_sac_save_with_sb3s_default_network(tmp_path):
    path = tmp_path / "s.zip"
    model, env = _plain_save(path, "sac")
    write_sidecar(path, algo="sac")
    assert json.loads(path.with_suffix(".json").read_text())["net_arch"] == [256, 256]
    obs, _ = env.reset(seed=SEED)
    np.testing.assert_array_equal(load_agent(f"sac:{path}").predict(obs)[0],
                                  model.predict(obs, deterministic=True)[0])


def test_weights_of_another_network_are_named_and_nothing_is_written(tmp_path):
    path = tmp_path / "small.zip"
    _plain_save(path, net_arch=[32, 32])
    with pytest.raises(PolicyFileError) as caught:
        write_sidecar(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: weights of another network than its sidecar "
                              "describes (ppo, net_arch=[64, 64], 67 observations")
    assert "(32, 67) in the file, (64, 67) in the network" in message
    assert not path.with_suffix(".json").exists()
    with pytest.raises(PolicyFileError, match=r"0.weight is \(32, 67\) in the file, "
                                              r"\(32, 51\)"):
        write_sidecar(path, net_arch=[32, 32], preview=1)
    write_sidecar(path, net_arch={"pi": [32, 32], "vf": [32, 32]})
    assert load_agent(f"ppo:{path}").config.preview == 2
    with pytest.raises(ValueError, match="net_arch must be a list of positive"):
        write_sidecar(path, net_arch=[32, 0], overwrite=True)
    sac = tmp_path / "sac.zip"
    _plain_save(sac, "sac")
    with pytest.raises(PolicyFileError, match=r"describes \(ppo, .*: no tensor '"):
        write_sidecar(sac)  # a SAC model described as PPO


def _with_sidecar(path, content):
    path.with_suffix(".json").write_text(SHIPPED_POLICY.with_suffix(".json").read_text())
    if isinstance(content, bytes):
        path.write_bytes(content)
    return f"ppo:{path}"


def test_bad_policy_files_get_one_line_naming_the_file(tmp_path):
    text = tmp_path / "text.zip"
    assert _error(_with_sidecar(text, b"not a policy\n")) == (
        f"{text}: not an SB3 policy file (not a zip archive)")
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("data", "{}")
    assert _error(_with_sidecar(empty, None)) == (
        f"{empty}: not an SB3 policy file (no policy.pth in the archive)")
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr("policy.pth", b"\x00garbage")
    assert _error(_with_sidecar(broken, None)).startswith(f"{broken}: unreadable policy.pth")
    missing = tmp_path / "missing.zip"
    assert _error(f"ppo:{missing}") == f"{missing}: no such policy file"
    assert isinstance(PolicyFileError("x"), ValueError)  # the CLI prints it in one line


def test_bad_sidecars_are_named(tmp_path):
    policy = tmp_path / "p.zip"
    policy.write_bytes(SHIPPED_POLICY.read_bytes())
    sidecar = policy.with_suffix(".json")
    sidecar.write_text("{not json")
    assert _error(f"ppo:{policy}").startswith(f"{sidecar}: not a JSON sidecar")
    sidecar.write_text("[1, 2]")
    assert "an object of settings expected, got list" in _error(f"ppo:{policy}")
    sidecar.write_text(json.dumps({"algo": "ppo", "mode": "sideways"}))
    assert _error(f"ppo:{policy}").startswith(f"{sidecar}: mode must be one of")
    sidecar.write_text(json.dumps({"algo": "ppo", "net_arch": {"actor": [64]}}))
    assert "net_arch keys must be among" in _error(f"ppo:{policy}")
    files = read_policy(f"sac:{SHIPPED_POLICY}")
    assert _error(files) == (f"{SHIPPED_POLICY.with_suffix('.json')}: the policy was "
                             "trained with 'ppo', not 'sac'")


def test_the_shipped_policies_still_load_bit_for_bit():
    """Reading policy.pth directly gives the network SB3's own loader gives."""
    from stable_baselines3 import PPO

    agent = load_agent("ppo")
    reference = PPO.load(SHIPPED_POLICY, device="cpu")
    obs = np.random.default_rng(SEED).normal(size=(8, 24))
    np.testing.assert_array_equal(agent.model.predict(obs, deterministic=True)[0],
                                  reference.predict(obs, deterministic=True)[0])
