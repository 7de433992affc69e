"""The landing report: every chosen policy on the same drops, side by side.

    python evaluate.py                                   # the report: sac, dagger, expert, bc, zero, random; 200 drops
    python evaluate.py --policies expert,expert_replan   # any of agents.registry.POLICIES
    python evaluate.py --model runs/X/model.zip --policies sac,zero --episodes 50 --json report.json
    python evaluate.py --plots docs/report                # PNG figures too
    python evaluate.py --policies expert --workers 8      # the drops spread over 8 processes (or --backend ray)
    python evaluate.py --env TwinBody-Goal-v0 --no-cases  # a desired posture per drop: the table by goal kind too
    python evaluate.py --env TwinBody-Robust-v0 --policies expert,expert_replan,sac,sac_robust --no-cases
    python evaluate.py --env TwinBody-Robust-v0 --policies dagger,dagger_lead --no-cases  # told the motors' lag

Drop ``i`` is ``env.reset(seed=SEED + i)``. Per policy: landing success rate with its 95% Wilson
interval, mean torque energy (N²·m²·s), energy relative to the expert on the drops both land,
orientation error at landing (median, 95th percentile), the largest residual rate at landing, and
the wall time per decision. The paper's two cases (Table I) are run too. By default everything runs
in this process, one drop after another, so the decision times are those of an idle core; with
``--workers`` or ``--backend ray`` the drops are spread (the landings are the same; the random
policy's draws are not). On ``TwinBody-Goal-v0`` the policies fly its flat observation
(``twinbody_gym.wrappers.FlatGoalObservation``; those trained on ``TwinBody-v0`` see its first 32
entries, that env's layout) and the report adds the table by goal kind. A learned policy is the
file shipped for the env: ``dagger`` on the goal env and on the Table I envs is the one trained on
the goal env (``agents.registry.PolicyEntry.shipped_by_env``), e.g. ``python evaluate.py --env
TwinBody-Case2-v0 --policies dagger``; ``dagger_aimed`` is that DAgger aimed on the model
(``agents.aiming``: at each release it is flown on a nominal copy of the env toward its goal and
goals tilted a few degrees off, then each of its members alone, and flies the drop as the first
flight that lands there). ``dagger_lead``, ``sac_lead`` and ``sac_robust_lead`` are those policies
told the env's motor time constant, as the expert is, their commands leading the lag
(``agents.lead``; on an env whose motors act at once, the policies themselves). Parallel workers
give torch one thread each (the workers share the cores). Errors in the arguments (a missing model
file, an unknown policy or env id) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym

import twinbody_gym
from agents.evaluation import EpisodeRecord, Trajectory, run_episode, run_policy, summarize
from agents.registry import POLICIES, PolicyLoadError, for_observation, one_thread_a_worker
from twinbody_gym.goals import GOAL_KINDS
from twinbody_gym.ids import CASE_ENV_IDS, ENV_ID, GOAL_ENV_ID
from twinbody_gym.parallel import BackendError, add_backend_arguments, backend_from_args
from twinbody_gym.seeds import REPORT_SEED
from twinbody_gym.wrappers import make_flat

#: The report's drops: env.reset(seed=SEED + i), i < DEFAULT_EPISODES (seed 0 by default).
DEFAULT_EPISODES = 200
#: The report's policies (README's table): the shipped learned ones, the expert and two baselines.
#: The other experts (``expert_replan``, ``expert_guided``, ...) take minutes more each; ask for them.
DEFAULT_POLICIES = ("sac", "dagger", "expert", "bc", "zero", "random")


class UsageError(Exception):
    """Bad input from the command line: reported in one line, exit status 2."""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for entry in POLICIES.values():
        if entry.option is not None:
            parser.add_argument(
                entry.option,
                type=Path,
                default=None,
                help=f"{entry.name} policy file (default: the shipped {entry.shipped.name})",
            )
    parser.add_argument(
        "--policies",
        default=",".join(DEFAULT_POLICIES),
        help=f"comma-separated, from {', '.join(POLICIES)} (default {','.join(DEFAULT_POLICIES)})",
    )
    parser.add_argument("--env", default=ENV_ID, help=f"env id of the drops (default {ENV_ID})")
    parser.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help=f"number of drops (default {DEFAULT_EPISODES})"
    )
    parser.add_argument(
        "--seed", type=int, default=REPORT_SEED, help=f"drop i is reset(seed=SEED + i) (default {REPORT_SEED})"
    )
    add_backend_arguments(parser, workers=1)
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
        raise UsageError(f"unknown env id {args.env!r}; registered: {', '.join([*twinbody_gym.ENV_IDS, GOAL_ENV_ID])}")
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    return list(dict.fromkeys(names))


_WORKER_POLICIES: dict[tuple, Any] = {}


def fly(name: str, path: Path | None, env_id: str, drops: int, seeds: list[int]) -> list[EpisodeRecord]:
    """The policy on the drops ``seeds`` of ``env_id``, in a worker (policy and env built once per worker)."""
    key = (name, path, env_id, drops)
    if key not in _WORKER_POLICIES:
        one_thread_a_worker()  # the workers share the cores
        env = make_flat(env_id)
        _WORKER_POLICIES[key] = (env, for_observation(POLICIES[name].load(env, path, drops), POLICIES[name], env))
    env, policy = _WORKER_POLICIES[key]
    return [run_episode(env, policy, seed, name) for seed in seeds]


def policy_file(args: argparse.Namespace, name: str) -> Path | None:
    """The file ``--<name>-model`` points the policy at (``None``: the shipped one, or no file)."""
    dest = POLICIES[name].dest
    return None if dest is None else getattr(args, dest)


def load_policy(name: str, env: gym.Env | None, path: Path | None = None, drops: int = 1) -> Any:
    """The policy ``name`` of :data:`agents.registry.POLICIES`; a bad file is a :class:`UsageError`."""
    try:
        return POLICIES[name].load(env, path, drops)
    except PolicyLoadError as err:
        raise UsageError(str(err)) from None


def load_sac(path: Path | None):
    """The SAC policy at ``path`` (default: the shipped one), as the report flies it."""
    return load_policy("sac", None, path)


def _shown(path: Path | None, name: str, env: gym.Env) -> str:
    shipped = POLICIES[name].shipped_for(env)
    return str(path) if path is not None else f"agents/pretrained/{shipped.name}"


def evaluate(args: argparse.Namespace, names: list[str]) -> dict[str, Any]:
    seeds = list(range(args.seed, args.seed + args.episodes))
    # Learned policies are loaded once per env id (the file shipped for it); the expert per env.
    loaded: dict[tuple[str, str], Any] = {}

    def policy(name: str, env: gym.Env, drops: int = 1) -> Any:
        if POLICIES[name].per_env:
            chosen = load_policy(name, env, policy_file(args, name), drops)
        else:
            key = (name, env.spec.id)
            if key not in loaded:
                loaded[key] = load_policy(name, env, policy_file(args, name))
            chosen = loaded[key]
        try:
            return for_observation(chosen, POLICIES[name], env)
        except PolicyLoadError as err:
            raise UsageError(str(err)) from None

    env = make_flat(args.env)
    for n in names:  # a bad file fails fast, before any drop is flown
        if not POLICIES[n].per_env or POLICIES[n].dest is not None:  # (not the experts: seconds to build)
            policy(n, env)
    backend = backend_from_args(args, items=len(seeds))
    # The expert first: the other policies' energy ratios are taken against it.
    order = sorted(names, key=lambda n: n != "expert")
    records = {}
    with backend:
        for n in order:
            if backend.name == "process" and backend.workers == 1:  # in this process, as the report's timings are
                records[n] = run_policy(env, policy(n, env, len(seeds)), seeds, n, progress=not args.no_progress)
            else:
                work = functools.partial(fly, n, policy_file(args, n), args.env, len(seeds))
                records[n] = backend.map(work, seeds, chunk=10, desc=f"{n:>8}", progress=not args.no_progress)
    expert = records.get("expert")
    report: dict[str, Any] = {"env": args.env, "seed": args.seed, "episodes": args.episodes}
    for name, entry in POLICIES.items():  # the policy files flown: report["model"] (SAC), ["dagger_model"]...
        if entry.option is not None:
            report[entry.dest] = _shown(policy_file(args, name), name, env) if name in names else None
    report["policies"] = {n: summarize(records[n], expert) for n in names}
    kinds = [k for k in GOAL_KINDS if any(r.goal_kind == k for r in records[names[0]])]
    if kinds:  # TwinBody-Goal-v0: the same summaries, by goal kind
        report["by_goal_kind"] = {
            k: {n: summarize([r for r in records[n] if r.goal_kind == k], expert) for n in names} for k in kinds
        }
    report["drops"] = [r.to_dict() for n in names for r in records[n]]
    if not args.no_cases:
        report["cases"] = {}
        report["trajectories"] = {}
        for case, env_id in CASE_ENV_IDS.items():
            case_env = gym.make(env_id)
            report["cases"][f"case{case}"], report["trajectories"][f"case{case}"] = {}, {}
            for n in names:
                traj = Trajectory()
                record = run_episode(case_env, policy(n, case_env), seed=0, name=n, trajectory=traj)
                report["cases"][f"case{case}"][n] = record.to_dict()
                if POLICIES[n].option is not None:  # the file flown: the one shipped for the case's env
                    report["cases"][f"case{case}"][n]["model"] = _shown(policy_file(args, n), n, case_env)
                report["trajectories"][f"case{case}"][n] = traj
    return report


def print_table(report: dict[str, Any]) -> None:
    print(f"\n{report['episodes']} drops of {report['env']} (seed {report['seed']}); model {report['model']}")
    width = max(8, *map(len, report["policies"]))  # the names in one column
    header = (
        f"{'policy':<{width}} {'success':>8} {'95% CI':>13} {'energy':>10} {'vs expert':>9} "
        f"{'err med':>8} {'err p95':>8} {'rate med':>8} {'ms/step':>8} {'1st ms':>8}"
    )
    print(header)
    print("-" * len(header))
    for name, s in report["policies"].items():
        lo, hi = s["success_ci95"]
        ratio = "-" if s["energy_ratio_to_expert"] is None else f"{s['energy_ratio_to_expert']:.2f}x"
        print(
            f"{name:<{width}} {s['success_rate']:>8.1%} {f'{lo:.0%}-{hi:.0%}':>13} {s['energy_mean']:>10.3g} {ratio:>9} "
            f"{_deg(s['orientation_error_deg_median'])} {_deg(s['orientation_error_deg_p95'])} "
            f"{_num(s['max_rate_median'])} {s['decision_time_ms_mean']:>8.3f} {s['first_decision_ms_median']:>8.1f}"
        )
    print(
        "energy: mean torque energy (N²·m²·s); vs expert: on the drops both land; err: orientation error at landing "
        "(deg); rate: largest body or hinge rate at landing (rad/s); ms/step: mean decision time; 1st ms: median "
        "time of a drop's first decision (the expert's plan)"
    )
    for kind, by_policy in report.get("by_goal_kind", {}).items():
        cells = ", ".join(f"{n} {s['success_rate']:.0%}" for n, s in by_policy.items())
        print(f"goal kind {kind} ({next(iter(by_policy.values()))['episodes']} drops): {cells}")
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
    except (UsageError, BackendError) as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    print_table(report)
    write_outputs(report, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
