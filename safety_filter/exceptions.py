"""Exceptions raised by the safety filter.

Every error the package raises on purpose derives from :class:`SafetyFilterError`, so a
caller can catch the whole family in one place; :class:`InvalidInputError` also derives
from :class:`ValueError` because that is what it is (bad shapes, NaN/inf, bad parameters).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from safety_filter.core.robust_qp import QPResult


class SafetyFilterError(Exception):
    """Base class of every error raised on purpose by :mod:`safety_filter`."""


class InvalidInputError(SafetyFilterError, ValueError):
    """An argument has the wrong shape, a non-finite value or an invalid parameter."""


class CertificateMismatchError(SafetyFilterError, ValueError):
    """The filter's certificate does not cover the environment's settings.

    Raised by :class:`~safety_filter.filter.wrapper.SafetyFilterWrapper` (payloads outside the
    declared set, lower friction than the rows assume, another control period); see
    :meth:`~safety_filter.filter.wrapper.RabbitSafetyFilter.certificate_gaps`.
    """


class InfeasibleQPError(SafetyFilterError):
    """The safety QP has no solution and the configured policy is ``"raise"``.

    Attributes:
        result: The (failed) filter result of the tick, kept so the caller can inspect the
            backend status, the solve time and the row data that made the QP infeasible.
    """

    def __init__(self, message: str, result: QPResult) -> None:
        super().__init__(message)
        self.result = result


class SolverError(SafetyFilterError):
    """The QP backend itself failed (library exception, unusable output, not installed)."""
