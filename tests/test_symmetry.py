"""The mirror symmetry x_L -> -x_L: in the paper's angles, and in MuJoCo over whole flights."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from twinbody_gym import posture
from twinbody_gym.cases import random_drop
from twinbody_gym.goals import goal_vector, parse_goal
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.symmetry import M, mirror_action, mirror_goal, mirror_observation, mirror_posture
from twinbody_gym.wrappers import FlatGoalObservation


def test_mirror_posture_is_the_reflected_orientation() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, size=5)
        R = posture.euler123_to_matrix(q[:3])
        np.testing.assert_allclose(posture.euler123_to_matrix(mirror_posture(q)[:3]), M @ R @ M, atol=1e-12)
        assert mirror_posture(q)[3] == q[3] and mirror_posture(q)[4] == -q[4]


def test_mirror_is_an_involution_that_moves_a_generic_observation() -> None:
    obs = np.random.default_rng(1).normal(size=(3, Obs.size))
    np.testing.assert_array_equal(mirror_observation(mirror_observation(obs)), obs)
    np.testing.assert_array_equal(mirror_observation(obs[0]), mirror_observation(obs)[0])
    assert not np.allclose(mirror_observation(obs), obs)
    np.testing.assert_array_equal(mirror_action(np.array([0.3, -0.2])), [0.3, 0.2])


def _flight(env, actions: np.ndarray, options: dict) -> np.ndarray:
    """The observations of one drop (``reset(options=options)``) flown with ``actions`` until it lands."""
    obs, _ = env.reset(options=options)
    seen = [obs]
    for a in actions:
        obs, _, terminated, _, _ = env.step(a)
        seen.append(obs)
        if terminated:
            break
    return np.array(seen)


def test_a_drop_and_its_mirror_image_fly_mirrored_observations_in_mujoco() -> None:
    """Every observation of the mirror drop flown with mirrored actions is the mirror of the
    original's, to round-off, over a whole fall with large hinge motions."""
    rng = np.random.default_rng(2)
    env = gym.make("TwinBody-v0")
    for _ in range(3):
        drop = random_drop(rng, env.unwrapped.params)
        actions = rng.uniform(-1, 1, size=(200, 2))
        a = _flight(env, actions, {"posture": drop.posture, "height": drop.height})
        b = _flight(env, mirror_action(actions), {"posture": mirror_posture(drop.posture), "height": drop.height})
        assert len(a) == len(b) > 20
        assert np.abs(a[:, Obs.theta_R_dot]).max() > 5  # the hinges really moved
        np.testing.assert_allclose(mirror_observation(a), b, atol=1e-8)


def test_a_goal_drop_and_its_mirror_image_fly_mirrored_observations_and_goals() -> None:
    """TwinBody-Goal-v0: the mirror image of a face goal with hinge angles is the mirrored face with
    mirrored hinge angles, and the flights stay mirror images, goals included."""
    env = FlatGoalObservation(gym.make(GOAL_ENV_ID))
    rng = np.random.default_rng(3)
    drop = random_drop(rng, env.unwrapped.params)
    theta_R = (np.pi / 2, 0.4)
    goal = {"face": "side_left", "theta_R": theta_R}
    mirrored = {"face": "side_right", "theta_R": tuple(mirror_posture([0, 0, 0, *theta_R])[3:])}
    np.testing.assert_allclose(
        mirror_goal(goal_vector(parse_goal(goal, env.unwrapped.params))),
        goal_vector(parse_goal(mirrored, env.unwrapped.params)),
        atol=1e-15,
    )
    actions = rng.uniform(-1, 1, size=(200, 2))
    a = _flight(env, actions, {"posture": drop.posture, "height": drop.height, "goal": goal})
    b = _flight(
        env, mirror_action(actions), {"posture": mirror_posture(drop.posture), "height": drop.height, "goal": mirrored}
    )
    assert len(a) == len(b) > 20 and a.shape[1] == Obs.flat_goal_size
    np.testing.assert_allclose(mirror_observation(a), b, atol=1e-8)
    with pytest.raises(ValueError, match="32 or 35 entries, got 13"):
        mirror_observation(np.zeros(13))
