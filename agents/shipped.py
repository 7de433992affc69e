"""The files the trained policies ship in (``agents/pretrained/``), once."""

from pathlib import Path

PRETRAINED = Path(__file__).parent / "pretrained"
#: SAC (``python train.py``'s default configuration), with its ``.config.json`` beside it.
PRETRAINED_MODEL = PRETRAINED / "sac_TwinBody-v0.zip"
#: Behaviour cloning of the expert's demonstrations (``python -m agents.bc``).
PRETRAINED_BC = PRETRAINED / "bc_TwinBody-v0.pt"
#: DAgger with the expert as labeller (``python -m agents.dagger``).
PRETRAINED_DAGGER = PRETRAINED / "dagger_TwinBody-v0.pt"
#: DAgger on the goal env's plan library (``python -m agents.dagger --env TwinBody-Goal-v0``): the
#: learned policy of ``TwinBody-Goal-v0`` and of the Table I envs, whose targets are among its goals.
PRETRAINED_GOAL_DAGGER = PRETRAINED / "dagger_TwinBody-Goal-v0.pt"
#: SAC trained on ``TwinBody-Robust-v0`` (``python train.py --env TwinBody-Robust-v0``, the default
#: configuration otherwise), beside the nominal one in the robustness table.
PRETRAINED_ROBUST_SAC = PRETRAINED / "sac_TwinBody-Robust-v0.zip"
