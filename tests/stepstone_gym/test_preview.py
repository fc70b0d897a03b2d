"""The observation's stone preview: layout, decoding, flags, errors."""

import numpy as np
import pytest

from stepstone_gym.envs.rabbit_stones import RabbitStonesEnv
from stepstone_gym.envs.task import nominal_step_duration
from stepstone_gym.gait import load_gait
from stepstone_gym.observation import PROFILE_WIDTH, ObservationLayout
from stepstone_gym.stones import (
    ConstantProfile,
    LinearProfile,
    RampProfile,
    RandomStoneConfig,
    SineProfile,
    StoneSequence,
    paper_stones,
    random_stones,
    unpack_profile,
)

TAUS = (0.0, 0.1, 0.23, 0.35, 0.473, 0.9)
THREE = StoneSequence(steps=(ConstantProfile(0.4), LinearProfile(0.3, 0.4),
                             SineProfile(0.45, -0.1, 8.0, 0.3)),
                      half_widths=(0.02, 0.03, 0.04))


def _observation(layout, stones, index):
    """An observation whose preview is that of step ``index`` (the base entries zero)."""
    obs = np.zeros(layout.size)
    obs[layout.preview_block] = layout.preview_entries(stones, index,
                                                       nominal_step_duration(load_gait()))
    return obs


def test_layout_sizes_names_and_prefix():
    assert ObservationLayout(preview=0).size == 24
    assert ObservationLayout(observe_payload=True, preview=0).size == 25
    two, three = ObservationLayout(preview=2), ObservationLayout(preview=3)
    assert (two.size, three.size) == (67, 83) and PROFILE_WIDTH == 10
    # A smaller preview is a prefix of a larger one: same names, same places.
    assert three.names[:two.size] == two.names
    assert two.names[24] == "stone0.profile[0]" and two.names[35] == "stone1.valid"
    assert two.names[-2:] == ("stone2.window_rate[0]", "stone2.window_rate[1]")
    payload = ObservationLayout(observe_payload=True, preview=2)
    assert payload.payload == slice(24, 25) and payload.preview_block == slice(25, 68)
    with pytest.raises(ValueError, match="preview must be >= 0"):
        ObservationLayout(preview=-1)


def test_bounds_are_honest():
    layout = ObservationLayout(preview=2)
    for s in layout.next_valid:
        assert (layout.low[s], layout.high[s]) == (0.0, 1.0)
    for s in layout.stone_profile:  # the kind code
        assert (layout.low[s.start], layout.high[s.start]) == (0.0, 3.0)
        assert np.isinf(layout.high[s.start + 1])
    for s in layout.stone_half_width:
        assert layout.low[s] == 0.0


@pytest.mark.parametrize("profile", [
    ConstantProfile(0.41), LinearProfile(0.3, -0.2), SineProfile(0.45, -0.1, 8.0, 0.7),
    RampProfile(((0.15, 0.2), (0.3, 0.5))), RampProfile(((0.0, 0.3), (0.1, 0.35), (0.4, 0.5))),
])
def test_unpack_inverts_pack(profile):
    row = np.zeros(PROFILE_WIDTH)
    row[:len(profile.packed())] = profile.packed()
    again = unpack_profile(row)
    assert again == profile and again.packed() == profile.packed()
    for tau in TAUS:
        assert (again.value(tau), again.rate(tau)) == (profile.value(tau), profile.rate(tau))


def test_unpack_rejects_a_row_that_is_no_profile():
    with pytest.raises(ValueError, match="not a packed profile row"):
        unpack_profile(np.array([7.0, 0.1]))
    with pytest.raises(ValueError, match="not a packed profile row"):
        unpack_profile(np.array([3.0, 4.0, 0.0, 0.1]))  # a ramp of 4 knots needs 13


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_decoded_preview_rebuilds_the_stones(seed):
    stones = random_stones(np.random.default_rng(seed), 8, RandomStoneConfig())
    layout = ObservationLayout(preview=3)
    tau_next = nominal_step_duration(load_gait())
    for index in range(len(stones)):
        d = layout.decode(_observation(layout, stones, index))
        shown = d.preview_stones()
        assert len(shown) == min(4, len(stones) - index)
        for j in range(len(shown)):
            for tau in TAUS:
                assert shown.window(j, tau) == stones.window(index + j, tau)
        for j in range(1, len(shown)):  # the next stones' windows at the nominal duration
            w = stones.window(index + j, tau_next)
            assert tuple(d.next_windows[j - 1]) == (w.l_min, w.l_max, w.l_min_dot, w.l_max_dot)


def test_flags_past_the_last_stone():
    layout = ObservationLayout(preview=3)
    d = layout.decode(_observation(layout, THREE, 0))
    assert d.next_valid.tolist() == [True, True, False]
    obs = _observation(layout, THREE, 1)
    assert layout.decode(obs).next_valid.tolist() == [True, False, False]
    for j in (2, 3):  # stones 3 and 4 of step 1 do not exist: every entry zero
        for s in (layout.next_valid[j - 1], layout.stone_profile[j], layout.stone_half_width[j],
                  layout.next_window[j - 1], layout.next_window_rate[j - 1]):
            assert not obs[s].any()
    last = layout.decode(_observation(layout, THREE, 2))
    assert not last.next_valid.any() and last.preview_stones().steps == THREE.steps[2:]


def test_env_observation_previews_its_stones():
    env = RabbitStonesEnv(physics="hybrid", preview=3)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    shown = env.layout.decode(obs).preview_stones()
    assert shown == StoneSequence(steps=paper_stones().steps[:4],
                                  half_widths=paper_stones().half_widths[:4])
    # Equal information at K = 2: the preview-2 observation is the prefix.
    small = RabbitStonesEnv(physics="hybrid", preview=2)
    np.testing.assert_array_equal(small.reset(seed=0)[0], obs[:small.layout.size])
    with pytest.raises(ValueError, match="no stone preview"):
        RabbitStonesEnv(physics="hybrid", preview=0).layout.decode(
            RabbitStonesEnv(physics="hybrid", preview=0).reset(seed=0)[0]).preview_stones()


def test_unbounded_stones_grow_ahead_of_the_preview():
    env = RabbitStonesEnv(physics="hybrid", scenario="static", n_stones=None, preview=20)
    obs, _ = env.reset(seed=0)
    assert len(env.stones) >= 21 and env.layout.decode(obs).next_valid.all()


def test_long_ramp_is_refused_with_a_preview():
    ramp = RampProfile(((0.0, 0.3), (0.1, 0.35), (0.2, 0.4), (0.4, 0.45)))  # 13 numbers
    stones = StoneSequence(steps=(ConstantProfile(0.4), ramp), half_widths=(0.03, 0.03))
    with pytest.raises(ValueError, match=r"preview=2 shows profiles of at most 10 packed"):
        RabbitStonesEnv(physics="hybrid", stones=stones)
    assert RabbitStonesEnv(physics="hybrid", stones=stones, preview=0).reset(seed=0)[0].shape \
        == (24,)


def test_preview_needs_the_gait_step_duration():
    shipped = load_gait()
    from stepstone_gym.gait import Gait

    bare = Gait(alpha=shipped.alpha, theta_plus=shipped.theta_plus,
                theta_minus=shipped.theta_minus, info={"zeta_minus": shipped.info["zeta_minus"]})
    with pytest.raises(ValueError, match="nominal step duration"):
        RabbitStonesEnv(physics="hybrid", gait=bare)
    assert RabbitStonesEnv(physics="hybrid", gait=bare, preview=0).layout.size == 24
