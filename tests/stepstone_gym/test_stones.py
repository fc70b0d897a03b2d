import json
import math

import numpy as np
import pytest

from stepstone_gym.stones import (
    ConstantProfile,
    LinearProfile,
    RampProfile,
    RandomStoneConfig,
    SineProfile,
    StoneSequence,
    StoneSpecError,
    StoneWindow,
    paper_stones,
    random_stones,
    static_stones,
)

PROFILES = [
    ConstantProfile(0.4),
    LinearProfile(offset=0.3, slope=0.4),
    SineProfile(offset=0.45, amplitude=-0.1, omega=8.0),
    SineProfile(offset=0.4, amplitude=0.05, omega=15.0, phase=0.7),
    RampProfile(knots=((0.15, 0.2), (0.3, 0.5))),
    RampProfile(knots=((0.0, 0.4), (0.1, 0.45), (0.25, 0.35))),
]

PAPER_FORMULAS = [
    lambda t: 0.2 if t < 0.15 else (0.2 + 2 * (t - 0.15) if t <= 0.3 else 0.5),
    lambda t: 0.45 - 0.1 * math.sin(8 * t),
    lambda t: 0.5 - 0.2 * t,
    lambda t: 0.3 + 0.4 * t,
    lambda t: 0.35 + 0.06 * math.sin(15 * t),
    lambda t: 0.3 + 0.2 * t,
    lambda t: 0.4 - 0.08 * math.sin(10 * t),
    lambda t: 0.25 + 0.4 * t,
    lambda t: 0.6 - 0.4 * t,
    lambda t: 0.4 + 0.05 * math.sin(15 * t),
]


# --- paper profiles ---------------------------------------------------------------------


def test_paper_stones_match_formulas():
    stones = paper_stones()
    assert len(stones) == 10
    assert stones.half_widths == (0.025,) * 10
    for i, formula in enumerate(PAPER_FORMULAS):
        for tau in (0.0, 0.1, 0.15, 0.2, 0.3, 0.37, 0.45, 0.6):
            assert stones.steps[i].value(tau) == pytest.approx(formula(tau), abs=1e-12), (i, tau)


def test_paper_ramp_rate():
    ramp = paper_stones().steps[0]
    assert ramp.rate(0.1) == 0.0
    assert ramp.rate(0.15) == pytest.approx(2.0)
    assert ramp.rate(0.2) == pytest.approx(2.0)
    assert ramp.rate(0.3) == 0.0
    assert ramp.rate(0.4) == 0.0
    assert ramp.accel(0.2) == 0.0


# --- derivatives ------------------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: type(p).__name__)
def test_rate_and_accel_match_finite_differences(profile):
    h = 1e-6
    # Avoid the ramp kinks, where the derivative is one-sided by design.
    taus = [t for t in np.linspace(-0.1, 0.6, 71) if all(
        abs(t - k) > 10 * h for k in (0.0, 0.1, 0.15, 0.25, 0.3))]
    for tau in taus:
        tau = float(tau)
        fd_rate = (profile.value(tau + h) - profile.value(tau - h)) / (2 * h)
        assert profile.rate(tau) == pytest.approx(fd_rate, abs=1e-6), tau
        fd_accel = (profile.rate(tau + h) - profile.rate(tau - h)) / (2 * h)
        assert profile.accel(tau) == pytest.approx(fd_accel, abs=1e-4), tau
        h2 = 1e-4
        fd2 = (profile.value(tau + h2) - 2 * profile.value(tau) + profile.value(tau - h2)) / h2**2
        assert profile.accel(tau) == pytest.approx(fd2, abs=1e-3), tau


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: type(p).__name__)
def test_array_matches_scalar(profile):
    taus = np.linspace(-0.2, 0.7, 91).reshape(7, 13)
    for method in ("value", "rate", "accel"):
        out = getattr(profile, method)(taus)
        assert isinstance(out, np.ndarray) and out.shape == taus.shape
        expected = [getattr(profile, method)(float(t)) for t in taus.ravel()]
        np.testing.assert_allclose(out.ravel(), expected, atol=1e-12)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: type(p).__name__)
def test_scalar_returns_float(profile):
    for method in ("value", "rate", "accel"):
        assert isinstance(getattr(profile, method)(0.2), float)
        assert isinstance(getattr(profile, method)(np.float64(0.2)), float)


