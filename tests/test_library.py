"""The plan library: its symmetries, its file format and errors, its build, and the warm starts."""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import evaluate
import twinbody_gym.library.build as lib
from agents.sac import SACConfig
from twinbody_gym import posture
from twinbody_gym.cases import Drop, random_drop
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.goals import goal_vector
from twinbody_gym.library import DEFAULT_LIBRARY, LIBRARY_SEED_BASE, LibraryError, PlanLibrary, PlanRecord, gravity_in_L
from twinbody_gym.ocp import LandingOCP, Solution, TerminalSet
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.targets import face_target

MIRROR = np.diag([-1.0, 1.0, 1.0])  # x -> -x, in the L frame and (keeping gravity) in the world


def _mirrored(drop: Drop) -> Drop:
    R = posture.euler123_to_matrix(drop.posture[:3])
    theta_L = posture.matrix_to_euler123(MIRROR @ R @ MIRROR)  # a rotation again: det = (-1)(+1)(-1)
    return Drop(drop.height, np.r_[theta_L, drop.posture[3], -drop.posture[4]], target=drop.target)


def _random_torques(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-0.6, 0.6, size=(n, 2)) * TwinBodyParams().tau_max


def test_mirror_symmetry_holds_in_the_analytic_model() -> None:
    rng = np.random.default_rng(0)
    dyn = TwinBodyDynamics()
    drop = random_drop(rng, dyn.params)
    taus = _random_torques(rng, 40)
    x = dyn.simulate(dyn.state_from_posture(drop.posture), taus, 0.01)[-1]
    xm = dyn.simulate(dyn.state_from_posture(_mirrored(drop).posture), taus * [1, -1], 0.01)[-1]
    g, gm = (posture.quat_to_matrix(s[0:4]).T @ [0, 0, -1] for s in (x, xm))
    assert np.degrees(np.abs(g - drop.posture[:3]).max()) > 1  # the motion really turned the body
    np.testing.assert_allclose(gm, MIRROR @ g, atol=1e-9)
    np.testing.assert_allclose(xm[4:6], x[4:6] * [1, -1], atol=1e-9)
    np.testing.assert_allclose(xm[9:11], x[9:11] * [1, -1], atol=1e-9)


def test_mirror_symmetry_holds_in_mujoco() -> None:
    rng = np.random.default_rng(1)
    env = gym.make("TwinBody-v0")
    drop = random_drop(rng, env.unwrapped.params)
    actions = rng.uniform(-0.6, 0.6, size=(80, 2))
    results = []
    for d, sign in ((drop, 1.0), (_mirrored(drop), -1.0)):
        env.reset(options={"posture": d.posture, "height": d.height})
        for a in actions:
            _, _, terminated, _, info = env.step(a * [1.0, sign])
            if terminated:
                break
        results.append(info)
    a, b = results
    assert a["landing_time"] == pytest.approx(b["landing_time"], abs=1e-6)
    assert a["orientation_error_deg"] == pytest.approx(b["orientation_error_deg"], abs=1e-6)
    swap = {"side_left": "side_right", "side_right": "side_left"}
    assert a["contact_body"] == b["contact_body"]
    assert sorted(swap.get(f, f) for f in a["contact_faces"]) == sorted(b["contact_faces"])


def test_time_stretched_torques_follow_the_same_path() -> None:
    # At zero momentum, the same hinge path α times slower needs 1/α² the torque and turns the
    # L-body the same way: what the library relies on to fit a neighbour to another height.
    rng = np.random.default_rng(2)
    dyn = TwinBodyDynamics(rk4_substeps=8)
    x0 = dyn.state_from_posture(random_drop(rng, dyn.params).posture)
    taus, alpha = _random_torques(rng, 30), 1.25
    x = dyn.simulate(x0, taus, 0.01)[-1]
    xs = dyn.simulate(x0, taus / alpha**2, 0.01 * alpha)[-1]
    assert posture.geodesic_angle(dyn.orientation(x), dyn.orientation(xs)) < 1e-6
    np.testing.assert_allclose(xs[4:6], x[4:6], atol=1e-6)
    np.testing.assert_allclose(xs[9:11], x[9:11] / alpha, atol=1e-6)


