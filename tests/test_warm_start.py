"""The expert guided by a learned policy's flight (agents.warm_start)."""

import gymnasium as gym
import numpy as np
import pytest

import twinbody_gym  # noqa: F401
from agents.registry import POLICIES
from agents.warm_start import (
    GUIDED_ITERATION_BUDGET,
    GUIDED_STAGES,
    GUIDED_TIME_BUDGET,
    REPLAN_CLEARANCE,
    PolicyGuess,
    guided_expert,
)
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.observation import Obs
from twinbody_gym.ocp import DEFAULT_STAGES, STAGES
from twinbody_gym.replanning import REPLAN_ITERATIONS, ReplanningExpert
from twinbody_gym.rollout import rollout
from twinbody_gym.wrappers import make_flat


class Recorded:
    """A policy that replays fixed actions (and counts its calls)."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.k = actions, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start:
            self.k = 0
        a = self.actions[min(self.k, len(self.actions) - 1)]
        self.k += 1
        return a, state


@pytest.mark.parametrize("env_id", ["TwinBody-v0", "TwinBody-Goal-v0"])
def test_the_guess_flies_the_very_drop_of_the_release_observation(env_id):
    env = make_flat(env_id)
    obs, _ = env.reset(seed=7)
    actions = np.random.default_rng(0).uniform(-1, 1, (200, 2))
    guess = PolicyGuess(Recorded(actions), env_id)
    u = guess(obs)
    # The copy flies the same physics from the same state: the same flight to the same landing.
    flown = [s.next_obs for s in rollout(env, Recorded(actions), obs=obs)]
    assert len(u) == len(flown) and np.all(np.abs(u) <= 1)
    np.testing.assert_allclose(guess.env.unwrapped.true_observation, flown[-1][: Obs.size], atol=1e-6)
    first, _ = guess.env.reset(options=guess.drop_options(obs))
    np.testing.assert_allclose(first, obs, atol=1e-9)
    # Mid-fall there is no release to describe: no guess.
    assert guess(flown[3]) is None


def test_the_robust_envs_guess_flies_the_nominal_model():
    assert PolicyGuess(Recorded(np.zeros((1, 2))), "TwinBody-Robust-v0").env_id == "TwinBody-v0"


def test_the_first_plan_starts_from_the_guess_asked_at_the_release_only():
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=3)
    plain = ExpertPolicy.for_env(env)
    plain.predict(obs, episode_start=np.array([True]))
    planned = plain.plans[0].u_ref  # a guess that lands: the expert's own plan, at the control rate
    calls = []

    def first_guess(o):
        calls.append(o.copy())
        return planned

    expert = ExpertPolicy.for_env(env, first_guess=first_guess, stages=GUIDED_STAGES)
    info = {}
    for step in rollout(env, expert, obs=obs):
        info = step.info
    assert len(calls) == 1 and np.array_equal(calls[0], obs)  # at the release only
    sol = expert.plans[0].solution
    assert sol.stage == "warm_start" and sol.attempts[0][:2] == ("warm_start", "hard") and sol.status == "optimal"
    assert info["is_success"]


def test_a_short_guess_is_padded_with_zeros_onto_the_plan_and_used():
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=3)
    expert = ExpertPolicy.for_env(env, first_guess=lambda o: np.zeros((3, 2)), stages=("warm_start",))
    expert.predict(obs, episode_start=np.array([True]))
    assert expert.plans[0].solution.attempts[0][0] == "warm_start"  # three steps, stretched to the horizon
    nothing = ExpertPolicy.for_env(env, first_guess=lambda o: None, stages=("warm_start", "library"))
    nothing.predict(obs, episode_start=np.array([True]))
    assert nothing.plans[0].solution.attempts[0][0] == "library"  # no guess: the cascade as without one


def test_the_guided_expert_and_its_registry_entry():
    env = gym.make("TwinBody-v0")
    expert = guided_expert(env, Recorded(np.zeros((1, 2))), jit=False)
    assert expert.ocp.stages == GUIDED_STAGES and expert.ocp.time_budget == GUIDED_TIME_BUDGET
    assert isinstance(expert.first_guess, PolicyGuess)
    assert "expert_guided" in POLICIES and POLICIES["expert_guided"].per_env
    # The default cascade leaves warm_relaxed out: re-plans and labels from a previous plan are unchanged.
    assert "warm_relaxed" in STAGES and "warm_relaxed" not in DEFAULT_STAGES
    assert ExpertPolicy.for_env(env).ocp.stages == DEFAULT_STAGES


def test_the_guided_replanner_plans_for_the_wider_margin_and_lands():
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=3)
    plain = ExpertPolicy.for_env(env)
    plain.predict(obs, episode_start=np.array([True]))
    assert plain.plans[0].solution.clearance < REPLAN_CLEARANCE / 2  # the plan-once expert's ends near 1 mm
    defaults = guided_expert(env, Recorded(np.zeros((1, 2))), jit=False, replanning=True)
    assert isinstance(defaults, ReplanningExpert) and defaults.ocp.stages == GUIDED_STAGES
    assert defaults.first_plan_budget == GUIDED_TIME_BUDGET and defaults.replan_period == 0.05
    assert defaults.ocp.criterion.clearance == defaults.replanner.criterion.clearance == REPLAN_CLEARANCE
    # Without the time budgets (the test machine's speed would decide the plan), from the 1 mm plan.
    expert = guided_expert(
        env, Recorded(plain.plans[0].u_ref), jit=False, replanning=True, first_plan_budget=None, replan_budget=30.0
    )
    info = {}
    for step in rollout(env, expert, obs=obs):
        info = step.info
    first = expert.replans[0].t if expert.replans else None
    assert first == pytest.approx(expert.replan_period)  # re-plans from the first period on
    sol = expert.plans[0].solution
    assert sol.status == "optimal" and sol.clearance >= REPLAN_CLEARANCE - 1e-6
    assert info["is_success"]


def test_evaluate_pys_expert_replan_is_the_guided_replanner(monkeypatch):
    import agents.warm_start

    built = []
    original = agents.warm_start.guided_expert

    def uncompiled(env, policy, jit=True, **kwargs):  # the same expert, without the minute of compiling
        built.append(original(env, policy, jit=False, **kwargs))
        return built[-1]

    monkeypatch.setattr(agents.warm_start, "guided_expert", uncompiled)
    expert = POLICIES["expert_replan"].load(gym.make("TwinBody-Robust-v0"), None, 1)
    assert built == [expert] and isinstance(expert, ReplanningExpert) and POLICIES["expert_replan"].per_env
    assert isinstance(expert.first_guess, PolicyGuess) and expert.first_guess.env_id == "TwinBody-v0"
    assert expert.first_plan_budget == GUIDED_TIME_BUDGET and expert.replanner.criterion.clearance == REPLAN_CLEARANCE
    assert expert.motor_time_constant == gym.make("TwinBody-Robust-v0").unwrapped.perturbations.motor_time_constant


def test_the_reproducible_guided_experts_budgets_are_iterations(monkeypatch):
    """``reproducible``: the time budgets are gone, iteration budgets stand in for them (the first
    plan's stopped inside its last NLP), with or without re-plans; evaluate.py's
    ``expert_replan_reproducible`` is that re-planner."""
    env = gym.make("TwinBody-v0")
    guess = Recorded(np.zeros((1, 2)))
    replanner = guided_expert(env, guess, jit=False, replanning=True, reproducible=True)
    assert replanner.reproducible and replanner.first_plan_budget is None and replanner.replan_budget is None
    assert replanner.ocp.iteration_budget == GUIDED_ITERATION_BUDGET and replanner.ocp.stop_at_budget
    assert replanner.replanner.max_iter == REPLAN_ITERATIONS
    assert replanner.ocp.criterion.clearance == REPLAN_CLEARANCE and replanner.ocp.stages == GUIDED_STAGES
    assert not guided_expert(env, guess, jit=False, replanning=True).reproducible  # the default keeps the clock
    once = guided_expert(env, guess, jit=False, reproducible=True)
    assert not isinstance(once, ReplanningExpert) and once.ocp.time_budget is None
    assert once.ocp.iteration_budget == GUIDED_ITERATION_BUDGET and once.ocp.stop_at_budget

    import agents.warm_start

    original = agents.warm_start.guided_expert
    monkeypatch.setattr(agents.warm_start, "guided_expert", lambda e, p, jit=True, **kw: original(e, p, jit=False, **kw))
    expert = POLICIES["expert_replan_reproducible"].load(gym.make("TwinBody-Robust-v0"), None, 1)
    assert isinstance(expert, ReplanningExpert) and expert.reproducible and isinstance(expert.first_guess, PolicyGuess)
