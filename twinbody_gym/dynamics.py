"""An analytic model of the twin-body system, independent of MuJoCo (CasADi expressions).

The paper writes the Lagrange-Euler equations in the five Euler angles ``q`` (Eq. 9-12,
``M(q) q̈ + C(q, q̇) + D q̇ = T``). We use the equivalent *free-floating* (reduced) form, which has
no Euler singularity: the L-body orientation is a unit quaternion ``quat_L`` and its rate the body
angular velocity ``ω_L`` (Eq. 7 maps Euler rates to it). With ``ν = [ω_L, θ̇R1, θ̇R2]`` the
kinetic energy about the combined centre of mass (Eq. 9 without the CoM's own motion) is

    T(θR, ν) = ½ ω_Lᵀ I ω_L + ½ ω_Rᵀ I ω_R + ½ μ |ω_L × ρ + (∂ρ/∂θR) θ̇R|² = ½ νᵀ M(θR) ν,

``μ = m/2`` the reduced mass of the two bodies, ``ρ(θR) = r_R - r_L`` in the L frame and
``ω_R = R_LRᵀ ω_L + Ry(θR2)ᵀ [θ̇R1, 0, 0] + [0, θ̇R2, 0]`` (Eq. 8). Gravity moves only the CoM
(``h0 - g t²/2``) and exerts no torque about it, so it drops out (Eq. 10 is constant in ``q``).
The equations of motion (Lagrange-Poincaré, i.e. Eq. 11 in these coordinates) are

    d/dt ∂T/∂ω_L = ∂T/∂ω_L × ω_L                    (angular momentum conserved in the world)
    d/dt ∂T/∂θ̇R - ∂T/∂θR = τ - D θ̇R                 (τ = [τx, τy], Eq. 12)
    quat_L' = ½ quat_L ⊗ [0, ω_L]

State ``x = [quat_L (4), θR (2), ω_L (3), θ̇R (2)]`` (11 numbers). Everything is built from the same
:class:`~twinbody_gym.params.TwinBodyParams` as the MJCF.
"""

from __future__ import annotations

import tempfile
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from twinbody_gym import posture
from twinbody_gym.params import TwinBodyParams, half_sizes, plate_vertices
from twinbody_gym.posture import Array

NX = 11  # state size
NZ = 8  # reduced state size at zero angular momentum: [quat_L, θR, θ̇R]
NU = 2  # input size

#: Functions compiled to machine code, by parameters, RK4 substeps and name: once per process.
_JITTED: dict[tuple[TwinBodyParams, int, str], ca.Function] = {}


def rx(a: ca.SX) -> ca.SX:
    """Rotation about X as a CasADi expression."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def ry(a: ca.SX) -> ca.SX:
    """Rotation about Y as a CasADi expression."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def quat_multiply(p: ca.SX, q: ca.SX) -> ca.SX:
    """Hamilton product ``p ⊗ q`` of quaternions ``[w, x, y, z]``."""
    pw, pv = p[0], p[1:4]
    qw, qv = q[0], q[1:4]
    return ca.vertcat(pw * qw - ca.dot(pv, qv), pw * qv + qw * pv + ca.cross(pv, qv))


