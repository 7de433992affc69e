"""The optimal-control expert as a policy: plan with the TPBVP, track with time-varying LQR.

At the first observation of a drop the expert reads the drop off the observation (release height,
L-body orientation, hinge angles, target), solves :class:`~twinbody_gym.ocp.LandingOCP`
(warm-started from the plan library, :mod:`twinbody_gym.library`, where it applies) and linearises
the analytic model along the optimal trajectory at the environment's control rate. Each step it
applies ``u = u_ref(t) - K(t) δx``: the optimal torque plus a time-varying LQR correction of the
deviation ``δx`` (rotation vector of the L-body orientation error, hinge angles, L-body rates, hinge
rates), so the small differences between the analytic model and MuJoCo do not spoil the landing.
After the horizon (the CoM at the device's reach, a few milliseconds before touchdown) a rate
regulator holds the posture: it stops the hinges within a control period, and with them the
L-body. It uses only the observation.

Drops as they happen (:mod:`twinbody_gym.perturbations`): the expert knows its sensors' and motors'
specifications, not the episode's draws, and its model stays nominal. Rates at release within the
IMU's error bound are read as a release at rest (planned from the library, and known to carry no
angular momentum); a release with spin is planned with the full model, from the library's drops at
rest near it, its hinges stopped at the horizon; with lagging motors each command leads the lag
(:meth:`ExpertPolicy._lead`). :class:`~twinbody_gym.replanning.ReplanningExpert` re-plans in flight.

``predict`` has the shape of a stable-baselines3 policy's, so evaluation treats all policies alike.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import REST_TOLERANCE, Drop
from twinbody_gym.dynamics import NX, TwinBodyDynamics
from twinbody_gym.goals import target_from_observation
from twinbody_gym.ids import ENV_ID
from twinbody_gym.library import DEFAULT_LIBRARIES, PlanLibrary
from twinbody_gym.observation import Obs
from twinbody_gym.ocp import DEFAULT_STAGES, DualStart, LandingOCP, Solution, TerminalSet, Weights
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.perturbations import lead_command
from twinbody_gym.posture import Array
from twinbody_gym.targets import Target


@dataclass
class Plan:
    """An optimal trajectory at the env's control rate, and its LQR gains."""

    solution: Solution
    x_ref: Array  # (n+1, 11) analytic-model states at each control step
    u_ref: Array  # (n, 2) normalised torques τ/τmax
    gains: Array  # (n, 2, 10)
    target: Target  # what it lands on


