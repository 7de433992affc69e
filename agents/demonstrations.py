"""Expert landings as SAC training data: transitions of the optimal-control expert in the replay buffer.

Random shape changes almost never turn the falling device onto its face, so SAC alone meets few
successful landings to learn from. ``train.py`` first runs the expert
(:class:`~twinbody_gym.expert.ExpertPolicy`) on ``demo_drops`` drops of the training env (seeds
``demo_seed + i``, disjoint from training and evaluation drops) and adds every transition,
with the training reward, to the replay buffer before SAC's first update. The transitions are
saved in the run folder (``demos.npz``) so that a resumed run does not solve them again.
"""

from __future__ import annotations

import functools
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from agents.sac import SACConfig, make_training_env
from twinbody_gym.optimal_control import JIT_MIN_SOLVES
from twinbody_gym.parallel import default_workers, map_chunks, process_expert

DEMO_FILE = "demos.npz"
_FIELDS = ("obs", "next_obs", "action", "reward", "done", "success")


def _expert_episodes(config: SACConfig, jit: bool, seeds: list[int]) -> list[dict[str, list]]:
    """The expert on the given drops of the training env; one dict of per-step lists per drop."""
    env = make_training_env(config)
    expert = process_expert(env, jit)
    episodes = []
    for seed in seeds:
        data: dict[str, list] = {k: [] for k in _FIELDS}
        obs, _ = env.reset(seed=seed)
        episode_start, done = True, False
        while not done:
            action, _ = expert.predict(obs, episode_start=np.array([episode_start]))
            episode_start = False
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            for key, value in zip(_FIELDS, (obs, next_obs, action, reward, terminated, info["is_success"])):
                data[key].append(value)
            obs = next_obs
        episodes.append(data)
    return episodes


def collect(config: SACConfig, progress: bool = True, workers: int | None = None) -> dict[str, np.ndarray]:
    """Run the expert on ``config.demo_drops`` drops; returns stacked transitions (and per-step success).

    The drops are shared among ``workers`` processes (default: one per CPU core, at most 8); each
    drop's solve is deterministic, so the result does not depend on how many there are.
    """
    seeds = [config.demo_seed + i for i in range(config.demo_drops)]
    jit = len(seeds) >= JIT_MIN_SOLVES
    work = functools.partial(_expert_episodes, config, jit)
    episodes = map_chunks(work, seeds, workers or default_workers(len(seeds)), desc="expert demos", progress=progress)
    return {
        k: np.asarray([v for e in episodes for v in e[k]], dtype=np.float32 if k == "action" else None) for k in _FIELDS
    }


def load_or_collect(config: SACConfig, run_dir: Path, progress: bool = True) -> dict[str, np.ndarray]:
    """The run's demonstrations: read from ``run_dir/demos.npz`` or collected and saved there.

    Besides the transitions, ``seconds`` holds the wall time the collection took.
    """
    path = run_dir / DEMO_FILE
    key = _fingerprint(config)
    if path.exists():
        with np.load(path) as saved:
            if "config" in saved and str(saved["config"]) == key:
                return {k: saved[k] for k in (*_FIELDS, "seconds") if k in saved}
        raise ValueError(f"{path} was collected with another configuration; delete it to collect anew")
    started = time.time()
    demos = collect(config, progress)
    demos["seconds"] = np.array(time.time() - started)  # the expert's share of the run's wall clock
    np.savez_compressed(path, config=np.array(key), **demos)
    return demos


def _fingerprint(config: SACConfig) -> str:
    """The configuration fields that decide the demonstrations (drops and training reward)."""
    fields = (
        "env_id", "env_kwargs", "shaping_weight", "success_bonus", "contact_penalty", "gamma", "demo_drops", "demo_seed",
    )  # fmt: skip
    return json.dumps({f: getattr(config, f) for f in fields}, sort_keys=True)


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
        obs, next_obs, action, reward, done = (demos[k][index] for k in _FIELDS[:5])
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
