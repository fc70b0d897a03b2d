"""Robust time-varying CBF-CLF-QP safety filter.

The QP core is robot-agnostic: each control tick it takes affine constraint rows in a
virtual input ``mu`` and returns a typed :class:`QPResult`.

- :mod:`safety_filter.core.qp`: pluggable dense QP backends (DAQP, OSQP, quadprog and the
  compiled active-set solver of :mod:`safety_filter.core.dense_qp`).
- :mod:`safety_filter.core.ecbf`: rows of time-varying exponential CBFs of relative degree 2.
- :mod:`safety_filter.core.robust_qp`: the unified robust CBF-CLF-QP with infeasibility policy.
- :mod:`safety_filter.core.clf`: the RES-CLF; :mod:`safety_filter.core.barriers`: the two-circle
  footstep ECBFs.
- :mod:`safety_filter.exceptions`: the package's exceptions.

RABBIT-specific, on top of the core:

- :mod:`safety_filter.rabbit.rows`: RABBIT's constraint rows and the calibrated, phase-binned
  uncertainty bounds (``stepstone calibrate``).
- :mod:`safety_filter.filter.wrapper`: :class:`SafetyFilterWrapper`, the Gymnasium action
  wrapper that projects any policy's torques onto the robust safe set, and the pure
  function underneath (:class:`RabbitSafetyFilter`).
"""

from stepstone_gym.lazy import lazy_exports

# Loaded on first use: the solvers and kernels stay unimported for a caller that needs
# only a light module (safety_filter.options: the command line's parser).
__all__, __getattr__ = lazy_exports(__name__, {
    "safety_filter.core.ecbf": ("ECBFRow", "tv_ecbf_row"),
    "safety_filter.exceptions": ("CertificateMismatchError", "InfeasibleQPError",
                                 "InvalidInputError", "SafetyFilterError", "SolverError"),
    "safety_filter.core.qp": ("BACKENDS", "DEFAULT_BACKEND", "ActiveSetBackend", "DAQPBackend",
                         "OSQPBackend", "QPBackend", "QPSolution", "QPStatus",
                         "QuadprogBackend", "available_backends", "make_backend"),
    "safety_filter.core.robust_qp": ("ConstraintGroup", "FilterStatus", "QPResult",
                                "RobustCBFCLFQP", "RobustQPConfig", "Uncertainty"),
    # The RABBIT safety-filter wrapper, built on the core above (imports the environment).
    "safety_filter.filter.wrapper": ("PAPER_BACKUP", "FilterConfig", "FilterResult",
                                     "RabbitSafetyFilter", "SafetyFilterWrapper"),
    # The backup controller's settings (FilterConfig.backup).
    "safety_filter.rabbit.controller": ("HZDConfig",),
})
