"""The optimal-control expert as a policy: plan with the TPBVP, track with time-varying LQR.

At the first observation of a drop the expert reads the drop off the observation (release height,
L-body orientation, hinge angles, target), solves :class:`~twinbody_gym.optimal_control.LandingOCP`
and linearises the analytic model along the optimal trajectory at the environment's control rate.
Each step it applies ``u = u_ref(t) - K(t) δx``: the optimal torque plus a time-varying LQR
correction of the deviation ``δx`` (rotation vector of the L-body orientation error, hinge angles,
L-body rates, hinge rates), so the small differences between the analytic model and MuJoCo (the
last interval, the hold after the horizon) do not spoil the landing. It uses only the observation.

``predict`` has the shape of a stable-baselines3 policy's, so evaluation treats all policies alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.optimal_control import LandingOCP, Solution, Weights
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.posture import Array
from twinbody_gym.targets import FACE_NORMALS, Target, face_target


@dataclass
class Plan:
    """An optimal trajectory at the env's control rate, and its LQR gains."""

    solution: Solution
    x_ref: Array  # (n+1, 11) analytic-model states at each control step
    u_ref: Array  # (n, 2) normalised torques τ/τmax
    gains: Array  # (n, 2, 10)


class ExpertPolicy:
    """Optimal control (direct multiple shooting + IPOPT) with TVLQR tracking.

    Args:
        params: physical parameters; must be those of the env it acts in.
        control_period: the env's control period ``env.unwrapped.dt`` (s).
        weights: OCP torque weights (Table III).
        ocp: a ready :class:`LandingOCP` (its compiled NLPs are reused across drops).
    """

    def __init__(
        self,
        params: TwinBodyParams | None = None,
        control_period: float = 0.01,
        weights: Weights | None = None,
        ocp: LandingOCP | None = None,
    ) -> None:
        self.params = params or TwinBodyParams()
        self.control_period = control_period
        self.ocp = ocp or LandingOCP(self.params, weights, control_period=control_period)
        self.model = TwinBodyDynamics(self.params, rk4_substeps=2)
        self.plans: dict[int, Plan] = {}
        self._last_time: dict[int, float] = {}

    @classmethod
    def for_env(cls, env, **kwargs) -> ExpertPolicy:
        """An expert matched to ``env``'s parameters and control period."""
        base = env.unwrapped
        return cls(base.params, base.dt, **kwargs)

    # ------------------------------------------------------------------ the SB3-style interface
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Actions for one observation (32,) or a batch (n, 32); returns ``(actions, state)``."""
        obs = np.asarray(observation, dtype=float)
        batch = obs.reshape(-1, obs.shape[-1])
        starts = np.zeros(len(batch), dtype=bool) if episode_start is None else np.asarray(episode_start).reshape(-1)
        actions = np.array([self._act(i, o, bool(s)) for i, (o, s) in enumerate(zip(batch, starts))], dtype=np.float32)
        return (actions if obs.ndim > 1 else actions[0]), state

    def reset(self) -> None:
        """Forget all plans."""
        self.plans.clear()
        self._last_time.clear()

    # ------------------------------------------------------------------ internals
    def _act(self, index: int, obs: Array, episode_start: bool) -> Array:
        t = -obs[20] / self.params.gravity  # released at rest: v_z = -g t
        new_drop = episode_start or index not in self.plans or t < self._last_time.get(index, -1.0) - 1e-9
        self._last_time[index] = t
        if new_drop:
            self.plans[index] = self._plan(obs, t)
        plan = self.plans[index]
        k = round((t - plan.solution.t[0]) / self.control_period)
        if k >= len(plan.u_ref):
            return np.zeros(2)  # after the horizon all rates are ~0: hold still until touchdown
        dx = self._error(plan.x_ref[max(k, 0)], obs)
        return np.clip(plan.u_ref[k] - plan.gains[k] @ dx, -1.0, 1.0)

    @staticmethod
    def _error(x_ref: Array, obs: Array) -> Array:
        R_ref = posture.quat_to_matrix(x_ref[0:4])
        R = obs[0:9].reshape(3, 3)
        return np.r_[
            posture.rotation_vector(R_ref.T @ R),
            obs[15:17] - x_ref[4:6],
            obs[9:12] - x_ref[6:9],
            obs[17:19] - x_ref[9:11],
        ]

    def _drop_from_obs(self, obs: Array, t: float) -> Drop:
        """The drop as the device sees it now; a plan made mid-fall uses the equivalent release height."""
        R_L = obs[0:9].reshape(3, 3)
        theta_L = posture.matrix_to_euler123(R_L)
        q = np.r_[theta_L, obs[15:17]]
        at_rest = not (np.any(obs[9:12]) or np.any(obs[17:19]))
        # (Euler rates only when moving: they are undefined at θL2 = ±90°, rest is not.)
        q_dot = np.zeros(5) if at_rest else np.r_[posture.body_rates_to_euler_rates(theta_L, obs[9:12]), obs[17:19]]
        # Mid-fall: the release height that leaves as much time before contact as remains now.
        height = obs[19] if t < 1e-9 else self._equivalent_height(obs)
        return Drop(height=float(height), posture=q, velocity=q_dot, target=self._target_from_obs(obs))

    def _equivalent_height(self, obs: Array) -> float:
        g, z, vz, reach = self.params.gravity, obs[19], obs[20], self.params.reach
        remaining = (vz + math.sqrt(max(vz * vz + 2 * g * (z - reach), 0.0))) / g
        return reach + 0.5 * g * remaining**2

    @staticmethod
    def _target_from_obs(obs: Array) -> Target:
        R_t = obs[22:31].reshape(3, 3)
        if obs[31] < 0.5:
            return Target(name="orientation", R=R_t)
        n = R_t.T @ np.array([0.0, 0.0, -1.0])  # the body-frame normal that the target puts down
        face = min(FACE_NORMALS, key=lambda f: np.linalg.norm(np.asarray(FACE_NORMALS[f]) - n))
        return face_target(face)

    def _plan(self, obs: Array, t: float) -> Plan:
        drop = self._drop_from_obs(obs, t)
        solution = self.ocp.solve(drop)
        solution.t = solution.t + t
        # The optimal torques at the env's rate (each shooting interval spans whole control periods).
        h = self.control_period
        steps_per_interval = max(1, round(self.ocp.dt / h))
        u_ref = np.repeat(solution.tau / self.params.tau_max, steps_per_interval, axis=0)
        n = max(1, math.ceil((solution.t[-1] - t) / h - 1e-9))
        u_ref = u_ref[:n]
        x0 = self.model.state_from_posture(drop.posture, drop.velocity)
        x_ref = self.model.simulate(x0, u_ref * self.params.tau_max, h)
        return Plan(solution, x_ref, u_ref, self._lqr_gains(x_ref, u_ref))

    def _lqr_gains(self, x_ref: Array, u_ref: Array) -> Array:
        """Backward Riccati recursion of the error dynamics linearised along the reference."""
        n, h = len(u_ref), self.control_period
        A, B = zip(*(self._linearise(x_ref[k], u_ref[k], h) for k in range(n)))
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

    def _linearise(self, x: Array, u: Array, h: float) -> tuple[Array, Array]:
        """Finite-difference Jacobians of one control period in the error coordinates."""
        tau_max = self.params.tau_max
        step = self.model.step

        def advance(dx: Array, du: Array) -> Array:
            xp = x.copy()
            xp[0:4] = posture.matrix_to_quat(posture.quat_to_matrix(x[0:4]) @ posture.rotation_from_vector(dx[0:3]))
            xp[4:6] += dx[3:5]
            xp[6:11] += dx[5:10]
            return np.asarray(step(xp, (u + du) * tau_max, h)).ravel()

        nominal = advance(np.zeros(10), np.zeros(2))
        R_nom = posture.quat_to_matrix(nominal[0:4])

        def error(xn: Array) -> Array:
            return np.r_[posture.rotation_vector(R_nom.T @ posture.quat_to_matrix(xn[0:4])), xn[4:11] - nominal[4:11]]

        eps = 1e-6
        A = np.column_stack(
            [
                (error(advance(e * eps, np.zeros(2))) - error(advance(-e * eps, np.zeros(2)))) / (2 * eps)
                for e in np.eye(10)
            ]
        )
        B = np.column_stack(
            [
                (error(advance(np.zeros(10), e * eps)) - error(advance(np.zeros(10), -e * eps))) / (2 * eps)
                for e in np.eye(2)
            ]
        )
        return A, B