# ---------------------------------------------------------------------- files
def _fake_solution(drop: Drop, n: int = 6, status: str = "optimal") -> Solution:
    rng = np.random.default_rng(int(drop.height * 1e6))
    return Solution(
        status=status,
        t=np.linspace(0.0, 0.02 * n, n + 1),
        x=rng.normal(size=(n + 1, 11)),
        tau=rng.uniform(-1, 1, size=(n, 2)) * 1e-3,
        orientation_error_deg=1.0,
        max_final_rate=0.1,
        clearance=2e-3,
        energy=1e-6,
        cost=1.0,
        solve_time=0.1,
        iterations=10,
        message="",
        stage="soft",
    )


def _small_library(k: int = 5) -> PlanLibrary:
    rng = np.random.default_rng(3)
    params = TwinBodyParams()
    library = PlanLibrary.empty(PlanLibrary.header_for(LandingOCP(params), "TwinBody-v0", "back"))
    drops = [random_drop(rng, params) for _ in range(k)]
    library.add([PlanRecord.from_solution(LIBRARY_SEED_BASE + i, d, _fake_solution(d, 5 + i)) for i, d in enumerate(drops)])
    return library


def test_a_library_survives_a_round_trip(tmp_path) -> None:
    library = _small_library()
    path = tmp_path / "plans.npz"
    library.save(path)
    loaded = PlanLibrary.load(path, TwinBodyParams(), 0.01, "back")
    assert len(loaded) == 5 and loaded.header == json.loads(json.dumps(library.header))
    for name in ("seed", "n", "height", "tau", "status"):
        np.testing.assert_array_equal(loaded.rows[name], library.rows[name])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"params": TwinBodyParams(tau_max=1e-2)}, r"solved for tau_max=0\.005, not 0\.01"),
        ({"params": TwinBodyParams(mass=0.05)}, r"solved for mass=0\.04, not 0\.05"),
        ({"params": TwinBodyParams(inertia=(1e-5, 1e-5, 1e-5))}, r"solved for inertia="),
        ({"control_period": 0.02}, r"control period of 0\.01 s, not 0\.02 s"),
        ({"target": "front"}, r"solved for target 'back', not 'front'"),
    ],
)
def test_a_library_for_other_parameters_is_refused(tmp_path, change, message) -> None:
    path = tmp_path / "plans.npz"
    _small_library().save(path)
    kwargs = {"params": TwinBodyParams(), "control_period": 0.01, "target": "back", **change}
    with pytest.raises(LibraryError, match=str(path).replace(".", r"\.") + ".*" + message):
        PlanLibrary.load(path, **kwargs)
    with pytest.raises(LibraryError, match=message):  # the expert refuses it too
        ExpertPolicy(kwargs["params"], kwargs["control_period"], library=path, target=kwargs["target"])


def test_missing_truncated_and_foreign_files_are_refused(tmp_path) -> None:
    with pytest.raises(LibraryError, match=r"nowhere\.npz does not exist"):
        PlanLibrary.load(tmp_path / "nowhere.npz")
    path = tmp_path / "plans.npz"
    _small_library().save(path)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(LibraryError, match=r"cut\.npz is unreadable"):
        PlanLibrary.load(cut)
    old = tmp_path / "old.npz"
    with np.load(path) as data:
        rows = {k: data[k] for k in data.files}
    header = json.loads(str(rows.pop("header")))
    header["format_version"] = 0
    np.savez(old, header=np.array(json.dumps(header)), **rows)
    with pytest.raises(LibraryError, match=r"old\.npz has format 'twinbody_gym.plan_library' version 0"):
        PlanLibrary.load(old)


def test_a_corrupt_entry_is_skipped_and_reported(tmp_path) -> None:
    library = _small_library()
    library.rows["tau"][2, 0, 0] = np.nan
    path = tmp_path / "plans.npz"
    library.save(path)
    with pytest.warns(UserWarning, match="skipped 1 corrupt entries of 5"):
        loaded = PlanLibrary.load(path)
    assert len(loaded) == 4 and loaded.skipped == 1
    assert LIBRARY_SEED_BASE + 2 not in loaded.rows["seed"]


def test_a_library_is_never_overwritten_by_a_smaller_one(tmp_path) -> None:
    path = tmp_path / "plans.npz"
    _small_library(5).save(path)
    with pytest.raises(
        LibraryError, match=r"refusing to overwrite .*plans\.npz \(5 drops\) with a smaller library \(3\)"
    ):
        _small_library(3).save(path)
    assert len(PlanLibrary.load(path)) == 5


