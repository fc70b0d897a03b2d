import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402
import pickle  # noqa: E402
import warnings  # noqa: E402

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import stepstone_gym  # noqa: E402
from stepstone_gym.envs import RabbitStonesEnv  # noqa: E402
from stepstone_gym.gait import load_gait  # noqa: E402
from stepstone_gym.robot import Leg  # noqa: E402
from stepstone_gym.stones import ConstantProfile, StoneSequence, static_stones  # noqa: E402

PHYSICS = ["mujoco", "hybrid"]
REWARD_TERMS = ("reward_forward", "reward_landing", "reward_alive", "reward_torque",
                "reward_constraint")
IMPOSSIBLE = StoneSequence(steps=(ConstantProfile(2.0),), half_widths=(0.01,))


def hzd_controller():
    import agents.hzd as hzd

    return hzd.HZDController(hzd.HZDConfig())


def hzd_rollout(env, controller, seed=0, max_ticks=20000, scale=1.0, bias=None):
    """Drive env with the HZD controller from decoded observations; return the last info."""
    obs, info = env.reset(seed=seed)
    bias = np.zeros(4) if bias is None else bias
    for _ in range(max_ticks):
        d = env.layout.decode(obs)
        u = controller.control(d.q, d.qd, d.stance).u
        obs, _, terminated, truncated, info = env.step(np.clip(scale * u / 150.0 + bias, -1, 1))
        if terminated or truncated:
            return info, terminated, truncated
    return info, False, False


def constant_rollout(env, action, max_ticks=3000, seed=0):
    env.reset(seed=seed)
    for k in range(max_ticks):
        _, _, terminated, truncated, info = env.step(np.asarray(action, dtype=float))
        if terminated or truncated:
            return info, k
    return info, max_ticks


# --- registration and ecosystem ---------------------------------------------------------


def test_registration_is_idempotent():
    stepstone_gym.register_envs()
    stepstone_gym.register_envs()
    spec = gymnasium.spec(stepstone_gym.ENV_ID)
    assert spec.max_episode_steps == 20000
    assert spec.entry_point == "stepstone_gym.envs.rabbit_stones:RabbitStonesEnv"
    env = gymnasium.make("stepstone_gym/RabbitStones-v1", physics="hybrid")
    obs, _ = env.reset(seed=0)
    # 24 base entries, then the target stone (11) and two next stones (16 each).
    assert obs.shape == (67,) and env.unwrapped.layout.preview == 2
    assert "stepstone_gym/RabbitStones-v0" not in gymnasium.registry
    env.close()


@pytest.mark.parametrize("preview", [0, 2, 3])
@pytest.mark.parametrize("physics", PHYSICS)
def test_gymnasium_check_env(physics, preview):
    from gymnasium.utils.env_checker import check_env

    env = RabbitStonesEnv(physics=physics, render_mode="rgb_array", width=64, height=48,
                          preview=preview)
    assert env.observation_space.shape == (24 + (11 + 16 * preview if preview else 0),)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    # Allowed: the documented unbounded entries, and no spec (the registered env's
    # check, every render mode: test_rendering.py).
    allowed = ("infinity", "not having a spec")
    unexpected = [str(w.message) for w in caught
                  if "env_checker" in str(w.filename) and not any(a in str(w.message)
                                                                  for a in allowed)]
    assert not unexpected
    env.close()


@pytest.mark.parametrize("preview", [0, 2, 3])
@pytest.mark.parametrize("physics", PHYSICS)
def test_sb3_check_env(physics, preview):
    import stable_baselines3.common.env_checker as sb3_env_checker
    sb3_env_checker.check_env(RabbitStonesEnv(physics=physics, preview=preview), warn=True)


