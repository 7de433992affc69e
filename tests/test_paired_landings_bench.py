"""bench/paired_landings.py: the paired split of two reports, the sign test, the refusals."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("paired_landings", ROOT / "bench" / "paired_landings.py")
paired = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(paired)


def _report(path: Path, landed: list[bool], first_seed: int = 0, env: str = "TwinBody-v0") -> Path:
    drops = [{"policy": "dagger", "seed": first_seed + i, "success": s} for i, s in enumerate(landed)]
    drops += [{"policy": "zero", "seed": first_seed + i, "success": False} for i in range(len(landed))]
    path.write_text(json.dumps({"env": env, "policies": {"dagger": {}, "zero": {}}, "drops": drops}))
    return path


def test_the_sign_test_matches_the_binomial_tails() -> None:
    assert paired.sign_test_p(0, 5) == pytest.approx(2 / 32)
    assert paired.sign_test_p(5, 5) == pytest.approx(2 / 32)
    assert paired.sign_test_p(2, 4) == 1.0
    assert paired.sign_test_p(0, 0) == 1.0
    assert paired.sign_test_p(1, 10) == pytest.approx(2 * 11 / 1024)


def test_two_pairs_of_reports_are_split_drop_by_drop(tmp_path: Path, capsys) -> None:
    a1 = _report(tmp_path / "a1.json", [True, True, False, False])
    b1 = _report(tmp_path / "b1.json", [True, False, True, True])
    a2 = _report(tmp_path / "a2.json", [False, True], first_seed=100)
    b2 = _report(tmp_path / "b2.json", [True, True], first_seed=100)
    out = tmp_path / "cmp.json"
    argv = ["--a", str(a1), str(a2), "--b", str(b1), str(b2), "--json", str(out)]
    assert paired.main(argv) == 0
    result = json.loads(out.read_text())
    first, second = result["sets"]
    assert (first["both"], first["only_a"], first["only_b"]) == (1, 1, 2)
    assert (second["both"], second["only_a"], second["only_b"]) == (1, 0, 1)
    assert {k: v for k, v in result["total"].items() if k != "b_over_a_ci95"} == {
        "drops": 6, "a_landed": 3, "b_landed": 5, "both": 2, "only_a": 1, "only_b": 3,
        "sign_test_p": pytest.approx(paired.sign_test_p(3, 4)), "b_over_a": pytest.approx(5 / 3),
    }  # fmt: skip
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"landed_b_over_a: {5 / 3:.4f}"


def test_a_learned_policy_over_the_expert_in_one_report_with_its_interval(tmp_path: Path, capsys) -> None:
    expert = [i % 2 == 0 for i in range(40)]  # 20 landings
    learned = [e and i % 10 != 0 for i, e in enumerate(expert)]  # 16 of them, nothing else
    drops = [{"policy": "expert", "seed": i, "success": s} for i, s in enumerate(expert)]
    drops += [{"policy": "dagger", "seed": i, "success": s} for i, s in enumerate(learned)]
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"env": "TwinBody-Goal-v0", "policies": {"expert": {}, "dagger": {}}, "drops": drops}))
    out = tmp_path / "ratio.json"
    argv = ["--a", str(report), "--a-policy", "expert", "--b", str(report), "--b-policy", "dagger", "--json", str(out)]
    assert paired.main(argv) == 0
    total = json.loads(out.read_text())["total"]
    assert (total["a_landed"], total["b_landed"], total["only_a"], total["only_b"]) == (20, 16, 4, 0)
    lo, hi = total["b_over_a_ci95"]
    # Paired: the learned policy lands only drops the expert lands, so no resample exceeds 1.
    assert 0.5 < lo < 0.8 < hi <= 1.0
    assert "b over a: 0.800 (paired bootstrap 95%" in capsys.readouterr().out
    assert paired.ratio_interval(np.array(expert), np.array(expert)) == [1.0, 1.0]


def test_reports_of_other_drops_or_policies_are_refused(tmp_path: Path, capsys) -> None:
    a = _report(tmp_path / "a.json", [True, False])
    other_drops = _report(tmp_path / "b.json", [True, False], first_seed=7)
    other_env = _report(tmp_path / "c.json", [True, False], env="TwinBody-Goal-v0")
    assert paired.main(["--a", str(a), "--b", str(other_drops)]) == 2
    assert "hold other drops" in capsys.readouterr().err
    assert paired.main(["--a", str(a), "--b", str(other_env)]) == 2
    assert "TwinBody-Goal-v0" in capsys.readouterr().err
    assert paired.main(["--a", str(a), "--b", str(a), "--policy", "sac"]) == 2
    assert "no drops of policy 'sac'" in capsys.readouterr().err
    assert paired.main(["--a", str(a), str(a), "--b", str(a)]) == 2
    assert "in pairs" in capsys.readouterr().err
