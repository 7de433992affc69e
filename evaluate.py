"""The landing report: every chosen policy on the same drops, side by side.

    python evaluate.py                                   # shipped SAC, DAgger, expert, BC, zero, random; 200 drops
    python evaluate.py --model runs/X/model.zip --policies sac,zero --episodes 50 --json report.json
    python evaluate.py --plots docs/report                # PNG figures too

Drop ``i`` is ``env.reset(seed=SEED + i)``. Per policy: landing success rate with its 95% Wilson
interval, mean torque energy (N²·m²·s), energy relative to the expert on the drops both land,
orientation error at landing (median, 95th percentile), the largest residual rate at landing, and
the wall time per decision. The paper's two cases (Table I) are run too. Errors in the arguments
(a missing model file, an unknown policy or env id) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym

import twinbody_gym
from agents.baselines import RandomPolicy, ZeroTorquePolicy
from agents.evaluation import Trajectory, run_episode, run_policy, summarize
from agents.sac import PRETRAINED_MODEL
from twinbody_gym.seeds import REPORT_SEED

POLICIES = ("sac", "dagger", "expert", "bc", "zero", "random")
CASE_ENVS = {1: "TwinBody-Case1-v0", 2: "TwinBody-Case2-v0"}
#: The report's drops: env.reset(seed=SEED + i), i < DEFAULT_EPISODES (seed 0 by default).
DEFAULT_EPISODES = 200


class UsageError(Exception):
    """Bad input from the command line: reported in one line, exit status 2."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--model", type=Path, default=None, help=f"SAC model .zip (default: the shipped {PRETRAINED_MODEL.name})"
    )
    parser.add_argument(
        "--bc-model", type=Path, default=None, help="behaviour-cloning model .pt (default: the shipped one)"
    )
    parser.add_argument(
        "--dagger-model", type=Path, default=None, help="DAgger model .pt (default: the shipped one)"
    )
    parser.add_argument("--policies", default=",".join(POLICIES), help=f"comma-separated, from {', '.join(POLICIES)}")
    parser.add_argument("--env", default="TwinBody-v0", help="env id of the drops (default TwinBody-v0)")
    parser.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help=f"number of drops (default {DEFAULT_EPISODES})"
    )
    parser.add_argument(
        "--seed", type=int, default=REPORT_SEED, help=f"drop i is reset(seed=SEED + i) (default {REPORT_SEED})"
    )
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the full report here")
    parser.add_argument("--plots", type=Path, default=None, metavar="DIR", help="write PNG figures here")
    parser.add_argument("--no-cases", action="store_true", help="skip the paper's two cases")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def check_args(args: argparse.Namespace) -> list[str]:
    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    unknown = [n for n in names if n not in POLICIES]
    if unknown or not names:
        raise UsageError(
            f"unknown policy {', '.join(map(repr, unknown)) or repr(args.policies)}; choose from {', '.join(POLICIES)}"
        )
    if args.env not in gym.registry:
        raise UsageError(f"unknown env id {args.env!r}; registered: {', '.join(twinbody_gym.ENV_IDS)}")
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    return list(dict.fromkeys(names))


def load_sac(path: Path | None):
    """The learned policy: SAC, or the algorithm its run's configuration names (TQC, CrossQ), read
    from ``config.json`` of its run folder or the ``.config.json`` beside it."""
    from agents.models import load_model
    from agents.sac import CONFIG_FILE, SACConfig

    path = PRETRAINED_MODEL if path is None else path
    if not path.is_file():
        raise UsageError(f"model file not found: {path}")
    try:
        configs = [path.with_suffix(".config.json"), path.parent / CONFIG_FILE, path.parent.parent / CONFIG_FILE]
        config = next((SACConfig.read(c) for c in configs if c.is_file()), SACConfig())
        model = load_model(config, path, device="cpu")
        if config.residual_of is None:
            return model
        from agents.residual import ResidualPolicy, load_imitation

        return ResidualPolicy(load_imitation(config.residual_of), model, config.residual_scale)
    except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError, OSError) as err:
        raise UsageError(f"cannot read model file {path}: {type(err).__name__}: {err}") from None


def load_imitation(name: str, path: Path | None):
    """The behaviour-cloning (``"bc"``) or DAgger (``"dagger"``) policy at ``path`` (default: the
    shipped one); a missing file or one of another kind is a :class:`UsageError`."""
    from agents.bc import PRETRAINED_BC, BCPolicy
    from agents.dagger import PRETRAINED_DAGGER, DAggerPolicy

    cls, shipped = {"bc": (BCPolicy, PRETRAINED_BC), "dagger": (DAggerPolicy, PRETRAINED_DAGGER)}[name]
    try:
        return cls.load(shipped if path is None else path)
    except ValueError as err:
        raise UsageError(str(err)) from None


