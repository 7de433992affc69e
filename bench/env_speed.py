"""Env steps per second against raw MuJoCo stepping of the same model, states and substeps.

Both loops run in this process on the same drops and actions: the env loop (``reset`` + ``step``
with random actions) records each episode's initial state and action sequence; the raw loop sets the
same initial states and calls ``mujoco.mj_step(model, data, nstep=frame_skip)`` with the same
controls, as many times as the env stepped. The ratio is insensitive to the machine's speed.

    python bench/env_speed.py [--steps 20000] [--repeats 3]

Last line: ``env_speed_ratio: X`` (env steps/s divided by raw steps/s; median of the repeats,
each repeat timing both loops back to back, after one warm-up repeat).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from twinbody_gym.ids import ENV_ID


def env_loop(env: gym.Env, actions: np.ndarray, seed: int) -> tuple[float, list[tuple[np.ndarray, np.ndarray, int]]]:
    """Seconds for ``len(actions)`` env steps, and (qpos, qvel, n_steps) of every episode."""
    base = env.unwrapped
    episodes = []
    start = time.perf_counter()
    env.reset(seed=seed)
    qpos, qvel, n = base.data.qpos.copy(), base.data.qvel.copy(), 0
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        n += 1
        if terminated or truncated:
            episodes.append((qpos, qvel, n))
            env.reset()
            qpos, qvel, n = base.data.qpos.copy(), base.data.qvel.copy(), 0
    elapsed = time.perf_counter() - start
    episodes.append((qpos, qvel, n))
    return elapsed, episodes


def raw_loop(model: mujoco.MjModel, episodes: list, actions: np.ndarray, tau_max: float, frame_skip: int) -> float:
    """Seconds for raw ``mj_step`` over the same episodes and controls."""
    data = mujoco.MjData(model)
    controls = np.clip(actions, -1.0, 1.0) * tau_max
    k = 0
    start = time.perf_counter()
    for qpos, qvel, n in episodes:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        for _ in range(n):
            data.ctrl[:] = controls[k]
            mujoco.mj_step(model, data, nstep=frame_skip)
            k += 1
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    env = gym.make(ENV_ID)
    base = env.unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(args.steps, 2)).astype(np.float32)
    ratios = []
    env_loop(env, actions[:2000], seed=10_000)  # warm-up: imports, caches, CPU frequency
    for r in range(args.repeats):
        t_env, episodes = env_loop(env, actions, seed=r)
        # The raw loop runs with the model as the env flies it (collision detection off in flight).
        t_raw = raw_loop(base.model, episodes, actions, base.params.tau_max, base.frame_skip)
        ratios.append(t_raw / t_env)
        print(
            f"repeat {r}: env {args.steps / t_env:,.0f} steps/s, raw MuJoCo {args.steps / t_raw:,.0f} steps/s "
            f"({base.frame_skip} substeps each, {len(episodes)} episodes), ratio {t_raw / t_env:.3f}"
        )
    print(f"env_speed_ratio: {float(np.median(ratios)):.3f}")


if __name__ == "__main__":
    main()
