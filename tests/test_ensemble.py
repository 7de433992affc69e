"""The DAgger ensemble: the mean of its members' actions, its file, its loaders and its errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from agents import ensemble
from agents.bc import PRETRAINED_BC, BCPolicy
from agents.dagger import FEATURES, GOAL_FEATURES, TILT_FEATURES, VERTEX_FEATURES, DAggerPolicy
from agents.ensemble import DAggerEnsemble, from_sources, load_dagger
from agents.registry import POLICIES
from agents.residual import load_imitation
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.wrappers import make_flat


def member(seed: int, hidden: list[int] | None = None, size: int = FEATURES) -> DAggerPolicy:
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    return DAggerPolicy(rng.normal(size=size), 0.5 + rng.random(size), hidden or [16, 16], {"env_id": "TwinBody-v0"})


def observations(env_id: str = "TwinBody-v0", n: int = 6) -> np.ndarray:
    env = make_flat(env_id)
    return np.stack([env.reset(seed=s)[0] for s in range(n)])


def test_the_action_is_the_mean_of_the_members_actions() -> None:
    members = [member(s) for s in range(3)]
    both = DAggerEnsemble(members)
    obs = observations()
    expected = np.mean([m.predict(obs)[0] for m in members], axis=0)
    np.testing.assert_allclose(both.predict(obs)[0], expected, atol=1e-6)
    np.testing.assert_allclose(both.predict(obs[0])[0], expected[0], atol=1e-6)  # one observation
    assert not np.allclose(expected, members[0].predict(obs)[0])  # the members differ
    assert both.obs_size == 32


def test_goal_members_fly_the_goal_envs_observation() -> None:
    members = [member(s, size=GOAL_FEATURES) for s in range(2)]
    both = DAggerEnsemble(members)
    obs = observations(GOAL_ENV_ID, 3)
    assert both.obs_size == obs.shape[1] == 35
    np.testing.assert_allclose(both.predict(obs)[0], np.mean([m.predict(obs)[0] for m in members], 0), atol=1e-6)


def test_members_with_vertex_heights_fly_as_one_network() -> None:
    members = [member(s, size=FEATURES + VERTEX_FEATURES) for s in range(2)]
    both = DAggerEnsemble(members)
    obs = observations()
    assert both.obs_size == 32 and all(m.with_vertex_heights for m in members)
    np.testing.assert_allclose(both.predict(obs)[0], np.mean([m.predict(obs)[0] for m in members], 0), atol=1e-6)


def test_goal_members_with_the_tilt_fly_as_one_network() -> None:
    members = [member(s, size=GOAL_FEATURES + TILT_FEATURES) for s in range(2)]
    both = DAggerEnsemble(members)
    obs = observations(GOAL_ENV_ID, 3)
    assert both.obs_size == 35 and all(m.with_tilt and not m.with_vertex_heights for m in members)
    np.testing.assert_allclose(both.predict(obs)[0], np.mean([m.predict(obs)[0] for m in members], 0), atol=1e-6)


def test_the_file_round_trips_and_every_loader_reads_it(tmp_path: Path) -> None:
    path = tmp_path / "ens.pt"
    both = DAggerEnsemble([member(0), member(1)], {"sources": ["a", "b"]})
    both.save(path)
    obs = observations()
    for loaded in (
        load_dagger(path),
        load_imitation(str(path)),
        POLICIES["dagger"].load(gym.make("TwinBody-v0"), path, 1),
    ):
        assert isinstance(loaded, DAggerEnsemble) and loaded.meta["sources"] == ["a", "b"]
        np.testing.assert_array_equal(loaded.predict(obs)[0], both.predict(obs)[0])
    single = tmp_path / "one.pt"
    member(0).save(single)
    assert type(load_dagger(single)) is DAggerPolicy
    # A member taken out of an ensemble saves alone, to a path given as text, in a new folder.
    alone = str(tmp_path / "members" / "first.pt")
    load_dagger(path).members[0].save(alone)
    np.testing.assert_array_equal(load_dagger(alone).predict(obs)[0], member(0).predict(obs)[0])
    with pytest.raises(ValueError, match="holds a dagger_ensemble model, not a dagger one"):
        DAggerPolicy.load(path)
    with pytest.raises(ValueError, match="holds neither a DAgger nor a DAgger ensemble model"):
        load_dagger(PRETRAINED_BC)
    assert type(BCPolicy.load(PRETRAINED_BC)) is BCPolicy


def test_members_of_other_architectures_fly_in_one_ensemble() -> None:
    # Tilt members beside members that also see the vertex heights, and other layer sizes: one
    # stack per architecture, the mean over every member.
    members = [
        member(0, size=GOAL_FEATURES + TILT_FEATURES),
        member(1, size=GOAL_FEATURES + VERTEX_FEATURES + TILT_FEATURES),
        member(2, size=GOAL_FEATURES + TILT_FEATURES),
        member(3, hidden=[8, 8], size=GOAL_FEATURES + TILT_FEATURES),
    ]
    mixed = DAggerEnsemble(members)
    assert len(mixed.stacks) == 3 and mixed.obs_size == 35
    obs = observations(GOAL_ENV_ID, 4)
    np.testing.assert_allclose(mixed.predict(obs)[0], np.mean([m.predict(obs)[0] for m in members], 0), atol=1e-6)


def test_members_that_do_not_fit_together_are_refused() -> None:
    with pytest.raises(ValueError, match=r"different observations: 32 / 35 entries \(features 29 / 34\)"):
        DAggerEnsemble([member(0), member(1, size=GOAL_FEATURES)])
    with pytest.raises(ValueError, match="at least two members, got 1"):
        DAggerEnsemble([member(0)])


def test_the_command_builds_the_file_from_run_folders_and_files(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    member(0).save(run / "best.pt")
    member(1).save(tmp_path / "other.pt")
    out = tmp_path / "ens.pt"
    assert ensemble.main([str(run), str(tmp_path / "other.pt"), "--out", str(out)]) == 0
    loaded = load_dagger(out)
    assert loaded.meta["sources"] == [str(run / "best.pt"), str(tmp_path / "other.pt")]
    np.testing.assert_array_equal(
        loaded.predict(observations())[0], from_sources([run, tmp_path / "other.pt"]).predict(observations())[0]
    )
    assert ensemble.main([str(run), str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x.pt")]) == 2
    assert "missing.pt does not exist" in capsys.readouterr().err and not (tmp_path / "x.pt").exists()


def test_an_ensembles_file_adds_each_of_its_members(tmp_path: Path) -> None:
    old = tmp_path / "old.pt"
    DAggerEnsemble([member(0), member(1)]).save(old)
    member(2).save(tmp_path / "new.pt")
    grown = from_sources([old, tmp_path / "new.pt"])
    assert len(grown.members) == 3
    assert grown.meta["sources"] == [f"{old}#0", f"{old}#1", str(tmp_path / "new.pt")]
    obs = observations()
    expected = np.mean([m.predict(obs)[0] for m in (member(0), member(1), member(2))], axis=0)
    np.testing.assert_allclose(grown.predict(obs)[0], expected, atol=1e-6)