# ---------------------------------------------------------------------- the build
def _fake_solve(calls: list[int], fail_at: int | None, env_id, out, batch_start, jit, seeds):
    env = gym.make(env_id)
    rows = []
    for seed in seeds:
        if seed == fail_at:
            raise KeyboardInterrupt  # the build is interrupted here
        calls.append(seed)
        env.reset(seed=seed)
        drop = env.unwrapped.drop
        rows.append(PlanRecord.from_solution(seed, drop, _fake_solution(drop)))
    return rows


def test_an_interrupted_build_resumes_and_loses_no_drop(tmp_path, monkeypatch) -> None:
    out = tmp_path / "plans.npz"
    calls: list[int] = []
    monkeypatch.setattr(lib, "solve_seeds", lambda *a: _fake_solve(calls, LIBRARY_SEED_BASE + 5, *a))
    with pytest.raises(KeyboardInterrupt):
        lib.build(out, drops=8, workers=1, batch=4, jit=False, progress=False)
    assert calls == [LIBRARY_SEED_BASE + i for i in range(5)]
    # What was solved is on disk: batch 0 in the library file, drop 4 in the journal.
    assert len(PlanLibrary.load(out)) == 4 and lib.journal_path(out).exists()
    monkeypatch.setattr(lib, "solve_seeds", lambda *a: _fake_solve(calls, None, *a))
    library = lib.build(out, drops=8, workers=1, batch=4, jit=False, progress=False)
    assert calls[5:] == [LIBRARY_SEED_BASE + i for i in range(5, 8)]  # nothing solved twice
    assert sorted(library.rows["seed"]) == [LIBRARY_SEED_BASE + i for i in range(8)]
    assert not lib.journal_path(out).exists() and len(PlanLibrary.load(out)) == 8


def test_a_build_from_another_library_solves_only_the_drops_it_lacks(tmp_path, monkeypatch) -> None:
    start, out = tmp_path / "shipped.npz", tmp_path / "bigger.npz"
    _small_library(4).save(start)
    stamp = start.stat().st_mtime_ns
    calls: list[int] = []
    monkeypatch.setattr(lib, "solve_seeds", lambda *a: _fake_solve(calls, None, *a))
    library = lib.build(out, drops=6, workers=1, batch=4, jit=False, progress=False, start_from=start)
    assert calls == [LIBRARY_SEED_BASE + 4, LIBRARY_SEED_BASE + 5]
    kept = PlanLibrary.load(start)
    np.testing.assert_array_equal(library.rows["tau"][:4], kept.rows["tau"])  # its drops as they were
    assert len(PlanLibrary.load(out)) == 6 and len(kept) == 4 and start.stat().st_mtime_ns == stamp
    other = _small_library(4)
    other.header["params"]["tau_max"] = 1e-2
    other.save(tmp_path / "other.npz")
    assert lib.main(["build", "--from", str(tmp_path / "other.npz"), "--out", str(tmp_path / "new.npz"),
                     "--drops", "6", "--workers", "1", "--no-progress"]) == 2  # fmt: skip
    assert not (tmp_path / "new.npz").exists()


def test_a_library_re_solved_with_a_clearance_margin_keeps_it(tmp_path) -> None:
    """``--clearance`` with ``--warm-from``: each drop the source solved, from its own plan, with the
    R-body at least the margin above the L-body's lowest point; the header records the margin."""
    out = tmp_path / "margin.npz"
    library = lib.build(out, drops=3, workers=1, jit=False, progress=False, clearance=4e-3, warm_from=DEFAULT_LIBRARY)
    source = PlanLibrary.load(DEFAULT_LIBRARY)
    assert sorted(library.rows["seed"]) == source.solved_seeds(among_first=3)  # only what the source solved
    solved = np.isin(library.rows["status"], ["optimal", "feasible"])
    assert solved.sum() >= 1 and np.all(library.rows["clearance"][solved] >= 4e-3 - 1e-9)
    assert np.all(source.rows["clearance"][np.isin(source.rows["seed"], library.rows["seed"])] < 4e-3)
    assert library.header["ocp"]["terminal"]["clearance"] == 4e-3
    with pytest.raises(LibraryError, match="other OCP settings"):  # resumed without the margin
        lib.build(out, drops=3, workers=1, jit=False, progress=False, warm_from=DEFAULT_LIBRARY)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--clearance", "-0.001"], r"clearance must be in \[0, 0\.02\) m, got -0\.001"),
        (["--max-error-deg", "0"], r"max_error_deg must be in \(0, 10\.0\], got 0\.0"),
        (["--max-rate", "2", "--env", "TwinBody-Goal-v0"], r"max_rate must be in \(0, 1\.0\] rad/s, got 2\.0"),
    ],
)
def test_the_build_refuses_a_bad_margin(tmp_path, argv: list[str], message: str, capsys) -> None:
    out = tmp_path / "plans.npz"
    assert lib.main(["build", *argv, "--out", str(out), "--drops", "2", "--workers", "1", "--no-progress"]) == 2
    assert re.search(message, capsys.readouterr().out) and not out.exists()


