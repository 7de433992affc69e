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
from agents.shipped import PRETRAINED_BC


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])  # no activation after the last layer: tanh is applied in forward


class TorchPolicy(nn.Module):
    """A policy in a small ``torch.save`` file, with stable-baselines3's ``predict`` call.

    A subclass says what its file holds (:meth:`payload`, :meth:`from_payload`); the file records
    the subclass's :attr:`KIND`, and :meth:`load` builds the class that kind names.
    """

    #: What the saved file says the policy is; :meth:`load` refuses a file of another kind.
    KIND = ""
    #: The policy's name in messages.
    LABEL = ""
    meta: dict[str, Any]

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = th.as_tensor(np.asarray(observation, dtype=np.float32))
        with th.no_grad():
            action = self(obs.reshape(-1, obs.shape[-1])).numpy()
        return (action if np.ndim(observation) > 1 else action[0]), state

    def payload(self) -> dict[str, Any]:
        """What the file holds besides ``meta``."""
        raise NotImplementedError

    @classmethod
    def from_payload(cls, payload: dict[str, Any]) -> TorchPolicy:
        """The policy of a file's payload (``KeyError``, ``RuntimeError`` if it is not one)."""
        raise NotImplementedError

    def save(self, path: str | Path) -> None:
        """Write the policy to ``path`` (its folder made if need be), atomically: an interrupted
        save leaves the file before it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {**self.payload(), "meta": {**self.meta, "kind": self.KIND}}
        tmp = path.with_name(path.name + ".tmp")
        th.save(payload, tmp)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path, kinds: tuple[type[TorchPolicy], ...] | None = None) -> TorchPolicy:
        """A saved policy; ValueError (one line) if the file is missing, not one, or of another kind.

        ``kinds``: the classes the file may hold, the one its recorded kind names is built
        (default: this class only).
        """
        path = Path(path)
        name = cls.LABEL
        try:
            payload = th.load(path, map_location="cpu", weights_only=True)
            meta = payload["meta"]
        except FileNotFoundError:
            raise ValueError(f"{name} model {path} does not exist") from None
        except Exception as err:  # a torch/pickle error of any kind: not a model of ours
            raise ValueError(f"{name} model {path} is unreadable: {type(err).__name__}: {err}") from None
        kind = meta.get("kind", "bc")  # files of 0.4.0-0.5.0 are BC models and say nothing
        chosen = next((k for k in kinds or (cls,) if k.KIND == kind), None)
        if chosen is None:
            if kinds is None:
                raise ValueError(f"{path} holds a {kind} model, not a {cls.KIND} one")
            raise ValueError(f"{path} holds neither a {' nor a '.join(k.LABEL for k in kinds)} model")
        try:
            policy = chosen.from_payload(payload)
        except Exception as err:
            raise ValueError(f"{name} model {path} is unreadable: {type(err).__name__}: {err}") from None
        return policy.eval()


class BCPolicy(TorchPolicy):
    """The cloned policy: an MLP on the normalised observation.

    ``obs_mean, obs_std`` normalise the network's input (here the observation itself; subclasses
    such as :class:`agents.dagger.DAggerPolicy` feed it features of the observation instead).
    """

    KIND = "bc"
    LABEL = "BC"

    def __init__(self, obs_mean: np.ndarray, obs_std: np.ndarray, hidden: list[int], meta: dict[str, Any]) -> None:
        super().__init__()
        self.register_buffer("obs_mean", th.as_tensor(obs_mean, dtype=th.float32))
        self.register_buffer("obs_std", th.as_tensor(obs_std, dtype=th.float32))
        self.hidden = list(hidden)
        self.meta = meta
        self.net = mlp([len(obs_mean), *hidden, 2])

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return th.tanh(self.net((obs - self.obs_mean) / self.obs_std))

    def payload(self) -> dict[str, Any]:
        return {"state_dict": dict(self.state_dict()), "hidden": self.hidden}

    @classmethod
    def from_payload(cls, payload: dict[str, Any]) -> BCPolicy:
        state = payload["state_dict"]
        policy = cls(state["obs_mean"].numpy(), state["obs_std"].numpy(), payload["hidden"], payload["meta"])
        policy.load_state_dict(state)
        return policy


def fit(
    policy: BCPolicy,
    x: th.Tensor,
    y: th.Tensor,
    epochs: int,
    batch_size: int,
    lr: float,
    rng: np.random.Generator,
    validation: tuple[th.Tensor, th.Tensor] | None = None,
    lr_final: float | None = None,
    progress: bool = True,
    desc: str = "BC epochs",
    weight_decay: float = 0.0,
) -> list[float]:
    """Mean-squared-error regression of ``policy(x)`` on ``y`` with Adam, in minibatches.

    The learning rate goes from ``lr`` to ``lr_final`` (default: stays) along a cosine over the
    epochs. With ``validation``, the weights of the epoch with the lowest validation loss are kept
    and the validation losses returned; without, the last weights and the training losses. With
    ``weight_decay`` > 0, AdamW's decoupled decay (Loshchilov & Hutter 2019) shrinks the weights
    towards zero each step by ``lr * weight_decay`` of themselves: a smoother fit between the data.
    """
    if not (isinstance(weight_decay, (int, float)) and 0 <= weight_decay < float("inf")):
        raise ValueError(f"weight_decay must be a finite number >= 0, got {weight_decay!r}")
    if weight_decay > 0:
        optimiser: th.optim.Optimizer = th.optim.AdamW(policy.parameters(), lr=lr, weight_decay=weight_decay)
    else:  # Adam itself: the fits of every run so far, unchanged
        optimiser = th.optim.Adam(policy.parameters(), lr=lr)
    lr_final = lr if lr_final is None else lr_final
    best, best_state, history = np.inf, None, []
    for epoch in tqdm(range(epochs), desc=desc, disable=not progress, leave=False):
        for group in optimiser.param_groups:
            group["lr"] = lr_final + 0.5 * (lr - lr_final) * (1 + np.cos(np.pi * epoch / epochs))
        order = th.as_tensor(rng.permutation(len(x)))
        policy.train()
        total = 0.0
        for k in range(0, len(order), batch_size):
            idx = order[k : k + batch_size]
            loss = ((policy(x[idx]) - y[idx]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        policy.eval()
        if validation is None:
            history.append(total / len(x))
            continue
        with th.no_grad():
            val = float(((policy(validation[0]) - validation[1]) ** 2).mean())
        history.append(val)
        if val < best:
            best, best_state = val, {k: v.clone() for k, v in policy.state_dict().items()}
    if best_state is not None:
        policy.load_state_dict(best_state)
    return history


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
    started = time.time()
    history = fit(policy, x_train, y_train, epochs, batch_size, lr, rng, (x_val, y_val), progress=progress)
    best = min(history)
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
