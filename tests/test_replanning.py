"""The time budget of a solve and the expert that re-plans in flight (twinbody_gym.replanning)."""

import math
import time

import gymnasium as gym
import numpy as np
import pytest

import twinbody_gym  # noqa: F401
from twinbody_gym.cases import Drop
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.library import DEFAULT_LIBRARY, PlanLibrary
from twinbody_gym.ocp import LandingOCP
from twinbody_gym.replanning import MIN_REMAINING_STEPS, REPLAN_ITERATIONS, ReplanningExpert
from twinbody_gym.rollout import episode
from twinbody_gym.targets import face_target


def _drop(seed: int) -> Drop:
    env = gym.make("TwinBody-v0")
    env.reset(seed=seed)
    return env.unwrapped.drop


def test_a_spent_time_budget_stops_ipopt_and_returns_the_best_plan_so_far() -> None:
    """Drop 3 takes a soft and a hard NLP (tens of iterations) without a budget; with a budget far
    below one iteration, IPOPT is stopped at its first iteration and no further NLP starts."""
    drop = _drop(3)
    free = LandingOCP(library=None).solve(drop)
    assert free.status == "optimal" and free.iterations > 20
    cut = LandingOCP(library=None, time_budget=1e-6).solve(drop)
    assert cut.status == "infeasible" and np.all(np.isfinite(cut.tau))
    assert all(a[3] == "User_Requested_Stop" and a[2] <= 1 for a in cut.attempts)
    assert cut.iterations <= 2


@pytest.mark.parametrize("bad", [0, -1.0, math.inf, math.nan, "1"])
def test_bad_time_budgets_raise(bad) -> None:
    with pytest.raises(ValueError, match=f"time_budget must be a finite number of seconds > 0 or None, got {bad!r}"):
        LandingOCP(time_budget=bad)


def test_a_release_with_spin_starts_from_the_librarys_drops_at_rest() -> None:
    """``solve_state(..., like=drop)``: a solved library drop released with 0.2 rad/s of spin is
    solved from its own stored torques (the ``library`` stage), not from scratch."""
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    seed = int(library.rows["seed"][np.flatnonzero(library.rows["status"] == "optimal")[0]])
    drop = _drop(seed)
    ocp = LandingOCP(library=library)
    x0 = np.array(ocp.dynamics.state_from_posture(drop.posture, np.zeros(5))).ravel()
    x0[6:9] = [0.2, 0.0, 0.0]  # the L-body turning about its x axis
    with_library = ocp.solve_state(x0, drop.height, drop.target, like=drop)
    assert with_library.stage == "library" and with_library.feasible and not with_library.zero_momentum
    # It cannot stop turning; its hinges can, within the terminal set's rate bound.
    assert np.abs(with_library.x[-1, 9:11]).max() <= with_library.terminal.max_rate + 1e-6
    without = ocp.solve_state(x0, drop.height, drop.target)
    assert without.attempts[0][0] != "library"


def _solved_seed() -> int:
    library = PlanLibrary.load(DEFAULT_LIBRARY)
    return int(library.rows["seed"][np.flatnonzero(library.rows["status"] == "optimal")[0]])


def test_the_replanning_expert_replans_on_its_period_and_lands() -> None:
    """A generous budget (deterministic: IPOPT's iteration limit ends each re-plan, not the clock):
    re-plans every 50 ms until MIN_REMAINING_STEPS before the horizon; the drop lands."""
    env = gym.make("TwinBody-v0", motor_time_constant=0.01)  # a lag the plans do not know
    expert = ReplanningExpert.for_env(env, replan_budget=30.0, first_plan_budget=None)
    steps = episode(env, expert, _solved_seed())
    assert steps[-1].info["is_success"]
    times = np.array([r.t for r in expert.replans])
    assert len(times) >= 3 and np.allclose(np.diff(times), 0.05)
    n = len(expert.plans[0].u_ref) + round(expert.plans[0].solution.t[0] / env.unwrapped.dt)  # steps to the horizon
    assert times[-1] <= (n - MIN_REMAINING_STEPS) * env.unwrapped.dt + 1e-9
    assert any(r.accepted for r in expert.replans)
    summary = expert.replan_summary()
    assert summary["replans"] == len(times) and 0 < summary["seconds_median"] <= summary["seconds_p95"]


