"""Agents for stepstone-gym: the HZD controller (baseline) and learned policies.

``HZDAgent`` is the paper's controller behind the stable-baselines3 ``predict``
interface; learned agents (``agents.learning``, needs the ``rl`` extra) share it.
"""

from agents.hzd import HZDAgent, HZDConfig, HZDController

__all__ = ["HZDAgent", "HZDConfig", "HZDController"]
