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
from agents.sac import SACConfig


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
    assert isinstance(policy, ResidualPolicy) and policy.scale == SACConfig().residual_scale
    obs, _ = gym.make("TwinBody-v0").reset(seed=0)
    action, _ = policy.predict(obs)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    # The one-pass decision is the model's own predict on the base's action, for one observation
    # and a batch (the actor's mean layer moved off its zero start, so the residual is not nil).
    with th.no_grad():
        policy.residual.policy.actor.mu.weight.normal_(0, 1, generator=th.Generator().manual_seed(0))
    batch = np.stack([gym.make("TwinBody-v0").reset(seed=s)[0] for s in range(8)])
    for o in (obs, batch):
        sac, _ = policy.residual.predict(o, deterministic=True)
        assert np.abs(sac).max() > 0.1
        expected = np.clip(policy.base.predict(o)[0] + policy.scale * sac, -1, 1)
        np.testing.assert_allclose(policy.predict(o)[0], expected, atol=1e-6)
        assert policy.predict(o)[0].shape == expected.shape
    stochastic = [policy.predict(batch, deterministic=False)[0] for _ in range(2)]
    assert not np.allclose(*stochastic) and np.all(np.abs(stochastic[0]) <= 1)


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
    plain = demonstrations.collect(SACConfig(demo_drops=6), progress=False, workers=1)
    residual = demonstrations.collect(SACConfig(demo_drops=6, residual_of=str(base_file)), progress=False, workers=1)
    for key in ("obs", "action", "reward", "success"):
        np.testing.assert_array_equal(plain[key], residual[key])
    assert plain["success"][plain["done"]].all()


def test_a_residual_actor_started_at_zero_flies_its_prior_until_the_warmup_ends(base_file: Path, tmp_path: Path) -> None:
    """``residual_log_std`` zeroes the actor's mean and sets its noise; ``actor_warmup`` keeps the
    actor's parameters as they are while the critics learn, then lets them move."""
    import json

    from stable_baselines3 import SAC

    config = SACConfig(
        residual_of=str(base_file), residual_log_std=-3.0, actor_warmup=150, learning_starts=100,
        total_timesteps=400, demo_drops=4, eval_freq=200, eval_episodes=2, checkpoint_freq=200,
    )  # fmt: skip
    config_file = tmp_path / "config.json"
    config_file.write_text(json.dumps(config.to_dict()))
    run = tmp_path / "run"
    assert train.main(["--config", str(config_file), "--out", str(run), "--no-progress"]) == 0
    frozen = SAC.load(run / "checkpoints" / "sac_200_steps.zip")  # 100 updates, actor frozen until 250
    moved = SAC.load(run / "checkpoints" / "sac_400_steps.zip")
    assert frozen.actor.mu.weight.abs().max().item() == 0.0 and frozen.actor.mu.bias.abs().max().item() == 0.0
    np.testing.assert_array_equal(frozen.actor.log_std.bias.detach().numpy(), [-3.0, -3.0])
    assert moved.actor.mu.weight.abs().max().item() > 0.0
    assert not th.equal(moved.actor.latent_pi[0].weight, frozen.actor.latent_pi[0].weight)
    # The critics learned in both periods.
    assert not th.equal(frozen.critic.qf0[0].weight, moved.critic.qf0[0].weight)
    # A deterministic residual of exactly zero: the run's first model flies the prior itself.
    obs, _ = gym.make("TwinBody-v0").reset(seed=3)
    action, _ = frozen.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, [0.0, 0.0])


def test_residual_start_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match=r"residual_log_std must be in \[-20, 2\].*nan"):
        SACConfig(residual_of="dagger", residual_log_std=float("nan"))
    with pytest.raises(ValueError, match="actor_warmup must be an integer >= 0, got -5"):
        SACConfig(actor_warmup=-5)


def test_the_residual_cost_is_paid_in_training_and_by_the_demonstrations(base_file: Path) -> None:
    from agents.residual import ResidualCost
    from agents.sac import make_training_env

    plain = make_training_env(SACConfig(residual_of=str(base_file), residual_cost=0.0))
    costly = make_training_env(SACConfig(residual_of=str(base_file), residual_cost=0.5))
    assert isinstance(costly.env, ResidualCost) and not isinstance(plain.env, ResidualCost)
    plain.reset(seed=2)
    costly.reset(seed=2)
    for action in ([0.0, 0.0], [0.4, -2.0]):  # the second clipped to [0.4, -1] as flown
        r_plain = plain.step(np.array(action))[1]
        r_costly = costly.step(np.array(action))[1]
        assert r_plain - r_costly == pytest.approx(0.5 * (0.4**2 + 1.0) if action[0] else 0.0, abs=1e-9)
    base = load_imitation(str(base_file))
    obs = np.stack([gym.make("TwinBody-v0").reset(seed=s)[0] for s in range(5)])
    action = base.predict(obs)[0] + 0.3 * np.array([0.5, 0.0], dtype=np.float32)
    demos = {"obs": obs, "next_obs": obs, "action": action, "reward": np.ones(5), "done": np.zeros(5)}
    np.testing.assert_allclose(residual_demonstrations(demos, base, 0.3, cost=2.0)["reward"], 1 - 2.0 * 0.25, atol=1e-5)
    with pytest.raises(ValueError, match="residual_cost must be finite and >= 0, got -1"):
        SACConfig(residual_cost=-1.0)


def test_a_residual_run_records_its_prior_and_refuses_another(base_file: Path, tmp_path: Path, capsys) -> None:
    """The run's config holds the prior's SHA-256; a changed prior file is refused on resume and
    when the model is loaded for evaluation, naming the file."""
    import json
    import shutil

    from agents.residual import prior_digest

    prior = tmp_path / "prior.pt"
    shutil.copy(base_file, prior)
    run = tmp_path / "run"
    argv = ["--timesteps", "100", "--demo-drops", "2", "--eval-freq", "100", "--eval-episodes", "1", "--no-progress"]
    assert train.main([*argv, "--residual-of", str(prior), "--out", str(run)]) == 0
    recorded = json.loads((run / "config.json").read_text())["residual_of_sha256"]
    assert recorded == prior_digest(str(prior))
    th.manual_seed(1)
    DAggerPolicy(np.zeros(FEATURES), np.ones(FEATURES), [16], {}).save(prior)  # another prior, same name
    capsys.readouterr()
    assert train.main(["--resume", str(run), "--timesteps", "200", "--no-progress"]) == 2
    assert f"imitation policy {prior} has changed since the residual was trained on it" in capsys.readouterr().err
    with pytest.raises(evaluate.UsageError, match="has changed since the residual was trained"):
        evaluate.load_sac(run / "model.zip")
