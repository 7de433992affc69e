"""The policies ``evaluate.py`` knows: a name, how to load it, the file it ships in.

A new policy is one :class:`PolicyEntry` in :data:`POLICIES`. Loaders raise
:class:`PolicyLoadError` naming the file (missing, unreadable, of another kind).
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.baselines import RandomPolicy, ZeroTorquePolicy
from agents.shipped import (
    PRETRAINED_BC,
    PRETRAINED_DAGGER,
    PRETRAINED_GOAL_DAGGER,
    PRETRAINED_MODEL,
    PRETRAINED_ROBUST_SAC,
)
from twinbody_gym.ids import CASE_ENV_IDS, ENV_ID, GOAL_ENV_ID
from twinbody_gym.observation import Obs


class PolicyLoadError(ValueError):
    """A policy file that is missing, unreadable or of another kind."""


@dataclass(frozen=True)
class PolicyEntry:
    """One policy of the report.

    Attributes:
        name: what ``--policies`` takes.
        load: ``load(env, path, drops)``: the policy for ``env`` (``path``: its file, ``None`` for
            the shipped one; ``drops``: how many drops it will fly, for the expert's compilation).
        shipped: the file it ships in (``None``: built, not loaded).
        option: the ``evaluate.py`` option that points it at another file.
        per_env: built anew for every env (the expert plans with the env's physics; the random
            policy starts its generator again), rather than loaded once.
        obs_size: the observation it was trained on, ``TwinBody-v0``'s (32) or ``TwinBody-Goal-v0``'s
            flat one (35); ``None``: any; a loaded policy's own ``obs_size`` overrides it. A policy
            is fitted to another env's observation by :class:`ObservationLayout`.
        shipped_by_env: files shipped for some env ids instead of :attr:`shipped` (a policy trained
            on the goal env flies the Table I envs, whose targets are among its goals).
        file_of: the entry whose file this one flies, wrapped (``dagger_aimed``, ``dagger_lead``:
            ``dagger``'s): its :attr:`option` points this one at another file too.
    """

    name: str
    load: Callable[[gym.Env | None, Path | None, int], Any]
    shipped: Path | None = None
    option: str | None = None
    per_env: bool = False
    obs_size: int | None = None
    shipped_by_env: dict[str, Path] = field(default_factory=dict)
    file_of: str | None = None

    def shipped_for(self, env: gym.Env | None) -> Path | None:
        """The file shipped for ``env``'s id."""
        env_id = None if env is None or env.spec is None else env.spec.id
        return self.shipped_by_env.get(env_id, self.shipped)  # type: ignore[arg-type]

    @property
    def dest(self) -> str | None:
        """The argparse attribute of :attr:`option` (of :attr:`file_of`'s, for a wrapper)."""
        if self.file_of is not None:
            return POLICIES[self.file_of].dest
        return None if self.option is None else self.option.lstrip("-").replace("-", "_")


def load_sac(env: gym.Env | None, path: Path | None, drops: int = 1) -> Any:
    """The learned policy: SAC, or the algorithm its run's configuration names (TQC, CrossQ), read
    from ``config.json`` of its run folder or the ``.config.json`` beside it; a residual run is
    wrapped around its imitation policy, and a run trained in wanted torques (``lead_motors``) is
    led by ``env``'s motors (:class:`agents.lead.MotorLead`), as it was in training."""
    from agents.models import load_model
    from agents.sac import ABSENT_MEANS_OFF, CONFIG_FILE, PRETRAINED_MODEL, SACConfig

    path = PRETRAINED_MODEL if path is None else path
    if not path.is_file():
        raise PolicyLoadError(f"model file not found: {path}")
    try:
        configs = [path.with_suffix(".config.json"), path.parent / CONFIG_FILE, path.parent.parent / CONFIG_FILE]
        # No configuration at all: as one that lacks every field (SAC alone, ABSENT_MEANS_OFF).
        config = next((SACConfig.read(c) for c in configs if c.is_file()), SACConfig(**ABSENT_MEANS_OFF))
        policy = load_model(config, path, device="cpu")
        if config.residual_of is not None:
            from agents.residual import ResidualPolicy, load_imitation

            base = load_imitation(config.residual_of, config.residual_of_sha256)
            policy = ResidualPolicy(base, policy, config.residual_scale)
    except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError, OSError) as err:
        raise PolicyLoadError(f"cannot read model file {path}: {type(err).__name__}: {err}") from None
    if not config.lead_motors:
        return policy
    from agents.lead import MotorLead

    if env is None:
        raise PolicyLoadError(f"model {path} acts in wanted torques (lead_motors): it needs the env whose motors it leads")
    return MotorLead.for_env(policy, env)


def _imitation(kind: str) -> Callable[[gym.Env | None, Path | None, int], Any]:
    def load(env: gym.Env | None, path: Path | None, drops: int = 1) -> Any:
        from agents.bc import BCPolicy  # torch: only when an imitation policy is asked for
        from agents.ensemble import load_dagger

        loader = {"bc": BCPolicy.load, "dagger": load_dagger}[kind]
        try:
            return loader(POLICIES[kind].shipped_for(env) if path is None else path)
        except ValueError as err:
            raise PolicyLoadError(str(err)) from None

    return load


def env_dagger(env: gym.Env, path: Path | None = None, drops: int = 1) -> Any:
    """The DAgger policy shipped for ``env`` (or the one at ``path``), fitted to its observation."""
    return for_observation(_imitation("dagger")(env, path, drops), POLICIES["dagger"], env)


def make_aimed(env: gym.Env | None, path: Path | None = None, drops: int = 1, **aim: Any) -> Any:
    """The DAgger policy for ``env`` (the shipped one, or ``path``), aimed on the model: at each
    release it is flown toward the first of its goal and the goal's aimed-off goals that it lands on
    a nominal copy of the env, or, where it lands none, an ensemble's first member alone that lands
    one (:class:`agents.aiming.AimedPolicy`, its members fitted to the env's observation like the
    ensemble; ``aim``: its ``tilts`` and ``axes``)."""
    from agents.aiming import AimedPolicy

    dagger = _imitation("dagger")(env, path, drops)
    members = [for_observation(m, POLICIES["dagger"], env) for m in getattr(dagger, "members", ())]
    env_id = env.spec.id if env.spec is not None else ENV_ID
    return AimedPolicy(for_observation(dagger, POLICIES["dagger"], env), env_id, members=members, **aim)


def make_expert(
    env: gym.Env | None,
    path: Path | None = None,
    drops: int = 1,
    replanning: bool = False,
    guided: bool = False,
    reproducible: bool = False,
    **kwargs: Any,
) -> Any:
    """The optimal-control expert for ``env`` (Table III's weights for a Table I case), compiled to C
    when it will plan enough drops to pay for it, and compiled before the clock runs; with
    ``replanning``, the expert that re-plans in flight (:mod:`twinbody_gym.replanning`); with
    ``guided``, the expert whose first plans start from the shipped DAgger's flights
    (:func:`agents.warm_start.guided_expert`; with both, the re-planner so guided, its plans 4 mm
    clear; with ``reproducible`` too, within iteration budgets instead of time budgets, so that its
    flights do not depend on the machine's speed). ``kwargs`` go to the expert (a bench's arms)."""
    from twinbody_gym.expert import ExpertPolicy
    from twinbody_gym.ocp import JIT_MIN_SOLVES, Weights
    from twinbody_gym.replanning import ReplanningExpert

    base = env.unwrapped
    kwargs.setdefault("weights", Weights.for_case(base.case) if base.case else None)
    # The re-plans' time budgets are met only by compiled dynamics: the replanner always is, and
    # so is the guided expert, whose first plan has a time budget.
    jit = replanning or guided or drops >= JIT_MIN_SOLVES
    if guided:
        from agents.warm_start import guided_expert

        expert = guided_expert(env, env_dagger(env, None, drops), jit=jit, replanning=replanning, reproducible=reproducible, **kwargs)
    else:
        expert = (ReplanningExpert if replanning else ExpertPolicy).for_env(env, jit=jit, **kwargs)
    expert.compile()  # the decision times are those of solves, not of the compiler
    return expert


def led(base: str) -> Callable[[gym.Env | None, Path | None, int], Any]:
    """The loader of :data:`POLICIES`' ``base`` whose policy is led by the env's motors: its commands
    lead their lag by the data sheet's time constant, as the expert's do (:class:`agents.lead.MotorLead`;
    on an env whose motors act at once, ``base`` itself)."""

    def load(env: gym.Env | None, path: Path | None = None, drops: int = 1) -> Any:
        from agents.lead import MotorLead

        if env is None:
            raise PolicyLoadError(f"the {base}_lead policy needs the env whose motors it leads")
        entry = POLICIES[base]
        policy = entry.load(env, path, drops)
        fitted = for_observation(policy, entry, env)
        return fitted if isinstance(policy, MotorLead) else MotorLead.for_env(fitted, env)  # led once

    return load


class ObservationLayout:
    """A policy trained on one observation layout flown on an env of another; the first 32 entries
    are ``TwinBody-v0``'s layout in both (:class:`~twinbody_gym.observation.Obs`):

    - a policy of ``TwinBody-v0``'s observation (32) on the goal env's flat one (35) sees the first
      32 entries: the target's orientation and yaw flag, not the goal's hinge angles;
    - a policy of the goal env (35) on a 32-entry env gets the goal's hinge entries as zeros:
      hinges free, as every target of those envs leaves them.
    """

    def __init__(self, policy: Any, size: int = Obs.size) -> None:
        self.policy, self.size = policy, size

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation)
        if obs.shape[-1] >= self.size:
            obs = obs[..., : self.size]
        else:
            obs = np.concatenate([obs, np.zeros((*obs.shape[:-1], self.size - obs.shape[-1]), obs.dtype)], axis=-1)
        return self.policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def one_thread_a_worker() -> None:
    """Give torch one thread in this process: call it in a worker process that flies policies beside
    other workers on the same cores. The networks are small; with a thread per core in each of two
    processes on two cores the goal ensemble takes 4-5 times as long a decision (at a batch of 18:
    23-25 ms, one thread each 6-9 ms; ``docs/results.md`` 0.30.0)."""
    import torch

    torch.set_num_threads(1)


