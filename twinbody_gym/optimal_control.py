"""The landing-posture optimal-control problem (paper Sec. III), solved by direct multiple shooting.

The paper minimises (Eq. 31)

    J = x(tf)ᵀ W x(tf) + ∫ (xᵀ J x + τᵀ K τ) dt

subject to the dynamics (Eq. 24-25), the initial state (Eq. 26), the terminal constraints
Ψ = 0 on the L-body posture and all velocities (Eq. 29) and |τ| <= τmax (Eq. 30), and solves it
indirectly (costates, backward sweep, hand-picked multipliers ν: the "fatal defect", Sec. IV). Here
it is transcribed directly: one shooting node per 20 ms (whole control periods of the environment),
one RK4 step of the analytic model (:mod:`twinbody_gym.dynamics`) per interval, handed to IPOPT
through CasADi. No multipliers to guess; torque bounds and hinge ranges are plain bounds.

Terminal set (:class:`TerminalSet`). Ψ = 0 asks for one exact posture at rest; it stays for the
paper's Table I (orientation targets). For a face target the default terminal set is what the
success criterion asks, with margins (the face within 5° of down, every rate within 0.5 rad/s,
the R-body 1 mm above the L-body's lowest point in the world frame): a landing needs no more, and
far more drops can reach it (``docs/paper-reading.md`` section 3).

Cascade (:data:`STAGES`). A drop the plan library holds is served from it, solved with the same
settings (the same plan, no solve). Any other drop is tried from a given warm start, then from the
plan library's neighbours, then by the soft problem (the terminal residuals as a penalty) from
rest, a stiffer soft problem (continuation) and hinge loops inside the hinge ranges, each followed
by the hard problem, and last the hard problem with the criterion's thinnest margins; it stops at
the first plan inside the terminal set, and records which stage made it.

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
(0 by default); the terminal set is a hard constraint, so ``W`` can only matter in a soft plan.

Horizon. The device lands when its lowest point reaches the ground, which depends on the final
posture. The horizon ends when the CoM reaches the height ``reach`` (the farthest any point of the
device can be from its CoM): until then no contact is possible. The expert holds the final
posture with a rate regulator for the few milliseconds from there to touchdown.

Run ``python -m twinbody_gym.optimal_control --case 1 --plot case1.png`` for the paper's Fig. 3 view.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Protocol

import casadi as ca
import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import REST_TOLERANCE, Drop, case_drop
from twinbody_gym.dynamics import NU, NX, NZ, TwinBodyDynamics, quat_multiply, quat_to_matrix_sx
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.plotting import draw_fig34, pyplot
from twinbody_gym.posture import Array
from twinbody_gym.success import MAX_ORIENTATION_ERROR_DEG, MAX_RATE, landing_success
from twinbody_gym.targets import Target

#: Table III, diag(1/K) for Case 1 and Case 2 (non-dimensional torque levels).
K_LEVELS = {1: (1.2e-3, 1.0e-3), 2: (4.0e-3, 2.5e-3)}
#: Table II, diag(1/J): levels of [θL1..3, θR1, θR2, θ̇L1..3, θ̇R1, θ̇R2] (non-dimensional).
J_LEVELS = (6.28e3, 6.28e3, 6.28e3, 3.14e3, 3.14e3, 0.11e3, 0.02e3, 0.11e3, 0.11e3, 0.02e3)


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


#: Tolerance on the terminal constraints that counts as met (rad, rad/s, or m per body length).
PSI_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TerminalSet:
    """Where a plan must be at the horizon, when contact with the ground first becomes possible.

    Two kinds:

    * ``"exact"``: the paper's Ψ = 0 (Eq. 29): the target orientation (for a face target: the face
      exactly down) and every rate zero. Table I is solved with it.
    * ``"criterion"``: what the success criterion (:mod:`twinbody_gym.success`) asks, with margins:
      orientation within ``max_error_deg`` of the target, every body angular speed and hinge rate at
      most ``max_rate``. A landing needs no more, and the set is far larger than a point.

    For a face target both kinds also ask that every R-body vertex is at least ``clearance`` above
    the L-body's lowest point, in the world frame: the L-body's face touches the ground first.

    Attributes:
        kind: ``"exact"`` or ``"criterion"``.
        max_error_deg: largest orientation error (degrees), kind ``"criterion"``.
        max_rate: largest ``|ω_L|``, ``|ω_R|``, ``|θ̇R1|``, ``|θ̇R2|`` (rad/s), kind ``"criterion"``.
        clearance: height of the R-body's lowest vertex above the L-body's lowest point (m).
    """

    kind: str = "criterion"
    max_error_deg: float = MAX_ORIENTATION_ERROR_DEG / 2
    max_rate: float = MAX_RATE / 2
    clearance: float = 1e-3

    def __post_init__(self) -> None:
        if self.kind not in ("exact", "criterion"):
            raise ValueError(f"terminal set kind must be 'exact' or 'criterion', got {self.kind!r}")
        if not (0 < self.max_error_deg <= MAX_ORIENTATION_ERROR_DEG):
            raise ValueError(f"max_error_deg must be in (0, {MAX_ORIENTATION_ERROR_DEG}], got {self.max_error_deg!r}")
        if not (0 < self.max_rate <= MAX_RATE):
            raise ValueError(f"max_rate must be in (0, {MAX_RATE}] rad/s, got {self.max_rate!r}")
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise ValueError(f"clearance must be a finite number >= 0 (m), got {self.clearance!r}")

    @classmethod
    def exact(cls, clearance: float = 2e-3) -> TerminalSet:
        """The paper's Ψ = 0."""
        return cls(kind="exact", clearance=clearance)

    @classmethod
    def relaxed(cls) -> TerminalSet:
        """The success criterion with thin margins (9°, 0.9 rad/s, 0.5 mm): the last stage's set."""
        return cls(max_error_deg=MAX_ORIENTATION_ERROR_DEG - 1, max_rate=0.9 * MAX_RATE, clearance=0.5e-3)

    @classmethod
    def for_target(cls, target: Target) -> TerminalSet:
        """The default: Ψ = 0 for an orientation target (Table I), the criterion for a face target."""
        return cls() if target.yaw_free else cls.exact()

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


