"""The landing-posture optimal-control problem (paper Sec. III), solved by direct multiple shooting.

The paper minimises (Eq. 31)

    J = x(tf)ᵀ W x(tf) + ∫ (xᵀ J x + τᵀ K τ) dt

subject to the dynamics (Eq. 24-25), the initial state (Eq. 26), the terminal constraints
Ψ = 0 on the L-body posture and all velocities (Eq. 29) and |τ| <= τmax (Eq. 30), and solves it
indirectly (costates, backward sweep, hand-picked multipliers ν: the "fatal defect", Sec. IV). Here
it is transcribed directly: one shooting node per control period of the environment, one RK4 step
of the analytic model (:mod:`twinbody_gym.dynamics`) per interval, handed to IPOPT through
CasADi. No multipliers to guess; torque bounds and hinge ranges are plain bounds.

Weights. The paper's weights are non-dimensional "acceptable levels", printed as diag(1/J) and
diag(1/K) (Tables II-III). With ``t* = ω0 t``, ``ω0 = sqrt(τmax / (I_m π))`` (Eq. 15-17),
``q̇* = q̇/ω0`` (Eq. 18) and ``τ* = τ/τmax``, the integrand of Eq. (31) in SI is
``(Σ_i J_i q̇*_i² + Σ_j K_j τ*_j²) ω0`` per second, and the constant ω0 does not change the
minimiser. ``K`` comes from Table III (Case 1's for any drop) and ``J`` from the rate part of
Table II, with the L-body's body rates standing in for the Euler-angle rates (on the Table I
optima the ``J`` term is 0.8% and 0.2% of the cost: the paper's levels make it a mild damping of
the rates, the torque term dominates). The angle part
of Table II (levels 2π rad, "keep the angles within a turn") has no meaning for an orientation on
SO(3) and the hinge ranges are hard bounds here, so it is left out. ``W`` is blank in the paper
(0 by default) and Ψ is a hard constraint, so it can only matter in the soft fallback.

Horizon. The device lands when its lowest point reaches the ground, which depends on the final
posture. The horizon ends when the CoM reaches the height ``reach`` (the farthest any point of the
device can be from its CoM): until then no contact is possible, and with all rates zero at that
instant the posture is frozen until the landing a few milliseconds later.

Run ``python -m twinbody_gym.optimal_control --case 1 --plot case1.png`` for the paper's Fig. 3 view.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import Drop, case_drop
from twinbody_gym.dynamics import NU, NX, NZ, TwinBodyDynamics, quat_multiply, quat_to_matrix_sx, rx, ry
from twinbody_gym.model import half_sizes, plate_vertices
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.plotting import draw_fig34, pyplot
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
    """Weights of Eq. (31) in the paper's non-dimensional form (see the module docstring).

    Attributes:
        K: weights ``1/level`` of ``τ* = τ/τmax`` about X_L and Y_R (Table III).
        J: running weights ``1/level`` of the non-dimensional rates ``q̇* = q̇/ω0`` (Table II, rate
            part), ordered ``[ω_L1, ω_L2, ω_L3, θ̇R1, θ̇R2]`` (the L-body's body rates stand in for
            the Euler-angle rates, which are singular at θL2 = ±90°).
        W: terminal weights of the same five rates (blank in the paper: 0). With Ψ as a hard
            constraint they act only in the soft problem.
    """

    K: tuple[float, float] = (1 / K_LEVELS[1][0], 1 / K_LEVELS[1][1])
    J: tuple[float, ...] = tuple(1 / level for level in J_LEVELS[5:])
    W: tuple[float, ...] = (0.0,) * 5

    def __post_init__(self) -> None:
        if len(self.K) != 2 or not all(math.isfinite(k) and k > 0 for k in self.K):
            raise ValueError(f"K must be two finite weights > 0, got {self.K!r}")
        for name in ("J", "W"):
            values = getattr(self, name)
            if len(values) != 5 or not all(math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"{name} must be five finite weights >= 0, got {values!r}")

    @classmethod
    def for_case(cls, case: int) -> Weights:
        """The weights the paper used for a Table I case."""
        return cls(K=(1 / K_LEVELS[case][0], 1 / K_LEVELS[case][1]))


#: From how many solves in one process ``jit=True`` pays: compiling takes about a minute, then each
#: solve is about 5x faster.
JIT_MIN_SOLVES = 20


@dataclass
class Solution:
    """A solved drop.

    Attributes:
        status: ``"optimal"`` (Ψ met), ``"infeasible"`` (Ψ not met from any of the solver's starts
            within τmax and the fall time: the best soft-constrained trajectory is returned; a local
            optimiser cannot prove that no trajectory exists) or ``"failed"`` (no trajectory at all).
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
    return math.sqrt(2.0 * max(height - params.reach, 0.0) / params.gravity)


