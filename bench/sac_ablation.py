"""The ablation that decides train.py's default: arms of SACConfig changes, seeds, same drops.

Every run is ``python train.py`` in a process of its own (one core each, ``--workers`` at a
time; ``--backend ray --address ...`` spreads them over a cluster whose nodes hold this checkout) with the arm's changes to the screen's base (``BASE``), evaluated every ``--eval-freq`` steps
on the same drops (``SACConfig.eval_seed`` and up). A finished run (``final_eval.json``) is
skipped, an interrupted one resumed (``train.py --resume``), so the bench can be stopped and
started again. After each run the arm's results are written to ``<--json-dir>/<arm>.json``
(per seed: the evaluations' steps, wall clock and success, the final evaluation).

    python bench/sac_ablation.py --arms base,demos_300 --seeds 0,1 --timesteps 40000
    python bench/sac_ablation.py --plot docs/ablation.png     # redraw (and tabulate) from the JSON files alone
    python bench/sac_ablation.py --arms residual_keep --seeds 0,1,2 --timesteps 60000 --eval-freq 10000 \
        --json-dir bench/results/residual_ablation               # the residual arms (0.13.0), a screen of their own

Last line: ``ablation_best_to_base: X`` (the best arm's score over the base arm's, same budget,
among the arms in this call; the score is the success over each seed's last two evaluations), or
``ablation_best_score: X`` where the call has no base arm.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.sac import ABSENT_MEANS_OFF, SACConfig  # noqa: E402
from twinbody_gym.parallel import BackendError, add_backend_arguments, backend_from_args  # noqa: E402

#: SAC flying alone, as every default before 0.13.0 (whose default is a residual on the DAgger policy),
#: with 0.6.0's residual scale for the residual arms.
ALONE: dict = {**ABSENT_MEANS_OFF, "residual_scale": 0.3}
#: The screen's base: SACConfig() as it was before this ablation chose its default (plain critics,
#: one update per step, SAC alone); every arm is a change to it.
BASE: dict = {"critic_layer_norm": False, "gradient_steps": 1, **ALONE}
#: 0.5.0's default, the base of the residual arms.
DEFAULT_050: dict = {"critic_layer_norm": True, "gradient_steps": 2}
#: The residual arms, each a step on the one before: SAC as a residual on the shipped DAgger, then
#: its actor started at zero and frozen while the critics learn (the scale and the cost on top).
RESIDUAL: dict = {**DEFAULT_050, "residual_of": "dagger"}
WARMUP: dict = {**RESIDUAL, "residual_log_std": -2.0, "actor_warmup": 10_000}
#: Each arm: changes to BASE (docs/results.md says what each tests).
ARMS: dict[str, dict] = {
    "base": {},
    "yaw_invariant": {"yaw_invariant": True},  # networks see the observation without its yaw
    "net_256": {"net_arch": [256, 256]},  # 0.3.0's networks
    "demos_300": {"demo_drops": 300},  # the library's first 300 drops instead of all 3,000
    "clearance_shaping": {"clearance_weight": 2.0},
    "bc_pretrain": {"bc_epochs": 10},
    "layernorm_utd2": {"critic_layer_norm": True, "gradient_steps": 2},
    "tqc": {"algo": "tqc"},
    "crossq": {"algo": "crossq"},
    # 50 Hz against 100 Hz control: the library is solved at 100 Hz, so both arms fly 300 new
    # drops solved by the expert at their own rate.
    "solved_300_100hz": {"demo_solve": True, "demo_drops": 300},
    "solved_300_50hz": {
        "demo_solve": True,
        "demo_drops": 300,
        "env_kwargs": {**SACConfig().env_kwargs, "control_frequency": 50},
    },
    # SAC as a residual on the shipped DAgger policy (agents.residual), 0.5.0's default otherwise:
    # how to keep the prior while RL learns (0.13.0; the last arm became the default).
    "residual": RESIDUAL,
    "residual_warmup": WARMUP,
    "residual_warmup_scale01": {**WARMUP, "residual_scale": 0.1},
    "residual_warmup_cost": {**WARMUP, "residual_cost": 0.5},
    "residual_keep": {**WARMUP, "residual_scale": 0.1, "residual_cost": 0.5},
}


def run_one(arm: str, seed: int, args: argparse.Namespace) -> Path:
    run = args.out / f"{arm}_t{args.timesteps}" / f"seed{seed}"
    if (run / "final_eval.json").exists():
        return run
    if (run / "checkpoints").exists():
        argv = ["--resume", str(run), "--timesteps", str(args.timesteps)]
    else:
        values = {**SACConfig().to_dict(), **BASE, **ARMS[arm], "seed": seed, "total_timesteps": args.timesteps}
        values.update(eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, checkpoint_freq=args.eval_freq)
        config = SACConfig.from_dict(values)
        run.mkdir(parents=True, exist_ok=True)
        reuse_demonstrations(config, run, args.out)
        config_file = run.parent / f"config_seed{seed}.json"
        config_file.write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        argv = ["--config", str(config_file), "--out", str(run)]
    log = run.parent / f"seed{seed}.log"
    with open(log, "a") as out:
        subprocess.run(
            [sys.executable, str(ROOT / "train.py"), *argv, "--no-progress"], stdout=out, stderr=out, check=True
        )
    return run


def run_jobs(args: argparse.Namespace, jobs: list[tuple[str, int]]) -> list[Path]:
    """Runs ``(arm, seed)`` one after another, in a worker of the backend."""
    return [run_one(arm, seed, args) for arm, seed in jobs]


def reuse_demonstrations(config: SACConfig, run: Path, root: Path) -> None:
    """Copy the demonstrations of an earlier run collected for the same drops and reward (they
    are deterministic), so that each run does not fly them again."""
    from agents.demonstrations import DEMO_FILE, fingerprint

    key = fingerprint(config)
    for path in root.glob(f"*/seed*/{DEMO_FILE}"):
        with np.load(path) as saved:
            if str(saved["config"]) == key:
                shutil.copyfile(path, run / DEMO_FILE)
                return


def arm_results(arm: str, args: argparse.Namespace) -> dict:
    """The arm's finished runs, as one JSON-able dict."""
    seeds = {}
    for run in sorted((args.out / f"{arm}_t{args.timesteps}").glob("seed*")):
        if not (run / "final_eval.json").exists():
            continue
        landing = np.load(run / "eval" / "landing.npz")
        final = json.loads((run / "final_eval.json").read_text())
        demos = np.load(run / "demos.npz") if (run / "demos.npz").exists() else None
        seeds[run.name] = {
            "timesteps": landing["timesteps"].tolist(),
            "wall_time_s": landing["wall_time"].tolist(),
            "success": np.mean(landing["success"], axis=1).tolist(),
            "final_success": final["success_rate"],
            "final_energy_mean": final.get("energy_mean"),
            "demo_seconds": float(demos["seconds"]) if demos is not None else 0.0,
        }
    return {"arm": arm, "changes": ARMS[arm], "timesteps": args.timesteps, "seeds": seeds}