#: From how many solves in one process ``jit=True`` pays: compiling takes 66 s on the project's
#: machine (``bench/expert_solve.py`` prints it), then each solve is about 5x faster.
JIT_MIN_SOLVES = 20


@dataclass
class Solution:
    """A solved drop.

    Attributes:
        status: ``"optimal"`` (the hard problem converged: the terminal set is met and the cost is
            locally minimal), ``"feasible"`` (the terminal set is met by a soft-constrained plan that
            the hard problem could not improve), ``"infeasible"`` (no start of the cascade met the
            terminal set within τmax and the fall time: the soft plan closest to it is returned; a
            local optimiser cannot prove that no trajectory exists) or ``"failed"`` (no trajectory).
        t: node times (s), shape (N+1,); ``t[-1]`` is the horizon.
        x: analytic-model states at the nodes, shape (N+1, 11).
        tau: torques on each interval (N·m), shape (N, 2).
        orientation_error_deg: final orientation error to the target (degrees).
        max_final_rate: largest final ``|ω_L|``, ``|ω_R|``, ``|θ̇R1|``, ``|θ̇R2|`` (rad/s), as the
            success criterion measures it.
        clearance: final height (m) of the R-body's lowest vertex above the L-body's lowest point
            (world frame; ``nan`` for an orientation target, where it does not matter).
        energy: torque energy ``∫ τᵀτ dt`` (N²·m²·s).
        cost: the value of Eq. (31) as minimised.
        solve_time: wall time of the solve (s).
        iterations: IPOPT iterations, over all attempts.
        message: IPOPT's return status of the attempt that produced the plan.
        terminal: the terminal set the drop was solved for.
        stage: the stage of the cascade that produced the plan (see :data:`STAGES`).
        attempts: every NLP tried, in order: ``(stage, "soft"|"hard", iterations, IPOPT status)``.
        zero_momentum: whether the drop has zero angular momentum (released at rest), so that the
            success criterion's rate bound applies (and the terminal set's rate bound is imposed).
    """

    status: str
    t: Array
    x: Array
    tau: Array
    orientation_error_deg: float
    max_final_rate: float
    clearance: float
    energy: float
    cost: float
    solve_time: float
    iterations: int
    message: str
    terminal: TerminalSet = field(default_factory=TerminalSet)
    stage: str = ""
    attempts: list[tuple[str, str, int, str]] = field(default_factory=list)
    zero_momentum: bool = True
    drop: Drop | None = field(default=None, repr=False)

    @property
    def feasible(self) -> bool:
        """True if the plan meets the terminal set."""
        return self.status in ("optimal", "feasible")

    @property
    def residual(self) -> float:
        """How far the plan ends from the terminal set: the largest excess of the orientation error
        (rad), of the rates (rad/s) and of the clearance shortfall (m per body length)."""
        ts = self.terminal
        error, rate = math.radians(self.orientation_error_deg), self.max_final_rate
        if ts.kind == "criterion":
            error, rate = error - math.radians(ts.max_error_deg), rate - ts.max_rate
        if not self.zero_momentum:  # it cannot stop turning: no rate bound
            rate = 0.0
        shortfall = 0.0 if math.isnan(self.clearance) else (ts.clearance - self.clearance) / _LENGTH_SCALE
        value = max(error, rate, shortfall, 0.0)
        return value if math.isfinite(value) else math.inf

    @property
    def meets_criterion(self) -> bool:
        """Whether the plan's final state meets the success criterion in the analytic model (the
        posture frozen from the horizon to touchdown)."""
        on_face = None if math.isnan(self.clearance) else self.clearance > 0
        return landing_success(self.orientation_error_deg, self.max_final_rate, on_face, self.zero_momentum)

    def posture_history(self) -> tuple[Array, Array]:
        """``q`` (rad) and ``q̇`` (rad/s) at the nodes, in the paper's coordinates (for plots)."""
        qs, qds = [], []
        for x in self.x:
            theta_L = posture.matrix_to_euler123(posture.quat_to_matrix(x[0:4]))
            qs.append(np.r_[theta_L, x[4:6]])
            qds.append(np.r_[posture.body_rates_to_euler_rates(theta_L, x[6:9]), x[9:11]])
        return np.unwrap(np.array(qs), axis=0), np.array(qds)


