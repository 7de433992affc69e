"""Policies that act in the twinbody_gym environments, all with the same ``predict`` call.

* :class:`~agents.expert.ExpertPolicy`: the optimal-control expert (TPBVP + TVLQR);
* :class:`~agents.baselines.ZeroTorquePolicy`, :class:`~agents.baselines.RandomPolicy`: simple baselines.
"""

from agents.baselines import RandomPolicy, ZeroTorquePolicy
from agents.expert import ExpertPolicy

__all__ = ["ExpertPolicy", "RandomPolicy", "ZeroTorquePolicy"]