def test_a_failed_replan_keeps_the_current_plan() -> None:
    """Re-plans cut to one IPOPT iteration cannot meet the terminal set: at each one refused, the
    expert keeps tracking its plan (the same object) and records the refusal; it lands the drop."""
    env = gym.make("TwinBody-v0")
    expert = ReplanningExpert.for_env(env, replan_iterations=1, replan_budget=30.0)
    obs, _ = env.reset(seed=_solved_seed())
    terminated, k, refusals = False, 0, 0
    while not terminated:
        before, count = expert.plans.get(0), len(expert.replans)
        action, _ = expert.predict(obs, episode_start=np.array([k == 0]))
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1)
        if len(expert.replans) > count and not expert.replans[-1].accepted:
            assert expert.plans[0] is before
            refusals += 1
        obs, _, terminated, _, info = env.step(action)
        k += 1
    assert refusals >= 1 and all(r.iterations <= 1 for r in expert.replans)
    assert info["is_success"]


def test_an_iteration_budget_with_stop_at_budget_stops_ipopt_inside_its_last_nlp() -> None:
    """Without it the NLP running when the budget is spent finishes (the test in
    test_optimal_control.py); with it IPOPT stops at the budget's last iteration exactly."""
    drop = Drop(height=0.3, posture=np.array([math.pi, 0.0, 0.0, math.pi / 2, 0.0]), target=face_target("back"))
    sol = LandingOCP(iteration_budget=120, stop_at_budget=True).solve(drop)
    assert sol.status == "infeasible" and np.all(np.isfinite(sol.tau))
    assert sol.iterations == 120 and sol.attempts[-1][3] == "User_Requested_Stop"
    with pytest.raises(ValueError, match="stop_at_budget needs an iteration_budget, got iteration_budget=None"):
        LandingOCP(stop_at_budget=True)


def test_iteration_budgets_make_the_replanning_expert_independent_of_the_clock(monkeypatch) -> None:
    """The same drop flown twice, the second time on a clock that runs 1,000 times fast (a machine
    1,000 times slower, as far as any time budget can tell): with iteration budgets for both its
    first plan and its re-plans the expert takes the very same actions, re-plans included."""
    env = gym.make("TwinBody-v0", motor_time_constant=0.01)  # a lag the plans do not know: re-plans differ
    drop = _drop(3)  # no library plan: the first plan runs the cascade

    def fly() -> tuple[np.ndarray, ReplanningExpert]:
        expert = ReplanningExpert.for_env(
            env,
            library=None,
            first_plan_budget=None,
            first_plan_iterations=160,
            replan_budget=None,
            replan_iterations=REPLAN_ITERATIONS,
        )
        steps = episode(env, expert, 3)
        return np.array([s.action for s in steps]), expert

    actions, expert = fly()
    assert expert.reproducible and len(expert.replans) >= 3 and drop.at_rest
    assert all(r.iterations <= REPLAN_ITERATIONS for r in expert.replans)
    real = time.perf_counter
    monkeypatch.setattr(time, "perf_counter", lambda: 1000.0 * real())
    again, slow = fly()
    assert np.array_equal(actions, again)
    assert [r.accepted for r in slow.replans] == [r.accepted for r in expert.replans]
    with pytest.raises(ValueError, match="first_plan_iterations must be a positive integer or None, got 0"):
        ReplanningExpert(first_plan_iterations=0)
    with pytest.raises(ValueError, match="give first_plan_iterations or iteration_budget, not both"):
        ReplanningExpert(first_plan_iterations=10, iteration_budget=10)


def test_the_replanning_expert_refuses_bad_settings() -> None:
    for kwargs, message in (
        ({"replan_period": 0.0}, "replan_period must be a finite number of seconds > 0, got 0.0"),
        ({"replan_budget": -1}, "replan_budget must be a finite number of seconds > 0 or None, got -1"),
        ({"replan_iterations": 0}, "replan_iterations must be a positive integer, got 0"),
        ({"replan_dt": math.nan}, "replan_dt must be a finite number of seconds > 0, got nan"),
        ({"first_plan_budget": 0}, "time_budget must be a finite number of seconds > 0 or None, got 0"),
    ):
        with pytest.raises(ValueError, match=message):
            ReplanningExpert(**kwargs)


