"""The robustness table: both experts and the learned policies as each perturbation is turned up.

Conditions: the nominal drop; each group of :data:`twinbody_gym.perturbations.GROUPS` (release spin,
sensors, motors, model errors) alone at ``--levels`` times its ``TwinBody-Robust-v0`` level
(:data:`~twinbody_gym.perturbations.ROBUST`); then all of them together at those levels. Drop ``i``
of every condition is ``TwinBody-v0``'s ``reset(seed=SEED + i)`` with the condition's perturbations
as ``gym.make`` arguments: the same drop for every policy and condition (and the same spin
direction, sensor and model draws at every level, :mod:`twinbody_gym.perturbations`). The drops
(seeds 3,000,000 on) are none that a shipped policy trained on or was selected on.

Policies (``--policies``, from :data:`agents.registry.POLICIES`): ``expert`` (plans once at release,
tracks with TVLQR), ``expert_replan_guided_margin`` (``evaluate.py``'s ``expert_replan``: re-plans
every 50 ms within 30 ms, its first plan from the shipped DAgger's flight within 1.6 s, its plans
4 mm clear of an R-body touch: :mod:`twinbody_gym.replanning`,
:func:`agents.warm_start.guided_expert`; ``expert_replan`` here is 0.14.0's, its first plan the
cascade's within 1.8 s, 1 mm clear), ``dagger`` and ``sac`` (trained on nominal drops),
``sac_robust`` (the same recipe trained on ``TwinBody-Robust-v0``), and each of these three told
the motors' time constant as the experts are, its commands leading their lag (``dagger_lead``,
``sac_lead``, ``sac_robust_lead``: :mod:`agents.lead`). Both experts know the sensors' and motors'
specifications (``ExpertPolicy.for_env``), not the episode's draws; their model is nominal.

    python bench/robustness.py --drops 40 --json bench/results/robustness.json --plot docs/robustness.png
    python bench/robustness.py --replot bench/results/robustness.json --plot docs/robustness.png

Other drops than the table's: ``--seed`` (the first drop's). ``--conditions`` may also name
``all-<group>@<level>``, every perturbation at that level but one group's (not in the default
table): what that group costs among the rest. ``--expert-option KEY=VALUE`` (repeatable) flies
the experts with a re-plan budget (``replan_budget``, s; ``replan_iterations``) or a terminal
R-body clearance (``clearance``, m) changed; their records are named ``<arm>[KEY=VALUE;...]``,
so that a journal keeps them apart from the arm as it is:

    python bench/robustness.py --seed 3000060 --drops 30 --policies expert_replan_guided_margin \
        --conditions all@2,all-sensors@2 --expert-option replan_budget=0.06 --json F

Each finished (condition, policy, drop) goes to ``<json>.journal`` at once: an interrupted run
resumes where it stopped, and a policy added later flies only its own drops. The summary holds the
success rate of each policy in each condition (Wilson 95% interval), each re-planning expert's
re-plan times (median, p95; 0.14.0's ``expert_replan`` also its share accepted), and every
expert's first-plan times.

Last line: ``replan_vs_once_landings: X``, the re-planning expert's landings (``evaluate.py``'s
``expert_replan``, :data:`REPLANNER` here) over the plan-once expert's, summed over the perturbed
conditions, in the same run.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from agents.dagger import LABEL_CLEARANCE
from agents.evaluation import run_episode, wilson_interval
from agents.registry import POLICIES, PolicyLoadError, one_thread_a_worker
from agents.warm_start import GUIDED_ITERATION_BUDGET, GUIDED_STAGES, GUIDED_TIME_BUDGET, PolicyGuess
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.ids import ENV_ID
from twinbody_gym.library import PlanLibrary
from twinbody_gym.ocp import SHOOTING_DT, LandingOCP, TerminalSet
from twinbody_gym.parallel import BackendError, add_backend_arguments, backend_from_args
from twinbody_gym.perturbations import GROUPS, ROBUST, Perturbations
from twinbody_gym.replanning import FIRST_PLAN_BUDGET, REPLAN_ITERATIONS, ReplanningExpert
from twinbody_gym.seeds import ROBUSTNESS_SEED

#: Drop i of every condition is reset(seed=SEED + i).
SEED = ROBUSTNESS_SEED
LEVELS = (0.5, 1.0, 2.0)
#: The re-planning expert of ``evaluate.py --policies expert_replan`` since 0.26.0 (guided, 4 mm clear);
#: this bench's ``expert_replan`` is 0.14.0's, which it was until then.
REPLANNER = "expert_replan_guided_margin"
POLICY_NAMES = ("expert", REPLANNER, "dagger", "sac", "sac_robust", "dagger_lead", "sac_lead", "sac_robust_lead")
#: The policies the figure draws (where flown in every condition): the table has every arm.
PLOTTED = ("expert", REPLANNER, "expert_margin", "dagger", "sac", "sac_robust", "dagger_lead")
#: The experts, built here on solvers shared by every condition. Not in the default list:
#: ``expert_replan_unbounded``, the re-planning expert without its time budgets (the whole cascade at
#: release, re-plans ended by IPOPT's iteration limit alone; its records are 0.10.0's, on the 20 ms
#: grid re-plans had then), ``expert_replan_first_unbounded``, without the first plan's budget only
#: (the plan-once expert's plan at release, then re-plans within their budget), and
#: ``expert_replan_iterations``, as ``expert_replan_unbounded`` on the first plan's 20 ms grid
#: (``SHOOTING_DT``) instead of the re-plans' 40 ms: what each budget, and the grid, cost in landings;
#: ``expert_margin``, the plan-once expert with plans that end with the R-body 4 mm clear of the
#: L-body's lowest point (the DAgger labels' margin) instead of 1 mm: where the two experts differ,
#: it is mostly which body touches first; ``expert_replan_margin``, ``expert_replan_iterations``
#: with that margin (its first plan's terminal set, which its re-plans keep); ``expert_guided``,
#: the plan-once expert whose first plan starts from the shipped DAgger's flight of the nominal
#: drop within 1.6 s (:mod:`agents.warm_start`), and ``expert_replan_guided``, ``expert_replan``
#: with that first plan; ``expert_replan_guided_margin`` and ``expert_replan_margin_budgeted``,
#: ``expert_replan_guided`` and ``expert_replan`` (their time budgets kept) with the 4 mm margin, and
#: ``expert_guided_margin``, ``expert_guided`` with it (the first of them without its re-plans);
#: ``expert_replan_reproducible`` (``evaluate.py``'s, 0.28.0), ``expert_replan_guided_margin`` within
#: iteration budgets instead of its time budgets (``agents.warm_start.guided_expert``'s ``reproducible``).
EXPERTS = (
    "expert",
    "expert_replan",
    "expert_replan_unbounded",
    "expert_replan_first_unbounded",
    "expert_replan_iterations",
    "expert_margin",
    "expert_replan_margin",
    "expert_guided",
    "expert_replan_guided",
    "expert_replan_guided_margin",
    "expert_replan_margin_budgeted",
    "expert_guided_margin",
    "expert_replan_reproducible",
)
#: The experts that plan once.
PLAN_ONCE = ("expert", "expert_margin", "expert_guided", "expert_guided_margin")
#: The experts whose first plan is the cascade's within the re-planner's budget (``FIRST_PLAN_BUDGET``).
BUDGETED = ("expert_replan", "expert_replan_margin_budgeted")
#: The experts whose first plan starts from the shipped DAgger's flight.
GUIDED = (
    "expert_guided",
    "expert_replan_guided",
    "expert_replan_guided_margin",
    "expert_guided_margin",
    "expert_replan_reproducible",
)
#: The guided experts whose budgets are IPOPT iterations, not seconds.
REPRODUCIBLE = ("expert_replan_reproducible",)
#: The experts whose plans end with the R-body 4 mm clear (the DAgger labels' margin), not 1 mm.
MARGIN = (
    "expert_margin",
    "expert_replan_margin",
    "expert_replan_guided_margin",
    "expert_replan_margin_budgeted",
    "expert_guided_margin",
    "expert_replan_reproducible",
)
#: Each expert's first-plan solver's arguments besides the library and ``jit`` (none: the defaults,
#: no time budget).
OCP_KWARGS: dict[str, dict[str, Any]] = {
    name: {
        **({"time_budget": FIRST_PLAN_BUDGET} if name in BUDGETED else {}),
        **({"time_budget": GUIDED_TIME_BUDGET, "stages": GUIDED_STAGES} if name in GUIDED else {}),
        **({"terminal": TerminalSet(clearance=LABEL_CLEARANCE)} if name in MARGIN else {}),
        **(
            {"time_budget": None, "iteration_budget": GUIDED_ITERATION_BUDGET, "stop_at_budget": True}
            if name in REPRODUCIBLE
            else {}
        ),
    }
    for name in EXPERTS
}
#: Each expert's arguments besides the solvers.
EXPERT_KWARGS: dict[str, dict[str, float | None]] = {
    "expert_replan_unbounded": {"replan_budget": 1e3},
    "expert_replan_iterations": {"replan_budget": 1e3, "replan_dt": SHOOTING_DT},
    "expert_replan_margin": {"replan_budget": 1e3, "replan_dt": SHOOTING_DT},
    "expert_replan_reproducible": {"replan_budget": None, "replan_iterations": REPLAN_ITERATIONS},
}


def conditions(levels: tuple[float, ...] = LEVELS, leave_one_out: bool = False) -> dict[str, Perturbations]:
    """The table's conditions by name: ``nominal``, ``<group>@<level>``, ``all@<level>``; with
    ``leave_one_out`` also ``all-<group>@<level>``, all together but that group (flown only when
    ``--conditions`` names them: what each group costs among the rest)."""
    out = {"nominal": Perturbations()}
    for group in (*GROUPS, "all"):
        for level in levels:
            scaled = ROBUST.scaled(level)
            out[f"{group}@{level:g}"] = scaled if group == "all" else scaled.only(group)
    if leave_one_out:
        for group in GROUPS:
            for level in levels:
                out[f"all-{group}@{level:g}"] = ROBUST.scaled(level).without(group)
    return out


#: ``--expert-option`` keys: the re-plans' budgets (:class:`~twinbody_gym.replanning.ReplanningExpert`'s
#: arguments) and the R-body clearance (m) of an expert's terminal set (its first plan's; its re-plans
#: keep it).
REPLAN_OPTIONS = ("replan_budget", "replan_iterations")
EXPERT_OPTIONS = (*REPLAN_OPTIONS, "clearance")


def _option_value(key: str, text: str) -> float:
    return int(text) if key == "replan_iterations" else float(text)


def arm(policy: str) -> tuple[str, dict[str, float]]:
    """A policy name and its ``--expert-option`` values: ``expert_replan[replan_budget=0.06]`` is
    ``("expert_replan", {"replan_budget": 0.06})``; the records keep the whole name."""
    base, _, rest = policy.partition("[")
    options = {}
    for item in filter(None, rest.rstrip("]").split(";")):
        key, _, value = item.partition("=")
        options[key] = _option_value(key, value)
    return base, options


def option_suffix(options: list[str]) -> str:
    """The policy-name suffix of ``--expert-option KEY=VALUE`` items (``""`` for none); a bad key or
    value raises ``ValueError`` naming it."""
    parsed = []
    for item in options:
        key, sep, value = item.partition("=")
        if key not in EXPERT_OPTIONS or not sep:
            raise ValueError(f"--expert-option must be KEY=VALUE with KEY one of {', '.join(EXPERT_OPTIONS)}, got {item!r}")
        try:
            number = _option_value(key, value)
        except ValueError:
            number = math.nan
        if not (math.isfinite(number) and number > 0):
            raise ValueError(f"--expert-option {key} must be a number > 0, got {value!r}")
        parsed.append(f"{key}={number:g}")
    return f"[{';'.join(parsed)}]" if parsed else ""


# ---------------------------------------------------------------------- one worker's state
_ENVS: dict[str, gym.Env] = {}
_OCPS: dict[str, LandingOCP] = {}  # per expert kind: the first plan's solver, its NLPs reused across conditions
_REPLANNERS: dict[str, LandingOCP] = {}  # per re-planning expert: the re-plans' solver
_LEARNED: dict[tuple[str, int | None], Any] = {}
_COMPILED: set[str] = set()  # the experts compiled in this worker
_GUESS: dict[str, PolicyGuess] = {}  # the guided experts' shared proposal (the shipped DAgger's flight)


def _env(name: str, perturbations: Perturbations) -> gym.Env:
    if name not in _ENVS:
        _ENVS[name] = gym.make(ENV_ID, perturbations=perturbations)
    return _ENVS[name]


def _expert(policy: str, env: gym.Env) -> ExpertPolicy:
    """The expert ``policy`` (an arm of :data:`EXPERTS`, with its ``--expert-option`` values) for
    this condition's sensors and motors, on solvers shared by all conditions."""
    base = env.unwrapped
    name, options = arm(policy)
    if policy not in _OCPS:
        library = PlanLibrary.default(base.params, base.dt, base.default_target.face)
        ocp_kwargs = dict(OCP_KWARGS.get(name, {}))
        if "clearance" in options:
            ocp_kwargs["terminal"] = TerminalSet(clearance=options["clearance"])
        _OCPS[policy] = LandingOCP(base.params, control_period=base.dt, library=library, jit=True, **ocp_kwargs)
        _OCPS[policy].compile()
    kwargs: dict[str, Any] = {**EXPERT_KWARGS.get(name, {}), **{k: v for k, v in options.items() if k in REPLAN_OPTIONS}}
    if name in GUIDED:  # the nominal drop flown by the shipped DAgger: the model the expert knows
        if not _GUESS:
            _GUESS["dagger"] = PolicyGuess(_learned("dagger", env, {}), ENV_ID)
        kwargs["first_guess"] = _GUESS["dagger"]
    if name in PLAN_ONCE:
        expert = ExpertPolicy.for_env(env, ocp=_OCPS[policy], **kwargs)
    else:
        expert = ReplanningExpert.for_env(env, ocp=_OCPS[policy], replanner=_REPLANNERS.get(policy), **kwargs)
        _REPLANNERS[policy] = expert.replanner
    if policy not in _COMPILED:  # the re-plans' solver and the expert's own functions, before the clock runs
        expert.compile()
        _COMPILED.add(policy)
    return expert


