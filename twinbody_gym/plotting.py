"""The paper's Fig. 3/4 view of a landing, shared by the optimiser's plots and the evaluation report."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

POSTURE_NAMES = ("θL1", "θL2", "θL3", "θR1", "θR2")


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_fig34(axes, t: ArrayLike, tau: ArrayLike, q: ArrayLike, q_dot: ArrayLike) -> None:
    """Fill three stacked axes: (a) torques (mN·m), (b) angular velocities (rad/s), (c) angles (deg).

    Args:
        t: the ``n + 1`` sample times (s); ``tau`` (n, 2) is held over ``[t_k, t_k+1)``.
        q, q_dot: (n + 1, 5) postures ``[θL1, θL2, θL3, θR1, θR2]`` (rad) and their rates (rad/s).
    """
    t, tau, q, q_dot = (np.asarray(a, dtype=float) for a in (t, tau, q, q_dot))
    axes[0].step(t[:-1], tau[:, 0] * 1e3, where="post", label="τx")
    axes[0].step(t[:-1], tau[:, 1] * 1e3, where="post", label="τy")
    axes[0].set_ylabel("(a) torque (mN·m)")
    for i, name in enumerate(POSTURE_NAMES):
        axes[1].plot(t, q_dot[:, i], label=f"d{name}/dt")
        axes[2].plot(t, np.degrees(q[:, i]), label=name)
    axes[1].set_ylabel("(b) angular velocity (rad/s)")
    axes[2].set_ylabel("(c) angular position (deg)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=3)