def test_the_build_refuses_a_library_of_other_parameters(tmp_path) -> None:
    out = tmp_path / "plans.npz"
    library = _small_library()
    library.header["params"]["tau_max"] = 1e-2
    library.save(out)
    assert lib.main(["build", "--out", str(out), "--drops", "6", "--workers", "1", "--no-progress"]) == 2


# ---------------------------------------------------------------------- warm starts and the default library
def test_neighbours_see_the_mirror_image_and_stretch_the_torques() -> None:
    library = _small_library()
    i = 3
    drop = Drop(float(library.rows["height"][i]), library.rows["posture"][i].copy(), target=face_target("back"))
    mirror = _mirrored(drop)
    nb = library.neighbours(mirror)[0]
    assert nb.index == i and nb.mirrored and nb.distance < 1e-9
    n = int(library.rows["n"][i])
    same = library.torques(nb, np.full(n, library.rows["t_f"][i] / n))
    np.testing.assert_allclose(same, library.rows["tau"][i, :n] * [1, -1], rtol=1e-6)
    slower = library.torques(nb, np.full(2 * n, library.rows["t_f"][i] / n))  # twice the horizon
    np.testing.assert_allclose(slower[::2], same / 4, rtol=1e-6)
    moving = Drop(drop.height, drop.posture, velocity=np.r_[0.0, 0.0, 0.0, 0.1, 0.0], target=drop.target)
    assert (
        library.neighbours(moving) == []
        and library.neighbours(Drop(1.0, drop.posture, target=face_target("front"))) == []
    )


def test_library_drops_are_never_evaluation_drops() -> None:
    config = SACConfig()
    evaluation_seeds = [
        range(0, evaluate.DEFAULT_EPISODES),  # the report's drops (evaluate.py)
        range(0, 100),  # bench/expert_solve.py
        range(config.eval_seed, config.eval_seed + config.eval_episodes),  # train.py's evaluations
        range(config.demo_seed, config.demo_seed + config.demo_drops),  # SAC's own demonstrations
    ]
    assert all(r.stop <= LIBRARY_SEED_BASE for r in evaluation_seeds)
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    assert library.rows["seed"].min() >= LIBRARY_SEED_BASE and len(set(library.rows["seed"])) == len(library)
    # And the drops themselves: none of the report's drops is in the library (up to the mirror).
    env = gym.make("TwinBody-v0")
    for seed in range(evaluate.DEFAULT_EPISODES):
        env.reset(seed=seed)
        assert library.neighbours(env.unwrapped.drop, k=1)[0].distance > 1e-6


def test_the_default_library_fits_twinbody_v0_and_is_compact() -> None:
    env = gym.make("TwinBody-v0")
    library = PlanLibrary.load(DEFAULT_LIBRARY, env.unwrapped.params, env.unwrapped.dt, "back")
    assert len(library) >= 2000 and DEFAULT_LIBRARY.stat().st_size < 20e6
    summary = library.summary()
    assert summary["status"]["optimal"] + summary["status"]["feasible"] > 0.75 * len(library)


