"""Figures of an evaluation report: success and energy per policy; SAC beside the expert on the paper's cases."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import Trajectory
from twinbody_gym.plotting import draw_fig34, pyplot


def plot_summary(report: dict[str, Any], path: Path) -> None:
    """Bars: landing success rate (95% CI) and mean torque energy, one per policy."""
    plt = pyplot()
    names = list(report["policies"])
    stats = [report["policies"][n] for n in names]
    rate = np.array([s["success_rate"] for s in stats])
    ci = np.array([s["success_ci95"] for s in stats]).reshape(-1, 2)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(9, 3.6))
    ax0.bar(names, 100 * rate, yerr=100 * np.abs(ci.T - rate), capsize=4, color="tab:blue")
    ax0.set_ylabel("landing success (%)")
    ax0.set_ylim(0, 100)
    ax0.set_title(f"{report['episodes']} drops of {report['env']} (seed {report['seed']})", fontsize=9)
    energy = [s["energy_mean"] * 1e6 for s in stats]
    ax1.bar(names, energy, color="tab:orange")
    ax1.set_ylabel("mean torque energy ((mN·m)²·s)")
    for ax in (ax0, ax1):
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_case(trajectories: dict[str, tuple[Trajectory, dict[str, Any]]], path: Path, title: str) -> None:
    """The Fig. 3/4 view of each policy's landing side by side (one column per policy)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, len(trajectories), figsize=(5.5 * len(trajectories), 8), sharex=True, squeeze=False)
    for column, (name, (traj, record)) in zip(axes.T, trajectories.items()):
        draw_fig34(column, traj.t, traj.tau, traj.q, traj.q_dot)
        verdict = "success" if record["success"] else "fail"
        column[0].set_title(
            f"{name}: {verdict}, error {record['orientation_error_deg']:.2f}°, energy {record['energy']:.3g} N²m²s",
            fontsize=9,
        )
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
