"""``python -m twinbody_gym.ocp --case 1 --plot case1.png``: a Table I case solved, in the paper's Fig. 3 view.

``--desired-hinges`` asks for Table I's whole desired posture, the hinge angles too (the paper's Ψ
leaves them free); the terminal set is then the success criterion's (``TerminalSet.for_target``)."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from twinbody_gym.cases import case_drop, case_target
from twinbody_gym.ocp.problem import Solution, Weights
from twinbody_gym.ocp.solver import LandingOCP
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.plotting import draw_fig34, pyplot


def plot_solution(solution: Solution, path: str, title: str = "") -> None:
    """The paper's Fig. 3/4 view: (a) input torques, (b) angular velocities, (c) angular positions."""
    plt = pyplot()
    q, qd = solution.posture_history()
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    draw_fig34(axes, solution.t, solution.tau, q, qd)
    fig.suptitle(
        title or f"{solution.status}: error {solution.orientation_error_deg:.3f}°, energy {solution.energy:.3g} N²m²s"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Solve a Table I case of the landing-posture OCP and plot it.")
    parser.add_argument("--case", type=int, choices=(1, 2), required=True)
    parser.add_argument("--plot", metavar="PNG", help="write the paper's Fig. 3/4 view here")
    parser.add_argument("--tau-max", type=float, default=None, help="torque bound (N·m)")
    parser.add_argument("--desired-hinges", action="store_true", help="the hinge angles of Table I's desired q too")
    args = parser.parse_args(argv)
    params = TwinBodyParams() if args.tau_max is None else TwinBodyParams(tau_max=args.tau_max)
    ocp = LandingOCP(params, Weights.for_case(args.case))
    drop = case_drop(args.case)
    if args.desired_hinges:
        drop = dataclasses.replace(drop, target=case_target(args.case, hinges=True))
    sol = ocp.solve(drop)
    q, _ = sol.posture_history()
    print(f"case {args.case}: {sol.status} ({sol.message}) in {sol.solve_time:.2f} s, {sol.iterations} iterations")
    print(f"  horizon {sol.t[-1]:.3f} s, final q = {np.round(np.degrees(q[-1]), 2)} deg")
    print(
        f"  orientation error {sol.orientation_error_deg:.4f} deg, hinge error {sol.hinge_error_deg:.4f} deg, "
        f"max final rate {sol.max_final_rate:.2e} rad/s"
    )
    print(
        f"  peak |tau| {np.abs(sol.tau).max() * 1e3:.3f} mN·m (tau_max {params.tau_max * 1e3:.3f}), energy {sol.energy:.4g} N²·m²·s"
    )
    if args.plot:
        plot_solution(sol, args.plot, f"Case {args.case}: optimal landing ({sol.status})")
        print(f"  figure: {args.plot}")
