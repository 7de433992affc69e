"""The plan library of ``TwinBody-Goal-v0``: a goal per drop (format version 3), descriptors and the
mirror extended to goals, the expert's warm starts and cache on the goal env."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import twinbody_gym.library.build as lib
from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.goals import GOAL_KINDS, goal_kind, goal_vector, target_from_vector
from twinbody_gym.ids import ENV_ID, GOAL_ENV_ID
from twinbody_gym.library import DEFAULT_LIBRARY, LibraryError, PlanLibrary
from twinbody_gym.library.plans import DEFAULT_LIBRARIES, MAX_NEIGHBOUR_DISTANCE
from twinbody_gym.observation import Goal
from twinbody_gym.ocp import LandingOCP, TerminalSet
from twinbody_gym.symmetry import mirror_goal, mirror_posture
from twinbody_gym.targets import FACE_NORMALS, Target, face_target

GOAL_LIBRARY = DEFAULT_LIBRARIES[GOAL_ENV_ID]


@pytest.fixture(scope="module")
def library() -> PlanLibrary:
    env = gym.make(GOAL_ENV_ID)
    return PlanLibrary.for_env(GOAL_LIBRARY, env)


@pytest.fixture(scope="module")
def ocp() -> LandingOCP:
    env = gym.make(GOAL_ENV_ID)
    return LandingOCP(env.unwrapped.params, control_period=env.unwrapped.dt)


def _row_drop(library: PlanLibrary, i: int) -> Drop:
    r = library.rows
    return Drop(float(r["height"][i]), r["posture"][i].astype(float), target=target_from_vector(r["goal"][i]))


def _solved_row(library: PlanLibrary, kind: str, faces: tuple[str, ...] | None = None) -> int:
    """The first solved row of a goal kind (with one of these faces)."""
    for i in library.rows["seed"].argsort():
        i = int(i)
        drop = _row_drop(library, i)
        if library.rows["status"][i] in ("optimal", "feasible") and goal_kind(drop.target) == kind:
            if faces is None or drop.target.face in faces:
                return i
    raise AssertionError(f"the goal library holds no solved {kind} drop with a face of {faces}")


def _turned(drop: Drop, yaw: float) -> Drop:
    """The drop and its goal turned together about the vertical."""
    R0 = posture.rot_z(yaw) @ posture.euler123_to_matrix(drop.posture[:3])
    t = drop.target
    target = t if t.yaw_free else Target(name=t.name, R=posture.rot_z(yaw) @ t.R, theta_R=t.theta_R)
    return Drop(drop.height, np.r_[posture.matrix_to_euler123(R0), drop.posture[3:5]], target=target)


def _mirror(drop: Drop) -> Drop:
    return Drop(drop.height, mirror_posture(drop.posture), target=target_from_vector(mirror_goal(goal_vector(drop.target))))


def test_the_goal_library_fits_the_goal_env_and_holds_every_goal_kind(library) -> None:
    assert library.header["target"] is None and library.header["ocp"]["terminal"] is None
    assert len(library) >= 2000 and GOAL_LIBRARY.stat().st_size < 20e6
    solved = library.summary()["solved_by_goal_kind"]
    assert all(int(solved[k].split("/")[0]) > 0 for k in GOAL_KINDS), solved
    # Every row's goal is one the env draws: a face or an orientation, hinges free or named.
    kinds = {goal_kind(target_from_vector(g)) for g in library.rows["goal"]}
    assert kinds == set(GOAL_KINDS)
    with pytest.raises(LibraryError, match=f"holds drops of {GOAL_ENV_ID}, not of {ENV_ID}"):
        PlanLibrary.for_env(GOAL_LIBRARY, gym.make(ENV_ID))
    with pytest.raises(LibraryError, match=f"holds drops of {ENV_ID}, not of {GOAL_ENV_ID}"):
        PlanLibrary.for_env(DEFAULT_LIBRARY, gym.make(GOAL_ENV_ID))


def test_goal_vectors_name_their_target_back() -> None:
    for face in FACE_NORMALS:
        for theta_R in (None, (1.5707963267948966, 0.0)):
            target = face_target(face, theta_R)
            assert target_from_vector(goal_vector(target)) == target
            assert target_from_vector(goal_vector(target).astype(np.float32)).face == face  # float32 storage
    R = posture.euler123_to_matrix([0.3, -0.2, 1.1])
    back = target_from_vector(goal_vector(Target(name="orientation", R=R, theta_R=(3.0, 0.1))))
    np.testing.assert_array_equal(back.R, R)
    assert back.theta_R == (3.0, 0.1) and not back.yaw_free
    with pytest.raises(ValueError, match="a goal vector has 13 finite entries"):
        target_from_vector(np.zeros(10))


def test_a_mirrored_face_goal_is_served_by_the_mirror_image(library, ocp) -> None:
    """side_left and side_right trade places under the mirror: a drop to one is served by a stored
    drop to the other, with mirrored torques, and they solve it from the first start."""
    i = _solved_row(library, "face", ("side_left", "side_right"))
    drop = _row_drop(library, i)
    mirror = _mirror(drop)
    assert {drop.target.face, mirror.target.face} == {"side_left", "side_right"}
    nb = library.neighbours(mirror)[0]
    assert nb.index == i and nb.mirrored and nb.distance < 1e-9
    only_library = LandingOCP(ocp.params, control_period=ocp.control_period, library=library, stages=("library",))
    plan = only_library.solve(mirror)
    assert plan.attempts[0][:2] == ("library", "hard") and plan.feasible and plan.meets_criterion


def test_an_orientation_goal_turned_with_its_drop_about_the_vertical_is_the_same_problem(library, ocp) -> None:
    """R_0ᵀR* is the descriptor: the drop and its goal turned together have distance 0 to the stored
    drop, take its torques and solve from them; it is not the stored drop itself (its states are in
    the world frame), so it is not served from the cache."""
    i = _solved_row(library, "orientation")
    drop = _row_drop(library, i)
    turned = _turned(drop, 2.0)
    nb = library.neighbours(turned)[0]
    assert nb.index == i and not nb.mirrored and nb.distance < 1e-6
    dts = ocp.horizon(turned.height)
    assert library.stored(turned, ocp.settings(turned.target), dts, TerminalSet.for_target(turned.target)) is None
    only_library = LandingOCP(ocp.params, control_period=ocp.control_period, library=library, stages=("library",))
    plan = only_library.solve(turned)
    assert plan.attempts[0][:2] == ("library", "hard") and plan.feasible
    # Another goal for the same drop (the orientation turned, the drop not) is another problem.
    other = Drop(drop.height, drop.posture, target=_turned(drop, 2.0).target)
    assert library.neighbours(other)[0].distance > 1.0


def test_a_goal_with_other_hinge_angles_finds_no_neighbour_with_these(library) -> None:
    i = _solved_row(library, "face_hinge")
    drop = _row_drop(library, i)
    assert library.neighbours(drop)[0].index == i
    free = Drop(drop.height, drop.posture, target=face_target(drop.target.face))
    goals = library.rows["goal"]
    assert all(not np.array_equal(goals[nb.index], goals[i]) for nb in library.neighbours(free))
    odd = Drop(drop.height, drop.posture, target=face_target(drop.target.face, (0.5, 0.25)))  # no row has it
    assert library.neighbours(odd) == [] and not library.applies_to(odd)


def test_the_expert_flies_a_goal_library_drop_from_its_cache_and_lands(library) -> None:
    env = gym.make(GOAL_ENV_ID)
    expert = ExpertPolicy.for_env(env)
    assert expert.ocp.library is not None and expert.ocp.library.path == GOAL_LIBRARY
    i = _solved_row(library, "face_hinge")
    obs, info = env.reset(seed=int(library.rows["seed"][i]))
    assert info["goal_kind"] == "face_hinge"
    while True:
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        if terminated or truncated:
            break
    plan = expert.plans[0].solution
    assert plan.message.startswith("stored in the plan library") and plan.iterations == 0
    assert plan.hinge_error_deg == pytest.approx(float(library.rows["hinge_error_deg"][i]))
    assert info["is_success"]


def test_the_build_makes_a_library_of_goals(tmp_path, monkeypatch) -> None:
    """``build --env TwinBody-Goal-v0`` records each drop's own goal (here with a stand-in solver)."""
    from tests.test_library import _fake_solve

    monkeypatch.setattr(lib, "solve_seeds", lambda *a: _fake_solve([], None, *a))
    out = tmp_path / "goals.npz"
    library = lib.build(out, drops=6, env_id=GOAL_ENV_ID, workers=1, batch=3, jit=False, progress=False)
    env = gym.make(GOAL_ENV_ID)
    for seed, goal in zip(library.rows["seed"], library.rows["goal"]):
        env.reset(seed=int(seed))
        np.testing.assert_array_equal(goal, goal_vector(env.unwrapped.target))
    assert library.header["target"] is None and library.header["env_id"] == GOAL_ENV_ID


