"""Moving stepping stones: desired landing-distance profiles and landing windows.

For step ``i`` the desired landing distance ``l_i^d(tau)`` is the horizontal distance
(meters) of the swing foot ahead of the stance foot at which the swing foot should
land, as a function of ``tau``, the time (seconds) since the step started (reset to
0 at every step). The stone occupies the landing window
``[l_i^d(tau) - half_width_i, l_i^d(tau) + half_width_i]``; time-varying control
barrier functions need the window together with its first and second time
derivatives, which :meth:`StoneSequence.window` returns as a :class:`StoneWindow`.

Profile kinds (all frozen dataclasses sharing ``value``/``rate``/``accel``/``to_dict``):

* :class:`ConstantProfile`: ``level``.
* :class:`LinearProfile`: ``offset + slope * tau``.
* :class:`SineProfile`: ``offset + amplitude * sin(omega * tau + phase)``.
* :class:`RampProfile`: piecewise linear between knots, held constant outside.

``tau`` may be a Python/NumPy scalar (fast path without NumPy overhead, returns a
``float``; the controller calls this at 1 kHz) or an array-like of any shape (returns
an ``np.ndarray`` of the same shape).

Compiled evaluation: :func:`pack_profiles` writes profiles as rows of numbers
(:attr:`StoneSequence.packed` a whole sequence's) that the compiled
:func:`window_kernel` evaluates to the same bits as :meth:`StoneSequence.window` (the
closed-loop rollouts of :mod:`safety_filter.rabbit.fastpath`, the batched environment
:mod:`stepstone_gym.envs.vector`).

JSON format (read by :meth:`StoneSequence.load`, written by :meth:`StoneSequence.save`)::

    {
      "half_width": 0.025,
      "steps": [
        {"kind": "constant", "value": 0.4},
        {"kind": "linear", "offset": 0.3, "slope": 0.4},
        {"kind": "sine", "offset": 0.45, "amplitude": -0.1, "omega": 8.0, "phase": 0.0},
        {"kind": "ramp", "knots": [[0.15, 0.2], [0.3, 0.5]], "half_width": 0.03}
      ]
    }

Units: distances and half widths in meters, ``tau`` and knot times in seconds,
``slope`` in m/s, ``omega`` in rad/s, ``phase`` in rad. The top-level ``"half_width"``
applies to every step without its own ``"half_width"``; it may be omitted only if every
step gives one. ``"phase"`` is optional (default 0). Any other key, an unknown kind, a
missing key, a non-finite or non-numeric number, a non-positive half width, knots that
do not strictly increase in ``tau``, or text that is not JSON raises
:class:`StoneSpecError` naming the offending entry (e.g.
``"steps[3]: 'sine' profile needs 'omega'"``).
"""

from __future__ import annotations

import json
import math
import os
from bisect import bisect_right
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cache, cached_property
from importlib import resources
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "FAMILIES",
    "ConstantProfile",
    "LinearProfile",
    "PackedStones",
    "Profile",
    "RampProfile",
    "RandomStoneConfig",
    "SineProfile",
    "StoneSequence",
    "StoneSpecError",
    "StoneWindow",
    "pack_profiles",
    "packed_width",
    "paper_stones",
    "random_stones",
    "static_stones",
    "unpack_profile",
    "window_kernel",
]

Tau = float | np.ndarray
"""Time since the step started, seconds: a scalar or an array of any shape."""

FAMILIES: tuple[str, ...] = ("constant", "linear", "sine", "ramp")
"""Profile kinds, spelled as in the JSON ``"kind"`` key."""

# The kind codes of packed profiles (the first entry of a row), in FAMILIES order.
_CONSTANT, _LINEAR, _SINE, _RAMP = 0.0, 1.0, 2.0, 3.0


class StoneSpecError(ValueError):
    """A stone specification (profile, sequence or JSON file) is malformed."""


def _number(name: str, x: Any) -> float:
    """Return ``x`` as a finite float, or raise :class:`StoneSpecError` naming ``name``."""
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise StoneSpecError(f"{name} must be a number, got {x!r}")
    value = float(x)
    if not math.isfinite(value):
        raise StoneSpecError(f"{name} must be finite, got {value!r}")
    return value


def _positive(name: str, x: Any) -> float:
    """Return ``x`` as a finite float > 0, or raise :class:`StoneSpecError`."""
    value = _number(name, x)
    if value <= 0.0:
        raise StoneSpecError(f"{name} must be positive, got {value!r}")
    return value


def _items(x: Any) -> list[Any] | None:
    """``x`` as a list if it is a sequence or array (not a string or mapping), else None."""
    if isinstance(x, (str, bytes, Mapping)):
        return None
    try:
        return list(x)
    except TypeError:
        return None


def _is_scalar(tau: Any) -> bool:
    """Whether ``tau`` takes the scalar fast path (``np.float64`` is a ``float``)."""
    return isinstance(tau, (float, int))


