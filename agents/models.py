"""The learners a :class:`~agents.sac.SACConfig` can name, built and loaded in one place.

* ``"sac"``: stable-baselines3's SAC (the shipped baseline), optionally with LayerNorm in its
  critics (:class:`LayerNormSACPolicy`, as in RLPD);
* ``"tqc"``: sb3-contrib's TQC (truncated quantile critics);
* ``"crossq"``: sb3-contrib's CrossQ (batch-renormalised critics, no target networks).

Any of them may see the observation through :class:`YawInvariantExtractor` (``yaw_invariant``).

:func:`pretrain_actor` clones the demonstrations into the actor before the first RL update;
:func:`start_at_zero` makes a residual run's actor start exactly at its prior.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import TQC, CrossQ
from stable_baselines3 import SAC
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from agents.sac import SACConfig
from twinbody_gym.observation import Obs

ALGO_CLASSES: dict[str, type[OffPolicyAlgorithm]] = {"sac": SAC, "tqc": TQC, "crossq": CrossQ}


class LayerNormSACPolicy(SACPolicy):
    """SAC's policy with a LayerNorm after every hidden linear layer of each critic (Ball et al.
    2023, "Efficient Online Reinforcement Learning with Offline Data", section 4.2)."""

    def make_critic(self, features_extractor=None):
        critic = super().make_critic(features_extractor)
        n_inputs = critic.q_networks[0][0].in_features
        for idx in range(critic.n_critics):
            layers = create_mlp(
                n_inputs, 1, self.critic_kwargs["net_arch"], self.activation_fn, post_linear_modules=[nn.LayerNorm]
            )
            q_net = nn.Sequential(*layers).to(self.device)
            critic.add_module(f"qf{idx}", q_net)  # replaces the plain network of that name
            critic.q_networks[idx] = q_net
        return critic


class YawInvariantExtractor(BaseFeaturesExtractor):
    """The observation with the yaw taken out, for a face target (``obs[Obs.yaw_free] == 1``).

    Rotation about the vertical changes nothing in the fall (gravity is vertical) nor in the goal
    (a face target is free about the vertical): the library's descriptor rests on that
    (``twinbody_gym.library``). Of the L-body's orientation only its last row, the world's up
    direction in the L frame, is then invariant; the first two rows carry the yaw. They are zeroed,
    so a network on these features is invariant by construction instead of having to learn it over
    SO(3). Orientation targets (``yaw_free == 0``) keep the whole matrix.
    """

    def __init__(self, observation_space: spaces.Box) -> None:
        super().__init__(observation_space, features_dim=int(np.prod(observation_space.shape)))
        mask = th.ones(Obs.size)
        mask[Obs.R_L.start : Obs.R_L.start + 6] = 0.0
        self.register_buffer("keep_if_yaw_free", mask)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        yaw_free = observations[:, Obs.yaw_free : Obs.yaw_free + 1]
        return observations * (1 - yaw_free + yaw_free * self.keep_if_yaw_free)


def algo_kwargs(config: SACConfig) -> dict[str, Any]:
    """Keyword arguments of the config's algorithm class (besides policy, env, seed, logging)."""
    kwargs = config.sac_kwargs()
    if config.algo == "crossq":
        kwargs.pop("tau")  # no target networks
    if config.yaw_invariant:
        kwargs["policy_kwargs"]["features_extractor_class"] = YawInvariantExtractor
    return kwargs


def make_model(config: SACConfig, env, **kwargs) -> OffPolicyAlgorithm:
    """A fresh learner of ``config.algo`` on ``env``; ``kwargs`` go to its constructor."""
    th.set_num_threads(config.torch_threads)
    policy = LayerNormSACPolicy if config.critic_layer_norm else "MlpPolicy"
    return ALGO_CLASSES[config.algo](policy, env, seed=config.seed, **algo_kwargs(config), **kwargs)


def load_model(config: SACConfig, path: str | Path, env=None, **kwargs) -> OffPolicyAlgorithm:
    """A saved learner of ``config.algo``."""
    th.set_num_threads(config.torch_threads)
    return ALGO_CLASSES[config.algo].load(path, env=env, **kwargs)


def pretrain_actor(
    model: OffPolicyAlgorithm, demos: dict[str, np.ndarray], epochs: int, batch_size: int = 256
) -> list[float]:
    """Behaviour cloning: fit the actor's deterministic action to the expert's on every
    demonstration step (mean squared error, the actor's own optimiser); returns the loss per epoch.

    The batches are shuffled by the model's own seeded generator, so a run stays reproducible.
    """
    actor = model.actor
    obs = th.as_tensor(demos["obs"], dtype=th.float32, device=model.device)
    action = th.as_tensor(np.clip(demos["action"], -1, 1), dtype=th.float32, device=model.device)
    generator = th.Generator().manual_seed(model.seed or 0)
    model.policy.set_training_mode(True)
    losses = []
    for _ in range(epochs):
        order = th.randperm(len(obs), generator=generator)
        total = 0.0
        for start in range(0, len(obs), batch_size):
            batch = order[start : start + batch_size]
            loss = nn.functional.mse_loss(actor(obs[batch], deterministic=True), action[batch])
            actor.optimizer.zero_grad()
            loss.backward()
            actor.optimizer.step()
            total += loss.item() * len(batch)
        losses.append(total / len(obs))
    model.policy.set_training_mode(False)
    return losses


def start_at_zero(model: OffPolicyAlgorithm, log_std: float) -> None:
    """The actor's mean action set to exactly zero everywhere (its last mean layer zeroed) and its
    log standard deviation (before the tanh) to ``log_std`` everywhere: a residual run's first
    flights are its prior's, with exploration noise of ``scale · tanh(N(0, exp(log_std)²))``.
    Both layers keep learning from there (their inputs, the hidden features, are not zero)."""
    actor = model.actor
    with th.no_grad():
        for layer in (actor.mu, actor.log_std):
            layer.weight.zero_()
            layer.bias.zero_()
        actor.log_std.bias.fill_(log_std)
