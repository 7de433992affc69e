"""Reachability map: which drops the expert can land within tau_max, with SAC's landings on top.

Over a grid of initial tilts (the L-body's orientation error to the target at release, 0-180°) and
release heights, ``--drops`` drops per cell (:func:`twinbody_gym.cases.tilted_drop`: tilt
direction, yaw and hinge angles random, released at rest, target the battery face). The expert
solves every drop (in one process per core); SAC (the shipped policy, or ``--model``) flies the
same drops. Where the expert's plan is infeasible the limit is the physics (τmax and the fall
time, as far as a local optimiser can tell); where the expert lands and SAC does not, the limit is
the learning.

    python bench/reachability.py --json bench/results/reachability.json --plot docs/reachability.png
    python bench/reachability.py --replot bench/results/reachability.json --plot docs/reachability.png

Last line: ``sac_to_expert_landings: X``, SAC's landings on the grid over the expert's.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root (agents/ is not installed)

import twinbody_gym  # noqa: F401  (registers the envs)
from agents.evaluation import run_episode
from agents.sac import PRETRAINED_MODEL
from twinbody_gym.cases import RANDOM_HEIGHT_RANGE, tilted_drop
from twinbody_gym.expert import process_expert
from twinbody_gym.ids import ENV_ID
from twinbody_gym.ocp import JIT_MIN_SOLVES
from twinbody_gym.parallel import BackendError, add_backend_arguments, backend_from_args
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.plotting import pyplot


def grid_drops(
    tilts_deg: list[float], heights: list[float], per_cell: int, seed: int, params: TwinBodyParams
) -> list[dict[str, Any]]:
    """The drops of the map; a cell's drops depend on its tilt, height and the seed only."""
    drops = []
    for tilt in tilts_deg:
        for height in heights:
            rng = np.random.default_rng([seed, round(tilt * 1000), round(height * 1000)])
            for k in range(per_cell):
                drop = tilted_drop(rng, params, math.radians(tilt), height)
                drops.append({"tilt_deg": tilt, "height": height, "k": k, "posture": drop.posture.tolist()})
    return drops


def _options(drop: dict[str, Any]) -> dict[str, Any]:
    return {"posture": drop["posture"], "height": drop["height"], "target": "back"}


def _landing(record: Any) -> dict[str, Any]:
    keys = ("success", "orientation_error_deg", "max_rate", "contact_body", "energy")
    return {k: getattr(record, k) for k in keys}


def _expert_on(physics: dict[str, Any], jit: bool, drops: list[dict[str, Any]]) -> list[dict[str, Any]]:
    env = gym.make(ENV_ID, **physics)
    expert = process_expert(env, jit)
    out = []
    for drop in drops:
        result = _landing(run_episode(env, expert, seed=0, name="expert", options=_options(drop)))
        plan = expert.plans[0].solution
        result["plan"] = plan.status  # "optimal" or "feasible": the terminal set met in the analytic model
        # How hard the search looked: NLPs tried, IPOPT iterations, the best plan's distance to the set.
        result.update(stage=plan.stage, nlps=len(plan.attempts), iterations=plan.iterations, residual=plan.residual)
        out.append(result)
    return out


def run_map(args: argparse.Namespace) -> dict[str, Any]:
    physics = {} if args.tau_max is None else {"tau_max": args.tau_max}
    tilts = [float(t) for t in np.arange(0.0, 180.0 + 1e-9, args.tilt_step)]
    heights = [float(h) for h in np.round(np.linspace(*RANDOM_HEIGHT_RANGE, args.heights), 4)]
    env = gym.make(ENV_ID, **physics)
    drops = grid_drops(tilts, heights, args.drops, args.seed, env.unwrapped.params)
    sac = None
    if not args.no_sac:
        from stable_baselines3 import SAC

        sac = SAC.load(args.model, device="cpu")
        for drop in tqdm(drops, desc="     sac", unit="drop", disable=args.no_progress):
            drop["sac"] = _landing(run_episode(env, sac, seed=0, name="sac", options=_options(drop)))
    work = functools.partial(_expert_on, physics, len(drops) >= JIT_MIN_SOLVES)
    backend = backend_from_args(args, items=len(drops))
    for drop, result in zip(drops, backend.map(work, drops, chunk=4, desc="  expert", progress=not args.no_progress)):
        drop["expert"] = result
    return {
        "env": ENV_ID,
        "tau_max": env.unwrapped.params.tau_max,
        "tilts_deg": tilts,
        "heights": heights,
        "drops_per_cell": args.drops,
        "seed": args.seed,
        "model": None if sac is None else str(args.model),
        "drops": drops,
    }


def cell_counts(data: dict[str, Any], policy: str, key: str = "success") -> np.ndarray:
    """Per cell (height, tilt): how many drops ``policy`` landed (or, with key="plan", solved)."""
    tilts, heights = data["tilts_deg"], data["heights"]
    counts = np.zeros((len(heights), len(tilts)))
    for d in data["drops"]:
        if policy in d:
            value = d[policy][key]
            counts[heights.index(d["height"]), tilts.index(d["tilt_deg"])] += (
                value in ("optimal", "feasible") if key == "plan" else value
            )
    return counts