#: Clearance shortfalls enter residuals per this length (m): a body length (the default's).
_LENGTH_SCALE = 0.05

#: Compiled RK4 steps, by parameters and model: compiling (with the derivatives IPOPT asks for)
#: takes 66 s (see JIT_MIN_SOLVES), once per process.
_JITTED: dict[tuple[TwinBodyParams, str], ca.Function] = {}
_COMPILED: set[TwinBodyParams] = set()  # parameters whose derivatives are compiled too

#: The stages of :meth:`LandingOCP.solve`, in the order they are tried.
STAGES = ("warm_start", "library", "soft", "continuation", "loops", "relaxed")


def fall_horizon(params: TwinBodyParams, height: float) -> float:
    """Time (s) for the CoM to fall from ``height`` to the device's reach, when contact becomes possible."""
    return math.sqrt(2.0 * max(height - params.reach, 0.0) / params.gravity)


def horizon_steps(params: TwinBodyParams, height: float, control_period: float) -> int:
    """The horizon in whole control periods: the last instant before contact becomes possible."""
    return max(math.floor(fall_horizon(params, height) / control_period + 1e-9), 1)


class TorqueGuesses(Protocol):
    """What a library gives the solver: its own plan of a drop it holds, and for others torque
    sequences worth starting from (the ``"library"`` stage)."""

    def stored(self, drop: Drop, settings: dict[str, Any], dts: Array, terminal: TerminalSet) -> Solution | None:
        """The plan of this very drop, solved with these settings on the intervals ``dts``, if held."""
        ...

    def guesses(self, drop: Drop, dts: Array) -> list[Array]:
        """Torque sequences (N·m), each of shape ``(len(dts), 2)``, for the intervals ``dts`` (s)."""
        ...


class _BudgetSpentError(Exception):
    """The drop's iteration budget is spent: the cascade stops."""


@dataclass
class _Problem:
    """One drop's NLP data, shared by the stages."""

    drop: Drop | None
    target: Target
    terminal: TerminalSet
    x0: Array  # the optimiser's initial state (reduced for drops at rest)
    at_rest: bool
    zero_momentum: bool
    dts: Array
    warm_start: list[Array] = field(default_factory=list)
    softs: list[Solution] = field(default_factory=list)
    attempts: list[tuple[str, str, int, str]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.dts)

    @property
    def best_soft(self) -> Solution | None:
        """The soft plan closest to the terminal set so far (its residual counts the clearance)."""
        return min(self.softs, key=lambda r: r.residual) if self.softs else None

    @property
    def tgt(self) -> Array:
        t = self.target
        return np.r_[t.face_normal, 0.0] if t.yaw_free else posture.matrix_to_quat(t.R)


