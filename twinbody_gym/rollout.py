"""One rollout: a policy flown on an env, step by step. Every loop of the project that flies a
policy (evaluation, demonstrations, the dataset, DAgger, the benchmarks, the demo) uses it.

A policy is anything with stable-baselines3's ``predict(observation, state, episode_start,
deterministic) -> (action, state)``: an SB3 model, :class:`~twinbody_gym.expert.ExpertPolicy`,
the imitation policies and baselines of ``agents/``. ``episode_start`` is true on a drop's first
step only, so a policy that plans (the expert) knows a new drop has begun.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from twinbody_gym.posture import Array


@dataclass(frozen=True)
class Step:
    """One control step.

    Attributes:
        obs: the observation the action was chosen on.
        action: what the policy returned (the env clips it to [-1, 1]).
        next_obs: the observation after the step.
        reward, terminated, truncated, info: what ``env.step`` returned.
        decision_time: wall time (s) of the ``predict`` call (a drop's first: the expert's plan).
    """

    obs: Array
    action: Array
    next_obs: Array
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    decision_time: float

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


def rollout(
    env: gym.Env,
    policy: Any,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    obs: Array | None = None,
    deterministic: bool = True,
) -> Iterator[Step]:
    """Fly one episode and yield its steps, the last one terminated (landed) or truncated.

    The episode starts with ``env.reset(seed=seed, options=options)``, or, given ``obs``, from
    an env the caller has just reset (to record its first state, say).
    """
    if obs is None:
        obs, _ = env.reset(seed=seed, options=options)
    state, start = None, True
    while True:
        clock = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=deterministic)
        decision_time = time.perf_counter() - clock
        start = False
        next_obs, reward, terminated, truncated, info = env.step(action)
        step = Step(obs, action, next_obs, float(reward), bool(terminated), bool(truncated), info, decision_time)
        yield step
        if step.done:
            return
        obs = next_obs


def episode(env: gym.Env, policy: Any, seed: int | None = None, **kwargs: Any) -> list[Step]:
    """All steps of one episode (see :func:`rollout`)."""
    return list(rollout(env, policy, seed, **kwargs))
