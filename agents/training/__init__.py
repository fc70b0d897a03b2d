"""Learned policies: the training stack, stable-baselines3 training, loading.

* :mod:`~agents.training.wrappers`: :class:`ResidualHZD`, :class:`ActionRepeat`.
* :mod:`~agents.training.config`: :class:`TrainConfig` (the saved policy's sidecar).
* :mod:`~agents.training.sb3`: :func:`train` (needs the ``rl`` extra).
* :mod:`~agents.training.loading`: :func:`load_agent`.
"""
