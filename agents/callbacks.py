"""Training callbacks of ``train.py``, on stable-baselines3's public API only.

:class:`Checkpoints` saves the model and its replay buffer every ``save_freq`` calls, keeping only
the newest buffer (each is hundreds of MB). :class:`LandingEval` flies the same fixed drops every
``eval_freq`` calls with :func:`stable_baselines3.common.evaluation.evaluate_policy` and records
what a landing is: success, torque energy and orientation error, besides SB3's rewards.
:class:`ActorWarmup` holds the actor still while the critics learn.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.sac import FixedDrops

CHECKPOINT_PREFIX = "sac"
_CHECKPOINT = re.compile(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip$")
#: The arrays of ``landing.npz``.
LANDING_KEYS = ("timesteps", "wall_time", "success", "energy", "orientation_error_deg")


def checkpoint_paths(directory: Path, steps: int) -> tuple[Path, Path]:
    """The model and replay-buffer files of the checkpoint at ``steps`` (SB3's names)."""
    return (
        directory / f"{CHECKPOINT_PREFIX}_{steps}_steps.zip",
        directory / f"{CHECKPOINT_PREFIX}_replay_buffer_{steps}_steps.pkl",
    )


def prune_buffers(directory: Path, keep: int) -> None:
    """Delete every replay buffer of ``directory`` but the one of step ``keep``."""
    for path in directory.glob(f"{CHECKPOINT_PREFIX}_replay_buffer_*_steps.pkl"):
        if path != checkpoint_paths(directory, keep)[1]:
            path.unlink()


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path | None, int]:
    """The newest checkpoint model of a run, its replay buffer (if kept) and its step count."""
    found = [(int(m.group(1)), p) for p in (run_dir / "checkpoints").glob("*.zip") if (m := _CHECKPOINT.search(p.name))]
    if not found:
        raise FileNotFoundError(f"no checkpoint {CHECKPOINT_PREFIX}_<steps>_steps.zip in {run_dir / 'checkpoints'}")
    steps, path = max(found)
    buffer = checkpoint_paths(path.parent, steps)[1]
    return path, (buffer if buffer.exists() else None), steps