def test_sync_and_async_vector_envs():
    def make(physics):
        return lambda: gymnasium.make(stepstone_gym.ENV_ID, physics=physics)

    for vec in (gymnasium.vector.SyncVectorEnv([make("mujoco"), make("hybrid")]),
                gymnasium.vector.AsyncVectorEnv([make("mujoco"), make("mujoco")])):
        obs, infos = vec.reset(seed=3)
        assert obs.shape == (2, 67)
        assert np.all(infos["payload_kg"] >= 0.0)
        for _ in range(5):
            obs, rew, term, trunc, infos = vec.step(np.zeros((2, 4), dtype=np.float32))
        assert obs.shape == (2, 67) and rew.shape == (2,) and np.all(np.isfinite(obs))
        vec.close()


def test_pickle_round_trip():
    env = RabbitStonesEnv(physics="hybrid", scenario="static", n_stones=5, payload_range=(2, 3),
                          observe_payload=True)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.physics == "hybrid" and clone.scenario == "static" and clone.n_stones == 5
    obs_a, _ = env.reset(seed=11)
    obs_b, _ = clone.reset(seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    a = np.full(4, 0.05)
    np.testing.assert_array_equal(env.step(a)[0], clone.step(a)[0])


# --- determinism, reward, observation ---------------------------------------------------


@pytest.mark.parametrize("physics", PHYSICS)
def test_same_seed_same_trajectory_bit_for_bit(physics):
    def rollout():
        env = RabbitStonesEnv(physics=physics, scenario="random", n_stones=None)
        rng = np.random.default_rng(5)
        obs, info = env.reset(seed=7)
        out = [obs]
        for _ in range(400):
            obs, r, term, trunc, info = env.step(rng.uniform(-0.3, 0.3, 4))
            out.append(np.append(obs, [r, info["N"], info["F"]]))
            if term or trunc:
                obs, info = env.reset()
                out.append(obs)
        return out, info["payload_kg"]

    first, payload_a = rollout()
    second, payload_b = rollout()
    assert payload_a == payload_b
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("physics", PHYSICS)
def test_reward_is_sum_of_terms_and_info_complete(physics):
    env = RabbitStonesEnv(physics=physics)
    w = env.weights
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(300):
        a = rng.uniform(-1.2, 1.2, 4)
        x_before = float(env._backend.q[0])
        step_index = env._step_index
        _, reward, term, trunc, info = env.step(a)
        # Each term from its formula (the class docstring), independently of the env.
        expected = {
            "reward_forward": w["forward_reward_weight"] * (float(env._backend.q[0]) - x_before),
            "reward_alive": 0.0 if term else w["alive_reward_weight"],
            "reward_torque": -w["torque_cost_weight"] * float(np.sum(np.clip(a, -1, 1) ** 2)),
            "reward_constraint": -w["constraint_cost_weight"] * info["cost"],
            "reward_landing": 0.0,
        }
        if info["touchdown"]:
            half = env.stones.half_widths[step_index]
            centre = env.stones.steps[step_index].value(env._backend.report.touchdown_tau)
            off = abs(info["landing_position"] - centre)
            expected["reward_landing"] = w["landing_reward_weight"] * (1.0 - off / half)
        for key, value in expected.items():
            assert info[key] == pytest.approx(value, abs=1e-12), key
        assert reward == pytest.approx(sum(expected.values()), abs=1e-12)
        assert info["cost"] == (1.0 if any(info["cost_breakdown"].values()) else 0.0)
        assert set(info["cost_breakdown"]) == {"normal_force", "friction", "torque", "footstep"}
        for key in ("payload_kg", "stone_index", "window", "landing_position", "landing_margin",
                    "N", "F", "F_over_N", "torque_saturated", "termination", "success",
                    "touchdown", "step_index"):
            assert key in info
        if term or trunc:
            assert info["reward_alive"] == 0.0 or not term
            env.reset()


def test_reset_state_is_the_gait_post_impact_fixed_point():
    gait = load_gait()
    for physics in PHYSICS:
        env = RabbitStonesEnv(physics=physics, reset_noise_scale=0.0)
        obs, info = env.reset(seed=0)
        d = env.layout.decode(obs)
        assert d.stance is Leg.LEFT and d.tau == 0.0
        assert d.phase == pytest.approx(0.0, abs=1e-9)
        y, y_dot, *_ = gait.outputs(d.q, d.qd, d.stance)
        np.testing.assert_allclose(y, 0.0, atol=1e-6)
        np.testing.assert_allclose(y_dot, 0.0, atol=1e-4)
        assert d.p_sw == pytest.approx([-env.gait_step_length, 0.0], abs=1e-6)
        assert d.payload is None and 0.0 <= info["payload_kg"] <= 15.0
        # With noise the state stays within the noise of the fixed point.
        noisy = RabbitStonesEnv(physics=physics, reset_noise_scale=0.01)
        d_noisy = noisy.layout.decode(noisy.reset(seed=1)[0])
        np.testing.assert_allclose(d_noisy.q[2:], d.q[2:], atol=0.0100001)
        assert d_noisy.p_sw[1] >= -1e-9


@pytest.mark.parametrize("physics", PHYSICS)
def test_observations_finite_in_bounds_and_decodable(physics):
    env = RabbitStonesEnv(physics=physics, observe_payload=True, payload_range=(1.0, 4.0))
    # The payload stays at index 24, the preview follows it.
    assert env.observation_space.shape == (68,) and env.layout.payload == slice(24, 25)
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=2)
    for _ in range(500):
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        d = env.layout.decode(obs)
        assert d.payload == info["payload_kg"] and 1.0 <= d.payload <= 4.0
        assert (d.window.l_min, d.window.l_max) == info["window"]
        again = env.layout.encode(np.zeros(68), d.q, d.qd, d.q[1], int(d.stance), d.tau,
                                  d.phase, *d.p_sw, [d.window.l_min, d.window.l_max,
                                                     d.window.l_min_dot, d.window.l_max_dot,
                                                     d.window.l_min_ddot, d.window.l_max_ddot],
                                  d.payload, obs[env.layout.preview_block])
        np.testing.assert_array_equal(again, obs)
        obs, _, term, trunc, info = env.step(rng.uniform(-0.5, 0.5, 4))
        if term or trunc:
            obs, info = env.reset()


