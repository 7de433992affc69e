"""The seeds' spread of DAgger's default recipe: the same run with other seeds, judged on unseen drops.

For each seed, a DAgger run (``agents.dagger``, default configuration but the seed) on all the
shipped library's solved drops (since 0.11.0 their plans re-solved with the labels' clearance
margin, each run's ``library.npz``), in ``<--runs>/seed<S>`` (resumed if it is there, skipped if
finished); its best round (chosen on the validation drops, seeds 1,000,000+) and its round 0
(plain cloning) then fly the report's drops (seeds 0..199, ``evaluate.py``'s), which no run trained
on or was selected on. The expert's landings on the same drops come from an ``evaluate.py --json``
report (default ``docs/report/report.json``).

    python bench/dagger_seeds.py --seeds 0,1,2 --runs runs/margin_seeds --json bench/results/dagger_seeds.json
    python bench/dagger_seeds.py --no-clearance --runs runs/dagger_seeds_e40 --json ...  # 0.8.0-0.10.0's recipe
    python bench/dagger_seeds.py --env TwinBody-Goal-v0 --runs runs/goal_dagger_seeds --json bench/results/goal_dagger_seeds.json
    python bench/dagger_seeds.py --action-noise 0.1 --rounds 2 --beta-decay 1 --runs runs/dart2 --json ...  # two noisy flights a drop
    python bench/dagger_seeds.py --action-noise 0.1 --rounds 2 --beta-decay 1 --vertex-heights --runs runs/vh --json ...

On ``TwinBody-Goal-v0`` the runs train on the goal library, the expert's landings come from
``docs/report/goal_report.json``, and each seed's policy also flies Table I's two drops
(``TwinBody-Case1-v0``, ``TwinBody-Case2-v0``) and is summarised by goal kind.

With ``--with-members``, the seeds' best also fly as one ensemble with earlier DAgger policies
(``.pt`` files; an ensemble's file gives its members), recorded as ``ensemble_with_earlier`` beside
the seeds' own ``ensemble`` (0.19.0's goal DAgger: 0.18.0's shipped ensemble and three new seeds):

    python bench/dagger_seeds.py --env TwinBody-Goal-v0 --runs runs/goal_1339 --as-is \\
        --with-members OLD_ENSEMBLE.pt --json bench/results/goal_dagger_seeds_1339.json

The last line is the mean over the seeds of DAgger's landings over the expert's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import evaluate
from agents.dagger import BEST_FILE, DAggerConfig, DAggerPolicy, DAggerRun, add_input_arguments
from agents.ensemble import from_sources
from agents.evaluation import run_policy
from agents.registry import POLICIES, for_observation
from twinbody_gym.goals import GOAL_KINDS
from twinbody_gym.ids import CASE_ENV_IDS, ENV_ID, GOAL_ENV_ID
from twinbody_gym.wrappers import make_flat

ROOT = Path(__file__).resolve().parents[1]


def goal_figures(policy, flown: list) -> dict:
    """A goal-env policy's landings by goal kind on its report drops ``flown``, and Table I's two drops."""
    by_kind = {
        k: f"{sum(r.success for r in flown if r.goal_kind == k)}/{sum(r.goal_kind == k for r in flown)}"
        for k in GOAL_KINDS
    }
    cases = {}
    for case, case_id in CASE_ENV_IDS.items():
        case_env = gym.make(case_id)
        landing = run_policy(case_env, for_observation(policy, POLICIES["dagger"], case_env), [0], case_id,
                             progress=False)[0]  # fmt: skip
        cases[f"case{case}"] = {"success": landing.success, "orientation_error_deg": landing.orientation_error_deg}
    return {"by_goal_kind": by_kind, "cases": cases}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2", help="run seeds, comma-separated")
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "dagger_seeds", help="folder of the runs")
    parser.add_argument("--episodes", type=int, default=evaluate.DEFAULT_EPISODES, help="report drops flown")
    parser.add_argument("--env", default=ENV_ID, help=f"env id ({ENV_ID} or {GOAL_ENV_ID})")
    parser.add_argument("--expert-report", type=Path, default=None, help="default: docs/report/ report of the env")
    parser.add_argument("--epochs", type=int, default=DAggerConfig().epochs, help="the recipe's passes of round 0")
    parser.add_argument("--no-clearance", action="store_true", help="labels on the library's own plans (0.10.0)")
    parser.add_argument("--library", default="default", help="plan library of the training drops (default: shipped)")
    parser.add_argument(
        "--action-noise", type=float, default=DAggerConfig().action_noise, help="DART's noise on the flown actions"
    )
    parser.add_argument("--rounds", type=int, default=DAggerConfig().rounds, help="the recipe's rounds, cloning included")
    parser.add_argument(
        "--beta-decay", type=float, default=DAggerConfig().beta_decay,
        help="the recipe's β_i = BETA_DECAY**i (1: the expert flies every round, DART's repeated noisy flights)",
    )  # fmt: skip
    add_input_arguments(parser)
    parser.add_argument("--workers", type=int, default=None, help="rollout processes of a run that trains")
    parser.add_argument(
        "--as-is", action="store_true",
        help="fly each run's finished rounds as they are (its best so far), without training the rest",
    )  # fmt: skip
    parser.add_argument(
        "--with-members", type=Path, nargs="+", default=[],
        help="earlier DAgger .pt files (an ensemble's: its members): also fly them and the seeds' best as one",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.expert_report is None:
        args.expert_report = ROOT / "docs" / "report" / ("goal_report.json" if args.env == GOAL_ENV_ID else "report.json")
    drops = list(range(args.episodes))
    report = json.loads(args.expert_report.read_text())["drops"]
    expert = {d["seed"]: d["success"] for d in report if d["policy"] == "expert" and d["seed"] in set(drops)}
    if len(expert) != len(drops):
        raise SystemExit(f"{args.expert_report} lacks expert records of some of the {len(drops)} report drops")
    env = make_flat(args.env)
    runs = []
    for seed in (int(s) for s in args.seeds.split(",")):
        margin = {"clearance": None} if args.no_clearance else {}
        config = DAggerConfig(
            env_id=args.env, library=args.library, seed=seed, epochs=args.epochs, workers=args.workers,
            action_noise=args.action_noise, rounds=args.rounds, beta_decay=args.beta_decay,
            vertex_heights=args.vertex_heights, tilt=args.tilt, **margin,
        )  # fmt: skip
        run = DAggerRun(config, args.runs / f"seed{seed}", progress=False)
        if not args.as_is:
            run.run()
        elif run.done() == 0:
            raise SystemExit(f"{run.dir} has no finished round to fly")
        policy = DAggerPolicy.load(run.dir / BEST_FILE)
        best = run_policy(env, policy, drops, f"seed {seed}", progress=False)
        cloned = run_policy(env, DAggerPolicy.load(run.model_file(0)), drops, f"cloning {seed}", progress=False)
        landed = [r.seed for r in best if r.success]
        extra = goal_figures(policy, best) if args.env == GOAL_ENV_ID else {}
        runs.append(
            {
                "seed": seed,
                "drops": len(run.seeds),
                "best_round": run.best_round(),
                "rounds_done": run.done(),
                "validation_success": [r["validation_success"] for r in run.log],
                "report_success": len(landed) / len(drops),
                "report_landed": len(landed),
                "cloning_report_success": float(np.mean([r.success for r in cloned])),
                "landed_not_by_expert": sum(not expert[s] for s in landed),
                "train_seconds": sum(r["seconds"] for r in run.log),
                **extra,
            }
        )
        r = runs[-1]
        print(
            f"seed {seed}: best round {r['best_round']} (validation {max(r['validation_success']):.2f}); report drops "
            f"landed {r['report_landed']}/{len(drops)}, cloning {r['cloning_report_success']:.1%}; "
            f"{r['train_seconds'] / 60:.1f} min{'; Table I ' + str(r['cases']) if 'cases' in r else ''}",
            flush=True,
        )
    success = np.array([r["report_success"] for r in runs])
    expert_landed = int(sum(expert.values()))

    def fly_ensemble(policy, name: str) -> dict:
        """An ensemble (agents.ensemble) on the report and validation drops."""
        flown = run_policy(env, policy, drops, name, progress=False)
        validated = run_policy(env, policy, run.validation_seeds(), f"{name} validation", progress=False)
        record = {
            "members": [r["seed"] for r in runs],
            "validation_success": float(np.mean([r.success for r in validated])),
            "report_success": float(np.mean([r.success for r in flown])),
            "report_landed": sum(r.success for r in flown),
            "landed_not_by_expert": sum(r.success and not expert[r.seed] for r in flown),
            **(goal_figures(policy, flown) if args.env == GOAL_ENV_ID else {}),
        }
        print(f"{name}: validation {record['validation_success']:.0%}, report drops "
              f"landed {record['report_landed']}/{len(drops)}", flush=True)  # fmt: skip
        return record

    seeds_best = [args.runs / f"seed{r['seed']}" for r in runs]
    ensemble = fly_ensemble(from_sources(seeds_best), f"ensemble of the {len(runs)} seeds") if len(runs) > 1 else None
    with_earlier = None
    if args.with_members:
        combined = from_sources([*args.with_members, *seeds_best])
        with_earlier = fly_ensemble(combined, "ensemble with the earlier members")
        n_earlier = len(combined.members) - len(seeds_best)  # the earlier members come first
        with_earlier["earlier"] = [
            {
                "file": name,
                "seed": m.meta["dagger"]["config"]["seed"],
                "drops": m.meta["drops"],
                "validation_success": m.meta["dagger"]["validation_success"],
            }
            for name, m in zip(combined.meta["sources"][:n_earlier], combined.members[:n_earlier], strict=True)
        ]
    summary = {
        "env": args.env,
        "epochs": args.epochs,
        "clearance": config.clearance,
        "action_noise": config.action_noise,
        "rounds": config.rounds,
        "beta_decay": config.beta_decay,
        "vertex_heights": config.vertex_heights,
        "tilt": config.tilt,
        "library": args.library,
        "episodes": len(drops),
        "expert_landed": expert_landed,
        "report_success_mean": float(success.mean()),
        "report_success_std": float(success.std(ddof=1)) if len(runs) > 1 else None,
        "report_success_min": float(success.min()),
        "report_success_max": float(success.max()),
        "runs": runs,
        "ensemble": ensemble,
        "ensemble_with_earlier": with_earlier,
    }
    print(
        f"DAgger on {len(drops)} report drops over {len(runs)} seeds: {success.mean():.1%} mean "
        f"(min {success.min():.1%}, max {success.max():.1%}); the expert lands {expert_landed}"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"dagger_to_expert_landings_mean: {success.mean() * len(drops) / max(expert_landed, 1):.3f}")


if __name__ == "__main__":
    main()
