"""The expert on random drops of TwinBody-v0: how many it solves, how many it lands, how fast.

For each seed the env draws a drop (``env.reset(seed=seed)``); the expert policy reads it off the
first observation, solves the optimal-control problem and tracks the solution in MuJoCo. A drop
counts as *solved* when the terminal constraints are met in the analytic model, as *landed* when the
env's success criterion holds at touchdown. Drops the solver finds infeasible are listed with
their height, the tilt the target needs and the residual.

    python bench/expert_solve.py [--drops 100] [--tau-max T] [--no-jit] [--json bench/results/expert_solve.json]

Runs on one core (CasADi and IPOPT are single-threaded); by default the dynamics are compiled to C
first (``LandingOCP(jit=True)``), which takes about a minute once. Last line:
``expert_landed_fraction: X``, the landed drops over the solved ones.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import twinbody_gym  # noqa: F401  (registers the envs)
from agents import ExpertPolicy
from twinbody_gym.cases import case_drop
from twinbody_gym.optimal_control import LandingOCP


def run(drops: int, physics: dict, jit: bool) -> list[dict]:
    env = gym.make("TwinBody-v0", **physics)
    base = env.unwrapped
    expert = ExpertPolicy.for_env(env, ocp=LandingOCP(base.params, control_period=base.dt, jit=jit))
    if jit:  # compile once, outside the timed solves
        start = time.perf_counter()
        expert.ocp.solve(case_drop(1))
        print(f"compiling the dynamics (once per process): {time.perf_counter() - start:.1f} s")
    records = []
    for seed in tqdm(range(drops), desc="drops", unit="drop"):
        obs, _ = env.reset(seed=seed)
        tilt = math.degrees(env.unwrapped.target.orientation_error(obs[0:9].reshape(3, 3)))
        start = time.perf_counter()
        while True:
            action, _ = expert.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        sol = expert.plans[0].solution
        records.append(
            {
                "seed": seed,
                "height": env.unwrapped.drop.height,
                "initial_error_deg": tilt,
                "status": sol.status,
                "solve_time": sol.solve_time,
                "iterations": sol.iterations,
                "model_error_deg": sol.orientation_error_deg,
                "saturated": bool(np.abs(sol.tau).max() > 0.999 * env.unwrapped.params.tau_max),
                "landed": bool(info["is_success"]),
                "orientation_error_deg": info["orientation_error_deg"],
                "max_rate": info["max_rate"],
                "contact": f"{info['contact_body']}:{'/'.join(info['contact_faces'])}",
                "energy": info["torque_energy_total"],
                "episode_time": time.perf_counter() - start,
            }
        )
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drops", type=int, default=100)
    parser.add_argument("--tau-max", type=float, default=None, help="override the env's tau_max (N·m)")
    parser.add_argument("--json", type=Path, default=None, help="write every drop's record here")
    parser.add_argument("--no-jit", dest="jit", action="store_false", help="do not compile the dynamics to C")
    args = parser.parse_args()
    physics = {} if args.tau_max is None else {"tau_max": args.tau_max}
    records = run(args.drops, physics, args.jit)

    solved = [r for r in records if r["status"] == "optimal"]
    landed_solved = [r for r in solved if r["landed"]]
    landed = [r for r in records if r["landed"]]
    times = np.array([r["solve_time"] for r in records])
    print(f"drops: {len(records)}, solved (Ψ met in the model): {len(solved)}, landed in MuJoCo: {len(landed)}")
    print(f"landed among solved: {len(landed_solved)}/{len(solved)}")
    print(
        f"solve time (s): median {np.median(times):.2f}, 95th percentile {np.percentile(times, 95):.2f}, max {times.max():.2f}"
    )
    print("not solved (height m, tilt to the target deg, residual deg, torque saturated):")
    for r in records:
        if r["status"] != "optimal":
            print(
                f"  seed {r['seed']:3d}: h0 {r['height']:.2f}, tilt {r['initial_error_deg']:5.1f}, "
                f"residual {r['model_error_deg']:5.1f}, saturated {r['saturated']}"
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(records, indent=1))
    print(f"expert_landed_fraction: {len(landed_solved) / max(len(solved), 1):.3f}")


if __name__ == "__main__":
    main()
