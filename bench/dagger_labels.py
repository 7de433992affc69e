"""How much the two candidate DAgger labels disagree, at the states a learner really visits.

DAgger needs the expert's action at states off the expert's own path. Two labels are on offer:

* **tracking** (what ``agents.dagger`` uses): ``u_ref(t) - K(t) δx``, the drop's plan plus the
  TVLQR correction of the deviation ``δx`` from it; costs a matrix product;
* **re-planned**: the first torque of a new optimal plan from the state itself
  (:meth:`twinbody_gym.expert.ExpertPolicy.replan`, warm-started from the rest of the plan); a
  function of the state alone, but a solve of about a second or more per label.

A learner (a DAgger round's model) flies training drops of the plan library; at the given steps of
each flight both labels are computed. Printed per band of the state's orientation deviation from
the plan: how far the labels are apart (max over the two torques, in units of ``tau_max``), how
often the re-plan meets the terminal set, and its time.

    python bench/dagger_labels.py --model runs/scaling/dagger_500/rounds/model_1.pt --json bench/results/dagger_labels.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import twinbody_gym  # noqa: F401
from agents.dagger import DAggerConfig, DAggerPolicy, training_seeds
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.ids import ENV_ID
from twinbody_gym.rollout import rollout

BANDS_DEG = (0.0, 5.0, 20.0, 180.0)


def measure(model: Path, drops: int, steps: list[int], iteration_budget: int | None) -> list[dict]:
    env = gym.make(ENV_ID)
    learner = DAggerPolicy.load(model)
    expert = ExpertPolicy.for_env(env, iteration_budget=iteration_budget)
    rows = []
    for seed in training_seeds(DAggerConfig(drops=drops)):
        for k, step in enumerate(rollout(env, learner, seed)):  # the learner flies; the expert labels
            obs = step.obs
            label, _ = expert.predict(obs, episode_start=np.array([k == 0]))
            dx = expert.deviation[0]
            if k in steps and dx is not None:
                started = time.perf_counter()
                plan = expert.replan(obs)
                seconds = time.perf_counter() - started
                replanned = np.clip(plan.u_ref[0], -1, 1)
                rows.append(
                    {
                        "seed": seed,
                        "step": k,
                        "deviation_deg": float(np.degrees(np.linalg.norm(dx[0:3]))),
                        "tracking": label.tolist(),
                        "replanned": replanned.tolist(),
                        "disagreement": float(np.abs(replanned - label).max()),
                        "replan_meets_terminal_set": plan.solution.status in ("optimal", "feasible"),
                        "replan_seconds": seconds,
                    }
                )
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    for lo, hi in itertools.pairwise(BANDS_DEG):
        band = [r for r in rows if lo <= r["deviation_deg"] < hi]
        if not band:
            continue
        d = np.array([r["disagreement"] for r in band])
        t = np.array([r["replan_seconds"] for r in band])
        out.append(
            {
                "band_deg": [lo, hi],
                "states": len(band),
                "disagreement_median": float(np.median(d)),
                "disagreement_p90": float(np.quantile(d, 0.9)),
                "replan_meets_terminal_set": float(np.mean([r["replan_meets_terminal_set"] for r in band])),
                "replan_seconds_median": float(np.median(t)),
                "replan_seconds_p95": float(np.quantile(t, 0.95)),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model", type=Path, required=True, help="a DAgger round's model (.pt): the learner that flies"
    )
    parser.add_argument("--drops", type=int, default=12, help="training drops flown (default 12)")
    parser.add_argument("--steps", default="5,15,25", help="control steps at which both labels are taken")
    parser.add_argument("--iteration-budget", type=int, default=None, help="IPOPT iterations per re-plan")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = measure(args.model, args.drops, [int(s) for s in args.steps.split(",")], args.iteration_budget)
    bands = summarise(rows)
    print(
        f"{'deviation':>12} {'states':>6} {'|Δa| med':>9} {'|Δa| p90':>9} {'re-plan ok':>10} {'s med':>6} {'s p95':>6}"
    )
    for b in bands:
        lo, hi = b["band_deg"]
        print(
            f"{f'{lo:g}-{hi:g}°':>12} {b['states']:>6} {b['disagreement_median']:>9.3f} {b['disagreement_p90']:>9.3f} "
            f"{b['replan_meets_terminal_set']:>10.0%} {b['replan_seconds_median']:>6.2f} {b['replan_seconds_p95']:>6.2f}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"model": str(args.model), "bands": bands, "states": rows}, indent=1) + "\n")
    near = [r["disagreement"] for r in rows if r["deviation_deg"] < BANDS_DEG[1]]
    far = [r["disagreement"] for r in rows if r["deviation_deg"] >= BANDS_DEG[2]]
    ratio = np.median(far) / max(np.median(near), 1e-9) if near and far else float("nan")
    print(f"label_disagreement_far_to_near: {ratio:.3f}")


if __name__ == "__main__":
    main()