def plot_map(data: dict[str, Any], path: Path) -> None:
    plt = pyplot()
    tilts, heights, n = np.array(data["tilts_deg"]), np.array(data["heights"]), data["drops_per_cell"]
    dx = tilts[1] - tilts[0] if len(tilts) > 1 else 20.0
    dy = heights[1] - heights[0] if len(heights) > 1 else 0.2
    x_edges = np.r_[tilts - dx / 2, tilts[-1] + dx / 2]
    y_edges = np.r_[heights - dy / 2, heights[-1] + dy / 2]
    expert = cell_counts(data, "expert") / n
    fig, (ax, side) = plt.subplots(1, 2, figsize=(13, 5), gridspec_kw={"width_ratios": [2.2, 1]})
    mesh = ax.pcolormesh(x_edges, y_edges, expert * 100, cmap="Blues", vmin=0, vmax=100, shading="flat")
    fig.colorbar(mesh, ax=ax, label="expert lands (% of the cell's drops)")
    offsets = (np.arange(n) - (n - 1) / 2) * dx / (n + 1)
    # SAC's landings in the lower part of a cell, the infeasible plans in the upper part.
    for label, keep, row, style in (
        ("a drop SAC lands", lambda d: "sac" in d and d["sac"]["success"], -0.2,
         {"marker": "o", "color": "tab:orange", "edgecolors": "k", "s": 36}),
        ("expert's plan infeasible (terminal set unmet)", lambda d: d["expert"]["plan"] not in ("optimal", "feasible"), 0.2,
         {"marker": "x", "color": "0.35", "s": 22}),
    ):  # fmt: skip
        pts = [(d["tilt_deg"] + offsets[d["k"]], d["height"] + row * dy) for d in data["drops"] if keep(d)]
        if pts:
            xs, ys = zip(*pts)
            ax.scatter(xs, ys, label=label, zorder=3, linewidths=0.8, **style)
    ax.set_xlabel("initial tilt from the battery face down (deg)")
    ax.set_ylabel("release height of the centre of mass (m)")
    ax.set_xticks(tilts)
    ax.set_yticks(heights)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8)
    ax.set_title(f"{n} drops per cell, tau_max = {data['tau_max']:.3g} N·m", fontsize=9)
    rates = {"expert lands": cell_counts(data, "expert"), "expert's plan feasible": cell_counts(data, "expert", "plan")}
    if any("sac" in d for d in data["drops"]):
        rates["SAC lands"] = cell_counts(data, "sac")
    for (label, counts), (style, color) in zip(rates.items(), (("-o", "tab:blue"), (":", "0.4"), ("-s", "tab:orange"))):
        side.plot(tilts, 100 * counts.sum(0) / (n * len(heights)), style, color=color, label=label)
    side.set_xlabel("initial tilt (deg)")
    side.set_ylabel("% of the drops at this tilt (all heights)")
    side.set_ylim(-3, 103)
    side.grid(alpha=0.3)
    side.legend(fontsize=8)
    fig.suptitle(f"Reachability on {data['env']}: the expert (optimal control) and SAC on the same drops")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_table(data: dict[str, Any]) -> None:
    has_sac = any("sac" in d for d in data["drops"])
    expert, sac = cell_counts(data, "expert"), cell_counts(data, "sac") if has_sac else None
    print(f"landings per cell of {data['drops_per_cell']} drops: expert" + ("/SAC" if has_sac else ""))
    print("height \\ tilt " + "".join(f"{t:>7.0f}°" for t in data["tilts_deg"]))
    for i, h in enumerate(data["heights"]):
        cells = (
            f"{expert[i, j]:.0f}" + (f"/{sac[i, j]:.0f}" if has_sac else "") for j in range(len(data["tilts_deg"]))
        )
        print(f"{h:>11.2f} m " + "".join(f"{c:>8}" for c in cells))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tilt-step", type=float, default=20.0, help="grid step of the tilt, 0-180° (default 20)")
    parser.add_argument("--heights", type=int, default=6, help="heights from 0.5 to 1.8 m (default 6)")
    parser.add_argument("--drops", type=int, default=4, help="drops per cell (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the drops (default 0)")
    parser.add_argument("--model", type=Path, default=PRETRAINED_MODEL, help="SAC model (default: the shipped one)")
    parser.add_argument("--no-sac", action="store_true", help="the expert only")
    parser.add_argument("--tau-max", type=float, default=None, help="override the env's tau_max (N·m)")
    add_backend_arguments(parser)
    parser.add_argument("--json", type=Path, default=None, help="write every drop's landing here")
    parser.add_argument("--plot", type=Path, default=None, help="PNG of the map")
    parser.add_argument("--replot", type=Path, default=None, metavar="JSON", help="plot a saved map, run nothing")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    errors = [
        f"--tilt-step must be in (0, 180], got {args.tilt_step}" if not 0 < args.tilt_step <= 180 else "",
        f"--heights must be >= 1, got {args.heights}" if args.heights < 1 else "",
        f"--drops must be >= 1, got {args.drops}" if args.drops < 1 else "",
        f"model file not found: {args.model}" if not (args.no_sac or args.replot or args.model.is_file()) else "",
        f"no such file: {args.replot}" if args.replot and not args.replot.is_file() else "",
    ]
    if any(errors):
        print(f"reachability.py: error: {next(e for e in errors if e)}", file=sys.stderr)
        return 2
    try:
        data = json.loads(args.replot.read_text()) if args.replot else run_map(args)
    except BackendError as err:
        print(f"reachability.py: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=1) + "\n")
    if args.plot:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot_map(data, args.plot)
        print(f"figure: {args.plot}")
    print_table(data)
    expert = cell_counts(data, "expert").sum()
    print(
        f"expert lands {expert:.0f} of {len(data['drops'])} drops; feasible plans {cell_counts(data, 'expert', 'plan').sum():.0f}"
    )
    if any("sac" in d for d in data["drops"]):
        sac = cell_counts(data, "sac").sum()
        print(f"sac lands {sac:.0f}")
        print(f"sac_to_expert_landings: {sac / expert if expert else 0.0:.3f}")
    else:
        print(f"expert_landed_fraction: {expert / len(data['drops']):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
