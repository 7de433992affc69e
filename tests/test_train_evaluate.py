"""train.py, evaluate.py and the SAC set-up: API contracts, resume, interruption and the error paths.

Tiny step counts only: learning quality is measured in bench/, not here.
"""

from __future__ import annotations

import functools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import evaluate
import train
from agents import demonstrations
from agents.evaluation import wilson_interval
from agents.replay import DemoReplayBuffer, add_to_buffer
from agents.sac import PRETRAINED_MODEL, FixedDrops, SACConfig, TrainingReward
from twinbody_gym.goals import GOAL_KINDS
from twinbody_gym.observation import Obs

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--eval-freq", "150", "--eval-episodes", "2", "--demo-drops", "0", "--no-progress"]


def train_config(config: SACConfig, tmp_path: Path) -> Path:
    """``train.py --config`` of ``config`` into ``tmp_path/run``; returns the run folder."""
    (tmp_path / "cfg").mkdir()
    config.save(tmp_path / "cfg")
    run = tmp_path / "run"
    assert train.main(["--config", str(tmp_path / "cfg" / "config.json"), "--out", str(run), "--no-progress"]) == 0
    return run


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    """A 300-step train.py run (no gradient step yet: learning starts later)."""
    run = tmp_path_factory.mktemp("train") / "run"
    assert train.main(["--timesteps", "300", "--out", str(run), *TINY]) == 0
    return run


def test_short_run_writes_everything(short_run: Path) -> None:
    files = ("model.zip", "config.json", "final_eval.json", "eval/evaluations.npz", "checkpoints/sac_300_steps.zip")
    for name in files:
        assert (short_run / name).is_file(), name
    assert list((short_run / "checkpoints").glob("sac_replay_buffer_*_steps.pkl"))
    assert any((short_run / "tb").rglob("events.out.tfevents.*"))
    config = SACConfig.load(short_run)
    assert config.total_timesteps == 300 and config.eval_episodes == 2
    assert json.loads((short_run / "final_eval.json").read_text())["episodes"] == 2
    lines = (short_run / "0.monitor.csv").read_text().splitlines()
    assert "is_success" in lines[1] and len(lines) > 3  # header, column names, episodes


