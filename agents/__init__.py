"""The repository's RL workspace: policies beside the expert, training and evaluation.

* :class:`~agents.baselines.ZeroTorquePolicy`, :class:`~agents.baselines.RandomPolicy`: simple baselines;
* SAC (stable-baselines3): its configuration in :mod:`agents.sac`, the learners it can name (SAC,
  TQC, CrossQ) in :mod:`agents.models`, the expert's demonstrations in :mod:`agents.demonstrations`
  and :mod:`agents.replay`; trained by ``train.py``, the shipped model at
  :data:`agents.sac.PRETRAINED_MODEL`;
* behaviour cloning on the expert's Minari dataset: :mod:`agents.dataset`, :mod:`agents.bc`;
* DAgger with the expert as the labeller on the plan library's drops: :mod:`agents.dagger`, the
  ensemble of its seeds in :mod:`agents.ensemble`, the shipped policy at
  :data:`agents.dagger.PRETRAINED_DAGGER`;
* SAC as a residual on an imitation policy (``SACConfig.residual_of``): :mod:`agents.residual`;
* the optimal-control expert they are measured against ships with the package itself:
  :class:`twinbody_gym.expert.ExpertPolicy`.

:mod:`agents.evaluation` runs any of them on fixed drops and summarises the landings (``evaluate.py``).
"""

from agents.baselines import RandomPolicy, ZeroTorquePolicy

__all__ = ["RandomPolicy", "ZeroTorquePolicy"]