def test_payload_hidden_unless_observed_and_felt_alike_by_both_backends():
    normal = {}
    for physics in PHYSICS:
        for payload in (0.0, 15.0):
            env = RabbitStonesEnv(physics=physics, payload_range=(payload, payload))
            obs, info = env.reset(seed=0)
            assert obs.shape == (67,) and info["payload_kg"] == payload
            assert env.layout.decode(obs).payload is None
            _, _, _, _, info = env.step(np.zeros(4))
            assert info["cost_breakdown"]["normal_force"] == 0.0
            normal[physics, payload] = info["N"]
    for payload in (0.0, 15.0):
        assert normal["mujoco", payload] == pytest.approx(normal["hybrid", payload], rel=0.05)
    assert normal["hybrid", 15.0] > normal["hybrid", 0.0] + 10.0


# --- episode ends -----------------------------------------------------------------------


def test_terminations_mujoco():
    env = RabbitStonesEnv(physics="mujoco", payload_range=(0, 0), reset_noise_scale=0.0)
    info, _ = constant_rollout(env, [-1, -1, -1, -1])
    assert info["termination"] == "fall"
    # A robot lying on the ground: the torso touches it.
    env.reset(seed=0)
    data = env._backend.data
    data.qpos[1], data.qpos[2] = 0.05, 1.5
    import mujoco

    mujoco.mj_forward(env._backend.model, data)
    _, _, term, _, info = env.step(np.zeros(4))
    assert term and info["termination"] == "link_contact"


def test_terminations_hybrid():
    env = RabbitStonesEnv(physics="hybrid", payload_range=(0, 0), reset_noise_scale=0.0)
    for action, reason in (([-1, -1, -1, -1], "slip"), ([-1, 0, -1, -1], "liftoff"),
                           ([0, 0, -1, -1], "scuff")):
        info, _ = constant_rollout(env, action)
        assert info["termination"] == reason
        assert not info["success"]


