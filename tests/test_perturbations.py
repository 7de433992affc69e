"""The perturbations of ``TwinBody-Robust-v0`` (and ``TwinBody-v0``'s arguments): each does what it says."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from helpers import body_momenta, com_position

from twinbody_gym import posture
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID, ROBUST_ENV_ID
from twinbody_gym.library import DEFAULT_LIBRARY, LibraryError, PlanLibrary
from twinbody_gym.observation import Goal, Obs
from twinbody_gym.perturbations import GROUPS, ROBUST, Perturbations, lagged_energy


def _true_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = env.unwrapped.data
    body_L = env.unwrapped.model.body("L").id
    return d.xmat[body_L].reshape(3, 3).copy(), d.qvel[3:6].copy(), d.qpos[7:9].copy()


def test_the_applied_torque_follows_a_step_command_with_the_time_constant() -> None:
    T = 0.02
    env = gym.make(ENV_ID, motor_time_constant=T)
    env.reset(seed=0, options={"height": 1.8})
    tau_max, d = env.unwrapped.params.tau_max, env.unwrapped.data
    energy = 0.0
    for k in range(1, 6):
        _, _, _, _, info = env.step(np.array([1.0, -0.5]))
        t = k * env.unwrapped.dt
        expected = np.array([1.0, -0.5]) * tau_max * -math.expm1(-t / T)
        np.testing.assert_allclose(d.act, expected, rtol=1e-6)
        np.testing.assert_allclose(d.actuator_force, d.act, rtol=1e-3)  # the torque applied is the state
        energy += info["torque_energy"]
    # The energy is that of the lagging torque: ∫ τ² dt of τ = τc (1 - e^(-t/T)), far below τc² t.
    expected = lagged_energy(np.zeros(2), np.array([1.0, -0.5]) * tau_max, T, 5 * env.unwrapped.dt).sum()
    assert energy == pytest.approx(expected, rel=1e-9) and energy < 0.5 * tau_max**2 * 1.25 * 0.05
    # Without the lag the torque is the command at once.
    plain = gym.make(ENV_ID)
    plain.reset(seed=0, options={"height": 1.8})
    plain.step(np.array([1.0, -0.5]))
    np.testing.assert_allclose(plain.unwrapped.data.actuator_force, np.array([1.0, -0.5]) * tau_max)


def test_imu_noise_and_bias_have_their_statistics_and_encoders_their_resolution() -> None:
    noise, bias, resolution = 0.05, 0.03, 0.01
    env = gym.make(ENV_ID, imu_rate_noise=noise, imu_rate_bias=bias, imu_orientation_noise=0.01,
                   encoder_resolution=resolution)  # fmt: skip
    means, errors, angles = [], [], []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        episode = []
        for _ in range(10):
            obs, *_ = env.step(np.array([0.3, -0.3]))
            R, omega, theta = _true_state(env)
            episode.append(obs[Obs.omega_L] - omega)
            angles.append(posture.rotation_vector(R.T @ obs[Obs.R_L].reshape(3, 3)))
            q = obs[Obs.theta_R] / resolution
            np.testing.assert_allclose(q, np.round(q), atol=1e-9)  # multiples of the resolution
            assert np.all(np.abs(obs[Obs.theta_R] - theta) <= resolution / 2 + 1e-12)
        episode = np.array(episode)
        means.append(episode.mean(axis=0))
        errors.append(episode - episode.mean(axis=0))
    assert np.std(np.concatenate(errors)) == pytest.approx(noise * math.sqrt(9 / 10), rel=0.1)  # within an episode
    assert np.std(means) == pytest.approx(math.sqrt(bias**2 + noise**2 / 10), rel=0.25)  # the bias, per episode
    assert np.std(angles) == pytest.approx(0.01, rel=0.1) and abs(np.mean(angles)) < 0.003
    # The true state is what the landing is judged on: the info's error is the true one.
    while True:
        obs, _, terminated, _, info = env.step(np.zeros(2))
        if terminated:
            break
    R, _, _ = _true_state(env)
    assert info["orientation_error_deg"] == pytest.approx(math.degrees(env.unwrapped.target.orientation_error(R)))


def test_the_goal_envs_achieved_goal_is_the_true_state_not_the_sensors() -> None:
    env = gym.make(GOAL_ENV_ID, imu_orientation_noise=0.05, encoder_resolution=0.05)
    obs, _ = env.reset(seed=2)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.4, 0.4]))
    R, _, theta = _true_state(env)
    np.testing.assert_allclose(obs["achieved_goal"][Goal.R], R.ravel(), atol=1e-12)
    np.testing.assert_allclose(obs["achieved_goal"][Goal.theta_R], theta, atol=1e-12)
    assert np.abs(obs["observation"][Obs.R_L] - R.ravel()).max() > 1e-3  # what the policy sees: the sensors'


def test_model_errors_stay_in_their_ranges_are_drawn_afresh_and_leave_the_params_nominal() -> None:
    env = gym.make(ENV_ID, mass_spread=0.1, inertia_spread=0.1, com_offset=2e-3)
    base = env.unwrapped
    nominal = gym.make(ENV_ID).unwrapped.model
    ids = [base.model.body(n).id for n in ("L", "R")]
    seen = []
    for seed in range(30):
        env.reset(seed=seed)
        mass = base.model.body_mass[ids] / nominal.body_mass[ids]
        inertia = base.model.body_inertia[ids] / nominal.body_inertia[ids]
        shift = base.model.body_ipos[ids] - nominal.body_ipos[ids]
        assert np.all((0.9 <= mass) & (mass <= 1.1)) and np.all(np.abs(shift) <= 2e-3)
        np.testing.assert_allclose(inertia, inertia[:, :1] * np.ones(3))  # one factor per body: still a plate
        assert np.all((0.9 <= inertia) & (inertia <= 1.1))
        seen.append(mass)
        # The device still lands where the geometry says, however its masses are spread.
        while True:
            _, _, terminated, truncated, _ = env.step(np.zeros(2))
            if terminated or truncated:
                break
        assert terminated and -1e-6 < base._ground.lowest_height() < 1e-4
    assert np.std(seen) > 0.03  # drawn afresh each episode from the nominal model, never compounded
    assert base.params == gym.make(ENV_ID).unwrapped.params  # what the controllers are given: nominal


def test_a_spinning_release_keeps_its_angular_momentum_and_the_fall_of_its_centre_of_mass() -> None:
    """With spin and a model off its nominal values, the free-fall invariants hold as in the
    paper's drop: the angular momentum about the CoM is conserved (not zero), the CoM falls as
    h0 - g t²/2 (measured independently of MuJoCo's subtree quantities, ``tests/helpers.py``)."""
    env = gym.make(ENV_ID, release_spin=2.0, mass_spread=0.05, com_offset=1e-3)
    base = env.unwrapped
    obs, _ = env.reset(seed=5)
    h0, g = base.drop.height, base.params.gravity
    assert not base.drop.at_rest and 0 < np.linalg.norm(obs[Obs.omega_L]) <= 2.0 + 1e-9
    H0 = body_momenta(base.model, base.data)[0]
    assert np.linalg.norm(H0) > 1e-6  # not zero
    rng = np.random.default_rng(0)
    drift, fall = [], []
    while True:
        obs, _, terminated, _, info = env.step(rng.uniform(-1, 1, size=2))  # internal torques: H stays
        if terminated:
            break
        drift.append(body_momenta(base.model, base.data)[0] - H0)
        c = com_position(base.model, base.data)
        fall.append(np.abs(c - [0.0, 0.0, h0 - 0.5 * g * base.data.time**2]).max())
    assert np.max(np.abs(drift)) < 1e-5 * np.linalg.norm(H0) and max(fall) < 1e-6
    assert "is_success" in info  # judged without the rate bound (rule 2 is for drops at rest)


def test_a_seed_gives_the_same_drop_at_every_level_and_the_same_episode_again() -> None:
    plain, robust = gym.make(ENV_ID), gym.make(ROBUST_ENV_ID)
    plain.reset(seed=11)
    robust.reset(seed=11)
    assert robust.unwrapped.drop.height == plain.unwrapped.drop.height
    np.testing.assert_array_equal(robust.unwrapped.drop.posture, plain.unwrapped.drop.posture)
    stronger = gym.make(ROBUST_ENV_ID, perturbations=ROBUST.scaled(2.0))
    stronger.reset(seed=11)
    spin = [e.unwrapped.drop.velocity for e in (robust, stronger)]
    assert np.linalg.norm(spin[0]) > 0 and not np.allclose(spin[0], spin[1])
    runs = []
    for _ in range(2):
        env = gym.make(ROBUST_ENV_ID)
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for _ in range(20):
            obs, *_ = env.step(np.array([0.5, 0.5]))
            trace.append(obs)
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    env.reset(seed=4)
    assert not np.array_equal(env.step(np.array([0.5, 0.5]))[0], runs[0][1])


def test_the_robust_env_turns_every_perturbation_on_and_each_can_be_turned_off() -> None:
    env = gym.make(ROBUST_ENV_ID)
    assert env.unwrapped.perturbations == ROBUST and all(getattr(ROBUST, n) > 0 for n in Perturbations.names())
    off = gym.make(ROBUST_ENV_ID, motor_time_constant=0.0)
    assert off.unwrapped.perturbations.motor_time_constant == 0 and off.unwrapped.model.na == 0
    assert gym.make(ENV_ID).unwrapped.perturbations == Perturbations()
    as_dict = gym.make(ENV_ID, perturbations={"imu_rate_noise": 0.1}, com_offset=1e-3).unwrapped.perturbations
    assert as_dict == Perturbations(imu_rate_noise=0.1, com_offset=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"imu_rate_noise": -0.1}, r"imu_rate_noise must be a finite number >= 0, got -0\.1"),
        ({"motor_time_constant": float("nan")}, r"motor_time_constant must be a finite number >= 0, got nan"),
        ({"mass_spread": 1.0}, r"mass_spread must be < 1: a factor of 1 - 1\.0 would make a mass or an inertia non-positive"),
        ({"inertia_spread": 1.5}, r"inertia_spread must be < 1"),
        ({"release_spin": "fast"}, r"release_spin must be a finite number >= 0, got 'fast'"),
    ],
)
def test_bad_perturbations_are_refused_naming_the_argument(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)
    with pytest.raises(ValueError, match=message):
        Perturbations(**kwargs)


