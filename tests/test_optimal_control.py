"""The optimal-control expert: Table I reproduced, infeasible drops reported, the policy lands."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from twinbody_gym import posture
from twinbody_gym.cases import TABLE_I, Drop, case_drop, case_target
from twinbody_gym.dynamics import TwinBodyDynamics
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.library import DEFAULT_LIBRARY, PlanLibrary
from twinbody_gym.observation import Obs
from twinbody_gym.ocp import (
    PSI_TOLERANCE,
    STAGES,
    LandingOCP,
    Solution,
    TerminalSet,
    Weights,
    fall_horizon,
    plot_solution,
)
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.targets import face_target


@pytest.fixture(scope="module", params=[1, 2])
def case_solution(request):
    case = request.param
    return case, LandingOCP(weights=Weights.for_case(case)).solve(case_drop(case))


def test_table_I_cases_meet_their_terminal_constraints(case_solution):
    case, sol = case_solution
    p = TwinBodyParams()
    assert sol.feasible, sol.message
    q, q_dot = sol.posture_history()
    desired = TABLE_I[case]["desired"]
    np.testing.assert_allclose(np.degrees(q[-1, :3]), np.degrees(desired[:3]), atol=0.5)
    assert np.abs(q_dot[-1]).max() < 0.01 and sol.max_final_rate < 0.01
    assert np.abs(sol.tau).max() <= p.tau_max * (1 + 1e-9)
    assert sol.t[-1] <= fall_horizon(p, TABLE_I[case]["height"]) + 1e-12
    # The torques really turn the L-body: it starts tens of degrees from the target.
    assert math.degrees(np.abs(q[0, :3] - desired[:3]).max()) > 20


def test_solution_is_a_trajectory_of_the_model(case_solution):
    _, sol = case_solution
    dyn = TwinBodyDynamics(rk4_substeps=8)
    xs = dyn.simulate(sol.x[0], sol.tau, np.diff(sol.t))
    assert np.abs(xs[-1] - sol.x[-1]).max() < 1e-4


def test_plot_writes_the_paper_figure(case_solution, tmp_path):
    _, sol = case_solution
    path = tmp_path / "fig.png"
    plot_solution(sol, str(path))
    assert path.stat().st_size > 20_000


def test_an_impossible_drop_is_reported_infeasible():
    # 0.3 m, upside down: a half turn in 0.2 s is beyond any joint motion the torque bound allows.
    drop = Drop(height=0.3, posture=np.array([math.pi, 0.0, 0.0, math.pi / 2, 0.0]), target=face_target("back"))
    sol = LandingOCP().solve(drop)
    assert sol.status == "infeasible" and not sol.feasible
    assert sol.orientation_error_deg > 10 and sol.residual > 0.1
    assert np.all(np.isfinite(sol.tau)) and np.abs(sol.tau).max() <= TwinBodyParams().tau_max * (1 + 1e-9)


def test_hinge_loops_are_not_tried_for_hinge_goals_whose_soft_plan_ended_out_of_reach():
    # The impossible drop, asked to land with the hinges at 90° and 0°: its soft plan from rest ends
    # farther than retry_residual from the set, and the hinge loops, which would cost seconds for
    # nothing, are not tried; with a looser retry, or without the hinge goal, they are.
    posture0 = np.array([math.pi, 0.0, 0.0, math.pi / 2, 0.0])
    hinged = Drop(height=0.3, posture=posture0, target=face_target("back", theta_R=(math.pi / 2, 0.0)))
    far = LandingOCP(stages=("soft", "loops"), n_loops=1).solve(hinged)
    assert far.residual >= math.radians(30.0) and [a[:2] for a in far.attempts] == [("soft", "soft")]
    looser = LandingOCP(stages=("soft", "loops"), n_loops=1, retry_residual=10.0).solve(hinged)
    assert ("loops", "soft") in [a[:2] for a in looser.attempts]
    free_hinges = dataclasses.replace(hinged, target=face_target("back"))
    free = LandingOCP(stages=("soft", "loops"), n_loops=1).solve(free_hinges)
    assert free.residual >= math.radians(30.0) and ("loops", "soft") in [a[:2] for a in free.attempts]


def test_bad_settings_raise():
    with pytest.raises(ValueError, match=r"dt must be a positive multiple of control_period 0\.01, got 0\.015"):
        LandingOCP(dt=0.015)
    with pytest.raises(ValueError, match="K must be two finite weights"):
        Weights(K=(1.0, -1.0))


@pytest.mark.parametrize("case", [1, 2])
def test_expert_policy_lands_the_paper_cases_in_mujoco(case):
    env = gym.make(f"TwinBody-Case{case}-v0")
    expert = ExpertPolicy.for_env(env, weights=Weights.for_case(case))
    obs, _ = env.reset(seed=0)
    while True:
        action, _ = expert.predict(obs)
        assert action.shape == (2,) and np.all(np.abs(action) <= 1)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    assert info["orientation_error_deg"] < 1.0 and info["max_rate"] < 0.1
    # Batched observations, as from a vectorised env, give one action per row.
    actions, _ = expert.predict(np.stack([obs, obs]))
    assert actions.shape == (2, 2)


def test_expert_lands_a_random_drop_on_the_battery_face():
    env = gym.make("TwinBody-v0")
    expert = ExpertPolicy.for_env(env)
    obs, _ = env.reset(seed=3)
    while True:
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        if terminated or truncated:
            break
    assert expert.plans[0].solution.feasible
    # The R-body was kept clear of the ground: the L-body's battery face touches first.
    assert info["is_success"] and info["contact_body"] == "L" and "back" in info["contact_faces"]


def test_demo_renders_the_expert_landing(tmp_path, capsys):
    from agents.demo import main

    path = tmp_path / "frames.png"
    main(["--env", "TwinBody-Case1-v0", "--frames", str(path)])
    out = capsys.readouterr().out
    assert "success True" in out and "first contact L back" in out
    assert path.stat().st_size > 50_000


def test_weights_are_keywords_with_the_papers_defaults():
    w = Weights()
    assert w.K == pytest.approx((1 / 1.2e-3, 1 / 1e-3))
    assert w.J == pytest.approx((1 / 110, 1 / 20, 1 / 110, 1 / 110, 1 / 20))
    assert w.W == (0.0,) * 5
    assert Weights.for_case(2).K == pytest.approx((250.0, 400.0))
    with pytest.raises(ValueError, match="J must be five finite weights"):
        Weights(J=(1.0, 2.0))


def test_a_moving_drop_uses_the_full_model_and_meets_psi():
    # Released with the hinge opening and the L-body counter-rotating so that the total angular
    # momentum is zero: Ψ (all rates zero) is reachable, and the 11-state model must be used.
    drop = case_drop(1)
    dyn = TwinBodyDynamics()
    theta_R_dot = np.array([0.5, -0.3])
    omega_L = np.asarray(dyn.connection(drop.posture[3:5])) @ theta_R_dot
    q_dot = np.r_[posture.body_rates_to_euler_rates(drop.posture[:3], omega_L), theta_R_dot]
    moving = Drop(height=drop.height, posture=drop.posture, velocity=q_dot, target=drop.target)
    assert not moving.at_rest
    assert np.abs(np.asarray(dyn.angular_momentum(dyn.state_from_posture(moving.posture, q_dot)))).max() < 1e-15
    sol = LandingOCP(weights=Weights.for_case(1)).solve(moving)
    assert sol.feasible and sol.max_final_rate < 0.01 and sol.orientation_error_deg < 0.5
    np.testing.assert_allclose(sol.x[0, 6:11], np.r_[omega_L, theta_R_dot], atol=1e-12)


def test_expert_taking_over_mid_fall_plans_from_the_current_state():
    env = gym.make("TwinBody-Case1-v0")
    obs, _ = env.reset(seed=0)
    for _ in range(10):  # 0.1 s of free fall before the expert is switched on
        obs, *_ = env.step(np.zeros(2))
    expert = ExpertPolicy.for_env(env, weights=Weights.for_case(1))
    while True:
        obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
        if terminated or truncated:
            break
    plan = expert.plans[0].solution
    assert plan.t[0] == pytest.approx(0.1, abs=1e-9) and plan.feasible
    assert info["is_success"] and info["orientation_error_deg"] < 1.0


def _bench_drop(seed: int) -> Drop:
    env = gym.make("TwinBody-v0")
    env.reset(seed=seed)
    return env.unwrapped.drop


@pytest.fixture(scope="module")
def criterion_solution():
    return LandingOCP(library=None).solve(_bench_drop(3))


def test_a_face_drop_is_solved_into_the_success_criterion_with_margins(criterion_solution):
    sol = criterion_solution
    ts = sol.terminal
    assert ts == TerminalSet() and ts.kind == "criterion" and sol.status == "optimal"
    assert sol.orientation_error_deg <= ts.max_error_deg + 1e-4 and sol.max_final_rate <= ts.max_rate + 1e-4
    assert sol.clearance >= ts.clearance - 1e-7 and sol.meets_criterion and sol.residual < 1e-4
    # The exact Ψ stays an option: the face exactly down and every rate zero.
    exact = LandingOCP(terminal=TerminalSet.exact()).solve(_bench_drop(3))
    assert exact.feasible and exact.orientation_error_deg < 1e-3 and exact.max_final_rate < 1e-4
    assert exact.energy > sol.energy  # the point Ψ costs more than the criterion's set


def test_the_residual_counts_the_clearance(criterion_solution):
    """A plan that ends with the R-body too close to (or below) the L-body's lowest point is outside
    the terminal set, the farther the more; below it, it fails the criterion (R would touch first)."""
    import dataclasses

    def ending(clearance: float) -> Solution:
        return dataclasses.replace(criterion_solution, clearance=clearance)

    margin = criterion_solution.terminal.clearance
    assert criterion_solution.residual < PSI_TOLERANCE and ending(2 * margin).residual < PSI_TOLERANCE
    assert 0 < ending(margin / 2).residual < ending(0.0).residual < ending(-1e-3).residual
    assert ending(margin / 2).meets_criterion and not ending(-1e-3).meets_criterion


@pytest.mark.parametrize("stage", STAGES)
def test_each_stage_of_the_cascade_solves_on_its_own(stage, criterion_solution):
    drop = _bench_drop(3)
    library = None
    if stage == "library":  # a library that knows a neighbour: the drop's mirror image
        from twinbody_gym.library import LIBRARY_SEED_BASE, PlanLibrary, PlanRecord

        ocp = LandingOCP()
        library = PlanLibrary.empty(PlanLibrary.header_for(ocp, "TwinBody-v0", "back"))
        library.add([PlanRecord.from_solution(LIBRARY_SEED_BASE, drop, criterion_solution)])
        mirror = posture.matrix_to_euler123(
            np.diag([-1.0, 1, 1]) @ posture.euler123_to_matrix(drop.posture[:3]) @ np.diag([-1.0, 1, 1])
        )
        drop = Drop(drop.height, np.r_[mirror, drop.posture[3], -drop.posture[4]], target=drop.target)
    ocp = LandingOCP(library=library, stages=(stage,))
    sol = ocp.solve(drop, warm_start=criterion_solution if stage.startswith("warm") else None)
    assert sol.feasible and sol.stage == stage and sol.meets_criterion
    assert {a[0] for a in sol.attempts} == {stage}
    if stage in ("warm_start", "library"):  # straight to the hard problem, no soft plan first
        assert [a[1] for a in sol.attempts] == ["hard"]
    if stage == "warm_start":  # from the solution itself, fewer iterations than the cascade from rest
        # (77 against 92 with CasADi 3.8.1 and 3.8.2. The library's mirror image is not held to it:
        # IPOPT restarts its barrier from a primal start, 78 iterations with 3.8.1 and 94 with 3.8.2.)
        assert sol.iterations < criterion_solution.iterations
    if stage == "warm_relaxed":  # the soft plan from the start, then the criterion's thinnest margins from it
        assert [a[1] for a in sol.attempts] == ["soft", "hard"] and sol.terminal == TerminalSet.relaxed()
        assert ocp.solve(drop).stage != stage  # and without a start, nothing to start from


def test_bad_stages_and_terminal_sets_raise():
    with pytest.raises(ValueError, match=r"stages must be a non-empty subset of .*got \('guess',\)"):
        LandingOCP(stages=("guess",))
    with pytest.raises(ValueError, match="max_error_deg must be in"):
        TerminalSet(max_error_deg=12.0)
    with pytest.raises(ValueError, match="kind must be 'exact' or 'criterion', got 'loose'"):
        TerminalSet(kind="loose")
    with pytest.raises(ValueError, match=r"criterion must be a terminal set of kind 'criterion', got .*kind='exact'"):
        LandingOCP(criterion=TerminalSet.exact())


def test_the_criterion_margins_apply_to_face_and_hinge_goals_only():
    """``LandingOCP(criterion=...)``: the set of face goals and of goals that fix the hinges;
    an orientation goal keeps the paper's Ψ; the settings record the margins only where they
    are not the default (so older libraries' headers read the same)."""
    margins = TerminalSet(max_error_deg=2.5, max_rate=0.25)
    ocp = LandingOCP(criterion=margins)
    assert TerminalSet.for_target(face_target("back"), margins) == margins
    assert TerminalSet.for_target(face_target("back", (math.pi / 2, 0.0)), margins) == margins
    orientation = case_target(2)
    assert not orientation.fixes_hinges and TerminalSet.for_target(orientation, margins).kind == "exact"
    assert ocp.settings(None)["criterion"] == margins.to_dict()
    assert ocp.settings(face_target("back"))["terminal"] == margins.to_dict()
    assert "criterion" not in LandingOCP().settings(None)


def _fly(env, expert, obs, episode_start=True):
    while True:
        action, _ = expert.predict(obs, episode_start=np.array([episode_start]) if episode_start is not None else None)
        episode_start = False if episode_start is not None else None
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


@pytest.mark.parametrize("frequency", [20, 40, 50, 100, 200])
def test_the_expert_lands_case_1_at_every_control_rate(frequency):
    env = gym.make("TwinBody-Case1-v0", control_frequency=frequency)
    expert = ExpertPolicy.for_env(env, weights=Weights.for_case(1))
    assert expert.ocp.dt / env.unwrapped.dt == pytest.approx(round(expert.ocp.dt / env.unwrapped.dt))
    obs, _ = env.reset(seed=0)
    info = _fly(env, expert, obs)
    assert info["is_success"] and info["orientation_error_deg"] < 2.0


def test_the_expert_notices_a_new_drop_without_episode_start():
    env = gym.make("TwinBody-v0")
    expert = ExpertPolicy.for_env(env)
    obs_a, _ = env.reset(seed=3)
    expert.predict(obs_a)
    plan_a = expert.plans[0]
    expert.predict(obs_a)  # the same observation again: the same step, the same plan
    assert expert.plans[0] is plan_a
    obs_b, _ = env.reset(seed=5)  # reset -> predict with no episode_start: a new drop at the same time
    expert.predict(obs_b)
    assert expert.plans[0] is not plan_a
    np.testing.assert_allclose(expert.plans[0].x_ref[0, 4:6], obs_b[Obs.theta_R])
    info = _fly(env, expert, obs_b, episode_start=None)
    assert info["is_success"]


def test_a_moving_drop_at_gimbal_lock_is_planned_from_body_rates():
    # θL2 = 90°: Euler-angle rates are undefined there; the expert must not need them.
    env = gym.make("TwinBody-Case1-v0")
    expert = ExpertPolicy.for_env(env, weights=Weights.for_case(1))
    q = np.r_[0.3, math.pi / 2, 0.2, 1.2, 0.3]
    obs, _ = env.reset(options={"posture": q, "velocity": [0.0, 0.0, 0.0, 0.5, -0.2]})
    action, _ = expert.predict(obs, episode_start=np.array([True]))
    plan = expert.plans[0].solution
    assert np.all(np.isfinite(action)) and plan.status != "failed" and plan.zero_momentum is False
    np.testing.assert_allclose(plan.x[0, 9:11], [0.5, -0.2], atol=1e-12)


def test_a_release_within_the_rest_tolerance_counts_as_at_rest():
    drop = case_drop(1)
    nudged = Drop(drop.height, drop.posture, velocity=np.r_[0.0, 0.0, 0.0, 1e-12, 0.0], target=drop.target)
    assert nudged.at_rest
    sol = LandingOCP(weights=Weights.for_case(1), stages=("soft",)).solve(nudged)
    assert sol.zero_momentum and sol.feasible
    env = gym.make("TwinBody-Case1-v0")
    env.reset(options={"velocity": nudged.velocity})
    assert env.unwrapped.drop.at_rest


def test_an_iteration_budget_cuts_the_search_of_a_drop_out_of_reach():
    drop = Drop(height=0.3, posture=np.array([math.pi, 0.0, 0.0, math.pi / 2, 0.0]), target=face_target("back"))
    sol = LandingOCP(iteration_budget=120).solve(drop)
    assert sol.status == "infeasible" and np.all(np.isfinite(sol.tau))
    # No NLP starts once 120 iterations are spent; the one running then may finish (at most 300).
    spent = np.cumsum([a[2] for a in sol.attempts])
    assert np.all(spent[:-1] < 120) and sol.iterations <= 120 + 300
    with pytest.raises(ValueError, match="iteration_budget must be a positive integer or None, got 0"):
        LandingOCP(iteration_budget=0)


def test_a_replan_in_flight_starts_now_from_the_rest_of_the_plan_and_lands() -> None:
    """``ExpertPolicy.replan``: a new plan from a mid-flight state, warm-started from the rest of
    the current plan; the expert's own plan stays; flown from there, the new plan lands."""
    env = gym.make("TwinBody-v0")
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    seed = int(library.rows["seed"][np.flatnonzero(library.rows["status"] == "optimal")[0]])  # a solved drop
    obs, _ = env.reset(seed=seed)
    expert = ExpertPolicy.for_env(env)
    for k in range(10):
        obs, *_ = env.step(expert.predict(obs, episode_start=np.array([k == 0]))[0])
    own = expert.plans[0]
    plan = expert.replan(obs)
    assert expert.plans[0] is own
    assert plan.solution.t[0] == pytest.approx(0.1, abs=1e-9) and plan.solution.feasible
    assert plan.solution.attempts[0][0] == "warm_start"
    for u in plan.u_ref:  # fly the new plan open-loop: the model mismatch is small over the rest
        obs, _, terminated, _, info = env.step(u)
        if terminated:
            break
    while not terminated:
        obs, _, terminated, _, info = env.step(expert.predict(obs)[0])
    assert info["orientation_error_deg"] < 10.0


def test_the_old_import_path_and_commands_still_work() -> None:
    """0.7.0 made the solver a package; users' imports and commands of 0.6.0 keep working."""
    import subprocess
    import sys

    import twinbody_gym.ocp as ocp
    from twinbody_gym import optimal_control

    for name in ("LandingOCP", "Solution", "TerminalSet", "Weights", "STAGES", "JIT_MIN_SOLVES", "plot_solution"):
        assert getattr(optimal_control, name) is getattr(ocp, name)
    for module in ("twinbody_gym.optimal_control", "twinbody_gym.ocp"):
        out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "--case" in out.stdout, out.stderr
    out = subprocess.run(
        [sys.executable, "-m", "twinbody_gym.library", "info"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0 and '"drops": 3000' in out.stdout, out.stderr


def test_a_solution_is_immutable_and_its_status_one_of_four() -> None:
    import dataclasses

    from twinbody_gym.ocp import STATUSES

    sol = LandingOCP(stages=("soft",)).solve(case_drop(1))
    assert sol.status in STATUSES and isinstance(sol.attempts, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.status = "optimal"
    with pytest.raises(ValueError, match="status must be one of"):
        dataclasses.replace(sol, status="converged")


def test_table_I_case_1_with_its_desired_hinge_angles_is_solved_into_the_criterion() -> None:
    """Table I's whole desired q, the hinge angles too (the paper's Ψ leaves them free): the
    default terminal set is then the criterion's, hinges within the margin."""
    drop = dataclasses.replace(case_drop(1), target=case_target(1, hinges=True))
    solution = LandingOCP(TwinBodyParams(), Weights.for_case(1)).solve(drop)
    assert solution.feasible and solution.terminal.kind == "criterion" and solution.meets_criterion
    margin = solution.terminal.max_hinge_error_deg
    assert margin == pytest.approx(5.0) and solution.hinge_error_deg <= margin + 1e-6
    np.testing.assert_allclose(
        np.degrees(solution.x[-1, 4:6]), np.degrees(TABLE_I[1]["desired"][3:5]), atol=margin + 1e-6
    )
    exact = LandingOCP(TwinBodyParams(), Weights.for_case(1), terminal=TerminalSet.exact()).solve(drop)
    assert exact.hinge_error_deg < 1e-3 or not exact.feasible  # Ψ = 0 and the hinges: exactly, when it is met


def test_compile_leaves_no_derivative_for_a_solve_to_compile(tmp_path) -> None:
    """With ``jit``, :meth:`Transcription.compile` compiles every derivative of the dynamics an NLP
    asks for, so no solve compiles in flight: hard and soft NLPs of both models, of one interval (a
    re-plan near touchdown, whose derivatives CasADi asks with fewer directions; compiled in the
    fall they took 23-45 s before 0.28.0) and of three, add no compiled file. A fresh process with
    its own temporary folder, where CasADi writes the C code it compiles."""
    code = """
import glob, itertools
from twinbody_gym.ocp import Weights
from twinbody_gym.ocp.transcription import Transcription
from twinbody_gym.params import TwinBodyParams
tr = Transcription(TwinBodyParams(), Weights(), 300, True)
tr.compile()
compiled = set(glob.glob("jit_tmp*.c", root_dir=TMP))
assert compiled, "nothing was compiled"
for n, yaw_free, soft, at_rest in itertools.product((1, 3), (True, False), (True, False), (True, False)):
    tr.trial_solve(n, yaw_free, soft, at_rest)
    new = set(glob.glob("jit_tmp*.c", root_dir=TMP)) - compiled
    assert not new, f"n={n} yaw_free={yaw_free} soft={soft} at_rest={at_rest} compiled {len(new)} more"
print("ok", len(compiled))
"""
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    run = subprocess.run([sys.executable, "-c", f"TMP = {str(tmp_path)!r}\n{code}"], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split()[0] == "ok"
