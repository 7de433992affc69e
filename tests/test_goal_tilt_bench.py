"""bench/goal_tilt.py: landings by goal kind and initial error, on report drops and training flights."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.wrappers import make_flat

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("goal_tilt", ROOT / "bench" / "goal_tilt.py")
tilt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tilt)

SEEDS = list(range(12))


def _report(path: Path, dagger: list[bool], env: str = GOAL_ENV_ID) -> Path:
    drops = [{"policy": "expert", "seed": s, "success": True} for s in SEEDS]
    drops += [{"policy": "dagger", "seed": s, "success": ok} for s, ok in zip(SEEDS, dagger)]
    path.write_text(json.dumps({"env": env, "drops": drops}))
    return path


def test_the_initial_error_is_the_targets_error_at_release() -> None:
    env = make_flat(GOAL_ENV_ID)
    drops = tilt.initial_errors([3, 4])
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        R_L = obs[Obs.R_L].reshape(3, 3)
        assert drops[seed][1] == pytest.approx(math.degrees(env.unwrapped.target.orientation_error(R_L)))
        assert 0.0 <= drops[seed][1] <= 180.0


def test_bands_are_closed_at_the_top_and_refuse_what_lies_outside() -> None:
    edges = [0.0, 60.0, 120.0, 180.0]
    assert tilt.band_of(0.0, edges) == "0-60"
    assert tilt.band_of(60.0, edges) == "60-120"
    assert tilt.band_of(180.0, edges) == "120-180"
    with pytest.raises(ValueError, match="190"):
        tilt.band_of(190.0, edges)
    with pytest.raises(SystemExit):
        tilt.main(["--report", "x.json", "--bands", "0,90,60"])


def test_landings_are_counted_per_kind_and_band_and_the_last_line_is_the_tilted_face_ratio(
    tmp_path: Path, capsys
) -> None:
    landed = [s % 2 == 0 for s in SEEDS]
    out = tmp_path / "tilt.json"
    assert tilt.main(["--report", str(_report(tmp_path / "r.json", landed)), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    drops = tilt.initial_errors(SEEDS)
    for name, by_seed in (("expert", [True] * len(SEEDS)), ("dagger", landed)):
        table = result["report_drops"][name]
        cells = [c for kind in table.values() for c in kind.values()]
        assert sum(int(c.split("/")[0]) for c in cells) == sum(by_seed)
        assert sum(int(c.split("/")[1]) for c in cells) == len(SEEDS)
    tilted = [s for s in SEEDS if drops[s][0] in tilt.FACE_KINDS and drops[s][1] >= 60.0]
    assert tilted, "the first drops hold a face goal released 60 degrees or more from it"
    face = result["face_tilted"]
    assert (face["drops"], face["expert"], face["dagger"]) == (len(tilted), len(tilted), sum(landed[s] for s in tilted))
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == f"dagger_over_expert_face_tilted: {face['dagger'] / face['expert']:.3f}"


def test_training_flights_are_read_from_a_runs_last_round(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "rounds").mkdir(parents=True)
    np.savez(run / "rounds" / "round_0.npz", seed=np.array([0, 1]), success=np.array([False, False]))
    np.savez(run / "rounds" / "round_1.npz", seed=np.array([0, 1]), success=np.array([True, False]))
    out = tmp_path / "tilt.json"
    report = _report(tmp_path / "r.json", [True] * len(SEEDS))
    assert tilt.main(["--report", str(report), "--runs", str(run), "--json", str(out)]) == 0
    table = json.loads(out.read_text())["training_flights"][str(run)]
    cells = [c for kind in table.values() for c in kind.values()]
    assert sum(int(c.split("/")[0]) for c in cells) == 1 and sum(int(c.split("/")[1]) for c in cells) == 2


def test_a_report_of_another_env_or_without_the_policy_is_refused(tmp_path: Path, capsys) -> None:
    assert tilt.main(["--report", str(_report(tmp_path / "a.json", [True] * 12, env="TwinBody-v0"))]) == 2
    assert "TwinBody-v0" in capsys.readouterr().err
    assert tilt.main(["--report", str(_report(tmp_path / "b.json", [True] * 12)), "--policy", "sac"]) == 2
    assert "'sac'" in capsys.readouterr().err


def test_a_missing_report_a_run_without_rounds_and_a_band_that_misses_a_drop_are_named(tmp_path: Path, capsys) -> None:
    assert tilt.main(["--report", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err
    report = str(_report(tmp_path / "r.json", [True] * 12))
    (tmp_path / "empty_run").mkdir()
    assert tilt.main(["--report", report, "--runs", str(tmp_path / "empty_run")]) == 2
    assert "empty_run holds no finished round" in capsys.readouterr().err
    assert tilt.main(["--report", report, "--bands", "170,180"]) == 2
    assert "outside the bands [170.0, 180.0]" in capsys.readouterr().err
