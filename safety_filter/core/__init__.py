"""The robot-agnostic core: QP backends, the robust CBF-CLF-QP, CLFs, ECBFs, barriers.

Nothing here knows RABBIT: rows are affine in a virtual input ``mu``, the uncertainty
is a box or a parametric set, and each tick returns a typed result.

- :mod:`~safety_filter.core.qp`: the dense QP backends (DAQP, OSQP, quadprog and the
  compiled active-set solver of :mod:`~safety_filter.core.dense_qp`).
- :mod:`~safety_filter.core.robust_qp`: the robust CBF-CLF-QP with its infeasibility
  policy; :mod:`~safety_filter.core.kernels`: its compiled worst-case kernels.
- :mod:`~safety_filter.core.clf`: the RES-CLF; :mod:`~safety_filter.core.ecbf`:
  time-varying exponential CBFs of relative degree 2;
  :mod:`~safety_filter.core.barriers`: the two-circle footstep ECBFs.
"""
