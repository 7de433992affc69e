"""bench/paired_landings.py: the paired split of two reports, the sign test, the refusals."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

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
    assert result["total"] == {
        "drops": 6, "a_landed": 3, "b_landed": 5, "both": 2, "only_a": 1, "only_b": 3,
        "sign_test_p": pytest.approx(paired.sign_test_p(3, 4)),
    }  # fmt: skip
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"landed_b_over_a: {5 / 3:.4f}"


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