def _file(policy: str, paths: dict[str, str | None]) -> Path | None:
    """The file ``policy`` flies: ``paths``' for it, or for its base where it wraps one (``None``:
    the shipped one)."""
    path = paths.get(POLICIES[policy].file_of or policy)
    return None if path is None else Path(path)


def _learned(policy: str, env: gym.Env, paths: dict[str, str | None]) -> Any:
    # A per-env policy (one led by the motors' data sheet) is built for each condition's env.
    key = (policy, id(env)) if POLICIES[policy].per_env else (policy, None)
    if key not in _LEARNED:
        one_thread_a_worker()  # the workers share the cores
        _LEARNED[key] = POLICIES[policy].load(env, _file(policy, paths), 1)
    return _LEARNED[key]


def fly(levels: tuple[float, ...], paths: dict[str, str | None], items: list[tuple[str, str, int]]) -> list[dict]:
    """Each ``(condition, policy, seed)``: one record."""
    table = conditions(levels, leave_one_out=True)
    out = []
    for condition, policy, seed in items:
        env = _env(condition, table[condition])
        name = arm(policy)[0]
        actor = _expert(policy, env) if name in EXPERTS else _learned(policy, env, paths)
        start = len(getattr(actor, "replans", []))
        r = run_episode(env, actor, seed, policy)
        record = {
            "condition": condition,
            "policy": policy,
            "seed": seed,
            "success": r.success,
            "energy": r.energy,
            "orientation_error_deg": None if math.isnan(r.orientation_error_deg) else r.orientation_error_deg,
            "contact_body": r.contact_body,
            "first_decision_ms": r.decision_time_first_ms,
        }
        if name in EXPERTS:
            record["plan_status"] = actor.plans[0].solution.status if actor.plans else None
        if name.startswith("expert_replan"):
            replans = actor.replans[start:]
            record["replan_seconds"] = [round(p.seconds, 5) for p in replans]
            record["replans_accepted"] = sum(p.accepted for p in replans)
        out.append(record)
    return out


