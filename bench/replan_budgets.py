"""How many IPOPT iterations the re-planning expert's time budgets buy on this machine.

``evaluate.py``'s ``expert_replan`` bounds its plan at release by
:data:`~agents.warm_start.GUIDED_TIME_BUDGET` seconds and each re-plan's NLP by
:data:`~twinbody_gym.replanning.REPLAN_BUDGET`: its flights then depend on the machine's speed and
on what else runs beside it. ``expert_replan_reproducible`` bounds them by IPOPT iterations instead
(:data:`~agents.warm_start.GUIDED_ITERATION_BUDGET`,
:data:`~twinbody_gym.replanning.REPLAN_ITERATIONS`). This bench flies the time-budgeted expert on
``--drops`` drops of ``TwinBody-Robust-v0`` and counts the iterations at which its budgets stopped
IPOPT: the iteration budgets that stand for the time budgets here (the shipped ones were set so,
``docs/results.md``, 0.28.0). Run it alone: the counts are as fast as the machine is then.

    python bench/replan_budgets.py [--drops 30] [--seed 3006600] [--json F]

The drops (from ``ROBUSTNESS_SEED + 6,600``) are none that a policy or an earlier choice used.

Last line: ``replan_iterations_within_budget: K``, the median IPOPT iterations of the re-plans that
their time budget stopped.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from agents.registry import POLICIES
from agents.warm_start import GUIDED_ITERATION_BUDGET, GUIDED_TIME_BUDGET
from twinbody_gym.ids import ROBUST_ENV_ID
from twinbody_gym.replanning import REPLAN_BUDGET, REPLAN_ITERATIONS
from twinbody_gym.rollout import episode
from twinbody_gym.seeds import ROBUSTNESS_SEED

#: The first drop: past every robustness drop used before 0.28.0.
SEED = ROBUSTNESS_SEED + 6_600
#: IPOPT's status where a time budget stopped it.
STOPPED = "User_Requested_Stop"


def _stats(values: list[float]) -> dict[str, float | int | None]:
    a = np.asarray(values, dtype=float)
    if not len(a):
        return {"n": 0, "median": None, "p95": None}
    return {"n": len(a), "median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


def measure(drops: int, seed: int) -> dict:
    env = gym.make(ROBUST_ENV_ID)
    expert = POLICIES["expert_replan"].load(env, None, drops)  # compiled before the clock runs
    first_cut, first_all, first_seconds, replans = [], [], [], []
    for i in range(drops):
        start = len(expert.replans)
        steps = episode(env, expert, seed + i)
        plan = expert.plans[0].solution if expert.plans else None
        if plan is not None and plan.attempts:  # a plan stored in the library spends none
            first_all.append(plan.iterations)
            first_seconds.append(plan.solve_time)
            if any(a[3] == STOPPED for a in plan.attempts):
                first_cut.append(plan.iterations)
        replans += expert.replans[start:]
        print(f"drop {seed + i}: landed {steps[-1].info['is_success']}, first plan {plan.iterations if plan else 0} it")
    cut = [r.iterations for r in replans if r.message == STOPPED]
    return {
        "env": ROBUST_ENV_ID,
        "seed": seed,
        "drops": drops,
        "first_plan_budget_s": GUIDED_TIME_BUDGET,
        "replan_budget_s": REPLAN_BUDGET,
        "first_plan_iterations_when_stopped": _stats(first_cut),
        "first_plan_iterations": _stats(first_all),
        "first_plan_iterations_per_second": float(sum(first_all) / sum(first_seconds)) if first_seconds else None,
        "replan_iterations_when_stopped": _stats(cut),
        "replan_iterations": _stats([r.iterations for r in replans]),
        "replan_seconds": _stats([r.seconds for r in replans]),
        "shipped": {"first_plan_iterations": GUIDED_ITERATION_BUDGET, "replan_iterations": REPLAN_ITERATIONS},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=30, help="drops to fly (default 30)")
    parser.add_argument("--seed", type=int, default=SEED, help=f"the first drop's seed (default {SEED})")
    parser.add_argument("--json", type=Path, help="write the counts here")
    args = parser.parse_args(argv)
    if args.drops < 1:
        parser.error(f"--drops must be >= 1, got {args.drops}")
    out = measure(args.drops, args.seed)
    first, replan = out["first_plan_iterations_when_stopped"], out["replan_iterations_when_stopped"]
    print(
        f"first plans stopped by their {GUIDED_TIME_BUDGET} s: {first['n']} of {args.drops}, median {first['median']} "
        f"iterations; {out['first_plan_iterations_per_second']} iterations a second over all first plans"
    )
    print(f"re-plans stopped by their {REPLAN_BUDGET * 1e3:.0f} ms: {replan['n']} of {out['replan_iterations']['n']}")
    print(f"shipped iteration budgets: {GUIDED_ITERATION_BUDGET} (first plan), {REPLAN_ITERATIONS} (re-plan)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(f"replan_iterations_within_budget: {replan['median']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
