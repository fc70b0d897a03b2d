"""Experiments with the agents: the episode runner and what is built on it.

* :mod:`~agents.experiments.runner`: :func:`run_episode`, the one episode loop.
* :mod:`~agents.experiments.reproduce`: the paper's Section 6 experiment.
* :mod:`~agents.experiments.sweep`: the experiment over payloads, controllers, physics.
* :mod:`~agents.experiments.evaluation`: baseline-vs-learned comparisons on seeded
  episodes; their statistics in :mod:`~agents.experiments.summary` and
  :mod:`~agents.experiments.paired`, the result in :mod:`~agents.experiments.report`.
* :mod:`~agents.experiments.parallel`, :mod:`~agents.experiments.records`: the parallel
  map, and the records streamed to disk so that a stopped run resumes.
* :mod:`~agents.experiments.plots`: the figures.
"""