# ---------------------------------------------------------------------- the summary
def summarize(records: list[dict], names: list[str], policies: list[str]) -> dict[str, Any]:
    table: dict[str, dict[str, Any]] = {}
    for c in names:
        table[c] = {}
        for p in policies:
            rs = [r for r in records if r["condition"] == c and r["policy"] == p]
            wins = sum(r["success"] for r in rs)
            table[c][p] = {
                "landed": wins,
                "drops": len(rs),
                "success_rate": wins / len(rs) if rs else None,
                "success_ci95": list(wilson_interval(wins, len(rs))) if rs else None,
            }
    out: dict[str, Any] = {"table": table}
    replan = [r for r in records if r["policy"] == "expert_replan"]  # the budgeted one
    seconds = np.array([s for r in replan for s in r["replan_seconds"]])
    if len(seconds):
        out["replan_seconds_median"] = float(np.median(seconds))
        out["replan_seconds_p95"] = float(np.percentile(seconds, 95))
        out["replans"] = len(seconds)
        out["replans_accepted"] = float(sum(r["replans_accepted"] for r in replan) / len(seconds))
    for p in [q for q in policies if arm(q)[0] in EXPERTS]:
        first = np.array([r["first_decision_ms"] for r in records if r["policy"] == p]) / 1e3
        if len(first):
            out[f"{p}_first_plan_seconds_median"] = float(np.median(first))
            out[f"{p}_first_plan_seconds_p95"] = float(np.percentile(first, 95))
        seconds = np.array([s for r in records if r["policy"] == p for s in r.get("replan_seconds", [])])
        if len(seconds):
            out[f"{p}_replan_seconds_median"] = float(np.median(seconds))
            out[f"{p}_replan_seconds_p95"] = float(np.percentile(seconds, 95))
    return out


