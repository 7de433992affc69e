"""The Gymnasium environment: registration, API contracts, cases, success, errors, rendering."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import twinbody_gym
from twinbody_gym.cases import TABLE_I, resolve_target, tilted_drop
from twinbody_gym.envs import TwinBodyEnv
from twinbody_gym.observation import Obs
from twinbody_gym.success import MAX_HINGE_ERROR_DEG, MAX_ORIENTATION_ERROR_DEG, MAX_RATE, landing_success


def run_episode(env: gym.Env, actions, seed=None, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    observations, rewards, infos = [obs], [], []
    k = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(actions[k % len(actions)])
        k += 1
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), infos, terminated


@pytest.mark.parametrize("env_id", twinbody_gym.ENV_IDS)
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", twinbody_gym.ENV_IDS)
def test_stable_baselines3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_env_checker.check_env(gym.make(env_id), warn=True)


def test_ids_are_registered_for_a_fresh_interpreter():
    code = "import gymnasium as gym; e = gym.make('twinbody_gym:TwinBody-v0'); print(e.spec.id, e.unwrapped.case)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["TwinBody-v0", "None"]
    assert gym.make("TwinBody-Case2-v0").unwrapped.case == 2


def test_installed_version_is_the_package_version():
    from importlib.metadata import version

    assert version("twinbody-gym") == twinbody_gym.__version__  # pyproject reads it from __init__


def test_the_citation_names_the_package_version():
    citation = (Path(__file__).resolve().parents[1] / "CITATION.cff").read_text()
    versions = [line.split(":", 1)[1].strip() for line in citation.splitlines() if line.strip().startswith("version:")]
    assert versions == [twinbody_gym.__version__] * 2, versions


def test_spaces():
    env = gym.make("TwinBody-v0")
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space.shape == (32,)
    obs, _ = env.reset(seed=0)
    R = obs[Obs.R_L].reshape(3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(obs[22:32], [1, 0, 0, 0, 1, 0, 0, 0, 1, 1])  # "back" target, yaw-free
    assert obs[Obs.com_height] == pytest.approx(env.unwrapped.drop.height)  # CoM height
    assert obs[Obs.com_speed] == 0.0  # released at rest
    assert 0.2 < obs[Obs.time_to_landing] < 0.65  # time to landing from 0.5-1.8 m


def test_same_seed_same_episode():
    actions = np.random.default_rng(0).uniform(-1, 1, (300, 2))
    a = run_episode(gym.make("TwinBody-v0"), actions, seed=42)
    b = run_episode(gym.make("TwinBody-v0"), actions, seed=42)
    c = run_episode(gym.make("TwinBody-v0"), actions, seed=43)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def test_random_drops_cover_the_distribution():
    env = TwinBodyEnv()
    heights, tilts, hinge = [], [], []
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        heights.append(env.drop.height)
        tilts.append(obs[8])  # R_L[2, 2]: cosine of the tilt of Z_L, uniform in [-1, 1] over SO(3)
        hinge.append(obs[15])
    assert 0.5 <= min(heights) and max(heights) <= 1.8 and np.std(heights) > 0.3
    assert abs(np.mean(tilts)) < 0.1 and 0.5 < np.std(tilts) * math.sqrt(3) < 1.1
    assert min(hinge) >= math.radians(-10) and max(hinge) <= math.radians(190)


@pytest.mark.parametrize("target", ["back", "case2"])
def test_tilted_drops_start_exactly_tilt_away_from_the_target(target):
    env = TwinBodyEnv()
    rng = np.random.default_rng(0)
    goal = resolve_target(target)
    for tilt in (0.0, 0.3, math.pi / 2, 2.5, math.pi):
        drop = tilted_drop(rng, env.params, tilt, 1.1, goal)
        obs, _ = env.reset(options={"posture": drop.posture, "height": drop.height, "target": target})
        assert goal.orientation_error(obs[Obs.R_L].reshape(3, 3)) == pytest.approx(tilt, abs=1e-9)
        assert env.observation_space.contains(obs)  # R_L entries of exactly ±1 stay inside the Box
        assert env.drop.height == 1.1 and env.drop.at_rest
    # Random tilt direction, yaw and hinge angles; the same generator state gives the same drop.
    a, b = (tilted_drop(np.random.default_rng(7), env.params, 1.0, 1.0) for _ in range(2))
    np.testing.assert_array_equal(a.posture, b.posture)
    c = tilted_drop(np.random.default_rng(8), env.params, 1.0, 1.0)
    assert not np.allclose(a.posture, c.posture)


@pytest.mark.parametrize(
    "tilt, height, message",
    [(-0.1, 1.0, "tilt .* got -0.1"), (3.2, 1.0, "tilt .* got 3.2"), (math.nan, 1.0, "tilt .* got nan"),
     (1.0, 0.0, "height .* got 0.0"), (1.0, math.inf, "height .* got inf")],
)  # fmt: skip
def test_tilted_drop_rejects_bad_values(tilt, height, message):
    with pytest.raises(ValueError, match=message):
        tilted_drop(np.random.default_rng(0), TwinBodyEnv().params, tilt, height)


@pytest.mark.parametrize("case", [1, 2])
def test_table_I_postures_load_exactly(case):
    env = gym.make(f"TwinBody-Case{case}-v0").unwrapped
    obs, info = env.reset(seed=0)
    q, q_dot = env.get_posture()
    np.testing.assert_allclose(q, TABLE_I[case]["initial"], atol=1e-12)
    np.testing.assert_array_equal(q_dot, np.zeros(5))
    assert env.drop.height == TABLE_I[case]["height"] == info["height"]
    assert env.data.subtree_com[1, 2] == pytest.approx(TABLE_I[case]["height"], abs=1e-12)
    assert env.target.name == f"case{case}" and not env.target.yaw_free
    desired = TABLE_I[case]["desired"]
    from twinbody_gym.posture import euler123_to_matrix

    np.testing.assert_allclose(obs[Obs.R_target].reshape(3, 3), euler123_to_matrix(desired[:3]), atol=1e-12)
    # Fixed drops: every reset is the same one.
    np.testing.assert_array_equal(env.reset(seed=1)[0], obs)


def test_landing_on_the_target_face_is_a_success():
    env = TwinBodyEnv()
    # L flat with its battery face down, R raised at 90 degrees: falls straight onto the back face.
    _, rewards, infos, terminated = run_episode(
        env, [[0.0, 0.0]], options={"posture": [0, 0, 0.3, math.pi / 2, 0], "height": 1.0}
    )
    info = infos[-1]
    assert terminated and info["is_success"]
    assert info["contact_body"] == "L" and info["contact_feature"] == "face" and info["contact_faces"] == ("back",)
    assert info["orientation_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert info["max_rate"] == pytest.approx(0.0, abs=1e-9)
    assert all(i["is_success"] is False for i in infos[:-1])
    assert rewards[-1] == pytest.approx(0.0, abs=1e-9)  # no torque, no posture error


def test_landing_upside_down_fails_and_is_named():
    env = TwinBodyEnv()
    _, rewards, infos, _ = run_episode(
        env, [[0.0, 0.0]], options={"posture": [math.pi, 0, 0, math.pi / 2, 0], "height": 1.0}
    )
    info = infos[-1]
    assert not info["is_success"]
    assert info["contact_body"] == "R"  # R, raised towards +Z_L, now hangs below
    assert info["orientation_error_deg"] == pytest.approx(180.0)
    assert info["reward_posture"] == pytest.approx(-math.pi)
    assert rewards[-1] == pytest.approx(-math.pi)


def test_tilted_landing_touches_an_edge_of_the_back_face():
    env = TwinBodyEnv()
    infos = run_episode(env, [[0.0, 0.0]], options={"posture": [0.1, 0, 0, math.pi / 2, 0], "height": 1.0})[2]
    info = infos[-1]
    # Tilted by 0.1 rad about X_L: the -Y... edge of the back face goes first; 5.7 degrees is a success.
    assert info["contact_feature"] == "edge" and "back" in info["contact_faces"]
    assert info["orientation_error_deg"] == pytest.approx(math.degrees(0.1))
    assert info["is_success"]


@pytest.mark.parametrize("case", [1, 2])
def test_case_success_uses_the_full_orientation(case):
    env = TwinBodyEnv(case=case)
    desired = TABLE_I[case]["desired"]
    info = run_episode(env, [[0.0, 0.0]], options={"posture": desired})[2][-1]
    assert info["is_success"] and info["orientation_error_deg"] < 1e-6
    info = run_episode(env, [[0.0, 0.0]])[2][-1]  # the initial posture, untouched
    assert not info["is_success"] and info["orientation_error_deg"] > 20


def test_reward_components_add_up_and_energy_is_SI():
    env = TwinBodyEnv(case=1)
    _, rewards, infos, _ = run_episode(env, [[1.0, -0.5]])
    tau_max = env.params.tau_max
    for r, info in zip(rewards, infos):
        assert r == pytest.approx(info["reward_energy"] + info["reward_posture"])
    full = infos[0]
    assert full["torque_energy"] == pytest.approx((1.0 + 0.25) * tau_max**2 * env.dt)
    assert full["reward_energy"] == pytest.approx(-(1.0 + 0.25) * env.dt)  # K = 1/tau_max² by default
    assert infos[-1]["torque_energy_total"] == pytest.approx(sum(i["torque_energy"] for i in infos))


def test_actions_outside_the_box_are_clipped():
    a = run_episode(TwinBodyEnv(case=2), [[5.0, -3.0]])
    b = run_episode(TwinBodyEnv(case=2), [[1.0, -1.0]])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_replaying_a_drop_with_options():
    env = TwinBodyEnv()
    q = np.radians([10, 20, 30, 40, 50])
    obs, _ = env.reset(seed=3, options={"posture": q, "height": 0.9, "target": "front"})
    np.testing.assert_allclose(env.get_posture()[0], q, atol=1e-12)
    assert env.drop.height == 0.9 and env.target.name == "front" and obs[Obs.yaw_free] == 1.0
    env.reset(seed=3, options={"target": [0.1, 0.2, 0.3]})
    assert not env.target.yaw_free
    env.reset(options={"velocity": [0.5, 0, 0, 1, 0]})
    _, q_dot = env.get_posture()
    np.testing.assert_allclose(q_dot, [0.5, 0, 0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(env.data.subtree_linvel[1], 0, atol=1e-12)  # the CoM itself at rest


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: TwinBodyEnv(tau_max=0.0), "tau_max must be a finite number > 0, got 0.0"),
        (lambda: TwinBodyEnv(tau_max=-1e-3), "tau_max"),
        (lambda: TwinBodyEnv(mass=float("nan")), "mass"),
        (lambda: TwinBodyEnv(target="screen"), "unknown target 'screen'"),
        (lambda: TwinBodyEnv(case=3), "case must be 1, 2 or None, got 3"),
        (lambda: TwinBodyEnv(height_range=(-1.0, 1.0)), r"height_range"),
        (lambda: TwinBodyEnv(control_frequency=300.0), "control_frequency 300.0 Hz must divide"),
        (lambda: TwinBodyEnv(not_a_parameter=1), r"unknown parameter\(s\) \['not_a_parameter'\]"),
        (lambda: TwinBodyEnv(render_mode="rgb"), "render_mode"),
        (lambda: TwinBodyEnv(inertia=(1e-6, 1e-6, 5e-6)), "triangle inequality"),
    ],
)
def test_bad_keywords_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"height": -1.0}, "height must be a finite number > 0 .m., got -1.0"),
        ({"height": 0.01}, "height 0.01 m is too low for this posture"),
        ({"posture": [0, 0, 0, 0]}, r"posture must be 5 finite numbers"),
        ({"posture": [0, 0, float("nan"), 0, 0]}, r"posture must be 5 finite numbers"),
        ({"posture": [0, 0, 0, 4.0, 0]}, r"posture θR1 = 4.0 rad is outside its range"),
        ({"velocity": "fast"}, r"velocity must be 5 numbers"),
        ({"target": "lcd"}, "unknown target 'lcd'"),
        ({"target": [1.0, 2.0]}, "3 finite angles"),
        ({"hieght": 1.0}, r"unknown reset option\(s\) \['hieght'\]"),
    ],
)
def test_bad_reset_options_raise(options, match):
    with pytest.raises(ValueError, match=match):
        TwinBodyEnv().reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ([float("nan"), 0.0], "action must be finite, got"),
        ([0.0, float("inf")], "finite"),
        ([0.0, 0.0, 0.0], r"shape \(2,\)"),
    ],
)
def test_bad_actions_raise(action, match):
    env = TwinBodyEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(np.array(action))


def test_stepping_after_landing_or_before_reset_raises():
    env = TwinBodyEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.0, 0.0])
    run_episode(env, [[0.0, 0.0]], seed=0)
    with pytest.raises(RuntimeError, match="landed"):
        env.step([0.0, 0.0])


def test_rgb_array_frame_is_not_blank():
    env = gym.make("TwinBody-Case1-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    # The ground's checker and the device's colours make a varied image.
    assert frame.std() > 10 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    # The blue L-body is in view near the centre of the frame.
    centre = frame[30:90, 40:120].reshape(-1, 3).astype(int)
    assert np.any((centre[:, 2] > 150) & (centre[:, 0] < 80))
    env.close()


def test_success_criterion_thresholds():
    assert landing_success(MAX_ORIENTATION_ERROR_DEG, MAX_RATE, True)
    assert not landing_success(MAX_ORIENTATION_ERROR_DEG + 1e-9, 0.0, True)
    assert not landing_success(0.0, MAX_RATE + 1e-9, None)
    assert landing_success(0.0, MAX_RATE + 5.0, None, released_at_rest=False)
    assert not landing_success(0.0, 0.0, False)
    assert landing_success(0.0, 0.0, None, hinge_error_deg=MAX_HINGE_ERROR_DEG)
    assert not landing_success(0.0, 0.0, None, hinge_error_deg=MAX_HINGE_ERROR_DEG + 1e-9)


def test_a_failed_reset_leaves_nothing_to_step():
    env = TwinBodyEnv()
    env.reset(seed=0)
    env.step([0.0, 0.0])
    with pytest.raises(ValueError, match="too low"):
        env.reset(options={"height": 0.01})
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step([0.0, 0.0])
    obs, _ = env.reset(seed=0)  # a good reset brings it back
    assert obs[Obs.com_height] == pytest.approx(env.drop.height)
    env.step([0.0, 0.0])


def test_a_height_range_that_cannot_hold_the_device_is_refused():
    reach = TwinBodyEnv().params.reach
    with pytest.raises(ValueError, match=r"height_range low end 0\.01 m cannot hold the device"):
        TwinBodyEnv(height_range=(0.01, 1.0))
    TwinBodyEnv(height_range=(reach + 1e-3, 1.0)).reset(seed=0)


@pytest.mark.parametrize("frequency", [50, 100, 1000])
def test_the_time_limit_is_in_seconds_whatever_the_control_rate(frequency):
    # A 50 m drop lasts 3.2 s: truncated after 3 s of flight at any control rate, and never before.
    env = gym.make("TwinBody-v0", control_frequency=frequency, height_range=(50.0, 50.0))
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step([0.0, 0.0])
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and info["time"] == pytest.approx(3.0)
    assert steps == 3 * frequency
    # From the default heights the landing comes first, also at 1 kHz.
    env = gym.make("TwinBody-v0", control_frequency=1000)
    for seed in range(3):
        env.reset(seed=seed)
        while True:
            _, _, terminated, truncated, _ = env.step([0.0, 0.0])
            if terminated or truncated:
                break
        assert terminated and not truncated


def test_targets_and_drops_compare_by_value():
    a, b = resolve_target("back"), resolve_target("back")
    assert a == b and hash(a) == hash(b) and a != resolve_target("front")
    env = TwinBodyEnv()
    env.reset(seed=7)
    d1 = env.drop
    env.reset(seed=7)
    d2 = env.drop
    assert d1 == d2 and hash(d1) == hash(d2) and len({d1, d2}) == 1
    env.reset(seed=8)
    assert env.drop != d1
    signed = type(d1)(d1.height, np.where(d1.posture == 0, -0.0, d1.posture), target=d1.target)
    zero = type(d1)(d1.height, np.zeros(5), target=d1.target)
    negative_zero = type(d1)(d1.height, -np.zeros(5), target=d1.target)
    assert signed == d1 and zero == negative_zero and hash(zero) == hash(negative_zero)


def test_first_contact_on_face_is_in_the_landing_info():
    env = TwinBodyEnv()
    env.reset(seed=0, options={"posture": [0.0, 0.0, 0.0, math.pi / 2, 0.0], "height": 1.0})  # back face down
    while True:
        _, _, terminated, _, info = env.step([0.0, 0.0])
        if terminated:
            break
    assert info["first_contact_on_face"] is True and info["contact_body"] == "L"
    case = TwinBodyEnv(case=1)
    case.reset(seed=0)
    while True:
        _, _, terminated, _, info = case.step([0.0, 0.0])
        if terminated:
            break
    assert info["first_contact_on_face"] is None  # an orientation target names no face


def test_rgb_array_renders_headless_without_mujoco_gl():
    code = (
        "import gymnasium as gym, twinbody_gym; e = gym.make('TwinBody-v0', render_mode='rgb_array', width=64, height=48);"
        "e.reset(seed=0); f = e.render(); import os; print(f.shape, f.std() > 1, os.environ['MUJOCO_GL'])"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["(48,", "64,", "3)", "True", "egl"]
