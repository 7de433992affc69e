"""The problem's data: cost weights (Eq. 31), the terminal set (Eq. 29), a solved drop, the horizon.

Weights. The paper's weights are non-dimensional "acceptable levels", printed as diag(1/J) and
diag(1/K) (Tables II-III). With ``t* = ω0 t``, ``ω0 = sqrt(τmax / (I_m π))`` (Eq. 15-17),
``q̇* = q̇/ω0`` (Eq. 18) and ``τ* = τ/τmax``, the integrand of Eq. (31) in SI is
``(Σ_i J_i q̇*_i² + Σ_j K_j τ*_j²) ω0`` per second, and the constant ω0 does not change the
minimiser. ``K`` comes from Table III (Case 1's for any drop) and ``J`` from the rate part of
Table II, with the L-body's body rates standing in for the Euler-angle rates (on the Table I
optima the ``J`` term is 0.8% and 0.2% of the cost: the paper's levels make it a mild damping of
the rates, the torque term dominates). The angle part of Table II (levels 2π rad, "keep the angles
within a turn") has no meaning for an orientation on SO(3) and the hinge ranges are hard bounds
here, so it is left out. ``W`` is blank in the paper (0 by default); the terminal set is a hard
constraint, so ``W`` can only matter in a soft plan.

Horizon. The device lands when its lowest point reaches the ground, which depends on the final
posture. The horizon ends when the CoM reaches the height ``reach`` (the farthest any point of the
device can be from its CoM): until then no contact is possible. The expert holds the final
posture with a rate regulator for the few milliseconds from there to touchdown.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.success import MAX_HINGE_ERROR_DEG, MAX_ORIENTATION_ERROR_DEG, MAX_RATE, landing_success
from twinbody_gym.targets import Target

#: Table III, diag(1/K) for Case 1 and Case 2 (non-dimensional torque levels).
K_LEVELS = {1: (1.2e-3, 1.0e-3), 2: (4.0e-3, 2.5e-3)}
#: Table II, diag(1/J): levels of [θL1..3, θR1, θR2, θ̇L1..3, θ̇R1, θ̇R2] (non-dimensional).
J_LEVELS = (6.28e3, 6.28e3, 6.28e3, 3.14e3, 3.14e3, 0.11e3, 0.02e3, 0.11e3, 0.11e3, 0.02e3)

#: Tolerance on the terminal constraints that counts as met (rad, rad/s, or m per body length).
PSI_TOLERANCE = 1e-6
#: A hard plan whose residual is below this is "optimal" (IPOPT's own feasibility is tighter).
OPTIMAL_RESIDUAL = 1e-4

# Clearances (m): how far every R-body vertex must stay above the L-body's lowest point at the
# horizon, so that the L-body's face touches the ground first (the contact rule of the criterion).
#: The criterion terminal set's clearance.
CLEARANCE = 1e-3
#: The paper's Ψ = 0 with a face target: the face exactly down, a wider margin.
EXACT_CLEARANCE = 2e-3
#: The last stage's set, the criterion's thinnest margins.
RELAXED_CLEARANCE = 0.5e-3
#: Clearance shortfalls enter residuals and penalties per this length (m): a body length (the default's).
LENGTH_SCALE = 0.05
#: Smoothing (m) of the NLP's lowest-point expression (``dynamics.clearance``'s ``eps``), which keeps
#: its derivatives continuous; with it the clearance is never overstated.
CLEARANCE_SMOOTHING = 0.01

#: What :attr:`Solution.status` can be, in order from best to worst (see :class:`Solution`).
STATUSES = ("optimal", "feasible", "infeasible", "failed")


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


@dataclass(frozen=True)
class TerminalSet:
    """Where a plan must be at the horizon, when contact with the ground first becomes possible.

    Two kinds:

    * ``"exact"``: the paper's Ψ = 0 (Eq. 29): the target orientation (for a face target: the face
      exactly down) and every rate zero. Table I is solved with it.
    * ``"criterion"``: what the success criterion (:mod:`twinbody_gym.success`) asks, with margins:
      orientation within ``max_error_deg`` of the target, every body angular speed and hinge rate at
      most ``max_rate``. A landing needs no more, and the set is far larger than a point.

    A drop with angular momentum (released spinning) cannot stop turning: for it both kinds bound
    only the hinge rates (zero, or at most ``max_rate``), so that it lands turning as one rigid body,
    as slowly as its momentum allows.

    For a face target both kinds also ask that every R-body vertex is at least ``clearance`` above
    the L-body's lowest point, in the world frame: the L-body's face touches the ground first. For a
    target that fixes the hinge angles, ``"exact"`` asks for them exactly and ``"criterion"`` within
    :attr:`max_hinge_error_deg`.

    Attributes:
        kind: ``"exact"`` or ``"criterion"``.
        max_error_deg: largest orientation error (degrees), kind ``"criterion"``.
        max_rate: largest ``|ω_L|``, ``|ω_R|``, ``|θ̇R1|``, ``|θ̇R2|`` (rad/s), kind ``"criterion"``.
        clearance: height of the R-body's lowest vertex above the L-body's lowest point (m).
    """

    kind: str = "criterion"
    max_error_deg: float = MAX_ORIENTATION_ERROR_DEG / 2
    max_rate: float = MAX_RATE / 2
    clearance: float = CLEARANCE

    def __post_init__(self) -> None:
        if self.kind not in ("exact", "criterion"):
            raise ValueError(f"terminal set kind must be 'exact' or 'criterion', got {self.kind!r}")
        if not (0 < self.max_error_deg <= MAX_ORIENTATION_ERROR_DEG):
            raise ValueError(f"max_error_deg must be in (0, {MAX_ORIENTATION_ERROR_DEG}], got {self.max_error_deg!r}")
        if not (0 < self.max_rate <= MAX_RATE):
            raise ValueError(f"max_rate must be in (0, {MAX_RATE}] rad/s, got {self.max_rate!r}")
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise ValueError(f"clearance must be a finite number >= 0 (m), got {self.clearance!r}")

    @property
    def max_hinge_error_deg(self) -> float:
        """Largest hinge angle error (degrees), kind ``"criterion"``: the orientation margin's share
        of its criterion, applied to the hinge criterion."""
        return self.max_error_deg * MAX_HINGE_ERROR_DEG / MAX_ORIENTATION_ERROR_DEG

    @classmethod
    def exact(cls, clearance: float = EXACT_CLEARANCE) -> TerminalSet:
        """The paper's Ψ = 0."""
        return cls(kind="exact", clearance=clearance)

    @classmethod
    def relaxed(cls) -> TerminalSet:
        """The success criterion with thin margins (9°, 0.9 rad/s, 0.5 mm): the last stage's set."""
        return cls(max_error_deg=MAX_ORIENTATION_ERROR_DEG - 1, max_rate=0.9 * MAX_RATE, clearance=RELAXED_CLEARANCE)

    @classmethod
    def for_target(cls, target: Target, criterion: TerminalSet | None = None) -> TerminalSet:
        """The default: Ψ = 0 for an orientation target (Table I), the criterion for a face target
        and for a target that fixes the hinge angles (``criterion``, default ``TerminalSet()``: other
        margins, for learners' labels, say). (The paper's Ψ leaves the hinges free; with them fixed
        as well IPOPT does not close the last 0.01° of Table I's Case 1 from a plan that close, and
        the exact plan it finds by continuation costs 25 times the torque energy.)"""
        if target.yaw_free or target.fixes_hinges:
            return criterion or cls()
        return cls.exact()

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class DualStart:
    """The multipliers of an NLP's constraints at its last iterate (:attr:`Solution.duals`), for a
    later NLP of the same kind to start from (IPOPT warm-started in its duals as well as its primal:
    :func:`~twinbody_gym.ocp.transcription.shifted_duals`).

    Attributes:
        t: node times (s) of the NLP they came from, on the clock of the problem they are to start,
            whose first node is at 0: a plan's own have its nodes' times (``t[0] = 0``); for a
            re-plan 50 ms later, ``t - 0.05``.
        lam_g: CasADi's ``lam_g``, in the order of
            :func:`~twinbody_gym.ocp.transcription.constraint_layout`.
        nx: its state dimension (8: the zero-momentum model; 11: the full one).
    """

    t: Array
    lam_g: Array
    nx: int