def plot(summary: dict[str, Any], path: Path) -> None:
    """Success against level, one panel per group and one for all together, a line per policy."""
    from twinbody_gym.plotting import pyplot

    plt = pyplot()
    table, levels = summary["table"], summary["levels"]
    policies = [p for p in summary["policies"] if p in PLOTTED]
    panels = (*GROUPS, "all")
    fig, axes = plt.subplots(1, len(panels), figsize=(3.0 * len(panels), 3.2), sharey=True)
    for ax, group in zip(axes, panels):
        xs = [0.0, *levels]
        for p in policies:
            cells = [table["nominal"][p], *(table[f"{group}@{lv:g}"][p] for lv in levels)]
            if any(c["drops"] == 0 for c in cells):
                continue
            ys = np.array([c["success_rate"] for c in cells])
            lo, hi = np.array([c["success_ci95"] for c in cells]).T
            line = ax.plot(xs, ys, marker="o", label=p)[0]
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.12)
        ax.set_title(group if group != "all" else "all together", fontsize=10)
        ax.set_xlabel(f"level (x {ENV_ID.replace('-v0', '-Robust-v0')}'s)", fontsize=8)
        ax.set_xticks(xs)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("landing success")
    axes[0].set_ylim(0, 1)
    drawn = [ax for ax in axes if ax.lines]
    if drawn:  # one legend for all panels, below them: inside one it hides the curves
        handles, labels = drawn[-1].get_legend_handles_labels()
        fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=len(labels), frameon=False)
    fig.suptitle(f"{summary['drops']} drops per condition, the same for every policy (95% Wilson bands)", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(summary: dict[str, Any]) -> str:
    """The table as Markdown: a row per condition, landings per policy."""
    policies = summary["policies"]
    lines = ["| condition | " + " | ".join(policies) + " |", "| --- |" + " ---: |" * len(policies)]
    for c, row in summary["table"].items():
        cells = [f"{row[p]['landed']}/{row[p]['drops']}" if row[p]["drops"] else "-" for p in policies]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=40, help="drops per condition")
    parser.add_argument("--seed", type=int, default=SEED, help=f"the first drop's seed (default {SEED:,}: the table's)")
    parser.add_argument("--levels", default=",".join(f"{lv:g}" for lv in LEVELS), help="levels, times ROBUST's")
    parser.add_argument("--policies", default=",".join(POLICY_NAMES), help="comma-separated policy names")
    parser.add_argument(
        "--conditions", default=None, help="fly only these conditions (default: the table's); all-<group>@<level>: all but that group"
    )
    parser.add_argument(
        "--expert-option", action="append", default=[], metavar="KEY=VALUE",
        help=f"fly the experts with this changed ({', '.join(EXPERT_OPTIONS)}); their records are named <arm>[KEY=VALUE]",
    )  # fmt: skip
    parser.add_argument(
        "--sac-robust-model", default=None, help="the sac_robust (and sac_robust_lead) policy's file (default: shipped)"
    )
    parser.add_argument("--json", type=Path, default=None, help="the summary; <json>.journal holds each drop")
    parser.add_argument("--plot", type=Path, default=None, help="a PNG of success against level")
    parser.add_argument("--replot", type=Path, default=None, help="only plot this summary")
    add_backend_arguments(parser)
    args = parser.parse_args(argv)
    if args.replot is not None:
        if not args.replot.is_file() or args.plot is None:
            print(f"error: --replot needs --plot and an existing file (got {args.replot})")
            return 2
        plot(json.loads(args.replot.read_text()), args.plot)
        return 0
    policies = [p for p in args.policies.split(",") if p]
    unknown = [p for p in policies if p not in POLICIES and p not in EXPERTS]
    try:
        suffix = option_suffix(args.expert_option)
    except ValueError as err:
        print(f"error: {err}")
        return 2
    replanning = any(item.partition("=")[0] in REPLAN_OPTIONS for item in args.expert_option)
    once = [p for p in policies if p in PLAN_ONCE]
    if replanning and once:
        print(f"error: --expert-option {', '.join(args.expert_option)} is for re-planning experts, not {', '.join(once)}")
        return 2
    policies = [f"{p}{suffix}" if p in EXPERTS else p for p in policies]
    try:
        levels = tuple(float(v) for v in args.levels.split(",") if v)
    except ValueError:
        levels = ()
    if args.json is None or args.drops < 1 or unknown or not policies or not levels or min(levels) <= 0:
        print(
            f"error: --json is required, --drops >= 1 (got {args.drops}), --policies from {', '.join(POLICIES)} "
            f"(unknown: {', '.join(unknown) or 'none'}), --levels positive numbers (got {args.levels!r})"
        )
        return 2
    names = list(conditions(levels))
    known = list(conditions(levels, leave_one_out=True))
    flown = names if args.conditions is None else [c for c in args.conditions.split(",") if c]
    if set(flown) - set(known) or not flown:
        print(f"error: --conditions from {', '.join(known)}, got {args.conditions!r}")
        return 2
    paths = {"sac_robust": args.sac_robust_model}
    probe = gym.make(ENV_ID)
    for p in policies:  # a missing or unreadable file fails now, not in a worker an hour in
        if arm(p)[0] not in EXPERTS:
            try:
                POLICIES[p].load(probe, _file(p, paths), 1)
            except PolicyLoadError as err:
                print(f"error: {err}")
                return 2
    journal = args.json.with_name(args.json.name + ".journal")
    done = [json.loads(line) for line in journal.read_text().splitlines()] if journal.exists() else []
    # One record per (condition, policy, drop): runs of several policies may share a journal.
    done = list({(r["condition"], r["policy"], r["seed"]): r for r in done}.values())
    have = {(r["condition"], r["policy"], r["seed"]) for r in done}
    seeds = range(args.seed, args.seed + args.drops)
    # By policy, then seed: a worker's chunk keeps one policy (and its solvers) warm.
    todo = [(c, p, s) for p in policies for s in seeds for c in flown if (c, p, s) not in have]
    try:
        backend = backend_from_args(args, items=len(todo))
    except BackendError as err:
        print(f"error: {err}")
        return 2
    journal.parent.mkdir(parents=True, exist_ok=True)
    started = time.time()
    with backend, journal.open("a") as out:
        work = functools.partial(fly, levels, paths)
        for _, records in backend.iter_chunks(work, todo, chunk=len(flown)):
            for r in records:
                out.write(json.dumps(r) + "\n")
                done.append(r)
            out.flush()
            landed = sum(r["success"] for r in records)
            print(f"[{time.time() - started:7.0f} s] {records[0]['policy']:<14} drop {records[0]['seed']}: "
                  f"{landed}/{len(records)} conditions landed", flush=True)  # fmt: skip
    # The summary holds every policy of the journal (a later run may add one or fly one again), on
    # these drops, in one order whichever run wrote it last.
    order = [*POLICY_NAMES, *EXPERTS]
    present = set(policies) | {r["policy"] for r in done}
    policies = sorted(present, key=lambda p: (order.index(p) if p in order else len(order), p))
    # The table's conditions, then any leave-one-out ones flown (now or by an earlier run).
    seen = {r["condition"] for r in done} | set(flown)
    names = [c for c in known if c in names or c in seen]
    records = [r for r in done if r["condition"] in names and r["policy"] in policies and r["seed"] in seeds]
    table = conditions(levels, leave_one_out=True)
    summary = {"drops": args.drops, "seed": args.seed, "levels": list(levels), "policies": policies, "conditions": {
        c: {k: v for k, v in vars(table[c]).items() if v} for c in names
    }}  # fmt: skip
    summary.update(summarize(records, names, policies))
    summary["records"] = sorted(records, key=lambda r: (r["policy"], r["condition"], r["seed"]))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(summary, indent=1) + "\n")
    if args.plot is not None:
        plot(summary, args.plot)
    print(markdown(summary))
    for key in (f"{REPLANNER}_replan_seconds_median", f"{REPLANNER}_replan_seconds_p95"):
        if key in summary:
            print(f"{key}: {summary[key]:.4g}")
    if {"expert", REPLANNER} <= set(policies):
        perturbed = [c for c in conditions(levels) if c != "nominal"]
        once = sum(summary["table"][c]["expert"]["landed"] for c in perturbed)
        replan = sum(summary["table"][c][REPLANNER]["landed"] for c in perturbed)
        print(f"replan_vs_once_landings: {replan / max(once, 1):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
