"""Policies that act in the twinbody_gym environments, all with the same ``predict`` call.

* :class:`~agents.expert.ExpertPolicy`: the optimal-control expert (TPBVP + TVLQR);
* :class:`~agents.baselines.ZeroTorquePolicy`, :class:`~agents.baselines.RandomPolicy`: simple baselines;
* SAC (stable-baselines3): its configuration in :mod:`agents.sac`, trained by ``train.py``, the shipped
  model at :data:`agents.sac.PRETRAINED_MODEL`;

:mod:`agents.evaluation` runs any of them on fixed drops and summarises the landings (``evaluate.py``).
"""

from agents.baselines import RandomPolicy, ZeroTorquePolicy
from agents.expert import ExpertPolicy

__all__ = ["ExpertPolicy", "RandomPolicy", "ZeroTorquePolicy"]
