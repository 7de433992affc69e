"""TwinBody-Goal-v0: the goal convention (Dict observations, compute_reward), goals, the expert for any goal."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from twinbody_gym import posture
from twinbody_gym.cases import case_drop
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.goals import (
    GOAL_KINDS,
    HINGE_POSTURES,
    MIN_GOAL_CLEARANCE,
    GoalDistribution,
    face_clearance,
    goal_errors,
    goal_kind,
    goal_vector,
    hinge_postures_for,
    parse_goal,
)
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID
from twinbody_gym.observation import Goal, Obs
from twinbody_gym.ocp.problem import EXACT_CLEARANCE
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.success import MAX_HINGE_ERROR_DEG
from twinbody_gym.targets import FACE_NORMALS, face_target
from twinbody_gym.wrappers import FlatGoalObservation

P = TwinBodyParams()


def _fly(env, actions, seed: int, options: dict | None = None):
    """Steps of one episode: (obs, reward, terminated, truncated, info) each."""
    env.reset(seed=seed, options=options)
    steps = []
    for a in actions:
        steps.append(env.step(a))
        if steps[-1][2] or steps[-1][3]:
            break
    return steps


def _random_actions(seed: int, n: int = 400) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 2))


def test_the_env_passes_gymnasiums_checker_and_has_the_documented_spaces() -> None:
    env = gym.make(GOAL_ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert {k: v.shape for k, v in obs.items()} == {"observation": (22,), "achieved_goal": (13,), "desired_goal": (13,)}
    assert info["goal_kind"] in GOAL_KINDS
    assert obs in env.observation_space


def test_a_seed_fixes_the_goal_and_the_drop_and_every_kind_is_drawn() -> None:
    env = gym.make(GOAL_ENV_ID)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    kinds = {env.reset(seed=s)[1]["goal_kind"] for s in range(60)}
    assert kinds == set(GOAL_KINDS)
    only_faces = gym.make(GOAL_ENV_ID, kind_weights=(1, 0, 0, 0))
    assert {only_faces.reset(seed=s)[1]["goal_kind"] for s in range(20)} == {"face"}


def test_the_step_reward_is_compute_reward_and_that_of_twinbody_v0_for_its_target() -> None:
    goal_env, flat_env = gym.make(GOAL_ENV_ID), gym.make(ENV_ID)
    actions = _random_actions(1)
    goal_steps = _fly(goal_env, actions, seed=3, options={"goal": "back"})
    flat_steps = _fly(flat_env, actions, seed=3)
    assert goal_steps[-1][2] and len(goal_steps) == len(flat_steps)  # the same drop, landed
    for (obs, reward, *_, info), (_, flat_reward, *_) in zip(goal_steps, flat_steps):
        assert reward == goal_env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert reward == pytest.approx(flat_reward, rel=1e-12, abs=1e-15)
    # Batched, as hindsight relabelling calls it: the same numbers.
    achieved = np.array([s[0]["achieved_goal"] for s in goal_steps])
    desired = np.array([s[0]["desired_goal"] for s in goal_steps])
    batch = goal_env.unwrapped.compute_reward(achieved, desired, [s[4] for s in goal_steps])
    np.testing.assert_array_equal(batch, [s[1] for s in goal_steps])
    terminated = goal_env.unwrapped.compute_terminated(achieved, desired, [s[4] for s in goal_steps])
    np.testing.assert_array_equal(terminated, [s[2] for s in goal_steps])
    assert not np.any(goal_env.unwrapped.compute_truncated(achieved, desired, [s[4] for s in goal_steps]))


def test_a_relabelled_goal_is_met_by_its_own_landing() -> None:
    env = gym.make(GOAL_ENV_ID)
    for seed in range(8):  # every kind: the achieved goal carries the kind's flags
        obs, reward, terminated, _, info = _fly(env, np.zeros((400, 2)), seed=seed)[-1]
        assert terminated
        orientation, hinge = goal_errors(obs["achieved_goal"], obs["achieved_goal"])
        assert orientation == pytest.approx(0.0, abs=1e-7) and hinge == 0.0
        relabelled = env.unwrapped.compute_reward(obs["achieved_goal"], obs["achieved_goal"], info)
        assert relabelled == pytest.approx(info["reward_energy"] - 0.1 * info["landing_rates"], abs=1e-6)
        assert relabelled >= reward


def test_compute_reward_without_the_steps_info_says_what_to_pass() -> None:
    env = gym.make(GOAL_ENV_ID)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="copy_info_dict"):
        env.unwrapped.compute_reward(obs["achieved_goal"][None], obs["desired_goal"][None], [{}])


def test_goal_errors_are_the_targets_own() -> None:
    rng = np.random.default_rng(0)
    for face in FACE_NORMALS:
        for theta_R in (None, (1.0, -0.3)):
            for target in (
                face_target(face, theta_R),
                parse_goal({"orientation": rng.normal(size=3), "theta_R": theta_R or (0.2, 0.1)}, P),
            ):
                R_L = posture.quat_to_matrix(rng.normal(size=4))
                th = rng.uniform(-0.5, 2.0, size=2)
                achieved = goal_vector(target)
                achieved[Goal.R], achieved[Goal.theta_R] = R_L.ravel(), th
                orientation, hinge = goal_errors(achieved, goal_vector(target))
                assert orientation == pytest.approx(target.orientation_error(R_L), abs=1e-9)
                assert hinge == pytest.approx(target.hinge_error(th), abs=1e-12)
                assert goal_kind(target).endswith("_hinge") == (target.theta_R is not None)


def test_face_clearance_is_the_solvers_and_the_hinge_postures_fit_their_faces() -> None:
    dynamics, rng = TwinBodyDynamics(P), np.random.default_rng(1)
    for _ in range(5):
        quat, theta_R = rng.normal(size=4), rng.uniform(0, 3, size=2) - [0, 1.5]
        quat /= np.linalg.norm(quat)
        expected = float(np.min(np.asarray(dynamics.clearance(quat, theta_R, 0.0))))
        assert face_clearance(P, posture.quat_to_matrix(quat), theta_R) == pytest.approx(expected, abs=1e-12)
    assert MIN_GOAL_CLEARANCE >= EXACT_CLEARANCE
    assert "right_angle" in hinge_postures_for("back", P)  # Table I Case 1: battery down, R-body at 90°
    assert "closed" not in hinge_postures_for("front", P)  # the R-body would land first
    assert "closed" in hinge_postures_for("free_end", P, "orientation_hinge")  # Case 2: closed, on the edge
    with pytest.raises(ValueError, match="unknown face 'lid'"):
        hinge_postures_for("lid", P)
    rng = np.random.default_rng(2)
    for _ in range(50):
        target = GoalDistribution().sample(rng, P)
        if goal_kind(target) == "face_hinge":
            assert face_clearance(P, target.R, target.theta_R) >= MIN_GOAL_CLEARANCE


@pytest.mark.parametrize(
    ("goal", "message"),
    [
        ("top", "unknown goal 'top'"),
        ({"face": "lid"}, "goal names no face: 'lid'"),
        ({"theta_R": (0, 0)}, "has 'face' or 'orientation'"),
        ({"face": "back", "theta_R": (4.0, 0.0)}, r"goal θR1 = 4.0 rad is outside its range"),
        ({"face": "back", "theta_R": "ajar"}, "unknown hinge posture 'ajar'"),
        ({"orientation": np.diag([1.0, 1.0, 2.0])}, "is not a rotation"),
        ({"orientation": [0.0, math.nan, 0.0]}, "3 angles"),
    ],
)
def test_a_bad_goal_is_a_clear_error(goal, message) -> None:
    env = gym.make(GOAL_ENV_ID)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=0, options={"goal": goal})
    with pytest.raises(ValueError, match=message):
        gym.make(GOAL_ENV_ID, goal=goal)


def test_the_env_refuses_a_target_and_bad_kind_weights() -> None:
    with pytest.raises(ValueError, match="takes no 'target'"):
        gym.make(GOAL_ENV_ID, target="back")
    with pytest.raises(ValueError, match="takes a goal, not a target"):
        gym.make(GOAL_ENV_ID).reset(options={"target": "back"})
    with pytest.raises(ValueError, match="kind_weights must be 4 weights"):
        gym.make(GOAL_ENV_ID, kind_weights=(1, 0, 0))


def test_the_flat_wrapper_starts_with_twinbody_v0s_layout() -> None:
    flat, _ = FlatGoalObservation(gym.make(GOAL_ENV_ID)).reset(seed=4, options={"goal": "back"})
    v0, _ = gym.make(ENV_ID).reset(seed=4)
    assert flat.shape == (Obs.flat_goal_size,)
    np.testing.assert_array_equal(flat[: Obs.size], v0)
    goal = FlatGoalObservation(gym.make(GOAL_ENV_ID, goal={"face": "free_end", "theta_R": "flat"})).reset(seed=0)[0]
    assert goal[Obs.hinges_fixed] == 1.0 and tuple(goal[Obs.theta_R_target]) == HINGE_POSTURES["flat"]
    with pytest.raises(ValueError, match="needs a Dict observation"):
        FlatGoalObservation(gym.make(ENV_ID))


@pytest.mark.parametrize(
    ("case", "goal"), [(1, "case1"), (2, "case2"), (1, {"face": "back", "theta_R": "right_angle"})]
)
def test_the_expert_lands_table_i_drops_on_goals_of_each_kind(case, goal) -> None:
    env = gym.make(GOAL_ENV_ID)
    expert = ExpertPolicy.for_env(env)
    drop = case_drop(case)
    obs, _ = env.reset(seed=0, options={"goal": goal, "posture": drop.posture, "height": drop.height})
    first, terminated = True, False
    while not terminated:
        action, _ = expert.predict(obs, episode_start=np.array([first]))
        obs, _, terminated, truncated, info = env.step(action)
        first = False
        assert not truncated
    assert info["is_success"], info
    if isinstance(goal, dict):  # the plan meets the hinge angles within the terminal set's margin
        solution = expert.plans[0].solution
        assert solution.feasible and solution.hinge_error_deg <= solution.terminal.max_hinge_error_deg + 1e-6
        assert info["hinge_error_deg"] < MAX_HINGE_ERROR_DEG and info["first_contact_on_face"]


def test_sac_with_hindsight_relabelling_trains_on_it() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(GOAL_ENV_ID)
    model = sb3.SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=sb3.HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future", "copy_info_dict": True},
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    model.learn(300)
    batch = model.replay_buffer.sample(64, env=None)
    assert model.num_timesteps == 300 and np.all(np.isfinite(batch.rewards.numpy()))
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_orientation_goals_can_be_asked_of_drops_released_near_them() -> None:
    env = gym.make(GOAL_ENV_ID, kind_weights=(0, 0, 1, 1), orientation_max_tilt=0.5)
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        goal = env.unwrapped.target
        assert goal.orientation_error(obs["observation"][Obs.R_L].reshape(3, 3)) <= 0.5 + 1e-9
    assert gym.make(GOAL_ENV_ID).unwrapped.orientation_max_tilt == pytest.approx(math.pi / 3)
    anywhere, far = gym.make(GOAL_ENV_ID, kind_weights=(0, 0, 1, 0), orientation_max_tilt=math.pi), []
    for seed in range(10):
        obs, _ = anywhere.reset(seed=seed)
        far.append(anywhere.unwrapped.target.orientation_error(obs["observation"][Obs.R_L].reshape(3, 3)))
    assert max(far) > math.pi / 2  # released anywhere
    with pytest.raises(ValueError, match="orientation_max_tilt must be in"):
        gym.make(GOAL_ENV_ID, orientation_max_tilt=4.0)
