"""Expert landings as training data: the optimal-control expert's transitions for the replay buffer.

Random shape changes almost never turn the falling device onto its face, so SAC alone meets few
successful landings to learn from. Before SAC's first update ``train.py`` puts expert flights in
the replay buffer, with the training reward. They come from a plan library
(:mod:`twinbody_gym.library`; the shipped one by default): the expert
(:class:`~twinbody_gym.expert.ExpertPolicy`) flies the solved drops among the library's first
``demo_drops``, each from its stored plan (no solve: about 35 ms a drop on one core). With
``demo_solve`` it solves ``demo_drops`` new drops instead (seeds ``demo_seed + i``, disjoint from
training and evaluation drops; seconds each). The transitions are saved in the run folder
(``demos.npz``) so that a resumed run does not collect them again. A run on an env that perturbs
the library's drops (``TwinBody-Robust-v0``) takes them as solved, flown in ``TwinBody-v0``
(:func:`demo_env_id`): transitions of the nominal drop, a prior the perturbed training corrects.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.sac import SACConfig, make_training_env
from twinbody_gym.expert import process_expert
from twinbody_gym.ids import SAME_DROPS_AS
from twinbody_gym.library import DEFAULT_LIBRARY, PlanLibrary
from twinbody_gym.ocp import JIT_MIN_SOLVES
from twinbody_gym.parallel import map_chunks
from twinbody_gym.rollout import rollout

DEMO_FILE = "demos.npz"
_FIELDS = ("obs", "next_obs", "action", "reward", "done", "success")


def library_path(config: SACConfig) -> Path:
    return DEFAULT_LIBRARY if config.demo_library == "default" else Path(config.demo_library)


def library_seeds(config: SACConfig) -> list[int]:
    """The solved drops among the first ``demo_drops`` of the run's plan library, checked against
    the run's env (:class:`~twinbody_gym.library.LibraryError` naming the file and the mismatch)."""
    library = PlanLibrary.for_env(library_path(config), gym.make(config.env_id))
    return library.solved_seeds(among_first=config.demo_drops)


def demo_env_id(config: SACConfig) -> str:
    """The env the demonstrations are flown in: the training env, but for a library's drops flown in
    an env that perturbs them (:data:`~twinbody_gym.ids.SAME_DROPS_AS`), the env they were solved in.
    A library plan flies as stored only on its own drop; ``TwinBody-Robust-v0``'s spinning, noisily
    sensed drops would each need a new solve (the expert at 7.6 s a drop on 2 cores: hours)."""
    if config.demo_solve:
        return config.env_id
    return SAME_DROPS_AS.get(config.env_id, config.env_id)


def _expert_episodes(config: SACConfig, jit: bool, library: str, seeds: list[int]) -> list[dict[str, list]]:
    """The expert on the given drops of the demonstration env (:func:`demo_env_id`); one dict of
    per-step lists per drop."""
    config = dataclasses.replace(config, env_id=demo_env_id(config))
    env = make_training_env(config, residual=False)  # the expert's own actions, whatever the learner's
    expert = process_expert(env, jit, library)
    episodes = []
    for seed in seeds:
        data: dict[str, list] = {k: [] for k in _FIELDS}
        for s in rollout(env, expert, seed):
            for key, value in zip(_FIELDS, (s.obs, s.next_obs, s.action, s.reward, s.terminated, s.info["is_success"])):
                data[key].append(value)
        episodes.append(data)
    return episodes


def demo_seeds(config: SACConfig) -> list[int]:
    """The run's demonstration drops: ``demo_drops`` new seeds with ``demo_solve``, else the
    library's (:func:`library_seeds`, which refuses a missing or mismatched library)."""
    if config.demo_solve:
        return [config.demo_seed + i for i in range(config.demo_drops)]
    return library_seeds(config)


def collect(
    config: SACConfig, progress: bool = True, workers: int | None = None, seeds: list[int] | None = None
) -> dict[str, np.ndarray]:
    """The expert's flights of the run's demonstration drops (``seeds``, default
    :func:`demo_seeds`); stacked transitions and per-step success.

    The drops are shared among ``workers`` processes (default: one per CPU core, at most 8); each
    flight is deterministic, so the result does not depend on how many there are.
    """
    seeds = demo_seeds(config) if seeds is None else seeds
    if config.demo_solve:
        library, jit = "default", len(seeds) >= JIT_MIN_SOLVES
    else:
        library, jit = str(library_path(config)), False  # stored plans: no solve
    work = functools.partial(_expert_episodes, config, jit, library)
    episodes = map_chunks(work, seeds, workers, chunk=25, desc="expert demos", progress=progress)
    return {
        k: np.asarray([v for e in episodes for v in e[k]], dtype=np.float32 if k == "action" else None) for k in _FIELDS
    }


def load_or_collect(config: SACConfig, run_dir: Path, progress: bool = True) -> dict[str, np.ndarray]:
    """The run's demonstrations: read from ``run_dir/demos.npz`` or collected and saved there.

    Besides the transitions, ``seconds`` holds the wall time the collection took.
    """
    seeds = demo_seeds(config)  # a missing or mismatched library is refused before anything else
    path = run_dir / DEMO_FILE
    key = fingerprint(config)
    if path.exists():
        with np.load(path) as saved:
            if "config" in saved and str(saved["config"]) == key:
                return {k: saved[k] for k in (*_FIELDS, "seconds") if k in saved}
        raise ValueError(f"{path} was collected with another configuration; delete it to collect anew")
    started = time.time()
    demos = collect(config, progress, seeds=seeds)
    demos["seconds"] = np.array(time.time() - started)  # the expert's share of the run's wall clock
    np.savez_compressed(path, config=np.array(key), **demos)
    return demos


def fingerprint(config: SACConfig) -> str:
    """What decides the demonstrations: the drops, the library file's content and the training reward."""
    fields = (
        "env_id", "env_kwargs", "shaping_weight", "success_bonus", "contact_penalty", "clearance_weight", "gamma",
        "demo_drops", "demo_seed", "demo_solve", "demo_library",
    )  # fmt: skip
    values = {f: getattr(config, f) for f in fields}
    if not config.demo_solve:
        values["library_sha256"] = hashlib.sha256(library_path(config).read_bytes()).hexdigest()
    return json.dumps(values, sort_keys=True)


def __getattr__(name: str):
    # Models and replay buffers saved by 0.4.0 name the buffer class here; it now lives in
    # agents.replay (imported only when asked for, so that demonstration workers need no torch).
    if name in ("DemoReplayBuffer", "add_to_buffer"):
        from agents import replay

        return getattr(replay, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
