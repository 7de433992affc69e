"""Where SAC's training wall clock goes, and training steps/s of the 0.3.0 set-up against today's.

For each set-up, in this one process and on the same demonstrations (the solved drops among the
shipped library's first ``--demo-drops``), after ``--warmup`` steps of ``learn``:

* ``learn``: env steps per second of ``model.learn`` with the set-up's updates per step, and the
  gradient updates per second that makes;
* the parts of one step, each timed alone over ``--repeats`` calls: the policy's action
  (``predict``), the training env's step, a replay batch (``sample``), one gradient update
  (``train(1)``);
* ``evaluation``: seconds of one periodic evaluation (``--eval-episodes`` drops, deterministic).

Set-ups: ``0.3.0`` (256-256 networks, torch's default threads: all cores, one update per step),
then one change after another up to today's default (``SACConfig()``: 128-128, one thread,
LayerNorm critics, two updates per step). Leave the other cores idle during the measurement.

    python bench/sac_speed.py [--steps 2000] [--json bench/results/sac_speed.json]

Last line: ``sac_updates_per_s_ratio: X`` (the default's gradient updates per second over 0.3.0's,
same run); the line before gives the same ratio in env steps per second.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.demonstrations import collect
from agents.models import make_model
from agents.replay import DemoReplayBuffer
from agents.sac import FixedDrops, SACConfig, eval_seeds, make_training_env
from twinbody_gym.rollout import episode


def setups() -> dict[str, SACConfig]:
    default = SACConfig()
    cores = th.get_num_threads()
    old = dataclasses.replace(
        default, net_arch=[256, 256], torch_threads=cores, critic_layer_norm=False, gradient_steps=1
    )
    plain_128 = dataclasses.replace(old, torch_threads=1, net_arch=[128, 128])
    return {
        f"0.3.0: 256-256, {cores} threads, 1 update/step": old,
        "256-256, 1 thread": dataclasses.replace(old, torch_threads=1),
        "128-128, 1 thread": plain_128,
        "128-128, 1 thread, LayerNorm critics": dataclasses.replace(plain_128, critic_layer_norm=True),
        "default: + 2 updates/step": default,
    }


def time_calls(fn, repeats: int) -> float:
    """Median seconds of one call, over ``repeats`` calls in groups of 10."""
    groups = []
    for _ in range(max(1, repeats // 10)):
        start = time.perf_counter()
        for _ in range(10):
            fn()
        groups.append((time.perf_counter() - start) / 10)
    return float(np.median(groups))


def measure(config: SACConfig, demos: dict, steps: int, warmup: int, repeats: int, eval_episodes: int) -> dict:
    env = make_training_env(config)
    model = make_model(
        dataclasses.replace(config, learning_starts=0),
        env,
        replay_buffer_class=DemoReplayBuffer,
        replay_buffer_kwargs={"demo_fraction": config.demo_fraction},
    )
    model.replay_buffer.set_demonstrations(demos)
    model.learn(warmup)  # the first steps fill the online half of the buffer and warm torch up
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    learn_rate = steps / (time.perf_counter() - start)

    obs, _ = env.reset(seed=0)

    def env_step() -> None:
        nonlocal obs
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()

    parts = {
        "predict": time_calls(lambda: model.predict(obs, deterministic=False), repeats),
        "env_step": time_calls(env_step, repeats),
        "sample": time_calls(lambda: model.replay_buffer.sample(config.batch_size, model.get_vec_normalize_env()), repeats),
        "train": time_calls(lambda: model.train(1, config.batch_size), repeats),
    }
    drops = FixedDrops(make_training_env(config), eval_seeds(config)[:eval_episodes])
    start = time.perf_counter()
    for _ in range(eval_episodes):
        episode(drops, model)
    evaluation = time.perf_counter() - start
    return {
        "learn_steps_per_s": learn_rate,
        "updates_per_s": learn_rate * config.gradient_steps / config.train_freq,
        "part_ms": {k: 1e3 * v for k, v in parts.items()},
        "evaluation_s": evaluation,
        "config": {k: getattr(config, k) for k in ("net_arch", "torch_threads", "batch_size", "gradient_steps")},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="timed learn steps per set-up")
    parser.add_argument("--warmup", type=int, default=500, help="learn steps before timing")
    parser.add_argument("--repeats", type=int, default=200, help="calls per timed part")
    parser.add_argument("--demo-drops", type=int, default=300, help="library drops whose flights fill the buffer")
    parser.add_argument("--eval-episodes", type=int, default=SACConfig().eval_episodes)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    demos = collect(dataclasses.replace(SACConfig(), demo_drops=args.demo_drops), progress=False, workers=1)
    results = {}
    for name, config in setups().items():
        results[name] = r = measure(config, demos, args.steps, args.warmup, args.repeats, args.eval_episodes)
        parts = ", ".join(f"{k} {v:.2f} ms" for k, v in r["part_ms"].items())
        rates = f"{r['learn_steps_per_s']:6.1f} env steps/s, {r['updates_per_s']:6.1f} updates/s"
        print(f"{name:40s} {rates} | {parts} | evaluation {r['evaluation_s']:.1f} s")
    first, last = results[next(iter(results))], results[list(results)[-1]]
    steps_ratio = last["learn_steps_per_s"] / first["learn_steps_per_s"]
    ratio = last["updates_per_s"] / first["updates_per_s"]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {"setups": results, "updates_ratio": ratio, "env_steps_ratio": steps_ratio, "args": vars(args)}
        args.json.write_text(json.dumps(payload, indent=2, default=str))
    print(f"default / 0.3.0 in env steps per second: {steps_ratio:.3f}")
    print(f"sac_updates_per_s_ratio: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