def for_observation(policy: Any, entry: PolicyEntry, env: gym.Env) -> Any:
    """``policy`` as it can fly ``env``'s observations (see :attr:`PolicyEntry.obs_size`)."""
    size = env.observation_space.shape[0]
    wanted = getattr(policy, "obs_size", entry.obs_size)
    if wanted is None or size == wanted:
        return policy
    if {size, wanted} == {Obs.size, Obs.flat_goal_size}:
        return ObservationLayout(policy, wanted)
    raise PolicyLoadError(f"the {entry.name} policy takes observations of {wanted} entries, the env gives {size}")


POLICIES: dict[str, PolicyEntry] = {
    e.name: e
    for e in (
        # Per env: a model trained in wanted torques is led by each env's motors (load_sac).
        PolicyEntry("sac", load_sac, PRETRAINED_MODEL, "--model", per_env=True, obs_size=Obs.size),
        PolicyEntry(
            "sac_robust",
            lambda env, path, drops=1: load_sac(env, path or PRETRAINED_ROBUST_SAC, drops),
            PRETRAINED_ROBUST_SAC,
            "--sac-robust-model",
            per_env=True,
            obs_size=Obs.size,
        ),
        PolicyEntry(
            "dagger", _imitation("dagger"), PRETRAINED_DAGGER, "--dagger-model", obs_size=Obs.size,
            shipped_by_env={env_id: PRETRAINED_GOAL_DAGGER for env_id in (GOAL_ENV_ID, *CASE_ENV_IDS.values())},
        ),
        PolicyEntry("expert", make_expert, per_env=True),
        PolicyEntry(
            "expert_replan",
            lambda env, path, drops=1: make_expert(env, path, drops, replanning=True, guided=True),
            per_env=True,
        ),
        PolicyEntry(
            "expert_replan_reproducible",
            lambda env, path, drops=1: make_expert(env, path, drops, replanning=True, guided=True, reproducible=True),
            per_env=True,
        ),
        PolicyEntry(
            "expert_guided", lambda env, path, drops=1: make_expert(env, path, drops, guided=True), per_env=True
        ),
        PolicyEntry("dagger_aimed", make_aimed, per_env=True, file_of="dagger"),
        # Told the motors' data sheet, as the expert is: per env, whose time constant it reads.
        *(
            PolicyEntry(f"{base}_lead", led(base), per_env=True, file_of=base)
            for base in ("dagger", "sac", "sac_robust")
        ),
        PolicyEntry("bc", _imitation("bc"), PRETRAINED_BC, "--bc-model", obs_size=Obs.size),
        PolicyEntry("zero", lambda env, path, drops=1: ZeroTorquePolicy()),
        # A fresh generator per env: each env's draws are reproducible on their own.
        PolicyEntry("random", lambda env, path, drops=1: RandomPolicy(seed=0), per_env=True),
    )
}