def test_ramp_held_outside_and_continuous():
    ramp = RampProfile(knots=[[0.0, 0.4], [0.1, 0.45], [0.25, 0.35]])
    assert ramp.knots == ((0.0, 0.4), (0.1, 0.45), (0.25, 0.35))
    assert ramp.value(-1.0) == 0.4
    assert ramp.value(5.0) == 0.35
    assert ramp.value(0.1) == pytest.approx(0.45)
    assert ramp.value(0.175) == pytest.approx(0.4)
    assert ramp.rate(0.1) == pytest.approx(-0.1 / 0.15)  # right-sided at the kink
    assert ramp.rate(0.0) == pytest.approx(0.5)
    assert ramp.rate(-0.01) == 0.0


# --- windows ------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: type(p).__name__)
def test_window_is_value_plus_minus_half_width(profile):
    seq = StoneSequence(steps=(ConstantProfile(0.1), profile), half_widths=(0.01, 0.03))
    for tau in (0.0, 0.12, 0.2, 0.33, 0.5):
        w = seq.window(1, tau)
        assert isinstance(w, StoneWindow)
        assert w.center == pytest.approx(profile.value(tau))
        assert w.l_min == pytest.approx(profile.value(tau) - 0.03)
        assert w.l_max == pytest.approx(profile.value(tau) + 0.03)
        assert w.l_min_dot == w.l_max_dot == pytest.approx(profile.rate(tau))
        assert w.l_min_ddot == w.l_max_ddot == pytest.approx(profile.accel(tau))
        assert w.contains(w.center) and w.contains(w.l_min) and w.contains(w.l_max)
        assert not w.contains(w.l_max + 1e-9) and not w.contains(w.l_min - 1e-9)


def test_window_index_errors():
    seq = static_stones(3)
    with pytest.raises(IndexError):
        seq.window(3, 0.0)
    with pytest.raises(IndexError):
        seq.window(-1, 0.0)


def test_stone_window_validation():
    with pytest.raises(ValueError, match="l_min <= center <= l_max"):
        StoneWindow(0.5, 0.4, 0.0, 0.0, 0.0, 0.0, 0.45)
    with pytest.raises(ValueError, match="finite"):
        StoneWindow(0.3, 0.4, math.nan, 0.0, 0.0, 0.0, 0.35)


def test_static_stones():
    seq = static_stones(4, distance=0.35, half_width=0.02)
    assert len(seq) == 4
    w = seq.window(2, 0.3)
    assert (w.l_min, w.center, w.l_max) == pytest.approx((0.33, 0.35, 0.37))
    assert w.l_min_dot == w.l_max_ddot == 0.0
    assert len(static_stones(1)) == 1 and static_stones(1).steps[0].value(0.0) == 0.40
    for bad in (0, -2, 1.5, True):
        with pytest.raises(StoneSpecError, match="n must be"):
            static_stones(bad)
    with pytest.raises(StoneSpecError, match="half_widths"):
        static_stones(2, half_width=0.0)


# --- construction validation --------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ConstantProfile(math.inf), "'value' must be finite"),
        (lambda: LinearProfile(0.3, "x"), "'slope' must be a number"),
        (lambda: SineProfile(0.3, 0.1, math.nan), "'omega' must be finite"),
        (lambda: RampProfile(((0.0, 0.1),)), "at least 2 knots"),
        (lambda: RampProfile(((0.1, 0.1), (0.1, 0.2))), "strictly increase"),
        (lambda: RampProfile(((0.0, 0.1), (0.1,))), r"knots\[1\] must be a \[tau, value\] pair"),
        (lambda: StoneSequence((), ()), "at least one step"),
        (lambda: StoneSequence((ConstantProfile(0.4),), (0.1, 0.2)), "1 steps but 2"),
        (lambda: StoneSequence((0.4,), (0.1,)), r"steps\[0\] must be a profile"),
        (lambda: StoneSequence((ConstantProfile(0.4),), (-0.1,)), "must be positive"),
    ],
)
def test_constructor_validation(make, match):
    with pytest.raises(StoneSpecError, match=match):
        make()


def test_sequence_accepts_lists_and_is_hashable():
    seq = StoneSequence(steps=[ConstantProfile(1)], half_widths=[1])
    assert seq.steps == (ConstantProfile(1.0),) and seq.half_widths == (1.0,)
    assert hash(seq) == hash(StoneSequence((ConstantProfile(1.0),), (1.0,)))


# --- JSON ---------------------------------------------------------------------------------


def test_json_round_trip(tmp_path):
    seq = StoneSequence(steps=tuple(PROFILES), half_widths=(0.025, 0.025, 0.03, 0.025, 0.025, 0.01))
    data = seq.to_dict()
    assert data["half_width"] == 0.025
    assert data["steps"][2]["half_width"] == 0.03 and "half_width" not in data["steps"][0]
    assert StoneSequence.from_dict(json.loads(json.dumps(data))) == seq
    path = tmp_path / "stones.json"
    seq.save(path)
    assert StoneSequence.load(path) == seq
    assert StoneSequence.load(str(path)) == seq