def _constant(tau: Tau, c: float) -> Tau:
    """``c`` at every ``tau``: a scalar for a scalar ``tau``, else an array of its shape."""
    if _is_scalar(tau):
        return c
    return np.full(np.shape(tau), c)


@dataclass(frozen=True)
class ConstantProfile:
    """Constant landing distance ``l(tau) = level``.

    The field is named ``level`` because ``value`` is the evaluation method; the JSON
    key is ``"value"``.

    Attributes:
        level: Landing distance, meters.

    """

    level: float
    kind: ClassVar[str] = "constant"

    def __post_init__(self) -> None:
        object.__setattr__(self, "level", _number("'constant' profile 'value'", self.level))

    def value(self, tau: Tau) -> Tau:
        """Landing distance at ``tau`` (s), meters; same shape as ``tau``."""
        return _constant(tau, self.level)

    def rate(self, tau: Tau) -> Tau:
        """d/dtau of :meth:`value`, m/s: zero."""
        return _constant(tau, 0.0)

    def accel(self, tau: Tau) -> Tau:
        """d2/dtau2 of :meth:`value`, m/s^2: zero."""
        return self.rate(tau)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict, e.g. ``{"kind": "constant", "value": 0.4}``."""
        return {"kind": self.kind, "value": self.level}

    def packed(self) -> tuple[float, ...]:
        """The row of :func:`window_kernel`: (0, level)."""
        return (_CONSTANT, self.level)


@dataclass(frozen=True)
class LinearProfile:
    """Linear landing distance ``l(tau) = offset + slope * tau``.

    Attributes:
        offset: Landing distance at ``tau = 0``, meters.
        slope: Rate of change, m/s.

    """

    offset: float
    slope: float
    kind: ClassVar[str] = "linear"

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", _number("'linear' profile 'offset'", self.offset))
        object.__setattr__(self, "slope", _number("'linear' profile 'slope'", self.slope))

    def value(self, tau: Tau) -> Tau:
        """Landing distance at ``tau`` (s), meters; same shape as ``tau``."""
        if _is_scalar(tau):
            return self.offset + self.slope * tau
        return self.offset + self.slope * np.asarray(tau, dtype=float)

    def rate(self, tau: Tau) -> Tau:
        """d/dtau of :meth:`value`, m/s: ``slope``."""
        return _constant(tau, self.slope)

    def accel(self, tau: Tau) -> Tau:
        """d2/dtau2 of :meth:`value`, m/s^2: zero."""
        return _constant(tau, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with ``"kind": "linear"``, ``"offset"`` and ``"slope"``."""
        return {"kind": self.kind, "offset": self.offset, "slope": self.slope}

    def packed(self) -> tuple[float, ...]:
        """The row of :func:`window_kernel`: (1, offset, slope)."""
        return (_LINEAR, self.offset, self.slope)


