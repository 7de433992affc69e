"""The expert on random drops of TwinBody-v0 (or of another env), one configuration against another, on the same drops.

Arms (each an :class:`~twinbody_gym.expert.ExpertPolicy` configuration):

* ``psi``: the paper's Ψ = 0 as the terminal set of every drop, no library (the problem 0.3.0
  solved; the cascade and the hold after the horizon are today's);
* ``criterion``: the success criterion with margins as the terminal set, no library;
* ``library``: the criterion, warm-started from the env's shipped plan library (the default expert);
* ``budget``: the same with at most 300 IPOPT iterations per plan (``iteration_budget``);
* ``reordered``: ``library`` with the ``relaxed`` stage moved before ``continuation`` and ``loops``;
* ``reordered_budget``: the same with the 300-iteration budget.
* ``guided``: ``library`` whose first plan starts from the shipped DAgger's flight of the drop,
  with the relaxed margins from it before the library (:mod:`agents.warm_start`), within 1.6 s;
* ``guided_unbudgeted``: the same without the time budget;
* ``guided_after_library``: ``guided`` with the relaxed margins from the flight after the library.

Drop ``i`` is ``env.reset(seed=i)``: drops 0-99 are the bench drops, 0-199 the report's
(``--first-seed`` moves them, e.g. to drops the report never flies, to tune on). For each arm
and drop: the plan made at the first step (status, whether it meets the success criterion in the
analytic model, the stage that produced it, IPOPT iterations, wall time of that first decision)
and the landing in MuJoCo (success, first contact), with every NLP the cascade tried; and what an
iteration budget would leave of each unbudgeted arm's landings (:func:`landed_within`: the
landings whose plan came from an NLP that started within it; a drop cut short flies its best soft
plan instead, which may land too, and on the report drops' ``budget`` arm none did).

    python bench/expert_solve.py [--drops 200] [--first-seed 0] [--arms criterion,library,budget] [--workers 2] [--json PATH]
    python bench/expert_solve.py --env TwinBody-Goal-v0 --drops 100 --arms criterion,library
    python bench/expert_solve.py --replay bench/results/expert_solve_reordered.json --budgets 200,300,700

On ``TwinBody-Goal-v0`` each drop has its goal (drawn by the env from the same seed), the library
is the goal library, and the summary also gives each arm by goal kind.

One solve per core (CasADi and IPOPT are single-threaded); each process compiles the dynamics to
C once, before its timed solves. Last lines: ``expert_plan_time_ratio`` (median plan time of the
last arm over the first arm's, same run: by default the budget expert over the expert without a
library) and ``expert_landed_fraction`` (landed in MuJoCo among the last arm's plans that meet the
criterion in the model, bench drops). The 0.3.0 expert is the same problem as the ``psi`` arm
with 0.3.0's cascade; its own bench is in git history (``git show 716da85:bench/expert_solve.py``, the 0.3.0 commit).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root (agents/ is not installed)

import twinbody_gym  # noqa: F401  (registers the envs)
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.goals import GOAL_KINDS
from twinbody_gym.ids import ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.ocp import TerminalSet
from twinbody_gym.parallel import ProcessBackend
from twinbody_gym.rollout import episode
from twinbody_gym.seeds import DEMO_SOLVE_SEED
from twinbody_gym.wrappers import make_flat

REORDERED = ("warm_start", "library", "soft", "relaxed", "continuation", "loops")
GUIDED_AFTER_LIBRARY = ("warm_start", "library", "warm_relaxed", "soft", "continuation", "loops", "relaxed")
ARMS = {
    "psi": {"terminal": TerminalSet.exact(), "library": None},
    "criterion": {"terminal": None, "library": None},
    "library": {"terminal": None, "library": "default"},
    "budget": {"terminal": None, "library": "default", "iteration_budget": 300},
    # The relaxed margins tried before the cascade's later soft starts (continuation, loops).
    "reordered": {"terminal": None, "library": "default", "stages": REORDERED},
    "reordered_budget": {"terminal": None, "library": "default", "stages": REORDERED, "iteration_budget": 300},
    # The expert guided by the shipped DAgger's flight (agents.warm_start), with its time budget, and without it.
    "guided": {"guided": True},
    "guided_unbudgeted": {"guided": True, "time_budget": None},
    "guided_after_library": {"guided": True, "stages": GUIDED_AFTER_LIBRARY},
}
BENCH_DROPS = 100
_EXPERTS: dict[str, ExpertPolicy] = {}


def _expert(arm: str, env: gym.Env) -> ExpertPolicy:
    if arm not in _EXPERTS:
        kwargs = dict(ARMS[arm])
        if kwargs.pop("guided", False):
            from agents.registry import make_expert

            expert = make_expert(env, drops=BENCH_DROPS, guided=True, **kwargs)  # compiled, untimed
        else:
            expert = ExpertPolicy.for_env(env, jit=True, **kwargs)
        seconds = expert.ocp.compile()  # once per process, outside the timed plans
        if seconds:
            print(f"compiling the dynamics and their derivatives (once per process): {seconds:.1f} s", flush=True)
        _EXPERTS[arm] = expert
    return _EXPERTS[arm]


def run(env_id: str, items: list[tuple[str, int]]) -> list[dict]:
    """Fly the drops ``(arm, seed)`` of ``env_id`` in this process."""
    env = make_flat(env_id)
    records = []
    for arm, seed in items:
        expert = _expert(arm, env)
        steps = episode(env, expert, seed)
        tilt = math.degrees(env.unwrapped.target.orientation_error(steps[0].obs[Obs.R_L].reshape(3, 3)))
        plan_time, info = steps[0].decision_time, steps[-1].info
        sol = expert.plans[0].solution
        records.append(
            {
                "arm": arm,
                "seed": seed,
                "height": env.unwrapped.drop.height,
                "initial_error_deg": tilt,
                "status": sol.status,
                "meets_criterion": sol.meets_criterion,
                "stage": sol.stage,
                "plan_time": plan_time,
                "iterations": sol.iterations,
                "nlps": len(sol.attempts),
                "attempts": [list(a[:3]) for a in sol.attempts],  # (stage, soft or hard, IPOPT iterations)
                "residual": sol.residual,
                "model_error_deg": sol.orientation_error_deg,
                "model_clearance_mm": sol.clearance * 1e3,
                "saturated": bool(np.abs(sol.tau).max() > 0.999 * env.unwrapped.params.tau_max),
                "landed": bool(info["is_success"]),
                "orientation_error_deg": info["orientation_error_deg"],
                "max_rate": info["max_rate"],
                "contact": f"{info['contact_body']}:{'/'.join(info['contact_faces'])}",
                "energy": info["torque_energy_total"],
                "goal_kind": info.get("goal_kind"),
            }
        )
    return records


def summarize(records: list[dict], arms: list[str], first_seed: int = 0) -> dict[str, dict]:
    out = {}
    for arm in arms:
        rows = [r for r in records if r["arm"] == arm]
        bench = [r for r in rows if r["seed"] - first_seed < BENCH_DROPS]
        times = np.array([r["plan_time"] for r in rows])
        out[arm] = {
            "bench_drops": len(bench),
            "bench_meet_criterion_in_model": sum(r["meets_criterion"] for r in bench),
            "bench_meet_terminal_set": sum(r["status"] in ("optimal", "feasible") for r in bench),
            "bench_landed": sum(r["landed"] for r in bench),
            "drops": len(rows),
            "landed": sum(r["landed"] for r in rows),
            "landed_fraction": sum(r["landed"] for r in rows) / max(len(rows), 1),
            "R_body_first": sum(r["contact"].startswith("R") for r in rows),
            "plan_time_median_s": float(np.median(times)),
            "plan_time_p95_s": float(np.percentile(times, 95)),
            "landed_among_criterion_plans": sum(r["landed"] for r in bench if r["meets_criterion"])
            / max(sum(r["meets_criterion"] for r in bench), 1),
        }
        kinds = [k for k in GOAL_KINDS if any(r["goal_kind"] == k for r in rows)]
        if kinds:  # a goal env
            out[arm]["by_goal_kind"] = {
                k: {
                    "drops": sum(r["goal_kind"] == k for r in rows),
                    "landed": sum(r["landed"] for r in rows if r["goal_kind"] == k),
                    "plan_time_median_s": float(np.median([r["plan_time"] for r in rows if r["goal_kind"] == k])),
                }
                for k in kinds
            }
    return out


def landed_within(record: dict, budget: int) -> bool:
    """Whether the drop lands with an ``iteration_budget`` of ``budget``, replayed from its recorded
    NLPs: the cascade is the same up to the first NLP that would start with the budget spent (the
    budget is checked before each NLP), so a landing stands if its last NLP started in time (a drop
    cut short flies its best soft plan, not counted here)."""
    started = sum(a[2] for a in record["attempts"][:-1])
    return record["landed"] and started < budget


def print_budgets(records: list[dict], arms: list[str], budgets: list[int]) -> None:
    """Each unbudgeted arm's landings had its plans been cut at each budget (:func:`landed_within`)."""
    print("landed with an iteration budget, replayed from the recorded NLPs:")
    for arm in arms:
        if "iteration_budget" in ARMS[arm]:
            continue
        rows = [r for r in records if r["arm"] == arm]
        cells = ", ".join(f"{b}: {sum(landed_within(r, b) for r in rows)}" for b in budgets)
        print(f"  {arm:10s} {cells} (unbudgeted: {sum(r['landed'] for r in rows)} of {len(rows)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=ENV_ID, help=f"env id (default {ENV_ID})")
    parser.add_argument("--drops", type=int, default=200, help="drops 0..N-1 (the first 100 are the bench drops)")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help=f"seed of the first drop (default 0, the report's drops; {DEMO_SOLVE_SEED}: drops to tune on)",
    )
    parser.add_argument("--arms", default="criterion,library,budget", help=f"comma-separated, of {sorted(ARMS)}")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    parser.add_argument("--json", type=Path, default=None, help="write every drop's record and the summary here")
    parser.add_argument(
        "--budgets", default="200,300,500,700,1000", help="iteration budgets to replay the unbudgeted arms' plans at"
    )
    parser.add_argument(
        "--replay", type=Path, default=None, metavar="JSON", help="no flights: replay the budgets on a --json file's records"
    )
    args = parser.parse_args()
    budgets = [int(b) for b in args.budgets.split(",")]
    if args.replay is not None:
        saved = json.loads(args.replay.read_text())
        print_budgets(saved["records"], list(saved["summary"]), budgets)
        return
    arms = args.arms.split(",")
    unknown = [a for a in arms if a not in ARMS]
    if unknown or args.drops < 1 or args.first_seed < 0:
        parser.error(
            f"unknown arm(s) {unknown} (known: {sorted(ARMS)}), --drops < 1 ({args.drops}) or --first-seed < 0 ({args.first_seed})"
        )
    seeds = range(args.first_seed, args.first_seed + args.drops)
    items = [(arm, seed) for seed in seeds for arm in arms]
    backend = ProcessBackend(args.workers, len(items))
    started = time.time()
    # Chunks of one drop per arm, interleaved: every process meets every arm, and each arm's solves
    # share the cores the same way.
    records = backend.map(functools.partial(run, args.env), items, chunk=len(arms), desc="expert drops", unit="drop")
    summary = summarize(records, arms, args.first_seed)
    print(
        f"{args.drops} drops of {args.env} (seeds {seeds[0]}-{seeds[-1]}), {backend.workers} processes, {time.time() - started:.0f} s"
    )
    header = f"{'arm':10s} {'meet crit.':>10s} {'meet set':>9s} {'landed':>7s} | {'landed':>7s} {'R first':>7s} {'median s':>8s} {'p95 s':>6s}"
    print(f"{'':10s} {'(the first ' + str(BENCH_DROPS) + ' drops)':>28s} | (all {args.drops} drops)")
    print(header)
    for arm, s in summary.items():
        print(
            f"{arm:10s} {s['bench_meet_criterion_in_model']:10d} {s['bench_meet_terminal_set']:9d} {s['bench_landed']:7d} | "
            f"{100 * s['landed_fraction']:6.1f}% {s['R_body_first']:7d} {s['plan_time_median_s']:8.2f} {s['plan_time_p95_s']:6.2f}"
        )
    for arm, s in summary.items():
        for kind, k in s.get("by_goal_kind", {}).items():
            print(f"  {arm:10s} {kind:18s} landed {k['landed']:3d}/{k['drops']:3d}, plan median {k['plan_time_median_s']:.2f} s")
    last = arms[-1]
    print(f"not solved by '{last}' (seed: height m, tilt deg, best residual, NLPs tried, IPOPT iterations, landed):")
    for r in records:
        if r["arm"] == last and r["status"] not in ("optimal", "feasible"):
            print(
                f"  {r['seed']:3d}: h0 {r['height']:.2f}, tilt {r['initial_error_deg']:5.1f}, residual {r['residual']:.3f}, "
                f"{r['nlps']} NLPs, {r['iterations']} iterations, landed {r['landed']}"
            )
    print_budgets(records, arms, budgets)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary, "records": records}, indent=1))
    if len(arms) > 1:
        ratio = summary[last]["plan_time_median_s"] / summary[arms[0]]["plan_time_median_s"]
        print(f"expert_plan_time_ratio: {ratio:.3f}")
    print(f"expert_landed_fraction: {summary[last]['landed_among_criterion_plans']:.3f}")


if __name__ == "__main__":
    main()