def test_paper_file_round_trip(tmp_path):
    path = tmp_path / "paper.json"
    paper_stones().save(path)
    assert StoneSequence.load(path) == paper_stones()


def test_sine_phase_optional_and_step_half_width():
    seq = StoneSequence.from_dict({
        "steps": [
            {"kind": "sine", "offset": 0.4, "amplitude": 0.1, "omega": 2, "half_width": 0.02},
        ],
    })
    assert seq.steps[0] == SineProfile(0.4, 0.1, 2.0, 0.0)
    assert seq.half_widths == (0.02,)


def _spec(*steps, **top):
    return {"half_width": 0.025, "steps": list(steps), **top}


GOOD = {"kind": "constant", "value": 0.4}


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ([], "stone spec must be an object"),
        ({"half_width": 0.025}, "stone spec needs 'steps'"),
        (_spec(), "'steps' must not be empty"),
        ({"half_width": 0.025, "steps": "abc"}, "'steps' must be a list"),
        (_spec(GOOD, extra=1), "unknown top-level key.*'extra'"),
        ({"half_width": 0.0, "steps": [GOOD]}, "^half_width must be positive"),
        ({"half_width": -0.1, "steps": [GOOD]}, "^half_width must be positive"),
        ({"half_width": math.nan, "steps": [GOOD]}, "^half_width must be finite"),
        ({"steps": [GOOD]}, r"^steps\[0\]: no 'half_width'"),
        (_spec(GOOD, 3), r"^steps\[1\]: profile must be an object"),
        (_spec(GOOD, {"value": 0.4}), r"^steps\[1\]: profile needs 'kind'"),
        (_spec(GOOD, {"kind": "cubic"}), r"^steps\[1\]: unknown profile kind 'cubic'"),
        (_spec({"kind": ["sine"]}), r"^steps\[0\]: unknown profile kind \['sine'\]"),
        (_spec(GOOD, GOOD, GOOD, {"kind": "sine", "offset": 0.4, "amplitude": 0.1}),
         r"^steps\[3\]: 'sine' profile needs 'omega'$"),
        (_spec({"kind": "constant"}), r"^steps\[0\]: 'constant' profile needs 'value'"),
        (_spec({"kind": "linear", "offset": 0.3}), r"^steps\[0\]: 'linear' profile needs 'slope'"),
        (_spec({"kind": "ramp"}), r"^steps\[0\]: 'ramp' profile needs 'knots'"),
        (_spec(GOOD, {"kind": "constant", "value": 0.4, "slope": 1}),
         r"^steps\[1\]: unknown key\(s\) 'slope' for 'constant' profile"),
        (_spec({"kind": "linear", "offset": math.inf, "slope": 0}),
         r"^steps\[0\]: 'linear' profile 'offset' must be finite"),
        (_spec({"kind": "linear", "offset": "0.3", "slope": 0}),
         r"^steps\[0\]: 'linear' profile 'offset' must be a number"),
        (_spec({"kind": "constant", "value": True}), r"^steps\[0\]: .* must be a number"),
        (_spec({"kind": "sine", "offset": 0.4, "amplitude": 0.1, "omega": 1, "phase": math.nan}),
         r"^steps\[0\]: 'sine' profile 'phase' must be finite"),
        (_spec(GOOD, {"kind": "constant", "value": 0.4, "half_width": 0}),
         r"^steps\[1\]: 'half_width' must be positive"),
        (_spec(GOOD, {"kind": "constant", "value": 0.4, "half_width": -0.01}),
         r"^steps\[1\]: 'half_width' must be positive"),
        (_spec({"kind": "ramp", "knots": [[0.2, 0.3], [0.1, 0.4]]}),
         r"^steps\[0\]: 'ramp' profile knots must strictly increase"),
        (_spec({"kind": "ramp", "knots": [[0.2, 0.3], [0.2, 0.4]]}),
         r"^steps\[0\]: 'ramp' profile knots must strictly increase"),
        (_spec({"kind": "ramp", "knots": [[0.2, 0.3]]}),
         r"^steps\[0\]: 'ramp' profile needs at least 2 knots"),
        (_spec({"kind": "ramp", "knots": [[0.2, 0.3], [0.4]]}),
         r"^steps\[0\]: 'ramp' profile knots\[1\] must be a \[tau, value\] pair"),
        (_spec({"kind": "ramp", "knots": 0.3}), r"^steps\[0\]: 'ramp' profile 'knots' must be"),
        (_spec({"kind": "ramp", "knots": [[0.2, 0.3], [0.4, math.inf]]}),
         r"^steps\[0\]: 'ramp' profile knots\[1\] value must be finite"),
    ],
)
def test_malformed_spec(data, match):
    with pytest.raises(StoneSpecError, match=match):
        StoneSequence.from_dict(data)