@dataclass(frozen=True)
class SineProfile:
    """Sinusoidal landing distance ``l(tau) = offset + amplitude * sin(omega * tau + phase)``.

    Attributes:
        offset: Mean landing distance, meters.
        amplitude: Oscillation amplitude, meters (may be negative).
        omega: Angular frequency, rad/s.
        phase: Phase at ``tau = 0``, rad.

    """

    offset: float
    amplitude: float
    omega: float
    phase: float = 0.0
    kind: ClassVar[str] = "sine"

    def __post_init__(self) -> None:
        for name in ("offset", "amplitude", "omega", "phase"):
            object.__setattr__(self, name, _number(f"'sine' profile '{name}'", getattr(self, name)))

    def value(self, tau: Tau) -> Tau:
        """Landing distance at ``tau`` (s), meters; same shape as ``tau``."""
        if _is_scalar(tau):
            return self.offset + self.amplitude * math.sin(self.omega * tau + self.phase)
        arg = self.omega * np.asarray(tau, dtype=float) + self.phase
        return self.offset + self.amplitude * np.sin(arg)

    def rate(self, tau: Tau) -> Tau:
        """d/dtau of :meth:`value`, m/s."""
        gain = self.amplitude * self.omega
        if _is_scalar(tau):
            return gain * math.cos(self.omega * tau + self.phase)
        return gain * np.cos(self.omega * np.asarray(tau, dtype=float) + self.phase)

    def accel(self, tau: Tau) -> Tau:
        """d2/dtau2 of :meth:`value`, m/s^2."""
        gain = -self.amplitude * self.omega * self.omega
        if _is_scalar(tau):
            return gain * math.sin(self.omega * tau + self.phase)
        return gain * np.sin(self.omega * np.asarray(tau, dtype=float) + self.phase)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with ``"kind": "sine"`` and all four parameters."""
        return {
            "kind": self.kind,
            "offset": self.offset,
            "amplitude": self.amplitude,
            "omega": self.omega,
            "phase": self.phase,
        }

    def packed(self) -> tuple[float, ...]:
        """The row of :func:`window_kernel`: (2, offset, amplitude, omega, phase)."""
        return (_SINE, self.offset, self.amplitude, self.omega, self.phase)


@dataclass(frozen=True)
class RampProfile:
    """Piecewise-linear landing distance through ``knots``, held constant outside them.

    The kinks at the knots are not smoothed: ``value`` is continuous, ``rate`` is the
    one-sided (right) slope of the segment ``[tau_k, tau_{k+1})`` that ``tau`` lies in
    and 0 for ``tau < tau_0`` or ``tau >= tau_last``, and ``accel`` is 0 everywhere
    (the Dirac impulses at the kinks are ignored).

    Attributes:
        knots: ``((tau_0, l_0), (tau_1, l_1), ...)``, at least two pairs of time (s)
            and landing distance (m), strictly increasing in time. Lists are accepted
            and stored as tuples of floats.

    """

    knots: tuple[tuple[float, float], ...]
    kind: ClassVar[str] = "ramp"
    _taus: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _values: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _slopes: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        knots = _items(self.knots)
        if knots is None:
            raise StoneSpecError(f"'ramp' profile 'knots' must be a list of [tau, value] pairs, "
                                 f"got {self.knots!r}")
        if len(knots) < 2:
            raise StoneSpecError(f"'ramp' profile needs at least 2 knots, got {len(knots)}")
        pairs = []
        for k, knot in enumerate(knots):
            pair = _items(knot)
            if pair is None or len(pair) != 2:
                raise StoneSpecError(f"'ramp' profile knots[{k}] must be a [tau, value] pair, "
                                     f"got {knot!r}")
            pairs.append((_number(f"'ramp' profile knots[{k}] tau", pair[0]),
                          _number(f"'ramp' profile knots[{k}] value", pair[1])))
        for k in range(1, len(pairs)):
            if pairs[k][0] <= pairs[k - 1][0]:
                raise StoneSpecError(
                    f"'ramp' profile knots must strictly increase in tau: knots[{k}] tau "
                    f"{pairs[k][0]!r} <= knots[{k - 1}] tau {pairs[k - 1][0]!r}")
        taus = tuple(t for t, _ in pairs)
        values = tuple(v for _, v in pairs)
        slopes = tuple((values[k + 1] - values[k]) / (taus[k + 1] - taus[k])
                       for k in range(len(pairs) - 1))
        object.__setattr__(self, "knots", tuple(pairs))
        object.__setattr__(self, "_taus", taus)
        object.__setattr__(self, "_values", values)
        object.__setattr__(self, "_slopes", slopes)

    def value(self, tau: Tau) -> Tau:
        """Landing distance at ``tau`` (s), meters; same shape as ``tau``."""
        if _is_scalar(tau):
            k = bisect_right(self._taus, tau) - 1
            if k < 0:
                return self._values[0]
            if k >= len(self._slopes):
                return self._values[-1]
            return self._values[k] + self._slopes[k] * (tau - self._taus[k])
        return np.interp(np.asarray(tau, dtype=float), self._taus, self._values)

    def rate(self, tau: Tau) -> Tau:
        """Right-sided d/dtau of :meth:`value`, m/s; 0 outside the knots."""
        if _is_scalar(tau):
            k = bisect_right(self._taus, tau) - 1
            return self._slopes[k] if 0 <= k < len(self._slopes) else 0.0
        k = np.searchsorted(self._taus, np.asarray(tau, dtype=float), side="right") - 1
        inside = (k >= 0) & (k < len(self._slopes))
        slopes = np.asarray(self._slopes)
        return np.where(inside, slopes[np.clip(k, 0, len(self._slopes) - 1)], 0.0)

    def accel(self, tau: Tau) -> Tau:
        """d2/dtau2 of :meth:`value`, m/s^2: 0 everywhere (kinks are not smoothed)."""
        return _constant(tau, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict ``{"kind": "ramp", "knots": [[tau, value], ...]}``."""
        return {"kind": self.kind, "knots": [list(knot) for knot in self.knots]}

    def packed(self) -> tuple[float, ...]:
        """The row of :func:`window_kernel`: (3, n, n knot times, n values, n - 1 slopes)."""
        return (_RAMP, float(len(self._taus)), *self._taus, *self._values, *self._slopes)


Profile = ConstantProfile | LinearProfile | SineProfile | RampProfile
"""Any landing-distance profile kind."""


def pack_profiles(steps: tuple[Profile, ...], width: int | None = None) -> np.ndarray:
    """The profiles as rows of :func:`window_kernel`, zero-padded to a common width.

    Args:
        steps: the profiles.
        width: row length; default the longest row (a ramp with n knots needs 3 n + 1).

    Returns:
        (len(steps), width) floats.

    Raises:
        ValueError: if a row is longer than ``width``.
    """
    rows = [step.packed() for step in steps]
    longest = max((len(r) for r in rows), default=1)
    width = longest if width is None else width
    if longest > width:
        raise ValueError(f"a packed profile needs {longest} entries, more than width {width}")
    out = np.zeros((len(rows), width))
    for k, row in enumerate(rows):
        out[k, :len(row)] = row
    return out


