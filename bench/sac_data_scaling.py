"""Data-scaling curve of SAC: landings on unseen drops against the expert demonstrations it starts from.

For each N, ``python train.py --demo-drops N --seed S --residual-of none --timesteps 100000`` (SAC
alone, 0.5.0-0.12.0's default configuration;
its demonstrations are the solved drops among the plan library's first N) in
``<--runs>/sac_<N>_seed<S>`` (resumed if interrupted, skipped if finished); its
``eval/best_model.zip`` (chosen on the validation drops, seeds 1,000,000+) then flies the report's
drops (seeds 0..199, ``evaluate.py``'s), which no run trained on or was selected on. Points already
in ``--json`` are kept (the SAC alone shipped until 0.12.0, all 3,000 library drops, was added with
``--model``: ``git show 0957e3f:agents/pretrained/sac_TwinBody-v0.zip > sac_0120.zip``).

    python bench/sac_data_scaling.py --drops 665,1330 --json bench/results/sac_data_scaling.json
    python bench/sac_data_scaling.py --drops 3000 --model sac_0120.zip --json ...

The last line is the learned-to-expert landing ratio at the largest N.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym

import evaluate
from agents.demonstrations import library_seeds
from agents.evaluation import run_policy
from agents.sac import SACConfig
from twinbody_gym.ids import ENV_ID

ROOT = Path(__file__).resolve().parents[1]


#: SAC alone for 100,000 steps, as the default was when this curve was measured (0.6.0; since
#: 0.13.0 the default is a residual on DAgger, whose prior holds expert data of its own).
ALONE = ["--residual-of", "none", "--timesteps", "100000"]


def train(run: Path, drops: int, seed: int) -> Path:
    """The run's best model, training it first (or resuming it) unless it has finished."""
    if not (run / "final_eval.json").exists():
        argv = (
            ["--resume", str(run)]
            if (run / "checkpoints").exists()
            else ["--demo-drops", str(drops), "--seed", str(seed), "--out", str(run), *ALONE]
        )
        run.parent.mkdir(parents=True, exist_ok=True)
        with open(run.parent / f"{run.name}.log", "a") as log:
            subprocess.run(
                [sys.executable, str(ROOT / "train.py"), *argv, "--no-progress"], stdout=log, stderr=log, check=True
            )
    return run / "eval" / "best_model.zip"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--drops", default="665,1330", help="library drops the demonstrations come from, comma-separated"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--model", type=Path, default=None, help="a trained model for the (single) N, instead of training"
    )
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "scaling")
    parser.add_argument("--episodes", type=int, default=evaluate.DEFAULT_EPISODES, help="report drops flown")
    parser.add_argument("--expert-report", type=Path, default=ROOT / "docs" / "report" / "report.json")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    seeds = list(range(args.episodes))
    expert = {
        d["seed"]: d["success"] for d in json.loads(args.expert_report.read_text())["drops"] if d["policy"] == "expert"
    }
    expert_landed = sum(expert[s] for s in seeds)
    points = {
        p["library_drops"]: p
        for p in (json.loads(args.json.read_text())["points"] if args.json and args.json.exists() else [])
    }
    env = gym.make(ENV_ID)
    for n in (int(d) for d in args.drops.split(",")):
        model = args.model or train(args.runs / f"sac_{n}_seed{args.seed}", n, args.seed)
        records = run_policy(env, evaluate.load_sac(model), seeds, f"sac {n}", progress=False)
        landed = sum(r.success for r in records)
        points[n] = {
            "library_drops": n,
            "solved_demonstration_drops": len(library_seeds(SACConfig(demo_drops=n))),
            "seed": args.seed,
            "model": str(model.resolve().relative_to(ROOT)) if model.resolve().is_relative_to(ROOT) else str(model),
            "report_success": landed / len(seeds),
            "report_landed": landed,
            "expert_landed": expert_landed,
        }
        p = points[n]
        print(
            f"{n:>5} library drops ({p['solved_demonstration_drops']} solved): report drops landed {landed}/{len(seeds)}",
            flush=True,
        )
    ordered = [points[n] for n in sorted(points)]
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"episodes": len(seeds), "points": ordered}, indent=1) + "\n")
    top = ordered[-1]
    print(f"sac_to_expert_landings: {top['report_landed'] / max(top['expert_landed'], 1):.3f}")


if __name__ == "__main__":
    main()
