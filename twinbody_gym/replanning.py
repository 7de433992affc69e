"""The expert that re-plans while it falls: receding horizon from each observation, bounded in time.

:class:`~twinbody_gym.expert.ExpertPolicy` plans once, at release, and tracks that plan with TVLQR.
When the drop is not the model's (a lagging motor, a heavier body, noisy sensors), tracking can only
pull the state back towards a trajectory that no longer leads to the target. :class:`ReplanningExpert`
plans at release within :attr:`~ReplanningExpert.first_plan_budget` seconds, then every
:attr:`~ReplanningExpert.replan_period` seconds solves the OCP again from the observed state: the hard
problem (the terminal set as constraints) over the rest of the fall, warm-started from its own
current plan, stopped after :attr:`~ReplanningExpert.replan_budget` seconds. The new plan replaces
the current one only if IPOPT met the terminal set and, flown open loop in the analytic model from
the observed state, it ends no farther from the set than the current plan's remaining torques do
(within :data:`ROLLOUT_TOLERANCE`); otherwise the expert keeps tracking its current plan (a re-plan
that fails never leaves it without an action). Every re-plan is recorded
(:attr:`~ReplanningExpert.replans`, :meth:`~ReplanningExpert.replan_summary`).

A time budget makes the plans depend on the machine's speed where it cuts a solve short; the
records say how often it did (``status`` ``"infeasible"`` with IPOPT stopped). With iteration
budgets instead (``first_plan_budget=None`` with ``first_plan_iterations``, ``replan_budget=None``
with ``replan_iterations``; :data:`REPLAN_ITERATIONS` is the re-plan budget's counterpart on the
machine that measured it) every decision is a function of the observations alone: the same
drop flies the same in any run, whatever the machine's speed (:attr:`~ReplanningExpert.reproducible`);
only the seconds a decision takes still vary.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from twinbody_gym.expert import ExpertPolicy, Plan
from twinbody_gym.ocp import LandingOCP, shooting_interval
from twinbody_gym.posture import Array

#: Residuals within this (rad, or rad/s) of each other are equal: an optimal plan ends on the terminal
#: set's boundary, and its rollout at the control rate lands a fraction of a degree on either side.
ROLLOUT_TOLERANCE = math.radians(1.0)
#: The defaults: the plan at release's NLPs within 1.8 s, a re-plan every 50 ms with 30 ms for its
#: NLP (the rest of a re-plan, two rollouts and the TVLQR gains, from compiled code with ``jit``:
#: re-plans 1.58x faster than with them interpreted, ``bench/replan_speed.py``). The
#: first decision takes more than its NLPs (the plan's rollout and gains, the last IPOPT iteration):
#: with 2.0 s its p95 was 2.15 s (0.13.0's robustness table), over the 2 s the expert is allowed.
FIRST_PLAN_BUDGET = 1.8
REPLAN_PERIOD = 0.05
REPLAN_BUDGET = 0.03
#: The re-plans' shooting interval (s): twice the first plan's 20 ms, half the nodes, so that more
#: IPOPT iterations fit the budget (continued from the multipliers, 11% of all@1's re-plans are
#: accepted against 2% on 20 ms; the first plan, with seconds to spend, keeps the finer grid).
REPLAN_DT = 0.04
#: The IPOPT iterations that stand for ``REPLAN_BUDGET`` (:attr:`ReplanningExpert.reproducible`): the
#: median at which the 30 ms stopped re-plans on the 2-core machine of 0.28.0 (``bench/replan_budgets.py``).
REPLAN_ITERATIONS = 6
#: Re-planning stops this many control periods before the horizon: the hold takes over there, and a
#: plan of one or two intervals has nothing left to choose.
MIN_REMAINING_STEPS = 3


@dataclass(frozen=True)
class Replan:
    """One re-plan in flight.

    Attributes:
        t: time since release (s).
        seconds: wall time of the re-plan (the NLP, the rollouts, the TVLQR gains).
        accepted: whether the new plan replaced the current one.
        status: the new plan's :attr:`~twinbody_gym.ocp.Solution.status`.
        iterations: IPOPT iterations spent.
        residual: how far the new plan, flown open loop from the observed state, ends from the
            terminal set (:attr:`~twinbody_gym.ocp.Solution.residual`).
        kept_residual: the same for the rest of the current plan.
        message: IPOPT's return status (``"User_Requested_Stop"``: stopped by its time budget).
    """

    t: float
    seconds: float
    accepted: bool
    status: str
    iterations: int
    residual: float
    kept_residual: float
    message: str = ""


class ReplanningExpert(ExpertPolicy):
    """The optimal-control expert, re-planning in flight (receding horizon) within time budgets.

    Args:
        params, control_period, **kwargs: as :class:`~twinbody_gym.expert.ExpertPolicy` (``library``,
            ``weights``, ``jit``, ...); its ``time_budget`` is ``first_plan_budget``.
        replan_period: seconds between re-plans (whole control periods, at least one).
        first_plan_budget: wall-clock seconds the plan at release may spend (the whole cascade,
            starting from the library); ``None``: no limit, as the plan-once expert.
        first_plan_iterations: IPOPT iterations the plan at release may spend over its cascade, the
            NLP that spends the last one stopped there (:class:`~twinbody_gym.ocp.LandingOCP`'s
            ``iteration_budget`` with ``stop_at_budget``); ``None``: no such bound.
        replan_budget: wall-clock seconds a re-plan's NLP may spend (IPOPT is stopped then);
            ``None``: no limit, the re-plan ends at ``replan_iterations``.
        replan_iterations: IPOPT iterations a re-plan may spend (a bound that does not depend on
            the machine; the time budget usually ends it first).
        replan_dt: the re-plans' shooting interval (s; rounded to whole control periods).
        replanner: a ready solver for the re-plans (its NLPs reused across experts); overrides
            ``replan_budget``, ``replan_iterations`` and ``replan_dt``.
        dual_warm_start: each re-plan continues the one before it, accepted or not: IPOPT starts
            from its torques and its multipliers (:class:`~twinbody_gym.ocp.problem.DualStart`)
            with a small barrier, so that iterations cut short by the budget are not lost (the
            first re-plan of a drop starts from the current plan's torques alone, as every re-plan
            does without it).
    """

    def __init__(
        self,
        params: Any = None,
        control_period: float = 0.01,
        *,
        replan_period: float = REPLAN_PERIOD,
        first_plan_budget: float | None = FIRST_PLAN_BUDGET,
        replan_budget: float | None = REPLAN_BUDGET,
        replan_iterations: int = 30,
        replan_dt: float = REPLAN_DT,
        replanner: LandingOCP | None = None,
        dual_warm_start: bool = True,
        first_plan_iterations: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not (isinstance(replan_period, (int, float)) and math.isfinite(replan_period) and replan_period > 0):
            raise ValueError(f"replan_period must be a finite number of seconds > 0, got {replan_period!r}")
        if replan_budget is not None and not (
            isinstance(replan_budget, (int, float)) and math.isfinite(replan_budget) and replan_budget > 0
        ):
            raise ValueError(f"replan_budget must be a finite number of seconds > 0 or None, got {replan_budget!r}")
        if first_plan_iterations is not None:
            if not (isinstance(first_plan_iterations, int) and first_plan_iterations > 0):
                raise ValueError(
                    f"first_plan_iterations must be a positive integer or None, got {first_plan_iterations!r}"
                )
            if "iteration_budget" in kwargs:
                raise ValueError("give first_plan_iterations or iteration_budget, not both")
            kwargs.update(iteration_budget=first_plan_iterations, stop_at_budget=True)
        if not (isinstance(replan_iterations, int) and replan_iterations > 0):
            raise ValueError(f"replan_iterations must be a positive integer, got {replan_iterations!r}")
        if not (isinstance(replan_dt, (int, float)) and math.isfinite(replan_dt) and replan_dt > 0):
            raise ValueError(f"replan_dt must be a finite number of seconds > 0, got {replan_dt!r}")
        super().__init__(params, control_period, time_budget=first_plan_budget, **kwargs)
        self.replan_steps = max(1, round(replan_period / control_period))
        self.replan_period = self.replan_steps * control_period
        self.replanner = replanner or LandingOCP(
            self.params,
            self.ocp.weights,
            shooting_interval(control_period, replan_dt),
            control_period,
            terminal=self.ocp.terminal,
            criterion=self.ocp.criterion,
            stages=("warm_start",),
            max_iter=replan_iterations,
            time_budget=replan_budget,
            jit=self.ocp.jit,
        )
        #: Every re-plan so far, over all drops (:meth:`reset` keeps them).
        self.replans: list[Replan] = []
        self.dual_warm_start = dual_warm_start
        self._tried: dict[int, float] = {}  # per index, the time of its last re-plan
        self._previous: dict[int, Plan] = {}  # per index, its last re-plan's plan, accepted or not (dual_warm_start)

    @property
    def first_plan_budget(self) -> float | None:
        """Wall-clock seconds the plan at release may spend (its solver's time budget)."""
        return self.ocp.time_budget

    @property
    def replan_budget(self) -> float | None:
        """Wall-clock seconds a re-plan's NLP may spend (the re-plans' solver's time budget)."""
        return self.replanner.time_budget

    @property
    def reproducible(self) -> bool:
        """Whether no decision depends on the clock: no time budget on the plan at release nor on
        the re-plans (iteration budgets bound them instead)."""
        return self.ocp.time_budget is None and self.replanner.time_budget is None

    def compile(self) -> float:
        """Compile both solvers' dynamics and the expert's own (with ``jit``) before the clock runs;
        returns the seconds."""
        return super().compile() + self.replanner.compile()

    def replan_summary(self) -> dict[str, float]:
        """Re-plans so far: how many, the share accepted, their wall time (median, p95, s) and
        IPOPT iterations (median)."""
        seconds = np.array([r.seconds for r in self.replans])
        return {
            "replans": len(self.replans),
            "iterations_median": float(np.median([r.iterations for r in self.replans])) if self.replans else math.nan,
            "accepted": float(np.mean([r.accepted for r in self.replans])) if self.replans else math.nan,
            "seconds_median": float(np.median(seconds)) if len(seconds) else math.nan,
            "seconds_p95": float(np.percentile(seconds, 95)) if len(seconds) else math.nan,
            "seconds_max": float(seconds.max()) if len(seconds) else math.nan,
        }

    # ------------------------------------------------------------------ internals
    def _revise(self, index: int, obs: Array, t: float) -> None:
        plan = self.plans[index]
        last = self._tried.get(index)
        if last is None or last > t:  # a new drop since
            last = float(plan.solution.t[0])
            self._previous.pop(index, None)
        h = self.control_period
        k = round((t - plan.solution.t[0]) / h)
        if round((t - last) / h) < self.replan_steps or len(plan.u_ref) - k < MIN_REMAINING_STEPS:
            return
        start = time.perf_counter()
        self._tried[index] = t
        x0 = self._state_from_obs(obs)
        previous = self._previous.get(index) if self.dual_warm_start else None
        candidate = self.replan(obs, index, self.replanner, start=previous, duals=previous is not None)
        if self.dual_warm_start and np.all(np.isfinite(candidate.u_ref)):
            self._previous[index] = candidate
        else:  # nothing to continue from: the next re-plan starts from the current plan again
            self._previous.pop(index, None)
        residual = self._residual(candidate, candidate.x_ref[-1])
        kept = self._residual(candidate, self.model.simulate(x0, plan.u_ref[k:] * self.params.tau_max, h)[-1])
        # Only a plan that met the set, and ends no farther from it flown from here: IPOPT's unconverged
        # iterates, accepted where closer, lost landings (10 drops per perturbation: 1-3 each).
        optimal = candidate.solution.status == "optimal"
        accepted = optimal and residual <= kept + ROLLOUT_TOLERANCE
        if accepted:
            self.plans[index] = candidate
        s = candidate.solution
        seconds = time.perf_counter() - start
        self.replans.append(Replan(t, seconds, accepted, s.status, s.iterations, residual, kept, s.message))

    def _residual(self, plan: Plan, x_end: Array) -> float:
        """:attr:`Solution.residual` of a plan of ``plan``'s kind (terminal set, momentum) ending at ``x_end``."""
        error, rate, clearance, hinge = self.replanner.final_state_measures(x_end, plan.target)
        return dataclasses.replace(
            plan.solution,
            orientation_error_deg=math.degrees(error),
            max_final_rate=rate,
            clearance=clearance,
            hinge_error_deg=math.degrees(hinge),
        ).residual
