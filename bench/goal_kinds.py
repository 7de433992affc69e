"""The expert on TwinBody-Goal-v0 by goal kind: which desired postures it lands, and at what cost.

For each goal kind (``twinbody_gym.goals.GOAL_KINDS``), ``--drops`` episodes of
``TwinBody-Goal-v0`` with that kind alone (``kind_weights`` one-hot; episode ``s`` is
``reset(seed=s)``), flown by the expert (the whole cascade; the shipped plan library serves the
battery-face goals it holds). Per kind and per goal (the face, with its hinge posture): drops
landed, plan statuses, median torque energy of the landed drops, median plan time. This is the
measurement behind the goal distribution's documentation. Each finished drop goes to
``<json>.journal`` at once: an interrupted run resumes where it stopped.

    python bench/goal_kinds.py --drops 25 --json bench/results/goal_kinds.json

    python bench/goal_kinds.py --kinds orientation,orientation_hinge --orientation-max-tilt 60 \
        --json bench/results/goal_kinds_tilt60.json
    python bench/goal_kinds.py --replot bench/results/goal_kinds.json bench/results/goal_kinds_tilt60.json \
        --plot docs/goal_kinds.png

Last line: ``expert_goal_landings_vs_face: X``, the landings over all kinds over those of the face
kind (``TwinBody-v0``'s kind of goal), in the same run (without the face kind:
``expert_goal_landings: X``, the fraction landed).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from twinbody_gym.envs.twinbody_goal_v0 import DEFAULT_ORIENTATION_MAX_TILT
from twinbody_gym.expert import process_expert
from twinbody_gym.goals import GOAL_KINDS, HINGE_POSTURES
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.parallel import BackendError, add_backend_arguments, backend_from_args
from twinbody_gym.rollout import episode

_ENVS: dict[tuple[str, float], gym.Env] = {}


def _env(kind: str, max_tilt: float) -> gym.Env:
    if (kind, max_tilt) not in _ENVS:
        weights = tuple(float(k == kind) for k in GOAL_KINDS)
        _ENVS[kind, max_tilt] = gym.make(GOAL_ENV_ID, kind_weights=weights, orientation_max_tilt=max_tilt)
    return _ENVS[kind, max_tilt]


def _hinge_name(theta_R: tuple[float, float] | None) -> str:
    if theta_R is None:
        return "free"
    return next((n for n, th in HINGE_POSTURES.items() if np.allclose(th, theta_R)), "other")


def fly(max_tilt: float, items: list[tuple[str, int]]) -> list[dict[str, Any]]:
    """The expert on each ``(kind, seed)`` episode: one record each."""
    records = []
    for kind, seed in items:
        env = _env(kind, max_tilt)
        expert = process_expert(env, jit=False)
        steps = episode(env, expert, seed)
        last, target = steps[-1].info, env.unwrapped.target
        solution = expert.plans[0].solution
        records.append(
            {
                "kind": kind,
                "seed": seed,
                "goal": f"{target.name.removesuffix('_yaw')}/{_hinge_name(target.theta_R)}",
                "success": bool(last["is_success"]),
                "orientation_error_deg": last.get("orientation_error_deg", math.nan),
                "hinge_error_deg": last.get("hinge_error_deg", math.nan),
                "energy": last["torque_energy_total"],
                "status": solution.status,
                "stage": solution.stage,
                "plan_seconds": steps[0].decision_time,
            }
        )
    return records


def _summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    landed = [r for r in records if r["success"]]
    return {
        "drops": len(records),
        "landed": len(landed),
        "landed_fraction": len(landed) / len(records) if records else None,
        "status": dict(Counter(r["status"] for r in records)),
        "median_energy_landed": float(np.median([r["energy"] for r in landed])) if landed else None,  # JSON: null
        "median_plan_seconds": float(np.median([r["plan_seconds"] for r in records])) if records else None,
    }


def plot(summaries: list[dict[str, Any]], path: Path) -> None:
    """Landings by goal (face and hinge posture) of each kind, one panel a kind, from the summaries."""
    from twinbody_gym.plotting import pyplot

    panels = [(k, s) for s in summaries for k in s["by_kind"]]
    bars = [sum(g.startswith(k + ":") for g in s["by_goal"]) for k, s in panels]
    plt = pyplot()
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(7, 0.75 * len(panels) + 0.2 * sum(bars)), squeeze=False,
        gridspec_kw={"height_ratios": [b + 2 for b in bars]},
    )  # fmt: skip
    for ax, (kind, s) in zip(axes[:, 0], panels):
        goals = {g.split(":", 1)[1]: v for g, v in s["by_goal"].items() if g.startswith(kind + ":")}
        names = sorted(goals)
        landed = [goals[g]["landed"] for g in names]
        missed = [goals[g]["drops"] - goals[g]["landed"] for g in names]
        ax.barh(names, landed, color="tab:green", label="landed")
        ax.barh(names, missed, left=landed, color="tab:gray", alpha=0.5, label="not landed")
        k = s["by_kind"][kind]
        release = "anywhere" if s.get("orientation_max_tilt_deg", 180) >= 180 or kind.startswith("face") else (
            f"within {s['orientation_max_tilt_deg']:g}°"
        )  # fmt: skip
        ax.set_title(f"{kind} (release {release}): {k['landed']}/{k['drops']} landed by the expert", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("episodes", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=25, help="episodes per goal kind")
    parser.add_argument("--kinds", default=",".join(GOAL_KINDS), help="goal kinds, comma-separated")
    parser.add_argument(
        "--orientation-max-tilt", type=float, default=math.degrees(DEFAULT_ORIENTATION_MAX_TILT),
        help="the env's orientation_max_tilt (degrees)",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, default=None, help="the summary; <json>.journal holds each drop")
    parser.add_argument("--plot", type=Path, default=None, help="a PNG of the landings by goal")
    parser.add_argument("--replot", type=Path, nargs="+", default=None, help="only plot these summaries")
    add_backend_arguments(parser)
    args = parser.parse_args(argv)
    if args.replot is not None:
        missing = [p for p in args.replot if not p.is_file()]
        if missing or args.plot is None:
            print(
                f"error: --replot needs --plot and existing files (missing: {', '.join(map(str, missing)) or 'none'})"
            )
            return 2
        plot([json.loads(p.read_text()) for p in args.replot], args.plot)
        return 0
    if args.json is None:
        print("error: --json is required (where the summary and its journal go)")
        return 2
    kinds = [k for k in args.kinds.split(",") if k]
    if args.drops < 1 or not kinds or set(kinds) - set(GOAL_KINDS):
        print(
            f"error: --drops must be >= 1 (got {args.drops}) and --kinds among {', '.join(GOAL_KINDS)} (got {args.kinds})"
        )
        return 2
    if args.json.exists():  # its journal's episodes were flown at the tilt it records
        recorded = json.loads(args.json.read_text()).get("orientation_max_tilt_deg")
        if recorded is not None and recorded != args.orientation_max_tilt:
            print(
                f"error: {args.json} was made with --orientation-max-tilt {recorded:g}, not {args.orientation_max_tilt:g}"
            )
            return 2
    journal = args.json.with_name(args.json.name + ".journal")
    done = [json.loads(line) for line in journal.read_text().splitlines()] if journal.exists() else []
    have = {(r["kind"], r["seed"]) for r in done}
    todo = [(k, s) for s in range(args.drops) for k in kinds if (k, s) not in have]
    try:
        backend = backend_from_args(args, items=len(todo))
    except BackendError as err:
        print(f"error: {err}")
        return 2
    journal.parent.mkdir(parents=True, exist_ok=True)
    with backend, journal.open("a") as out:
        work = functools.partial(fly, math.radians(args.orientation_max_tilt))
        for _, records in backend.iter_chunks(work, todo, chunk=1):
            for r in records:
                out.write(json.dumps(r) + "\n")
                out.flush()
                done.append(r)
                print(f"{r['kind']:<18} {r['seed']:>4} {r['goal']:<24} landed={r['success']!s:<5} {r['status']:<10} "
                      f"{r['plan_seconds']:6.1f} s", flush=True)  # fmt: skip
    records = sorted(
        (r for r in done if r["seed"] < args.drops and r["kind"] in kinds),
        key=lambda r: (GOAL_KINDS.index(r["kind"]), r["seed"]),
    )
    by_kind = {k: _summary([r for r in records if r["kind"] == k]) for k in kinds}
    goals = sorted({(r["kind"], r["goal"]) for r in records}, key=lambda g: (GOAL_KINDS.index(g[0]), g[1]))
    by_goal = {f"{k}:{g}": _summary([r for r in records if r["kind"] == k and r["goal"] == g]) for k, g in goals}
    settings = {"drops_per_kind": args.drops, "orientation_max_tilt_deg": args.orientation_max_tilt}
    summary = {**settings, "by_kind": by_kind, "by_goal": by_goal, "records": records}
    args.json.write_text(json.dumps(summary, indent=1) + "\n")
    if args.plot is not None:
        plot([summary], args.plot)
    print(f"{'kind':<18} {'landed':>8} {'energy (N²m²s)':>15} {'plan (s)':>9}")
    for k, s in by_kind.items():
        energy = "-" if s["median_energy_landed"] is None else f"{s['median_energy_landed']:.3g}"
        print(f"{k:<18} {s['landed']:>3}/{s['drops']:<4} {energy:>15} {s['median_plan_seconds']:9.2f}")
    overall = sum(s["landed"] for s in by_kind.values()) / sum(s["drops"] for s in by_kind.values())
    if "face" in by_kind:
        face = by_kind["face"]["landed_fraction"]
        print(f"expert_goal_landings_vs_face: {overall / face if face else math.nan:.3f}")
    else:
        print(f"expert_goal_landings: {overall:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