def packed_width(knots: int) -> int:
    """Entries of the widest packed row of profiles with ramps of up to ``knots`` knots.

    A ramp of n knots packs to 3 n + 1 numbers; a sine (the widest other kind) to 5.
    """
    return max(3 * knots + 1, len(SineProfile(0.0, 0.0, 0.0).packed()))


def unpack_profile(row: np.ndarray) -> Profile:
    """The profile of a packed row (:func:`pack_profiles`): the inverse of ``packed()``.

    Args:
        row: the profile's row, (width,) floats; zero padding after it is ignored.

    Returns:
        A profile whose ``packed()`` equals the row's leading numbers, so it evaluates
        to the same bits as the packed one.

    Raises:
        ValueError: if the kind code is not one of :data:`FAMILIES`' or the row is too
            short for its kind.
    """
    row = np.asarray(row, dtype=float)
    kind = float(row[0]) if row.size else math.nan
    if kind == _CONSTANT and row.size >= 2:
        return ConstantProfile(float(row[1]))
    if kind == _LINEAR and row.size >= 3:
        return LinearProfile(float(row[1]), float(row[2]))
    if kind == _SINE and row.size >= 5:
        return SineProfile(*(float(x) for x in row[1:5]))
    if kind == _RAMP and row.size >= 2:
        n = int(row[1])
        if n == row[1] and n >= 2 and row.size >= 3 * n + 1:
            return RampProfile(knots=tuple(zip(row[2:2 + n].tolist(),
                                               row[2 + n:2 + 2 * n].tolist(), strict=True)))
    raise ValueError(f"not a packed profile row: {row.tolist()} (kind codes 0-3 = "
                     f"{', '.join(FAMILIES)}, followed by the kind's numbers)")


@njit(cache=True)
def window_kernel(row, half_width, tau):
    """:meth:`StoneSequence.window` as a compiled function of one packed profile.

    The same arithmetic as the profiles' scalar ``value``, ``rate`` and ``accel``, so
    the same bits (tests check that they agree exactly), for numba callers.

    Args:
        row: the profile's row of :func:`pack_profiles` (its :meth:`packed` numbers,
            zero padding after them ignored).
        half_width: the window half width, m.
        tau: time since the step started, s.

    Returns:
        ``(l_min, l_max, l_min_dot, l_max_dot, l_min_ddot, l_max_ddot, center)``, the
        fields of :class:`StoneWindow`.
    """
    kind = row[0]
    rate = 0.0
    accel = 0.0
    if kind == _CONSTANT:
        center = row[1]
    elif kind == _LINEAR:
        center = row[1] + row[2] * tau
        rate = row[2]
    elif kind == _SINE:
        offset, amplitude, omega, phase = row[1], row[2], row[3], row[4]
        center = offset + amplitude * math.sin(omega * tau + phase)
        rate = amplitude * omega * math.cos(omega * tau + phase)
        accel = -amplitude * omega * omega * math.sin(omega * tau + phase)
    else:
        n = int(row[1])
        taus, values, slopes = row[2:2 + n], row[2 + n:2 + 2 * n], row[2 + 2 * n:1 + 3 * n]
        k = -1  # bisect_right(taus, tau) - 1: the segment [tau_k, tau_k+1) holding tau
        while k + 1 < n and taus[k + 1] <= tau:
            k += 1
        if k < 0:
            center = values[0]
        elif k >= n - 1:
            center = values[n - 1]
        else:
            center = values[k] + slopes[k] * (tau - taus[k])
            rate = slopes[k]
    return (center - half_width, center + half_width, rate, rate, accel, accel, center)


# kind -> (class, {JSON key: constructor argument}, required JSON keys)
_PROFILE_SPECS: dict[str, tuple[type, dict[str, str], tuple[str, ...]]] = {
    "constant": (ConstantProfile, {"value": "level"}, ("value",)),
    "linear": (LinearProfile, {"offset": "offset", "slope": "slope"}, ("offset", "slope")),
    "sine": (
        SineProfile,
        {"offset": "offset", "amplitude": "amplitude", "omega": "omega", "phase": "phase"},
        ("offset", "amplitude", "omega"),
    ),
    "ramp": (RampProfile, {"knots": "knots"}, ("knots",)),
}


