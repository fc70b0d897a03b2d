"""The safety filter on RABBIT's controller: authority rules and the Gymnasium wrappers.

- :mod:`~safety_filter.filter.wrapper`: :class:`SafetyFilterWrapper`, the action wrapper
  that projects any policy's torques onto the robust safe set, and the pure filter
  underneath (:class:`RabbitSafetyFilter`).
- :mod:`~safety_filter.filter.authority`: the authority rules, one strategy each
  (pointwise, the tube, predictive) behind one interface, with their settings.
- :mod:`~safety_filter.filter.predictive`: predictive authority's verifier (policy blocks
  checked on the backup's planning models).
- :mod:`~safety_filter.filter.vector`: the filter over a batched environment.
"""
