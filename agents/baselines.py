"""Simple baselines with the stable-baselines3 ``predict`` call."""

from __future__ import annotations

import numpy as np


class ZeroTorquePolicy:
    """Never drives the joint: the device falls in its release posture (it cannot turn at all)."""

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation)
        return np.zeros((*obs.shape[:-1], 2), dtype=np.float32), state


class RandomPolicy:
    """Uniform random actions in [-1, 1]², from its own seeded generator (reproducible)."""

    def __init__(self, seed: int | None = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation)
        return self.rng.uniform(-1.0, 1.0, size=(*obs.shape[:-1], 2)).astype(np.float32), state