def quat_to_matrix_sx(q: ca.SX) -> ca.SX:
    """Rotation matrix of a (not necessarily unit) quaternion, as a CasADi expression."""
    q = q / ca.norm_2(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


class TwinBodyDynamics:
    """The analytic model: ``ẋ = f(x, τ)`` and an RK4 integrator, as CasADi functions.

    Example::

        dyn = TwinBodyDynamics(TwinBodyParams())
        x0 = dyn.state_from_posture(q0)            # q0 in the paper's angles (rad)
        x1 = dyn.simulate(x0, taus, dt=0.01)       # piecewise-constant torques (N·m)
    """

    def __init__(self, params: TwinBodyParams | None = None, rk4_substeps: int = 2, jit: bool = False) -> None:
        self.params = params or TwinBodyParams()
        if rk4_substeps < 1:
            raise ValueError(f"rk4_substeps must be >= 1, got {rk4_substeps!r}")
        self.rk4_substeps = rk4_substeps
        #: Numbers from compiled code (:meth:`numeric`): :meth:`simulate`, and what asks ``numeric``.
        self.jit = jit

    def compiled(self, f: ca.Function) -> ca.Function:
        """``f``, one of this model's functions, compiled to machine code with the system's C
        compiler (``-O1``; its derivatives too, when asked for), once per process for these
        parameters and RK4 substeps. The same numbers in a fraction of the time per call; CasADi
        compiles at the first call."""
        key = (self.params, self.rk4_substeps, f.name())
        if key not in _JITTED:
            syms = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
            jit_options = {"flags": ["-O1"], "verbose": False, "directory": tempfile.gettempdir()}
            options = {"jit": True, "compiler": "shell", "jit_options": jit_options}
            _JITTED[key] = ca.Function(f"{f.name()}_jit", syms, f.call(syms), f.name_in(), f.name_out(), options)
        return _JITTED[key]

    def numeric(self, f: ca.Function) -> ca.Function:
        """``f`` to evaluate on numbers: :meth:`compiled` with ``jit``, else ``f`` itself."""
        return self.compiled(f) if self.jit else f

    # ------------------------------------------------------------------ the model
    @cached_property
    def _symbols(self) -> dict[str, ca.SX]:
        p = self.params
        theta = ca.SX.sym("theta_R", 2)
        nu = ca.SX.sym("nu", 5)
        omega_L, theta_dot = nu[0:3], nu[3:5]
        I = ca.diag(ca.DM(p.inertia))
        R_LR = rx(theta[0]) @ ry(theta[1])
        c = ca.DM([0.0, p.com_offset, 0.0])
        rho = c + R_LR @ c  # from L's CoM to R's CoM, in the L frame (joint at (0, l/2, 0))
        rho_dot = ca.jtimes(rho, theta, theta_dot)
        omega_R = R_LR.T @ omega_L + ry(theta[1]).T @ ca.vertcat(theta_dot[0], 0, 0) + ca.vertcat(0, theta_dot[1], 0)
        mu = p.mass / 2.0
        v_rel = ca.cross(omega_L, rho) + rho_dot
        T = 0.5 * ca.dot(omega_L, I @ omega_L) + 0.5 * ca.dot(omega_R, I @ omega_R) + 0.5 * mu * ca.dot(v_rel, v_rel)
        M = ca.hessian(T, nu)[0]
        return {"theta": theta, "nu": nu, "T": T, "M": M, "omega_R": omega_R}

    @cached_property
    def omega_R(self) -> ca.Function:
        """``ω_R`` (R-body angular velocity in R's frame, Eq. 8) from ``θR``, ``ω_L`` and ``θ̇R``."""
        s = self._symbols
        return ca.Function("omega_R", [s["theta"], s["nu"]], [s["omega_R"]], ["theta_R", "nu"], ["omega_R"])

    @cached_property
    def clearance(self) -> ca.Function:
        """Heights (m) of the R-body's 8 vertices above the L-body's lowest point, in the world frame.

        ``clearance(quat_L, θR, eps)``: positive everywhere means the L-body touches the ground first
        (the device falls without turning in its last instant). The L-body's lowest point is its
        centre minus ``Σ_k |R_L[2, k]| h_k`` (h the half sizes); ``|a|`` is taken as
        ``sqrt(a² + eps²) - eps``, smooth for an optimiser and never more than ``|a|`` (so the
        clearance is never overstated); ``eps = 0`` gives the exact value.
        """
        p = self.params
        quat, theta, eps = ca.SX.sym("quat", 4), ca.SX.sym("theta_R", 2), ca.SX.sym("eps")
        R_L = quat_to_matrix_sx(quat)
        R_LR = rx(theta[0]) @ ry(theta[1])
        c = ca.DM([0.0, p.com_offset, 0.0])
        rho = c + R_LR @ c  # L's CoM to R's CoM, L frame
        vertices = rho + R_LR @ ca.DM(plate_vertices(p).T)  # (3, 8): R's vertices from L's CoM, L frame
        up = R_L[2, :]  # world height of an L-frame vector
        depth = ca.dot(ca.sqrt(up.T**2 + eps**2) - eps, ca.DM(half_sizes(p)))  # L's lowest point below its CoM
        heights = (up @ vertices).T + depth
        return ca.Function("clearance", [quat, theta, eps], [heights], ["quat_L", "theta_R", "eps"], ["clearance"])

    @cached_property
    def mass_matrix(self) -> ca.Function:
        """``M(θR)`` (5×5, kg·m²): the kinetic energy is ``½ νᵀ M ν``."""
        s = self._symbols
        return ca.Function("M", [s["theta"]], [ca.substitute(s["M"], s["nu"], ca.DM.zeros(5))], ["theta_R"], ["M"])

    @cached_property
    def f(self) -> ca.Function:
        """``ẋ = f(x, τ)``, τ in N·m (not clipped)."""
        s = self._symbols
        theta, nu, T, M = s["theta"], s["nu"], s["T"], s["M"]  # M depends on θR only
        quat = ca.SX.sym("quat", 4)
        tau = ca.SX.sym("tau", NU)
        omega, theta_dot = nu[0:3], nu[3:5]
        p_body = M[0:3, :] @ nu  # angular momentum about the CoM, in the L frame
        Mdot_nu = ca.jtimes(M @ nu, theta, theta_dot)  # Σ_k ∂M/∂θ_k θ̇_k ν (ν held fixed)
        rhs = ca.vertcat(ca.cross(p_body, omega), ca.gradient(T, theta) + tau - self.params.joint_damping * theta_dot)
        nu_dot = ca.solve(M, rhs - Mdot_nu)
        quat_dot = 0.5 * quat_multiply(quat, ca.vertcat(0, omega))
        x = ca.vertcat(quat, theta, nu)
        return ca.Function("f", [x, tau], [ca.vertcat(quat_dot, theta_dot, nu_dot)], ["x", "tau"], ["x_dot"])

    @cached_property
    def f_zero_momentum(self) -> ca.Function:
        """``ż = f0(z, τ)`` on the reduced state ``z = [quat_L, θR, θ̇R]`` (8) of a drop at rest.

        With zero angular momentum (released at rest, Sec. IV) the momentum equation integrates to
        ``∂T/∂ω_L = 0``, i.e. ``ω_L = A(θR) θ̇R`` with ``A = -M_ωω⁻¹ M_ωθ`` (the "falling cat"
        connection), and the hinges obey the Lagrange equations of the locked-momentum energy
        ``½ θ̇Rᵀ M̃(θR) θ̇R``, ``M̃ = M_θθ + M_θω A``. Same physics, 8 states instead of 11; the
        optimiser converges on it in far fewer iterations.
        """
        s = self._symbols
        theta, M = s["theta"], s["M"]
        quat = ca.SX.sym("quat", 4)
        theta_dot = ca.SX.sym("theta_dot", 2)
        tau = ca.SX.sym("tau", NU)
        A = self._connection(M)
        M_red = self._locked_inertia(M)
        L_red = 0.5 * ca.dot(theta_dot, M_red @ theta_dot)
        rhs = (
            tau
            - self.params.joint_damping * theta_dot
            - ca.jtimes(M_red @ theta_dot, theta, theta_dot)
            + ca.gradient(L_red, theta)
        )
        quat_dot = 0.5 * quat_multiply(quat, ca.vertcat(0, A @ theta_dot))
        z = ca.vertcat(quat, theta, theta_dot)
        return ca.Function(
            "f0", [z, tau], [ca.vertcat(quat_dot, theta_dot, ca.solve(M_red, rhs))], ["z", "tau"], ["z_dot"]
        )

    @staticmethod
    def _connection(M: ca.SX) -> ca.SX:
        return -ca.solve(M[0:3, 0:3], M[0:3, 3:5])

    @classmethod
    def _locked_inertia(cls, M: ca.SX) -> ca.SX:
        return M[3:5, 3:5] + M[3:5, 0:3] @ cls._connection(M)

    @cached_property
    def locked_inertia(self) -> ca.Function:
        """``M̃(θR)`` (2×2, kg·m²): the hinges' inertia at zero angular momentum, ``θ̈R = M̃⁻¹ τ + …``."""
        s = self._symbols
        return ca.Function("M_locked", [s["theta"]], [self._locked_inertia(s["M"])], ["theta_R"], ["M_locked"])

    @cached_property
    def connection(self) -> ca.Function:
        """``A(θR)`` (3×2): ``ω_L = A θ̇R`` at zero angular momentum."""
        s = self._symbols
        return ca.Function("A", [s["theta"]], [self._connection(s["M"])], ["theta_R"], ["A"])

    @cached_property
    def step(self) -> ca.Function:
        """``x(t + dt)`` from ``x(t)`` under constant ``τ``: ``rk4_substeps`` RK4 steps of :attr:`f`."""
        return self._rk4(self.f, NX, "step")

    @cached_property
    def step_zero_momentum(self) -> ca.Function:
        """The RK4 step of :attr:`f_zero_momentum`."""
        return self._rk4(self.f_zero_momentum, NZ, "step0")

    @cached_property
    def step_jacobians(self) -> ca.Function:
        """``(A, B)`` of :attr:`step` in error coordinates, exact (CasADi's automatic differentiation).

        The error of a state from a reference is ``δx = [δθ_L, δθR, δω_L, δθ̇R]`` (10): the rotation
        vector of ``R_ref^T R`` (L frame, rad), then the hinge angles, the L-body rates and the hinge
        rates minus the reference's. Linearised about ``(x, τ)``: ``δx' = A δx + B δτ`` over one
        step of ``dt`` (``B`` per N·m). The expert's time-varying LQR uses it along its plans.
        """
        x, tau, dt = ca.SX.sym("x", NX), ca.SX.sym("tau", NU), ca.SX.sym("dt")
        dx, du = ca.SX.sym("dx", NX - 1), ca.SX.sym("du", NU)
        # A small rotation vector v as the quaternion [1, v/2]: first-order exact, which is all a
        # Jacobian at v = 0 sees.
        q = quat_multiply(x[0:4], ca.vertcat(1, dx[0:3] / 2))
        x_next = self.step(ca.vertcat(q, x[4:NX] + dx[3:]), tau + du, dt)
        nominal = self.step(x, tau, dt)
        q_nom, q_next = nominal[0:4] / ca.norm_2(nominal[0:4]), x_next[0:4] / ca.norm_2(x_next[0:4])
        q_err = quat_multiply(ca.vertcat(q_nom[0], -q_nom[1:4]), q_next)
        error = ca.vertcat(2 * q_err[1:4], x_next[4:NX] - nominal[4:NX])  # log map near the identity
        at_reference = (ca.vertcat(dx, du), ca.DM.zeros(NX - 1 + NU))
        A, B = (ca.substitute(ca.jacobian(error, v), *at_reference) for v in (dx, du))
        return ca.Function("step_jacobians", [x, tau, dt], [A, B], ["x", "tau", "dt"], ["A", "B"])

    def _rk4(self, f: ca.Function, n: int, name: str) -> ca.Function:
        x = ca.SX.sym("x", n)
        tau = ca.SX.sym("tau", NU)
        dt = ca.SX.sym("dt")
        h = dt / self.rk4_substeps
        xk = x
        for _ in range(self.rk4_substeps):
            k1 = f(xk, tau)
            k2 = f(xk + h / 2 * k1, tau)
            k3 = f(xk + h / 2 * k2, tau)
            k4 = f(xk + h * k3, tau)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(name, [x, tau, dt], [xk], ["x", "tau", "dt"], ["x_next"])

    @cached_property
    def angular_momentum(self) -> ca.Function:
        """Angular momentum about the combined CoM in the world frame (kg·m²/s), from ``x``."""
        x = ca.SX.sym("x", NX)
        M = self.mass_matrix(x[4:6])
        p_body = M[0:3, :] @ x[6:11]
        return ca.Function("H", [x], [quat_to_matrix_sx(x[0:4]) @ p_body], ["x"], ["H"])

    # ------------------------------------------------------------------ numeric helpers
    def state_from_posture(self, q: ArrayLike, q_dot: ArrayLike | None = None) -> Array:
        """``x`` from the paper's ``q`` (rad) and ``q̇`` (rad/s) (Eq. 7 for ω_L)."""
        q = np.asarray(q, dtype=float)
        q_dot = np.zeros(5) if q_dot is None else np.asarray(q_dot, dtype=float)
        quat = posture.matrix_to_quat(posture.euler123_to_matrix(q[:3]))
        omega = posture.euler_rates_to_body_rates(q[:3], q_dot[:3])
        return np.r_[quat, q[3:5], omega, q_dot[3:5]]

    def simulate(self, x0: ArrayLike, taus: ArrayLike, dt: float | ArrayLike) -> Array:
        """States after each of the piecewise-constant torques ``taus`` (n×2, N·m); shape (n+1, 11).

        ``dt`` is one period for all, or one per torque (the last may be shorter, as at landing).
        """
        taus = np.atleast_2d(np.asarray(taus, dtype=float))
        dts = np.broadcast_to(np.asarray(dt, dtype=float), (len(taus),))
        xs = [np.asarray(x0, dtype=float)]
        step = self.numeric(self.step)
        for tau, h in zip(taus, dts):
            x = np.asarray(step(xs[-1], tau, h)).ravel()
            x[0:4] /= np.linalg.norm(x[0:4])  # keep the quaternion on the unit sphere
            xs.append(x)
        return np.array(xs)

    def expand(self, z: ArrayLike) -> Array:
        """Full states ``x`` (…, 11) from reduced zero-momentum states ``z`` (…, 8)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        omega = [np.asarray(self.connection(zi[4:6])) @ zi[6:8] for zi in z]
        return np.c_[z[:, 0:6], np.array(omega).reshape(-1, 3), z[:, 6:8]]

    @staticmethod
    def orientation(x: ArrayLike) -> Array:
        """``R_L`` (world-from-body) of a state."""
        return posture.quat_to_matrix(np.asarray(x, dtype=float)[0:4])