def test_a_robust_run_takes_its_demonstrations_from_the_library_drops_as_solved() -> None:
    """The shipped library holds TwinBody-v0's drops, which TwinBody-Robust-v0's seeds perturb: a
    SAC run on the robust env reads it (no 'holds drops of' refusal) and flies its plans nominally."""
    from agents.demonstrations import demo_env_id, library_seeds
    from agents.sac import SACConfig

    config = SACConfig(env_id="TwinBody-Robust-v0", demo_drops=50)
    assert demo_env_id(config) == "TwinBody-v0" and len(library_seeds(config)) > 20
    assert demo_env_id(SACConfig(env_id="TwinBody-Robust-v0", demo_solve=True)) == "TwinBody-Robust-v0"
    with pytest.raises(LibraryError, match="holds drops of TwinBody-v0, not of TwinBody-Goal-v0"):
        PlanLibrary.for_env(DEFAULT_LIBRARY, gym.make("TwinBody-Goal-v0"))


def test_a_group_of_perturbations_alone() -> None:
    only = ROBUST.only("sensors")
    assert only.imu_rate_noise == ROBUST.imu_rate_noise and only.encoder_resolution == ROBUST.encoder_resolution
    assert only.release_spin == only.motor_time_constant == only.mass_spread == 0.0
    assert ROBUST.only("motors") == Perturbations(motor_time_constant=ROBUST.motor_time_constant)
    with pytest.raises(ValueError, match="group must be one of release, sensors, motors, model, got 'imu'"):
        ROBUST.only("imu")


def test_all_perturbations_but_one_group() -> None:
    rest = ROBUST.without("sensors")
    assert rest.imu_orientation_bias == rest.imu_rate_noise == rest.encoder_resolution == 0.0
    assert rest.release_spin == ROBUST.release_spin and rest.com_offset == ROBUST.com_offset
    assert ROBUST.without("motors") == dataclasses.replace(ROBUST, motor_time_constant=0.0)
    # Each group off, then its own values put back, is the whole again.
    for group, names in GROUPS.items():
        assert dataclasses.replace(ROBUST.without(group), **{n: getattr(ROBUST, n) for n in names}) == ROBUST
    with pytest.raises(ValueError, match="group must be one of release, sensors, motors, model, got 'imu'"):
        ROBUST.without("imu")
