"""RABBIT on the core: its rows and certified bounds, the HZD controller, the gait planner.

- :mod:`~safety_filter.rabbit.rows`: RABBIT's constraint rows, the certified per-state
  payload bounds and the calibrated boxes.
- :mod:`~safety_filter.rabbit.controller`: the robust HZD controller (IO linearization
  and the robust CBF-CLF-QP); :mod:`~safety_filter.rabbit.fastpath`: its tick, the
  filter's tick and the planning rollouts as compiled kernels.
- :mod:`~safety_filter.rabbit.library`: the gait library and its planner (the filter's
  backup).
- :mod:`~safety_filter.rabbit.certify`: the falsification campaign of the bounds
  (``stepstone check-bounds``); :mod:`~safety_filter.rabbit.feasibility`: the scenario
  families' feasibility tag.
"""
