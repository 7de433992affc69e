"""Behaviour cloning: a small MLP fitted to the expert's actions in the Minari dataset.

The policy maps an observation to an action, ``a = tanh(MLP((o - μ) / σ))``, fitted by mean squared
error to the expert's actions (:mod:`agents.dataset`); ``μ, σ`` are the dataset's observation
statistics. A tenth of the episodes (every tenth) is held out to pick the epoch with the lowest
validation loss. The saved file (a ``torch.save`` dict: weights, normalisation, architecture, the
dataset id and the physical parameters it was made with) is small enough to ship.

    python -m agents.bc [--dataset twinbody/TwinBody-v0/expert-v0] [--out agents/pretrained/bc_TwinBody-v0.pt]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn
from tqdm.auto import tqdm

from agents.dataset import DATASET_ID

PRETRAINED_BC = Path(__file__).parent / "pretrained" / "bc_TwinBody-v0.pt"


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])  # no activation after the last layer: tanh is applied in forward


class BCPolicy(nn.Module):
    """The cloned policy, with stable-baselines3's ``predict`` call."""

    def __init__(self, obs_mean: np.ndarray, obs_std: np.ndarray, hidden: list[int], meta: dict[str, Any]) -> None:
        super().__init__()
        self.register_buffer("obs_mean", th.as_tensor(obs_mean, dtype=th.float32))
        self.register_buffer("obs_std", th.as_tensor(obs_std, dtype=th.float32))
        self.hidden = list(hidden)
        self.meta = meta
        self.net = mlp([len(obs_mean), *hidden, 2])

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.tanh(self.net((obs - self.obs_mean) / self.obs_std))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = th.as_tensor(np.asarray(observation, dtype=np.float32))
        with th.no_grad():
            action = self(obs.reshape(-1, obs.shape[-1])).numpy()
        return (action if np.ndim(observation) > 1 else action[0]), state

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {k: v for k, v in self.state_dict().items()}
        payload = {"state_dict": state, "hidden": self.hidden, "meta": self.meta}
        tmp = path.with_name(path.name + ".tmp")
        th.save(payload, tmp)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> BCPolicy:
        """A saved policy; ValueError (one line) if the file is missing or not one."""
        path = Path(path)
        try:
            payload = th.load(path, map_location="cpu", weights_only=True)
            state = payload["state_dict"]
            policy = cls(state["obs_mean"].numpy(), state["obs_std"].numpy(), payload["hidden"], payload["meta"])
            policy.load_state_dict(state)
        except FileNotFoundError:
            raise ValueError(f"BC model {path} does not exist") from None
        except Exception as err:  # a torch/pickle error of any kind: not a BC model
            raise ValueError(f"BC model {path} is unreadable: {type(err).__name__}: {err}") from None
        return policy.eval()


def arrays(dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observations (before each action), actions and the episode index of every step."""
    obs, act, episode = [], [], []
    for i, ep in enumerate(dataset.iterate_episodes()):
        obs.append(ep.observations[:-1])
        act.append(ep.actions)
        episode.append(np.full(len(ep.actions), i))
    return np.concatenate(obs), np.concatenate(act), np.concatenate(episode)


def train(
    dataset_id: str = DATASET_ID,
    hidden: tuple[int, ...] = (256, 256),
    epochs: int = 200,
    batch_size: int = 512,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = True,
) -> tuple[BCPolicy, dict[str, Any]]:
    """Fit the policy; returns it and a record (losses, sizes, wall time)."""
    import gymnasium as gym

    from agents.dataset import ENV_ID, load

    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    dataset = load(dataset_id, gym.make(ENV_ID))
    obs, act, episode = arrays(dataset)
    held_out = episode % 10 == 9
    if not held_out.any():  # fewer than 10 episodes: validate on the training data
        held_out = np.zeros_like(held_out)
    mean, std = obs[~held_out].mean(0), obs[~held_out].std(0) + 1e-6
    meta = {
        "dataset_id": dataset_id,
        "twinbody_params": dataset.storage.metadata["twinbody_params"],
        "episodes": int(episode.max() + 1),
        "steps": len(act),
    }
    policy = BCPolicy(mean, std, list(hidden), meta)
    x_train, y_train = th.as_tensor(obs[~held_out], dtype=th.float32), th.as_tensor(act[~held_out], dtype=th.float32)
    val_rows = held_out if held_out.any() else ~held_out
    x_val, y_val = th.as_tensor(obs[val_rows], dtype=th.float32), th.as_tensor(act[val_rows], dtype=th.float32)
    optimiser = th.optim.Adam(policy.parameters(), lr=lr)
    best, best_state, history = np.inf, None, []
    started = time.time()
    for _ in tqdm(range(epochs), desc="BC epochs", disable=not progress):
        order = th.as_tensor(rng.permutation(len(x_train)))
        policy.train()
        for k in range(0, len(order), batch_size):
            idx = order[k : k + batch_size]
            loss = ((policy(x_train[idx]) - y_train[idx]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        policy.eval()
        with th.no_grad():
            val = float(((policy(x_val) - y_val) ** 2).mean())
        history.append(val)
        if val < best:
            best, best_state = val, {k: v.clone() for k, v in policy.state_dict().items()}
    policy.load_state_dict(best_state)
    record = {
        "dataset_id": dataset_id,
        "train_steps": int((~held_out).sum()),
        "validation_steps": int(held_out.sum()),
        "epochs": epochs,
        "best_epoch": int(np.argmin(history)) + 1,
        "validation_mse": best,
        "train_seconds": time.time() - started,
        "hidden": list(hidden),
        "parameters": sum(p.numel() for p in policy.parameters()),
        "seed": seed,
    }
    policy.meta["training"] = record
    return policy.eval(), record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default=DATASET_ID)
    parser.add_argument("--out", type=Path, default=PRETRAINED_BC)
    parser.add_argument("--epochs", type=int, default=200)
    parser.add_argument("--hidden", default="256,256", help="hidden layer sizes, comma-separated")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    args = parser.parse_args(argv)
    try:
        hidden = tuple(int(h) for h in args.hidden.split(","))
        if args.epochs < 1 or not all(h > 0 for h in hidden):
            raise ValueError(f"--epochs and --hidden must be positive, got {args.epochs} and {args.hidden}")
        th.set_num_threads(1)
        policy, record = train(args.dataset, hidden, args.epochs, seed=args.seed, progress=args.progress)
    except ValueError as err:
        print(f"bc: error: {err}", file=sys.stderr)
        return 2
    policy.save(args.out)
    print(json.dumps(record, indent=1))
    print(f"saved {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