def make_policy(name: str, env: gym.Env, learned: dict[str, Any], drops: int = 1) -> Any:
    if name in learned:
        return learned[name]
    if name == "zero":
        return ZeroTorquePolicy()
    if name == "random":
        return RandomPolicy(seed=0)
    from twinbody_gym.expert import ExpertPolicy
    from twinbody_gym.optimal_control import JIT_MIN_SOLVES, Weights

    base = env.unwrapped
    weights = Weights.for_case(base.case) if base.case else None
    expert = ExpertPolicy.for_env(env, weights=weights, jit=drops >= JIT_MIN_SOLVES)
    expert.ocp.compile()  # before the clock runs: the decision times are those of solves, not of the compiler
    return expert


def evaluate(args: argparse.Namespace, names: list[str]) -> dict[str, Any]:
    sac = load_sac(args.model) if "sac" in names else None
    learned = {"sac": sac}
    learned.update({n: load_imitation(n, getattr(args, f"{n}_model")) for n in ("bc", "dagger") if n in names})
    env = gym.make(args.env)
    seeds = list(range(args.seed, args.seed + args.episodes))
    # The expert first: the other policies' energy ratios are taken against it.
    order = sorted(names, key=lambda n: n != "expert")
    records = {
        n: run_policy(env, make_policy(n, env, learned, len(seeds)), seeds, n, progress=not args.no_progress)
        for n in order
    }
    expert = records.get("expert")
    report: dict[str, Any] = {
        "env": args.env,
        "seed": args.seed,
        "episodes": args.episodes,
        "model": None if sac is None else str(args.model or f"agents/pretrained/{PRETRAINED_MODEL.name}"),
        "bc_model": None if "bc" not in learned else str(args.bc_model or "agents/pretrained/bc_TwinBody-v0.pt"),
        "dagger_model": None
        if "dagger" not in learned
        else str(args.dagger_model or "agents/pretrained/dagger_TwinBody-v0.pt"),
        "policies": {n: summarize(records[n], expert) for n in names},
        "drops": [r.to_dict() for n in names for r in records[n]],
    }
    if not args.no_cases:
        report["cases"] = {}
        report["trajectories"] = {}
        for case, env_id in CASE_ENVS.items():
            case_env = gym.make(env_id)
            report["cases"][f"case{case}"], report["trajectories"][f"case{case}"] = {}, {}
            for n in names:
                traj = Trajectory()
                record = run_episode(case_env, make_policy(n, case_env, learned), seed=0, name=n, trajectory=traj)
                report["cases"][f"case{case}"][n] = record.to_dict()
                report["trajectories"][f"case{case}"][n] = traj
    return report


def print_table(report: dict[str, Any]) -> None:
    print(f"\n{report['episodes']} drops of {report['env']} (seed {report['seed']}); model {report['model']}")
    header = (
        f"{'policy':<8} {'success':>8} {'95% CI':>13} {'energy':>10} {'vs expert':>9} "
        f"{'err med':>8} {'err p95':>8} {'rate med':>8} {'ms/step':>8} {'1st ms':>8}"
    )
    print(header)
    print("-" * len(header))
    for name, s in report["policies"].items():
        lo, hi = s["success_ci95"]
        ratio = "-" if s["energy_ratio_to_expert"] is None else f"{s['energy_ratio_to_expert']:.2f}x"
        print(
            f"{name:<8} {s['success_rate']:>8.1%} {f'{lo:.0%}-{hi:.0%}':>13} {s['energy_mean']:>10.3g} {ratio:>9} "
            f"{_deg(s['orientation_error_deg_median'])} {_deg(s['orientation_error_deg_p95'])} "
            f"{_num(s['max_rate_median'])} {s['decision_time_ms_mean']:>8.3f} {s['first_decision_ms_median']:>8.1f}"
        )
    print(
        "energy: mean torque energy (N²·m²·s); vs expert: on the drops both land; err: orientation error at landing "
        "(deg); rate: largest body or hinge rate at landing (rad/s); ms/step: mean decision time; 1st ms: median "
        "time of a drop's first decision (the expert's plan)"
    )
    for case, results in report.get("cases", {}).items():
        cells = ", ".join(
            f"{n} {'success' if r['success'] else 'fail'} ({r['orientation_error_deg']:.2f}°, {r['energy']:.3g})"
            for n, r in results.items()
        )
        print(f"{case}: {cells}")


def _deg(value: float | None) -> str:
    return f"{'-':>8}" if value is None else f"{value:>8.2f}"


def _num(value: float | None) -> str:
    return f"{'-':>8}" if value is None else f"{value:>8.3f}"


def write_outputs(report: dict[str, Any], args: argparse.Namespace) -> None:
    trajectories = report.pop("trajectories", {})
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
        print(f"report: {args.json}")
    if args.plots:
        from agents.plots import plot_case, plot_summary

        args.plots.mkdir(parents=True, exist_ok=True)
        plot_summary(report, args.plots / "success_energy.png")
        for case, by_policy in trajectories.items():
            shown = {n: (t, report["cases"][case][n]) for n, t in by_policy.items() if n in ("sac", "dagger", "expert")}
            if shown:
                plot_case(shown, args.plots / f"{case}.png", f"{case}: {' vs '.join(shown)}")
        print(f"figures: {args.plots}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        names = check_args(args)
        report = evaluate(args, names)
    except UsageError as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    print_table(report)
    write_outputs(report, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