class LandingOCP:
    """The TPBVP of Sec. III for any drop, solved by multiple shooting and IPOPT.

    Args:
        params: physical parameters (the same object builds the MuJoCo model).
        weights: cost weights; default Table II-III (Case 1 torque weights).
        dt: shooting interval (s); default: the whole number of control periods closest to 20 ms
            (RK4 is accurate to ~1e-6 rad per 20 ms interval here, and the NLP stays small).
        control_period: the environment's control period (s); the horizon is a whole number of
            them, the last instant before contact becomes possible.
        terminal: the terminal set; ``None``: :meth:`TerminalSet.for_target` of each drop (the
            paper's Ψ for orientation targets, the success criterion for face targets).
        library: solved drops to start from (the ``"library"`` stage), e.g. a
            :class:`twinbody_gym.library.PlanLibrary`.
        stages: the stages of the cascade to run, in order (a subset of :data:`STAGES`).
        max_iter: IPOPT iteration limit of a soft attempt; hard attempts stop at 100.
        soft_weight: weight of the terminal residuals in the soft problem.
        n_loops: joint-loop initial guesses of the ``"loops"`` stage (0-5).
        retry_residual: the hard problem is started only from soft solutions closer than this to the
            terminal set (rad or rad/s); farther ones cannot be pulled onto it.
        iteration_budget: IPOPT iterations a drop may spend over the whole cascade (``None``: no
            limit); once spent, no further NLP is started and the best plan so far is returned. It
            bounds the time spent on drops that are out of reach (about 5-7 ms per iteration with
            ``jit``), at the price of the few drops that only a late stage solves.
        jit: compile the dynamics and their derivatives to machine code with the system's C
            compiler (about 5x faster iterations; the first solve of a process pays the compilation,
            so it suits long runs: benchmarks, evaluations).
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        weights: Weights | None = None,
        dt: float | None = None,
        control_period: float = 0.01,
        terminal: TerminalSet | None = None,
        library: TorqueGuesses | None = None,
        stages: tuple[str, ...] = STAGES,
        max_iter: int = 300,
        soft_weight: float = 1e4,
        n_loops: int = 5,
        retry_residual: float = math.radians(30.0),
        iteration_budget: int | None = None,
        jit: bool = False,
    ) -> None:
        self.params = params or TwinBodyParams()
        self.weights = weights or Weights()
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be a finite number > 0 (s), got {control_period!r}")
        if dt is None:
            dt = control_period * max(1, round(0.02 / control_period))
        ratio = dt / control_period
        if not (math.isfinite(dt) and dt > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
            raise ValueError(f"dt must be a positive multiple of control_period {control_period!r}, got {dt!r}")
        unknown = [s for s in stages if s not in STAGES]
        if unknown or not stages:
            raise ValueError(f"stages must be a non-empty subset of {STAGES}, got {stages!r}")
        self.control_period = control_period
        self.dt = dt
        self.terminal = terminal
        self.library = library
        self.stages = tuple(stages)
        self.max_iter = max_iter
        self.soft_weight = soft_weight
        self.n_loops = n_loops
        self.retry_residual = retry_residual
        if iteration_budget is not None and not (isinstance(iteration_budget, int) and iteration_budget > 0):
            raise ValueError(f"iteration_budget must be a positive integer or None, got {iteration_budget!r}")
        self.iteration_budget = iteration_budget
        self.jit = jit
        self.dynamics = TwinBodyDynamics(self.params, rk4_substeps=1)

    def settings(self, target: Target) -> dict[str, object]:
        """The settings that decide the solution of a drop to ``target`` (recorded in a plan library)."""
        return {
            "dt": self.dt,
            "control_period": self.control_period,
            "terminal": (self.terminal or TerminalSet.for_target(target)).to_dict(),
            "weights": dataclasses.asdict(self.weights),
            "soft_weight": self.soft_weight,
        }

    # ------------------------------------------------------------------ NLP construction
    @lru_cache(maxsize=64)  # noqa: B019  (one NLP per horizon length and problem kind, reused)
    def _nlp(
        self, n: int, yaw_free: bool, soft: bool, at_rest: bool, zero_momentum: bool, terminal: TerminalSet
    ) -> tuple[ca.Opti, dict]:
        # Drops at rest use the zero-momentum model (8 states, Eq. 11 reduced by the conserved
        # momentum); others the full 11-state model.
        nx, step = (NZ, self.dynamics.step_zero_momentum) if at_rest else (NX, self.dynamics.step)
        if self.jit:
            step = self._compiled(step)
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
            omega_L = self._omega_L(X[4:6, :], X[6:8, :], n + 1)
            theta_R_dot = X[6:8, :]
        else:
            omega_L, theta_R_dot = X[6:9, :], X[9:11, :]
        q_dot_star = ca.vertcat(omega_L, theta_R_dot) / omega0
        cost = (ca.DM(w.K).T @ U**2 + ca.DM(w.J).T @ q_dot_star[:, :n] ** 2) @ dts + ca.dot(
            ca.DM(w.W), q_dot_star[:, n] ** 2
        )
        opti.subject_to(opti.bounded(-1, ca.vec(U), 1))
        opti.subject_to(opti.bounded(p.theta_R1_range[0], X[4, :], p.theta_R1_range[1]))
        opti.subject_to(opti.bounded(p.theta_R2_range[0], X[5, :], p.theta_R2_range[1]))
        xf, rates_L, rates_hinge = X[:, n], omega_L[:, n], theta_R_dot[:, n]
        rates_R = self.dynamics.omega_R(xf[4:6], ca.vertcat(rates_L, rates_hinge))
        R_f = quat_to_matrix_sx(xf[0:4])
        if yaw_free:
            down = R_f @ tgt[0:3]  # the face normal in the world frame: must become -e_z
            misalignment = 1 + down[2]  # 1 - cos(error): zero only with the face down
            psi = ca.vertcat(down[0], down[1])
        else:
            q_err = quat_multiply(ca.vertcat(tgt[0], -tgt[1:4]), xf[0:4] / ca.norm_2(xf[0:4]))
            misalignment = ca.sumsqr(q_err[1:4])  # sin²(error / 2)
            psi = q_err[1:4]
        # With angular momentum the device cannot stop turning: no bound on the final rates then.
        rates = ca.vertcat(rates_L, rates_hinge) if zero_momentum else ca.DM.zeros(0)
        penalty = misalignment + ca.sumsqr(rates)
        if yaw_free:
            # The L-body's face touches first: every R-body vertex above the L-body's lowest point.
            clearance = self.dynamics.clearance(xf[0:4], xf[4:6], 0.01)
            penalty += ca.sumsqr(ca.fmax(terminal.clearance - clearance, 0) / _LENGTH_SCALE)
        rho = opti.parameter()  # weight of the penalty in the soft problem
        if soft:
            cost += rho * penalty
        else:
            if terminal.kind == "exact":
                # At zero momentum ω_L = A(θR) θ̇R: θ̇R = 0 stops the L-body too, and asking for both
                # would make the constraints linearly dependent (IPOPT then stalls).
                opti.subject_to(ca.vertcat(psi, rates_hinge if zero_momentum else rates) == 0)
                if yaw_free:
                    opti.subject_to(down[2] <= 0)
            else:
                e = math.radians(terminal.max_error_deg)
                opti.subject_to(misalignment <= (1 - math.cos(e) if yaw_free else math.sin(e / 2) ** 2))
                if zero_momentum:
                    r2 = terminal.max_rate**2
                    opti.subject_to(opti.bounded(-terminal.max_rate, rates_hinge, terminal.max_rate))
                    opti.subject_to(ca.vertcat(ca.sumsqr(rates_L), ca.sumsqr(rates_R)) <= r2)
            if yaw_free:
                opti.subject_to(clearance >= terminal.clearance)
        opti.minimize(cost)
        opti.solver(
            "ipopt",
            {"print_time": False},
            # A small initial barrier: the start is often near a hinge bound (Case 1: θR2 = -82.6°).
            {
                "print_level": 0,
                # The hard problem starts from a converged soft solution or a solved neighbour: it
                # meets the terminal set within a few dozen iterations or not at all.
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

    def compile(self) -> float:
        """With ``jit``, compile the dynamics and the derivatives IPOPT asks for now, rather than in
        the first solve (for fair timings); returns the seconds it took (0 if already done)."""
        if not self.jit or self.params in _COMPILED:
            return 0.0
        start = time.perf_counter()
        for step in (self.dynamics.step_zero_momentum, self.dynamics.step):
            f = self._compiled(step)
            f(np.zeros(f.size1_in(0)), np.zeros(NU), 0.0)  # CasADi compiles at the first call
        # The derivatives are compiled when an NLP first needs them: one small solve of a drop at rest.
        LandingOCP(self.params, control_period=self.control_period, stages=("soft",), jit=True).solve(case_drop(1))
        _COMPILED.add(self.params)
        return time.perf_counter() - start

    def _compiled(self, step: ca.Function) -> ca.Function:
        key = (self.params, step.name())
        if key not in _JITTED:  # shared by every LandingOCP of these parameters in this process
            x, u, h = (ca.SX.sym(n, step.size1_in(i)) for i, n in enumerate(("x", "tau", "dt")))
            jit_options = {"flags": ["-O1"], "verbose": False, "directory": tempfile.gettempdir()}
            options = {"jit": True, "compiler": "shell", "jit_options": jit_options}
            _JITTED[key] = ca.Function(f"{step.name()}_jit", [x, u, h], [step(x, u, h)], options)
        return _JITTED[key]

    # ------------------------------------------------------------------ solving
    def horizon(self, height: float) -> Array:
        """The shooting intervals (s) of a drop from ``height``: whole control periods, so that a
        policy replays the torques exactly; the last interval may be shorter than ``dt``."""
        tf = horizon_steps(self.params, height, self.control_period) * self.control_period
        n = max(1, math.ceil(tf / self.dt - 1e-9))
        dts = np.full(n, self.dt)
        dts[-1] = tf - self.dt * (n - 1)
        return dts

    def solve(self, drop: Drop, warm_start: Solution | list[Array] | None = None) -> Solution:
        """Solve the drop; never raises for an infeasible drop (see :class:`Solution`).

        ``warm_start``: a solution of this drop's horizon, or torque sequences (N·m, one row per
        shooting interval) to start from. See :meth:`solve_state` for the cascade.
        """
        x0 = self.dynamics.state_from_posture(drop.posture, drop.velocity)
        return self._solve(drop, drop.height, drop.target, x0, drop.at_rest, warm_start)

    def solve_state(
        self, x0: Array, height: float, target: Target, warm_start: Solution | list[Array] | None = None
    ) -> Solution:
        """Solve from an analytic-model state ``x0`` (11), as a release from ``height`` (m).

        For plans made in flight, where the body rates are measured: no Euler-angle rates (singular
        at θL2 = ±90°) are involved. The zero-momentum model is used if every rate is below
        :data:`twinbody_gym.cases.REST_TOLERANCE`, or if the rates carry no angular momentum.
        ``warm_start`` as in :meth:`solve`, on the intervals of :meth:`horizon` ``(height)``.

        The cascade (:data:`STAGES`; the same for every drop, nothing tuned per drop), stopped as
        soon as a plan meets the terminal set:

        1. ``warm_start``: the hard problem (the terminal set as constraints) from the given start;
        2. ``library``: the same from each of the library's guesses (neighbouring solved drops);
        3. ``soft``: the soft problem (the terminal residuals as a penalty), which IPOPT converges
           from rest, then the hard problem from its solution;
        4. ``continuation``: from the best soft plan so far (or from rest), a 100x stiffer soft
           problem, then the hard problem;
        5. ``loops``: the soft and then the hard problem from hinge loops inside the hinge ranges;
        6. ``relaxed`` (face targets): the hard problem with the criterion's thinnest margins
           (:meth:`TerminalSet.relaxed`) from the best soft plan so far (or from rest).

        If none meets the terminal set, the soft plan closest to it (:attr:`Solution.residual`, which
        counts the clearance) is returned, marked infeasible.
        """
        x0 = np.asarray(x0, dtype=float)
        at_rest = bool(np.all(np.abs(x0[6:11]) <= REST_TOLERANCE))
        return self._solve(None, height, target, x0, at_rest, warm_start)

    def _zero_momentum(self, x0: Array) -> bool:
        """Whether the state's angular momentum is that of rates below REST_TOLERANCE."""
        M = np.asarray(self.dynamics.mass_matrix(x0[4:6]))
        equivalent_rates = np.linalg.solve(M[0:3, 0:3], M[0:3, :] @ x0[6:11])  # ω_L with the hinges locked
        return bool(np.all(np.abs(equivalent_rates) <= REST_TOLERANCE))

    def _solve(
        self,
        drop: Drop | None,
        height: float,
        target: Target,
        x0: Array,
        at_rest: bool,
        warm_start: Solution | list[Array] | None,
    ) -> Solution:
        start = time.perf_counter()
        zero_momentum = at_rest or self._zero_momentum(x0)
        if at_rest:
            x0 = np.r_[x0[0:6], x0[9:11]]
        terminal = self.terminal or TerminalSet.for_target(target)
        dts = self.horizon(height)
        if drop is not None and self.library is not None and warm_start is None:
            stored = self.library.stored(drop, self.settings(target), dts, terminal)
            if stored is not None:
                stored.solve_time = time.perf_counter() - start
                return stored
        if isinstance(warm_start, Solution):
            warm_start = [warm_start.tau]
        p = _Problem(drop, target, terminal, x0, at_rest, zero_momentum, dts, list(warm_start or []))
        result = None
        try:
            for name in self.stages:
                result = getattr(self, f"_stage_{name}")(p)
                if result is not None:
                    break
        except _BudgetSpentError:
            result = None
        if result is None:
            if not p.softs:  # nothing to fall back on yet: one soft plan from rest, budget or not
                p.softs.append(self._attempt(p, "soft", True, self._rest(p), budgeted=False))
            result = p.best_soft
            result.status = "infeasible" if np.all(np.isfinite(result.x)) else "failed"
        result.solve_time = time.perf_counter() - start
        result.attempts = p.attempts
        result.iterations = sum(a[2] for a in p.attempts)
        return result

    # ------------------------------------------------------------------ the stages
    def _stage_warm_start(self, p: _Problem) -> Solution | None:
        return self._hard_from_torques(p, "warm_start", p.warm_start)

    def _stage_library(self, p: _Problem) -> Solution | None:
        if self.library is None or p.drop is None:
            return None
        return self._hard_from_torques(p, "library", self.library.guesses(p.drop, p.dts))

    def _stage_soft(self, p: _Problem) -> Solution | None:
        return self._soft_then_hard(p, "soft", self._rest(p))

    def _stage_continuation(self, p: _Problem) -> Solution | None:
        best = p.best_soft
        if best is not None and best.residual >= self.retry_residual:
            return None
        guess = self._rest(p) if best is None else self._guess(best, p)
        return self._soft_then_hard(p, "continuation", guess, 100 * self.soft_weight)

    def _stage_loops(self, p: _Problem) -> Solution | None:
        for guess in self._loop_guesses(p)[: self.n_loops]:
            result = self._soft_then_hard(p, "loops", guess)
            if result is not None:
                return result
        return None

    def _stage_relaxed(self, p: _Problem) -> Solution | None:
        if p.terminal.kind != "criterion":
            return None
        if not p.softs and self._attempt_soft(p, "relaxed", self._rest(p)) is None:
            return None
        best = p.best_soft
        if best.residual >= self.retry_residual:
            return None
        relaxed = dataclasses.replace(p, terminal=TerminalSet.relaxed())  # shares the attempts and softs
        result = self._attempt(relaxed, "relaxed", False, self._guess(best, p))
        return result if result.feasible else None

    # ------------------------------------------------------------------ attempts
    def _attempt_soft(self, p: _Problem, stage: str, guess: tuple[Array, Array], rho: float | None = None):
        """A soft attempt kept among the drop's soft plans if it converged (else None)."""
        soft = self._attempt(p, stage, True, guess, rho)
        if soft.status != "converged":
            return None
        p.softs.append(soft)
        return soft

    def _hard_from_torques(self, p: _Problem, stage: str, torques: list[Array]) -> Solution | None:
        for tau in torques:
            if len(tau) != p.n:
                continue
            result = self._attempt(p, stage, False, self._rollout(p, tau / self.params.tau_max))
            if result.feasible:
                return result
        return None

    def _soft_then_hard(
        self, p: _Problem, stage: str, guess: tuple[Array, Array], rho: float | None = None
    ) -> Solution | None:
        soft = self._attempt_soft(p, stage, guess, rho)
        if soft is None or soft.residual >= self.retry_residual:
            return None
        hard = self._attempt(p, stage, False, self._guess(soft, p))
        if hard.feasible:
            return hard
        if soft.residual <= PSI_TOLERANCE:  # the soft plan is inside the set: good enough
            soft.status = "feasible"
            return soft
        return None

    def _attempt(
        self,
        p: _Problem,
        stage: str,
        soft: bool,
        guess: tuple[Array, Array],
        rho: float | None = None,
        budgeted: bool = True,
    ) -> Solution:
        """One NLP: soft (status ``"converged"`` or ``""``) or hard (``"optimal"`` if it met the set)."""
        spent = sum(a[2] for a in p.attempts)
        if budgeted and self.iteration_budget is not None and spent >= self.iteration_budget:
            raise _BudgetSpentError
        opti, v = self._nlp(p.n, p.target.yaw_free, soft, p.at_rest, p.zero_momentum, p.terminal)
        opti.set_value(v["rho"], self.soft_weight if rho is None else rho)
        opti.set_value(v["x0"], p.x0)
        opti.set_value(v["dts"], p.dts)
        opti.set_value(v["tgt"], p.tgt)
        opti.set_initial(v["X"], guess[0].T)
        opti.set_initial(v["U"], guess[1].T)
        try:
            value = opti.solve_limited().value
        except RuntimeError:  # IPOPT gave up ("Infeasible_Problem_Detected", ...): keep its last iterate
            value = opti.debug.value
        stats = opti.stats()
        message = str(stats.get("return_status", ""))
        p.attempts.append((stage, "soft" if soft else "hard", int(stats.get("iter_count", 0)), message))
        X = np.asarray(value(v["X"])).reshape(len(p.x0), p.n + 1).T
        if p.at_rest:
            X = self.dynamics.expand(X)
        U = np.asarray(value(v["U"])).reshape(NU, p.n).T
        result = self._result(X, U, p, float(value(v["cost"])))
        result.stage, result.message = stage, message
        converged = bool(stats.get("success")) and np.all(np.isfinite(X)) and np.all(np.isfinite(U))
        if converged:
            result.status = "converged" if soft else ("optimal" if result.residual < 1e-4 else "")
        return result

    # ------------------------------------------------------------------ initial guesses
    def _rest(self, p: _Problem) -> tuple[Array, Array]:
        return np.tile(p.x0, (p.n + 1, 1)), np.zeros((p.n, NU))

    def _guess(self, sol: Solution, p: _Problem) -> tuple[Array, Array]:
        x = np.c_[sol.x[:, 0:6], sol.x[:, 9:11]] if p.at_rest else sol.x
        return x, sol.tau / self.params.tau_max

    def _bounds(self) -> tuple[Array, Array]:
        p = self.params
        return np.array([p.theta_R1_range[0], p.theta_R2_range[0]]), np.array(
            [p.theta_R1_range[1], p.theta_R2_range[1]]
        )

    def _rollout(self, p: _Problem, U: Array) -> tuple[Array, Array]:
        """States of the model under the normalised torques ``U`` from the drop's initial state
        (hinge angles held inside their ranges: a guess only needs to respect the bounds)."""
        U = np.clip(U, -1.0, 1.0)
        step = self.dynamics.step_zero_momentum if p.at_rest else self.dynamics.step
        lo, hi = self._bounds()
        X = [p.x0]
        for u, h in zip(U, p.dts):
            x = np.asarray(step(X[-1], u * self.params.tau_max, h)).ravel()
            if not np.all(np.abs(x) < 1e6):  # spun up without bound: hold the last state
                x = X[-1].copy()
            x[0:4] /= np.linalg.norm(x[0:4])
            x[4:6] = np.clip(x[4:6], lo, hi)
            X.append(x)
        return np.array(X), U

    def _loop_guesses(self, p: _Problem) -> list[tuple[Array, Array]]:
        """Hinge paths that stay inside the hinge ranges: from the initial hinge angles to the middle
        of the ranges (θR1 = 90°: the R-body upright, clear of the ground), directly or round one or
        two loops of either sense; zero hinge rates at both ends. The torques are the model's
        inverse dynamics along the path (clipped to τmax), the states the path itself."""
        lo, hi = self._bounds()
        margin = np.radians(5.0)
        centre, half = (lo + hi) / 2, (hi - lo) / 2 - margin
        t = np.r_[0.0, np.cumsum(p.dts)]
        s = t / t[-1]
        shape = s**2 * (3 - 2 * s)  # smoothstep: zero rates at both ends
        theta0 = p.x0[4:6].copy()
        guesses = []
        for cycles, sense in ((0, 0.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)):
            phase = 2 * np.pi * cycles * shape
            loop = 0.6 * half * np.c_[np.sin(phase), sense * (1 - np.cos(phase)) / 2]
            path = theta0 + np.outer(shape, centre - theta0) + loop
            path = np.clip(path, lo + margin, hi - margin)
            path[0] = theta0
            guesses.append(self._kinematic_guess(p, path, t))
        return guesses

    def _kinematic_guess(self, p: _Problem, path: Array, t: Array) -> tuple[Array, Array]:
        """States along a hinge path (orientation integrated at zero momentum) and the torques that
        the model needs to follow it (clipped)."""
        rates = np.gradient(path, t, axis=0)
        rates[0] = rates[-1] = 0.0
        accel = np.diff(rates, axis=0) / np.diff(t)[:, None]
        f = self.dynamics.f_zero_momentum
        quat = p.x0[0:4].copy()
        X, U = [], []
        for k in range(len(t)):
            z = np.r_[quat, path[k], rates[k]]
            X.append(z)
            if k == len(t) - 1:
                break
            # θ̈ = a0 + M̃⁻¹ τ (linear in τ): τ = M̃ (θ̈_path - a0).
            a0 = np.asarray(f(z, np.zeros(2))).ravel()[6:8]
            tau = np.asarray(self.dynamics.locked_inertia(path[k])) @ (accel[k] - a0)
            U.append(np.clip(tau / self.params.tau_max, -1.0, 1.0))
            omega = np.asarray(self.dynamics.connection(path[k])) @ rates[k]
            quat = posture.matrix_to_quat(
                posture.quat_to_matrix(quat) @ posture.rotation_from_vector(omega * (t[k + 1] - t[k]))
            )
        X = np.array(X)
        if not p.at_rest:  # the full state: body rates from the connection (the guess needs no more)
            X = self.dynamics.expand(X)
        return X, np.array(U)

    # ------------------------------------------------------------------ results
    def _result(self, X: Array, U: Array, p: _Problem, cost: float) -> Solution:
        tau = np.clip(U, -1.0, 1.0) * self.params.tau_max
        error, max_rate, clearance = self.final_state_measures(X[-1], p.target)
        return Solution(
            status="",
            t=np.r_[0.0, np.cumsum(p.dts)],
            x=X,
            tau=tau,
            orientation_error_deg=math.degrees(error),
            max_final_rate=max_rate,
            clearance=clearance,
            energy=float(np.sum(np.sum(tau**2, axis=1) * p.dts)),
            cost=cost,
            solve_time=0.0,
            iterations=0,
            message="",
            terminal=p.terminal,
            zero_momentum=p.zero_momentum,
            drop=p.drop,
        )

    def final_state_measures(self, x: Array, target: Target) -> tuple[float, float, float]:
        """Orientation error (rad), largest rate as the success criterion measures it (rad/s) and
        clearance (m, ``nan`` for an orientation target) of a model state ``x`` (11)."""
        if not (np.all(np.isfinite(x)) and np.linalg.norm(x[0:4]) > 0):
            return math.nan, math.nan, math.nan
        error = target.orientation_error(posture.quat_to_matrix(x[0:4]))
        omega_R = posture.body_R_rates(x[4:6], x[6:9], x[9:11])
        max_rate = max(float(np.linalg.norm(x[6:9])), float(np.linalg.norm(omega_R)), float(np.abs(x[9:11]).max()))
        clearance = (
            float(np.min(np.asarray(self.dynamics.clearance(x[0:4], x[4:6], 0.0)))) if target.yaw_free else math.nan
        )
        return error, max_rate, clearance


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