@dataclass(frozen=True)
class Solution:
    """A solved drop (immutable: a changed copy is ``dataclasses.replace(solution, ...)``).

    Attributes:
        status: one of :data:`STATUSES`:

            * ``"optimal"``: the hard problem converged: the terminal set is met and the cost is
              locally minimal;
            * ``"feasible"``: the terminal set is met by a soft-constrained plan that the hard
              problem could not improve;
            * ``"infeasible"``: the plan does not meet the terminal set. A solve returns it when no
              stage of the cascade met the set within τmax and the fall time (the soft plan closest
              to it: a local optimiser cannot prove that no trajectory exists); inside the cascade
              every attempt that has not (yet) met the set has it;
            * ``"failed"``: no trajectory at all (non-finite states).
        t: node times (s), shape (N+1,); ``t[-1]`` is the horizon.
        x: analytic-model states at the nodes, shape (N+1, 11).
        tau: torques on each interval (N·m), shape (N, 2).
        orientation_error_deg: final orientation error to the target (degrees).
        hinge_error_deg: final hinge angle error to the target (degrees; 0 where it leaves them free).
        max_final_rate: largest final ``|ω_L|``, ``|ω_R|``, ``|θ̇R1|``, ``|θ̇R2|`` (rad/s), as the
            success criterion measures it.
        clearance: final height (m) of the R-body's lowest vertex above the L-body's lowest point
            (world frame; ``nan`` for an orientation target, where it does not matter).
        energy: torque energy ``∫ τᵀτ dt`` (N²·m²·s).
        cost: the value of Eq. (31) as minimised (``nan`` for a plan read from a library).
        solve_time: wall time of the solve (s).
        iterations: IPOPT iterations, over all attempts.
        message: IPOPT's return status of the attempt that produced the plan.
        terminal: the terminal set the drop was solved for.
        stage: the stage of the cascade that produced the plan (one of
            :data:`twinbody_gym.ocp.STAGES`).
        attempts: every NLP tried, in order: ``(stage, "soft"|"hard", iterations, IPOPT status)``.
        zero_momentum: whether the drop has zero angular momentum (released at rest), so that the
            success criterion's rate bound applies (and the terminal set's rate bound is imposed).
        drop: the drop, where the plan was made for one (``None`` for a plan made in flight).
        duals: the multipliers of the NLP's constraints at the attempt's last iterate (``None`` for
            a plan read from a library): a later re-plan of the same kind may start from them.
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
    solve_time: float = 0.0
    hinge_error_deg: float = 0.0
    iterations: int = 0
    message: str = ""
    terminal: TerminalSet = field(default_factory=TerminalSet)
    stage: str = ""
    attempts: tuple[tuple[str, str, int, str], ...] = ()
    zero_momentum: bool = True
    drop: Drop | None = field(default=None, repr=False)
    duals: DualStart | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def feasible(self) -> bool:
        """True if the plan meets the terminal set."""
        return self.status in ("optimal", "feasible")

    @property
    def residual(self) -> float:
        """How far the plan ends from the terminal set: the largest excess of the orientation error
        (rad), of the hinge error (rad), of the rates (rad/s) and of the clearance shortfall (m per
        body length)."""
        ts = self.terminal
        error, rate = math.radians(self.orientation_error_deg), self.max_final_rate
        hinge = math.radians(self.hinge_error_deg)
        if ts.kind == "criterion":
            error, rate = error - math.radians(ts.max_error_deg), rate - ts.max_rate
            hinge -= math.radians(ts.max_hinge_error_deg)
        if not self.zero_momentum:  # it cannot stop turning, only its hinges can
            hinge_rate = float(np.abs(self.x[-1, 9:11]).max()) if len(self.x) else 0.0
            rate = hinge_rate - (ts.max_rate if ts.kind == "criterion" else 0.0)
        shortfall = 0.0 if math.isnan(self.clearance) else (ts.clearance - self.clearance) / LENGTH_SCALE
        value = max(error, hinge, rate, shortfall, 0.0)
        return value if math.isfinite(value) else math.inf

    @property
    def meets_criterion(self) -> bool:
        """Whether the plan's final state meets the success criterion in the analytic model (the
        posture frozen from the horizon to touchdown)."""
        on_face = None if math.isnan(self.clearance) else self.clearance > 0
        return landing_success(
            self.orientation_error_deg, self.max_final_rate, on_face, self.zero_momentum, self.hinge_error_deg
        )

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