def test_neighbours_farther_than_the_gate_are_not_handed_to_the_solver(library, ocp) -> None:
    """A start from a far neighbour costs a hard NLP and rarely converges (``MAX_NEIGHBOUR_DISTANCE``)."""
    env = gym.make(GOAL_ENV_ID)
    near = far = None
    for seed in range(200):
        env.reset(seed=seed)
        drop = env.unwrapped.drop
        nbs = library.neighbours(drop)
        if nbs and nbs[0].distance > MAX_NEIGHBOUR_DISTANCE and far is None:
            far = drop
        if nbs and nbs[-1].distance < MAX_NEIGHBOUR_DISTANCE and near is None:
            near = drop
    assert far is not None and near is not None
    assert library.guesses(far, ocp.horizon(far.height)) == []
    assert len(library.guesses(near, ocp.horizon(near.height))) == library.k


def test_a_goal_library_re_solved_with_margins_labels_its_face_goals_inside_them(tmp_path) -> None:
    """``build --env TwinBody-Goal-v0 --warm-from shipped --max-error-deg 2.5 --max-rate 0.25
    --clearance 0.003``: the face goals' plans end inside the narrower set (the shipped ones at its
    5° edge), the header records the margins, and the expert of that file (``process_expert``, the
    DAgger labeller) has them, so it flies the stored plan without solving."""
    from twinbody_gym.expert import process_expert

    margins = {"max_error_deg": 2.5, "max_rate": 0.25, "clearance": 3e-3}
    out = tmp_path / "margins.npz"
    library = lib.build(out, drops=7, env_id=GOAL_ENV_ID, workers=1, jit=False, progress=False,
                        warm_from=GOAL_LIBRARY, **margins)  # fmt: skip
    source = PlanLibrary.load(GOAL_LIBRARY)
    assert library.header["ocp"]["terminal"] is None
    assert library.criterion == TerminalSet(**margins)
    rows = library.rows
    faces = [i for i in range(len(library)) if rows["status"][i] == "optimal" and rows["goal"][i][Goal.yaw_free] == 1.0]
    assert faces, "no face goal among the first drops re-solved"
    i = faces[0]
    seed = int(rows["seed"][i])
    # (within IPOPT's constraint tolerance)
    assert rows["orientation_error_deg"][i] <= 2.5 + 1e-3 and rows["max_final_rate"][i] <= 0.25 + 1e-3
    assert rows["clearance"][i] >= 3e-3 - 1e-6
    assert source.rows["orientation_error_deg"][list(source.rows["seed"]).index(seed)] > 2.5  # the old plan is outside
    env = gym.make(GOAL_ENV_ID)
    expert = process_expert(env, jit=False, library=str(out))
    assert expert.ocp.criterion == TerminalSet(**margins)
    obs, _ = env.reset(seed=seed)
    expert.predict(obs, episode_start=np.array([True]))
    assert expert.plans[0].solution.iterations == 0  # served from the file
    with pytest.raises(LibraryError, match="other OCP settings"):  # resumed without the margins
        lib.build(out, drops=7, env_id=GOAL_ENV_ID, workers=1, jit=False, progress=False, warm_from=GOAL_LIBRARY)


