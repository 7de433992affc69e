"""The front door of the solver: :class:`LandingOCP`, one drop at a time.

It puts together the transcription (:mod:`twinbody_gym.ocp.transcription`), the starts
(:mod:`twinbody_gym.ocp.guesses`) and the cascade (:mod:`twinbody_gym.ocp.cascade`), and makes
:class:`~twinbody_gym.ocp.problem.Solution` objects of what IPOPT returns.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import REST_TOLERANCE, Drop
from twinbody_gym.dynamics import NU
from twinbody_gym.ocp.cascade import CASCADE, DEFAULT_STAGES, HARD_ONLY_STAGES, STAGES, BudgetSpentError, DropProblem
from twinbody_gym.ocp.guesses import Guess
from twinbody_gym.ocp.problem import (
    OPTIMAL_RESIDUAL,
    DualStart,
    Solution,
    TerminalSet,
    TorqueGuesses,
    Weights,
    horizon_steps,
)
from twinbody_gym.ocp.transcription import Transcription, shifted_duals
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.targets import Target

_BY_NAME = {stage.name: stage for stage in CASCADE}
#: The default shooting interval (s), before rounding to whole control periods.
SHOOTING_DT = 0.02


def shooting_interval(control_period: float, seconds: float = SHOOTING_DT) -> float:
    """The whole number of control periods (at least one) closest to ``seconds``: a shooting
    interval a policy replays exactly."""
    return control_period * max(1, round(seconds / control_period))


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
        criterion: with ``terminal=None``, the set of the targets whose default is the success
            criterion (face targets, targets that fix the hinge angles); default ``TerminalSet()``.
            Other margins make a goal library's labels for learners (``library build --max-error-deg``).
        library: solved drops to start from (the ``"library"`` stage), e.g. a
            :class:`twinbody_gym.library.PlanLibrary`.
        stages: the stages of the cascade to run, in order (a subset of :data:`STAGES`; default
            :data:`DEFAULT_STAGES`).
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
        time_budget: wall-clock seconds a drop may spend (``None``: no limit): IPOPT is stopped
            when it runs out (between two iterations) and no further NLP is started; the best plan so
            far is returned, as with ``iteration_budget``. Results then depend on the machine's speed.
        stop_at_budget: with ``iteration_budget``, IPOPT is also stopped inside the NLP that spends
            the budget's last iteration (between two iterations, as a time budget stops it), so
            that no drop spends more: the time budget's counterpart that does not depend on the
            machine's speed (the same drop, the same plan, however fast the machine).
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        weights: Weights | None = None,
        dt: float | None = None,
        control_period: float = 0.01,
        terminal: TerminalSet | None = None,
        library: TorqueGuesses | None = None,
        stages: tuple[str, ...] = DEFAULT_STAGES,
        max_iter: int = 300,
        soft_weight: float = 1e4,
        n_loops: int = 5,
        retry_residual: float = math.radians(30.0),
        iteration_budget: int | None = None,
        jit: bool = False,
        time_budget: float | None = None,
        criterion: TerminalSet | None = None,
        stop_at_budget: bool = False,
    ) -> None:
        self.params = params or TwinBodyParams()
        self.weights = weights or Weights()
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be a finite number > 0 (s), got {control_period!r}")
        if dt is None:
            dt = shooting_interval(control_period)
        ratio = dt / control_period
        if not (math.isfinite(dt) and dt > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1):
            raise ValueError(f"dt must be a positive multiple of control_period {control_period!r}, got {dt!r}")
        unknown = [s for s in stages if s not in STAGES]
        if unknown or not stages:
            raise ValueError(f"stages must be a non-empty subset of {STAGES}, got {stages!r}")
        if iteration_budget is not None and not (isinstance(iteration_budget, int) and iteration_budget > 0):
            raise ValueError(f"iteration_budget must be a positive integer or None, got {iteration_budget!r}")
        if time_budget is not None and not (isinstance(time_budget, (int, float)) and 0 < time_budget < math.inf):
            raise ValueError(f"time_budget must be a finite number of seconds > 0 or None, got {time_budget!r}")
        if stop_at_budget and iteration_budget is None:
            raise ValueError("stop_at_budget needs an iteration_budget, got iteration_budget=None")
        self.control_period = control_period
        self.dt = dt
        self.terminal = terminal
        if criterion is not None and criterion.kind != "criterion":
            raise ValueError(f"criterion must be a terminal set of kind 'criterion', got {criterion!r}")
        self.criterion = criterion or TerminalSet()
        self.library = library
        self.stages = tuple(stages)
        self.max_iter = max_iter
        self.soft_weight = soft_weight
        self.n_loops = n_loops
        self.retry_residual = retry_residual
        self.iteration_budget = iteration_budget
        self.jit = jit
        self.time_budget = time_budget
        self.stop_at_budget = stop_at_budget
        stoppable = time_budget is not None or stop_at_budget
        self.transcription = Transcription(self.params, self.weights, max_iter, jit, stoppable=stoppable)
        self.dynamics = self.transcription.dynamics

    def settings(self, target: Target | None) -> dict[str, object]:
        """The settings that decide the solution of a drop to ``target`` (recorded in a plan library).
        With ``target=None``, those of drops with any goal: ``"terminal"`` is then ``None`` where
        each goal has its default terminal set (:meth:`TerminalSet.for_target`), and ``"criterion"``
        (only where it is not the default, so that older libraries read the same) its margins."""
        if self.terminal is not None:
            terminal: dict[str, object] | None = self.terminal.to_dict()
        else:
            terminal = None if target is None else TerminalSet.for_target(target, self.criterion).to_dict()
        settings = {
            "dt": self.dt,
            "control_period": self.control_period,
            "terminal": terminal,
            "weights": dataclasses.asdict(self.weights),
            "soft_weight": self.soft_weight,
        }
        if self.terminal is None and self.criterion != TerminalSet():
            settings["criterion"] = self.criterion.to_dict()
        return settings

    def compile(self) -> float:
        """With ``jit``, compile the dynamics and the derivatives IPOPT asks for now, rather than in
        the first solve (for fair timings); returns the seconds it took (0 if already done)."""
        return self.transcription.compile()

    def horizon(self, height: float) -> Array:
        """The shooting intervals (s) of a drop from ``height``: whole control periods, so that a
        policy replays the torques exactly; the last interval may be shorter than ``dt``."""
        tf = horizon_steps(self.params, height, self.control_period) * self.control_period
        n = max(1, math.ceil(tf / self.dt - 1e-9))
        dts = np.full(n, self.dt)
        dts[-1] = tf - self.dt * (n - 1)
        return dts

    # ------------------------------------------------------------------ solving
    def solve(self, drop: Drop, warm_start: Solution | list[Array] | None = None) -> Solution:
        """Solve the drop; never raises for an infeasible drop (see :class:`Solution`).

        A drop the library holds is served from it, solved with the same settings (the same plan,
        no solve). Otherwise the cascade (:mod:`twinbody_gym.ocp.cascade`) runs, starting with
        ``warm_start``: a solution of this drop's horizon, or torque sequences (N·m, one row per
        shooting interval).
        """
        x0 = self.dynamics.state_from_posture(drop.posture, drop.velocity)
        return self._solve(drop, drop.height, drop.target, x0, drop.at_rest, warm_start)

    def solve_state(
        self,
        x0: Array,
        height: float,
        target: Target,
        warm_start: Solution | list[Array] | None = None,
        like: Drop | None = None,
        zero_momentum: bool | None = None,
        duals: DualStart | None = None,
    ) -> Solution:
        """Solve from an analytic-model state ``x0`` (11), as a release from ``height`` (m).

        For plans made in flight, where the body rates are measured: no Euler-angle rates (singular
        at θL2 = ±90°) are involved. The zero-momentum model is used if every rate is below
        :data:`twinbody_gym.cases.REST_TOLERANCE`. The terminal rate bound is imposed if the state
        carries no angular momentum: ``zero_momentum`` where the caller knows it (momentum is
        conserved in flight: a drop released at rest has none, whatever noisy rates or a model
        slightly off make of it), else judged from the rates. ``warm_start`` as in :meth:`solve`,
        on the intervals of :meth:`horizon` ``(height)``. ``like``: a drop at rest whose library
        neighbours the ``"library"`` stage tries (a release with some spin is near the same
        release at rest, and the library holds drops at rest). ``duals``: multipliers of an earlier
        plan of the same kind (a re-plan's previous one) that the ``"warm_start"`` stage's hard
        problem starts from as well, with a small barrier (ignored where they do not fit).
        """
        x0 = np.asarray(x0, dtype=float)
        at_rest = bool(np.all(np.abs(x0[6:11]) <= REST_TOLERANCE))
        return self._solve(None, height, target, x0, at_rest, warm_start, like, zero_momentum, duals)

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
        like: Drop | None = None,
        zero_momentum: bool | None = None,
        duals: DualStart | None = None,
    ) -> Solution:
        start = time.perf_counter()
        if zero_momentum is None:
            zero_momentum = at_rest or self._zero_momentum(x0)
        if at_rest:
            x0 = np.r_[x0[0:6], x0[9:11]]
        terminal = self.terminal or TerminalSet.for_target(target, self.criterion)
        dts = self.horizon(height)
        if drop is not None and self.library is not None and warm_start is None:
            stored = self.library.stored(drop, self.settings(target), dts, terminal)
            if stored is not None:
                return dataclasses.replace(stored, solve_time=time.perf_counter() - start)
        if isinstance(warm_start, Solution):
            warm_start = [warm_start.tau]
        p = DropProblem(
            drop, target, terminal, x0, at_rest, zero_momentum, dts, list(warm_start or []), like=like, duals=duals
        )
        if self.time_budget is not None:
            p.deadline = start + self.time_budget
        result = None
        try:
            for name in self.stages:
                result = _BY_NAME[name].run(self, p)
                if result is not None:
                    break
        except BudgetSpentError:
            result = None
        if result is None:
            # No time left for another NLP, or a cascade of hard starts only: the best plan tried.
            hard_only = set(self.stages) <= set(HARD_ONLY_STAGES) or time.perf_counter() >= p.deadline
            best = p.best_soft or (p.best_plan if hard_only else None)
            if best is None:  # nothing to fall back on yet: one soft plan from rest, budget or not
                best = self.attempt(p, "soft", True, p.rest(), budgeted=False)[0]
            result = dataclasses.replace(best, status="infeasible" if np.all(np.isfinite(best.x)) else "failed")
        return dataclasses.replace(
            result,
            solve_time=time.perf_counter() - start,
            attempts=tuple(p.attempts),
            iterations=sum(a[2] for a in p.attempts),
        )

    def attempt(
        self,
        p: DropProblem,
        stage: str,
        soft: bool,
        guess: Guess,
        rho: float | None = None,
        budgeted: bool = True,
    ) -> tuple[Solution, bool]:
        """One NLP of the cascade, recorded in ``p.attempts``: the plan (``"optimal"`` if a hard
        problem met the terminal set, else ``"infeasible"``) and whether IPOPT converged.
        Raises :class:`~twinbody_gym.ocp.cascade.BudgetSpentError` once the drop's budget (iterations
        or time) is spent."""
        spent = sum(a[2] for a in p.attempts)
        if budgeted and self.iteration_budget is not None and spent >= self.iteration_budget:
            raise BudgetSpentError
        if budgeted and time.perf_counter() >= p.deadline:
            raise BudgetSpentError
        self.transcription.deadline = p.deadline  # where IPOPT is stopped (a time_budget's NLPs)
        # ... and after how many more iterations (stop_at_budget's NLPs)
        left = self.iteration_budget - spent if self.stop_at_budget and budgeted else math.inf
        self.transcription.start_iterations(left)
        t = p.target
        kind = (p.n, t.yaw_free, soft, p.at_rest, p.zero_momentum, p.terminal, t.fixes_hinges)
        nlp = self.transcription.nlp(*kind)
        lam_g = None
        if p.duals is not None and stage == "warm_start" and not soft:
            lam_g = shifted_duals(p.duals, p.dts, len(p.x0), nlp.opti.ng)
            if lam_g is not None:
                nlp = self.transcription.nlp(*kind, warm=True)
        opti = nlp.opti
        opti.set_value(nlp.rho, self.soft_weight if rho is None else rho)
        opti.set_value(nlp.x0, p.x0)
        opti.set_value(nlp.dts, p.dts)
        opti.set_value(nlp.tgt, p.tgt)
        opti.set_value(nlp.hinge_tgt, p.hinge_tgt)
        opti.set_initial(nlp.X, guess[0].T)
        opti.set_initial(nlp.U, guess[1].T)
        if lam_g is not None:
            opti.set_initial(opti.lam_g, lam_g)
        try:
            value = opti.solve_limited().value
        except RuntimeError:  # IPOPT gave up ("Infeasible_Problem_Detected", ...): keep its last iterate
            value = opti.debug.value
        stats = opti.stats()
        message = str(stats.get("return_status", ""))
        p.attempts.append((stage, "soft" if soft else "hard", int(stats.get("iter_count", 0)), message))
        X = np.asarray(value(nlp.X)).reshape(len(p.x0), p.n + 1).T
        if p.at_rest:
            X = self.dynamics.expand(X)
        U = np.asarray(value(nlp.U)).reshape(NU, p.n).T
        converged = bool(stats.get("success")) and bool(np.all(np.isfinite(X)) and np.all(np.isfinite(U)))
        result = self._result(X, U, p, float(value(nlp.cost)), stage, message)
        lam = np.asarray(value(opti.lam_g), dtype=float).ravel()
        result = dataclasses.replace(result, duals=DualStart(result.t, lam, len(p.x0)))
        if converged and not soft and result.residual < OPTIMAL_RESIDUAL:
            result = dataclasses.replace(result, status="optimal")
        p.plans.append(result)
        return result, converged

    def _result(self, X: Array, U: Array, p: DropProblem, cost: float, stage: str, message: str) -> Solution:
        tau = np.clip(U, -1.0, 1.0) * self.params.tau_max
        error, max_rate, clearance, hinge_error = self.final_state_measures(X[-1], p.target)
        return Solution(
            status="infeasible",
            t=np.r_[0.0, np.cumsum(p.dts)],
            x=X,
            tau=tau,
            orientation_error_deg=math.degrees(error),
            hinge_error_deg=math.degrees(hinge_error),
            max_final_rate=max_rate,
            clearance=clearance,
            energy=float(np.sum(np.sum(tau**2, axis=1) * p.dts)),
            cost=cost,
            message=message,
            terminal=p.terminal,
            stage=stage,
            zero_momentum=p.zero_momentum,
            drop=p.drop,
        )

    def final_state_measures(self, x: Array, target: Target) -> tuple[float, float, float, float]:
        """Orientation error (rad), largest rate as the success criterion measures it (rad/s),
        clearance (m, ``nan`` for an orientation target) and hinge error (rad, 0 where the target
        leaves the hinges free) of a model state ``x`` (11)."""
        if not (np.all(np.isfinite(x)) and np.linalg.norm(x[0:4]) > 0):
            return math.nan, math.nan, math.nan, math.nan
        error = target.orientation_error(posture.quat_to_matrix(x[0:4]))
        omega_R = posture.body_R_rates(x[4:6], x[6:9], x[9:11])
        max_rate = max(float(np.linalg.norm(x[6:9])), float(np.linalg.norm(omega_R)), float(np.abs(x[9:11]).max()))
        clearance = (
            float(np.min(np.asarray(self.dynamics.clearance(x[0:4], x[4:6], 0.0)))) if target.yaw_free else math.nan
        )
        return error, max_rate, clearance, target.hinge_error(x[4:6])

