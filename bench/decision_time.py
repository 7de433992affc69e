"""Learned decision time: one observation in, one action out, as a controller on the phone would ask.

Each shipped learned policy's ``predict`` (deterministic, one observation, one torch thread) on
observations of real flights (the DAgger policy flown on ``--drops`` drops of the validation seeds),
timed in ``--repeats`` interleaved rounds after a warm-up round; a round's figure is its mean time
per decision, the reported figure the median over rounds. The baseline is the shipped SAC's
decision as 0.15.0 made it, in the same rounds: stable-baselines3's ``model.predict`` for the
residual plus the prior's own ``predict`` (two conversions of the observation, two no-grad blocks,
the squashed Gaussian built to take its mode); :class:`agents.residual.ResidualPolicy` makes the
same action in one pass.

    python bench/decision_time.py [--drops 20] [--repeats 7]

Last line: ``residual_decision_speedup: X`` (the baseline's time over the shipped SAC's, median).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th

import twinbody_gym  # noqa: F401  (registers the envs)
from agents.registry import POLICIES
from agents.residual import flown_action
from twinbody_gym.ids import ENV_ID
from twinbody_gym.rollout import episode
from twinbody_gym.seeds import VALIDATION_SEED


def per_decision(decide: Callable[[np.ndarray], object], observations: list[np.ndarray]) -> float:
    """Mean seconds of one ``decide(obs)`` over ``observations``."""
    start = time.perf_counter()
    for obs in observations:
        decide(obs)
    return (time.perf_counter() - start) / len(observations)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=20, help="flights whose observations are timed")
    parser.add_argument("--repeats", type=int, default=7, help="timed rounds (after one warm-up round)")
    args = parser.parse_args(argv)
    if args.drops < 1 or args.repeats < 1:
        parser.error(f"--drops and --repeats must be >= 1, got {args.drops} and {args.repeats}")
    th.set_num_threads(1)
    env = gym.make(ENV_ID)
    sac, dagger = (POLICIES[name].load(env, None, 1) for name in ("sac", "dagger"))
    observations = [
        step.obs for s in range(args.drops) for step in episode(env, dagger, seed=VALIDATION_SEED + s)
    ]

    def sb3_path(obs: np.ndarray) -> np.ndarray:
        return flown_action(sac.base.predict(obs)[0], sac.residual.predict(obs, deterministic=True)[0], sac.scale)

    candidates: dict[str, Callable[[np.ndarray], object]] = {
        "sac (0.15.0: SB3's predict + the prior's)": sb3_path,
        "sac (shipped, one pass)": lambda o: sac.predict(o, deterministic=True),
        "sac's prior (DAgger ensemble)": lambda o: dagger.predict(o, deterministic=True),
    }
    for obs in observations[:50]:  # the same actions either way
        np.testing.assert_allclose(sac.predict(obs)[0], sb3_path(obs), atol=1e-6)
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for r in range(args.repeats + 1):
        for name, decide in candidates.items():
            seconds = per_decision(decide, observations)
            if r > 0:
                times[name].append(seconds)
    print(f"{len(observations)} observations of {args.drops} flights, {args.repeats} rounds, one torch thread")
    medians = {name: float(np.median(ts)) for name, ts in times.items()}
    for name, seconds in medians.items():
        spread = f"{1e3 * min(times[name]):.3f}-{1e3 * max(times[name]):.3f}"
        print(f"  {name:<44} {1e3 * seconds:6.3f} ms per decision (rounds {spread})")
    baseline, shipped = (medians[name] for name in list(candidates)[:2])
    print(f"residual_decision_speedup: {baseline / shipped:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