def _profile_from_dict(data: Any) -> Profile:
    """Build a profile from its JSON dict (the step-level ``"half_width"`` is ignored here).

    Raises:
        StoneSpecError: If ``data`` is not a well-formed profile object; the message
            does not name the entry (the caller prefixes it).

    """
    if not isinstance(data, Mapping):
        raise StoneSpecError(f"profile must be an object, got {data!r}")
    if "kind" not in data:
        raise StoneSpecError("profile needs 'kind'")
    kind = data["kind"]
    if not isinstance(kind, str) or kind not in _PROFILE_SPECS:
        raise StoneSpecError(f"unknown profile kind {kind!r} (expected one of "
                             f"{', '.join(repr(k) for k in FAMILIES)})")
    cls, keys, required = _PROFILE_SPECS[kind]
    unknown = sorted(set(data) - set(keys) - {"kind", "half_width"})
    if unknown:
        raise StoneSpecError(f"unknown key(s) {', '.join(repr(k) for k in unknown)} for "
                             f"{kind!r} profile (allowed: {', '.join(repr(k) for k in keys)}, "
                             "'half_width')")
    for key in required:
        if key not in data:
            raise StoneSpecError(f"{kind!r} profile needs {key!r}")
    return cls(**{arg: data[key] for key, arg in keys.items() if key in data})


def _profile_from_fields(data: Mapping[str, Any]) -> Profile:
    """The profile whose dataclass fields are exactly ``data``'s keys."""
    for profile in (ConstantProfile, LinearProfile, SineProfile, RampProfile):
        if set(data) == {f.name for f in fields(profile)}:
            kwargs = {f.name: data[f.name] for f in fields(profile) if f.init}
            if profile is RampProfile:
                kwargs["knots"] = tuple(tuple(knot) for knot in kwargs["knots"])
            return profile(**kwargs)
    raise StoneSpecError(f"no profile has the fields {sorted(data)}")


@dataclass(frozen=True)
class StoneWindow:
    """Landing window ``[l_min, l_max]`` (meters) at one instant, with time derivatives.

    Attributes:
        l_min: Nearest admissible landing distance, meters.
        l_max: Farthest admissible landing distance, meters.
        l_min_dot: d l_min / dtau, m/s.
        l_max_dot: d l_max / dtau, m/s.
        l_min_ddot: d2 l_min / dtau2, m/s^2.
        l_max_ddot: d2 l_max / dtau2, m/s^2.
        center: Desired landing distance ``l^d(tau)``, meters.

    """

    l_min: float
    l_max: float
    l_min_dot: float
    l_max_dot: float
    l_min_ddot: float
    l_max_ddot: float
    center: float

    def __post_init__(self) -> None:
        for name in ("l_min", "l_max", "l_min_dot", "l_max_dot", "l_min_ddot", "l_max_ddot",
                     "center"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"StoneWindow.{name} must be finite, got {getattr(self, name)!r}")
        if not self.l_min <= self.center <= self.l_max:
            raise ValueError(f"StoneWindow needs l_min <= center <= l_max, got "
                             f"{self.l_min!r}, {self.center!r}, {self.l_max!r}")

    def contains(self, distance: float) -> bool:
        """Whether a landing ``distance`` (meters) lies in the closed window."""
        return self.l_min <= distance <= self.l_max