class ExpertPolicy:
    """Optimal control (direct multiple shooting + IPOPT) with TVLQR tracking.

    Args:
        params: physical parameters; must be those of the env it acts in.
        control_period: the env's control period ``env.unwrapped.dt`` (s); any the env accepts.
        weights: OCP torque weights (Table III).
        terminal: the OCP's terminal set (default: per target, see :class:`TerminalSet`).
        criterion: with ``terminal=None``, the margins of the targets whose set is the success
            criterion (see :class:`LandingOCP`); default ``TerminalSet()``.
        library: ``"default"`` (the library shipped for ``env_id`` where it fits these parameters
            and control period, otherwise none, with a warning), a path or a :class:`PlanLibrary`
            (refused with :class:`~twinbody_gym.library.LibraryError` if it does not fit), or ``None``.
        target: the env's target face, to check an explicit library against.
        env_id: the env whose shipped library ``"default"`` means (default ``TwinBody-v0``'s).
        iteration_budget: IPOPT iterations a plan may spend (see :class:`LandingOCP`); ``None``: the
            whole cascade, as long as it takes.
        stop_at_budget: with ``iteration_budget``, the NLP that spends its last iteration is stopped
            there (see :class:`LandingOCP`): the plan no longer depends on the machine's speed.
        jit: compile the NLP's dynamics to C (pays from about 20 drops in a process), and the
            expert's own rollouts and TVLQR Jacobians (:meth:`compile`; the Jacobians add 81 s of
            compiling to the NLP's 214 s on the slower machine that measured 0.16.0).
        time_budget: wall-clock seconds a plan may spend (see :class:`LandingOCP`); ``None``: no limit.
        stages: the cascade's stages, in the order they are tried (see :class:`LandingOCP`).
        rest_tolerance: body and hinge rates (rad/s) at a drop's first observation up to which it
            is read as a release at rest (planned as such, with the library, and known to carry no
            angular momentum for the whole fall). Default :data:`~twinbody_gym.cases.REST_TOLERANCE`
            (exact rates); :meth:`for_env` takes it from the env's IMU specification.
        motor_time_constant: the motors' first-order lag (s; the data sheet's, :meth:`for_env` takes
            the env's). The expert leads its commands so that each control period's mean applied
            torque is the one it wants (:meth:`_lead`); 0: torques applied at once.
        first_guess: a proposal of each drop's torques, made at its release: called with the
            release observation, it returns normalised torques ``τ/τmax``, one row per control
            period from release (rows it leaves out are zero), or ``None``. The first plan's
            cascade starts from it (its ``warm_start`` and ``warm_relaxed`` stages, where
            ``stages`` has them): a learned policy's flight of the drop is such a proposal
            (:mod:`agents.warm_start`).
        ocp: a ready :class:`LandingOCP` (its compiled NLPs are reused across drops); overrides
            ``weights``, ``terminal``, ``library``, ``iteration_budget``, ``stop_at_budget``,
            ``time_budget``, ``stages``, ``criterion`` and ``jit``.
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        control_period: float = 0.01,
        weights: Weights | None = None,
        terminal: TerminalSet | None = None,
        library: str | Path | PlanLibrary | None = "default",
        target: str | None = None,
        iteration_budget: int | None = None,
        jit: bool = False,
        ocp: LandingOCP | None = None,
        env_id: str = ENV_ID,
        time_budget: float | None = None,
        rest_tolerance: float = REST_TOLERANCE,
        motor_time_constant: float = 0.0,
        stages: tuple[str, ...] = DEFAULT_STAGES,
        criterion: TerminalSet | None = None,
        first_guess: Callable[[Array], Array | None] | None = None,
        stop_at_budget: bool = False,
    ) -> None:
        for name, value in (("rest_tolerance", rest_tolerance), ("motor_time_constant", motor_time_constant)):
            if not (isinstance(value, (int, float)) and 0 <= value < math.inf):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.motor_time_constant = float(motor_time_constant)
        self.params = params or TwinBodyParams()
        self.control_period = control_period
        self.rest_tolerance = float(rest_tolerance)
        if ocp is None:
            ocp = LandingOCP(
                self.params,
                weights,
                control_period=control_period,
                terminal=terminal,
                library=self._library(library, target, env_id),
                iteration_budget=iteration_budget,
                stop_at_budget=stop_at_budget,
                jit=jit,
                time_budget=time_budget,
                stages=stages,
                criterion=criterion,
            )
        self.ocp = ocp
        self.first_guess = first_guess
        # With jit, its rollouts and TVLQR Jacobians are compiled too (re-plans 1.58x faster: bench/replan_speed.py).
        self.model = TwinBodyDynamics(self.params, rk4_substeps=2, jit=ocp.jit)
        self.plans: dict[int, Plan] = {}
        #: Per index, the tracking error ``δx`` (10) behind its last action; ``None`` once past the
        #: plan's horizon (the hold). How far a state is from the plan its label tracks (DAgger).
        self.deviation: dict[int, Array | None] = {}
        self._last: dict[int, tuple[float, Array]] = {}
        #: Per index, whether its drop was released at rest (``None``: taken over in flight, unknown).
        self.released_at_rest: dict[int, bool | None] = {}
        self._applied: dict[int, Array] = {}  # per index, the applied torque its lagging motors hold now
        self._jacobian_maps: dict[int, Any] = {}  # the step Jacobians mapped over n steps, by n

    def _library(
        self, library: str | Path | PlanLibrary | None, target: str | None, env_id: str
    ) -> PlanLibrary | None:
        if library is None:
            return None
        if isinstance(library, PlanLibrary):
            library.check(self.params, self.control_period, target)
            return library
        if library == "default":
            return PlanLibrary.default(self.params, self.control_period, target, env_id)
        return PlanLibrary.load(library, self.params, self.control_period, target)

    @classmethod
    def for_env(cls, env, **kwargs) -> ExpertPolicy:
        """An expert matched to ``env``'s parameters, control period, target, shipped library and
        IMU (``rest_tolerance``: the bound on its rate error, from the env's perturbations; the
        specification, not the episode's draws) and motors (``motor_time_constant``)."""
        base = env.unwrapped
        perturbations = getattr(base, "perturbations", None)
        if perturbations is not None:
            kwargs.setdefault("rest_tolerance", max(REST_TOLERANCE, perturbations.rate_error_bound))
            kwargs.setdefault("motor_time_constant", perturbations.motor_time_constant)
        target = base.default_target.face if base.default_target.yaw_free else None
        env_id = env.spec.id if env.spec is not None else ENV_ID
        if target is None and env_id not in DEFAULT_LIBRARIES and kwargs.get("library", "default") == "default":
            kwargs["library"] = None  # the fallback, TwinBody-v0's library, holds no orientation target
        return cls(base.params, base.dt, target=target, env_id=env_id, **kwargs)

    # ------------------------------------------------------------------ the SB3-style interface
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Actions for one observation or a batch; returns ``(actions, state)``. An observation is
        ``TwinBody-v0``'s (32,), ``TwinBody-Goal-v0``'s flat one (35,, with the goal's hinge angles)
        or its ``Dict``; a batch has a leading dimension.

        A new drop is recognised by ``episode_start``, and without it by the observation itself:
        the time since release (``-v_z / g``) going back, or a new observation at the same time.
        """
        if isinstance(observation, dict):  # TwinBody-Goal-v0: the state, then the goal (Obs' order)
            observation = np.concatenate([observation["observation"], observation["desired_goal"]], axis=-1)
        obs = np.asarray(observation, dtype=float)
        batch = obs.reshape(-1, obs.shape[-1])
        starts = np.zeros(len(batch), dtype=bool) if episode_start is None else np.asarray(episode_start).reshape(-1)
        actions = np.array([self._act(i, o, bool(s)) for i, (o, s) in enumerate(zip(batch, starts))], dtype=np.float32)
        return (actions if obs.ndim > 1 else actions[0]), state

    def replan(
        self, obs: Array, index: int = 0, ocp: LandingOCP | None = None, start: Plan | None = None, duals: bool = False
    ) -> Plan:
        """A new plan from the state of ``obs`` (a moment of the flight, not only the release), warm-
        started from the rest of ``start`` (default: index ``index``'s current plan, where it has
        one), solved by ``ocp`` (default the expert's own); with ``duals``, IPOPT starts from
        ``start``'s multipliers too, where they fit (:class:`~twinbody_gym.ocp.problem.DualStart`).
        The expert's own plans stay as they are: this is the label a re-planning expert would give,
        ``replan(obs).u_ref[0]``.
        """
        ocp = ocp or self.ocp
        t = self._time_since_release(obs)
        warm, dual_start = None, None
        plan = start or self.plans.get(index)
        if plan is not None:
            h = self.control_period
            dts = ocp.horizon(self._equivalent_height(obs))
            middle = np.cumsum(dts) - 0.5 * dts  # interval midpoints after now
            k = np.round((t - plan.solution.t[0]) / h).astype(int) + np.floor(middle / h).astype(int)
            warm = [plan.u_ref[np.clip(k, 0, len(plan.u_ref) - 1)] * self.params.tau_max]
            old = plan.solution.duals
            if duals and old is not None:  # its nodes on the new plan's clock, which starts now
                dual_start = dataclasses.replace(old, t=old.t + plan.solution.t[0] - t)
        return self._plan(np.asarray(obs, dtype=float), t, warm, ocp, index, dual_start)

    def compile(self) -> float:
        """With ``jit``, compile the solver's dynamics and the expert's own rollout and TVLQR
        Jacobians before the clock runs; returns the seconds."""
        start = time.perf_counter()
        self.ocp.compile()
        if self.model.jit:
            x, tau = np.r_[1.0, np.zeros(NX - 1)], np.zeros(2)
            for f in (self.model.step, self.model.step_jacobians):
                self.model.compiled(f)(x, tau, self.control_period)  # CasADi compiles at the first call
        return time.perf_counter() - start

    def reset(self) -> None:
        """Forget all plans."""
        self.plans.clear()
        self.deviation.clear()
        self._last.clear()
        self.released_at_rest.clear()
        self._applied.clear()

    # ------------------------------------------------------------------ internals
    def _act(self, index: int, obs: Array, episode_start: bool) -> Array:
        t = self._time_since_release(obs)
        last = self._last.get(index)
        if episode_start or last is None or index not in self.plans:
            new_drop = True
        elif abs(t - last[0]) < 1e-9:  # the same instant: the same step asked again, or another drop
            new_drop = not np.array_equal(obs, last[1])
        else:  # within a drop the time since release only grows
            new_drop = t < last[0]
        self._last[index] = (t, obs.copy())
        if new_drop:
            at_rest = bool(np.all(np.abs(self._state_from_obs(obs)[6:11]) <= self.rest_tolerance))
            self.released_at_rest[index] = True if at_rest and t < 1e-9 else None  # mid-fall: unknown
            self._applied[index] = np.zeros(2)  # the motors start from rest (a take-over: a guess)
            guess = self._release_guess(obs, t)
            self.plans[index] = self._plan(obs, t, guess, index=index, guessed=guess is not None)
        else:
            self._revise(index, obs, t)
        plan = self.plans[index]
        k = round((t - plan.solution.t[0]) / self.control_period)
        if k >= len(plan.u_ref):
            self.deviation[index] = None
            return self._lead(index, self._hold(obs))
        dx = self._error(plan.x_ref[max(k, 0)], obs)
        self.deviation[index] = dx
        return self._lead(index, np.clip(plan.u_ref[k] - plan.gains[k] @ dx, -1.0, 1.0))

    def _periods(self, dts: Array) -> Array:
        """Control periods in each shooting interval of durations ``dts`` (each spans whole ones):
        a plan's torques repeat that often at the env's rate, a guess's are averaged over them."""
        return np.maximum(1, np.round(np.asarray(dts) / self.control_period).astype(int))

    def _release_guess(self, obs: Array, t: float) -> list[Array] | None:
        """``first_guess``'s torques for a drop at its release, averaged onto the first plan's
        shooting intervals (N·m; steps it leaves out are zero), as that plan's ``warm_start``."""
        if self.first_guess is None or t >= 1e-9:
            return None
        u = self.first_guess(obs)
        if u is None or len(u) == 0:
            return None
        u = np.asarray(u, dtype=float).reshape(-1, 2)
        steps = self._periods(self.ocp.horizon(float(obs[Obs.com_height])))
        edges = np.r_[0, np.cumsum(steps)]
        u = np.vstack([u, np.zeros((max(edges[-1] - len(u), 0), 2))])
        means = [u[edges[k] : edges[k + 1]].mean(axis=0) for k in range(len(steps))]
        return [np.clip(np.array(means), -1.0, 1.0) * self.params.tau_max]

    def _lead(self, index: int, wanted: Array) -> Array:
        """The command whose lagged torque averages ``wanted`` over the next control period
        (:func:`~twinbody_gym.perturbations.lead_command`); the motors' torque is tracked from the
        expert's own commands (it is not observed)."""
        if self.motor_time_constant <= 0:
            return wanted
        applied = self._applied.get(index, np.zeros(2))
        command, self._applied[index] = lead_command(wanted, applied, self.motor_time_constant, self.control_period)
        return command

    def _revise(self, index: int, obs: Array, t: float) -> None:
        """Between a drop's first and last step: the plan-once expert keeps its plan
        (:class:`~twinbody_gym.replanning.ReplanningExpert` re-plans here)."""

    def _time_since_release(self, obs: Array) -> float:
        return -obs[Obs.com_speed] / self.params.gravity  # released at rest: v_z = -g t

    def _hold(self, obs: Array) -> Array:
        """Torques that stop the hinges within one control period (the locked-momentum inertia
        ``M̃`` times the rate change, Eq. 11 without the small rate-squared terms)."""
        theta_R, theta_R_dot = obs[Obs.theta_R], obs[Obs.theta_R_dot]
        tau = -np.asarray(self.model.locked_inertia(theta_R)) @ theta_R_dot / self.control_period
        return np.clip(tau / self.params.tau_max, -1.0, 1.0)

    @staticmethod
    def _error(x_ref: Array, obs: Array) -> Array:
        R_ref = posture.quat_to_matrix(x_ref[0:4])
        R = obs[Obs.R_L].reshape(3, 3)
        return np.r_[
            posture.rotation_vector(R_ref.T @ R),
            obs[Obs.theta_R] - x_ref[4:6],
            obs[Obs.omega_L] - x_ref[6:9],
            obs[Obs.theta_R_dot] - x_ref[9:11],
        ]

    def _state_from_obs(self, obs: Array) -> Array:
        """The analytic-model state ``x`` (11) of an observation (body rates: no Euler rates)."""
        quat = posture.matrix_to_quat(obs[Obs.R_L].reshape(3, 3))
        return np.r_[quat, obs[Obs.theta_R], obs[Obs.omega_L], obs[Obs.theta_R_dot]]

    def _equivalent_height(self, obs: Array) -> float:
        """The release height that leaves as much time before contact as remains now."""
        g, z, vz, reach = self.params.gravity, obs[Obs.com_height], obs[Obs.com_speed], self.params.reach
        remaining = (vz + math.sqrt(max(vz * vz + 2 * g * (z - reach), 0.0))) / g
        return reach + 0.5 * g * remaining**2

    def _plan(
        self,
        obs: Array,
        t: float,
        warm_start: list[Array] | None = None,
        ocp: LandingOCP | None = None,
        index: int = 0,
        duals: DualStart | None = None,
        guessed: bool = False,
    ) -> Plan:
        """The plan from ``obs`` at ``t`` s after release; ``guessed``: ``warm_start`` is the
        release guess (:meth:`_release_guess`) of a drop planned as the release at rest it is."""
        ocp = ocp or self.ocp
        x0 = self._state_from_obs(obs)
        target = target_from_observation(obs)
        height = float(obs[Obs.com_height]) if t < 1e-9 else self._equivalent_height(obs)
        theta_L = posture.matrix_to_euler123(obs[Obs.R_L].reshape(3, 3))
        at_rest = Drop(height=height, posture=np.r_[theta_L, x0[4:6]], target=target)  # this release, at rest
        tolerance = self.rest_tolerance if t < 1e-9 else REST_TOLERANCE  # a release: the IMU's bound
        if (warm_start is None or guessed) and np.all(np.abs(x0[6:11]) <= tolerance):  # at rest: a drop the library can know
            x0[6:11] = 0.0  # what rates within the tolerance are read as
            solution = ocp.solve(at_rest, warm_start)
        else:  # released with spin: the library's drops at rest near it are starts; in flight, no
            like = at_rest if t < 1e-9 else None
            zero_momentum = self.released_at_rest.get(index)
            solution = ocp.solve_state(x0, height, target, warm_start, like, zero_momentum, duals)
        solution = dataclasses.replace(solution, t=solution.t + t)  # the plan's clock: time since release
        # The optimal torques at the env's rate.
        u_ref = np.repeat(solution.tau / self.params.tau_max, self._periods(np.diff(solution.t)), axis=0)
        x_ref = self.model.simulate(x0, u_ref * self.params.tau_max, self.control_period)
        return Plan(solution, x_ref, u_ref, self._lqr_gains(x_ref, u_ref), target)

    def _lqr_gains(self, x_ref: Array, u_ref: Array) -> Array:
        """Backward Riccati recursion of the error dynamics linearised along the reference."""
        n, h, tau_max = len(u_ref), self.control_period, self.params.tau_max
        if n not in self._jacobian_maps:  # building a mapped CasADi function costs more than calling it
            self._jacobian_maps[n] = self.model.numeric(self.model.step_jacobians).map(n)
        A, B = self._jacobian_maps[n](x_ref[:-1].T, (u_ref * tau_max).T, h)
        A = np.asarray(A).reshape(10, n, 10).transpose(1, 0, 2)  # the map puts step k in columns 10k..10k+9
        B = np.asarray(B).reshape(10, n, 2).transpose(1, 0, 2) * tau_max  # per normalised torque
        # Weights in the error coordinates [δθ_L (rad), δθR (rad), δω_L (rad/s), δθ̇R (rad/s)].
        Q = np.diag([1.0] * 3 + [0.1] * 2 + [0.1] * 3 + [0.1] * 2)
        Q_f = np.diag([1e3] * 3 + [10.0] * 2 + [1e2] * 3 + [1e2] * 2)
        R = np.eye(2) * 1.0
        P = Q_f
        gains = np.zeros((n, 2, 10))
        for k in reversed(range(n)):
            Ak, Bk = A[k], B[k]
            K = np.linalg.solve(R + Bk.T @ P @ Bk, Bk.T @ P @ Ak)
            gains[k] = K
            P = Q + Ak.T @ P @ (Ak - Bk @ K)
            P = 0.5 * (P + P.T)
        return gains


_EXPERTS: dict[tuple, ExpertPolicy] = {}


def process_expert(env: Any, jit: bool, library: str = "default") -> ExpertPolicy:
    """This process's expert for ``env``'s physics and control period, with the plan ``library``
    (a path, or the default library where it fits): built once per worker process and reused, so
    its compiled NLPs are too. An expert given a library file has its terminal set
    (:attr:`PlanLibrary.terminal`: a clearance margin, say; for a library of many goals its
    :attr:`PlanLibrary.criterion`), so that it flies the library's stored plans rather than solving
    them again for another set."""
    base = env.unwrapped
    key = (env.spec.id if env.spec is not None else None, base.params, base.dt, jit, library)
    if key not in _EXPERTS:
        plans = library if library == "default" else PlanLibrary.load(library)
        sets = {} if library == "default" else {"terminal": plans.terminal, "criterion": plans.criterion}
        _EXPERTS[key] = ExpertPolicy.for_env(env, jit=jit, library=plans, **sets)
    return _EXPERTS[key]
