"""Learning curves of SAC on TwinBody-v0: success and torque energy against env steps and wall clock.

Reads the periodic evaluations that ``train.py`` writes (``eval/landing.npz``: the same fixed drops
at every evaluation) from one run folder per seed, and plots the mean and the spread across seeds.

    python train.py --seed 1 --out runs/final/seed1      # one run per seed (seed 0: the shipped run)
    python evaluate.py --policies expert --seed 1000000 --episodes 100 --no-cases \\
        --json bench/results/expert_eval_drops.json   # the expert on the same evaluation drops
    python bench/learning.py runs/final/seed0 runs/final/seed1 runs/final/seed2 --plot docs/learning.png \\
        --json bench/results/learning.json --expert-report bench/results/expert_eval_drops.json \\
        --label "0.5.0 default" --compare-json bench/results/learning_0.3.0.json --compare-label "0.3.0 default"

``--compare`` draws another configuration's runs in grey beside them (``--compare-json``: the
runs of an earlier ``--json`` of this bench, such as ``bench/results/learning_0.3.0.json``). With
the expert's report on the evaluation drops (``--expert-report``) the last line is the ratio of
SAC's final success rate (mean over seeds) to the expert's; otherwise SAC's final success rate.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.sac import SACConfig
from twinbody_gym.plotting import pyplot


def load_run(run: Path) -> dict[str, np.ndarray]:
    file = run / "eval" / "landing.npz"
    if not file.is_file():
        raise FileNotFoundError(f"no evaluations in {run} (expected {file})")
    with np.load(file) as data:
        return {k: data[k] for k in data.files}


def curves(runs: list[Path]) -> dict:
    """Per run: timesteps, wall time (min), success rate and mean torque energy of each evaluation."""
    out = {}
    for run in runs:
        d = load_run(run)
        out[str(run)] = {
            "seed": SACConfig.load(run).seed,
            "timesteps": d["timesteps"].tolist(),
            "wall_minutes": (d["wall_time"] / 60).tolist(),
            "success_rate": d["success"].mean(axis=1).tolist(),
            "energy_mean": d["energy"].mean(axis=1).tolist(),
        }
    return out


def first_reaching(steps: list[int], values: list[float], level: float) -> int | None:
    return next((s for s, v in zip(steps, values) if v >= level), None)


def plot(
    data: dict,
    path: Path,
    expert_rate: float | None,
    labels: tuple[str, str] = ("SAC", ""),
    compare: dict | None = None,
) -> None:
    """Mean and min-max over seeds of ``data`` (blue); ``compare``, another configuration's runs, in grey."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    groups = [(data, "tab:blue", labels[0])] + ([(compare, "0.5", labels[1] or "compared runs")] if compare else [])
    for runs_by_dir, color, name in groups:
        runs = list(runs_by_dir.values())
        n = min(len(r["timesteps"]) for r in runs)
        steps = np.array(runs[0]["timesteps"][:n]) / 1e3
        for key, ax, scale in (("success_rate", axes[0], 100), ("energy_mean", axes[1], 1e6)):
            values = np.array([r[key][:n] for r in runs]) * scale
            for r in runs:
                ax.plot(np.array(r["timesteps"]) / 1e3, np.array(r[key]) * scale, color=color, alpha=0.25, lw=1)
            ax.plot(steps, values.mean(0), color=color, lw=2, label=f"{name}, mean of {len(runs)} seeds")
            ax.fill_between(steps, values.min(0), values.max(0), color=color, alpha=0.15, label="min-max")
        for r in runs:
            style = {"color": color, "alpha": 0.6} if color != "tab:blue" else {}
            axes[2].plot(
                r["wall_minutes"], np.array(r["success_rate"]) * 100, label=f"{name}, seed {r['seed']}", **style
            )
    for ax, label in zip(axes[:2], ("landing success (%)", "mean torque energy ((mN·m)²·s)")):
        ax.set_xlabel("env steps (thousands)")
        ax.set_ylabel(label)
    axes[2].set_xlabel("wall clock, this machine (min, with the demonstrations)")
    axes[2].set_ylabel("landing success (%)")
    if expert_rate is not None:
        for ax in (axes[0], axes[2]):
            ax.axhline(100 * expert_rate, color="k", ls="--", lw=1, label="expert")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("SAC on TwinBody-v0, evaluated on the same 100 drops")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of train.py, one per seed")
    parser.add_argument("--plot", type=Path, default=None, help="PNG of the curves")
    parser.add_argument("--json", type=Path, default=None, help="write the curves here")
    parser.add_argument(
        "--expert-report", type=Path, default=None, help="evaluate.py's JSON of the expert on the evaluation drops"
    )
    parser.add_argument(
        "--compare", nargs="+", type=Path, default=[], metavar="RUN", help="another configuration's runs"
    )
    parser.add_argument(
        "--compare-json", type=Path, default=None, metavar="FILE", help="or the runs of an earlier --json of this bench"
    )
    parser.add_argument("--compare-label", default="", help="its name in the figure")
    parser.add_argument("--label", default="SAC", help="the name of the runs in the figure")
    args = parser.parse_args(argv)
    try:
        data = curves(args.runs)
        compare = curves(args.compare) if args.compare else None
        if args.compare_json:
            compare = json.loads(args.compare_json.read_text())["runs"]
    except (FileNotFoundError, KeyError, json.JSONDecodeError) as err:
        raise SystemExit(f"learning.py: error: {err}") from None
    config = SACConfig.load(args.runs[0])
    expert_rate = None
    if args.expert_report:
        report = json.loads(args.expert_report.read_text())
        if report["seed"] != config.eval_seed or report["episodes"] != config.eval_episodes:
            raise SystemExit(f"learning.py: error: {args.expert_report} is not of the evaluation drops")
        expert_rate = report["policies"]["expert"]["success_rate"]
    finals = [r["success_rate"][-1] for r in data.values()]
    for run, r in {**(compare or {}), **data}.items():
        reach = first_reaching(r["timesteps"], r["success_rate"], 0.9)
        print(
            f"{run}: seed {r['seed']}, final success {r['success_rate'][-1]:.2f} at {r['timesteps'][-1]} steps "
            f"({r['wall_minutes'][-1]:.1f} min), best {max(r['success_rate']):.2f}, 90% reached at {reach or 'never'}"
        )
    if expert_rate is not None:
        print(f"expert on the same {config.eval_episodes} drops: {expert_rate:.2f}")
    if args.json:
        drops = {"first_seed": config.eval_seed, "count": config.eval_episodes}
        payload = {"runs": data, "expert_success_rate": expert_rate, "eval_drops": drops}
        if compare:
            payload["compared"] = {"label": args.compare_label, "runs": compare}
        args.json.write_text(json.dumps(payload, indent=1) + "\n")
    if args.plot:
        plot(data, args.plot, expert_rate, (args.label, args.compare_label), compare)
        print(f"figure: {args.plot}")
    if expert_rate:
        print(f"sac_to_expert_success_ratio: {np.mean(finals) / expert_rate:.3f}")
    else:
        print(f"sac_final_success_rate: {np.mean(finals):.3f}")


if __name__ == "__main__":
    main()