def test_evaluate_loads_the_trained_model(short_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "report.json"
    argv = ["--model", str(short_run / "model.zip"), "--policies", "sac,zero,random", "--episodes", "6", "--seed", "5"]
    assert evaluate.main([*argv, "--json", str(out), "--no-progress", "--plots", str(tmp_path / "fig")]) == 0
    report = json.loads(out.read_text())
    assert {"env", "seed", "episodes", "model", "policies", "drops", "cases"} <= set(report)
    assert report["env"] == "TwinBody-v0" and report["seed"] == 5 and report["episodes"] == 6
    keys = {
        "success_rate", "success_ci95", "episodes", "energy_mean", "energy_ratio_to_expert",
        "orientation_error_deg_median", "orientation_error_deg_p95", "max_rate_median", "decision_time_ms_mean",
    }  # fmt: skip
    for name in ("sac", "zero", "random"):
        stats = report["policies"][name]
        assert keys <= set(stats)
        records = [d for d in report["drops"] if d["policy"] == name]
        assert [d["seed"] for d in records] == list(range(5, 11))
        assert stats["success_rate"] == pytest.approx(np.mean([d["success"] for d in records]))
        lo, hi = stats["success_ci95"]
        assert 0 <= lo <= stats["success_rate"] <= hi <= 1
        assert stats["energy_ratio_to_expert"] is None  # no expert in this report
    assert report["policies"]["zero"]["energy_mean"] == 0.0
    assert report["policies"]["random"]["energy_mean"] > 0.0
    assert set(report["cases"]) == {"case1", "case2"}
    for name in ("success_energy.png", "case1.png", "case2.png"):
        assert (tmp_path / "fig" / name).stat().st_size > 10_000


def test_every_policy_meets_the_same_drops(short_run: Path, tmp_path: Path) -> None:
    """The zero-torque drop is fixed by the seed: two reports of it agree exactly."""
    outs = [tmp_path / "a.json", tmp_path / "b.json"]
    for policies, out in zip(("zero", "random,zero"), outs):
        argv = f"--policies {policies} --episodes 3 --seed 7 --no-cases --no-progress --json".split()
        assert evaluate.main([*argv, str(out)]) == 0
    a, b = ([d for d in json.loads(o.read_text())["drops"] if d["policy"] == "zero"] for o in outs)
    for x, y in zip(a, b):
        assert x["orientation_error_deg"] == y["orientation_error_deg"]
        assert x["landing_time"] == y["landing_time"]


def test_evaluate_on_the_goal_env_reports_by_goal_kind(tmp_path: Path) -> None:
    """The shipped DAgger (trained on TwinBody-v0's layout) flies the goal env's flat observation."""
    out = tmp_path / "goal.json"
    argv = ["--env", "TwinBody-Goal-v0", "--policies", "zero,dagger", "--episodes", "8", "--no-cases", "--no-progress"]
    assert evaluate.main([*argv, "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    kinds = {d["goal_kind"] for d in report["drops"] if d["policy"] == "zero"}
    assert kinds <= set(GOAL_KINDS) and len(kinds) >= 2
    assert set(report["by_goal_kind"]) == kinds
    for kind, by_policy in report["by_goal_kind"].items():
        drops = [d for d in report["drops"] if d["policy"] == "dagger" and d["goal_kind"] == kind]
        assert by_policy["dagger"]["episodes"] == len(drops)
        assert by_policy["dagger"]["successes"] == sum(d["success"] for d in drops)


def test_resume_continues_the_step_count(short_run: Path, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(short_run, run)
    assert train.main(["--resume", str(run), "--timesteps", "450", "--no-progress"]) == 0
    from stable_baselines3 import SAC

    assert SAC.load(run / "model.zip").num_timesteps == 450
    assert (run / "checkpoints" / "sac_450_steps.zip").is_file()
    # Only the newest replay buffer is kept; the evaluations before the resume survive.
    assert [p.name for p in (run / "checkpoints").glob("*.pkl")] == ["sac_replay_buffer_450_steps.pkl"]
    timesteps = np.load(run / "eval" / "evaluations.npz")["timesteps"]
    assert list(timesteps) == [150, 300, 450]
    landing = np.load(run / "eval" / "landing.npz")
    assert list(landing["timesteps"]) == [150, 300, 450]
    assert np.all(np.diff(landing["wall_time"]) > 0)
    assert landing["success"].shape == landing["energy"].shape == (3, 2)
    assert np.all(landing["energy"] >= 0)
    assert SACConfig.load(run).total_timesteps == 450


def test_ctrl_c_saves_and_resumes(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "train.py"), "--timesteps", "100000", "--out", str(run), *TINY]
    # A shell's background job inherits SIGINT ignored, and Python then keeps it ignored: restore
    # the default in the child so that this test means the same wherever it is started.
    restore = functools.partial(signal.signal, signal.SIGINT, signal.SIG_DFL)
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=restore
    )
    monitor = run / "0.monitor.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (monitor.exists() and len(monitor.read_text().splitlines()) > 6):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "--resume" in out
    _, buffer, steps = train.latest_checkpoint(run)
    assert steps > 0 and buffer is not None and buffer.is_file()


def test_train_errors_exit_2(tmp_path: Path, short_run: Path, capsys) -> None:
    assert train.main(["--resume", str(tmp_path / "nowhere")]) == 2
    assert f"config file not found: {tmp_path / 'nowhere' / 'config.json'}" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert train.main(["--config", str(tmp_path / "bad.json")]) == 2
    assert "bad.json is not JSON" in capsys.readouterr().err
    assert train.main(["--out", str(short_run), "--timesteps", "10"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert train.main(["--env", "NoSuchEnv-v9"]) == 2
    assert "NoSuchEnv-v9" in capsys.readouterr().err
    assert train.main(["--resume", str(short_run), "--seed", "3"]) == 2
    assert "only --timesteps" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--model", "missing/model.zip", "--policies", "sac"], "model file not found: missing/model.zip"),
        (["--policies", "sac,cat"], "unknown policy 'cat'"),
        (["--env", "NoSuchEnv-v9", "--policies", "zero"], "unknown env id 'NoSuchEnv-v9'"),
        (["--episodes", "0", "--policies", "zero"], "--episodes must be >= 1"),
        (["--bc-model", "missing/bc.pt", "--policies", "bc"], "BC model missing/bc.pt does not exist"),
        (["--dagger-model", "missing/d.pt", "--policies", "dagger"], "DAgger model missing/d.pt does not exist"),
        # The wrappers of a policy fly the file its option names (agents.registry.PolicyEntry.file_of).
        (["--dagger-model", "missing/d.pt", "--policies", "dagger_lead"], "DAgger model missing/d.pt does not exist"),
        (["--dagger-model", "missing/d.pt", "--policies", "dagger_aimed"], "DAgger model missing/d.pt does not exist"),
        (["--sac-robust-model", "missing/r.zip", "--policies", "sac_robust_lead"], "model file not found: missing/r.zip"),
        (
            ["--dagger-model", "agents/pretrained/bc_TwinBody-v0.pt", "--policies", "dagger"],
            "agents/pretrained/bc_TwinBody-v0.pt holds neither a DAgger nor a DAgger ensemble model",
        ),
    ],
)
def test_evaluate_errors_exit_2(argv: list[str], message: str, capsys) -> None:
    assert evaluate.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("policy, option", [("sac_robust_lead", "--sac-robust-model"), ("dagger_lead", "--dagger-model")])
def test_a_bad_file_of_a_policy_built_per_env_fails_before_the_expert_flies(policy, option, monkeypatch, capsys) -> None:
    """The expert flies first and takes minutes: a missing file of a policy built per env (a led
    policy) is reported before it is built."""
    import dataclasses

    from agents.registry import POLICIES

    def no_expert(*args, **kwargs):
        raise AssertionError("the expert was built before the bad file was reported")

    monkeypatch.setitem(POLICIES, "expert", dataclasses.replace(POLICIES["expert"], load=no_expert))
    assert evaluate.main([option, "missing/file", "--policies", f"expert,{policy}", "--episodes", "1", "--no-cases"]) == 2
    assert "missing/file" in capsys.readouterr().err


def test_the_default_report_is_the_readme_table_and_every_policy_can_be_asked_for() -> None:
    from agents.registry import POLICIES

    default = evaluate.check_args(evaluate.parse_args([]))
    assert default == ["sac", "dagger", "expert", "bc", "zero", "random"]  # the committed report's rows
    report = json.loads((Path(__file__).resolve().parents[1] / "docs" / "report" / "report.json").read_text())
    assert list(report["policies"]) == default
    assert evaluate.check_args(evaluate.parse_args(["--policies", ",".join(POLICIES)])) == list(POLICIES)


def test_unreadable_model_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip file")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), "--model", str(bad), "--policies", "sac"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith(f"evaluate.py: error: cannot read model file {bad}")
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_shipped_policy_loads_and_acts() -> None:
    from stable_baselines3 import SAC

    assert PRETRAINED_MODEL.is_file()
    model = SAC.load(PRETRAINED_MODEL, device="cpu")
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    assert model.observation_space == env.observation_space


def test_shipped_policy_was_trained_with_the_default_configuration() -> None:
    """One source of truth: changing a default without retraining the shipped policy fails here."""
    import dataclasses

    from agents.residual import prior_digest

    shipped = SACConfig.read(PRETRAINED_MODEL.with_suffix(".config.json"))
    assert dataclasses.replace(shipped, residual_of_sha256=None) == SACConfig()
    # ... and on the DAgger policy shipped beside it: a new DAgger without a retrained SAC fails here.
    assert shipped.residual_of == "dagger" and shipped.residual_of_sha256 == prior_digest("dagger")


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)


def test_fixed_drops_repeat() -> None:
    env = FixedDrops(gym.make("TwinBody-v0"), [3, 4])
    first = [env.reset()[0] for _ in range(4)]
    np.testing.assert_array_equal(first[0], first[2])
    np.testing.assert_array_equal(first[1], first[3])
    assert not np.array_equal(first[0], first[1])
    np.testing.assert_array_equal(first[0], gym.make("TwinBody-v0").reset(seed=3)[0])


def test_config_round_trip_and_errors(tmp_path: Path) -> None:
    config = SACConfig(total_timesteps=1234, seed=7)
    config.save(tmp_path)
    assert SACConfig.load(tmp_path) == config
    with pytest.raises(ValueError, match="unknown SACConfig fields"):
        SACConfig.from_dict({"learning_rat": 1e-3})
    with pytest.raises(ValueError, match="total_timesteps must be a positive integer, got 0"):
        SACConfig(total_timesteps=0)
    with pytest.raises(ValueError, match="gamma"):
        SACConfig(gamma=1.5)
    with pytest.raises(ValueError, match="algo must be one of sac, tqc, crossq, got 'ppo'"):
        SACConfig(algo="ppo")
    with pytest.raises(ValueError, match=r"critic_layer_norm is for algo 'sac'.*set critic_layer_norm=False"):
        SACConfig(algo="tqc")


def test_rl_zoo3_trains_and_enjoys_the_env(tmp_path: Path) -> None:
    """The command researchers use: ``python -m rl_zoo3.train --algo sac --env TwinBody-v0 ...``."""
    pytest.importorskip("rl_zoo3")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", "TwinBody-v0"]
    cmd += ["--gym-packages", "twinbody_gym", "-n", "2000", "-f", str(tmp_path)]
    # One torch thread: with more, OpenMP's busy-waiting on a loaded 2-core machine slows it down many times.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert list(tmp_path.rglob("TwinBody-v0.zip"))
    # And the zoo's enjoy on what it trained (it imports `requests`, which the zoo extra installs).
    cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "sac", "--env", "TwinBody-v0", "--gym-packages"]
    cmd += ["twinbody_gym", "-f", str(tmp_path), "--no-render", "-n", "100"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_training_reward_shaping_telescopes() -> None:
    """With γ = 1 the shaping terms of an episode sum to w·e(s0): the env's optimum is unchanged."""
    w = 3.0
    env = gym.make("TwinBody-v0")
    shaped = TrainingReward(gym.make("TwinBody-v0"), shaping_weight=w, success_bonus=0.0, gamma=1.0)
    obs, _ = env.reset(seed=11)
    shaped.reset(seed=11)
    e0 = env.unwrapped.target.orientation_error(obs[Obs.R_L].reshape(3, 3))
    total = 0.0
    rng = np.random.default_rng(0)
    for _ in range(300):
        action = rng.uniform(-1, 1, 2)
        _, r, terminated, _, _ = env.step(action)
        _, r_shaped, terminated_shaped, _, _ = shaped.step(action)
        assert terminated == terminated_shaped
        total += r_shaped - r
        if terminated:
            break
    assert terminated and e0 > 0.1
    assert total == pytest.approx(w * e0, rel=1e-9)


def test_success_bonus_only_on_success() -> None:
    """The bonus comes on the landing step of a successful landing (the expert's Case 1), never otherwise."""
    from twinbody_gym.expert import ExpertPolicy

    bonus = 7.0
    for policy_name in ("zero", "expert"):
        env = gym.make("TwinBody-Case1-v0")
        shaped = TrainingReward(gym.make("TwinBody-Case1-v0"), 0.0, bonus, 0.99)
        obs, _ = env.reset(seed=0)
        shaped.reset(seed=0)
        expert = ExpertPolicy.for_env(env) if policy_name == "expert" else None
        while True:
            action = expert.predict(obs)[0] if expert else np.zeros(2)
            obs, r, terminated, _, info = env.step(action)
            _, r_shaped, _, _, _ = shaped.step(action)
            if terminated:
                break
            assert r_shaped == r
        assert info["is_success"] == (policy_name == "expert")
        assert r_shaped - r == pytest.approx(bonus if info["is_success"] else 0.0)


def test_expert_demonstrations_fill_the_buffer(tmp_path: Path) -> None:
    """Case 1, solved (demo_solve): one expert landing, saved once, added to 1- and 2-env buffers
    episode by episode."""
    from stable_baselines3.common.buffers import ReplayBuffer

    config = SACConfig(env_id="TwinBody-Case1-v0", demo_drops=1, demo_solve=True)
    demos = demonstrations.load_or_collect(config, tmp_path, progress=False)
    n = len(demos["reward"])
    assert (tmp_path / demonstrations.DEMO_FILE).is_file()
    assert demos["success"][-1] and demos["done"][-1] and not demos["done"][:-1].any()
    assert demos["obs"].shape == (n, 32) and demos["action"].shape == (n, 2)
    np.testing.assert_array_equal(demos["obs"][1:], demos["next_obs"][:-1])
    env = gym.make("TwinBody-Case1-v0")
    one = ReplayBuffer(100, env.observation_space, env.action_space, n_envs=1)
    assert add_to_buffer(one, demos) == n and one.pos == n
    np.testing.assert_array_equal(one.observations[:n, 0], demos["obs"])
    # Two envs, two episodes: one whole episode per env column, in order.
    two_episodes = {k: np.concatenate([v, v]) for k, v in demos.items() if k != "seconds"}
    two = ReplayBuffer(400, env.observation_space, env.action_space, n_envs=2)
    assert add_to_buffer(two, two_episodes) == 2 * n and two.pos == n
    np.testing.assert_array_equal(two.observations[:n, 1], demos["obs"])
    np.testing.assert_array_equal(two.dones[:n, 0], demos["done"])
    again = demonstrations.load_or_collect(config, tmp_path, progress=False)  # read back, not solved again
    np.testing.assert_array_equal(again["action"], demos["action"])
    with pytest.raises(ValueError, match="collected with another configuration"):
        other = SACConfig(env_id="TwinBody-Case1-v0", demo_drops=1, demo_solve=True, success_bonus=1.0)
        demonstrations.load_or_collect(other, tmp_path)


def test_same_seed_same_training(tmp_path: Path) -> None:
    """Two runs of one configuration and seed, with gradient updates, end with identical weights."""
    from stable_baselines3 import SAC

    config = SACConfig(total_timesteps=400, learning_starts=200, batch_size=32, net_arch=[16, 16], demo_drops=0)
    (tmp_path / "cfg").mkdir()
    config.save(tmp_path / "cfg")
    params = []
    for name, seed in (("a", "0"), ("b", "0"), ("c", "1")):
        argv = ["--config", str(tmp_path / "cfg" / "config.json"), "--out", str(tmp_path / name), "--seed", seed]
        assert train.main([*argv, *TINY]) == 0
        params.append(SAC.load(tmp_path / name / "model.zip").policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        assert params[0][key].equal(params[1][key]), key
    assert not all(params[0][key].equal(params[2][key]) for key in params[0])  # another seed, another run
    first = np.load(tmp_path / "a" / "eval" / "landing.npz")["energy"]
    np.testing.assert_array_equal(first, np.load(tmp_path / "b" / "eval" / "landing.npz")["energy"])


def test_every_evaluation_flies_the_same_drops(short_run: Path) -> None:
    # SB3's evaluate_policy resets n + 1 times for n episodes; without a rewind the second
    # evaluation would start one drop later. Before learning starts the policy does not change.
    landing = np.load(short_run / "eval" / "landing.npz")
    assert list(landing["timesteps"]) == [150, 300]
    np.testing.assert_array_equal(landing["energy"][0], landing["energy"][1])
    assert (short_run / "eval" / "best_model.zip").is_file()  # the best by success rate


def test_env_kwargs_may_change_the_reward_only() -> None:
    with pytest.raises(
        ValueError, match=r"env_kwargs may set the reward's weights and the control frequency only .* got \['tau_max'\]"
    ):
        SACConfig(env_kwargs={"tau_max": 1e-2})
    SACConfig(env_kwargs={"orientation_weight": 3.0, "energy_weight": [1.0, 1.0], "control_frequency": 50})


def test_the_default_training_path_mixes_demonstrations_and_resumes_with_them(tmp_path: Path) -> None:
    """demo_fraction > 0 (the default): a DemoReplayBuffer, half of each batch from the expert's
    landing, kept through a resume (the demonstrations are not solved again)."""
    from stable_baselines3 import SAC

    config = SACConfig(
        total_timesteps=300, learning_starts=100, batch_size=16, net_arch=[16, 16],
        demo_drops=4, eval_freq=150, eval_episodes=1, checkpoint_freq=150, residual_of=None,
    )  # fmt: skip
    run = train_config(config, tmp_path)
    demos = np.load(run / demonstrations.DEMO_FILE)
    solved_at = (run / demonstrations.DEMO_FILE).stat().st_mtime_ns

    def buffer_of(steps: int) -> DemoReplayBuffer:
        model = SAC.load(run / "checkpoints" / f"sac_{steps}_steps.zip")
        model.load_replay_buffer(run / "checkpoints" / f"sac_replay_buffer_{steps}_steps.pkl")
        return model.replay_buffer

    buffer = buffer_of(300)
    assert isinstance(buffer, DemoReplayBuffer) and buffer.demos.size() == len(demos["reward"])
    batch = buffer.sample(16)
    demo_rows = {row.tobytes() for row in demos["obs"].astype(np.float32)}
    from_demos = [row.numpy().astype(np.float32).tobytes() in demo_rows for row in batch.observations]
    assert all(from_demos[:8])  # demo_fraction 0.5: the first half of every batch
    assert train.main(["--resume", str(run), "--timesteps", "450", "--no-progress"]) == 0
    assert (run / demonstrations.DEMO_FILE).stat().st_mtime_ns == solved_at
    assert buffer_of(450).demos.size() == len(demos["reward"])


def test_the_best_model_is_chosen_by_success_and_survives_a_resume(short_run: Path) -> None:
    drops = train.make_eval_env(SACConfig.load(short_run))
    evaluation = train.LandingEval(drops, drops=drops, best_path=short_run / "eval" / "best_model.zip")
    assert evaluation.best_success == -1.0  # nothing evaluated yet: the first evaluation is the best
    evaluation.restore(short_run / "eval")
    landing = np.load(short_run / "eval" / "landing.npz")
    assert evaluation.best_success == max(float(np.mean(s)) for s in landing["success"])


def test_demonstrations_are_the_library_plans_flown_without_a_solve(tmp_path: Path, monkeypatch) -> None:
    """The default source: the solved drops among the library's first demo_drops, each flown from
    its stored plan (no NLP is set up), landing as the library says."""
    from twinbody_gym.library import DEFAULT_LIBRARY, PlanLibrary
    from twinbody_gym.ocp import LandingOCP

    def no_solve(*args, **kwargs):
        raise AssertionError("a library drop was solved again")

    monkeypatch.setattr(LandingOCP, "attempt", no_solve)
    config = SACConfig(demo_drops=8)
    rows = PlanLibrary.load(DEFAULT_LIBRARY).rows
    first = np.argsort(rows["seed"])[:8]
    solved = [int(rows["seed"][i]) for i in first if rows["status"][i] in ("optimal", "feasible")]
    seeds = demonstrations.library_seeds(config)
    assert seeds == solved and 3 <= len(seeds) < 8  # the shipped library's first 8 hold unsolved drops too
    demos = demonstrations.collect(config, progress=False, workers=1)
    ends = np.flatnonzero(demos["done"])
    assert len(ends) == len(seeds) and demos["success"][ends].all()
    starts = np.r_[0, ends[:-1] + 1]
    env = train.make_training_env(config)
    for seed, start in zip(seeds, starts):
        np.testing.assert_array_equal(demos["obs"][start], env.reset(seed=seed)[0])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--demo-library", "missing.npz"], r"plan library missing\.npz does not exist"),
        (["--env", "TwinBody-Case1-v0"], r"plans_TwinBody-v0\.npz holds drops of TwinBody-v0, not of TwinBody-Case1-v0"),
        (["--demo-library", "OTHER"], r"was solved for tau_max="),
    ],
)
def test_a_missing_or_mismatched_demo_library_is_one_line_and_exit_2(
    tmp_path: Path, argv: list[str], message: str, capsys
) -> None:
    from twinbody_gym.library import DEFAULT_LIBRARY, PlanLibrary

    if "OTHER" in argv:  # the shipped library, said to be solved for other physics
        library = PlanLibrary.load(DEFAULT_LIBRARY)
        library.header["params"]["tau_max"] *= 2
        library.save(tmp_path / "other.npz")
        argv = ["--demo-library", str(tmp_path / "other.npz")]
    assert train.main([*argv, "--timesteps", "10", "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("train.py: error: ")
    assert re.search(message, err), err
    assert not (tmp_path / "run").exists()


def test_clearance_shaping_is_potential_based() -> None:
    """Over an episode the shaping adds Φ(s0) (orientation and clearance terms) and nothing else:
    zero torque on a drop that lands on the R-body, whose clearance potential is not zero."""
    shaped = TrainingReward(gym.make("TwinBody-v0"), 10.0, 0.0, 0.99, 0.0, clearance_weight=2.0)
    plain = TrainingReward(gym.make("TwinBody-v0"), 10.0, 0.0, 0.99, 0.0)
    for seed in range(40):
        shaped.reset(seed=seed)
        plain.reset(seed=seed)
        if shaped.potential > plain.potential:  # the R-body starts below the L-body's lowest point
            break
    else:
        pytest.fail("no drop among 40 starts with the R-body below the L-body")
    clearance_phi0 = shaped.potential - plain.potential
    discounted, terminated, t = 0.0, False, 0
    while not terminated:
        _, r_shaped, terminated, _, _ = shaped.step(np.zeros(2))
        _, r_plain, _, _, _ = plain.step(np.zeros(2))
        discounted += 0.99**t * (r_shaped - r_plain)
        t += 1
    assert discounted == pytest.approx(clearance_phi0, rel=1e-9)  # Σ γ^t (Φ(s_t) - γΦ(s_t+1)) = Φ(s_0)


@pytest.mark.parametrize("algo", ["tqc", "crossq"])
def test_tqc_and_crossq_train_and_resume(tmp_path: Path, algo: str) -> None:
    config = SACConfig(
        algo=algo, critic_layer_norm=False, total_timesteps=200, learning_starts=100, batch_size=16, net_arch=[16, 16],
        demo_drops=2, eval_freq=100, eval_episodes=1, checkpoint_freq=100,
    )  # fmt: skip
    run = train_config(config, tmp_path)
    assert train.main(["--resume", str(run), "--timesteps", "300", "--no-progress"]) == 0
    from agents.models import ALGO_CLASSES

    model = ALGO_CLASSES[algo].load(run / "model.zip")
    assert type(model).__name__.lower() == algo and model.num_timesteps == 300


def test_layer_norm_critics_and_behaviour_cloning(tmp_path: Path) -> None:
    """critic_layer_norm puts a LayerNorm after every hidden layer of both critics (and survives
    save/load); bc_epochs moves the actor's action toward the expert's on the demonstrations."""
    from torch import nn

    from agents.models import load_model, make_model, pretrain_actor

    config = SACConfig(critic_layer_norm=True, net_arch=[32, 32], demo_drops=4)
    env = train.make_training_env(config)
    model = make_model(config, env)
    for q_net in model.critic.q_networks + model.critic_target.q_networks:
        kinds = [type(m) for m in q_net]
        assert kinds.count(nn.LayerNorm) == 2 and kinds.index(nn.LayerNorm) == 1
    model.save(tmp_path / "m.zip")
    loaded = load_model(config, tmp_path / "m.zip")
    assert sum(isinstance(m, nn.LayerNorm) for m in loaded.critic.modules()) == 4

    demos = demonstrations.collect(config, progress=False, workers=1)

    def mse() -> float:
        actions, _ = model.predict(demos["obs"], deterministic=True)
        return float(np.mean((actions - np.clip(demos["action"], -1, 1)) ** 2))

    before = mse()
    losses = pretrain_actor(model, demos, epochs=20)
    assert losses[-1] < losses[0] and mse() < 0.5 * before


def test_the_yaw_invariant_policy_ignores_a_turn_about_the_vertical() -> None:
    """A face target: the same action for a drop and its copy turned about the vertical (and
    different actions for another tilt); an orientation target: the whole observation counts."""
    import torch as th

    from agents.models import YawInvariantExtractor, make_model
    from twinbody_gym import posture

    config = SACConfig(yaw_invariant=True, net_arch=[16, 16], demo_drops=0)
    model = make_model(config, train.make_training_env(config))
    obs, _ = gym.make("TwinBody-v0").reset(seed=1)
    turned, tilted = obs.copy(), obs.copy()
    turned[Obs.R_L] = (posture.rotation_from_vector([0, 0, 0.7]) @ obs[Obs.R_L].reshape(3, 3)).ravel()
    tilted[Obs.R_L] = (posture.rotation_from_vector([0.7, 0, 0]) @ obs[Obs.R_L].reshape(3, 3)).ravel()
    actions = model.predict(np.stack([obs, turned, tilted]), deterministic=True)[0]
    np.testing.assert_array_equal(actions[0], actions[1])
    assert not np.allclose(actions[0], actions[2])
    case1, _ = gym.make("TwinBody-Case1-v0").reset()
    extractor = YawInvariantExtractor(model.observation_space)
    np.testing.assert_array_equal(
        extractor(th.as_tensor(case1[None], dtype=th.float32))[0].numpy(), case1.astype(np.float32)
    )


def test_a_parallel_worker_of_evaluate_flies_with_one_torch_thread():
    # Two workers on two cores with a torch thread pool each slow each other several-fold.
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        records = evaluate.fly("zero", None, "TwinBody-v0", 1, [0])
        assert len(records) == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
