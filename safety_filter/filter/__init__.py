"""The safety filter on RABBIT's controller: authority rules and the Gymnasium wrappers.

- :mod:`~safety_filter.filter.wrapper`: :class:`SafetyFilterWrapper`, the action wrapper
  that projects any policy's torques onto the robust safe set, and the pure filter
  underneath (:class:`RabbitSafetyFilter`).
- :mod:`~safety_filter.filter.predictive`: predictive authority (policy blocks verified
  on the backup's planning models).
- :mod:`~safety_filter.filter.vector`: the filter over a batched environment.
"""
