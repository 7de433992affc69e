"""The landing-posture optimal-control problem (paper Sec. III), solved by direct multiple shooting.

The paper minimises (Eq. 31)

    J = x(tf)ᵀ W x(tf) + ∫ (xᵀ J x + τᵀ K τ) dt

subject to the dynamics (Eq. 24-25), the initial state (Eq. 26), the terminal constraints
Ψ = 0 on the L-body posture and all velocities (Eq. 29) and |τ| <= τmax (Eq. 30), and solves it
indirectly (costates, backward sweep, hand-picked multipliers ν: the "fatal defect", Sec. IV). Here
it is transcribed directly: one shooting node per control period of the environment, one RK4 step
of the analytic model (:mod:`twinbody_gym.dynamics`) per interval, handed to IPOPT through
CasADi. No multipliers to guess; torque bounds and hinge ranges are plain bounds.

Weights. The paper's weights are non-dimensional "acceptable levels" (Bryson's rule: weight =
1/level²... printed as diag(1/J), diag(1/K)). With ``t* = ω0 t``, ``ω0 = sqrt(τmax / (I_m π))``
(Eq. 15-17), ``q̇* = q̇/ω0`` (Eq. 18) and ``τ* = τ/τmax``, the cost in SI is

    ∫ (Σ_i J_i q̇*_i² + Σ_j K_j τ*_j²) ω0 dt,

and the constant ω0 does not change the minimiser. Defaults: ``K`` from Table III (Case 1 for any
drop), the velocity part of ``J`` from Table II. The angle part of ``J`` (levels 2π, "keep the
angles within a turn") has no meaning for an orientation on SO(3), and the hinge ranges are hard
bounds here, so it is left out; ``W`` is blank in the paper and Ψ is a hard constraint, so W = 0.

Horizon. The device lands when its lowest point reaches the ground, which depends on the final
posture. The horizon ends when the CoM reaches the height ``reach`` (the farthest any point of the
device can be from its CoM): until then no contact is possible, and with all rates zero at that
instant the posture is frozen until the landing a few milliseconds later.

Run ``python -m twinbody_gym.optimal_control --case 1 --plot case1.png`` for the paper's Fig. 3 view.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import Drop, case_drop
from twinbody_gym.dynamics import NU, NX, TwinBodyDynamics, quat_multiply, quat_to_matrix_sx
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.targets import Target

#: Table III, diag(1/K) for Case 1 and Case 2 (non-dimensional torque levels).
K_LEVELS = {1: (1.2e-3, 1.0e-3), 2: (4.0e-3, 2.5e-3)}
#: Table II, diag(1/J): levels of [θL1..3, θR1, θR2, θ̇L1..3, θ̇R1, θ̇R2] (non-dimensional).
J_LEVELS = (6.28e3, 6.28e3, 6.28e3, 3.14e3, 3.14e3, 0.11e3, 0.02e3, 0.11e3, 0.11e3, 0.02e3)

#: Tolerance on the terminal constraints Ψ that counts as met (rad and rad/s).
PSI_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Weights:
    """Cost weights, in the paper's non-dimensional form (Eq. 31; see the module docstring).

    Attributes:
        K: torque weights ``1/level`` for ``τ* = τ/τmax`` (Table III).
        J_rates: weights ``1/level`` of the five non-dimensional rates (Table II, rate part).
    """

    K: tuple[float, float] = (1 / K_LEVELS[1][0], 1 / K_LEVELS[1][1])
    J_rates: tuple[float, float, float, float, float] = tuple(1 / v for v in J_LEVELS[5:])  # type: ignore[assignment]

    @classmethod
    def for_case(cls, case: int) -> Weights:
        """The weights the paper used for a Table I case."""
        return cls(K=(1 / K_LEVELS[case][0], 1 / K_LEVELS[case][1]))


@dataclass
class Solution:
    """A solved drop.

    Attributes:
        status: ``"optimal"`` (Ψ met), ``"infeasible"`` (Ψ cannot be met: the best soft-constrained
            trajectory is returned) or ``"failed"`` (no trajectory at all).
        t: node times (s), shape (N+1,); ``t[-1]`` is the horizon.
        x: analytic-model states at the nodes, shape (N+1, 11).
        tau: torques on each interval (N·m), shape (N, 2).
        orientation_error_deg: final orientation error to the target (degrees).
        max_final_rate: largest final body rate or hinge rate (rad/s).
        energy: torque energy ``∫ τᵀτ dt`` (N²·m²·s).
        cost: the value of Eq. (31) as minimised.
        solve_time: wall time of the solve (s).
        iterations: IPOPT iterations, over all attempts.
        message: IPOPT's return status.
    """

    status: str
    t: Array
    x: Array
    tau: Array
    orientation_error_deg: float
    max_final_rate: float
    energy: float
    cost: float
    solve_time: float
    iterations: int
    message: str
    drop: Drop | None = field(default=None, repr=False)

    @property
    def feasible(self) -> bool:
        """True if the terminal constraints were met."""
        return self.status == "optimal"

    @property
    def residual(self) -> float:
        """Largest terminal-constraint violation: orientation error (rad) or final rate (rad/s)."""
        return max(math.radians(self.orientation_error_deg), self.max_final_rate)

    def posture_history(self) -> tuple[Array, Array]:
        """``q`` (rad) and ``q̇`` (rad/s) at the nodes, in the paper's coordinates (for plots)."""
        qs, qds = [], []
        for x in self.x:
            theta_L = posture.matrix_to_euler123(posture.quat_to_matrix(x[0:4]))
            qs.append(np.r_[theta_L, x[4:6]])
            qds.append(np.r_[posture.body_rates_to_euler_rates(theta_L, x[6:9]), x[9:11]])
        return np.unwrap(np.array(qs), axis=0), np.array(qds)


