"""The cascade: the starts :meth:`LandingOCP.solve` tries, in order, until a plan meets the terminal set.

The same for every drop, nothing tuned per drop (:data:`CASCADE`, names in :data:`STAGES`):

1. ``warm_start``: the hard problem (the terminal set as constraints) from the given start;
2. ``warm_relaxed``: where a start was given and the terminal set is the criterion's, the hard
   problem with the criterion's thinnest margins (:meth:`TerminalSet.relaxed`) from the soft plan
   the start converges to, then from the start itself (a start that nearly lands, such as a
   learned policy's flight: :mod:`agents.warm_start`; it reaches the drops that otherwise only
   the late stages plan);
3. ``library``: the hard problem from each of the library's guesses (neighbouring solved drops; for a
   plan from a state, those of the drop at rest it is given as ``like``);
4. ``soft``: the soft problem (the terminal residuals as a penalty), which IPOPT converges from
   rest, then the hard problem from its solution;
5. ``continuation``: from the best soft plan so far (or from rest), a 100x stiffer soft problem,
   then the hard problem;
6. ``loops``: the soft and then the hard problem from hinge loops inside the hinge ranges (for a
   target that fixes the hinge angles, only where a soft plan came within ``retry_residual`` of
   the terminal set, or none was made);
7. ``relaxed`` (face targets): the hard problem with the criterion's thinnest margins
   (:meth:`TerminalSet.relaxed`) from the best soft plan so far (or from rest).

If none meets the terminal set, the solver returns the soft plan closest to it
(:attr:`Solution.residual`, which counts the clearance), marked infeasible; where no soft plan was
made and none can be (a cascade of :data:`HARD_ONLY_STAGES`, or the time budget spent), the plan of
any attempt closest to it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.ocp import guesses
from twinbody_gym.ocp.guesses import Guess
from twinbody_gym.ocp.problem import PSI_TOLERANCE, DualStart, Solution, TerminalSet
from twinbody_gym.posture import Array
from twinbody_gym.targets import Target

if TYPE_CHECKING:  # the solver runs the stages; they only call it back
    from twinbody_gym.ocp.solver import LandingOCP


class BudgetSpentError(Exception):
    """The drop's iteration budget is spent: the cascade stops."""


@dataclass
class DropProblem:
    """One drop's NLP data, shared by the stages; it collects their soft plans and attempts."""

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
    plans: list[Solution] = field(default_factory=list)  # every attempt's plan, soft or hard
    like: Drop | None = None  # a drop at rest whose library neighbours are tried (a plan from a state)
    deadline: float = math.inf  # time.perf_counter() at which the time budget is spent
    duals: DualStart | None = None  # multipliers the warm_start stage's hard problem starts from too

    @property
    def n(self) -> int:
        return len(self.dts)

    @property
    def best_soft(self) -> Solution | None:
        """The soft plan closest to the terminal set so far (its residual counts the clearance)."""
        return min(self.softs, key=lambda r: r.residual) if self.softs else None

    @property
    def best_plan(self) -> Solution | None:
        """The plan of any attempt, soft or hard, closest to the terminal set so far."""
        return min(self.plans, key=lambda r: r.residual) if self.plans else None

    @property
    def tgt(self) -> Array:
        """The NLP's target parameter: the face normal (and a 0), or the target quaternion."""
        t = self.target
        return np.r_[t.face_normal, 0.0] if t.yaw_free else posture.matrix_to_quat(t.R)

    @property
    def hinge_tgt(self) -> Array:
        """The NLP's hinge-angle parameter (zeros, unused, where the target leaves the hinges free)."""
        return np.zeros(2) if self.target.theta_R is None else np.asarray(self.target.theta_R)

    def rest(self) -> Guess:
        return guesses.rest(self.x0, self.n)


# ---------------------------------------------------------------------- moves the stages share
def attempt_soft(ocp: LandingOCP, p: DropProblem, stage: str, guess: Guess, rho: float | None = None):
    """A soft attempt, kept among the drop's soft plans if it converged (else None)."""
    soft, converged = ocp.attempt(p, stage, True, guess, rho)
    if not converged:
        return None
    p.softs.append(soft)
    return soft


def hard_from_torques(ocp: LandingOCP, p: DropProblem, stage: str, torques: list[Array]) -> Solution | None:
    """The hard problem from each torque sequence (rolled out from the drop) until one meets the set."""
    for tau in torques:
        if len(tau) != p.n:
            continue
        guess = guesses.rollout(ocp.dynamics, p.x0, p.dts, p.at_rest, tau / ocp.params.tau_max)
        result, _ = ocp.attempt(p, stage, False, guess)
        if result.feasible:
            return result
    return None


