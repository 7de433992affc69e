"""Initial guesses of the NLP: rest, a solved plan, torques rolled out, hinge loops.

A guess is ``(X, U)``: states at the nodes (the optimiser's state, 8 numbers at rest, else 11)
and normalised torques ``τ/τmax`` on the intervals. A torque sequence (a neighbour's, from the
library) is rolled out from the drop's own initial state through the analytic model rather than
copied, so the states fit the drop.
"""

from __future__ import annotations

import numpy as np

from twinbody_gym import posture
from twinbody_gym.dynamics import NU, TwinBodyDynamics
from twinbody_gym.ocp.problem import Solution
from twinbody_gym.posture import Array

Guess = tuple[Array, Array]


def rest(x0: Array, n: int) -> Guess:
    """Every node at the initial state, no torque."""
    return np.tile(x0, (n + 1, 1)), np.zeros((n, NU))


def from_solution(sol: Solution, at_rest: bool, tau_max: float) -> Guess:
    """A solved plan as a start (its states reduced to the optimiser's for a drop at rest)."""
    x = np.c_[sol.x[:, 0:6], sol.x[:, 9:11]] if at_rest else sol.x
    return x, sol.tau / tau_max


def hinge_bounds(dynamics: TwinBodyDynamics) -> tuple[Array, Array]:
    """Lower and upper bounds of ``[θR1, θR2]`` (rad)."""
    p = dynamics.params
    return np.array([p.theta_R1_range[0], p.theta_R2_range[0]]), np.array([p.theta_R1_range[1], p.theta_R2_range[1]])


def rollout(dynamics: TwinBodyDynamics, x0: Array, dts: Array, at_rest: bool, U: Array) -> Guess:
    """States of the model under the normalised torques ``U`` from ``x0`` (hinge angles held
    inside their ranges: a guess only needs to respect the bounds)."""
    U = np.clip(U, -1.0, 1.0)
    tau_max = dynamics.params.tau_max
    step = dynamics.step_zero_momentum if at_rest else dynamics.step
    lo, hi = hinge_bounds(dynamics)
    X = [x0]
    for u, h in zip(U, dts):
        x = np.asarray(step(X[-1], u * tau_max, h)).ravel()
        if not np.all(np.abs(x) < 1e6):  # spun up without bound: hold the last state
            x = X[-1].copy()
        x[0:4] /= np.linalg.norm(x[0:4])
        x[4:6] = np.clip(x[4:6], lo, hi)
        X.append(x)
    return np.array(X), U


def hinge_loops(dynamics: TwinBodyDynamics, x0: Array, dts: Array, at_rest: bool) -> list[Guess]:
    """Hinge paths that stay inside the hinge ranges: from the initial hinge angles to the middle
    of the ranges (θR1 = 90°: the R-body upright, clear of the ground), directly or round one or
    two loops of either sense; zero hinge rates at both ends. The torques are the model's
    inverse dynamics along the path (clipped to τmax), the states the path itself."""
    lo, hi = hinge_bounds(dynamics)
    margin = np.radians(5.0)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 - margin
    t = np.r_[0.0, np.cumsum(dts)]
    s = t / t[-1]
    shape = s**2 * (3 - 2 * s)  # smoothstep: zero rates at both ends
    theta0 = x0[4:6].copy()
    guesses = []
    for cycles, sense in ((0, 0.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)):
        phase = 2 * np.pi * cycles * shape
        loop = 0.6 * half * np.c_[np.sin(phase), sense * (1 - np.cos(phase)) / 2]
        path = theta0 + np.outer(shape, centre - theta0) + loop
        path = np.clip(path, lo + margin, hi - margin)
        path[0] = theta0
        guesses.append(_kinematic_guess(dynamics, x0, at_rest, path, t))
    return guesses


def _kinematic_guess(dynamics: TwinBodyDynamics, x0: Array, at_rest: bool, path: Array, t: Array) -> Guess:
    """States along a hinge path (orientation integrated at zero momentum) and the torques that
    the model needs to follow it (clipped)."""
    rates = np.gradient(path, t, axis=0)
    rates[0] = rates[-1] = 0.0
    accel = np.diff(rates, axis=0) / np.diff(t)[:, None]
    f = dynamics.f_zero_momentum
    quat = x0[0:4].copy()
    X, U = [], []
    for k in range(len(t)):
        z = np.r_[quat, path[k], rates[k]]
        X.append(z)
        if k == len(t) - 1:
            break
        # θ̈ = a0 + M̃⁻¹ τ (linear in τ): τ = M̃ (θ̈_path - a0).
        a0 = np.asarray(f(z, np.zeros(2))).ravel()[6:8]
        tau = np.asarray(dynamics.locked_inertia(path[k])) @ (accel[k] - a0)
        U.append(np.clip(tau / dynamics.params.tau_max, -1.0, 1.0))
        omega = np.asarray(dynamics.connection(path[k])) @ rates[k]
        quat = posture.matrix_to_quat(
            posture.quat_to_matrix(quat) @ posture.rotation_from_vector(omega * (t[k + 1] - t[k]))
        )
    X = np.array(X)
    if not at_rest:  # the full state: body rates from the connection (the guess needs no more)
        X = dynamics.expand(X)
    return X, np.array(U)
