"""Design and closed-loop verification of HZD gaits (``stepstone gait``).

* :mod:`agents.gait_design.optimize`: Bezier virtual constraints optimized on the hybrid
  zero dynamics (:func:`~agents.gait_design.optimize.optimize_gait`).
* :mod:`agents.gait_design.verify`: the closed-loop Poincare map of a gait under the HZD
  controller (:func:`~agents.gait_design.verify.verify_gait`).

The gaits themselves (data and output geometry) live in :mod:`stepstone_gym.gait`; the
design sits here, beside the controller its verification runs
(:class:`~agents.hzd.HZDController`), which ``stepstone_gym`` may not import.
"""
