"""DAgger with the expert as labeller: labels, mixture, aggregation, resume, features, errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from agents import dagger, demonstrations
from agents.bc import PRETRAINED_BC, BCPolicy, fit
from agents.dagger import DAggerConfig, DAggerError, DAggerPolicy, DAggerRun, features
from agents.ensemble import DAggerEnsemble, load_dagger
from agents.registry import POLICIES, for_observation
from agents.sac import SACConfig
from agents.shipped import PRETRAINED_GOAL_DAGGER
from twinbody_gym import posture
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.goals import face_clearance
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.library import DEFAULT_LIBRARIES, DEFAULT_LIBRARY, PlanLibrary
from twinbody_gym.library.build import build
from twinbody_gym.observation import Obs
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.symmetry import mirror_observation
from twinbody_gym.wrappers import make_flat

TINY = {"drops": 12, "epochs": 2, "eval_episodes": 4, "hidden": [32, 32], "workers": 1}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> DAggerRun:
    run = DAggerRun(DAggerConfig(rounds=2, **TINY), tmp_path_factory.mktemp("dagger"), progress=False)
    run.run()
    return run


def test_rounds_are_written_and_logged(tiny_run: DAggerRun) -> None:
    log = json.loads((tiny_run.dir / dagger.ROUNDS_FILE).read_text())
    assert [r["round"] for r in log] == [0, 1]
    assert log[0]["beta"] == 1 and log[0]["expert_steps"] == 1 and log[0]["training_success"] == 1
    assert log[1]["beta"] == 0 and log[1]["expert_steps"] == 0
    assert log[1]["aggregate"] == 2 * (log[0]["new_labels"] + log[1]["new_labels"])  # and the mirror images
    assert log[0]["deviation"]["orientation_deg_p95"] < 0.1  # the expert flies its own plans
    assert log[1]["deviation"]["orientation_deg_median"] > log[0]["deviation"]["orientation_deg_median"]
    for i in (0, 1):
        assert tiny_run.round_file(i).is_file() and tiny_run.model_file(i).is_file()
    best = DAggerPolicy.load(tiny_run.dir / dagger.BEST_FILE).meta["dagger"]
    assert best["round"] == tiny_run.best_round()
    assert best["validation_success"] == max(r["validation_success"] for r in log)


def test_labels_are_the_experts_actions_at_the_visited_states(tiny_run: DAggerRun) -> None:
    """Round 1 is flown by the learner; replaying its states through a fresh expert of the same
    drops (with the run's library and its margin) gives back every label, and the learner's own
    actions differ from them."""
    with np.load(tiny_run.round_file(1)) as saved:
        obs, labels, seeds = saved["obs"], saved["label"], saved["seed"]
    margin = PlanLibrary.load(tiny_run.library)
    assert margin.terminal.clearance == dagger.LABEL_CLEARANCE and set(seeds) <= set(margin.solved_seeds())
    expert = ExpertPolicy.for_env(gym.make("TwinBody-v0"), library=margin, terminal=margin.terminal)
    starts = np.flatnonzero(np.isclose(obs[:, Obs.com_speed], 0.0))
    assert len(starts) == len(seeds)
    replayed = np.array([expert.predict(o, episode_start=np.array([k in set(starts)]))[0] for k, o in enumerate(obs)])
    np.testing.assert_allclose(replayed, labels, atol=1e-6)
    learner = DAggerPolicy.load(tiny_run.model_file(0))
    assert np.abs(learner.predict(obs)[0] - labels).mean() > 1e-2


def test_a_mixture_flies_the_expert_with_probability_beta(tmp_path: Path) -> None:
    run = DAggerRun(DAggerConfig(rounds=2, beta_decay=0.5, **TINY), tmp_path, progress=False)
    run.run()
    share = run.log[1]["expert_steps"]
    assert run.log[1]["beta"] == 0.5 and 0.4 < share < 0.6, share


def test_action_noise_moves_the_flights_off_the_plans_and_leaves_the_labels_the_experts(tiny_run: DAggerRun) -> None:
    """DART's noise (``action_noise``): the expert, flying its own plans, meets them to round-off
    without noise and is pushed off them with it; each visited state is still labelled with the
    expert's own action there; the same key flies the same noise."""
    library, seeds = str(tiny_run.library), tiny_run.seeds[:2]
    clean = dagger.fly("TwinBody-v0", library, None, 1.0, (0, 0), seeds)
    noisy = dagger.fly("TwinBody-v0", library, None, 1.0, (0, 0), seeds, noise=0.1)
    again = dagger.fly("TwinBody-v0", library, None, 1.0, (0, 0), seeds, noise=0.1)
    for c, n, a in zip(clean, noisy, again, strict=True):
        tracked = np.all(np.isfinite(n["deviation"]), axis=1)
        off = np.degrees(np.linalg.norm(n["deviation"][tracked, 0:3], axis=1))
        on = np.degrees(np.linalg.norm(c["deviation"][np.all(np.isfinite(c["deviation"]), axis=1), 0:3], axis=1))
        assert on.max() < 0.1 and np.median(off) > 0.2
        np.testing.assert_array_equal(n["obs"], a["obs"])
        margin = PlanLibrary.load(library)
        expert = ExpertPolicy.for_env(gym.make("TwinBody-v0"), library=margin, terminal=margin.terminal)
        replay = [expert.predict(o, episode_start=np.array([k == 0]))[0] for k, o in enumerate(n["obs"])]
        np.testing.assert_allclose(replay, n["label"], atol=1e-6)


def test_an_interrupted_run_resumes_without_redoing_a_finished_round(tmp_path: Path, tiny_run: DAggerRun) -> None:
    config = DAggerConfig(rounds=2, **TINY)
    first = DAggerRun(config, tmp_path, progress=False)
    first.round(0)
    stamp = first.round_file(0).stat().st_mtime_ns
    again = DAggerRun(config, tmp_path, progress=False)
    assert again.done() == 1
    again.run()
    assert again.done() == 2 and first.round_file(0).stat().st_mtime_ns == stamp
    # The same seed gives the same run, interrupted or not.
    with np.load(again.round_file(1)) as a, np.load(tiny_run.round_file(1)) as b:
        np.testing.assert_array_equal(a["label"], b["label"])
    with pytest.raises(DAggerError, match="another configuration"):
        DAggerRun(DAggerConfig(rounds=2, **{**TINY, "epochs": 3}), tmp_path, progress=False)
    more = DAggerRun(DAggerConfig(rounds=3, **TINY), tmp_path, progress=False)  # more rounds: allowed
    assert more.done() == 2 and DAggerConfig.read(tmp_path / dagger.CONFIG_FILE).rounds == 3


def test_features_ignore_a_turn_about_the_vertical() -> None:
    obs, _ = gym.make("TwinBody-v0").reset(seed=3)
    turn = posture.rotation_from_vector([0, 0, 1.1])
    turned, tilted = obs.copy(), obs.copy()
    turned[Obs.R_L] = (turn @ obs[Obs.R_L].reshape(3, 3)).ravel()
    tilted[Obs.R_L] = (posture.rotation_from_vector([0.5, 0, 0]) @ obs[Obs.R_L].reshape(3, 3)).ravel()
    f = features(th.as_tensor(np.stack([obs, turned, tilted])))
    assert f.shape == (3, dagger.FEATURES)
    np.testing.assert_allclose(f[0], f[1], atol=1e-12)
    assert not np.allclose(f[0], f[2])
    # An orientation target turns with the drop: the same features; turned alone, not.
    case1, _ = gym.make("TwinBody-Case1-v0").reset()
    both, alone = case1.copy(), case1.copy()
    for o, blocks in ((both, (Obs.R_L, Obs.R_target)), (alone, (Obs.R_L,))):
        for block in blocks:
            o[block] = (turn @ case1[block].reshape(3, 3)).ravel()
    g = features(th.as_tensor(np.stack([case1, both, alone])))
    np.testing.assert_allclose(g[0], g[1], atol=1e-12)
    assert not np.allclose(g[0], g[2])


def test_vertex_heights_are_the_r_bodys_clearance_and_ignore_the_yaw_and_the_mirror() -> None:
    """Their minimum is the analytic clearance of ``twinbody_gym.goals``; a turn about the
    vertical leaves them, the mirror image permutes the vertices among themselves."""
    env = make_flat("TwinBody-v0")
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    heights = dagger.vertex_heights(th.as_tensor(obs)).numpy()
    clearance = [face_clearance(TwinBodyParams(), o[Obs.R_L].reshape(3, 3), o[Obs.theta_R]) for o in obs]
    np.testing.assert_allclose(heights.min(axis=1), clearance, atol=1e-6)
    assert (np.array(clearance) < 0).any() and (np.array(clearance) > 0).any()  # both sides of the rule
    turned = obs.copy()
    turned[:, Obs.R_L] = (posture.rotation_from_vector([0, 0, 2.0]) @ obs[:, Obs.R_L].reshape(-1, 3, 3)).reshape(-1, 9)
    np.testing.assert_allclose(dagger.vertex_heights(th.as_tensor(turned)).numpy(), heights, atol=1e-6)
    mirrored = dagger.vertex_heights(th.as_tensor(mirror_observation(obs))).numpy()
    np.testing.assert_allclose(np.sort(mirrored, axis=1), np.sort(heights, axis=1), atol=1e-6)
    f = features(th.as_tensor(obs), with_vertex_heights=True)
    assert f.shape == (8, dagger.FEATURES + dagger.VERTEX_FEATURES)
    np.testing.assert_array_equal(f[:, : dagger.FEATURES], features(th.as_tensor(obs)))


def test_a_run_with_vertex_heights_trains_a_policy_that_reads_them(tmp_path: Path) -> None:
    config = DAggerConfig(rounds=1, clearance=None, vertex_heights=True, **TINY)
    DAggerRun(config, tmp_path, progress=False).run()
    policy = DAggerPolicy.load(tmp_path / dagger.BEST_FILE)
    assert policy.with_vertex_heights and policy.obs_size == Obs.size
    assert policy.obs_mean.shape == (dagger.FEATURES + dagger.VERTEX_FEATURES,)
    assert DAggerConfig.read(tmp_path / dagger.CONFIG_FILE).vertex_heights
    obs, _ = make_flat("TwinBody-v0").reset(seed=0)
    lower = obs.copy()
    lower[Obs.theta_R] += [0.3, -0.3]  # another hinge posture, other heights
    assert not np.allclose(policy.predict(obs)[0], policy.predict(lower)[0])
    # A configuration written before the option existed reads as without it, and the flag sets it.
    assert not DAggerConfig.from_dict(
        {k: v for k, v in config.to_dict().items() if k != "vertex_heights"}
    ).vertex_heights
    assert dagger.config_from_args(dagger.parse_args(["--vertex-heights"])).vertex_heights


def test_the_tilt_is_the_turn_left_to_put_the_targets_face_down() -> None:
    """Its cosine is the angle between the face the target puts down and the downward vertical, its
    axis the shortest turn's (zero once the face is down); a turn about the vertical leaves it."""
    env = make_flat(GOAL_ENV_ID)
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    t = dagger.tilt(th.as_tensor(obs)).numpy()
    for o, (c, *axis) in zip(obs, t, strict=True):
        n = -o[Obs.R_target].reshape(3, 3)[2]  # the L-body normal the target puts down
        down_world = o[Obs.R_L].reshape(3, 3) @ n
        assert c == pytest.approx(-down_world[2], abs=1e-6)
        np.testing.assert_allclose(np.linalg.norm(axis), np.sqrt(max(0.0, 1 - c**2)), atol=1e-6)
        np.testing.assert_allclose(np.dot(axis, n), 0, atol=1e-6)
    turned = obs.copy()
    turned[:, Obs.R_L] = (posture.rotation_from_vector([0, 0, 1.2]) @ obs[:, Obs.R_L].reshape(-1, 3, 3)).reshape(-1, 9)
    np.testing.assert_allclose(dagger.tilt(th.as_tensor(turned)).numpy(), t, atol=1e-6)
    landed = obs[:1].copy()  # the L-body turned so that the target's face is down
    landed[0, Obs.R_L] = obs[0, Obs.R_target]
    np.testing.assert_allclose(dagger.tilt(th.as_tensor(landed)).numpy(), [[1, 0, 0, 0]], atol=1e-6)
    f = features(th.as_tensor(obs), with_vertex_heights=True, with_tilt=True)
    assert f.shape == (8, dagger.GOAL_FEATURES + dagger.VERTEX_FEATURES + dagger.TILT_FEATURES)
    np.testing.assert_array_equal(f[:, -dagger.TILT_FEATURES :], t)


def test_a_run_with_the_tilt_trains_a_policy_that_reads_it(tmp_path: Path) -> None:
    config = DAggerConfig(rounds=1, clearance=None, tilt=True, **TINY)
    DAggerRun(config, tmp_path, progress=False).run()
    policy = DAggerPolicy.load(tmp_path / dagger.BEST_FILE)
    assert policy.with_tilt and not policy.with_vertex_heights and policy.obs_size == Obs.size
    assert policy.obs_mean.shape == (dagger.FEATURES + dagger.TILT_FEATURES,)
    assert DAggerConfig.read(tmp_path / dagger.CONFIG_FILE).tilt
    assert not DAggerConfig.from_dict({k: v for k, v in config.to_dict().items() if k != "tilt"}).tilt
    assert dagger.config_from_args(dagger.parse_args(["--tilt"])).tilt
    odd = DAggerPolicy(np.zeros(dagger.FEATURES + 1), np.ones(dagger.FEATURES + 1), [8], {})
    with pytest.raises(ValueError, match=f"{dagger.FEATURES + 1} inputs matches no layout"):
        odd.predict(make_flat("TwinBody-v0").reset(seed=0)[0])


def test_policy_files_of_another_kind_are_refused(tiny_run: DAggerRun) -> None:
    with pytest.raises(ValueError, match="holds a dagger model, not a bc one"):
        BCPolicy.load(tiny_run.model_file(0))
    with pytest.raises(ValueError, match="holds a bc model, not a dagger one"):
        DAggerPolicy.load(PRETRAINED_BC)
    with pytest.raises(ValueError, match=r"DAgger model missing\.pt does not exist"):
        DAggerPolicy.load("missing.pt")


def test_a_library_drop_that_is_not_stored_is_refused_not_solved() -> None:
    with pytest.raises(DAggerError, match="drop 0 is not stored"):
        dagger.fly("TwinBody-v0", str(DEFAULT_LIBRARY), None, 1.0, (0, 0), [0])


def test_the_labeller_of_a_margin_library_flies_its_stored_plans(tmp_path: Path) -> None:
    """A library re-solved with a clearance margin is labelled by the expert of its terminal set:
    the labels start with the stored plans' torques, and no drop needs a solve (an expert of the
    default set would have to solve every one: the library serves its own settings only)."""
    out = tmp_path / "margin.npz"
    library = build(out, drops=3, workers=1, jit=False, progress=False, clearance=4e-3, warm_from=DEFAULT_LIBRARY)
    assert library.terminal is not None and library.terminal.clearance == 4e-3
    seed = library.solved_seeds()[0]
    (flight,) = dagger.fly("TwinBody-v0", str(out), None, 1.0, (0, 0), [seed])
    row = library.rows["seed"].tolist().index(seed)
    tau_max = ExpertPolicy().params.tau_max
    np.testing.assert_allclose(flight["label"][0], library.rows["tau"][row, 0] / tau_max, atol=1e-6)
    assert flight["success"]
    # SAC's demonstrations from the same library are its stored plans too, not new solves.
    demos = demonstrations.collect(SACConfig(demo_library=str(out), demo_drops=3), progress=False, workers=1)
    np.testing.assert_allclose(demos["action"][0], library.rows["tau"][row, 0] / tau_max, atol=1e-6)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--library", "missing.npz"], r"plan library missing\.npz does not exist"),
        (["--library", "OTHER"], r"was solved for tau_max="),
        (["--drops", "100000"], r"drops=100000 asked for, but .* holds only \d+ solved drops"),
        (["--drops", "0"], r"drops must be a positive integer"),
        (["--hidden", "64,x"], r"--hidden must be comma-separated integers, got '64,x'"),
        (["--torch-threads", "0"], r"torch_threads must be a positive integer, got 0"),
        (["--action-noise", "-0.1"], r"action_noise must be in \[0, 1\] \(units of tau_max\), got -0.1"),
        (["--resume", "nowhere"], r"nowhere is not a DAgger run folder"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, argv: list[str], message: str, capsys) -> None:
    if "OTHER" in argv:  # the shipped library, said to be solved for other physics
        library = PlanLibrary.load(DEFAULT_LIBRARY)
        library.header["params"]["tau_max"] *= 2
        library.save(tmp_path / "other.npz")
        argv = ["--library", str(tmp_path / "other.npz")]
    assert dagger.main([*argv, "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("dagger: error: "), err
    assert re.search(message, err), err
    assert not (tmp_path / "run").exists()


def test_evaluate_reports_a_dagger_policy(tiny_run: DAggerRun, tmp_path: Path) -> None:
    import evaluate

    out = tmp_path / "report.json"
    argv = ["--dagger-model", str(tiny_run.dir / dagger.BEST_FILE), "--policies", "dagger,zero", "--episodes", "3"]
    assert evaluate.main([*argv, "--no-cases", "--no-progress", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["dagger_model"] == str(tiny_run.dir / dagger.BEST_FILE)
    assert [d["seed"] for d in report["drops"] if d["policy"] == "dagger"] == [0, 1, 2]


def test_the_shipped_dagger_policy_loads_and_acts() -> None:
    policy = load_dagger(dagger.PRETRAINED_DAGGER)
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    assert env.action_space.contains(action.astype(np.float32))
    # The ensemble of the seeds of the measured spread (bench/dagger_seeds.py), each the default
    # recipe at its seed but for the spread's library, DART noise, rounds and inputs, each its
    # run's best round.
    results = Path(__file__).parent.parent / "bench" / "results"
    spread = json.loads((results / "dagger_seeds_vertex_heights_4000.json").read_text())
    assert isinstance(policy, DAggerEnsemble)
    configs = [DAggerConfig.from_dict(m.meta["dagger"]["config"]) for m in policy.members]
    assert [c.seed for c in configs] == spread["ensemble"]["members"] == [r["seed"] for r in spread["runs"]]
    recipe = {k: spread[k] for k in ("library", "action_noise", "rounds", "beta_decay", "vertex_heights")}
    for member, config, run in zip(policy.members, configs, spread["runs"], strict=True):
        assert config.same_run(DAggerConfig(seed=config.seed, **recipe))
        assert member.meta["dagger"]["validation_success"] == max(run["validation_success"])
    assert policy.meta["validation_success"] == spread["ensemble"]["validation_success"]


# ---------------------------------------------------------------------- goals
@pytest.fixture(scope="module")
def tiny_goal_run(tmp_path_factory) -> DAggerRun:
    config = DAggerConfig(env_id=GOAL_ENV_ID, rounds=2, **TINY)
    run = DAggerRun(config, tmp_path_factory.mktemp("goal_dagger"), progress=False)
    run.run()
    return run


def test_a_goal_run_trains_on_the_goal_library_and_sees_the_goals_hinges(tiny_goal_run: DAggerRun) -> None:
    assert tiny_goal_run.config.library_path() == DEFAULT_LIBRARIES[GOAL_ENV_ID]
    with np.load(tiny_goal_run.round_file(0)) as saved:
        obs, seeds = saved["obs"], saved["seed"]
    assert obs.shape[1] == Obs.flat_goal_size and len(seeds) == TINY["drops"]
    policy = DAggerPolicy.load(tiny_goal_run.dir / dagger.BEST_FILE)
    assert policy.obs_size == Obs.flat_goal_size and policy.obs_mean.shape == (dagger.GOAL_FEATURES,)
    # The goal's hinge angles are inputs: another hinge goal, another action.
    fixed = obs[obs[:, Obs.hinges_fixed] > 0.5][:1]
    assert len(fixed), "the tiny run's drops have a goal with hinge angles"
    other = fixed.copy()
    other[:, Obs.theta_R_target] += [0.5, 0.2]
    assert not np.allclose(policy.predict(fixed)[0], policy.predict(other)[0])


def test_goal_features_ignore_a_turn_about_the_vertical_and_mirror_the_hinge_goal() -> None:
    obs, _ = make_flat(GOAL_ENV_ID).reset(seed=5, options={"goal": "case2_posture"})
    turn = posture.rotation_from_vector([0, 0, 0.7])
    turned = obs.copy()
    for block in (Obs.R_L, Obs.R_target):
        turned[block] = (turn @ obs[block].reshape(3, 3)).ravel()
    f = features(th.as_tensor(np.stack([obs, turned, mirror_observation(obs)])))
    assert f.shape == (3, dagger.GOAL_FEATURES)
    np.testing.assert_allclose(f[0], f[1], atol=1e-12)
    # the goal's θR2 and its distance change sign in the mirror image, θR1's do not
    goal = slice(dagger.FEATURES, dagger.GOAL_FEATURES)
    np.testing.assert_allclose(f[2, goal], f[0, goal] * th.tensor([1.0, 1.0, -1.0, 1.0, -1.0], dtype=f.dtype), atol=1e-12)


def test_the_goal_dagger_flies_the_table_i_envs_through_the_observation_layout(tmp_path: Path) -> None:
    """``evaluate.py --env TwinBody-Case2-v0 --policies dagger`` flies the policy shipped for the
    goal env (Table I's targets are among its goals), its hinge goal entries zero (free)."""
    import evaluate

    out = tmp_path / "case2.json"
    assert evaluate.main(["--env", "TwinBody-Case2-v0", "--policies", "dagger", "--episodes", "1", "--no-progress",
                          "--json", str(out)]) == 0  # fmt: skip
    report = json.loads(out.read_text())
    assert report["dagger_model"].endswith(PRETRAINED_GOAL_DAGGER.name)
    assert all(report["cases"][c]["dagger"]["model"].endswith(PRETRAINED_GOAL_DAGGER.name) for c in ("case1", "case2"))
    policy = load_dagger(PRETRAINED_GOAL_DAGGER)
    flown = for_observation(policy, POLICIES["dagger"], gym.make("TwinBody-Case2-v0"))
    obs, _ = gym.make("TwinBody-Case2-v0").reset()
    padded = np.r_[obs, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(flown.predict(obs)[0], policy.predict(padded)[0])
    v0 = for_observation(load_dagger(dagger.PRETRAINED_DAGGER), POLICIES["dagger"], make_flat(GOAL_ENV_ID))
    goal_obs, _ = make_flat(GOAL_ENV_ID).reset(seed=1)
    np.testing.assert_array_equal(v0.predict(goal_obs)[0], v0.policy.predict(goal_obs[: Obs.size])[0])


def test_the_shipped_goal_dagger_is_the_tilt_spreads_two_refits_vertex_height_seeds_and_two_on_3338() -> None:
    """The four seeds with the target's tilt among the inputs: 0.21.0's two on the 1,881 solved
    drops of 0.20.0's goal library, then 0.22.0's two on all 2,593 of 0.21.0's; each member the
    default goal recipe with ``tilt`` at its seed, its run's best round, validated as the spreads'
    JSONs record (the newer spread's ``ensemble_with_earlier`` is these four). Then 0.23.0's two
    refits of the seed-2 run's six rounds (``bench/dagger_refit.py``), as their JSONs record. Then
    0.25.0's two seeds that also see the R-body's vertex heights, as their spread's JSON records.
    Then 0.28.0's two tilt seeds on all 3,338 solved drops of 0.27.0's goal library."""
    policy = load_dagger(PRETRAINED_GOAL_DAGGER)
    assert isinstance(policy, DAggerEnsemble) and policy.obs_size == Obs.flat_goal_size
    results = Path(__file__).parent.parent / "bench" / "results"
    older = json.loads((results / "goal_dagger_seeds_tilt.json").read_text())
    newer = json.loads((results / "goal_dagger_seeds_tilt2593.json").read_text())
    refits = [json.loads((results / f"goal_dagger_refit_{arm}.json").read_text()) for arm in ("fresh512", "longer")]
    heights = json.loads((results / "goal_dagger_seeds_tilt_vh.json").read_text())
    orient = json.loads((results / "goal_dagger_seeds_tilt_orient.json").read_text())
    for spread in (older, newer, orient):
        assert spread["env"] == GOAL_ENV_ID and spread["tilt"] and not spread["vertex_heights"]
    combined = newer["ensemble_with_earlier"]
    assert [m["seed"] for m in combined["earlier"]] == [r["seed"] for r in older["runs"]]
    assert combined["members"] == [r["seed"] for r in newer["runs"]]
    runs = [(r, 1881) for r in older["runs"]] + [(r, 2593) for r in newer["runs"]]
    assert len(policy.members) == len(runs) + len(refits) + len(heights["runs"]) + len(orient["runs"])
    for member, (run, drops) in zip(policy.members, runs):
        assert member.with_tilt and not member.with_vertex_heights and "refit" not in member.meta
        config = DAggerConfig.from_dict(member.meta["dagger"]["config"])
        assert config.same_run(DAggerConfig(env_id=GOAL_ENV_ID, seed=run["seed"], tilt=True, drops=config.drops))
        assert config.drops in (None, drops) and member.meta["drops"] == run["drops"] == drops
        assert member.meta["dagger"]["validation_success"] == max(run["validation_success"])
    seed2 = next(r for r in newer["runs"] if r["seed"] == 2)
    for member, refit in zip(policy.members[len(runs) : len(runs) + len(refits)], refits, strict=True):
        assert member.with_tilt and member.hidden == refit["hidden"]
        assert refit["run"].endswith("seed2") and member.meta["dagger"]["config"]["seed"] == seed2["seed"] == 2
        assert refit["round"] == member.meta["dagger"]["round"] == len(seed2["validation_success"]) - 1
        recorded = {k: member.meta["refit"][k] for k in ("round", "hidden", "continue", "epochs", "lr", "lr_final", "seed")}
        assert recorded == {k: refit[k] for k in recorded}
        assert member.meta["refit"]["validation_success"] == refit["validation_landed"] / refit["validation_drops"]
    assert heights["env"] == GOAL_ENV_ID and heights["tilt"] and heights["vertex_heights"]
    assert heights["ensemble_with_earlier"]["members"] == [r["seed"] for r in heights["runs"]] == [2, 3]
    first = len(runs) + len(refits)
    for member, run in zip(policy.members[first : first + 2], heights["runs"], strict=True):
        assert member.with_tilt and member.with_vertex_heights
        config = DAggerConfig.from_dict(member.meta["dagger"]["config"])
        assert config.same_run(DAggerConfig(env_id=GOAL_ENV_ID, seed=run["seed"], tilt=True, vertex_heights=True))
        assert member.meta["drops"] == run["drops"] == 2593
        assert member.meta["dagger"]["validation_success"] == max(run["validation_success"])
    earlier = orient["ensemble_with_earlier"]["earlier"]  # the shipped eight, in their order
    eight = policy.members[: first + 2]
    assert [(m["seed"], m["drops"]) for m in earlier] == [(m.meta["dagger"]["config"]["seed"], m.meta["drops"]) for m in eight]
    assert [m["validation_success"] for m in earlier] == [m.meta["dagger"]["validation_success"] for m in eight]
    for member, run in zip(policy.members[first + 2 :], orient["runs"], strict=True):
        assert member.with_tilt and not member.with_vertex_heights
        config = DAggerConfig.from_dict(member.meta["dagger"]["config"])
        assert config.library != "default" and config.library.endswith("plans_orient5000.npz")
        assert config.same_run(DAggerConfig(env_id=GOAL_ENV_ID, seed=run["seed"], tilt=True, library=config.library))
        assert member.meta["drops"] == run["drops"] == 3338 and run["seed"] in (4, 5)
        assert member.meta["dagger"]["validation_success"] == max(run["validation_success"])
    members_validation = [m.meta.get("refit", m.meta["dagger"])["validation_success"] for m in policy.members]
    assert policy.meta["members_validation_success"] == members_validation
    obs, _ = make_flat(GOAL_ENV_ID).reset(seed=0)
    assert make_flat(GOAL_ENV_ID).action_space.contains(policy.predict(obs)[0].astype(np.float32))


def _refit_bench():
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "bench" / "dagger_refit.py"
    spec = importlib.util.spec_from_file_location("dagger_refit", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_aggregate_is_every_round_so_far_and_its_mirror_images(tiny_run: DAggerRun) -> None:
    x, y = tiny_run.aggregate(1)
    assert len(x) == len(y) == tiny_run.log[1]["aggregate"]
    half = len(x) // 2
    np.testing.assert_allclose(x[half:].numpy(), mirror_observation(x[:half].numpy()), atol=1e-6)
    with np.load(tiny_run.round_file(0)) as saved:
        np.testing.assert_allclose(y[: len(saved["label"])].numpy(), saved["label"], atol=1e-7)


def test_weight_decay_fits_smaller_weights_and_a_negative_one_is_refused() -> None:
    rng = np.random.default_rng(0)
    x = th.as_tensor(rng.normal(size=(256, 4)), dtype=th.float32)
    y = th.as_tensor(rng.uniform(-0.5, 0.5, (256, 2)), dtype=th.float32)
    norms = {}
    for decay in (0.0, 0.5):
        th.manual_seed(0)
        policy = BCPolicy(np.zeros(4), np.ones(4), [32], {})
        fit(policy, x, y, 20, 64, 1e-2, np.random.default_rng(0), progress=False, weight_decay=decay)
        norms[decay] = float(sum((p.detach() ** 2).sum() for name, p in policy.named_parameters() if "weight" in name))
    assert norms[0.5] < 0.7 * norms[0.0]
    with pytest.raises(ValueError, match="weight_decay must be a finite number >= 0, got -1"):
        fit(policy, x, y, 1, 64, 1e-2, np.random.default_rng(0), progress=False, weight_decay=-1)


def test_a_refit_of_a_run_is_a_policy_file_scored_on_the_runs_validation_drops(
    tiny_run: DAggerRun, tmp_path: Path, capsys
) -> None:
    refit = _refit_bench()
    out, record = tmp_path / "wide.pt", tmp_path / "wide.json"
    args = ["--run", str(tiny_run.dir), "--hidden", "48,48", "--epochs", "2", "--out", str(out), "--json", str(record)]
    assert refit.main([*args, "--no-progress"]) == 0
    result = json.loads(record.read_text())
    policy = DAggerPolicy.load(out)
    assert policy.hidden == [48, 48] and policy.meta["refit"]["round"] == tiny_run.done() - 1
    assert result["labels"] == tiny_run.log[-1]["aggregate"] and result["validation_drops"] == TINY["eval_episodes"]
    assert result["round_validation_landed"] == round(tiny_run.log[-1]["validation_success"] * TINY["eval_episodes"])
    # the input scaling is the run's: the refit reads observations as the run's own model does
    th.testing.assert_close(policy.obs_mean, DAggerPolicy.load(tiny_run.model_file(1)).obs_mean)
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("refit_validation_ratio: ")
    with pytest.raises(SystemExit, match="--round must name a finished round"):
        refit.main(["--run", str(tiny_run.dir), "--round", "2", "--out", str(out), "--no-progress"])
    with pytest.raises(SystemExit, match="is not a DAgger run folder"):
        refit.main(["--run", str(tmp_path), "--out", str(out), "--no-progress"])
    for bad, message in (
        (["--epochs", "0"], "--epochs must be at least 1, got 0"),
        (["--lr", "-1"], "--lr and --lr-final must be > 0, got -1.0"),
        (["--continue", "--hidden", "8"], "--continue keeps the run's network"),
        (["--weight-decay", "-0.1"], "--weight-decay must be a finite number >= 0, got -0.1"),
    ):
        with pytest.raises(SystemExit):
            refit.main(["--run", str(tiny_run.dir), "--out", str(out), *bad])
        assert message in capsys.readouterr().err
    with pytest.raises(DAggerError, match="--hidden must be comma-separated integers, got 'wide'"):
        refit.main(["--run", str(tiny_run.dir), "--out", str(out), "--hidden", "wide"])
    with pytest.raises(DAggerError, match=r"hidden must be positive layer sizes, got \[48, 0\]"):
        refit.main(["--run", str(tiny_run.dir), "--out", str(out), "--hidden", "48,0"])
