"""Rendering headless: the env checkers pass on the registered env, "human" degrades."""

import warnings

import gymnasium
import numpy as np
import pytest

import stepstone_gym
from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.rendering import HeadlessWarning, has_display


@pytest.fixture
def headless(monkeypatch):
    """No display (EGL is the session's OpenGL backend: tests/conftest.py)."""
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not has_display()


def test_display_detection(monkeypatch, headless):
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert has_display()
    monkeypatch.delenv("WAYLAND_DISPLAY")
    monkeypatch.setenv("DISPLAY", ":0")
    assert has_display()


def test_gymnasium_check_env_on_the_default_env(headless):
    """With a spec the checker re-makes the env in every declared mode and renders."""
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(stepstone_gym.ENV_ID)
    assert env.unwrapped.render_mode is None
    assert env.unwrapped.metadata["render_modes"] == ["human", "rgb_array"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    headless_warnings = [w for w in caught if issubclass(w.category, HeadlessWarning)]
    assert len(headless_warnings) == 1  # "human": one warning, however many frames
    assert "without a display" in str(headless_warnings[0].message)
    # Besides it only the documented unbounded observation entries, and the advice to
    # check the raw env (gymnasium.make wraps it).
    allowed = ("infinity", "wrapper applied")
    unexpected = [str(w.message) for w in caught if "env_checker" in str(w.filename)
                  and not any(a in str(w.message) for a in allowed)]
    assert not unexpected
    env.close()


@pytest.mark.parametrize("render_mode", [None, "human", "rgb_array"])
def test_sb3_check_env_with_the_render_check(headless, render_mode):
    import stable_baselines3.common.env_checker as sb3_env_checker

    env = gymnasium.make(stepstone_gym.ENV_ID, render_mode=render_mode, width=64, height=48)
    sb3_env_checker.check_env(env, warn=True, skip_render_check=False)


def test_human_mode_without_display_warns_once_and_runs(headless):
    env = RabbitStonesEnv(physics="hybrid", render_mode="human")
    with pytest.warns(HeadlessWarning, match="render_mode='rgb_array'"):
        obs, _ = env.reset(seed=0)  # "human" renders on reset and on every step
    assert not env._renderer.draws
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning
        for _ in range(3):
            obs, *_ = env.step(np.zeros(4, dtype=np.float32))
        assert env.render() is None
    assert np.all(np.isfinite(obs))
    env.close()


def test_the_rgb_array_renderer_still_draws_headless(headless):
    env = RabbitStonesEnv(physics="hybrid", render_mode="rgb_array", width=32, height=24,
                          render_overlay=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (24, 32, 3) and frame.dtype == np.uint8 and frame.any()
    assert env._renderer.draws
    env.close()

