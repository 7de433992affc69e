"""Re-plan wall time in flight: the re-planning expert's model compiled (0.16.0) against interpreted.

A re-plan (:mod:`twinbody_gym.replanning`) is an NLP (IPOPT) and, around it, work in the expert's
own analytic model: the open-loop rollouts of the new plan and of the current one from the observed
state (the acceptance test) and the TVLQR gains along the new plan (its step Jacobians). With
``jit`` that model is now compiled to machine code like the NLP's dynamics
(:meth:`twinbody_gym.dynamics.TwinBodyDynamics.compiled`). Both arms fly the same ``--drops``
drops with every perturbation at ``TwinBody-Robust-v0``'s level, each drop by one arm then the
other, on the same solvers; their re-plans are bounded by IPOPT iterations, not by time, so that
both make the same re-plans and only their wall time differs (checked).

    python bench/replan_speed.py [--drops 8] [--iterations 30]

Last line: ``replan_time_speedup: X``, the interpreted arm's median re-plan time over the compiled
arm's (same re-plans, same run).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.ids import ENV_ID
from twinbody_gym.perturbations import ROBUST
from twinbody_gym.replanning import ReplanningExpert
from twinbody_gym.rollout import episode
from twinbody_gym.seeds import ROBUSTNESS_SEED

#: The drops (``reset(seed=SEED + i)``), those of ``bench/robustness.py``.
SEED = ROBUSTNESS_SEED


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=8, help="drops each arm flies")
    parser.add_argument("--iterations", type=int, default=30, help="IPOPT iterations a re-plan may spend")
    args = parser.parse_args(argv)
    if args.drops < 1 or args.iterations < 1:
        parser.error(f"--drops and --iterations must be >= 1, got {args.drops} and {args.iterations}")
    env = gym.make(ENV_ID, perturbations=ROBUST)
    bounds = {"first_plan_budget": None, "replan_budget": 1e3, "replan_iterations": args.iterations, "jit": True}
    compiled = ReplanningExpert.for_env(env, **bounds)
    start = time.perf_counter()
    compiled.compile()
    print(f"compiled the solvers and the model in {time.perf_counter() - start:.0f} s")
    interpreted = ReplanningExpert.for_env(env, ocp=compiled.ocp, replanner=compiled.replanner, **bounds)
    interpreted.model = TwinBodyDynamics(interpreted.params, rk4_substeps=compiled.model.rk4_substeps)
    arms = {"interpreted model (0.15.0)": interpreted, "compiled model": compiled}
    # A warm-up drop: the re-plans' NLPs of each horizon length are built at their first use.
    for expert in arms.values():
        episode(env, expert, seed=SEED)
        expert.replans.clear()
    landed = dict.fromkeys(arms, 0)
    for i in range(1, args.drops + 1):
        for name, expert in arms.items():
            landed[name] += bool(episode(env, expert, seed=SEED + i)[-1].info["is_success"])
    made = [[(r.iterations, r.accepted) for r in expert.replans] for expert in arms.values()]
    if made[0] != made[1]:
        print("error: the arms made different re-plans")
        return 1
    print(f"{args.drops} drops at TwinBody-Robust-v0's level, {len(made[0])} re-plans each "
          f"({np.mean([accepted for _, accepted in made[0]]):.0%} accepted), at most {args.iterations} IPOPT iterations")  # fmt: skip
    medians = {}
    for name, expert in arms.items():
        s = expert.replan_summary()
        medians[name] = s["seconds_median"]
        print(f"  {name:<28} re-plan {1e3 * s['seconds_median']:6.1f} ms median, {1e3 * s['seconds_p95']:6.1f} ms p95;"
              f" landed {landed[name]}/{args.drops}")  # fmt: skip
    baseline, new = medians.values()
    print(f"replan_time_speedup: {baseline / new:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