class LandingOCP:
    """The TPBVP of Sec. III for any drop, solved by multiple shooting and IPOPT.

    Args:
        params: physical parameters (the same object builds the MuJoCo model).
        weights: cost weights; default Table II-III (Case 1 torque weights).
        dt: shooting interval (s); two control periods of the environment by default (RK4 is
            accurate to ~1e-6 rad per 20 ms interval here, and the NLP is half the size).
        control_period: the environment's control period (s); the horizon is a whole number of
            them, the last instant before contact becomes possible.
        max_iter: IPOPT iteration limit per attempt.
        soft_weight: weight of the terminal residuals in the soft problem (the infeasible fallback).
        n_loops: joint-loop initial guesses tried on the soft problem (0-4).
        retry_residual: the hard problem is started only from soft solutions closer than this to Ψ = 0
            (rad or rad/s); farther ones cannot be pulled onto Ψ = 0.
        face_clearance: for a face target, how far (m) every R-body vertex must stay above the plane
            of the L-body's face at the end, so that the face touches first.
        jit: compile the dynamics and their derivatives to machine code with the system's C
            compiler (about 5x faster iterations; the first solve of a process pays ~30 s of
            compilation, so it suits long runs: benchmarks, evaluations).
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        weights: Weights | None = None,
        dt: float = 0.02,
        control_period: float = 0.01,
        max_iter: int = 300,
        soft_weight: float = 1e4,
        n_loops: int = 4,
        retry_residual: float = math.radians(30.0),
        face_clearance: float = 2e-3,
        jit: bool = False,
    ) -> None:
        self.params = params or TwinBodyParams()
        self.weights = weights or Weights()
        if not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be > 0, got {control_period!r}")
        ratio = dt / control_period
        if not (math.isfinite(dt) and dt > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
            raise ValueError(f"dt must be a positive multiple of control_period {control_period!r}, got {dt!r}")
        self.control_period = control_period
        self.dt = dt
        self.max_iter = max_iter
        self.soft_weight = soft_weight
        self.n_loops = n_loops
        self.retry_residual = retry_residual
        self.face_clearance = face_clearance
        self.jit = jit
        self._jitted: dict[str, ca.Function] = {}
        self.dynamics = TwinBodyDynamics(self.params, rk4_substeps=1)

    # ------------------------------------------------------------------ NLP construction
    @lru_cache(maxsize=64)  # noqa: B019  (one NLP per horizon length and problem kind, reused)
    def _nlp(self, n: int, yaw_free: bool, soft: bool, at_rest: bool) -> tuple[ca.Opti, dict]:
        # Drops at rest use the zero-momentum model (8 states, Eq. 11 reduced by the conserved
        # momentum); others the full 11-state model.
        nx, step = (NZ, self.dynamics.step_zero_momentum) if at_rest else (NX, self.dynamics.step)
        if self.jit:
            step = self._compiled(step)
        rates = slice(6, 8) if at_rest else slice(6, 11)  # at zero momentum θ̇R = 0 implies ω_L = 0
        opti = ca.Opti()
        X = opti.variable(nx, n + 1)
        U = opti.variable(NU, n)  # τ/τmax
        x0 = opti.parameter(nx)
        dts = opti.parameter(n)
        tgt = opti.parameter(4)  # target quaternion, or the face normal (first 3) for a face target
        p = self.params
        opti.subject_to(X[:, 0] == x0)
        # One mapped call of the RK4 step over all intervals: CasADi differentiates the step once
        # and reuses it, far cheaper than expanding N copies of the dynamics.
        X_next = step.map(n)(X[:, :n], U * p.tau_max, dts.T)
        opti.subject_to(ca.vec(X[:, 1:] - X_next) == 0)
        w, omega0 = self.weights, math.sqrt(p.tau_max / (p.I_m * math.pi))  # Eq. (15)-(17)
        if at_rest:  # ω_L = A(θR) θ̇R at zero momentum
            q_dot_star = ca.vertcat(self._omega_L(X[4:6, :], X[6:8, :], n + 1), X[6:8, :]) / omega0
        else:
            q_dot_star = X[6:11, :] / omega0
        cost = (ca.DM(w.K).T @ U**2 + ca.DM(w.J).T @ q_dot_star[:, :n] ** 2) @ dts + ca.dot(
            ca.DM(w.W), q_dot_star[:, n] ** 2
        )
        opti.subject_to(opti.bounded(-1, ca.vec(U), 1))
        opti.subject_to(opti.bounded(p.theta_R1_range[0], X[4, :], p.theta_R1_range[1]))
        opti.subject_to(opti.bounded(p.theta_R2_range[0], X[5, :], p.theta_R2_range[1]))
        xf = X[:, n]
        R_f = quat_to_matrix_sx(xf[0:4])
        if yaw_free:
            down = R_f @ tgt[0:3]  # the face normal in the world frame: must become -e_z
            psi = ca.vertcat(down[0], down[1], xf[rates])
            # ½|down + e_z|² = 1 + down_z: zero only with the face down (x² + y² cannot tell down from up).
            penalty = (1 + down[2]) + ca.sumsqr(xf[rates])
        else:
            q_err = quat_multiply(ca.vertcat(tgt[0], -tgt[1:4]), xf[0:4] / ca.norm_2(xf[0:4]))
            psi = ca.vertcat(q_err[1:4], xf[rates])
            penalty = ca.sumsqr(psi)
        if yaw_free:
            # The success criterion also asks that the L-body's face touches first: every vertex
            # of the R-body must stay above the plane of that face (a condition on θR alone).
            shortfall = self.face_clearance - self._face_clearance(xf[4:6], tgt[0:3])
            if soft:
                penalty += ca.sumsqr(ca.fmax(shortfall, 0) / p.length)
            else:
                opti.subject_to(shortfall <= 0)
        rho = opti.parameter()  # weight of the penalty in the soft problem
        if soft:
            cost += rho * penalty
        else:
            opti.subject_to(psi == 0)
            if yaw_free:
                opti.subject_to(down[2] <= 0)
        opti.minimize(cost)
        opti.solver(
            "ipopt",
            {"print_time": False},
            # A small initial barrier: the start is often near a hinge bound (Case 1: θR2 = -82.6°).
            {
                "print_level": 0,
                # The hard problem starts from a converged soft solution: it meets Ψ within a
                # few dozen iterations or not at all.
                "max_iter": self.max_iter if soft else min(self.max_iter, 100),
                "mu_init": 1e-3,
                "constr_viol_tol": PSI_TOLERANCE / 10,
                "sb": "yes",
            },
        )
        return opti, {"X": X, "U": U, "x0": x0, "dts": dts, "tgt": tgt, "cost": cost, "rho": rho}

    def _omega_L(self, theta_R: ca.MX, theta_R_dot: ca.MX, m: int) -> ca.MX:
        """``ω_L = A(θR) θ̇R`` (3×m) for m columns of hinge angles and rates."""
        A = self.dynamics.connection.map(m)(theta_R)  # 3 × 2m
        return ca.horzcat(*[A[:, 2 * k : 2 * k + 2] @ theta_R_dot[:, k] for k in range(m)])

    def _face_clearance(self, theta_R: ca.MX, n: ca.MX) -> ca.MX:
        """Heights (m) of the R-body's 8 vertices above the plane of the L-body face with outward
        normal ``n`` (L frame), when that face is down."""
        p = self.params
        c = ca.DM([0.0, p.com_offset, 0.0])
        R_LR = rx(theta_R[0]) @ ry(theta_R[1])
        vertices = c + R_LR @ (ca.DM(plate_vertices(p).T) + c)  # (3, 8), L frame, from L's CoM
        face_offset = ca.dot(ca.fabs(n), ca.DM(half_sizes(p)))  # distance of that face from L's CoM
        return (face_offset - n.T @ vertices).T

    def compile(self) -> None:
        """With ``jit``, compile the dynamics now rather than in the first solve (for fair timings)."""
        if self.jit:
            for step in (self.dynamics.step_zero_momentum, self.dynamics.step):
                self._compiled(step)

    def _compiled(self, step: ca.Function) -> ca.Function:
        name = step.name()
        if name not in self._jitted:
            x, u, h = (ca.SX.sym(n, step.size1_in(i)) for i, n in enumerate(("x", "tau", "dt")))
            jit_options = {"flags": ["-O1"], "verbose": False, "directory": tempfile.gettempdir()}
            options = {"jit": True, "compiler": "shell", "jit_options": jit_options}
            self._jitted[name] = ca.Function(f"{name}_jit", [x, u, h], [step(x, u, h)], options)
        return self._jitted[name]

    # ------------------------------------------------------------------ solving
    def solve(self, drop: Drop, warm_start: Solution | None = None) -> Solution:
        """Solve the drop; never raises for an infeasible drop (see :class:`Solution`).

        Strategy (the same for every drop, nothing tuned per drop): the hard-constrained problem
        from the warm start if one is given; otherwise, or if that fails, the soft problem (Ψ as a
        penalty), which IPOPT converges from rest, and the hard problem started from its solution.
        If that fails, once more through a 100x stiffer soft problem (continuation), then the same
        from ``n_loops`` fixed joint-loop trajectories in turn. If none
        meets Ψ, Ψ is taken as unreachable: the soft solution closest to it is returned, marked
        infeasible, with its residual.
        """
        start = time.perf_counter()
        # The horizon: whole control periods, so that a policy replays the torques exactly.
        tf = (
            max(math.floor(fall_horizon(self.params, drop.height) / self.control_period + 1e-9), 1)
            * self.control_period
        )
        n = max(1, math.ceil(tf / self.dt - 1e-9))
        dts = np.full(n, self.dt)
        dts[-1] = tf - self.dt * (n - 1)
        at_rest = drop.at_rest
        x0 = self.dynamics.state_from_posture(drop.posture, drop.velocity)
        if at_rest:
            x0 = np.r_[x0[0:6], x0[9:11]]
        target = drop.target
        tgt = np.r_[target.face_normal, 0.0] if target.yaw_free else posture.matrix_to_quat(target.R)
        rest = (np.tile(x0, (n + 1, 1)), np.zeros((n, NU)))
        iterations = 0

        def attempt(soft: bool, guess: tuple[Array, Array], rho: float = self.soft_weight) -> tuple[Solution, bool]:
            nonlocal iterations
            opti, v = self._nlp(n, target.yaw_free, soft, at_rest)
            opti.set_value(v["rho"], rho)
            opti.set_value(v["x0"], x0)
            opti.set_value(v["dts"], dts)
            opti.set_value(v["tgt"], tgt)
            opti.set_initial(v["X"], guess[0].T)
            opti.set_initial(v["U"], guess[1].T)
            try:
                value = opti.solve_limited().value
            except RuntimeError:  # IPOPT gave up ("Infeasible_Problem_Detected", ...): keep its last iterate
                value = opti.debug.value
            stats = opti.stats()
            iterations += int(stats.get("iter_count", 0))
            X = np.asarray(value(v["X"])).reshape(len(x0), n + 1).T
            if at_rest:
                X = self.dynamics.expand(X)
            U = np.asarray(value(v["U"])).reshape(NU, n).T
            result = self._result(X, U, dts, target, float(value(v["cost"])), drop)
            result.message = stats.get("return_status", "")
            converged = bool(stats.get("success")) and np.all(np.isfinite(X)) and np.all(np.isfinite(U))
            return result, converged and (soft or result.residual < 1e-4)

        ok = False
        if warm_start is not None and len(warm_start.tau) == n:
            result, ok = attempt(False, (self._reduce(warm_start.x, at_rest), warm_start.tau / self.params.tau_max))
        guesses = iter([rest, *self._loop_guesses(x0, dts, at_rest)])
        softs: list[Solution] = []
        while not ok:
            # The soft problem converges from rest or from a joint loop; the hard one, started from
            # its solution, then needs a few iterations, or fails fast if Ψ is out of reach.
            guess = next(guesses, None)
            if guess is None:
                break
            soft, converged = attempt(True, guess)
            if not converged:
                continue
            softs.append(soft)
            if soft.residual < self.retry_residual:
                result, ok = attempt(False, (self._reduce(soft.x, at_rest), soft.tau / self.params.tau_max))
                if not ok:
                    # Continuation: a 100x stiffer penalty from the soft solution pulls it closer
                    # to Ψ = 0, where the hard problem can take over.
                    stiff, converged = attempt(
                        True, (self._reduce(soft.x, at_rest), soft.tau / self.params.tau_max), 100 * self.soft_weight
                    )
                    if converged:
                        softs.append(stiff)
                        result, ok = attempt(False, (self._reduce(stiff.x, at_rest), stiff.tau / self.params.tau_max))
        if not ok:
            result = min(softs, key=lambda r: r.residual) if softs else attempt(True, rest)[0]
        result.status = "optimal" if ok else ("infeasible" if np.all(np.isfinite(result.x)) else "failed")
        result.solve_time = time.perf_counter() - start
        result.iterations = iterations
        return result

    def _loop_guesses(self, x0: Array, dts: Array, at_rest: bool) -> list[tuple[Array, Array]]:
        """Rollouts of fixed joint-torque loops (both senses, one and two cycles) from ``x0``."""
        t = np.r_[0.0, np.cumsum(dts)][:-1] / max(float(np.sum(dts)), 1e-9)
        patterns = [(1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)][: self.n_loops]
        step = self.dynamics.step_zero_momentum if at_rest else self.dynamics.step
        lo = np.array([self.params.theta_R1_range[0], self.params.theta_R2_range[0]])
        hi = np.array([self.params.theta_R1_range[1], self.params.theta_R2_range[1]])
        guesses = []
        for cycles, sense in patterns:
            U = 0.8 * np.c_[np.sin(2 * np.pi * cycles * t), sense * np.cos(2 * np.pi * cycles * t)]
            X = [x0]
            for u, h in zip(U, dts):
                x = np.asarray(step(X[-1], u * self.params.tau_max, h)).ravel()
                if not np.all(np.abs(x) < 1e6):  # a loop that spins up without bound is no guess
                    break
                x[0:4] /= np.linalg.norm(x[0:4])
                x[4:6] = np.clip(x[4:6], lo, hi)  # a guess only needs to respect the bounds
                X.append(x)
            if len(X) == len(dts) + 1:
                guesses.append((np.array(X), U))
        return guesses

    @staticmethod
    def _reduce(x: Array, at_rest: bool) -> Array:
        return np.c_[x[:, 0:6], x[:, 9:11]] if at_rest else x

    def _result(self, X: Array, U: Array, dts: Array, target: Target, cost: float, drop: Drop) -> Solution:
        tau = np.clip(U, -1.0, 1.0) * self.params.tau_max
        xf = X[-1]
        finite = bool(np.all(np.isfinite(xf[0:4])) and np.linalg.norm(xf[0:4]) > 0)
        error = target.orientation_error(posture.quat_to_matrix(xf[0:4])) if finite else math.nan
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


# ---------------------------------------------------------------------- command line and figures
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