def test_hybrid_fall():
    env = RabbitStonesEnv(physics="hybrid", scenario="static", payload_range=(0, 0),
                          reset_noise_scale=0.0)
    info, terminated, _ = hzd_rollout(env, hzd_controller(), scale=0.3,
                                      bias=np.array([-0.2, 0.0, -0.2, 0.0]))
    assert terminated and info["termination"] == "fall"


@pytest.mark.parametrize("physics", PHYSICS)
def test_missed_stone_and_low_friction_slip(physics):
    controller = hzd_controller()
    env = RabbitStonesEnv(physics=physics, stones=IMPOSSIBLE, payload_range=(0, 0))
    info, terminated, truncated = hzd_rollout(env, controller)
    assert terminated and not truncated and info["termination"] == "missed_stone"
    assert info["touchdown"] and info["landing_margin"] < 0 and info["landing_position"] > 0
    assert info["cost_breakdown"]["footstep"] == 1.0 and info["cost"] == 1.0
    assert info["step_index"] == 1
    slippery = RabbitStonesEnv(physics=physics, scenario="static", friction=0.02)
    info, terminated, _ = hzd_rollout(slippery, controller)
    assert terminated and info["termination"] == "slip"


@pytest.mark.parametrize("physics", PHYSICS)
def test_hzd_walks_the_static_stones(physics):
    env = RabbitStonesEnv(physics=physics, stones=static_stones(10, 0.425, 0.05))
    controller = hzd_controller()
    obs, info = env.reset(seed=0)
    landings = []
    for _ in range(8000):
        d = env.layout.decode(obs)
        obs, _, terminated, truncated, info = env.step(
            controller.control(d.q, d.qd, d.stance).u / 150.0)
        assert info["cost"] == 0.0, info["cost_breakdown"]
        if info["touchdown"]:
            landings.append(info["landing_position"])
            assert info["reward_landing"] > 0.0
        if terminated or truncated:
            break
    # The goal terminates (success, no failure named); only the time limit truncates.
    assert info["termination"] is None, info["termination"]
    assert terminated and not truncated and info["success"] and info["step_index"] == 10
    assert info["reward_alive"] == env.weights["alive_reward_weight"]
    d = env.layout.decode(obs)  # the last stone shown, nothing past it
    assert not d.next_valid.any() and len(d.preview_stones()) == 1
    assert np.allclose(landings, 0.425, atol=0.03)


def test_unbounded_static_stones_grow():
    env = RabbitStonesEnv(physics="mujoco", scenario="static", n_stones=None)
    info, terminated, truncated = hzd_rollout(env, hzd_controller(), max_ticks=8300)
    assert not terminated and not truncated
    assert info["step_index"] > 16  # past the first chunk of stones


# --- errors -----------------------------------------------------------------------------


def test_bad_actions_raise_and_out_of_range_is_clipped():
    env = RabbitStonesEnv(physics="hybrid")
    env.reset(seed=0)
    for bad in (np.zeros(3), np.zeros((4, 1)), [0.0, 0.0, np.nan, 0.0], [np.inf, 0, 0, 0]):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    _, _, _, _, info = env.step([3.0, 0.0, 0.0, 0.0])
    assert info["torque_saturated"] and info["cost_breakdown"]["torque"] == 1.0
    assert info["reward_torque"] == pytest.approx(-env.weights["torque_cost_weight"])
    _, _, _, _, info = env.step([0.5, 0.0, 0.0, 0.0])
    assert not info["torque_saturated"]


def test_step_after_end_raises():
    env = RabbitStonesEnv(physics="hybrid", payload_range=(0, 0), reset_noise_scale=0.0)
    constant_rollout(env, [-1, -1, -1, -1])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