@dataclass(frozen=True)
class StoneSequence:
    """Per-step landing-distance profiles and landing-window half widths.

    Attributes:
        steps: One profile per step, step 0 first. Lists are accepted and stored as tuples.
        half_widths: Landing-window half width of each step, meters, all > 0; same
            length as ``steps``.

    """

    steps: tuple[Profile, ...]
    half_widths: tuple[float, ...]

    def __post_init__(self) -> None:
        steps = tuple(self.steps)
        half_widths = tuple(self.half_widths)
        if not steps:
            raise StoneSpecError("a stone sequence needs at least one step")
        for i, step in enumerate(steps):
            if not isinstance(step, Profile):
                raise StoneSpecError(f"steps[{i}] must be a profile, got {step!r}")
        if len(half_widths) != len(steps):
            raise StoneSpecError(f"{len(steps)} steps but {len(half_widths)} half widths")
        half_widths = tuple(_positive(f"half_widths[{i}]", w) for i, w in enumerate(half_widths))
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "half_widths", half_widths)

    def __len__(self) -> int:
        """Return the number of steps."""
        return len(self.steps)

    def window(self, step_index: int, tau: float) -> StoneWindow:
        """Landing window of step ``step_index`` at ``tau`` seconds into that step.

        Args:
            step_index: Step number, ``0 <= step_index < len(self)``.
            tau: Time since the step started, seconds (scalar).

        Returns:
            The window ``center -/+ half_width`` and its tau-derivatives.

        Raises:
            IndexError: If ``step_index`` is out of range.

        """
        if not 0 <= step_index < len(self.steps):
            raise IndexError(f"step_index {step_index} out of range for {len(self.steps)} steps")
        profile = self.steps[step_index]
        half_width = self.half_widths[step_index]
        center = profile.value(tau)
        rate = profile.rate(tau)
        accel = profile.accel(tau)
        return StoneWindow(l_min=center - half_width, l_max=center + half_width,
                           l_min_dot=rate, l_max_dot=rate, l_min_ddot=accel, l_max_ddot=accel,
                           center=center)

    @cached_property
    def packed(self) -> PackedStones:
        """The profiles as rows for :func:`window_kernel` (:func:`pack_profiles`; built once)."""
        return PackedStones(rows=pack_profiles(self.steps),
                            half_widths=np.array(self.half_widths, dtype=float))

    @classmethod
    def from_dict(cls, data: Any) -> StoneSequence:
        """Build a sequence from the documented JSON structure (see the module docstring).

        Raises:
            StoneSpecError: If ``data`` is malformed; the message names the entry.

        """
        if not isinstance(data, Mapping):
            raise StoneSpecError(f"stone spec must be an object, got {type(data).__name__}")
        unknown = sorted(set(data) - {"half_width", "steps"})
        if unknown:
            raise StoneSpecError(f"unknown top-level key(s) {', '.join(repr(k) for k in unknown)}"
                                 " (allowed: 'half_width', 'steps')")
        default = None
        if "half_width" in data:
            default = _positive("half_width", data["half_width"])
        if "steps" not in data:
            raise StoneSpecError("stone spec needs 'steps'")
        raw_steps = _items(data["steps"])
        if raw_steps is None:
            raise StoneSpecError(f"'steps' must be a list of profiles, got {data['steps']!r}")
        if not raw_steps:
            raise StoneSpecError("'steps' must not be empty")
        steps, half_widths = [], []
        for i, raw in enumerate(raw_steps):
            where = f"steps[{i}]"
            try:
                steps.append(_profile_from_dict(raw))
                if "half_width" in raw:
                    half_widths.append(_positive("'half_width'", raw["half_width"]))
                elif default is not None:
                    half_widths.append(default)
                else:
                    raise StoneSpecError("no 'half_width' (give one for the step or at the "
                                         "top level)")
            except StoneSpecError as err:
                raise StoneSpecError(f"{where}: {err}") from None
        return cls(steps=tuple(steps), half_widths=tuple(half_widths))

    @classmethod
    def coerce(cls, value: Any) -> StoneSequence:
        """A sequence from any of its forms.

        Itself, a JSON file path, the JSON mapping (:meth:`from_dict`), or the mapping of
        its dataclass fields (what ``dataclasses.asdict`` and Gymnasium's
        ``EnvSpec.to_json`` write: ``steps`` as mappings of each profile's fields, and
        ``half_widths``).

        Raises:
            StoneSpecError: If ``value`` is none of these or malformed.
        """
        if isinstance(value, StoneSequence):
            return value
        if isinstance(value, (str, os.PathLike)):
            return cls.load(value)
        if isinstance(value, Mapping) and "half_widths" in value:
            try:
                steps = [_profile_from_fields(raw) for raw in value["steps"]]
                return cls(steps=tuple(steps), half_widths=tuple(value["half_widths"]))
            except (TypeError, KeyError) as err:
                raise StoneSpecError(f"malformed stone sequence fields: {err}") from None
        if isinstance(value, Mapping):
            return cls.from_dict(value)
        raise StoneSpecError("stones must be a StoneSequence, a JSON path or a mapping, got "
                             f"{type(value).__name__}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; the most common half width goes at the top level.

        Steps whose half width differs from it carry their own ``"half_width"``.
        """
        default = Counter(self.half_widths).most_common(1)[0][0]
        steps = []
        for profile, half_width in zip(self.steps, self.half_widths, strict=True):
            entry = profile.to_dict()
            if half_width != default:
                entry["half_width"] = half_width
            steps.append(entry)
        return {"half_width": default, "steps": steps}

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> StoneSequence:
        """Read a sequence from a JSON file.

        Raises:
            StoneSpecError: If the file is not JSON or not a valid stone spec; the
                message starts with the path.
            OSError: If the file cannot be read.

        """
        with open(path, encoding="utf-8") as f:
            text = f.read()
        return _parse_json(text, os.fspath(path))

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the sequence to ``path`` as indented JSON (see :meth:`to_dict`)."""
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.to_dict(), f, indent=2, allow_nan=False)
            f.write("\n")


class PackedStones(NamedTuple):
    """A :class:`StoneSequence` as arrays (:attr:`StoneSequence.packed`).

    Attributes:
        rows: step i's profile is row i, (n, width) (:func:`pack_profiles`).
        half_widths: the window half widths, (n,), m.
    """

    rows: np.ndarray
    half_widths: np.ndarray

    def step(self, index: int) -> tuple[np.ndarray, float]:
        """Step ``index``'s ``(row, half_width)``, the arguments of :func:`window_kernel`."""
        return self.rows[index], float(self.half_widths[index])


