"""bench/reachability.py: the drops of the map, its counts, re-plotting and the error path."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from twinbody_gym.params import TwinBodyParams
from twinbody_gym.targets import face_target

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reachability", ROOT / "bench" / "reachability.py")
reachability = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reachability)


def test_grid_drops_have_the_cell_tilt_and_do_not_depend_on_the_rest_of_the_grid() -> None:
    small = reachability.grid_drops([40.0], [1.2], 3, seed=0, params=TwinBodyParams())
    large = reachability.grid_drops([0.0, 40.0, 80.0], [0.5, 1.2], 3, seed=0, params=TwinBodyParams())
    same_cell = [d for d in large if d["tilt_deg"] == 40.0 and d["height"] == 1.2]
    assert [d["posture"] for d in same_cell] == [d["posture"] for d in small]
    from twinbody_gym.posture import euler123_to_matrix

    back = face_target("back")
    for d in large:
        tilt = back.orientation_error(euler123_to_matrix(d["posture"][:3]))
        assert math.degrees(tilt) == pytest.approx(d["tilt_deg"], abs=1e-6)
    assert len({tuple(d["posture"]) for d in large}) == len(large)  # no two drops alike
    other = reachability.grid_drops([40.0], [1.2], 3, seed=1, params=TwinBodyParams())
    assert other[0]["posture"] != small[0]["posture"]


def _synthetic_map() -> dict:
    drops = []
    for tilt in (0.0, 90.0):
        for height in (0.5, 1.8):
            for k in range(2):
                easy = tilt == 0.0 or (height == 1.8 and k == 0)
                drops.append(
                    {
                        "tilt_deg": tilt,
                        "height": height,
                        "k": k,
                        "posture": [0.0] * 5,
                        "expert": {"success": easy, "plan": "optimal" if easy else "infeasible"},
                        "sac": {"success": easy and tilt == 0.0 and k == 0},
                    }
                )
    return {"env": "TwinBody-v0", "tau_max": 5e-3, "tilts_deg": [0.0, 90.0], "heights": [0.5, 1.8],
            "drops_per_cell": 2, "seed": 0, "model": "m.zip", "drops": drops}  # fmt: skip


def test_cell_counts_and_replot(tmp_path: Path, capsys) -> None:
    data = _synthetic_map()
    np.testing.assert_array_equal(reachability.cell_counts(data, "expert"), [[2, 0], [2, 1]])
    np.testing.assert_array_equal(reachability.cell_counts(data, "sac"), [[1, 0], [1, 0]])
    np.testing.assert_array_equal(reachability.cell_counts(data, "expert", "plan"), [[2, 0], [2, 1]])
    saved = tmp_path / "map.json"
    saved.write_text(json.dumps(data))
    assert reachability.main(["--replot", str(saved), "--plot", str(tmp_path / "map.png")]) == 0
    assert (tmp_path / "map.png").stat().st_size > 10_000
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == "sac_to_expert_landings: 0.400"  # 2 of the expert's 5


@pytest.mark.parametrize(
    "argv, message",
    [(["--drops", "0"], "--drops must be >= 1, got 0"), (["--tilt-step", "-5"], "--tilt-step must be in"),
     (["--model", "missing.zip"], "model file not found: missing.zip"), (["--replot", "nope.json"], "no such file")],
)  # fmt: skip
def test_bad_arguments_exit_2(argv: list[str], message: str, capsys) -> None:
    assert reachability.main(argv) == 2
    assert message in capsys.readouterr().err
