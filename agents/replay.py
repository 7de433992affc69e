"""Replay buffers that hold the expert's demonstrations beside the online data.

:func:`add_to_buffer` appends demonstrations (see :mod:`agents.demonstrations`) to any SB3 replay
buffer; :class:`DemoReplayBuffer` keeps them apart and draws a fixed share of every batch from them.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

_FIELDS = ("obs", "next_obs", "action", "reward", "done")


def add_to_buffer(replay_buffer, demos: dict[str, np.ndarray]) -> int:
    """Append the transitions to an SB3 replay buffer; returns how many were added.

    Episodes stay contiguous in the buffer (n-step returns read along it). A buffer of ``n`` envs
    takes one row of ``n`` transitions at a time: env ``j`` receives the episodes ``j, j + n, ...``
    and the longer streams are cut to the shortest.
    """
    n = replay_buffer.n_envs
    ends = np.flatnonzero(demos["done"]) + 1
    episodes = np.split(np.arange(len(demos["reward"])), ends[:-1]) if len(ends) else []
    streams = [np.concatenate(episodes[j::n]) if episodes[j::n] else np.array([], int) for j in range(n)]
    rows = min(len(s) for s in streams)
    for r in range(rows):
        index = [s[r] for s in streams]
        obs, next_obs, action, reward, done = (demos[k][index] for k in _FIELDS)
        replay_buffer.add(obs, next_obs, action, reward, done, [{} for _ in range(n)])
    return rows * n


class DemoReplayBuffer(ReplayBuffer):
    """A replay buffer whose every batch is part demonstrations, part online data.

    Symmetric sampling as in RLPD (Ball et al., 2023, "Efficient Online Reinforcement Learning with
    Offline Data"): a fixed share ``demo_fraction`` of each batch is drawn from the expert's
    transitions, which therefore never wash out of the updates as online data grows.
    """

    def __init__(self, *args, demo_fraction: float = 0.5, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not 0 <= demo_fraction < 1:
            raise ValueError(f"demo_fraction must be in [0, 1), got {demo_fraction!r}")
        self.demo_fraction = demo_fraction
        self.demos: ReplayBuffer | None = None

    def set_demonstrations(self, demos: dict[str, np.ndarray]) -> int:
        n = len(demos["reward"])
        self.demos = ReplayBuffer(
            max(n, 1),
            self.observation_space,
            self.action_space,
            self.device,
            n_envs=1,
            handle_timeout_termination=False,
        )
        return add_to_buffer(self.demos, demos)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        if self.demos is None or self.demos.size() == 0 or self.demo_fraction == 0:
            return super().sample(batch_size, env)
        k = round(batch_size * self.demo_fraction)
        demo, online = self.demos.sample(k, env), super().sample(batch_size - k, env)
        return ReplayBufferSamples(*(th.cat([a, b]) for a, b in zip(demo[:5], online[:5])))
