"""Why a learned policy misses what the expert lands: the R-body's clearance at touchdown.

A landing needs the L-body's face to touch first (:mod:`twinbody_gym.success`): every R-body vertex
above the L-body's lowest point. The expert's plans end with the R-body ``TerminalSet.clearance``
(1 mm) above it, on the edge of that rule; a policy that imitates them lands a few millimetres on
either side. For each policy this flies the report's drops (seeds 0..199, ``evaluate.py``'s) and
records, at touchdown, the clearance (m; negative: an R-body vertex below the L-body's lowest point,
the R-body touches first) from the analytic model's geometry (``TwinBodyDynamics.clearance``) at the
landing state, the first body in contact and the orientation error. Of the drops the expert lands
(from an ``evaluate.py --json`` report, default ``docs/report/report.json``) and the policy misses,
it counts the misses by cause: the R-body first with the orientation within the criterion, the
R-body first and the orientation off too, and the L-body first but off in orientation or rate.

    python bench/landing_clearance.py --json bench/results/landing_clearance.json
    python bench/landing_clearance.py --policies dagger --dagger-model runs/margin_seeds/seed0/best.pt --json ...

The last line is the share of the policy's misses (of drops the expert lands) where only the R-body
touching first failed it, for the last policy asked for.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import evaluate
from twinbody_gym import posture
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.ids import ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.rollout import episode
from twinbody_gym.success import MAX_ORIENTATION_ERROR_DEG

ROOT = Path(__file__).resolve().parents[1]


def landing_clearance(dynamics: TwinBodyDynamics, obs: np.ndarray) -> float:
    """Lowest R-body vertex above the L-body's lowest point (m) in the state ``obs`` describes."""
    q = posture.matrix_to_quat(obs[Obs.R_L].reshape(3, 3))
    return float(np.min(np.asarray(dynamics.clearance(q, obs[Obs.theta_R], 0.0))))


def fly(name: str, env: gym.Env, path: Path | None, seeds: list[int]) -> list[dict]:
    policy = evaluate.load_policy(name, env, path, drops=len(seeds))
    dynamics = TwinBodyDynamics(env.unwrapped.params)
    rows = []
    for seed in seeds:
        last = episode(env, policy, seed)[-1]
        info = last.info
        rows.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "contact_body": info["contact_body"],
                "orientation_error_deg": float(info["orientation_error_deg"]),
                "max_rate": float(info["max_rate"]),
                "clearance": landing_clearance(dynamics, last.next_obs),
            }
        )
    return rows


def summary(rows: list[dict], expert: dict[int, bool]) -> dict:
    misses = [r for r in rows if expert[r["seed"]] and not r["success"]]
    r_first = [r for r in misses if r["contact_body"] == "R"]
    only_r = [r for r in r_first if r["orientation_error_deg"] <= MAX_ORIENTATION_ERROR_DEG]
    mm = 1e3
    landed = np.array([r["clearance"] for r in rows if r["success"]]) * mm
    missed = np.array([r["clearance"] for r in r_first]) * mm
    return {
        "landed": sum(r["success"] for r in rows),
        "misses_of_expert_landings": len(misses),
        "r_body_first_orientation_within": len(only_r),
        "r_body_first_orientation_off": len(r_first) - len(only_r),
        "l_body_first_but_off": len(misses) - len(r_first),
        "clearance_mm_landed_quantiles_5_50_95": np.quantile(landed, [0.05, 0.5, 0.95]).round(2).tolist()
        if len(landed)
        else None,
        "clearance_mm_r_first_quantiles_5_50_95": np.quantile(missed, [0.05, 0.5, 0.95]).round(2).tolist()
        if len(missed)
        else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default="dagger,sac", help="comma-separated, from evaluate.py's")
    parser.add_argument("--dagger-model", type=Path, default=None, help="default: the shipped DAgger")
    parser.add_argument("--episodes", type=int, default=evaluate.DEFAULT_EPISODES, help="report drops flown")
    parser.add_argument("--expert-report", type=Path, default=ROOT / "docs" / "report" / "report.json")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    seeds = list(range(args.episodes))
    drops = json.loads(args.expert_report.read_text())["drops"]
    expert = {d["seed"]: d["success"] for d in drops if d["policy"] == "expert" and d["seed"] in set(seeds)}
    if len(expert) != len(seeds):
        raise SystemExit(f"{args.expert_report} lacks expert records of some of the {len(seeds)} drops")
    env = gym.make(ENV_ID)
    out = {"episodes": len(seeds), "expert_landed": sum(expert.values()), "policies": {}}
    for name in [p for p in args.policies.split(",") if p]:
        path = args.dagger_model if name == "dagger" else None
        rows = fly(name, env, path, seeds)
        s = summary(rows, expert)
        out["policies"][name] = {"model": None if path is None else str(path), **s, "drops": rows}
        print(f"{name}: {json.dumps(s)}", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    last = out["policies"][name]
    share = last["r_body_first_orientation_within"] / max(last["misses_of_expert_landings"], 1)
    print(f"r_body_first_share_of_misses: {share:.3f}")


if __name__ == "__main__":
    main()