def test_the_plan_once_expert_keeps_its_plan_for_the_whole_drop() -> None:
    env = gym.make("TwinBody-v0")
    expert = ExpertPolicy.for_env(env)
    obs, _ = env.reset(seed=_solved_seed())
    expert.predict(obs, episode_start=np.array([True]))
    plan = expert.plans[0]
    for _ in range(20):
        obs, *_ = env.step(expert.predict(obs)[0])
    assert expert.plans[0] is plan and face_target("back") == plan.target


def test_the_expert_leads_its_commands_by_the_motors_lag() -> None:
    """``_lead``: the first-order motor, started where the expert's estimate says, applies on
    average over the next control period the torque the expert wants (until the command clips)."""
    expert = ExpertPolicy(motor_time_constant=0.01, control_period=0.01, library=None)
    h, T = 0.01, 0.01
    a = np.zeros(2)
    for wanted in (np.array([0.2, -0.1]), np.array([0.25, 0.05]), np.array([0.0, 0.0])):
        c = expert._lead(0, wanted)
        t = np.linspace(0.0, h, 2001)
        applied = c + (a - c) * np.exp(-t[:, None] / T)
        assert np.allclose(np.trapezoid(applied, t, axis=0) / h, wanted, atol=1e-6)
        a = applied[-1]
    assert np.all(np.abs(expert._lead(0, np.array([1.0, -1.0]))) <= 1.0)  # clipped to the bounds


def test_knowing_the_motors_lag_lands_what_ignoring_it_misses() -> None:
    """Drop 1001 with a 10 ms motor lag: the expert that leads its commands (``for_env`` reads the
    env's time constant) lands it; told the motors have none, its deadbeat hold overshoots."""
    env = gym.make("TwinBody-v0", motor_time_constant=0.01)
    assert ExpertPolicy.for_env(env).motor_time_constant == 0.01
    assert episode(env, ExpertPolicy.for_env(env), 1001)[-1].info["is_success"]
    last = episode(env, ExpertPolicy.for_env(env, motor_time_constant=0.0), 1001)[-1].info
    assert not last["is_success"] and last["max_rate"] > 1.0


def test_noisy_rates_at_release_are_read_as_a_release_at_rest() -> None:
    """With the IMU's rate noise the first observation is never exactly at rest; the expert (told
    the IMU's bound by ``for_env``) plans the drop as released at rest, with the rate bound."""
    env = gym.make("TwinBody-v0", imu_rate_noise=0.02, imu_rate_bias=0.01)
    expert = ExpertPolicy.for_env(env)
    assert expert.rest_tolerance == pytest.approx(5 * math.hypot(0.02, 0.01))
    obs, _ = env.reset(seed=_solved_seed())
    expert.predict(obs, episode_start=np.array([True]))
    assert expert.released_at_rest[0] and expert.plans[0].solution.zero_momentum
    with pytest.raises(ValueError, match="rest_tolerance must be a finite number >= 0, got -1"):
        ExpertPolicy(rest_tolerance=-1)


def test_the_experts_stages_reach_its_cascade_in_their_order() -> None:
    """``ExpertPolicy(stages=...)`` is the order its plans try the cascade's stages in: a drop
    planned with the soft start alone records soft attempts only; an unknown stage is refused."""
    expert = ExpertPolicy(library=None, stages=("soft", "relaxed"))
    assert expert.ocp.stages == ("soft", "relaxed")
    env = gym.make("TwinBody-v0")
    obs, _ = env.reset(seed=0)
    expert.predict(obs, episode_start=np.array([True]))
    assert {a[0] for a in expert.plans[0].solution.attempts} <= {"soft", "relaxed"}
    with pytest.raises(ValueError, match=r"stages must be a non-empty subset of .*, got \('sofft',\)"):
        ExpertPolicy(stages=("sofft",))


