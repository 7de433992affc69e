"""Train SAC (stable-baselines3; or sb3-contrib's TQC or CrossQ, ``SACConfig.algo``) on a twinbody_gym env.

    python train.py                          # the default configuration (agents/sac.py: SACConfig)
    python train.py --timesteps 50000 --seed 1 --out runs/try
    python train.py --resume runs/try        # continue from its last checkpoint, replay buffer included
    python train.py --env TwinBody-Robust-v0 --lead-motors   # act in wanted torques, led through the motors' lag

Before the first update the replay buffer takes the expert's flights of the plan library's drops
(``--demo-library FILE``, default the shipped library; ``--demo-solve`` solves ``--demo-drops``
new drops instead): seconds, not minutes, since a library drop is flown from its stored plan.

The run folder holds ``config.json`` (the exact configuration), ``demos.npz`` (the expert's
transitions), ``checkpoints/`` (a model every ``checkpoint_freq`` steps and the newest replay
buffer), ``eval/`` (``evaluations.npz`` in SB3's layout and ``best_model.zip``, and ``landing.npz`` with the
success, energy and orientation error of every evaluation drop and the wall clock), ``tb/``
(TensorBoard), ``0.monitor.csv`` (every training episode), ``model.zip`` (the final model) and
``final_eval.json``. Ctrl-C saves a checkpoint and exits; ``--resume`` picks it up.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from datetime import datetime
from pathlib import Path

from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor

from agents.callbacks import ActorWarmup, Checkpoints, LandingEval, latest_checkpoint
from agents.demonstrations import library_seeds, load_or_collect
from agents.evaluation import run_policy, summarize
from agents.models import load_model, make_model, pretrain_actor, start_at_zero
from agents.replay import DemoReplayBuffer, add_to_buffer
from agents.residual import load_imitation, prior_digest, residual_demonstrations
from agents.sac import FixedDrops, SACConfig, eval_seeds, make_env, make_training_env


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    defaults = SACConfig()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=None, help=f"env id (default {defaults.env_id})")
    parser.add_argument(
        "--timesteps", type=int, default=None, help=f"total env steps (default {defaults.total_timesteps})"
    )
    parser.add_argument("--seed", type=int, default=None, help=f"random seed (default {defaults.seed})")
    parser.add_argument("--n-envs", type=int, default=None, help=f"parallel envs (default {defaults.n_envs})")
    parser.add_argument(
        "--eval-freq", type=int, default=None, help=f"env steps between evaluations ({defaults.eval_freq})"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=None, help=f"drops per evaluation ({defaults.eval_episodes})"
    )
    parser.add_argument(
        "--demo-drops", type=int, default=None, help=f"expert drops put in the replay buffer ({defaults.demo_drops})"
    )
    parser.add_argument(
        "--demo-library",
        default=None,
        metavar="FILE",
        help="plan library the demonstrations come from (default: the shipped one)",
    )
    parser.add_argument(
        "--demo-solve", action="store_true", help="solve --demo-drops new drops instead of flying library plans"
    )
    parser.add_argument(
        "--residual-of",
        default=None,
        metavar="POLICY",
        help="learn a residual on this imitation policy: 'dagger' (the shipped one, the default), a BC/DAgger "
        ".pt file, or 'none' (SAC flies alone)",
    )
    parser.add_argument(
        "--lead-motors",
        action="store_true",
        help="act in wanted torques, led through the env's motor lag (SACConfig.lead_motors, agents.lead)",
    )
    parser.add_argument("--config", type=Path, default=None, help="start from this config.json instead of the defaults")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default a fresh one under runs/)")
    parser.add_argument("--resume", type=Path, default=None, metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs to files only)")
    return parser.parse_args(argv)


def build_config(args: argparse.Namespace) -> SACConfig:
    overrides = {
        "env_id": args.env,
        "total_timesteps": args.timesteps,
        "seed": args.seed,
        "n_envs": args.n_envs,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "demo_drops": args.demo_drops,
        "demo_library": args.demo_library,
        "demo_solve": args.demo_solve or None,
        "residual_of": args.residual_of,
        "lead_motors": args.lead_motors or None,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.residual_of == "none":
        overrides["residual_of"] = None
    if args.resume is None:
        base = SACConfig().to_dict() if args.config is None else SACConfig.read(args.config).to_dict()
        return SACConfig.from_dict({**base, **overrides})
    fixed = {k: v for k, v in overrides.items() if k != "total_timesteps"}
    if args.config is not None:
        fixed["config"] = args.config
    if fixed:
        raise ValueError(
            f"--resume continues the run's own configuration; only --timesteps may change, got {sorted(fixed)}"
        )
    return SACConfig.from_dict({**SACConfig.load(args.resume).to_dict(), **overrides})


def make_eval_env(config: SACConfig) -> FixedDrops:
    return FixedDrops(make_env(config), eval_seeds(config))


def train(config: SACConfig, run_dir: Path, resume: bool, progress: bool = True) -> int:
    run_dir.mkdir(parents=True, exist_ok=True)
    config.save(run_dir)
    start_steps, demo_seconds = 0, 0.0
    if resume:
        checkpoint, buffer, start_steps = latest_checkpoint(run_dir)
    # A resumed run draws fresh drops rather than replaying the first ones.
    env = make_vec_env(
        lambda: make_training_env(config),
        n_envs=config.n_envs,
        seed=config.seed + start_steps,
        monitor_dir=str(run_dir),
        monitor_kwargs={"info_keywords": ("is_success",)},
    )
    if resume:
        model = load_model(config, checkpoint, env=env, tensorboard_log=str(run_dir / "tb"))
        if buffer is not None:
            model.load_replay_buffer(buffer)
        print(f"resuming {run_dir} at step {model.num_timesteps} (replay buffer: {buffer or 'none, starts empty'})")
    else:
        symmetric = config.demo_drops > 0 and config.demo_fraction > 0
        buffer_args = (
            {"replay_buffer_class": DemoReplayBuffer, "replay_buffer_kwargs": {"demo_fraction": config.demo_fraction}}
            if symmetric
            else {}
        )
        model = make_model(config, env, tensorboard_log=str(run_dir / "tb"), **buffer_args)
        if config.residual_of is not None and config.residual_log_std is not None:
            start_at_zero(model, config.residual_log_std)
        if config.demo_drops:
            try:
                demos = load_or_collect(config, run_dir, progress)
            except (ValueError, OSError) as err:
                print(f"train.py: error: {err}", file=sys.stderr)
                return 2
            demo_seconds = float(demos.get("seconds", 0.0))
            if config.residual_of is not None:
                base = load_imitation(config.residual_of, config.residual_of_sha256)
                demos = residual_demonstrations(demos, base, config.residual_scale, config.residual_cost)
            buffer = model.replay_buffer
            added = buffer.set_demonstrations(demos) if symmetric else add_to_buffer(buffer, demos)
            landings = int(demos["success"].sum())
            print(f"replay buffer seeded with {added} expert transitions ({landings} successful landings)")
            if config.bc_epochs:
                started = time.time()
                losses = pretrain_actor(model, demos, config.bc_epochs)
                demo_seconds += time.time() - started
                print(f"actor cloned from the demonstrations: {config.bc_epochs} epochs, loss {losses[-1]:.4f}")
    remaining = config.total_timesteps - model.num_timesteps
    if remaining <= 0:
        print(
            f"{run_dir} already has {model.num_timesteps} of {config.total_timesteps} steps; raise --timesteps to go on"
        )
        return 0

    per_env = max(1, config.n_envs)
    checkpoints = Checkpoints(save_freq=max(1, config.checkpoint_freq // per_env), save_path=run_dir / "checkpoints")
    drops = make_eval_env(config)
    evaluation = LandingEval(
        Monitor(drops),
        drops=drops,
        best_path=run_dir / "eval" / "best_model.zip",
        n_eval_episodes=config.eval_episodes,
        eval_freq=max(1, config.eval_freq // per_env),
        log_path=run_dir / "eval",
        wall_offset=demo_seconds,
    )
    evaluation.restore(run_dir / "eval")
    checkpoints.init_callback(model)
    callbacks = [checkpoints, evaluation]
    if config.residual_of is not None and config.actor_warmup:
        callbacks.append(ActorWarmup(until=config.learning_starts + config.actor_warmup))
    started = time.time()
    try:
        model.learn(
            remaining,
            callback=CallbackList(callbacks),
            progress_bar=progress,
            reset_num_timesteps=not resume,
            tb_log_name="sac",
        )
    except KeyboardInterrupt:
        path = checkpoints.save_now()
        print(f"\ninterrupted at step {model.num_timesteps}: saved {path} and its replay buffer")
        print(f"continue with: python train.py --resume {run_dir}")
        return 130
    model.save(run_dir / "model.zip")
    checkpoints.save_now()
    minutes = (time.time() - started) / 60

    report = final_evaluation(model, config)
    report["train_minutes_this_session"] = minutes
    report["timesteps"] = model.num_timesteps
    (run_dir / "final_eval.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"\ntrained {model.num_timesteps} steps in {minutes:.1f} min (this session)")
    print(f"  model:         {run_dir / 'model.zip'}")
    print(f"  configuration: {run_dir / 'config.json'}")
    print(f"  checkpoints:   {run_dir / 'checkpoints'}")
    print(f"  evaluations:   {run_dir / 'eval'} (best_model.zip, evaluations.npz)")
    print(f"  TensorBoard:   tensorboard --logdir {run_dir / 'tb'}")
    lo, hi = report["success_ci95"]
    print(
        f"final evaluation on {report['episodes']} fixed drops of {config.env_id}: "
        f"success {report['success_rate']:.1%} (95% CI {lo:.1%}-{hi:.1%})"
    )
    return 0


def final_evaluation(model, config: SACConfig) -> dict:
    """The final model on the evaluation drops, in the run's own env."""
    return summarize(run_policy(make_env(config), model, eval_seeds(config), name="sac", progress=False))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        config = build_config(args)
        if args.resume is not None:
            run_dir = args.resume
            latest_checkpoint(run_dir)
        else:
            stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
            run_dir = args.out or Path("runs") / f"sac_{config.env_id}_seed{config.seed}_{stamp}"
            if (run_dir / "checkpoints").exists():
                raise ValueError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
            if config.demo_drops and not config.demo_solve:
                library_seeds(config)  # a missing or mismatched library: refused before the run folder exists
        if config.residual_of is not None:
            # Likewise a missing imitation policy, or (resumed) one that changed under the run.
            load_imitation(config.residual_of, config.residual_of_sha256)
            if config.residual_of_sha256 is None:  # the run records the prior it starts from
                config = dataclasses.replace(config, residual_of_sha256=prior_digest(config.residual_of))
    except (ValueError, FileNotFoundError, json.JSONDecodeError) as err:
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    try:
        return train(config, run_dir, resume=args.resume is not None, progress=not args.no_progress)
    except KeyboardInterrupt:  # before learning started (collecting demonstrations): nothing to save yet
        print(f"\ninterrupted before the first training step; run the same command again to start {run_dir}")
        return 130


if __name__ == "__main__":
    sys.exit(main())
