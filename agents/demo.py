"""Run the expert on one drop in MuJoCo and save a strip of rendered frames.

python -m agents.demo --env TwinBody-Case1-v0 --frames docs/case1_frames.png
python -m agents.demo --env TwinBody-v0 --seed 3 --frames docs/random_seed3_frames.png
"""

from __future__ import annotations

import numpy as np

from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.ids import CASE_ENV_IDS
from twinbody_gym.ocp import Weights
from twinbody_gym.plotting import pyplot
from twinbody_gym.rollout import rollout


def main(argv: list[str] | None = None) -> None:
    """Run the expert on one drop in MuJoCo; optionally save a strip of rendered frames."""
    import argparse
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    import twinbody_gym  # noqa: F401  (registers the envs)

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--env", default=CASE_ENV_IDS[1])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", metavar="PNG", help="save 6 frames of the fall side by side here")
    args = parser.parse_args(argv)
    env = gym.make(args.env, render_mode="rgb_array" if args.frames else None, width=320, height=320)
    case = env.unwrapped.case
    expert = ExpertPolicy.for_env(env, weights=Weights.for_case(case) if case else None)
    obs, _ = env.reset(seed=args.seed)
    frames = [env.render()] if args.frames else []
    for step in rollout(env, expert, obs=obs):
        if args.frames:
            frames.append(env.render())
        info = step.info
    sol = expert.plans[0].solution
    print(f"{args.env} seed {args.seed}: plan {sol.status} in {sol.solve_time:.2f} s")
    print(
        f"  landed: success {info['is_success']}, orientation error {info['orientation_error_deg']:.3f} deg, "
        f"max rate {info['max_rate']:.3f} rad/s, first contact {info['contact_body']} {'/'.join(info['contact_faces'])}, "
        f"torque energy {info['torque_energy_total']:.3g} N²·m²·s"
    )
    if args.frames:
        plt = pyplot()
        picks = np.linspace(0, len(frames) - 1, 6).round().astype(int)
        plt.imsave(args.frames, np.concatenate([frames[i] for i in picks], axis=1))
        print(f"  frames: {args.frames}")


if __name__ == "__main__":
    main()
