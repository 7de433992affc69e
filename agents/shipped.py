"""The files the trained policies ship in (``agents/pretrained/``), once."""

from pathlib import Path

PRETRAINED = Path(__file__).parent / "pretrained"
#: SAC (``python train.py``'s default configuration), with its ``.config.json`` beside it.
PRETRAINED_MODEL = PRETRAINED / "sac_TwinBody-v0.zip"
#: Behaviour cloning of the expert's demonstrations (``python -m agents.bc``).
PRETRAINED_BC = PRETRAINED / "bc_TwinBody-v0.pt"
#: DAgger with the expert as labeller (``python -m agents.dagger``).
PRETRAINED_DAGGER = PRETRAINED / "dagger_TwinBody-v0.pt"