@pytest.mark.parametrize("kwargs, match", [
    ({"physics": "bullet"}, "physics"),
    ({"scenario": "stairs"}, "scenario"),
    ({"n_stones": 0}, "n_stones"),
    ({"scenario": "paper", "n_stones": 11}, "n_stones"),
    ({"scenario": "paper", "n_stones": None}, "n_stones"),
    ({"stones": [0.4, 0.4]}, "stones"),
    ({"random_stone_config": {"nominal": 0.4}}, "random_stone_config"),
    ({"payload_range": (5.0, 1.0)}, "payload_range"),
    ({"payload_range": (-1.0, 1.0)}, "payload_range"),
    ({"payload_range": (0.0, math.inf)}, "payload_range"),
    ({"payload_offset_range": (0.1,)}, "payload_offset_range"),
    ({"observe_payload": "yes"}, "observe_payload"),
    ({"torque_cost_weight": -1.0}, "torque_cost_weight"),
    ({"forward_reward_weight": math.nan}, "forward_reward_weight"),
    ({"reset_noise_scale": 2.0}, "reset_noise_scale"),
    ({"friction": 0.0}, "friction"),
    ({"control_dt": 0.0007}, "control_dt"),
    ({"control_dt": 0.5, "physics": "hybrid"}, "control_dt"),
    ({"min_step_time": -0.1}, "min_step_time"),
    ({"render_mode": "ansi"}, "render_mode"),
    ({"width": 0}, "width"),
    ({"height": 1.5}, "height"),
])
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RabbitStonesEnv(**kwargs)


# --- rendering --------------------------------------------------------------------------


@pytest.mark.parametrize("physics", PHYSICS)
def test_render_rgb_array(physics):
    env = RabbitStonesEnv(physics=physics, render_mode="rgb_array", width=96, height=64)
    env.reset(seed=0)
    first = env.render()
    for _ in range(50):
        env.step(np.zeros(4))
    later = env.render()
    assert first.shape == (64, 96, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, later)
    env.close()
    assert RabbitStonesEnv(physics=physics).render() is None


def test_record_video(tmp_path):
    env = gymnasium.make(stepstone_gym.ENV_ID, physics="hybrid", render_mode="rgb_array",
                         width=64, height=64, max_episode_steps=40)
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda _: True,
                                         disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(4, dtype=np.float32))
        done = terminated or truncated
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_write_video(tmp_path):
    from stepstone_gym.rendering import write_video

    frames = [np.full((32, 48, 3), i * 20, dtype=np.uint8) for i in range(10)]
    path = write_video(frames, tmp_path / "clip.mp4", fps=10)
    assert path.stat().st_size > 0
    with pytest.raises(ValueError, match="frame"):
        write_video([], tmp_path / "empty.mp4", fps=10)
    with pytest.raises(ValueError, match="fps"):
        write_video(frames, tmp_path / "bad.mp4", fps=0)


def test_info_reports_the_footstep_barriers():
    import gymnasium as gym

    from stepstone_gym.footstep import footstep_barriers

    env = gym.make("stepstone_gym/RabbitStones-v1", physics="hybrid", reset_noise_scale=0.0)
    obs, _ = env.reset(seed=1)
    obs, *_, info = env.step(np.zeros(4, dtype=np.float32))
    d = env.unwrapped.layout.decode(obs)
    h1, h2 = footstep_barriers(d.p_sw[0], d.p_sw[1], d.window.l_min, d.window.l_max)
    assert info["barriers"]["h1"] == pytest.approx(h1)
    assert info["barriers"]["h2"] == pytest.approx(h2)
    assert h1 > 0.0 and h2 > 0.0  # the swing foot starts behind the stance foot