class Checkpoints(BaseCallback):
    """The model and its replay buffer every ``save_freq`` calls (and on :meth:`save_now`)."""

    def __init__(self, save_freq: int, save_path: str | Path, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.save_freq = save_freq
        self.save_path = Path(save_path)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_now()
        return True

    def save_now(self) -> Path:
        self.save_path.mkdir(parents=True, exist_ok=True)
        model_path, buffer_path = checkpoint_paths(self.save_path, self.num_timesteps)
        self.model.save(model_path)
        self.model.save_replay_buffer(buffer_path)
        prune_buffers(self.save_path, keep=self.num_timesteps)
        return model_path


class LandingEval(BaseCallback):
    """Periodic evaluation on fixed drops, judged by landings.

    Every ``eval_freq`` calls it flies ``n_eval_episodes`` drops (the same ones in the same order:
    ``drops.rewind()``) and writes, in ``log_path``, SB3's ``evaluations.npz`` (``timesteps``,
    ``results``, ``ep_lengths``, ``successes``) and ``landing.npz``: per evaluation ``timesteps``,
    ``wall_time`` (s of training, summed over resumed sessions), and per drop ``success``,
    ``energy`` (N²·m²·s) and ``orientation_error_deg``; also logged to TensorBoard.
    ``best_path`` gets the model of the highest success rate (the report's measure; ties go to the
    earlier), not of the highest mean reward.

    Args:
        eval_env: the env the drops are flown in (``drops`` itself, or a ``Monitor`` of it).
        drops: the :class:`~agents.sac.FixedDrops` inside ``eval_env``.
        best_path: where the best model goes.
        n_eval_episodes, eval_freq, log_path: as SB3's ``EvalCallback``'s.
        wall_offset: seconds already spent (demonstrations, earlier sessions).
    """

    def __init__(
        self,
        eval_env: gym.Env,
        drops: FixedDrops,
        best_path: Path,
        n_eval_episodes: int = 5,
        eval_freq: int = 10_000,
        log_path: str | Path | None = None,
        wall_offset: float = 0.0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.eval_env = DummyVecEnv([lambda: eval_env])
        self.drops = drops
        self.best_path = best_path
        self.n_eval_episodes = n_eval_episodes
        self.eval_freq = eval_freq
        self.log_path = None if log_path is None else Path(log_path)
        self.best_success = -1.0
        self.wall_offset = wall_offset
        self.history: dict[str, list] = {k: [] for k in LANDING_KEYS}
        self.evaluations: dict[str, list] = {"timesteps": [], "results": [], "ep_lengths": [], "successes": []}

    def _init_callback(self) -> None:
        self._started = time.time()
        if self.log_path is not None:
            self.log_path.mkdir(parents=True, exist_ok=True)

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.evaluate()
        return True

    def evaluate(self) -> float:
        """One evaluation now; returns its success rate."""
        landings: dict[str, list] = {"success": [], "energy": [], "orientation_error_deg": []}

        def record(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            if locals_["done"]:
                info = locals_["info"]
                landings["success"].append(bool(info.get("is_success", False)))
                landings["energy"].append(info["torque_energy_total"])
                landings["orientation_error_deg"].append(info.get("orientation_error_deg", np.nan))

        self.drops.rewind()
        rewards, lengths = evaluate_policy(
            self.model, self.eval_env, self.n_eval_episodes, deterministic=True, return_episode_rewards=True,
            callback=record, warn=False,
        )  # fmt: skip
        success = float(np.mean(landings["success"]))
        if success > self.best_success:
            self.best_success = success
            self.model.save(self.best_path)
        e = self.evaluations
        e["timesteps"].append(self.num_timesteps)
        e["results"].append(list(rewards))
        e["ep_lengths"].append(list(lengths))
        e["successes"].append(landings["success"])
        h = self.history
        h["timesteps"].append(self.num_timesteps)
        h["wall_time"].append(self.wall_offset + time.time() - self._started)
        for key in ("success", "energy", "orientation_error_deg"):
            h[key].append(landings[key])
        self.logger.record("eval/mean_reward", float(np.mean(rewards)))
        self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
        self.logger.record("eval/success_rate", success)
        self.logger.record("eval/energy_mean", float(np.mean(landings["energy"])))
        self.logger.record("eval/orientation_error_deg_median", float(np.nanmedian(landings["orientation_error_deg"])))
        self.logger.dump(self.num_timesteps)
        if self.log_path is not None:
            np.savez(self.log_path / "evaluations.npz", **{k: np.asarray(v) for k, v in e.items()})
            np.savez(self.log_path / "landing.npz", **{k: np.asarray(v) for k, v in h.items()})
        return success

    def restore(self, log_path: Path) -> None:
        """Carry on the records of the sessions before a resume."""
        file = log_path / "evaluations.npz"
        if file.exists():
            with np.load(file) as old:
                self.evaluations = {k: [v.item() if np.ndim(v) == 0 else list(v) for v in old[k]] for k in old.files}
        file = log_path / "landing.npz"
        if file.exists():
            with np.load(file) as old:
                self.history = {k: [list(v) if np.ndim(v) else v.item() for v in old[k]] for k in LANDING_KEYS}
            if self.history["wall_time"]:
                self.wall_offset = self.history["wall_time"][-1]
                self.best_success = max(float(np.mean(s)) for s in self.history["success"])


class ActorWarmup(BaseCallback):
    """The actor frozen (``requires_grad`` off on its parameters) until the run has ``until`` env
    steps: SB3's updates then train only the critics and the entropy coefficient, and the actor's
    optimiser skips parameters without a gradient. Set again on every (resumed) start."""

    def __init__(self, until: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.until = until
        self.frozen = False

    def _set_frozen(self, frozen: bool) -> None:
        for parameter in self.model.actor.parameters():
            parameter.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set_frozen(self.num_timesteps < self.until)

    def _on_step(self) -> bool:
        if self.frozen and self.num_timesteps >= self.until:
            self._set_frozen(False)
        return True
