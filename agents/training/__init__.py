"""Learned policies: the training stack, stable-baselines3 training runs, loading.

* :mod:`~agents.training.wrappers`: :class:`Residual`, :class:`ActionRepeat`.
* :mod:`~agents.training.base`: :func:`make_base` (the residual's base agent).
* :mod:`~agents.training.config`: :class:`TrainConfig` (the saved policy's sidecar).
* :mod:`~agents.training.sb3`: :func:`train` (needs the ``rl`` extra), resumable.
* :mod:`~agents.training.run`: a run's folder (checkpoints, progress and eval tables).
* :mod:`~agents.training.callbacks`: progress, evaluation and checkpoint callbacks.
* :mod:`~agents.training.curves`: learning curves of runs (PNG, CSV).
* :mod:`~agents.training.sweep`: seeds and grids, one after the other or on Ray Tune.
* :mod:`~agents.training.loading`: :func:`load_agent`.
"""
