"""SAC that starts where imitation ends: the learned action is a residual on an imitation policy.

The action flown is ``a = clip(π_IL(o) + scale · a_RL, -1, 1)``: ``π_IL`` a frozen imitation
policy (DAgger's, :mod:`agents.dagger`, or behaviour cloning's, :mod:`agents.bc`), ``a_RL`` SAC's
action (residual reinforcement learning: Silver et al. 2018, Johannink et al. 2019). SAC's fresh
actor outputs about zero, so the run starts at the imitation policy's landings instead of at
random shape changes, and the prior is kept by construction: SAC can move the action at most
``scale`` away from it. The expert's demonstrations enter the replay buffer as residuals too,
``(a_expert - π_IL(o)) / scale``, the transitions whose residual lies inside the action box (only
those are flown exactly as stored).

:class:`ResidualAction` is the env wrapper SAC trains in; :class:`ResidualPolicy` the trained
policy as a whole, with stable-baselines3's ``predict``, for evaluation.

Keeping the prior while RL learns (``train.py``'s default since 0.13.0, chosen by the residual arms
of ``bench/sac_ablation.py``): the actor starts with its mean exactly zero and a small noise
(``SACConfig.residual_log_std``, :func:`agents.models.start_at_zero`), it stays frozen while the
critics learn the prior's values (``actor_warmup``, :class:`agents.callbacks.ActorWarmup`), the
residual is small (``residual_scale`` 0.1) and it costs reward (``residual_cost``,
:class:`ResidualCost`). Without these the validation landings fell from the prior's 69% to 48-55%
within 40,000 steps; with them three seeds end at 67-68%. A run records its prior's SHA-256
(``residual_of_sha256``) and is flown only on that prior.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.sac.policies import Actor

from agents.bc import BCPolicy, TorchPolicy
from agents.dagger import PRETRAINED_DAGGER, DAggerPolicy
from agents.ensemble import DAGGER_KINDS

#: ``SACConfig.residual_of`` names for the shipped imitation policies.
SHIPPED = {"dagger": PRETRAINED_DAGGER}


def imitation_file(name: str) -> Path:
    """The file of the imitation policy ``name`` (``"dagger"``: the shipped one)."""
    return SHIPPED.get(name, Path(name))


def prior_digest(name: str) -> str:
    """SHA-256 of the imitation policy file ``name`` names: what a residual run records of its prior."""
    return hashlib.sha256(imitation_file(name).read_bytes()).hexdigest()


def load_imitation(name: str, sha256: str | None = None) -> TorchPolicy:
    """The imitation policy ``name``: ``"dagger"`` (the shipped one) or the path of a BC or DAgger
    ``.pt`` file, one network or an ensemble (which kind, the file says); ``ValueError`` naming the
    file if it is none of them, or if ``sha256`` is given and the file is no longer the one a
    residual was trained on (a residual on another prior flies other actions)."""
    path = imitation_file(name)
    policy = DAggerPolicy.load(path, kinds=(*DAGGER_KINDS, BCPolicy))
    if sha256 is not None and (digest := prior_digest(name)) != sha256:
        raise ValueError(
            f"imitation policy {path} has changed since the residual was trained on it "
            f"(sha256 {digest[:12]}..., the run recorded {sha256[:12]}...)"
        )
    return policy


def flown_action(base_action: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """The action flown, ``clip(π_IL(o) + scale · clip(a_RL, -1, 1), -1, 1)``, from the base's
    action and SAC's (one or a batch)."""
    return np.clip(base_action + scale * np.clip(residual, -1, 1), -1, 1).astype(np.float32)


class ResidualAction(gym.Wrapper):
    """SAC's action as a residual on ``base``: the env flies ``clip(base(o) + scale · a, -1, 1)``."""

    def __init__(self, env: gym.Env, base: Any, scale: float) -> None:
        super().__init__(env)
        self.base, self.scale = base, scale
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action!r}")
        obs, reward, terminated, truncated, info = self.env.step(
            flown_action(self.base.predict(self._obs)[0], action, self.scale)
        )
        self._obs = obs
        return obs, reward, terminated, truncated, info


class ResidualCost(gym.Wrapper):
    """Training reward less ``cost · |a|²`` for SAC's residual action ``a`` (clipped to the box, as
    flown): leaving the prior is paid for at every step."""

    def __init__(self, env: gym.Env, cost: float) -> None:
        super().__init__(env)
        self.cost = cost

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        penalty = self.cost * float(np.sum(np.clip(np.asarray(action, dtype=np.float64), -1, 1) ** 2))
        return obs, reward - penalty, terminated, truncated, info


class ResidualPolicy:
    """A residual SAC model and its base as one policy (stable-baselines3's ``predict``).

    A deterministic decision is one pass: the observation becomes one tensor, read by the base and
    by SAC's actor in one ``torch.inference_mode`` block; SAC's action is its squashed Gaussian's
    mode ``tanh(μ)``, taken from the actor's ``get_action_dist_params`` without building the
    distribution. It is the action of the model's own ``predict`` (which checks and converts the
    observation again) plus the base's, in about 0.6 of their time (``bench/decision_time.py``). A
    stochastic decision, or an actor of another distribution, goes through the model's ``predict``.
    """

    def __init__(self, base: Any, residual: Any, scale: float) -> None:
        self.base, self.residual, self.scale = base, residual, scale
        residual.policy.set_training_mode(False)
        self._one_pass = isinstance(getattr(residual.policy, "actor", None), Actor) and isinstance(
            residual.policy.actor.action_dist, SquashedDiagGaussianDistribution
        )

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if not (deterministic and self._one_pass):
            a, state = self.residual.predict(observation, state, episode_start, deterministic)
            b, _ = self.base.predict(observation)
            return flown_action(b, np.asarray(a), self.scale), state
        obs = np.asarray(observation, dtype=np.float32)
        batch = th.as_tensor(obs.reshape(-1, obs.shape[-1]))
        with th.inference_mode():
            b = self.base(batch).numpy()
            # The squashed Gaussian's mode, tanh(μ), as SB3's deterministic action, without the distribution.
            mean, _, _ = self.residual.policy.actor.get_action_dist_params(batch)
            a = self.residual.policy.unscale_action(th.tanh(mean).numpy())
        action = flown_action(b, a, self.scale)
        return (action if obs.ndim > 1 else action[0]), state


def residual_demonstrations(
    demos: dict[str, np.ndarray], base: Any, scale: float, cost: float = 0.0
) -> dict[str, np.ndarray]:
    """The expert's transitions with their actions as residuals on ``base``; those whose residual
    falls outside the action box are left out (the stored action would not fly that transition).
    Their rewards take the :class:`ResidualCost` ``cost`` of their residual, as the run's own do."""
    residual = (demos["action"] - base.predict(demos["obs"])[0]) / scale
    keep = np.all(np.abs(residual) <= 1.0, axis=1)
    out = {k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape else v) for k, v in demos.items()}
    out["action"] = residual[keep].astype(np.float32)
    out["reward"] = (out["reward"] - cost * np.sum(residual[keep] ** 2, axis=1)).astype(out["reward"].dtype)
    return out