def _parse_json(text: str, source: str) -> StoneSequence:
    """Parse JSON ``text`` read from ``source`` (used in error messages) into a sequence."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise StoneSpecError(f"{source}: not valid JSON: {err}") from None
    try:
        return StoneSequence.from_dict(data)
    except StoneSpecError as err:
        raise StoneSpecError(f"{source}: {err}") from None


@cache
def paper_stones() -> StoneSequence:
    """Return the paper's ten moving-stone profiles, half width 0.025 m.

    Loaded from the packaged ``stepstone_gym/data/paper_stones.json``:

    1. ramp 0.2 m for tau < 0.15 s, 0.2 + 2 (tau - 0.15) up to 0.5 m at 0.3 s, then 0.5 m;
    2. 0.45 - 0.1 sin(8 tau);  3. 0.5 - 0.2 tau;  4. 0.3 + 0.4 tau;
    5. 0.35 + 0.06 sin(15 tau);  6. 0.3 + 0.2 tau;  7. 0.4 - 0.08 sin(10 tau);
    8. 0.25 + 0.4 tau;  9. 0.6 - 0.4 tau;  10. 0.4 + 0.05 sin(15 tau).
    """
    resource = resources.files("stepstone_gym").joinpath("data", "paper_stones.json")
    return _parse_json(resource.read_text(encoding="utf-8"), "paper_stones.json")


def static_stones(n: int, distance: float = 0.40, half_width: float = 0.025) -> StoneSequence:
    """``n`` motionless stones, each ``distance`` meters ahead, half width ``half_width`` m.

    Raises:
        StoneSpecError: If ``n < 1``, ``distance`` is not finite or ``half_width <= 0``.

    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise StoneSpecError(f"n must be a positive integer, got {n!r}")
    return StoneSequence(steps=(ConstantProfile(distance),) * n, half_widths=(half_width,) * n)


