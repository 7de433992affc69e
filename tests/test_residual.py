"""SAC as a residual on an imitation policy: the wrapper, the demonstrations, train.py and evaluate.py."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import evaluate
import train
from agents.dagger import FEATURES, DAggerPolicy
from agents.residual import ResidualAction, ResidualPolicy, load_imitation, residual_demonstrations


@pytest.fixture(scope="module")
def base_file(tmp_path_factory) -> Path:
    th.manual_seed(0)
    policy = DAggerPolicy(np.zeros(FEATURES), np.ones(FEATURES), [16], {})
    path = tmp_path_factory.mktemp("base") / "dagger.pt"
    policy.save(path)
    return path


def test_a_zero_residual_flies_the_base_policy(base_file: Path) -> None:
    base = load_imitation(str(base_file))
    plain, wrapped = gym.make("TwinBody-v0"), ResidualAction(gym.make("TwinBody-v0"), base, 0.3)
    obs_a, _ = plain.reset(seed=4)
    obs_b, _ = wrapped.reset(seed=4)
    for _ in range(20):
        obs_a, *_ = plain.step(base.predict(obs_a)[0])
        obs_b, *_ = wrapped.step(np.zeros(2))
        np.testing.assert_array_equal(obs_a, obs_b)
    # A residual moves the action by scale times itself, within the box.
    tau_before = wrapped.unwrapped.data.ctrl.copy()
    base_action = base.predict(obs_b)[0]
    wrapped.step(np.array([1.0, -1.0]))
    expected = np.clip(base_action + 0.3 * np.array([1.0, -1.0]), -1, 1) * wrapped.unwrapped.params.tau_max
    assert not np.allclose(tau_before, expected)
    np.testing.assert_allclose(wrapped.unwrapped.data.ctrl, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="action must be finite"):
        wrapped.step(np.array([np.nan, 0.0]))


def test_residual_demonstrations_fly_the_experts_action(base_file: Path) -> None:
    base = load_imitation(str(base_file))
    rng = np.random.default_rng(0)
    obs = np.stack([gym.make("TwinBody-v0").reset(seed=s)[0] for s in range(40)])
    action = rng.uniform(-1, 1, size=(40, 2)).astype(np.float32)
    demos = {"obs": obs, "next_obs": obs, "action": action, "reward": np.zeros(40), "done": np.zeros(40)}
    out = residual_demonstrations(demos, base, 0.3)
    inside = np.all(np.abs(action - base.predict(obs)[0]) <= 0.3, axis=1)
    assert 0 < inside.sum() < 40 and len(out["obs"]) == len(out["reward"]) == inside.sum()
    np.testing.assert_allclose(base.predict(out["obs"])[0] + 0.3 * out["action"], action[inside], atol=1e-6)


def test_train_and_evaluate_a_residual_run(base_file: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    argv = ["--timesteps", "200", "--demo-drops", "10", "--eval-freq", "200", "--eval-episodes", "3"]
    assert train.main([*argv, "--residual-of", str(base_file), "--out", str(run), "--no-progress"]) == 0
    policy = evaluate.load_sac(run / "model.zip")
    assert isinstance(policy, ResidualPolicy) and policy.scale == 0.3
    obs, _ = gym.make("TwinBody-v0").reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_a_missing_imitation_policy_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    argv = ["--timesteps", "10", "--residual-of", "missing.pt", "--out", str(tmp_path / "run"), "--no-progress"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == "train.py: error: DAgger model missing.pt does not exist", err
    assert not (tmp_path / "run").exists()


def test_the_demonstrations_of_a_residual_run_are_the_experts_own_flights(base_file: Path) -> None:
    """They are flown without the residual wrapper (the expert's actions are torques, not
    residuals) and converted afterwards: the same flights as for a plain run."""
    from agents import demonstrations
    from agents.sac import SACConfig

    plain = demonstrations.collect(SACConfig(demo_drops=6), progress=False, workers=1)
    residual = demonstrations.collect(SACConfig(demo_drops=6, residual_of=str(base_file)), progress=False, workers=1)
    for key in ("obs", "action", "reward", "success"):
        np.testing.assert_array_equal(plain[key], residual[key])
    assert plain["success"][plain["done"]].all()