def test_a_build_of_some_goal_kinds_solves_only_their_drops(tmp_path, monkeypatch) -> None:
    """``build --goal-kinds face,face_hinge``: of the first drops, only those whose goal is of these
    kinds are solved (here with a stand-in solver); a later build without it fills in the rest."""
    from tests.test_library import _fake_solve

    monkeypatch.setattr(lib, "solve_seeds", lambda *a: _fake_solve([], None, *a))
    out = tmp_path / "faces.npz"
    kinds = ("face", "face_hinge")
    library = lib.build(out, drops=12, env_id=GOAL_ENV_ID, workers=1, jit=False, progress=False, goal_kinds=kinds)
    env = gym.make(GOAL_ENV_ID)
    expected = [s for s in range(lib.LIBRARY_SEED_BASE, lib.LIBRARY_SEED_BASE + 12) if lib.drop_goal_kind(env, s) in kinds]
    assert 0 < len(expected) < 12  # the first 12 drops hold other kinds too
    assert sorted(library.rows["seed"].tolist()) == expected
    assert {goal_kind(target_from_vector(g)) for g in library.rows["goal"]} <= set(kinds)
    assert len(lib.build(out, drops=12, env_id=GOAL_ENV_ID, workers=1, jit=False, progress=False)) == 12


@pytest.mark.parametrize(
    ("env_id", "kinds", "message"),
    [
        (GOAL_ENV_ID, "face,sideways", r"unknown goal kind\(s\) \['sideways'\]; known: \['face', 'face_hinge'"),
        (ENV_ID, "face", r"goal kinds apply to an env of many goals; TwinBody-v0's drops all have the target 'back'"),
    ],
)
def test_a_build_refuses_bad_goal_kinds(tmp_path, capsys, env_id: str, kinds: str, message: str) -> None:
    out = tmp_path / "plans.npz"
    argv = ["build", "--env", env_id, "--goal-kinds", kinds, "--out", str(out), "--drops", "2", "--workers", "1"]
    assert lib.main([*argv, "--no-progress"]) == 2
    assert re.search(message, capsys.readouterr().out) and not out.exists()
