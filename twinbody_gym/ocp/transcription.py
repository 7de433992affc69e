"""Direct multiple shooting of the landing problem: the NLP handed to IPOPT through CasADi.

One shooting node per interval (whole control periods of the environment), one RK4 step of the
analytic model (:mod:`twinbody_gym.dynamics`) per interval. No multipliers to guess (the paper's
ν, Table III); torque bounds (Eq. 30) and hinge ranges are plain bounds. Drops at rest use the
zero-momentum model (8 states: Eq. 11 reduced by the conserved momentum), others the full 11.

Two problems per horizon: the *hard* one, with the terminal set (Eq. 29, or the success
criterion with margins) as constraints, and the *soft* one, with the terminal residuals as a
penalty of weight ``rho``, which IPOPT converges from rest. Each is built once per horizon length
and kind and reused for every drop (:meth:`Transcription.nlp`).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from twinbody_gym.dynamics import NU, NX, NZ, TwinBodyDynamics, quat_multiply, quat_to_matrix_sx
from twinbody_gym.ocp.problem import CLEARANCE_SMOOTHING, LENGTH_SCALE, PSI_TOLERANCE, DualStart, TerminalSet, Weights
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array

#: From how many solves in one process ``jit=True`` pays: compiling takes 66 s on the project's
#: machine (``bench/expert_solve.py`` prints it), then each solve is about 5x faster.
JIT_MIN_SOLVES = 20

#: A warm-started NLP's initial barrier parameter (IPOPT's ``mu_init``; a cold one starts at 1e-3):
#: from a primal and dual start near the solution, a large barrier would first push the iterate
#: off the active bounds it should stay on.
WARM_MU_INIT = 1e-5
#: How close to its bounds a warm start may stay (IPOPT's ``warm_start_*_bound_push``).
WARM_BOUND_PUSH = 1e-6

#: Parameters whose RK4 steps are compiled with the derivatives IPOPT asks for (66 s, see
#: JIT_MIN_SOLVES), once per process.
_COMPILED: set[TwinBodyParams] = set()  # parameters whose derivatives are compiled too


@dataclass(frozen=True)
class NLP:
    """One transcribed problem: the CasADi ``Opti`` and its variables and parameters."""

    opti: ca.Opti
    X: ca.MX  # states at the nodes (nx, n+1)
    U: ca.MX  # normalised torques τ/τmax on the intervals (2, n)
    x0: ca.MX  # initial state (parameter)
    dts: ca.MX  # interval lengths (parameter)
    tgt: ca.MX  # target quaternion, or the face normal (first 3) for a face target (parameter)
    hinge_tgt: ca.MX  # target hinge angles, where the target fixes them (parameter, 2)
    rho: ca.MX  # weight of the penalty in the soft problem (parameter)
    cost: ca.MX
    stop: ca.Callback | None = None  # the deadline check (kept alive with the NLP)


def constraint_layout(nx: int, n: int) -> dict[str, slice]:
    """Where each block of an NLP's constraints ``g`` sits (the order :meth:`Transcription.nlp` states
    them): the initial state (``nx``), the dynamics (``nx`` per interval, tying its end node), the
    torque bounds (2 per interval), the two hinge ranges (one per node each), the terminal set."""
    out, i = {}, 0
    for name, size in (("initial", nx), ("dynamics", nx * n), ("torque", 2 * n), ("hinge1", n + 1), ("hinge2", n + 1)):
        out[name], i = slice(i, i + size), i + size
    out["terminal"] = slice(i, None)
    return out


def shifted_duals(start: DualStart, dts: Array, nx: int, ng: int) -> Array | None:
    """``start``'s multipliers moved onto the intervals ``dts`` (s) of an NLP of ``nx`` states and
    ``ng`` constraints, each block interpolated in time (a node's on node times, an interval's on
    interval midpoints; the initial state's multiplier is the costate at the first node, as a
    dynamics multiplier is at its interval's end node), the terminal set's copied. ``None`` where
    they do not fit: another model, or another terminal set."""
    m, n = len(start.t) - 1, len(dts)
    old, new = constraint_layout(start.nx, m), constraint_layout(nx, n)
    lam = np.asarray(start.lam_g, dtype=float)
    if start.nx != nx or len(lam) - old["terminal"].start != ng - new["terminal"].start or not np.all(np.isfinite(lam)):
        return None
    t_old, t_new = np.asarray(start.t, dtype=float), np.r_[0.0, np.cumsum(dts)]
    mid_old, mid_new = (t_old[1:] + t_old[:-1]) / 2, (t_new[1:] + t_new[:-1]) / 2

    def interp(query: Array, source: Array, values: Array) -> Array:
        return np.column_stack([np.interp(query, source, values[:, j]) for j in range(values.shape[1])])

    # Columns of vec(·) are contiguous (CasADi is column-major): row k of the reshape is interval k.
    costate = np.vstack([lam[old["initial"]], lam[old["dynamics"]].reshape(m, nx)])
    at_nodes = interp(t_new, t_old, costate)
    out = np.empty(ng)
    out[new["initial"]] = at_nodes[0]
    out[new["dynamics"]] = at_nodes[1:].ravel()
    out[new["torque"]] = interp(mid_new, mid_old, lam[old["torque"]].reshape(m, 2)).ravel()
    for block in ("hinge1", "hinge2"):
        out[new[block]] = np.interp(t_new, t_old, lam[old[block]])
    out[new["terminal"]] = lam[old["terminal"]]
    return out


class _Deadline(ca.Callback):
    """IPOPT's iteration callback: a non-zero answer stops it (``User_Requested_Stop``) once its
    transcription's deadline has passed or its iteration limit is reached."""

    def __init__(self, transcription: Transcription, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.transcription = transcription
        self.sizes = {"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": np_}
        self.construct("deadline", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg: list) -> list:
        t = self.transcription
        t.iterations += 1  # IPOPT calls it at its start point, then after each iteration
        return [1 if t.iterations >= t.iteration_limit or time.perf_counter() >= t.deadline else 0]


class Transcription:
    """Builds (and caches) the NLPs of one set of parameters and weights.

    Args:
        params: physical parameters.
        weights: the cost weights of Eq. (31).
        max_iter: IPOPT iteration limit of a soft problem; a hard one stops at 100.
        jit: compile the dynamics and their derivatives to machine code (see :data:`JIT_MIN_SOLVES`).
        stoppable: IPOPT stops between two iterations once ``time.perf_counter()`` passes
            :attr:`deadline` (a time budget) or once it has run :attr:`iteration_limit` iterations
            (:meth:`start_iterations`; an iteration budget); a Python callback per iteration, so
            only where asked.
    """

    def __init__(
        self, params: TwinBodyParams, weights: Weights, max_iter: int = 300, jit: bool = False, stoppable: bool = False
    ) -> None:
        self.params = params
        self.weights = weights
        self.max_iter = max_iter
        self.jit = jit
        self.stoppable = stoppable
        #: ``time.perf_counter()`` at which a running solve is stopped (with ``stoppable``).
        self.deadline = math.inf
        #: IPOPT iterations the next solve may run (with ``stoppable``), and those run so far.
        self.iteration_limit = math.inf
        self.iterations = -1
        self.dynamics = TwinBodyDynamics(params, rk4_substeps=1)

    def start_iterations(self, limit: float) -> None:
        """The next solve stops after ``limit`` IPOPT iterations (``math.inf``: its own ``max_iter``)."""
        self.iteration_limit = limit
        self.iterations = -1

    @lru_cache(maxsize=128)  # noqa: B019  (one NLP per horizon length, problem kind and start, reused)
    def nlp(
        self,
        n: int,
        yaw_free: bool,
        soft: bool,
        at_rest: bool,
        zero_momentum: bool,
        terminal: TerminalSet,
        hinges: bool = False,
        warm: bool = False,
    ) -> NLP:
        """The NLP of ``n`` intervals: face (``yaw_free``) or orientation target, soft or hard,
        reduced model (``at_rest``) or full, with or without the final rate bound (``zero_momentum``),
        with the hinge angles free or fixed (``hinges``: the parameter ``hinge_tgt``); ``warm``: IPOPT
        starts from the given multipliers too (``opti.lam_g``'s initial value, :class:`DualStart`)
        with a small barrier (:data:`WARM_MU_INIT`)."""
        nx, step = (NZ, self.dynamics.step_zero_momentum) if at_rest else (NX, self.dynamics.step)
        if self.jit:
            step = self.compiled(step)
        opti = ca.Opti()
        X = opti.variable(nx, n + 1)
        U = opti.variable(NU, n)  # τ/τmax
        x0 = opti.parameter(nx)
        dts = opti.parameter(n)
        tgt = opti.parameter(4)
        hinge_tgt = opti.parameter(2)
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
        q_dot_star = ca.vertcat(omega_L, theta_R_dot) / omega0  # Eq. (18)
        cost = (ca.DM(w.K).T @ U**2 + ca.DM(w.J).T @ q_dot_star[:, :n] ** 2) @ dts + ca.dot(
            ca.DM(w.W), q_dot_star[:, n] ** 2
        )  # Eq. (31)
        opti.subject_to(opti.bounded(-1, ca.vec(U), 1))  # Eq. (30)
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
        # With angular momentum the device cannot stop turning: only its hinges can stop (then it
        # turns as one rigid body, as slowly as its momentum allows).
        rates = ca.vertcat(rates_L, rates_hinge) if zero_momentum else rates_hinge
        penalty = misalignment + ca.sumsqr(rates)
        hinge_miss = xf[4:6] - hinge_tgt
        if hinges:
            penalty += ca.sumsqr(hinge_miss)
        if yaw_free:
            # The L-body's face touches first: every R-body vertex above the L-body's lowest point.
            clearance = self.dynamics.clearance(xf[0:4], xf[4:6], CLEARANCE_SMOOTHING)
            penalty += ca.sumsqr(ca.fmax(terminal.clearance - clearance, 0) / LENGTH_SCALE)
        rho = opti.parameter()
        if soft:
            cost += rho * penalty
        else:
            if terminal.kind == "exact":  # Eq. (29)
                # At zero momentum ω_L = A(θR) θ̇R: θ̇R = 0 stops the L-body too, and asking for both
                # would make the constraints linearly dependent (IPOPT then stalls).
                opti.subject_to(ca.vertcat(psi, rates_hinge) == 0)
                if hinges:
                    opti.subject_to(hinge_miss == 0)
                if yaw_free:
                    opti.subject_to(down[2] <= 0)
            else:
                e = math.radians(terminal.max_error_deg)
                opti.subject_to(misalignment <= (1 - math.cos(e) if yaw_free else math.sin(e / 2) ** 2))
                if hinges:
                    bound = math.radians(terminal.max_hinge_error_deg)
                    opti.subject_to(opti.bounded(-bound, hinge_miss, bound))
                opti.subject_to(opti.bounded(-terminal.max_rate, rates_hinge, terminal.max_rate))
                if zero_momentum:
                    r2 = terminal.max_rate**2
                    opti.subject_to(ca.vertcat(ca.sumsqr(rates_L), ca.sumsqr(rates_R)) <= r2)
            if yaw_free:
                opti.subject_to(clearance >= terminal.clearance)
        opti.minimize(cost)
        options: dict[str, object] = {"print_time": False}
        if self.stoppable:
            options["iteration_callback"] = _Deadline(self, opti.nx, opti.ng, opti.np)
        ipopt: dict[str, object] = {
            "print_level": 0,
            # The hard problem starts from a converged soft solution or a solved neighbour: it
            # meets the terminal set within a few dozen iterations or not at all.
            "max_iter": self.max_iter if soft else min(self.max_iter, 100),
            # A small initial barrier: the start is often near a hinge bound (Case 1: θR2 = -82.6°).
            "mu_init": 1e-3,
            "constr_viol_tol": PSI_TOLERANCE / 10,
            "sb": "yes",
        }
        if warm:
            ipopt["mu_init"] = WARM_MU_INIT
            ipopt["warm_start_init_point"] = "yes"
            for push in ("bound_push", "slack_bound_push", "mult_bound_push"):
                ipopt[f"warm_start_{push}"] = WARM_BOUND_PUSH
        opti.solver("ipopt", options, ipopt)
        return NLP(opti, X, U, x0, dts, tgt, hinge_tgt, rho, cost, options.get("iteration_callback"))

    def _omega_L(self, theta_R: ca.MX, theta_R_dot: ca.MX, m: int) -> ca.MX:
        """``ω_L = A(θR) θ̇R`` (3×m) for m columns of hinge angles and rates."""
        A = self.dynamics.connection.map(m)(theta_R)  # 3 × 2m
        return ca.horzcat(*[A[:, 2 * k : 2 * k + 2] @ theta_R_dot[:, k] for k in range(m)])

    def compiled(self, step: ca.Function) -> ca.Function:
        """``step`` compiled to machine code, shared by every transcription of these parameters."""
        return self.dynamics.compiled(step)

    def compile(self) -> float:
        """With ``jit``, compile the dynamics and the derivatives IPOPT asks for now, rather than in
        the first solve (for fair timings); returns the seconds it took (0 if already done)."""
        if not self.jit or self.params in _COMPILED:
            return 0.0
        start = time.perf_counter()
        for step in (self.dynamics.step_zero_momentum, self.dynamics.step):
            f = self.compiled(step)
            f(np.zeros(f.size1_in(0)), np.zeros(NU), 0.0)  # CasADi compiles at the first call
        # The derivatives are compiled when an NLP first needs them: small soft problems from rest
        # (both kinds of final-rate handling share the reduced model's derivatives). CasADi asks
        # for a derivative of as many directions as the NLP's sparsity needs: one interval needs
        # fewer than two or more (fwd13 against fwd20 for the full model), and a re-plan near the
        # end of a fall has one; compiled there, it took 23-45 s in flight. Every other kind of
        # NLP, hard or soft, 2 to 8 intervals, asks for these same functions (a probe, 0.28.0).
        for n, at_rest in itertools.product((1, 2), (True, False)):
            self.trial_solve(n, yaw_free=True, soft=True, at_rest=at_rest)
        _COMPILED.add(self.params)
        return time.perf_counter() - start

    def trial_solve(self, n: int, yaw_free: bool, soft: bool, at_rest: bool) -> None:
        """Solve the NLP of ``n`` intervals of this kind once (zero-momentum final rates, the
        default terminal set), from rest at the identity orientation with zero torques, whatever
        IPOPT makes of it: what makes CasADi compile the derivatives that kind of NLP asks for."""
        nlp = self.nlp(n, yaw_free, soft, at_rest, True, TerminalSet())
        x0 = np.zeros(NZ if at_rest else NX)
        x0[0] = 1.0
        nlp.opti.set_value(nlp.x0, x0)
        nlp.opti.set_value(nlp.dts, np.full(n, 0.02))
        nlp.opti.set_value(nlp.tgt, [0.0, 0.0, 1.0, 0.0])
        nlp.opti.set_value(nlp.hinge_tgt, [0.0, 0.0])
        nlp.opti.set_value(nlp.rho, 1.0)
        nlp.opti.set_initial(nlp.X, np.tile(x0, (n + 1, 1)).T)
        nlp.opti.set_initial(nlp.U, np.zeros((NU, n)))
        try:
            nlp.opti.solve_limited()
        except RuntimeError:  # whatever IPOPT makes of it: the functions are compiled by now
            pass
