"""Argument checks shared by every layer: one message per kind of bad value.

The environment, the filter, the experiments and the training configuration all take
payload ranges, counts and bounded numbers from users; they check them here, so that
the same bad value gets the same message wherever it is given. Every check raises
:class:`ValueError` naming the argument, the allowed values and the value received.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["check_choice", "check_int", "check_number", "check_payload_range", "check_range"]


def check_number(
    name: str, value: Any, minimum: float | None = None, maximum: float | None = None,
    strict: bool = False,
) -> float:
    """``value`` as a finite float within bounds, else ValueError.

    Args:
        name: the argument's name, for the message.
        value: the value to check (bool is not a number here).
        minimum: lower bound, or None.
        maximum: upper bound (inclusive), or None.
        strict: the lower bound is exclusive (``value > minimum``).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum:g}, got {value!r}")
    return value


def check_int(name: str, value: Any, minimum: int | None = None,
              maximum: int | None = None) -> int:
    """``value`` as an int within bounds (bool and floats are refused), else ValueError."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value!r}")
    return value


def check_range(name: str, value: Any, minimum: float | None = None) -> tuple[float, float]:
    """A (low, high) pair of finite floats with low <= high (and >= minimum)."""
    try:
        low, high = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair, got {value!r}") from None
    low = check_number(f"{name}[0]", low, minimum=minimum)
    high = check_number(f"{name}[1]", high, minimum=minimum)
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return low, high


def check_payload_range(value: Any, name: str = "payload_range") -> tuple[float, float]:
    """A payload mass range in kg: finite, ``0 <= low <= high``.

    The one check of a payload range (environment, filter bounds, experiments,
    training), so a bad range reads the same everywhere.
    """
    return check_range(name, value, minimum=0.0)


def check_choice(name: str, value: Any, choices: tuple[Any, ...]) -> Any:
    """``value`` if it is one of ``choices``, else ValueError listing them."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value
