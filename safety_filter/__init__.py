"""Robust time-varying CBF-CLF-QP safety filter.

The QP core is robot-agnostic: each control tick it takes affine constraint rows in a
virtual input ``mu`` and returns a typed :class:`QPResult`.

- :mod:`safety_filter.qp`: pluggable dense QP backends (DAQP, OSQP, quadprog and the
  compiled active-set solver of :mod:`safety_filter.dense_qp`).
- :mod:`safety_filter.ecbf`: rows of time-varying exponential CBFs of relative degree 2.
- :mod:`safety_filter.robust_qp`: the unified robust CBF-CLF-QP with infeasibility policy.
- :mod:`safety_filter.clf`: the RES-CLF; :mod:`safety_filter.barriers`: the two-circle
  footstep ECBFs.
- :mod:`safety_filter.exceptions`: the package's exceptions.

RABBIT-specific, on top of the core:

- :mod:`safety_filter.rabbit`: RABBIT's constraint rows and the calibrated, phase-binned
  uncertainty bounds (``stepstone calibrate``).
- :mod:`safety_filter.wrapper`: :class:`SafetyFilterWrapper`, the Gymnasium action
  wrapper that projects any policy's torques onto the robust safe set, and the pure
  function underneath (:class:`RabbitSafetyFilter`).
"""

from safety_filter.ecbf import ECBFRow, tv_ecbf_row
from safety_filter.exceptions import (
    InfeasibleQPError,
    InvalidInputError,
    SafetyFilterError,
    SolverError,
)
from safety_filter.qp import (
    BACKENDS,
    DEFAULT_BACKEND,
    ActiveSetBackend,
    DAQPBackend,
    OSQPBackend,
    QPBackend,
    QPSolution,
    QPStatus,
    QuadprogBackend,
    available_backends,
    make_backend,
)
from safety_filter.robust_qp import (
    ConstraintGroup,
    FilterStatus,
    QPResult,
    RobustCBFCLFQP,
    RobustQPConfig,
    Uncertainty,
)

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "ActiveSetBackend",
    "ConstraintGroup",
    "DAQPBackend",
    "ECBFRow",
    "FilterStatus",
    "InfeasibleQPError",
    "InvalidInputError",
    "OSQPBackend",
    "QPBackend",
    "QPResult",
    "QPSolution",
    "QPStatus",
    "QuadprogBackend",
    "RobustCBFCLFQP",
    "RobustQPConfig",
    "SafetyFilterError",
    "SolverError",
    "Uncertainty",
    "available_backends",
    "make_backend",
    "tv_ecbf_row",
]

# The RABBIT safety-filter wrapper, built on the core above (imports the environment).
from safety_filter.wrapper import (  # noqa: E402
    FilterConfig,
    FilterResult,
    RabbitSafetyFilter,
    SafetyFilterWrapper,
)

__all__ += [
    "FilterConfig",
    "FilterResult",
    "RabbitSafetyFilter",
    "SafetyFilterWrapper",
]