def fall_horizon(params: TwinBodyParams, height: float) -> float:
    """Time (s) for the CoM to fall from ``height`` to the device's reach, when contact becomes possible."""
    reach = params.com_offset + 0.5 * math.sqrt(params.width**2 + params.length**2 + params.thickness**2)
    return math.sqrt(2.0 * max(height - reach, 0.0) / params.gravity)


class LandingOCP:
    """The TPBVP of Sec. III for any drop, solved by multiple shooting and IPOPT.

    Args:
        params: physical parameters (the same object builds the MuJoCo model).
        weights: cost weights; default Table II-III (Case 1 torque weights).
        dt: shooting interval (s); two control periods of the environment by default (RK4 is
            accurate to ~1e-6 rad per 20 ms interval here, and the NLP is half the size).
        max_iter: IPOPT iteration limit per attempt.
        soft_weight: penalty on squared terminal residuals in the soft (infeasible) fallback.
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        weights: Weights | None = None,
        dt: float = 0.02,
        max_iter: int = 300,
        soft_weight: float = 1e4,
    ) -> None:
        self.params = params or TwinBodyParams()
        self.weights = weights or Weights()
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.dt = dt
        self.max_iter = max_iter
        self.soft_weight = soft_weight
        self.dynamics = TwinBodyDynamics(self.params, rk4_substeps=1)
        p = self.params
        self._omega0 = math.sqrt(p.tau_max / (p.I_m * math.pi))

    # ------------------------------------------------------------------ NLP construction
    @lru_cache(maxsize=64)  # noqa: B019  (one NLP per horizon length and target kind, reused)
    def _nlp(self, n: int, yaw_free: bool, soft: bool) -> tuple[ca.Opti, dict]:
        opti = ca.Opti()
        X = opti.variable(NX, n + 1)
        U = opti.variable(NU, n)  # τ/τmax
        x0 = opti.parameter(NX)
        dts = opti.parameter(n)
        tgt = opti.parameter(4)  # target quaternion, or the face normal (first 3) for a face target
        p, w = self.params, self.weights
        step = self.dynamics.step
        opti.subject_to(X[:, 0] == x0)
        # One mapped call of the RK4 step over all intervals: CasADi differentiates the step once
        # and reuses it, far cheaper than expanding N copies of the dynamics.
        X_next = step.map(n)(X[:, :n], U * p.tau_max, dts.T)
        opti.subject_to(ca.vec(X[:, 1:] - X_next) == 0)
        Kw = ca.DM(w.K).T
        Jw = (ca.DM(w.J_rates) / self._omega0**2).T  # rates in rad/s -> non-dimensional
        cost = (Kw @ U**2 + Jw @ X[6:11, :n] ** 2) @ dts
        opti.subject_to(opti.bounded(-1, ca.vec(U), 1))
        opti.subject_to(opti.bounded(p.theta_R1_range[0], X[4, :], p.theta_R1_range[1]))
        opti.subject_to(opti.bounded(p.theta_R2_range[0], X[5, :], p.theta_R2_range[1]))
        xf = X[:, n]
        if yaw_free:
            down = quat_to_matrix_sx(xf[0:4]) @ tgt[0:3]  # the face normal in the world: must be -e_z
            psi = ca.vertcat(down[0], down[1], xf[6:11])
            opti.subject_to(down[2] <= 0)
        else:
            q_err = quat_multiply(ca.vertcat(tgt[0], -tgt[1:4]), xf[0:4] / ca.norm_2(xf[0:4]))
            psi = ca.vertcat(q_err[1:4], xf[6:11])
        if soft:
            cost += self.soft_weight * ca.sumsqr(psi)
        else:
            opti.subject_to(psi == 0)
        opti.minimize(cost)
        opti.solver(
            "ipopt",
            {"print_time": False},
            # A small initial barrier: the start is often near a hinge bound (Case 1: θR2 = -82.6°).
            {
                "print_level": 0,
                "max_iter": self.max_iter,
                "mu_init": 1e-3,
                "constr_viol_tol": PSI_TOLERANCE / 10,
                "sb": "yes",
            },
        )
        return opti, {"X": X, "U": U, "x0": x0, "dts": dts, "tgt": tgt, "cost": cost}

    # ------------------------------------------------------------------ solving
    def solve(self, drop: Drop, warm_start: Solution | None = None) -> Solution:
        """Solve the drop; never raises for an infeasible drop (see :class:`Solution`)."""
        p = self.params
        start = time.perf_counter()
        tf = fall_horizon(p, drop.height)
        n = max(1, math.ceil(tf / self.dt - 1e-9))
        dts = np.full(n, self.dt)
        dts[-1] = tf - self.dt * (n - 1)
        x0 = self.dynamics.state_from_posture(drop.posture, drop.velocity)
        target = drop.target
        tgt = np.r_[target.face_normal, 0.0] if target.yaw_free else posture.matrix_to_quat(target.R)
        guesses = self._initial_guesses(x0, dts, warm_start)
        iterations, message, best = 0, "", None
        for soft in (False, True):
            opti, v = self._nlp(n, target.yaw_free, soft)
            opti.set_value(v["x0"], x0)
            opti.set_value(v["dts"], dts)
            opti.set_value(v["tgt"], tgt)
            for X0, U0 in guesses if not soft else guesses[:1]:
                if soft and best is not None:
                    X0, U0 = best
                opti.set_initial(v["X"], X0.T)
                opti.set_initial(v["U"], U0.T)
                try:
                    sol = opti.solve_limited()
                    value = sol.value
                except RuntimeError:  # IPOPT gave up (e.g. "Infeasible_Problem_Detected")
                    value = opti.debug.value
                stats = opti.stats()
                iterations += int(stats.get("iter_count", 0))
                message = stats.get("return_status", "")
                X = np.atleast_2d(np.asarray(value(v["X"]))).reshape(NX, n + 1).T
                U = np.atleast_2d(np.asarray(value(v["U"]))).reshape(NU, n).T
                if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U))):
                    continue
                best = (X, U)
                result = self._result(X, U, dts, target, float(value(v["cost"])), drop)
                converged = stats.get("success", False) or message == "Solved_To_Acceptable_Level"
                if not soft and converged and result.residual < 1e-4:
                    return self._finish(result, "optimal", start, iterations, message)
                if soft:
                    return self._finish(result, "infeasible", start, iterations, message)
        if best is None:
            X, U = guesses[0]
            result = self._result(X, U, dts, target, float("nan"), drop)
            return self._finish(result, "failed", start, iterations, message)
        return self._finish(
            self._result(*best, dts, target, float("nan"), drop), "infeasible", start, iterations, message
        )

    def _finish(self, result: Solution, status: str, start: float, iterations: int, message: str) -> Solution:
        result.status = status
        result.solve_time = time.perf_counter() - start
        result.iterations = iterations
        result.message = message
        return result

    def _result(self, X: Array, U: Array, dts: Array, target: Target, cost: float, drop: Drop) -> Solution:
        tau = np.clip(U, -1.0, 1.0) * self.params.tau_max
        xf = X[-1]
        error = target.orientation_error(posture.quat_to_matrix(xf[0:4]))
        return Solution(
            status="",
            t=np.r_[0.0, np.cumsum(dts)],
            x=X,
            tau=tau,
            orientation_error_deg=math.degrees(error),
            max_final_rate=float(np.max(np.abs(xf[6:11]))),
            energy=float(np.sum(np.sum(tau**2, axis=1) * dts)),
            cost=cost,
            solve_time=0.0,
            iterations=0,
            message="",
            drop=drop,
        )

    def _initial_guesses(self, x0: Array, dts: Array, warm: Solution | None) -> list[tuple[Array, Array]]:
        """Initial trajectories, tried in order until IPOPT converges: a warm start if given, then
        rollouts of the analytic model under a few fixed torque patterns (no per-drop tuning)."""
        n = len(dts)
        t = np.r_[0.0, np.cumsum(dts)][:-1]
        T = max(t[-1] + dts[-1], 1e-9)
        patterns = [np.zeros((n, 2))]
        for fx, fy, phase in ((1, 1, 0.0), (1, 2, 0.5), (2, 1, 0.25)):
            patterns.append(0.6 * np.c_[np.sin(2 * np.pi * fx * t / T + phase), np.cos(2 * np.pi * fy * t / T + phase)])
        guesses = []
        if warm is not None and len(warm.tau) == n:
            guesses.append((warm.x, warm.tau / self.params.tau_max))
        for U in patterns:
            X = self.dynamics.simulate(x0, U * self.params.tau_max, dts)
            lo1, hi1 = self.params.theta_R1_range
            lo2, hi2 = self.params.theta_R2_range
            X[:, 4] = np.clip(X[:, 4], lo1, hi1)
            X[:, 5] = np.clip(X[:, 5], lo2, hi2)
            guesses.append((X, U))
        return guesses


# ---------------------------------------------------------------------- command line and figures
def plot_solution(solution: Solution, path: str, title: str = "") -> None:
    """The paper's Fig. 3/4 view: (a) input torques, (b) angular velocities, (c) angular positions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q, qd = solution.posture_history()
    t = solution.t
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].step(t[:-1], solution.tau[:, 0] * 1e3, where="post", label="τx")
    axes[0].step(t[:-1], solution.tau[:, 1] * 1e3, where="post", label="τy")
    axes[0].set_ylabel("(a) torque (mN·m)")
    names = ["θL1", "θL2", "θL3", "θR1", "θR2"]
    for i, name in enumerate(names):
        axes[1].plot(t, qd[:, i], label=f"d{name}/dt")
        axes[2].plot(t, np.degrees(q[:, i]), label=name)
    axes[1].set_ylabel("(b) angular velocity (rad/s)")
    axes[2].set_ylabel("(c) angular position (deg)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8, ncol=3)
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
    args = parser.parse_args(argv)
    params = TwinBodyParams() if args.tau_max is None else TwinBodyParams(tau_max=args.tau_max)
    ocp = LandingOCP(params, Weights.for_case(args.case))
    sol = ocp.solve(case_drop(args.case))
    q, _ = sol.posture_history()
    print(f"case {args.case}: {sol.status} ({sol.message}) in {sol.solve_time:.2f} s, {sol.iterations} iterations")
    print(f"  horizon {sol.t[-1]:.3f} s, final q = {np.round(np.degrees(q[-1]), 2)} deg")
    print(f"  orientation error {sol.orientation_error_deg:.4f} deg, max final rate {sol.max_final_rate:.2e} rad/s")
    print(
        f"  peak |tau| {np.abs(sol.tau).max() * 1e3:.3f} mN·m (tau_max {params.tau_max * 1e3:.3f}), energy {sol.energy:.4g} N²·m²·s"
    )
    if args.plot:
        plot_solution(sol, args.plot, f"Case {args.case}: optimal landing ({sol.status})")
        print(f"  figure: {args.plot}")


if __name__ == "__main__":
    main()
