"""bench/goal_gap.py: the gap by goal kind, turn and height, from reports; the refusals."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

from twinbody_gym.goals import target_from_observation
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.wrappers import make_flat

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("goal_gap", ROOT / "bench" / "goal_gap.py")
goal_gap = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(goal_gap)


def test_the_turn_and_height_are_the_drops_own() -> None:
    asked = goal_gap.what_is_asked([0, 1])
    env = make_flat(GOAL_ENV_ID)
    obs, _ = env.reset(seed=1)
    turn = math.degrees(target_from_observation(obs).orientation_error(obs[Obs.R_L].reshape(3, 3)))
    assert asked[1] == (turn, float(obs[Obs.com_height]))
    assert asked[0] != asked[1] and 0.0 <= asked[0][0] <= 180.0


def test_the_gap_counts_the_candidates_landings_among_the_baselines(tmp_path: Path, capsys) -> None:
    seeds = range(6)
    kinds = ["face", "orientation", "face", "orientation", "face", "face"]
    expert = [True, True, True, False, True, False]
    learned = [True, False, False, True, True, True]  # drops 3 and 5: landed where the expert did not
    drops = [{"policy": "expert", "seed": s, "success": e, "goal_kind": k} for s, e, k in zip(seeds, expert, kinds)]
    drops += [{"policy": "dagger", "seed": s, "success": g, "goal_kind": k} for s, g, k in zip(seeds, learned, kinds)]
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"env": GOAL_ENV_ID, "policies": {"expert": {}, "dagger": {}}, "drops": drops}))
    out = tmp_path / "gap.json"
    assert goal_gap.main(["--a", str(report), "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["total"] == {"drops": 6, "a_landed": 4, "b_landed": 4}
    for axis in ("turn", "height"):
        face = result["table"][f"face by {axis}"].values()
        orientation = result["table"][f"orientation by {axis}"].values()
        assert sum(c["drops"] for c in face) == 4 and sum(c["drops"] for c in orientation) == 2
        # Among the expert's landings: face drops 0, 2, 4 (the learner lands 0 and 4), orientation drop 1 (missed).
        assert (sum(c["a"] for c in face), sum(c["b"] for c in face)) == (3, 2)
        assert (sum(c["a"] for c in orientation), sum(c["b"] for c in orientation)) == (1, 0)
    assert capsys.readouterr().out.strip().splitlines()[-1] == "b_over_a: 1.0000"


def test_other_envs_drops_or_policies_are_refused(tmp_path: Path, capsys) -> None:
    def report(name: str, env: str, seeds: range, policy: str = "expert") -> Path:
        path = tmp_path / name
        drops = [{"policy": policy, "seed": s, "success": True, "goal_kind": "face"} for s in seeds]
        path.write_text(json.dumps({"env": env, "policies": {policy: {}}, "drops": drops}))
        return path

    a = report("a.json", GOAL_ENV_ID, range(2))
    assert goal_gap.main(["--a", str(report("v0.json", "TwinBody-v0", range(2)))]) == 2
    assert "not of TwinBody-Goal-v0" in capsys.readouterr().err
    assert goal_gap.main(["--a", str(a), "--b", str(report("b.json", GOAL_ENV_ID, range(5, 7), "dagger"))]) == 2
    assert "hold other drops" in capsys.readouterr().err
    assert goal_gap.main(["--a", str(a)]) == 2
    assert "no drops of policy 'dagger'" in capsys.readouterr().err