def soft_then_hard(
    ocp: LandingOCP, p: DropProblem, stage: str, guess: Guess, rho: float | None = None
) -> Solution | None:
    """The soft problem from ``guess``, then the hard one from its solution if it came close."""
    soft = attempt_soft(ocp, p, stage, guess, rho)
    if soft is None or soft.residual >= ocp.retry_residual:
        return None
    hard, _ = ocp.attempt(p, stage, False, guesses.from_solution(soft, p.at_rest, ocp.params.tau_max))
    if hard.feasible:
        return hard
    if soft.residual <= PSI_TOLERANCE:  # the soft plan is inside the set: good enough
        return dataclasses.replace(soft, status="feasible")
    return None


def hard_relaxed(ocp: LandingOCP, p: DropProblem, stage: str, guess: Guess) -> Solution | None:
    """The hard problem with the criterion's thinnest margins (:meth:`TerminalSet.relaxed`) from
    ``guess``, if it meets them (its attempt recorded with ``p``'s)."""
    relaxed = dataclasses.replace(p, terminal=TerminalSet.relaxed())  # shares the attempts and softs
    result, _ = ocp.attempt(relaxed, stage, False, guess)
    return result if result.feasible else None


def soft_beyond_retry(ocp: LandingOCP, p: DropProblem) -> bool:
    """Whether the best soft plan so far ends ``retry_residual`` or farther from the terminal set
    (False where none was made): the hard problem cannot be pulled onto the set from there."""
    best = p.best_soft
    return best is not None and best.residual >= ocp.retry_residual


# ---------------------------------------------------------------------- the stages
class Stage(Protocol):
    """One start of the cascade: a plan inside the terminal set, or None to go on."""

    name: str

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None: ...


class WarmStart:
    name = "warm_start"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        return hard_from_torques(ocp, p, self.name, p.warm_start)


class WarmRelaxed:
    name = "warm_relaxed"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        if p.terminal.kind != "criterion":
            return None
        tau_max = ocp.params.tau_max
        for tau in p.warm_start:
            if len(tau) != p.n:
                continue
            guess = guesses.rollout(ocp.dynamics, p.x0, p.dts, p.at_rest, tau / tau_max)
            # The soft plan first: from it the relaxed problem converges more often (15 of 16 late
            # landings against 13 from the start itself, docs/results.md 0.24.0).
            soft = attempt_soft(ocp, p, self.name, guess)
            if soft is not None and soft.residual < ocp.retry_residual:
                result = hard_relaxed(ocp, p, self.name, guesses.from_solution(soft, p.at_rest, tau_max))
                if result is not None:
                    return result
            result = hard_relaxed(ocp, p, self.name, guess)
            if result is not None:
                return result
        return None


class FromLibrary:
    name = "library"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        drop = p.drop or p.like
        if ocp.library is None or drop is None:
            return None
        return hard_from_torques(ocp, p, self.name, ocp.library.guesses(drop, p.dts))


class Soft:
    name = "soft"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        return soft_then_hard(ocp, p, self.name, p.rest())


class Continuation:
    name = "continuation"
    stiffer = 100.0  # the soft weight, times this

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        if soft_beyond_retry(ocp, p):
            return None
        best = p.best_soft
        guess = p.rest() if best is None else guesses.from_solution(best, p.at_rest, ocp.params.tau_max)
        return soft_then_hard(ocp, p, self.name, guess, self.stiffer * ocp.soft_weight)


class Loops:
    name = "loops"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        if p.target.fixes_hinges and soft_beyond_retry(ocp, p):
            # With the hinge angles at landing fixed, a soft plan that ends this far says the goal
            # is out of the fall's reach: loops did not bring one within reach, and cost seconds
            # (measured on the goal env's report drops, docs/expert.md).
            return None
        for guess in guesses.hinge_loops(ocp.dynamics, p.x0, p.dts, p.at_rest)[: ocp.n_loops]:
            result = soft_then_hard(ocp, p, self.name, guess)
            if result is not None:
                return result
        return None


class Relaxed:
    name = "relaxed"

    def run(self, ocp: LandingOCP, p: DropProblem) -> Solution | None:
        if p.terminal.kind != "criterion":
            return None
        if not p.softs and attempt_soft(ocp, p, self.name, p.rest()) is None:
            return None
        best = p.best_soft
        if best.residual >= ocp.retry_residual:
            return None
        return hard_relaxed(ocp, p, self.name, guesses.from_solution(best, p.at_rest, ocp.params.tau_max))


#: The stages in the order they are tried.
CASCADE: tuple[Stage, ...] = (WarmStart(), WarmRelaxed(), FromLibrary(), Soft(), Continuation(), Loops(), Relaxed())
#: Their names: what :attr:`Solution.stage` and ``LandingOCP(stages=...)`` take.
STAGES = tuple(stage.name for stage in CASCADE)
#: What a drop is tried with by default: every stage but ``warm_relaxed``, whose relaxed plans
#: from a given start would replace the re-plans and DAgger labels that start from a previous plan.
DEFAULT_STAGES = tuple(name for name in STAGES if name != "warm_relaxed")
#: The stages that only start the hard problem from given torques (no soft plan of their own).
HARD_ONLY_STAGES = ("warm_start", "library")
