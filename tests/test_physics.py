"""Physics invariants of the MuJoCo model in free fall (docs/paper-reading.md section 1)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from helpers import body_momenta, com_position

from twinbody_gym import posture
from twinbody_gym.cases import TABLE_I
from twinbody_gym.envs import TwinBodyEnv
from twinbody_gym.envs.ground import Ground
from twinbody_gym.model import ACTUATOR_NAMES, BODY_NAMES, HINGE_NAMES, build_model
from twinbody_gym.params import TwinBodyParams

G = TwinBodyParams().gravity


def fall(env: TwinBodyEnv, actions: np.ndarray, record=None) -> dict:
    """Step ``env`` with ``actions`` (cycled) until landing; call ``record(env)`` after each step."""
    k = 0
    while True:
        _, _, terminated, truncated, info = env.step(actions[k % len(actions)])
        k += 1
        if record is not None:
            record(env)
        if terminated or truncated:
            return info


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_angular_momentum_about_com_stays_zero_under_random_torques(seed):
    env = TwinBodyEnv()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(300, 2))
    totals, shares = [], []

    def record(e: TwinBodyEnv) -> None:
        H, H_L, H_R = body_momenta(e.model, e.data)
        totals.append(np.linalg.norm(H))
        shares.append(max(np.linalg.norm(H_L), np.linalg.norm(H_R)))

    fall(env, actions, record)
    # Each body's share is large (the test is not vacuous) while their sum stays near zero: at
    # round-off (1e-10 of the shares) in smooth flight, about 1e-8 after a hinge hits its limit
    # (RK4 integrating across the non-smooth limit force).
    assert max(shares) > 1e-5
    assert max(totals) < 1e-7 * max(shares)


def test_angular_momentum_is_conserved_when_released_spinning():
    env = TwinBodyEnv()
    env.reset(seed=0, options={"velocity": [1.0, -2.0, 0.5, 3.0, -1.0], "height": 1.5})
    H0, _, _ = body_momenta(env.model, env.data)
    assert np.linalg.norm(H0) > 1e-6
    drift = []
    fall(
        env,
        np.random.default_rng(0).uniform(-1, 1, (300, 2)),
        lambda e: drift.append(body_momenta(e.model, e.data)[0] - H0),
    )
    assert np.max(np.abs(drift)) < 1e-5 * np.linalg.norm(H0)


@pytest.mark.parametrize("seed", [0, 5])
def test_com_falls_as_h0_minus_half_g_t_squared(seed):
    env = TwinBodyEnv()
    env.reset(seed=seed)
    h0 = env.drop.height
    errors = []

    def record(e: TwinBodyEnv) -> None:
        c = com_position(e.model, e.data)
        errors.append(np.abs(c - [0.0, 0.0, h0 - 0.5 * G * e.data.time**2]).max())

    fall(env, np.random.default_rng(seed).uniform(-1, 1, (300, 2)), record)
    # Round-off in smooth flight; ~1e-7 m after the hinges slam their stops at full torque.
    assert max(errors) < 1e-6


def test_hinge_torques_leave_the_com_trajectory_unchanged():
    trajectories = []
    for actions in (np.zeros((1, 2)), np.random.default_rng(7).choice([-1.0, 1.0], size=(300, 2))):
        env = TwinBodyEnv(case=1)
        env.reset()
        path = []
        info = fall(env, actions, lambda e, path=path: path.append((e.data.time, *com_position(e.model, e.data))))
        trajectories.append((np.array(path), info))
    (zero, _), (driven, _) = trajectories
    n = min(len(zero), len(driven)) - 1  # the landing steps end at different instants
    np.testing.assert_allclose(driven[:n], zero[:n], atol=1e-6)
    assert np.ptp(zero[:n, 3]) > 1.0  # the CoM really fell


def test_landing_time_of_a_zero_torque_drop():
    env = TwinBodyEnv()
    q = np.radians([20.0, -35.0, 10.0, 60.0, 30.0])
    env.reset(options={"posture": q, "height": 1.2})
    mujoco.mj_forward(env.model, env.data)
    # Released at rest with no torque nothing turns: the lowest vertex falls with the CoM.
    drop_to_ground = float(Ground(env.model, env.data, env.params, 0.0).lowest_point()[0])
    expected = math.sqrt(2 * drop_to_ground / G)
    info = fall(env, np.zeros((1, 2)))
    assert info["landing_time"] == pytest.approx(expected, abs=1e-6)
    assert Ground(env.model, env.data, env.params, 0.0).lowest_point()[0] == pytest.approx(0.0, abs=1e-6)
    # MuJoCo's own collision detection agrees: one contact with the floor at landing, none just before.
    assert env.data.ncon >= 1
    assert {env.model.geom(int(env.data.contact[0].geom[k])).name for k in range(2)} & {"floor"}


def test_no_contact_before_the_landing_instant():
    env = TwinBodyEnv(case=2)
    env.reset()
    env.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    ncon = []

    def record(e: TwinBodyEnv) -> None:
        ncon.append(e.data.ncon)

    info = fall(env, np.array([[1.0, -1.0]]), record)
    assert info["landing_time"] > 0.4
    assert all(n == 0 for n in ncon[:-1]) and ncon[-1] > 0


def hinge_limit_active(env: TwinBodyEnv) -> bool:
    d = env.data
    return bool(np.any(d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT))


def test_landing_orientation_converges_when_the_step_is_halved():
    # Full-torque bang-bang on both motors, switching every 80 ms and 60 ms, over a 1.5 m fall; the
    # hinges swing through tens of degrees but stay off their stops (a stop is a soft constraint
    # whose onset RK4 integrates to first order only: see docs/report.md, "Known limits").
    actions = np.array(
        [[np.sign(np.cos(2 * np.pi * (k + 0.5) / 16)), np.sign(np.cos(2 * np.pi * (k + 0.5) / 12))] for k in range(300)]
    )
    q0 = np.radians([20.0, 30.0, 20.0, 90.0, 0.0])
    finals = []
    for timestep in (1e-3, 5e-4):
        env = TwinBodyEnv(timestep=timestep)
        env.reset(options={"posture": q0, "height": 1.5})
        limited = []
        info = fall(env, actions, lambda e, limited=limited: limited.append(hinge_limit_active(e)))
        assert not any(limited)
        finals.append((env.data.xmat[env.model.body("L").id].reshape(3, 3).copy(), info))
    (R_a, info_a), (R_b, info_b) = finals
    # The L-body turned a lot and still spins at landing, so integration or timing errors would show.
    assert math.degrees(posture.geodesic_angle(posture.euler123_to_matrix(q0[:3]), R_a)) > 30
    assert info_a["omega_L"] > 2.0 and info_a["max_rate"] > 5.0
    assert math.degrees(posture.geodesic_angle(R_a, R_b)) < 0.01
    assert info_a["landing_time"] == pytest.approx(info_b["landing_time"], abs=1e-5)


def test_model_structure_matches_the_paper():
    p = TwinBodyParams()
    m = build_model(p)
    d = mujoco.MjData(m)
    for name in BODY_NAMES + HINGE_NAMES + ACTUATOR_NAMES:
        assert name in {m.body(i).name for i in range(m.nbody)} | {m.joint(i).name for i in range(m.njnt)} | {
            m.actuator(i).name for i in range(m.nu)
        }
    assert m.nq == 9 and m.nv == 8 and m.nu == 2
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-p.tau_max, p.tau_max]] * 2)
    np.testing.assert_allclose(m.body_mass[1:], [p.mass, p.mass])
    np.testing.assert_allclose(m.body_inertia[1:], [p.inertia, p.inertia])
    assert np.all(m.dof_damping == 0) and m.opt.viscosity == 0 and m.opt.density == 0
    L, R = m.body("L").id, m.body("R").id
    for theta_R in ([0.7, -0.4], [np.pi, 0.0], [0.0, 0.0]):
        d.qpos[:] = [0, 0, 1, 1, 0, 0, 0, *theta_R]
        mujoco.mj_forward(m, d)
        # R_LR = Rx(θR1) Ry(θR2), Eq. (3).
        np.testing.assert_allclose(
            d.xmat[L].reshape(3, 3).T @ d.xmat[R].reshape(3, 3), posture.hinge_matrix(theta_R), atol=1e-12
        )
    d.qpos[7:9] = [np.pi, 0.0]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.xipos[R], d.xipos[L], atol=1e-12)  # closed: the CoMs coincide
    d.qpos[7:9] = [0.0, 0.0]
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.xipos[R] - d.xipos[L], [0, p.length, 0], atol=1e-12)  # open flat along +Y_L


def test_bodies_never_collide_with_each_other():
    m = build_model(TwinBodyParams())
    d = mujoco.MjData(m)
    d.qpos[:] = [0, 0, 1, 1, 0, 0, 0, np.pi, 0.0]  # closed: the two plates overlap completely
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    d.qpos[2] = 0.0  # and both still collide with the floor
    mujoco.mj_forward(m, d)
    assert {m.geom(int(c.geom[k])).name for c in d.contact[: d.ncon] for k in range(2)} >= {"L", "R", "floor"}


def test_default_joint_ranges_contain_the_paper_cases():
    p = TwinBodyParams()
    for row in TABLE_I.values():
        for q in (row["initial"], row["desired"]):
            assert p.theta_R1_range[0] <= q[3] <= p.theta_R1_range[1]
            assert p.theta_R2_range[0] <= q[4] <= p.theta_R2_range[1]
