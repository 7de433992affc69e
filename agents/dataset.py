"""The expert's flights as a Minari dataset (Farama's standard for offline RL and imitation data).

Each episode is the expert (:class:`~twinbody_gym.expert.ExpertPolicy`, the env's shipped plan
library) flying one solved drop of that library: ``env.reset(seed=s)`` with ``s`` a library seed
(:data:`twinbody_gym.library.LIBRARY_SEED_BASE` and up), so no episode is an evaluation drop; each
starts from its own library plan, so the episodes cost a fraction of a second each. With ``--env
TwinBody-Goal-v0`` the library is the goal env's (each seed draws its goal and its drop);
observations are the env's ``Dict``, as Minari stores them, and the infos add ``hinge_error_deg``. Stored
per step: observations, actions, the env's own rewards, terminations, truncations, and the infos
that matter (``is_success``, ``orientation_error_deg`` (NaN before touchdown), ``torque_energy``,
``max_rate`` (NaN before touchdown)); per episode its seed, so ``env.reset(seed=episode.id...)``
replays it. The metadata hold the env spec (``dataset.recover_environment()`` works in a fresh
process), author, description, code permalink, the algorithm, and the physical parameters and
OCP settings the expert planned with.

    python -m agents.dataset build [--episodes 2000] [--id twinbody/TwinBody-v0/expert-v0] [--workers N]
    python -m agents.dataset build --env TwinBody-Goal-v0 --episodes 1000  # twinbody/TwinBody-Goal-v0/expert-v0
    python -m agents.dataset info [--id ...]

Written atomically: the dataset is made under a temporary root beside Minari's and moved into place
at the end, so an interrupted build never leaves a dataset that loads as if complete.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import shutil
import sys
from typing import Any

import gymnasium as gym
import numpy as np

import twinbody_gym
from twinbody_gym.expert import process_expert
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID
from twinbody_gym.library import DEFAULT_LIBRARIES, LIBRARY_SEED_BASE, LibraryError, PlanLibrary
from twinbody_gym.ocp import JIT_MIN_SOLVES
from twinbody_gym.parallel import Backend, BackendError, add_backend_arguments, backend_from_args, map_chunks
from twinbody_gym.rollout import rollout

#: The dataset of each env, by env id.
DATASET_IDS = {ENV_ID: "twinbody/TwinBody-v0/expert-v0", GOAL_ENV_ID: "twinbody/TwinBody-Goal-v0/expert-v0"}
DATASET_ID = DATASET_IDS[ENV_ID]
CODE_PERMALINK = "https://github.com/twinbody-gym/twinbody_gym/blob/main/agents/dataset.py"
INFO_KEYS = ("is_success", "orientation_error_deg", "torque_energy", "max_rate")
#: The goal env's infos add the hinge error (degrees; 0 where the goal leaves the hinges free).
GOAL_INFO_KEYS = (*INFO_KEYS, "hinge_error_deg")
_INFO_KEYS = {ENV_ID: INFO_KEYS, GOAL_ENV_ID: GOAL_INFO_KEYS}


def _stack(observations: list[Any]) -> Any:
    """Observations of an episode as Minari stores them: an array, or a dict of arrays for a ``Dict``."""
    if isinstance(observations[0], dict):
        return {k: np.asarray([o[k] for o in observations]) for k in observations[0]}
    return np.asarray(observations)


def _episodes(env_id: str, jit: bool, seeds: list[int]) -> list[dict[str, Any]]:
    """The expert on the drops ``seeds`` of ``env_id``, one dict of arrays per episode."""
    env = gym.make(env_id)
    expert = process_expert(env, jit)
    keys = _INFO_KEYS[env_id]
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        infos: dict[str, list] = {k: [False if k == "is_success" else np.nan] for k in keys}  # reset's info
        infos["torque_energy"][0] = 0.0
        for step in rollout(env, expert, obs=obs):
            observations.append(step.next_obs)
            actions.append(step.action)
            rewards.append(step.reward)
            terms.append(step.terminated)
            truncs.append(step.truncated)
            for k in keys:
                infos[k].append(step.info.get(k, np.nan))
        out.append(
            {
                "seed": seed,
                "observations": _stack(observations),
                "actions": np.asarray(actions, dtype=np.float32),
                "rewards": np.asarray(rewards),
                "terminations": np.asarray(terms),
                "truncations": np.asarray(truncs),
                "infos": {k: np.asarray(v, dtype=bool if k == "is_success" else float) for k, v in infos.items()},
            }
        )
    return out


def _metadata(env: gym.Env, env_id: str, episodes: int) -> tuple[dict[str, Any], dict[str, str]]:
    """Minari's own metadata fields, and this project's (stored beside them as JSON strings)."""
    base = env.unwrapped
    drops = (
        f"drops env.reset(seed=s), s = {LIBRARY_SEED_BASE} + i (the plan library's solved drops, disjoint "
        "from every evaluation drop)"
    )
    if env_id == GOAL_ENV_ID:
        drops += "; each seed draws its goal; Dict observations (observation, achieved_goal, desired_goal)"
    keys = _INFO_KEYS[env_id]
    standard = {
        "algorithm_name": "optimal control (direct multiple shooting, IPOPT) + TVLQR, warm-started from a plan library",
        "author": {"twinbody_gym developers"},
        "code_permalink": CODE_PERMALINK,
        "description": (
            f"{episodes} landings of the optimal-control expert of twinbody_gym {twinbody_gym.__version__} in "
            f"{env_id}: {drops}; observations, actions, the env's rewards, terminations and infos "
            f"({', '.join(keys)})."
        ),
        "requirements": [f"twinbody-gym=={twinbody_gym.__version__}"],
    }
    ours = {
        "twinbody_params": json.dumps(base.params.to_dict()),
        "twinbody_control_frequency": json.dumps(1.0 / base.dt),
        "twinbody_expert": json.dumps({"terminal": "TerminalSet.for_target (criterion)", "library": "default"}),
    }
    return standard, ours


def build(
    dataset_id: str,
    episodes: int,
    workers: int | None = None,
    progress: bool = True,
    overwrite: bool = False,
    backend: Backend | None = None,
    env_id: str = ENV_ID,
):
    """Fly the expert on the first ``episodes`` solved drops of ``env_id``'s shipped plan library on
    ``backend`` (default ``workers`` local processes) and write the dataset."""
    import minari
    from minari.data_collector import EpisodeBuffer
    from minari.storage import get_dataset_path

    if env_id not in DATASET_IDS:
        raise ValueError(f"no expert dataset for env {env_id!r}; choose from {', '.join(DATASET_IDS)}")
    final = get_dataset_path(dataset_id)
    if final.exists() and not overwrite:
        raise FileExistsError(f"dataset {dataset_id} exists at {final}; pass --overwrite to replace it")
    env = gym.make(env_id)
    try:
        library = PlanLibrary.for_env(DEFAULT_LIBRARIES[env_id], env)
    except LibraryError as err:
        raise ValueError(f"the shipped plan library of {env_id} cannot be flown: {err}") from None
    seeds = library.solved_seeds()[:episodes]
    if len(seeds) < episodes:
        raise ValueError(f"{library.path} has {len(seeds)} solved drops, fewer than {episodes}")
    work = functools.partial(_episodes, env_id, len(seeds) >= JIT_MIN_SOLVES)
    data = map_chunks(work, seeds, workers, chunk=10, desc="expert episodes", unit="episode", progress=progress,
                      backend=backend)  # fmt: skip
    buffers = [
        EpisodeBuffer(
            id=i,
            seed=e["seed"],
            observations=e["observations"],
            actions=e["actions"],
            rewards=list(e["rewards"]),
            terminations=list(e["terminations"]),
            truncations=list(e["truncations"]),
            infos=e["infos"],
        )
        for i, e in enumerate(data)
    ]
    root = get_dataset_path()
    tmp_root = root / f".building-{os.getpid()}"
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(tmp_root)
    try:
        standard, ours = _metadata(env, env_id, len(buffers))
        dataset = minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env, eval_env=env_id, data_format="hdf5", **standard
        )
        dataset.storage.update_metadata(ours)
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
    # Into place in one move: until then no dataset of this id exists to load half-written.
    namespace = dataset_id.split("/")[0]
    if not (root / namespace / "namespace_metadata.json").exists() and (tmp_root / namespace).exists():
        (root / namespace).mkdir(parents=True, exist_ok=True)
        for f in (tmp_root / namespace).glob("*.json"):
            shutil.copy(f, root / namespace / f.name)
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp_root / dataset_id, final)
    shutil.rmtree(tmp_root, ignore_errors=True)
    return load(dataset_id, env)


def load(dataset_id: str = DATASET_ID, env: gym.Env | None = None):
    """Load a dataset; with ``env``, refuse one made with other physical parameters (ValueError naming both)."""
    import minari

    try:
        dataset = minari.load_dataset(dataset_id)
    except (FileNotFoundError, ValueError) as err:
        raise ValueError(
            f"no local Minari dataset {dataset_id!r} ({err}); build it with python -m agents.dataset build"
        ) from None
    if env is not None:
        made_with = json.loads(dataset.storage.metadata["twinbody_params"])
        here = env.unwrapped.params.to_dict()
        diff = env.unwrapped.params.differences(made_with)
        if diff:
            raise ValueError(
                f"dataset {dataset_id!r} was made with {', '.join(f'{k}={made_with.get(k)!r}' for k in diff)}; "
                f"this env has {', '.join(f'{k}={here[k]!r}' for k in diff)}"
            )
    return dataset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="The expert's flights as a Minari dataset.")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build")
    b.add_argument("--env", default=ENV_ID, help=f"whose episodes: {' or '.join(DATASET_IDS)} (default {ENV_ID})")
    b.add_argument("--id", default=None, help=f"dataset id (default: the env's, {', '.join(DATASET_IDS.values())})")
    b.add_argument("--episodes", type=int, default=2000, help="solved library drops to fly (default 2000)")
    add_backend_arguments(b)
    b.add_argument("--overwrite", action="store_true")
    b.add_argument("--no-progress", dest="progress", action="store_false")
    i = sub.add_parser("info")
    i.add_argument("--id", default=DATASET_ID)
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            args.id = args.id or DATASET_IDS.get(args.env)  # an env without a dataset: build() says so
            backend = backend_from_args(args, items=args.episodes)
            dataset = build(args.id, args.episodes, progress=args.progress, overwrite=args.overwrite, backend=backend,
                            env_id=args.env)  # fmt: skip
        else:
            dataset = load(args.id)
    except (ValueError, FileExistsError, BackendError) as err:
        print(f"dataset: error: {err}", file=sys.stderr)
        return 2
    print(f"{args.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