def test_the_expert_starts_from_the_library_and_lands() -> None:
    env = gym.make("TwinBody-v0")
    expert = ExpertPolicy.for_env(env)
    assert expert.ocp.library is not None and len(expert.ocp.library) >= 2000
    obs, _ = env.reset(seed=3)
    while True:
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        if terminated or truncated:
            break
    plan = expert.plans[0].solution
    assert plan.stage == "library" and plan.feasible and plan.attempts[0][:2] == ("library", "hard")
    assert info["is_success"] and info["first_contact_on_face"]


def test_an_expert_for_other_physics_warns_and_plans_without_the_default_library() -> None:
    env = gym.make("TwinBody-v0", tau_max=1e-2)
    with pytest.warns(UserWarning, match=r"without its default library: .*tau_max=0\.005, not 0\.01"):
        expert = ExpertPolicy.for_env(env)
    assert expert.ocp.library is None


def test_gravity_in_L_is_a_unit_vector_that_ignores_yaw() -> None:
    rng = np.random.default_rng(4)
    theta_L = rng.uniform(-1, 1, size=3)
    R = posture.euler123_to_matrix(theta_L)
    turned = posture.matrix_to_euler123(posture.rot_z(1.234) @ R)
    np.testing.assert_allclose(gravity_in_L(theta_L), gravity_in_L(turned), atol=1e-12)
    assert math.isclose(np.linalg.norm(gravity_in_L(theta_L)), 1.0)


def test_a_drop_the_library_holds_is_served_from_it_without_a_solve() -> None:
    env = gym.make("TwinBody-v0")
    expert = ExpertPolicy.for_env(env)
    library, ocp = expert.ocp.library, expert.ocp
    i = int(np.flatnonzero(library.rows["seed"] == library.solved_seeds()[0])[0])
    env.reset(seed=int(library.rows["seed"][i]))
    drop = env.unwrapped.drop
    plan = ocp.solve(drop)
    assert plan.message.startswith("stored in the plan library") and plan.attempts == () and plan.iterations == 0
    np.testing.assert_array_equal(plan.tau, library.rows["tau"][i, : len(plan.tau)])
    assert plan.feasible and plan.meets_criterion and plan.drop == drop
    # Another drop (1 mm higher), or the same drop under other OCP settings: not served, solved.
    higher = Drop(drop.height + 1e-3, drop.posture, target=drop.target)
    assert library.stored(higher, ocp.settings(drop.target), ocp.horizon(higher.height), plan.terminal) is None
    relaxed = LandingOCP(
        expert.params, control_period=env.unwrapped.dt, terminal=TerminalSet.relaxed(), library=library,
        stages=("library",),
    )  # fmt: skip
    solved = relaxed.solve(drop)
    assert solved.attempts and solved.attempts[0][:2] == ("library", "hard") and solved.feasible


# ---------------------------------------------------------------------- format versions
def test_a_version_1_file_reads_with_status_and_stage_by_name_and_saves_as_version_3(tmp_path) -> None:
    """The shipped library is a version 1 file (indices into the 0.6.0 tuples): it reads with the
    names and every drop with the header's goal, and written again it is version 3 with the same
    rows, whatever the solver's stage order."""
    with np.load(DEFAULT_LIBRARY) as data:
        assert json.loads(str(data["header"]))["format_version"] == 1
        raw_status, raw_stage = data["status"][:50], data["stage"][:50]
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    v1_statuses = ("optimal", "feasible", "infeasible", "failed")
    v1_stages = ("warm_start", "library", "soft", "continuation", "loops", "relaxed")
    assert list(library.rows["status"][:50]) == [v1_statuses[i] for i in raw_status]
    assert list(library.rows["stage"][:50]) == [v1_stages[i] if i >= 0 else "" for i in raw_stage]
    np.testing.assert_array_equal(library.rows["goal"], np.tile(goal_vector(face_target("back")), (len(library), 1)))
    small = PlanLibrary(library.header, {k: v[:50] for k, v in library.rows.items()})
    path = tmp_path / "v3.npz"
    small.save(path)
    with np.load(path) as data:
        assert json.loads(str(data["header"]))["format_version"] == 3
        assert list(data["stage"]) == list(small.rows["stage"])  # names on disk, not indices
    again = PlanLibrary.load(path)
    for name in ("seed", "status", "stage", "tau", "height", "goal", "hinge_error_deg"):
        np.testing.assert_array_equal(again.rows[name], small.rows[name])
    assert again.summary()["solved_by_stage"] == small.summary()["solved_by_stage"]
