"""bench/goal_kinds.py: the summary by goal kind from its journal (a resumed run), the plot, the error path."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from twinbody_gym.goals import GOAL_KINDS

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("goal_kinds", ROOT / "bench" / "goal_kinds.py")
goal_kinds = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(goal_kinds)


def _record(kind: str, seed: int, success: bool, energy: float) -> dict:
    return {
        "kind": kind, "seed": seed, "goal": "back/free", "success": success, "orientation_error_deg": 1.0,
        "hinge_error_deg": 0.0, "energy": energy, "status": "optimal" if success else "infeasible",
        "stage": "soft", "plan_seconds": 0.5,
    }  # fmt: skip


def test_a_finished_journal_is_summarised_without_solving_again(tmp_path: Path, capsys) -> None:
    out = tmp_path / "kinds.json"
    records = [_record(k, s, success=(s == 0), energy=1e-6 * (s + 1)) for k in GOAL_KINDS for s in range(2)]
    out.with_name(out.name + ".journal").write_text("".join(json.dumps(r) + "\n" for r in records))
    assert (
        goal_kinds.main(["--drops", "2", "--workers", "1", "--json", str(out), "--plot", str(tmp_path / "k.png")]) == 0
    )
    summary = json.loads(out.read_text())
    for kind in GOAL_KINDS:
        assert summary["by_kind"][kind]["landed"] == 1 and summary["by_kind"][kind]["drops"] == 2
        assert summary["by_kind"][kind]["median_energy_landed"] == pytest.approx(1e-6)
    assert capsys.readouterr().out.strip().splitlines()[-1] == "expert_goal_landings_vs_face: 1.000"
    assert (tmp_path / "k.png").stat().st_size > 10_000
    # The journal's episodes were flown at the default release tilt: another tilt is refused.
    assert goal_kinds.main(["--drops", "2", "--orientation-max-tilt", "90", "--json", str(out)]) == 2
    assert "was made with --orientation-max-tilt 60, not 90" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--drops", "0", "--json", "x.json"], "--drops must be >= 1"),
        (["--kinds", "edge", "--json", "x.json"], "--kinds among"),
        (["--drops", "1"], "--json is required"),
        (["--replot", "missing.json", "--plot", "x.png"], "missing: missing.json"),
    ],
)
def test_bad_arguments_exit_2(argv: list[str], message: str, capsys) -> None:
    assert goal_kinds.main(argv) == 2
    assert message in capsys.readouterr().out
