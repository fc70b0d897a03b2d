"""Scenario families: the one map from ``scenario`` (+ ``difficulty``) + rng + n to stones.

:func:`make_stones` is what the environment calls at every reset (and to grow an
unbounded sequence). The families:

* ``"paper"``: the paper's ten profiles (:func:`~stepstone_gym.stones.paper_stones`),
  the first ``n``; no randomness.
* ``"paper-jitter"``: the same ten profiles, each parameter perturbed uniformly within
  the bounds below (:func:`paper_jitter_stones`), redrawn every episode.
* ``"random"``: :func:`~stepstone_gym.stones.random_stones` in the envelope of a
  difficulty (:func:`difficulty_config`), centred on the environment gait's step length.
* ``"static"``: motionless stones at the gait's step length (half width 0.025 m).
* ``"wide"``, ``"wide-static"``: stones whose step lengths span the gait family's range
  (:func:`wide_stones`), moving (the medium difficulty's motion about each centre) or
  still.

How the difficulties are set (not tuned on any agent's success; the numbers follow from
the library's gaits and the paper's stones). The gait library
(:mod:`safety_filter.rabbit.library`) steps 0.425 m (the shipped gait, 0.90 m/s, 0.47 s a
step), 0.380 m and 0.360 m (0.75 m/s, 0.51 and 0.48 s); a stone's window is its centre
+/- 0.025 m; the paper's stones move at about 0.35 m/s at touchdown, their sines peak at
0.8-0.9 m/s (0.1 x 8, 0.08 x 10, 0.06 x 15), their centres at touchdown spread over
about +/- 0.08 m. A gait takes a stone without stretching or shortening its step when
its step length lies in the window, i.e. the centre is within one half width of it; a
stone that moves at ``v`` shifts by ``v * dt`` when the foot lands ``dt`` early or late
(:data:`TIMING_SLOP`, 0.05 s: more than the spread of the library's step durations).

| difficulty | spread about the gait | peak speed | short stones        |
|------------|-----------------------|------------|---------------------|
| easy       | +/- 0.020 m           | 0.10 m/s   | none                |
| medium     | +/- 0.025 m           | 0.35 m/s   | 1/3, independently  |
| hard       | +/- 0.08 m            | 0.80 m/s   | 1/2, in runs of 4   |

* easy: stones a single gait takes. 0.020 + 0.10 x 0.05 = 0.025 m: the shipped gait's
  own step lands in every window, even 0.05 s early or late.
* medium: within the library's span of step lengths. Every window holds a library
  gait's step (the long stones the shipped gait's, the short ones the 0.360 m gait's);
  speeds up to the paper's at touchdown, drawn uniformly: paper-like some of the time.
* hard: the paper's spread and peak speeds, and short stones in a row, reaching
  beyond the library's span (0.360 - 0.08 m).

"Short" stones are centred on the library's shortest step (:data:`SHORT_STEP`) instead
of the gait's; in "hard" their labels persist (``short_persistence`` 0.5 at a share of
1/2: runs of 1 / (0.5 x 0.5) = 4 stones on average). Every difficulty keeps the
envelope over :data:`LANDING_WINDOW`, the library's step durations widened by
:data:`TIMING_SLOP` on each side.

Wide stones (:func:`wide_stones`). The centres walk over :data:`WIDE_RANGE`, the shipped
gait family's step lengths (0.25-0.60 m) less a half width at each end, so every window
holds a member's step; consecutive centres differ by at most :data:`WIDE_MAX_CHANGE`
(0.15 m), less than consecutive hard stones can differ (0.16 m between two draws within
+/- 0.08 m of one centre, 0.225 m between a short and a long one), so a wide sequence
asks no larger change from one step to the next than a hard one does, over a broader
range (0.30 m of centres against hard's 0.28-0.505 m). The first centre is drawn within
that change of the gait's step length (the robot starts on the gait's orbit). A moving
stone moves about its centre as a medium stone does about the gait's step (+/- 0.025 m,
up to 0.35 m/s over :data:`LANDING_WINDOW`). An unbounded sequence grows in chunks that
each start from the gait's step length again.

Paper-jitter bounds (each drawn uniformly, independently per parameter):
offsets, levels and ramp knot values +/- :data:`JITTER_DISTANCE` (0.02 m, less than a
half width); slopes, amplitudes and angular frequencies times ``1 +/-``
:data:`JITTER_RELATIVE` (0.2); phases +/- :data:`JITTER_PHASE` (0.2 rad); ramp knot
times +/- :data:`JITTER_TAU` (0.02 s), but never more than 0.45 of the gap to a
neighbouring knot, so the knots stay strictly ordered.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepstone_gym.options import DIFFICULTIES, SCENARIOS
from stepstone_gym.stones import (
    ConstantProfile,
    LinearProfile,
    Profile,
    RampProfile,
    RandomStoneConfig,
    SineProfile,
    StoneSequence,
    paper_stones,
    random_stones,
    static_stones,
)
from stepstone_gym.validation import check_choice, check_int, check_number

__all__ = ["DIFFICULTIES", "SCENARIOS", "TouchdownSummary", "difficulty_config",
           "jitter_profile", "make_stones", "paper_jitter_stones", "touchdown_summary",
           "wide_stones"]

HALF_WIDTH = 0.025  # m, the paper's stones' and every generated stone's
SHORT_STEP = 0.360  # m, the library's shortest gait (gait_l036.json)
PAPER_TOUCHDOWN_SPEED = 0.35  # m/s, the paper's stones' mean speed at touchdown
TIMING_SLOP = 0.05  # s, how much earlier or later than nominal a foot may land
# The library's nominal step durations (0.473, 0.480, 0.507 s) widened by TIMING_SLOP.
LANDING_WINDOW = (0.42, 0.56)  # s
JITTER_DISTANCE = 0.02  # m
JITTER_RELATIVE = 0.2
JITTER_PHASE = 0.2  # rad
JITTER_TAU = 0.02  # s
KNOT_GAP_SHARE = 0.45  # a ramp knot moves by at most this share of a neighbouring gap
WIDE_RANGE = (0.275, 0.575)  # m, the family's 0.25-0.60 m less a half width at each end
WIDE_MAX_CHANGE = 0.15  # m, between consecutive centres (under hard's 2 x 0.08 m)

# difficulty -> (max_deviation m, max_rate m/s, short_share, short_persistence).
_LEVELS = {
    "easy": (0.020, 0.10, 0.0, 0.0),
    "medium": (0.025, 0.35, 1.0 / 3.0, 0.0),
    "hard": (0.08, 0.80, 0.5, 0.5),
}


def difficulty_config(difficulty: str, step_length: float) -> RandomStoneConfig:
    """The envelope of a ``"random"`` difficulty around the gait's step length.

    Args:
        difficulty: "easy", "medium" or "hard" (the module docstring says why).
        step_length: the environment gait's step length, m (0.425 for the shipped one);
            the long stones are centred on it, the short ones on :data:`SHORT_STEP`.

    Raises:
        ValueError: for an unknown difficulty or a step length not above
            :data:`SHORT_STEP` when the difficulty has short stones.
    """
    check_choice("difficulty", difficulty, DIFFICULTIES)
    deviation, rate, share, persistence = _LEVELS[difficulty]
    step_length = check_number("step_length", step_length, minimum=0.0, strict=True)
    if share > 0.0 and step_length <= SHORT_STEP:
        raise ValueError(f"step_length must be > {SHORT_STEP:g} m (the library's shortest "
                         f"step) for difficulty {difficulty!r}, got {step_length!r}")
    return RandomStoneConfig(
        nominal=step_length, landing_window=LANDING_WINDOW, max_deviation=deviation,
        max_rate=rate, half_width=HALF_WIDTH, short_share=share,
        short_offset=step_length - SHORT_STEP if share > 0.0 else 0.0,
        short_persistence=persistence)


def _shift(rng: np.random.Generator, value: float, bound: float) -> float:
    """``value`` plus a uniform draw in ``[-bound, bound]``."""
    return value + rng.uniform(-bound, bound)


def _scale(rng: np.random.Generator, value: float) -> float:
    """``value`` times a uniform draw in ``[1 - JITTER_RELATIVE, 1 + JITTER_RELATIVE]``."""
    return value * rng.uniform(1.0 - JITTER_RELATIVE, 1.0 + JITTER_RELATIVE)


def jitter_profile(rng: np.random.Generator, profile: Profile) -> Profile:
    """``profile`` with each parameter perturbed within the module's jitter bounds.

    Args:
        rng: the random generator.
        profile: any profile kind.

    Returns:
        A profile of the same kind; a ramp keeps its knots strictly ordered in time.
    """
    if isinstance(profile, ConstantProfile):
        return ConstantProfile(_shift(rng, profile.level, JITTER_DISTANCE))
    if isinstance(profile, LinearProfile):
        return LinearProfile(offset=_shift(rng, profile.offset, JITTER_DISTANCE),
                             slope=_scale(rng, profile.slope))
    if isinstance(profile, SineProfile):
        return SineProfile(offset=_shift(rng, profile.offset, JITTER_DISTANCE),
                           amplitude=_scale(rng, profile.amplitude),
                           omega=_scale(rng, profile.omega),
                           phase=_shift(rng, profile.phase, JITTER_PHASE))
    taus = [tau for tau, _ in profile.knots]
    gaps = np.diff(taus)
    knots = []
    for k, (tau, value) in enumerate(profile.knots):
        # The nearer neighbour's gap bounds the move: two knots each moving less than
        # half their gap cannot cross.
        near = min(gaps[max(k - 1, 0)], gaps[min(k, len(gaps) - 1)])
        knots.append((_shift(rng, tau, min(JITTER_TAU, KNOT_GAP_SHARE * near)),
                      _shift(rng, value, JITTER_DISTANCE)))
    return RampProfile(knots=tuple(knots))


def paper_jitter_stones(rng: np.random.Generator, n: int) -> StoneSequence:
    """The paper's first ``n`` profiles, each jittered (:func:`jitter_profile`).

    Args:
        rng: the random generator.
        n: number of stones, 1..10.
    """
    paper = paper_stones()
    n = check_int("n", n, minimum=1, maximum=len(paper))
    return StoneSequence(steps=tuple(jitter_profile(rng, p) for p in paper.steps[:n]),
                         half_widths=paper.half_widths[:n])


def wide_stones(rng: np.random.Generator, n: int, step_length: float,
                moving: bool = True) -> StoneSequence:
    """Stones whose step lengths span the gait family's range (module docstring).

    Args:
        rng: the random generator.
        n: number of stones, >= 1.
        step_length: the environment gait's step length, m (the first centre is drawn
            within :data:`WIDE_MAX_CHANGE` of it).
        moving: the medium difficulty's motion about each centre (else still stones).
    """
    n = check_int("n", n, minimum=1)
    lo, hi = WIDE_RANGE
    centre = float(np.clip(step_length, lo, hi))
    deviation, rate = _LEVELS["medium"][:2]
    steps: list[Profile] = []
    for _ in range(n):
        centre = rng.uniform(max(lo, centre - WIDE_MAX_CHANGE), min(hi, centre + WIDE_MAX_CHANGE))
        if moving:
            steps.extend(random_stones(rng, 1, RandomStoneConfig(
                nominal=centre, landing_window=LANDING_WINDOW, max_deviation=deviation,
                max_rate=rate, half_width=HALF_WIDTH)).steps)
        else:
            steps.append(ConstantProfile(centre))
    return StoneSequence(steps=tuple(steps), half_widths=(HALF_WIDTH,) * n)


def make_stones(scenario: str, rng: np.random.Generator, n: int, *, step_length: float,
                difficulty: str = "medium",
                random_config: RandomStoneConfig | None = None) -> StoneSequence:
    """The stones of an episode (or the next stones of an unbounded one).

    Args:
        scenario: one of :data:`SCENARIOS`.
        rng: the random generator (unused by "paper" and "static").
        n: number of stones (at most 10 for "paper" and "paper-jitter").
        step_length: the environment gait's step length, m: centre of "random" and
            position of "static" stones.
        difficulty: one of :data:`DIFFICULTIES`; read by "random" only.
        random_config: an envelope of one's own for "random", replacing the
            difficulty's.

    Raises:
        ValueError: for an unknown scenario or difficulty, or a bad ``n``.
    """
    check_choice("scenario", scenario, SCENARIOS)
    check_choice("difficulty", difficulty, DIFFICULTIES)
    if scenario == "paper":
        paper = paper_stones()
        n = check_int("n", n, minimum=1, maximum=len(paper))
        return StoneSequence(steps=paper.steps[:n], half_widths=paper.half_widths[:n])
    if scenario == "paper-jitter":
        return paper_jitter_stones(rng, n)
    n = check_int("n", n, minimum=1)
    if scenario == "static":
        return static_stones(n, step_length, HALF_WIDTH)
    if scenario in ("wide", "wide-static"):
        return wide_stones(rng, n, step_length, moving=scenario == "wide")
    config = random_config or difficulty_config(difficulty, step_length)
    return random_stones(rng, n, config)



class TouchdownSummary(NamedTuple):
    """What a gait meets on a stone sequence at its nominal touchdown time.

    Attributes:
        centres: each window's centre at the expected touchdown, (n,), m.
        speeds: each window's speed ``|dl/dtau|`` then, (n,), m/s.
        short: whether each stone is short, (n,) bool: its window ends before the gait's
            step length (``centre + half_width < step_length``: the gait's own step
            overshoots it).
        short_share: the share of short stones.
        longest_short_run: the most short stones in a row.
    """

    centres: np.ndarray
    speeds: np.ndarray
    short: np.ndarray
    short_share: float
    longest_short_run: int


def touchdown_summary(stones: StoneSequence, step_length: float,
                      step_duration: float) -> TouchdownSummary:
    """The stones as a gait of ``step_length`` (m) meets them, landing after ``step_duration`` (s).

    Args:
        stones: the sequence.
        step_length: the gait's step length, m.
        step_duration: its nominal step duration, the expected touchdown ``tau``, s.
    """
    centres = np.array([p.value(step_duration) for p in stones.steps])
    speeds = np.abs([p.rate(step_duration) for p in stones.steps])
    short = centres + np.asarray(stones.half_widths) < step_length
    run = longest = 0
    for is_short in short:
        run = run + 1 if is_short else 0
        longest = max(longest, run)
    return TouchdownSummary(centres, speeds, short, float(short.mean()), longest)
