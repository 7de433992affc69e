"""MotorLead: a learned policy told the motors' data sheet, its commands leading their lag."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import evaluate
import twinbody_gym  # noqa: F401  (registers the envs)
from agents.evaluation import run_episode
from agents.lead import LeadAction, MotorLead
from agents.registry import POLICIES
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID, ROBUST_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.perturbations import ROBUST, lead_command
from twinbody_gym.wrappers import make_flat


class Constant:
    """A policy that wants the same torques at every step (one row per observation)."""

    def __init__(self, wanted) -> None:
        self.wanted = np.asarray(wanted, dtype=np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        return (self.wanted if obs.ndim == 1 else np.tile(self.wanted, (len(obs), 1))), state


def test_the_lagging_motors_apply_on_average_what_the_policy_wants() -> None:
    """In MuJoCo's first-order motor: the torque at each step's end is the one the wrapper tracks,
    and its average over the step, from where it started under the command, is the wanted one."""
    T = 0.01
    env = gym.make(ENV_ID, motor_time_constant=T)
    obs, _ = env.reset(seed=0, options={"height": 1.8})
    wanted = np.array([0.2, -0.1])
    led = MotorLead.for_env(Constant(wanted), env)
    h, tau_max, d = env.unwrapped.dt, env.unwrapped.params.tau_max, env.unwrapped.data
    assert (led.time_constant, led.control_period) == (T, h)
    start, beta = np.zeros(2), T / h * -math.expm1(-h / T)
    for k in range(4):
        command, _ = led.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(command)
        np.testing.assert_allclose(d.act, led.applied * tau_max, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(command + (start - command) * beta, wanted, rtol=1e-6)
        start = led.applied
    assert abs(command[0]) < 1.0  # not clipped: the average is exact


def test_a_new_drop_starts_the_motors_from_rest_row_by_row() -> None:
    led = MotorLead(Constant([0.3, 0.3]), time_constant=0.01, control_period=0.01)
    obs = np.zeros((3, 32))
    first, _ = led.predict(obs, episode_start=np.ones(3, dtype=bool))
    second, _ = led.predict(obs, episode_start=np.zeros(3, dtype=bool))
    assert not np.allclose(first, second)  # the motors hold part of the first command now
    held = led.applied.copy()
    third, _ = led.predict(obs, episode_start=np.array([False, True, False]))
    np.testing.assert_allclose(third[1], first[1])  # row 1: a new drop, its motors at rest
    going_on = lead_command(np.full(2, 0.3), held[0], 0.01, 0.01)[0]
    np.testing.assert_allclose(third[[0, 2]], [going_on, going_on], rtol=1e-6)  # rows 0, 2 go on


def test_without_a_lag_the_actions_are_the_policys_own() -> None:
    policy = Constant([0.7, -0.4])
    led = MotorLead.for_env(policy, gym.make(ENV_ID))
    for _ in range(3):
        np.testing.assert_array_equal(led.predict(np.zeros(32))[0], policy.wanted)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"time_constant": -0.01, "control_period": 0.01}, r"time_constant must be a finite number of seconds >= 0, got -0.01"),
        ({"time_constant": math.nan, "control_period": 0.01}, r"time_constant .* got nan"),
        ({"time_constant": 0.01, "control_period": 0.0}, r"control_period must be a finite number of seconds > 0, got 0.0"),
    ],
)
def test_bad_data_sheets_are_refused_naming_them(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        MotorLead(Constant([0.0, 0.0]), **kwargs)


def test_the_led_dagger_lands_a_lagging_drop_the_dagger_misses() -> None:
    """Drop 3,000,001 of the robustness table with the motors at ``TwinBody-Robust-v0``'s lag: the
    shipped DAgger misses it, the same network led by the data sheet lands it (``dagger_lead``)."""
    env = gym.make(ENV_ID, motor_time_constant=ROBUST.motor_time_constant)
    plain = POLICIES["dagger"].load(env, None, 1)
    led = POLICIES["dagger_lead"].load(env, None, 1)
    assert isinstance(led, MotorLead) and led.time_constant == ROBUST.motor_time_constant
    assert not run_episode(env, plain, 3_000_001, "dagger").success
    assert run_episode(env, led, 3_000_001, "dagger_lead").success
    robust = POLICIES["sac_lead"].load(gym.make(ROBUST_ENV_ID), None, 1)
    assert robust.time_constant == ROBUST.motor_time_constant


@pytest.mark.parametrize("env_id, same", [(ENV_ID, True), (ROBUST_ENV_ID, False)])
def test_evaluate_reports_the_led_policy_beside_its_own(env_id: str, same: bool, tmp_path) -> None:
    """``evaluate.py --policies dagger,dagger_lead``: the same flights where the motors act at once,
    other flights where they lag."""
    out = tmp_path / "report.json"
    argv = ["--env", env_id, "--policies", "dagger,dagger_lead", "--episodes", "3", "--no-cases", "--no-progress"]
    assert evaluate.main([*argv, "--json", str(out)]) == 0
    drops = json.loads(out.read_text())["drops"]
    energy = {p: [d["energy"] for d in drops if d["policy"] == p] for p in ("dagger", "dagger_lead")}
    assert len(energy["dagger_lead"]) == 3
    assert (energy["dagger"] == energy["dagger_lead"]) is same


def test_behind_lead_action_the_env_gets_the_commands_motor_lead_makes() -> None:
    """``LeadAction`` (training) and ``MotorLead`` (flying) lead alike: a policy of wanted torques
    behind the wrapper sends the lagging env the led policy's commands, from rest at each reset;
    where the motors act at once the wrapper changes no action."""

    class Turning:  # wanted torques that change with the state
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.tanh(3 * np.asarray(observation)[..., Obs.theta_R] + 0.3).astype(np.float32), state

    def commands(env: gym.Env, policy) -> list[np.ndarray]:
        sent, step = [], env.unwrapped.step

        def spy(action):
            sent.append(np.array(action))
            return step(action)

        env.unwrapped.step = spy
        for seed in (5, 6):  # two drops: the second starts the motors from rest again
            obs, _ = env.reset(seed=seed)
            start, done = True, False
            while not done:
                action, _ = policy.predict(obs, episode_start=np.array([start]))
                obs, _, terminated, truncated, _ = env.step(action)
                start, done = False, terminated or truncated
        return sent

    flown = gym.make(ROBUST_ENV_ID)
    led = commands(flown, MotorLead.for_env(Turning(), flown))
    wrapped = LeadAction(gym.make(ROBUST_ENV_ID))
    assert (wrapped.time_constant, wrapped.control_period) == (ROBUST.motor_time_constant, flown.unwrapped.dt)
    behind = commands(wrapped, Turning())
    assert len(led) == len(behind) > 40
    np.testing.assert_array_equal(np.array(led), np.array(behind))
    wanted = Turning().predict(gym.make(ROBUST_ENV_ID).reset(seed=5)[0])[0]
    assert not np.allclose(behind[0], wanted)  # the lag is led: the first command overshoots the wish
    nominal = LeadAction(gym.make(ENV_ID))
    nominal.reset(seed=0)
    assert nominal.action(wanted) is wanted


def test_a_run_trained_in_wanted_torques_is_flown_led(tmp_path) -> None:
    """``train.py --lead-motors``: the config records it, the training env has ``LeadAction`` around
    the bare env, and the model is loaded led by each env's data sheet (and led once: its ``_lead``
    entry is the same policy); without an env to read the data sheet from, loading says so."""
    import train
    from agents.registry import PolicyLoadError, load_sac
    from agents.residual import ResidualAction, ResidualPolicy
    from agents.sac import SACConfig, make_env

    run = tmp_path / "run"
    argv = ["--env", ROBUST_ENV_ID, "--lead-motors", "--timesteps", "200", "--demo-drops", "10"]
    assert train.main([*argv, "--eval-freq", "200", "--eval-episodes", "2", "--out", str(run), "--no-progress"]) == 0
    config = SACConfig.load(run)
    assert config.lead_motors and config.env_id == ROBUST_ENV_ID
    env = make_env(config)
    assert isinstance(env, ResidualAction) and isinstance(env.env, LeadAction) and env.env.time_constant > 0
    robust = gym.make(ROBUST_ENV_ID)
    policy = POLICIES["sac_robust"].load(robust, run / "model.zip", 1)
    assert isinstance(policy, MotorLead) and isinstance(policy.policy, ResidualPolicy)
    assert policy.time_constant == ROBUST.motor_time_constant
    again = POLICIES["sac_robust_lead"].load(robust, run / "model.zip", 1)
    assert isinstance(again, MotorLead) and isinstance(again.policy, ResidualPolicy)  # not led twice
    nominal = POLICIES["sac_robust"].load(gym.make(ENV_ID), run / "model.zip", 1)
    assert nominal.time_constant == 0.0
    goal = make_flat(GOAL_ENV_ID)  # a longer observation: fitted to the model's, and still led once
    action, _ = POLICIES["sac_robust_lead"].load(goal, run / "model.zip", 1).predict(goal.reset(seed=0)[0])
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    with pytest.raises(PolicyLoadError, match=r"model .*model\.zip acts in wanted torques \(lead_motors\)"):
        load_sac(None, run / "model.zip")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"lead_motors": "yes"}, r"lead_motors must be True or False, got 'yes'"),
        ({"lead_motors": True, "demo_solve": True}, r"lead_motors cannot be combined with demo_solve"),
    ],
)
def test_bad_lead_settings_are_refused(kwargs, message) -> None:
    from agents.sac import SACConfig

    with pytest.raises(ValueError, match=message):
        SACConfig(**kwargs)