def score(result: dict) -> float:
    """An arm's figure of merit: success over the last two evaluations of every seed (200 drop
    landings per seed rather than 100: half the binomial noise of the last one alone)."""
    return float(np.mean([np.mean(s["success"][-2:]) for s in result["seeds"].values()]))


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for r in results:
        runs = list(r["seeds"].values())
        if not runs:
            continue
        label = f"{r['arm']} ({r['timesteps'] // 1000}k, {len(runs)} seeds)"
        steps = np.array(runs[0]["timesteps"])
        n = min(len(s["success"]) for s in runs)
        success = np.array([s["success"][:n] for s in runs]) * 100
        wall = np.mean([s["wall_time_s"][:n] for s in runs], axis=0) / 60
        for ax, x in ((axes[0], steps[:n] / 1000), (axes[1], wall)):
            (line,) = ax.plot(x, success.mean(axis=0), label=label)
            ax.fill_between(x, success.min(axis=0), success.max(axis=0), color=line.get_color(), alpha=0.15)
    axes[0].set_xlabel("env steps (thousands)")
    axes[1].set_xlabel("wall clock on one core (min, demonstrations included)")
    axes[0].set_ylabel("landing success, 100 evaluation drops (%)")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("SAC ablation: mean of the seeds, band = min to max")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of: {', '.join(ARMS)}")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--timesteps", type=int, default=40_000)
    parser.add_argument("--eval-freq", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=100)
    add_backend_arguments(parser, workers=2)  # a run at a time per worker, one core each
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "ablation")
    parser.add_argument("--json-dir", type=Path, default=ROOT / "bench" / "results" / "ablation")
    parser.add_argument("--plot", type=Path, default=None, help="draw the JSON files of --json-dir here and exit")
    args = parser.parse_args(argv)

    if args.plot:
        results = [json.loads(p.read_text()) for p in sorted(args.json_dir.glob("*.json"))]
        results.sort(key=score, reverse=True)
        plot(results, args.plot)
        print("| arm | change to the base | score | final success, seeds 0 / 1 | wall clock per run |")
        print("| --- | --- | --- | --- | --- |")
        for r in results:
            runs = list(r["seeds"].values())
            change = ", ".join(f"`{k}={v}`" for k, v in r["changes"].items()) or "-"
            finals = " / ".join(f"{s['final_success']:.0%}" for s in runs)
            wall = np.mean([s["wall_time_s"][-1] for s in runs]) / 60
            print(f"| {r['arm']} | {change} | {score(r):.1%} | {finals} | {wall:.1f} min |")
        print(f"wrote {args.plot} from {len(results)} arms")
        by_arm = {r["arm"]: score(r) for r in results}
        if "base" in by_arm:
            print(f"ablation_best_to_base: {max(by_arm.values()) / by_arm['base']:.3f}")
        else:  # a screen of its own (e.g. the residual arms' --json-dir)
            print(f"ablation_best_score: {max(by_arm.values()):.3f}")
        return 0
    arms = args.arms.split(",")
    unknown = sorted(set(arms) - set(ARMS))
    if unknown:
        parser.error(f"unknown arms {unknown}; known: {', '.join(ARMS)}")
    seeds = [int(s) for s in args.seeds.split(",")]
    args.json_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(arm, seed) for arm in arms for seed in seeds]
    started = time.time()

    try:
        backend = backend_from_args(args, items=len(jobs))
        with backend:
            for done, _ in backend.iter_chunks(functools.partial(run_jobs, args), jobs, chunk=1):
                for arm, seed in done:
                    result = arm_results(arm, args)
                    (args.json_dir / f"{arm}_t{args.timesteps}.json").write_text(json.dumps(result, indent=2) + "\n")
                    print(f"[{(time.time() - started) / 60:5.1f} min] {arm} seed {seed} done", flush=True)
    except BackendError as err:
        parser.error(str(err))

    finals = {}
    for arm in arms:
        result = arm_results(arm, args)
        runs = list(result["seeds"].values())
        finals[arm] = score(result)
        last = ", ".join(f"{r['final_success']:.0%}" for r in runs)
        wall = np.mean([r["wall_time_s"][-1] for r in runs]) / 60
        print(f"{arm:20s} score {finals[arm]:.1%}; final success {last}; wall clock {wall:.1f} min")
    best = max(finals, key=finals.get)
    print(f"best arm: {best}")
    if finals.get("base"):
        print(f"ablation_best_to_base: {finals[best] / finals['base']:.3f}")
    else:  # no base arm in this call (e.g. the residual arms)
        print(f"ablation_best_score: {finals[best]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