def test_the_constraint_layout_is_the_nlps_order() -> None:
    """``constraint_layout`` names the blocks of ``g`` as the NLP states them: evaluated at a random
    point, the initial-state block is the first node, the torque block the torques (column by
    column) and the hinge blocks the hinge angles at the nodes, for both models."""
    import casadi as ca

    from twinbody_gym.ocp.problem import TerminalSet, Weights
    from twinbody_gym.ocp.transcription import Transcription, constraint_layout
    from twinbody_gym.params import TwinBodyParams

    transcription = Transcription(TwinBodyParams(), Weights())
    rng = np.random.default_rng(0)
    terminal_sizes = set()
    for at_rest in (True, False):
        nlp = transcription.nlp(4, True, False, at_rest, True, TerminalSet())
        opti = nlp.opti
        x, p = rng.normal(size=opti.nx), rng.normal(size=opti.np)
        g = np.asarray(ca.Function("g", [opti.x, opti.p], [opti.g])(x, p)).ravel()
        X, U = (np.asarray(v) for v in ca.Function("xu", [opti.x], [nlp.X, nlp.U])(x))
        layout = constraint_layout(X.shape[0], 4)
        assert np.allclose(g[layout["initial"]], X[:, 0])
        assert np.allclose(g[layout["torque"]], U.ravel(order="F"))
        assert np.allclose(g[layout["hinge1"]], X[4]) and np.allclose(g[layout["hinge2"]], X[5])
        terminal_sizes.add(len(g) - layout["terminal"].start)
    assert len(terminal_sizes) == 1  # the terminal set's constraints do not depend on the model


def test_shifted_duals_keep_their_own_grid_and_refuse_what_does_not_fit() -> None:
    from twinbody_gym.ocp.problem import DualStart
    from twinbody_gym.ocp.transcription import constraint_layout, shifted_duals

    nx, n, terminal = 11, 6, 13
    dts = np.full(n, 0.02)
    ng = constraint_layout(nx, n)["terminal"].start + terminal
    lam = np.random.default_rng(1).normal(size=ng)
    start = DualStart(np.r_[0.0, np.cumsum(dts)], lam, nx)
    assert np.allclose(shifted_duals(start, dts, nx, ng), lam)
    # 40 ms later, two intervals fewer: each block is the old one from its third entry on.
    moved = shifted_duals(DualStart(start.t - 0.04, lam, nx), dts[:-2], nx, ng - 2 * (nx + 4))
    old, new = constraint_layout(nx, n), constraint_layout(nx, n - 2)
    assert np.allclose(moved[new["torque"]], lam[old["torque"]][4:])
    assert np.allclose(moved[new["hinge1"]], lam[old["hinge1"]][2:])
    assert np.allclose(moved[new["initial"]], lam[old["dynamics"]][nx : 2 * nx])
    assert np.allclose(moved[new["terminal"]], lam[old["terminal"]])
    assert shifted_duals(start, dts, 8, ng) is None  # another model
    assert shifted_duals(start, dts, nx, ng + 1) is None  # another terminal set
    assert shifted_duals(DualStart(start.t, np.full(ng, np.nan), nx), dts, nx, ng) is None


def test_a_replan_continued_from_its_predecessors_multipliers_converges_sooner() -> None:
    """Mid-fall, with a motor lag the plan does not know: re-planned at step 10, then at step 15
    from that plan's torques, IPOPT takes 20 iterations; from its torques and its multipliers, 13,
    to the same optimum (library drop 1,000,000,003; no time budget, so the counts are the
    machine's neither)."""
    env = gym.make("TwinBody-v0", motor_time_constant=0.01)
    expert = ReplanningExpert.for_env(env, replan_budget=30.0, first_plan_budget=None, replan_period=10.0)
    obs, _ = env.reset(seed=1_000_000_003)
    for k in range(15):
        action, _ = expert.predict(obs, episode_start=np.array([k == 0]))
        obs, *_ = env.step(action)
        if k == 9:
            earlier = expert.replan(obs, 0, expert.replanner)
    cold = expert.replan(obs, 0, expert.replanner, start=earlier)
    warm = expert.replan(obs, 0, expert.replanner, start=earlier, duals=True)
    assert earlier.solution.status == cold.solution.status == warm.solution.status == "optimal"
    assert warm.solution.iterations < cold.solution.iterations - 3
    assert warm.solution.cost == pytest.approx(cold.solution.cost, rel=1e-6)
    assert not expert.replans  # replan() leaves the expert's own plans and records alone