def test_stone_spec_error_is_value_error():
    assert issubclass(StoneSpecError, ValueError)


def test_load_not_json(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{\"steps\": [", encoding="utf-8")
    with pytest.raises(StoneSpecError, match="bad.json: not valid JSON"):
        StoneSequence.load(path)


def test_load_names_file_and_entry(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text('{"half_width": 0.025, "steps": [{"kind": "constant", "value": NaN}]}',
                    encoding="utf-8")
    with pytest.raises(StoneSpecError, match=r"nan.json: steps\[0\]: .*'value' must be finite"):
        StoneSequence.load(path)


# --- random stones ------------------------------------------------------------------------


def _assert_in_envelope(seq, config):
    lo, hi = config.landing_window
    taus = np.linspace(lo, hi, 2001)
    for i, profile in enumerate(seq.steps):
        values = profile.value(taus)
        rates = profile.rate(taus)
        assert np.all(np.abs(values - config.nominal) <= config.max_deviation + 1e-12), i
        assert np.all(np.abs(rates) <= config.max_rate + 1e-12), i
        # Scalar path agrees with the vectorized one used above.
        assert profile.value(float(taus[7])) == pytest.approx(values[7], abs=1e-12)
    assert seq.half_widths == (config.half_width,) * len(seq)


@pytest.mark.parametrize("seed", range(40))
def test_random_stones_inside_envelope(seed):
    config = RandomStoneConfig()
    seq = random_stones(np.random.default_rng(seed), 25, config)
    assert len(seq) == 25
    _assert_in_envelope(seq, config)


@pytest.mark.parametrize("family", ["constant", "linear", "sine", "ramp"])
def test_random_stones_each_family(family):
    config = RandomStoneConfig(nominal=0.35, landing_window=(0.2, 0.45), max_deviation=0.08,
                               max_rate=0.6, families=(family,), half_width=0.02)
    for seed in range(30):
        seq = random_stones(np.random.default_rng(seed), 10, config)
        assert all(p.kind == family for p in seq.steps)
        _assert_in_envelope(seq, config)


def test_random_stones_tight_envelope():
    config = RandomStoneConfig(max_deviation=0.0, max_rate=0.0)
    seq = random_stones(np.random.default_rng(1), 20, config)
    _assert_in_envelope(seq, config)


def test_random_stones_reproducible_and_varied():
    a = random_stones(np.random.default_rng(123), 30)
    b = random_stones(np.random.default_rng(123), 30)
    c = random_stones(np.random.default_rng(124), 30)
    assert a == b
    assert a != c
    assert {p.kind for p in a.steps} == {"constant", "linear", "sine", "ramp"}
    assert StoneSequence.from_dict(a.to_dict()) == a


def test_random_stones_argument_errors():
    with pytest.raises(TypeError, match="Generator"):
        random_stones(np.random.RandomState(0), 3)
    with pytest.raises(StoneSpecError, match="n must be"):
        random_stones(np.random.default_rng(0), 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"nominal": 0.0}, "nominal must be positive"),
        ({"half_width": -0.01}, "half_width must be positive"),
        ({"max_deviation": -0.01}, "max_deviation must be >= 0"),
        ({"max_rate": math.nan}, "max_rate must be finite"),
        ({"landing_window": (0.5, 0.3)}, "landing_window must satisfy"),
        ({"landing_window": (-0.1, 0.3)}, "landing_window must satisfy"),
        ({"landing_window": (0.3,)}, "landing_window must be a"),
        ({"omega_range": (0.0, 5.0)}, "omega_range must satisfy"),
        ({"ramp_duration": (0.3, 0.1)}, "ramp_duration must satisfy"),
        ({"families": ()}, "families must not be empty"),
        ({"families": ("sine", "cubic")}, "unknown families"),
        ({"families": ("sine", "sine")}, "must not repeat"),
    ],
)
def test_random_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomStoneConfig(**kwargs)


def test_random_config_normalizes():
    config = RandomStoneConfig(landing_window=[0, 1], families=["ramp"])
    assert config.landing_window == (0.0, 1.0) and config.families == ("ramp",)
