"""The analytic model (CasADi) against the MuJoCo environment: one physics, two implementations."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from twinbody_gym import posture
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.envs import TwinBodyEnv
from twinbody_gym.observation import Obs
from twinbody_gym.params import TwinBodyParams


def mujoco_fall(env: TwinBodyEnv, actions: np.ndarray):
    """Torques (N·m) and durations of each env step until landing, the final obs, and whether a hinge
    limit was ever active (the analytic model has no limit forces)."""
    taus, dts, limited = [], [], False
    t_prev = 0.0
    for a in actions:
        obs, _, terminated, _, _ = env.step(a)
        taus.append(np.clip(a, -1, 1) * env.params.tau_max)
        dts.append(env.data.time - t_prev)
        t_prev = env.data.time
        limited |= bool(np.any(env.data.efc_type[: env.data.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT))
        if terminated:
            return np.array(taus), np.array(dts), obs, limited
    raise AssertionError("no landing")


# Drops and torque sequences that keep both hinges inside their ranges for the whole fall.
CASES = [(4, 0.1), (7, 0.4), (18, 0.4), (37, 0.1), (44, 0.4)]


@pytest.mark.parametrize(("seed", "scale"), CASES)
def test_analytic_model_agrees_with_mujoco_over_a_full_fall(seed, scale):
    env = TwinBodyEnv()
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-scale, scale, size=(300, 2))
    taus, dts, obs, limited = mujoco_fall(env, actions)
    assert not limited, "pick a drop that stays off the hinge limits"
    dyn = TwinBodyDynamics(env.params, rk4_substeps=10)
    xs = dyn.simulate(dyn.state_from_posture(env.drop.posture), taus, dts)
    R_mj = obs[Obs.R_L].reshape(3, 3)
    # The L-body really turned, so agreement is not trivial.
    assert math.degrees(posture.geodesic_angle(posture.euler123_to_matrix(env.drop.posture[:3]), R_mj)) > 20
    assert math.degrees(posture.geodesic_angle(dyn.orientation(xs[-1]), R_mj)) < 0.1
    np.testing.assert_allclose(np.degrees(xs[-1][4:6]), np.degrees(obs[Obs.theta_R]), atol=0.1)
    np.testing.assert_allclose(xs[-1][6:9], obs[Obs.omega_L], atol=1e-3)  # ω_L (rad/s)
    # Both conserve zero angular momentum.
    H = np.array([np.asarray(dyn.angular_momentum(x)).ravel() for x in xs])
    spin = np.abs(np.asarray(dyn.mass_matrix(xs[-1][4:6]))[0:3, 0:3] @ xs[-1][6:9]).max()
    assert np.abs(H).max() < 1e-7 * max(spin, 1e-6)


def test_joint_damping_acts_the_same_in_both_models():
    env = TwinBodyEnv(joint_damping=2e-5)  # N·m·s/rad
    env.reset(seed=4)
    taus, dts, obs, limited = mujoco_fall(env, np.random.default_rng(4).uniform(-0.1, 0.1, size=(300, 2)))
    assert not limited
    damped = TwinBodyDynamics(env.params, rk4_substeps=10)
    undamped = TwinBodyDynamics(env.params.replace(joint_damping=0.0), rk4_substeps=10)
    x0 = damped.state_from_posture(env.drop.posture)
    x_damped, x_free = (m.simulate(x0, taus, dts)[-1] for m in (damped, undamped))
    # Damping changes the outcome visibly, and both models agree on the change.
    assert np.degrees(np.abs(x_damped[4:6] - x_free[4:6])).max() > 1.0
    np.testing.assert_allclose(np.degrees(x_damped[4:6]), np.degrees(obs[Obs.theta_R]), atol=0.1)
    assert math.degrees(posture.geodesic_angle(damped.orientation(x_damped), obs[Obs.R_L].reshape(3, 3))) < 0.1


def test_mass_matrix_is_symmetric_positive_definite_and_matches_the_plates():
    p = TwinBodyParams()
    dyn = TwinBodyDynamics(p)
    for theta in ([0.0, 0.0], [math.pi, 0.0], [1.0, -0.7]):
        M = np.asarray(dyn.mass_matrix(theta))
        np.testing.assert_allclose(M, M.T, atol=1e-18)
        assert np.all(np.linalg.eigvalsh(M) > 0)
    # Open flat, spinning as one rigid body about Z: I_zz of both plates + 2 m (l/2)².
    M = np.asarray(dyn.mass_matrix([0.0, 0.0]))
    assert M[2, 2] == pytest.approx(2 * p.inertia[2] + 2 * p.mass * p.com_offset**2)
    # Closed (CoMs coincide): about any axis just the two plates' own inertia.
    M = np.asarray(dyn.mass_matrix([math.pi, 0.0]))
    np.testing.assert_allclose(np.diag(M)[0:3], 2 * np.array(p.inertia), rtol=1e-12)


def test_zero_torque_from_rest_stays_at_rest():
    dyn = TwinBodyDynamics()
    x0 = dyn.state_from_posture(np.radians([10, 20, 30, 40, 50]))
    xs = dyn.simulate(x0, np.zeros((50, 2)), 0.01)
    np.testing.assert_allclose(xs[-1], x0, atol=1e-15)


def test_step_jacobians_agree_with_finite_differences() -> None:
    """The exact (automatic-differentiation) linearisation the expert's LQR uses, against central
    differences of the RK4 step in the same error coordinates."""
    dyn = TwinBodyDynamics()
    rng = np.random.default_rng(4)
    x = np.r_[posture.matrix_to_quat(posture.euler123_to_matrix(rng.uniform(-1, 1, 3))), 0.5, -0.8, rng.normal(0, 2, 5)]
    tau, h, eps = rng.uniform(-1, 1, 2) * dyn.params.tau_max, 0.01, 1e-6
    A, B = (np.asarray(m) for m in dyn.step_jacobians(x, tau, h))

    def error(dx: np.ndarray, du: np.ndarray) -> np.ndarray:
        xp = x.copy()
        xp[0:4] = posture.matrix_to_quat(posture.quat_to_matrix(x[0:4]) @ posture.rotation_from_vector(dx[0:3]))
        xp[4:] += dx[3:]
        xn, x0 = (np.asarray(dyn.step(s, tau + d, h)).ravel() for s, d in ((xp, du), (x, np.zeros(2))))
        R0, Rn = posture.quat_to_matrix(x0[0:4]), posture.quat_to_matrix(xn[0:4])
        return np.r_[posture.rotation_vector(R0.T @ Rn), xn[4:] - x0[4:]]

    z10, z2 = np.zeros(10), np.zeros(2)
    A_fd = np.column_stack([(error(e * eps, z2) - error(-e * eps, z2)) / (2 * eps) for e in np.eye(10)])
    B_fd = np.column_stack(
        [(error(z10, e * eps * 1e-3) - error(z10, -e * eps * 1e-3)) / (2e-3 * eps) for e in np.eye(2)]
    )
    np.testing.assert_allclose(A, A_fd, atol=1e-7)
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-7 * np.abs(B_fd).max())
    assert np.abs(A - np.eye(10)).max() > 1e-3 and np.abs(B).max() > 0  # not a trivial map


def test_a_compiled_model_flies_the_same_numbers_and_is_compiled_once_per_substeps() -> None:
    """``jit``: the rollout from compiled code is the interpreted one to the last bit, and models of
    other RK4 substeps do not share a compiled step (they would integrate differently)."""
    x0 = TwinBodyDynamics().state_from_posture([0.3, 0.5, 0.4, 0.7, -1.4], [0.5, -0.3, 0.2, 1.0, -2.0])
    taus = np.random.default_rng(0).uniform(-0.05, 0.05, (30, 2))
    flights = {}
    for substeps in (1, 2):
        plain, compiled = TwinBodyDynamics(rk4_substeps=substeps), TwinBodyDynamics(rk4_substeps=substeps, jit=True)
        assert plain.numeric(plain.step) is plain.step
        assert compiled.numeric(compiled.step) is TwinBodyDynamics(rk4_substeps=substeps, jit=True).numeric(
            compiled.step
        )
        flights[substeps] = compiled.simulate(x0, taus, 0.01)
        np.testing.assert_array_equal(flights[substeps], plain.simulate(x0, taus, 0.01))
    assert np.abs(flights[1] - flights[2]).max() > 1e-9
