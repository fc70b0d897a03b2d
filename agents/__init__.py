"""Agents for stepstone-gym: the HZD controllers (baselines) and learned policies.

The controllers share stable-baselines3's ``predict(obs, deterministic=True)``:

* :class:`HZDAgent`: the paper's controller, input-output linearization on one
  periodic gait + the (robust) CBF-CLF-QP (:mod:`agents.hzd`);
* :class:`GaitLibraryAgent`: the same controller over a library of gaits, switched at
  step starts by closed-loop rollouts (:mod:`agents.gait_library`);
* :class:`LearnedAgent`: a trained policy (:mod:`agents.learned`), loaded by
  :func:`load_agent` (weights only, never unpickled; a plain SB3 save loads once
  :func:`write_sidecar` has described it; bad files raise :class:`PolicyFileError`);
  :func:`make_agent` builds any of them from a spec string.

Experiments: :mod:`agents.experiments`; training: :mod:`agents.training`; gait design:
:mod:`agents.gait_design`; the ``stepstone`` command: :mod:`agents.cli`.
"""

from stepstone_gym.lazy import lazy_exports

# Loaded on first use: ``import agents.cli`` (the command's parser) stays light.
__all__, __getattr__ = lazy_exports(__name__, {
    "agents.controllers": ("hzd_agent",),
    "agents.factory": ("make_agent",),
    "agents.gait_library": ("GaitLibraryAgent", "LibraryGait", "RolloutPlanner",
                            "shipped_library"),
    "agents.hzd": ("HZDAgent", "HZDConfig", "HZDController"),
    "agents.learned": ("LearnedAgent",),
    "agents.training.loading": ("PolicyFileError", "load_agent", "write_sidecar"),
})
