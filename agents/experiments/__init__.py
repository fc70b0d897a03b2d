"""Experiments with the agents: the episode runner and what is built on it.

* :mod:`~agents.experiments.runner`: :func:`run_episode`, the one episode loop.
* :mod:`~agents.experiments.reproduce`: the paper's Section 6 experiment.
* :mod:`~agents.experiments.sweep`: the experiment over payloads, controllers, physics.
* :mod:`~agents.experiments.evaluation`: baseline-vs-learned comparisons on seeded
  episodes.
* :mod:`~agents.experiments.plots`: the figures.
"""
