"""The expert's Minari dataset and the behaviour-cloning baseline."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("minari")

import agents.dataset as ds
from agents.bc import BCPolicy, train
from twinbody_gym.library import DEFAULT_LIBRARY, LIBRARY_SEED_BASE, PlanLibrary

TEST_ID = "twinbody/TwinBody-v0/test-v0"


@pytest.fixture(scope="module")
def datasets_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        ds.build(TEST_ID, episodes=3, workers=1, progress=False)
        yield root


def test_the_dataset_loads_and_replays_in_a_fresh_process(datasets_root):
    # A new interpreter: load, recover the env from the stored spec, replay episode 0's actions
    # open-loop from its drop, and compare the observations.
    code = f"""
import json, numpy as np, minari
d = minari.load_dataset({TEST_ID!r})
env = d.recover_environment()
ep = next(d.iterate_episodes([0]))
seed = list(d.storage.get_episode_metadata([0]))[0]["seed"]
obs, _ = env.reset(seed=seed)
err = [float(np.abs(obs - ep.observations[0]).max())]
for a in ep.actions:
    obs, r, term, trunc, info = env.step(a)
    err.append(float(np.abs(obs - ep.observations[len(err)]).max()))
meta = d.storage.metadata
print(json.dumps({{"seed": seed, "err": max(err), "term": bool(term), "steps": len(ep.actions),
                   "success": bool(info["is_success"]), "stored": bool(ep.infos["is_success"][-1]),
                   "episodes": d.total_episodes, "author": sorted(meta["author"]), "algo": meta["algorithm_name"],
                   "permalink": meta["code_permalink"], "params": json.loads(meta["twinbody_params"])["tau_max"]}}))
"""
    env = {"MINARI_DATASETS_PATH": str(datasets_root), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    assert (
        r["seed"] == library.solved_seeds()[0] >= LIBRARY_SEED_BASE and r["episodes"] == 3
    )  # the first solved library drop
    assert r["err"] < 1e-9 and r["term"] and r["success"] == r["stored"]
    assert r["author"] and "optimal control" in r["algo"] and r["permalink"].startswith("https://")
    assert r["params"] == gym.make("TwinBody-v0").unwrapped.params.tau_max


def test_a_dataset_of_other_physics_or_a_missing_id_is_refused(datasets_root, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets_root))
    with pytest.raises(ValueError, match=r"was made with tau_max=0\.005; this env has tau_max=0\.01"):
        ds.load(TEST_ID, gym.make("TwinBody-v0", tau_max=1e-2))
    with pytest.raises(ValueError, match=r"no local Minari dataset 'twinbody/TwinBody-v0/nothing-v0'"):
        ds.load("twinbody/TwinBody-v0/nothing-v0")
    with pytest.raises(FileExistsError, match="exists"):
        ds.build(TEST_ID, episodes=1, workers=1, progress=False)


def test_behaviour_cloning_fits_the_expert_and_round_trips(datasets_root, monkeypatch, tmp_path):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets_root))
    policy, record = train(TEST_ID, hidden=(32, 32), epochs=30, progress=False)
    assert record["validation_steps"] == 0 and np.isfinite(record["validation_mse"]) and record["train_steps"] > 50
    path = tmp_path / "bc.pt"
    policy.save(path)
    loaded = BCPolicy.load(path)
    obs = gym.make("TwinBody-v0").reset(seed=0)[0]
    a, _ = loaded.predict(obs)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    np.testing.assert_array_equal(a, policy.predict(obs)[0])
    batch, _ = loaded.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 2)
    with pytest.raises(ValueError, match=r"BC model .*missing\.pt does not exist"):
        BCPolicy.load(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match=r"junk\.pt is unreadable"):
        BCPolicy.load(tmp_path / "junk.pt")


def test_the_goal_envs_dataset_stores_dict_observations_that_replay(tmp_path, monkeypatch):
    from twinbody_gym.ids import GOAL_ENV_ID
    from twinbody_gym.library import DEFAULT_LIBRARIES, PlanLibrary

    seeds = PlanLibrary.load(DEFAULT_LIBRARIES[GOAL_ENV_ID]).solved_seeds()  # the goal library's drops

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    dataset = ds.build("twinbody/TwinBody-Goal-v0/test-v0", episodes=1, workers=1, progress=False, env_id=GOAL_ENV_ID)
    assert dataset.total_episodes == 1 and dataset.observation_space == gym.make(GOAL_ENV_ID).observation_space
    env = dataset.recover_environment()
    for i, episode in enumerate(dataset.iterate_episodes()):
        assert set(episode.observations) == {"observation", "achieved_goal", "desired_goal"}
        assert set(ds.GOAL_INFO_KEYS) <= set(episode.infos)
        obs, _ = env.reset(seed=seeds[i])  # the seed draws the goal and the drop again
        np.testing.assert_array_equal(obs["desired_goal"], episode.observations["desired_goal"][0])
        for action in episode.actions:
            obs, _, terminated, _, info = env.step(action)
        np.testing.assert_allclose(obs["observation"], episode.observations["observation"][-1], atol=1e-12)
        assert terminated and info["is_success"] == bool(episode.infos["is_success"][-1])
    with pytest.raises(ValueError, match="no expert dataset for env 'TwinBody-Case1-v0'"):
        ds.build("twinbody/x/y-v0", episodes=1, env_id="TwinBody-Case1-v0")
