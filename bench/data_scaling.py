"""Data-scaling curve of DAgger: landings on unseen drops against the number of solved training drops.

For each size N, a DAgger run (``agents.dagger``, default configuration) on the first N solved
drops of a plan library, in ``runs/scaling/dagger_<N>`` (resumed if it is there); its best round
(chosen on the validation drops, seeds 1,000,000+) then flies the report's drops (seeds 0..199,
``evaluate.py``'s), which no run trained on or was selected on; so does its round 0 (plain cloning
of the expert's own flights), for comparison. The expert's landings on the same
drops come from an ``evaluate.py --json`` report (default ``docs/report/report.json``) or, with
``--run-expert``, are flown here.

    python bench/data_scaling.py --json bench/results/data_scaling.json --plot docs/data_scaling.png   # 500, 1000, all
    python bench/data_scaling.py --epochs 20 --no-clearance ...   # the recipe of 0.6.0-0.7.0, which made the committed curve
    python bench/data_scaling.py --library runs/library/plans_TwinBody-v0_4000.npz --sizes all --json ... --plot ...
    python bench/data_scaling.py --epochs 20 --no-clearance --json bench/results/data_scaling.json --plot docs/data_scaling.png \
        --spread bench/results/dagger_seeds.json bench/results/dagger_seeds_4000.json   # the margin recipe's seeds beside it

The last line is the learned-to-expert landing ratio at the largest size.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import evaluate
from agents.dagger import BEST_FILE, DAggerConfig, DAggerPolicy, DAggerRun
from agents.evaluation import run_policy
from twinbody_gym.ids import ENV_ID

ROOT = Path(__file__).resolve().parents[1]


def expert_successes(report: Path | None, seeds: list[int]) -> dict[int, bool]:
    if report is None:
        env = gym.make(ENV_ID)
        records = run_policy(env, evaluate.load_policy("expert", env, drops=len(seeds)), seeds, "expert")
        return {r.seed: r.success for r in records}
    drops = json.loads(report.read_text())["drops"]
    found = {d["seed"]: d["success"] for d in drops if d["policy"] == "expert" and d["seed"] in set(seeds)}
    missing = sorted(set(seeds) - set(found))
    if missing:
        raise SystemExit(f"{report} has no expert record of drops {missing[:5]}...; use --run-expert")
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes", default="500,1000,all", help="solved training drops, comma-separated; 'all': the whole library"
    )
    parser.add_argument("--library", default="default", help="plan library of the training drops")
    parser.add_argument("--epochs", type=int, default=DAggerConfig().epochs, help="the recipe's passes of round 0")
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "scaling", help="folder of the DAgger runs")
    parser.add_argument("--episodes", type=int, default=evaluate.DEFAULT_EPISODES, help="report drops flown")
    parser.add_argument("--expert-report", type=Path, default=ROOT / "docs" / "report" / "report.json")
    parser.add_argument("--run-expert", action="store_true", help="fly the expert here instead of reading it")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--no-clearance", action="store_true", help="labels on the library's own plans (0.10.0)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--spread", type=Path, nargs="*", default=[], metavar="JSON",
        help="bench/dagger_seeds.py results to draw beside the curve: each a point at its training drops",
    )  # fmt: skip
    args = parser.parse_args()
    seeds = list(range(args.episodes))
    expert = expert_successes(None if args.run_expert else args.expert_report, seeds)
    previous = json.loads(args.json.read_text())["points"] if args.json and args.json.exists() else []
    points = {p["drops"]: p for p in previous}
    env = gym.make(ENV_ID)
    for size in args.sizes.split(","):
        drops = None if size == "all" else int(size)
        margin = {"clearance": None} if args.no_clearance else {}
        config = DAggerConfig(library=args.library, drops=drops, epochs=args.epochs, workers=args.workers, **margin)
        name = f"dagger_{size}" if args.library == "default" else f"dagger_{Path(args.library).stem}_{size}"
        run = DAggerRun(config, args.runs / name, progress=False)
        run.run()
        n = len(run.seeds)
        records = run_policy(env, DAggerPolicy.load(run.dir / BEST_FILE), seeds, f"dagger {n}", progress=False)
        landed = [r.seed for r in records if r.success]
        cloned = run_policy(env, DAggerPolicy.load(run.model_file(0)), seeds, f"cloning {n}", progress=False)
        points[n] = {
            "drops": n,
            "library": args.library,
            "run": str(run.dir.relative_to(ROOT)) if run.dir.is_relative_to(ROOT) else str(run.dir),
            "best_round": run.best_round(),
            "validation_success": [r["validation_success"] for r in run.log],
            "report_success": len(landed) / len(seeds),
            "report_landed": len(landed),
            "cloning_report_success": float(np.mean([r.success for r in cloned])),  # round 0: the expert's states only
            "expert_landed": int(sum(expert.values())),
            "landed_not_by_expert": sum(not expert[s] for s in landed),
            "train_seconds": sum(r["seconds"] for r in run.log),
        }
        p = points[n]
        print(
            f"{n:>6} drops: validation by round {[f'{v:.2f}' for v in p['validation_success']]}, best round "
            f"{p['best_round']}; report drops landed {p['report_landed']}/{len(seeds)} "
            f"(expert {p['expert_landed']}), {p['train_seconds'] / 60:.1f} min",
            flush=True,
        )
    ordered = [points[n] for n in sorted(points)]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"episodes": len(seeds), "points": ordered}, indent=1) + "\n")
    if args.plot:
        from twinbody_gym.plotting import pyplot

        plt = pyplot()
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        x = [p["drops"] for p in ordered]
        ax.plot(x, [100 * p["report_success"] for p in ordered], "o-", label="DAgger (best round)")
        ax.plot(x, [100 * p["cloning_report_success"] for p in ordered], "s--", label="cloning (round 0)")
        spreads = [json.loads(f.read_text()) for f in args.spread]
        if spreads:  # the seeds of one recipe at each size: their mean, and min to max
            spreads.sort(key=lambda sp: sp["runs"][0]["drops"])
            xs = [sp["runs"][0]["drops"] for sp in spreads]
            mean = np.array([100 * sp["report_success_mean"] for sp in spreads])
            low = mean - [100 * sp["report_success_min"] for sp in spreads]
            high = [100 * sp["report_success_max"] for sp in spreads] - mean
            margin = spreads[0]["clearance"]
            label = f"DAgger, {'no' if margin is None else f'{margin * 1e3:g} mm'} margin ({len(spreads[0]['runs'])} seeds)"
            ax.errorbar(xs, mean, yerr=[low, high], fmt="D-", capsize=3, label=label)
        ax.axhline(100 * np.mean(list(expert.values())), color="k", ls="--", label="expert")
        ax.set_xscale("log")
        ax.set_xlabel("solved training drops")
        ax.set_ylabel(f"landing success, {len(seeds)} unseen drops (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=120)
    top = ordered[-1]
    print(f"dagger_to_expert_landings: {top['report_landed'] / max(top['expert_landed'], 1):.3f}")


if __name__ == "__main__":
    main()
