"""The goal DAgger aimed on the model (agents.aiming)."""

import math

import numpy as np
import pytest

import twinbody_gym  # noqa: F401
from agents.aiming import AIM_AXES, AIM_TILTS, AimedGoal, AimedPolicy, aim, aim_offsets
from agents.ensemble import load_dagger
from agents.evaluation import run_episode
from agents.registry import POLICIES
from agents.shipped import PRETRAINED_GOAL_DAGGER
from twinbody_gym import posture
from twinbody_gym.observation import Obs
from twinbody_gym.rollout import rollout
from twinbody_gym.wrappers import make_flat

#: A drop of the drops E whose face goal the shipped goal DAgger misses as asked and lands aimed.
MISSED_AS_ASKED = 3006205
#: A drop of the drops E whose face goal the shipped goal DAgger lands toward none of its goals, and
#: its third member alone lands (``bench/results/aim_tilt.json``).
LANDED_BY_A_MEMBER = 3006207


class Echo:
    """A policy whose action is the first two entries of the goal orientation it is shown."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.asarray(observation)[..., Obs.R_target][..., :2].copy(), state


def test_the_offsets_are_the_goal_then_rings_of_tilts_about_horizontal_axes():
    offsets = aim_offsets()
    assert offsets.shape == (1 + len(AIM_TILTS) * AIM_AXES, 3, 3)
    np.testing.assert_array_equal(offsets[0], np.eye(3))
    down = np.array([0.0, 0.0, -1.0])
    for i, R in enumerate(offsets[1:]):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # A tilt about a horizontal axis: the vertical turns by the ring's tilt, smaller rings first.
        assert math.acos(float(np.dot(R @ down, down))) == pytest.approx(AIM_TILTS[i // AIM_AXES])
        assert float(np.linalg.norm(posture.rotation_vector(R)[2])) == pytest.approx(0.0, abs=1e-12)
    tilted = offsets[1:] @ down
    assert len({tuple(np.round(t, 9)) for t in tilted}) == len(tilted)  # all different


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"tilts": (0.0,)}, "tilts"),
        ({"tilts": (math.nan,)}, "tilts"),
        ({"tilts": (0.1, 2.0)}, "tilts"),
        ({"tilts": ()}, "tilts"),
        ({"axes": 0}, "axes"),
        ({"axes": 2.5}, "axes"),
    ],
)
def test_bad_offsets_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        aim_offsets(**kwargs)


def test_an_aimed_goal_turns_the_goal_orientation_only():
    env = make_flat("TwinBody-Goal-v0")
    obs, _ = env.reset(seed=3)
    R = aim_offsets()[2]
    aimed = aim(obs, R)
    np.testing.assert_allclose(aimed[Obs.R_target].reshape(3, 3), R @ obs[Obs.R_target].reshape(3, 3), atol=1e-6)
    rest = np.r_[0:22, 31:35]
    np.testing.assert_array_equal(aimed[rest], obs[rest])
    # The policy is shown the aimed goal.
    np.testing.assert_array_equal(AimedGoal(Echo(), R).predict(obs)[0], aimed[Obs.R_target][:2])
    # A batch is turned row by row, by one rotation for all or one per row.
    batch = aim(np.stack([obs, obs]), R)
    np.testing.assert_array_equal(batch, np.stack([aimed, aimed]))
    per_row = aim(np.stack([obs, obs]), np.stack([np.eye(3), R]))
    np.testing.assert_array_equal(per_row, np.stack([obs, aimed]))


@pytest.fixture(scope="module")
def goal_dagger():
    return load_dagger(PRETRAINED_GOAL_DAGGER)


def test_a_goal_landed_as_asked_is_flown_as_asked(goal_dagger):
    env = make_flat("TwinBody-Goal-v0")
    landed = next(s for s in range(3006200, 3006260) if run_episode(env, goal_dagger, s).success)
    plain = [s.action for s in rollout(env, goal_dagger, seed=landed)]
    aimed = AimedPolicy(goal_dagger, "TwinBody-Goal-v0")
    flown = [s.action for s in rollout(env, aimed, seed=landed)]
    assert aimed.chosen == [(0, 0)] and aimed.flights == [1]
    np.testing.assert_array_equal(np.array(flown), np.array(plain))


def test_a_goal_missed_as_asked_is_landed_aimed_off(goal_dagger):
    env = make_flat("TwinBody-Goal-v0")
    assert not run_episode(env, goal_dagger, MISSED_AS_ASKED).success
    aimed = AimedPolicy(goal_dagger, "TwinBody-Goal-v0")
    record = run_episode(env, aimed, MISSED_AS_ASKED)
    # Its choice on the model is the flight the env then flies: the copy is the same physics.
    pilot, goal = aimed.chosen[0]
    assert record.success and pilot == 0 and goal >= 1 and aimed.flights == [1 + len(AIM_TILTS) * AIM_AXES]
    # The same drop again: the same choice (no state carried over between drops).
    assert run_episode(env, aimed, MISSED_AS_ASKED).success and aimed.chosen == [aimed.chosen[0]] * 2


def test_a_drop_no_goal_of_the_ensemble_lands_is_flown_by_the_first_member_that_lands_one(goal_dagger):
    env = make_flat("TwinBody-Goal-v0")
    goals = 1 + len(AIM_TILTS) * AIM_AXES
    alone = AimedPolicy(goal_dagger, "TwinBody-Goal-v0")
    assert not run_episode(env, alone, LANDED_BY_A_MEMBER).success
    assert alone.chosen == [(0, 0)] and alone.flights == [goals]  # none lands: the goal itself
    aimed = AimedPolicy(goal_dagger, "TwinBody-Goal-v0", members=list(goal_dagger.members))
    assert aimed.pilots[1:] == list(goal_dagger.members)
    record = run_episode(env, aimed, LANDED_BY_A_MEMBER)
    ((pilot, goal),) = aimed.chosen
    # The members before it were flown toward every goal and landed none; it flies the drop.
    assert record.success and pilot >= 1 and 0 <= goal < goals and aimed.flights == [goals * (1 + pilot)]
    plain = run_episode(env, AimedGoal(goal_dagger.members[pilot - 1], aimed.offsets[goal]), LANDED_BY_A_MEMBER)
    assert plain.success and plain.energy == pytest.approx(record.energy, rel=1e-12)


def test_a_drop_joined_after_its_release_is_flown_toward_its_goal(goal_dagger):
    env = make_flat("TwinBody-Goal-v0")
    obs, _ = env.reset(seed=MISSED_AS_ASKED)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2))
    aimed = AimedPolicy(goal_dagger, "TwinBody-Goal-v0")
    action, _ = aimed.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(action, goal_dagger.predict(obs)[0])
    assert aimed.chosen == [None] and aimed.flights == [0]


def test_evaluate_knows_the_aimed_dagger():
    entry = POLICIES["dagger_aimed"]
    assert entry.per_env
    policy = entry.load(make_flat("TwinBody-Goal-v0"), None, 1)
    assert isinstance(policy, AimedPolicy)
    assert len(policy.pilots) == 1 + len(policy.policy.members)  # the ensemble, then each member