@dataclass(frozen=True)
class RandomStoneConfig:
    """Feasible envelope for :func:`random_stones` around a nominal step length.

    Over the landing window ``landing_window[0] <= tau <= landing_window[1]`` every
    sampled profile stays within ``nominal +/- max_deviation`` and has
    ``|rate| <= max_rate``. Constant, sine and ramp profiles satisfy this for all tau;
    linear profiles only over the landing window.

    Attributes:
        nominal: Nominal landing distance, meters, > 0.
        landing_window: ``(tau_lo, tau_hi)``, the expected landing times, seconds,
            ``0 <= tau_lo < tau_hi``.
        max_deviation: Largest ``|l(tau) - nominal|`` over the landing window, meters, >= 0.
        max_rate: Largest ``|dl/dtau|`` over the landing window, m/s, >= 0.
        families: Profile kinds to draw from (uniformly), a non-empty subset of
            ``("constant", "linear", "sine", "ramp")`` without repeats.
        half_width: Landing-window half width of every step, meters, > 0.
        omega_range: ``(lo, hi)`` angular frequencies for sine profiles, rad/s,
            ``0 < lo <= hi``.
        ramp_duration: ``(lo, hi)`` durations of the single ramp segment, seconds,
            ``0 < lo <= hi``.
        short_share: Long-run share of short stones, in [0, 1]: a short stone's
            envelope is centred at ``nominal - short_offset`` instead of ``nominal``.
        short_offset: How much shorter a short stone is, meters, ``0 <= short_offset <
            nominal``.
        short_persistence: Correlation of consecutive stones' short/long labels, in
            [0, 1): the labels are a two-state Markov chain with stationary share
            ``short_share``, ``P(short | short) = s + rho (1 - s)`` and ``P(short | long)
            = s (1 - rho)`` (``s = short_share``, ``rho = short_persistence``), so runs of
            short stones last ``1 / ((1 - s)(1 - rho))`` stones on average; 0 draws the
            labels independently. Each call of :func:`random_stones` starts the chain
            from its stationary share.

    With ``short_share = 0`` (the default) no label is drawn: the draws are those of the
    configuration without short stones, stone for stone.

    """

    nominal: float = 0.40
    landing_window: tuple[float, float] = (0.3, 0.5)
    max_deviation: float = 0.06
    max_rate: float = 0.4
    families: tuple[str, ...] = FAMILIES
    half_width: float = 0.025
    omega_range: tuple[float, float] = (5.0, 15.0)
    ramp_duration: tuple[float, float] = (0.1, 0.3)
    short_share: float = 0.0
    short_offset: float = 0.0
    short_persistence: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "nominal", _positive("nominal", self.nominal))
        object.__setattr__(self, "half_width", _positive("half_width", self.half_width))
        for name in ("max_deviation", "max_rate"):
            value = _number(name, getattr(self, name))
            if value < 0.0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        lo, hi = self._pair("landing_window")
        if not 0.0 <= lo < hi:
            raise ValueError(f"landing_window must satisfy 0 <= lo < hi, got {(lo, hi)!r}")
        for name in ("omega_range", "ramp_duration"):
            lo, hi = self._pair(name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {(lo, hi)!r}")
        families = tuple(self.families)
        if not families:
            raise ValueError("families must not be empty")
        unknown = [f for f in families if f not in FAMILIES]
        if unknown:
            raise ValueError(f"unknown families {unknown!r} (expected a subset of {FAMILIES!r})")
        if len(set(families)) != len(families):
            raise ValueError(f"families must not repeat, got {families!r}")
        object.__setattr__(self, "families", families)
        # (field, upper bound, whether the bound is allowed); all are >= 0.
        short_bounds = (("short_share", 1.0, True), ("short_offset", self.nominal, False),
                        ("short_persistence", 1.0, False))
        for name, upper, closed in short_bounds:
            value = _number(name, getattr(self, name))
            if not (0.0 <= value <= upper if closed else 0.0 <= value < upper):
                raise ValueError(f"{name} must be in [0, {upper:g}{']' if closed else ')'}, "
                                 f"got {value!r}")
            object.__setattr__(self, name, value)

    def _pair(self, name: str) -> tuple[float, float]:
        """Validate field ``name`` as a pair of finite numbers, store and return it."""
        pair = _items(getattr(self, name))
        if pair is None or len(pair) != 2:
            raise ValueError(f"{name} must be a (lo, hi) pair, got {getattr(self, name)!r}")
        lo, hi = _number(f"{name}[0]", pair[0]), _number(f"{name}[1]", pair[1])
        object.__setattr__(self, name, (lo, hi))
        return lo, hi


def _short_labels(rng: np.random.Generator, n: int, config: RandomStoneConfig) -> list[bool]:
    """Which of ``n`` stones are short: the Markov chain of ``config`` (no draw without)."""
    share, rho = config.short_share, config.short_persistence
    if share == 0.0:
        return [False] * n
    labels, p_short = [], share  # the chain starts from its stationary share
    for _ in range(n):
        labels.append(bool(rng.random() < p_short))
        p_short = share + rho * (1.0 - share) if labels[-1] else share * (1.0 - rho)
    return labels


def _sample_profile(rng: np.random.Generator, family: str, config: RandomStoneConfig,
                    nominal: float) -> Profile:
    """Draw one profile of ``family`` in ``config``'s envelope around ``nominal`` (m)."""
    dev, max_rate = config.max_deviation, config.max_rate
    tau_lo, tau_hi = config.landing_window
    if family == "constant":
        return ConstantProfile(nominal + rng.uniform(-dev, dev))
    if family == "linear":
        # |slope| * half-window + |center offset| <= dev over the window.
        half_span = 0.5 * (tau_hi - tau_lo)
        slope = rng.uniform(-1.0, 1.0) * min(max_rate, dev / half_span)
        room = max(dev - abs(slope) * half_span, 0.0)
        center = nominal + rng.uniform(-room, room)
        return LinearProfile(offset=center - slope * 0.5 * (tau_lo + tau_hi), slope=slope)
    if family == "sine":
        # |offset - nominal| + amplitude <= dev and amplitude * omega <= max_rate, all tau.
        omega = rng.uniform(*config.omega_range)
        amplitude = rng.uniform(0.0, min(dev, max_rate / omega))
        room = max(dev - amplitude, 0.0)
        return SineProfile(offset=nominal + rng.uniform(-room, room), amplitude=amplitude,
                           omega=omega, phase=rng.uniform(0.0, 2.0 * math.pi))
    # Ramp: both knot values inside the band, |v1 - v0| <= max_rate * duration.
    start = rng.uniform(0.0, tau_hi)
    duration = rng.uniform(*config.ramp_duration)
    v0 = nominal + rng.uniform(-dev, dev)
    reach = max_rate * duration
    v1 = rng.uniform(max(nominal - dev, v0 - reach), min(nominal + dev, v0 + reach))
    return RampProfile(knots=((start, v0), (start + duration, v1)))


def random_stones(rng: np.random.Generator, n: int,
                  config: RandomStoneConfig | None = None) -> StoneSequence:
    """Sample ``n`` moving stones inside ``config``'s feasible envelope.

    First the short/long labels of the stones (only with ``config.short_share > 0``),
    then per step its family, drawn uniformly from ``config.families``, and its
    parameters, constructed so that, over ``config.landing_window``, the profile stays
    within ``centre +/- config.max_deviation`` and ``|rate| <= config.max_rate``, where
    ``centre`` is ``config.nominal``, or ``config.nominal - config.short_offset`` for a
    short stone.
    Only ``rng`` supplies randomness: the same seed gives the same sequence.

    Args:
        rng: Random generator, e.g. ``np.random.default_rng(seed)``.
        n: Number of steps, >= 1.
        config: Envelope; ``RandomStoneConfig()`` if omitted.

    Returns:
        A sequence with ``n`` steps, each of half width ``config.half_width``.

    Raises:
        TypeError: If ``rng`` is not a ``np.random.Generator``.
        StoneSpecError: If ``n < 1``.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise StoneSpecError(f"n must be a positive integer, got {n!r}")
    config = RandomStoneConfig() if config is None else config
    families = config.families
    centres = [config.nominal - config.short_offset if short else config.nominal
               for short in _short_labels(rng, n, config)]
    steps = tuple(_sample_profile(rng, families[rng.integers(len(families))], config, centre)
                  for centre in centres)
    return StoneSequence(steps=steps, half_widths=(config.half_width,) * n)
