"""Is a DAgger run's fit the limit? Its aggregate refitted with a wider network or more epochs.

A finished ``agents.dagger`` run keeps every round's labels (``rounds/round_<i>.npz``). This refits
the aggregate of rounds 0..``--round`` (the run's last by default, with its mirror images, as the
run's own fit of that round sees it) and flies the refit on the run's validation drops, which the
run's ``rounds.json`` already scores for the run's own model of that round:

- ``--hidden 1024,1024,1024``: a wider network, from fresh weights (the input scaling of the run's
  round 0), ``--epochs`` passes at a cosine learning rate ``--lr`` to ``--lr-final``;
- ``--continue``: the run's model of that round, fitted ``--epochs`` more passes;
- ``--weight-decay``: AdamW's decoupled weight decay in the refit (default 0: Adam, as the runs).

    python bench/dagger_refit.py --run runs/goal_tilt2593/seed2 --hidden 1024,1024,1024 --epochs 10 \\
        --out runs/refit/wide.pt --json bench/results/goal_dagger_refit_wide.json
    python bench/dagger_refit.py --run runs/goal_tilt2593/seed2 --continue --epochs 20 --lr 3e-4 \\
        --lr-final 1e-5 --out runs/refit/longer.pt --json bench/results/goal_dagger_refit_longer.json

The refit is a policy file like the run's (``evaluate.py --dagger-model OUT``): judge it on drops
it was not selected on. The last line is the refit's validation landings over the run's model's.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch as th

from agents.bc import fit
from agents.dagger import CONFIG_FILE, DAggerConfig, DAggerPolicy, DAggerRun, parse_hidden
from agents.evaluation import run_policy
from twinbody_gym.wrappers import make_flat


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a finished agents.dagger run folder")
    parser.add_argument("--round", type=int, default=None, help="refit rounds 0..ROUND (default: the run's last)")
    parser.add_argument("--hidden", default=None, help="hidden layer sizes, comma-separated (default: the run's)")
    parser.add_argument("--continue", dest="warm", action="store_true", help="start from the run's model of that round")
    parser.add_argument("--epochs", type=int, default=10, help="passes over the aggregate (default 10)")
    parser.add_argument("--lr", type=float, default=1e-3, help="initial learning rate (default 1e-3)")
    parser.add_argument("--lr-final", type=float, default=1e-4, help="final learning rate (default 1e-4)")
    parser.add_argument("--weight-decay", type=float, default=0.0, help="AdamW's decoupled weight decay (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="initial weights and minibatch order (default 0)")
    parser.add_argument("--out", type=Path, required=True, help="where the refitted policy goes (.pt)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.epochs < 1:
        parser.error(f"--epochs must be at least 1, got {args.epochs}")
    if not (args.lr > 0 and args.lr_final > 0):
        parser.error(f"--lr and --lr-final must be > 0, got {args.lr} and {args.lr_final}")
    if not 0 <= args.weight_decay < float("inf"):
        parser.error(f"--weight-decay must be a finite number >= 0, got {args.weight_decay}")
    if args.warm and args.hidden is not None:
        parser.error("--continue keeps the run's network: give --hidden only for a fresh one")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    saved = args.run / CONFIG_FILE
    if not saved.exists():
        raise SystemExit(f"{args.run} is not a DAgger run folder: no {CONFIG_FILE}")
    run = DAggerRun(DAggerConfig.read(saved), args.run, progress=not args.no_progress)
    i = run.done() - 1 if args.round is None else args.round
    if not 0 <= i < run.done():
        raise SystemExit(f"--round must name a finished round of {args.run} (0..{run.done() - 1}), got {i}")
    th.set_num_threads(run.config.torch_threads)
    th.manual_seed(args.seed)
    start = DAggerPolicy.load(run.model_file(i))
    if args.warm:
        policy, hidden = start, start.hidden
    else:
        hidden = run.config.hidden
        if args.hidden is not None:  # checked as a run's configuration checks its own
            hidden = replace(run.config, hidden=parse_hidden(args.hidden)).hidden
        policy = DAggerPolicy(start.obs_mean.numpy(), start.obs_std.numpy(), hidden, dict(start.meta))
    x, y = run.aggregate(i)
    started = time.time()
    losses = fit(
        policy, x, y, args.epochs, run.config.batch_size, args.lr, np.random.default_rng(args.seed),
        lr_final=args.lr_final, progress=not args.no_progress, desc="refit", weight_decay=args.weight_decay,
    )  # fmt: skip
    fit_seconds = time.time() - started
    policy.eval()
    refit = {
        "run": str(args.run), "round": i, "hidden": list(hidden), "continue": args.warm,
        "epochs": args.epochs, "lr": args.lr, "lr_final": args.lr_final, "seed": args.seed,
        "weight_decay": args.weight_decay,
    }  # fmt: skip
    flown = run_policy(make_flat(run.config.env_id), policy, run.validation_seeds(), "refit", not args.no_progress)
    landed = int(sum(r.success for r in flown))
    before = round(run.log[i]["validation_success"] * len(flown))  # the same drops, flown by the run
    policy.meta["refit"] = {**refit, "validation_success": landed / len(flown)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    policy.save(args.out)
    result = {
        **refit,
        "labels": len(x),
        "parameters": sum(p.numel() for p in policy.parameters()),
        "fit_seconds": fit_seconds,
        "final_loss": losses[-1],
        "round_final_loss": run.log[i]["final_loss"],
        "validation_drops": len(flown),
        "validation_landed": landed,
        "round_validation_landed": before,
        "out": str(args.out),
    }
    print(json.dumps(result, indent=1))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"refit_validation_ratio: {landed / max(before, 1):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