def test_custom_gait_starts_the_episode_on_its_orbit():
    from stepstone_gym.gait import Gait, load_gait

    shipped = load_gait()
    # A gait with the phase window shifted: the start state's phase follows the gait.
    other = Gait(alpha=shipped.alpha, theta_plus=shipped.theta_plus - 0.01,
                 theta_minus=shipped.theta_minus, info=shipped.info)
    env = RabbitStonesEnv(physics="hybrid", gait=other, reset_noise_scale=0.0)
    assert env.gait is other
    obs, _ = env.reset(seed=0)
    d = env.layout.decode(obs)
    # The post-impact state of `other`'s pre-impact orbit point (in stance coordinates).
    from stepstone_gym import robot
    from stepstone_gym.model import RabbitModel

    m = RabbitModel()
    pre = d.stance.other
    q = other.configuration(other.theta_minus, pre)
    qd = other.velocity(other.theta_minus, np.sqrt(2 * other.info["zeta_minus"]), pre)
    q, qd = m.pin(q, qd, pre, (0.0, 0.0))
    qd_plus = m.impact(q, qd, d.stance).qd_plus
    np.testing.assert_allclose(robot.to_westervelt(d.q, d.stance),
                               robot.to_westervelt(q, d.stance), atol=1e-9)
    np.testing.assert_allclose(robot.to_westervelt(d.qd, d.stance),
                               robot.to_westervelt(qd_plus, d.stance), atol=1e-9)
    shipped_env = RabbitStonesEnv(physics="hybrid", reset_noise_scale=0.0)
    obs0, _ = shipped_env.reset(seed=0)
    assert not np.allclose(obs0, obs)  # a different gait, a different start
    with pytest.raises(ValueError):
        RabbitStonesEnv(physics="hybrid", gait="walk fast")


@pytest.mark.parametrize("physics", ["hybrid", "mujoco"])
def test_state_vector_and_set_state(physics):
    from stepstone_gym import robot

    envs = [RabbitStonesEnv(physics=physics) for _ in range(2)]
    for env in envs:
        env.reset(seed=3)
        for _ in range(40):
            env.step(np.zeros(4, dtype=np.float32))
    state = envs[0].state_vector()
    assert state.shape == (14,)
    np.testing.assert_array_equal(state, np.concatenate([envs[0].unwrapped._backend.q,
                                                         envs[0].unwrapped._backend.qd]))
    q, qd = state[:7].copy(), state[7:].copy()
    qd[robot.PITCH] += 0.3  # a push on the torso
    obs = [env.set_state(q, qd) for env in envs]
    got = envs[0].state_vector()
    angles = slice(robot.PITCH, robot.NQ)
    np.testing.assert_array_equal(got[angles], q[angles])
    np.testing.assert_array_equal(got[7:][angles], qd[angles])
    if physics == "mujoco":
        np.testing.assert_array_equal(got, np.concatenate([q, qd]))
    decoded = envs[0].layout.decode(obs[0])
    np.testing.assert_array_equal(decoded.qd[angles], got[7:][angles])
    # The same state set at the same tick: the same continuation.
    np.testing.assert_array_equal(obs[0], obs[1])
    steps = [env.step(np.full(4, 0.1, dtype=np.float32)) for env in envs]
    np.testing.assert_array_equal(steps[0][0], steps[1][0])
    with pytest.raises(ValueError, match="shape"):
        envs[0].set_state(q[:6], qd)
    with pytest.raises(ValueError, match="finite"):
        envs[0].set_state(np.full(7, np.nan), qd)
    with pytest.raises(RuntimeError, match="reset"):
        RabbitStonesEnv(physics=physics).set_state(q, qd)


def test_rendered_frames_carry_the_caption_and_action_repeat_makes_real_time_video():
    from stepstone_gym.wrappers import ActionRepeat

    frames = {}
    for overlay in (True, False):
        env = RabbitStonesEnv(physics="hybrid", render_mode="rgb_array", width=160,
                              height=120, render_overlay=overlay)
        env.reset(seed=2)
        frames[overlay] = env.render()
        lines = env._overlay_lines()
        env.close()
    assert frames[True].shape == frames[False].shape == (120, 160, 3)
    band = 6 + 12 * len(lines)
    assert not np.array_equal(frames[True][:band], frames[False][:band])
    np.testing.assert_array_equal(frames[True][band:], frames[False][band:])
    assert lines[0].startswith("t =  0.000 s   step 1")
    assert f"payload {env.payload_kg:4.1f} kg" in lines[1] and "target window" in lines[2]
    with pytest.raises(ValueError, match="render_overlay must be a bool"):
        RabbitStonesEnv(render_overlay=1)
    assert ActionRepeat(RabbitStonesEnv(), 20).metadata["render_fps"] == 50
