"""bench/robustness.py: its conditions, a small run that resumes from its journal, the plot, bad arguments."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from twinbody_gym.perturbations import GROUPS, ROBUST

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("robustness", ROOT / "bench" / "robustness.py")
robustness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(robustness)


def test_the_conditions_turn_up_one_group_at_a_time_then_all() -> None:
    table = robustness.conditions((0.5, 2.0))
    assert list(table) == ["nominal", *(f"{g}@{lv}" for g in (*GROUPS, "all") for lv in ("0.5", "2"))]
    assert table["motors@2"].motor_time_constant == 2 * ROBUST.motor_time_constant
    assert table["motors@2"].release_spin == 0.0 and table["sensors@0.5"].motor_time_constant == 0.0
    assert table["all@0.5"] == ROBUST.scaled(0.5)
    with_rest = robustness.conditions((0.5, 2.0), leave_one_out=True)
    assert list(with_rest)[: len(table)] == list(table)  # the table's rows first, as they were
    assert with_rest["all-motors@2"] == ROBUST.scaled(2.0).without("motors")
    assert with_rest["all-sensors@0.5"].imu_rate_bias == 0.0 and with_rest["all-sensors@0.5"].release_spin > 0


def test_an_expert_option_names_the_arm_it_changes() -> None:
    suffix = robustness.option_suffix(["replan_budget=0.060", "clearance=0.006", "replan_iterations=50"])
    assert suffix == "[replan_budget=0.06;clearance=0.006;replan_iterations=50]"
    assert robustness.arm(f"expert_replan{suffix}") == (
        "expert_replan", {"replan_budget": 0.06, "clearance": 0.006, "replan_iterations": 50}
    )
    assert robustness.arm("expert") == ("expert", {}) and robustness.option_suffix([]) == ""


def test_a_led_policy_reads_each_conditions_motors() -> None:
    """The led policies are built per condition: each leads its own env's motor lag (none nominal)."""
    table = robustness.conditions((1.0, 2.0))
    led = {c: robustness._learned("dagger_lead", robustness._env(c, table[c]), {}) for c in ("nominal", "motors@1", "motors@2")}
    assert [led[c].time_constant for c in led] == [0.0, ROBUST.motor_time_constant, 2 * ROBUST.motor_time_constant]
    assert robustness._learned("dagger_lead", robustness._env("motors@2", table["motors@2"]), {}) is led["motors@2"]


def test_a_small_run_resumes_from_its_journal_and_plots(tmp_path: Path, capsys) -> None:
    out, png = tmp_path / "robust.json", tmp_path / "robust.png"
    argv = ["--drops", "2", "--policies", "zero", "--workers", "1", "--json", str(out), "--plot", str(png)]
    assert robustness.main([*argv, "--conditions", "nominal,motors@1"]) == 0
    journal = out.with_name(out.name + ".journal").read_text().splitlines()
    assert len(journal) == 4 and {json.loads(line)["condition"] for line in journal} == {"nominal", "motors@1"}
    assert robustness.main(argv) == 0  # the rest of the conditions; the four flown are not flown again
    journal = out.with_name(out.name + ".journal").read_text().splitlines()
    assert len(journal) == 2 * len(robustness.conditions())
    summary = json.loads(out.read_text())
    assert summary["table"]["nominal"]["zero"] == {
        "landed": 0, "drops": 2, "success_rate": 0.0, "success_ci95": summary["table"]["nominal"]["zero"]["success_ci95"],
    }  # fmt: skip
    assert png.stat().st_size > 10_000
    assert "| nominal | 0/2 |" in capsys.readouterr().out


def test_other_drops_and_all_but_one_group(tmp_path: Path, capsys) -> None:
    out = tmp_path / "loo.json"
    argv = ["--drops", "1", "--seed", "3000100", "--policies", "zero", "--workers", "1", "--json", str(out)]
    assert robustness.main([*argv, "--conditions", "all-motors@1,nominal"]) == 0
    summary = json.loads(out.read_text())
    assert summary["seed"] == 3000100 and {r["seed"] for r in summary["records"]} == {3000100}
    assert summary["table"]["all-motors@1"]["zero"]["drops"] == 1 and "motor_time_constant" not in summary["conditions"]["all-motors@1"]
    assert list(summary["table"])[-1] == "all-motors@1"  # after the table's own rows
    assert "| all-motors@1 | 0/1 |" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policies", "cat"], "unknown: cat"),
        (["--drops", "0"], "--drops >= 1 (got 0)"),
        (["--levels", "0,1"], "--levels positive numbers (got '0,1')"),
        (["--conditions", "motors@9", "--policies", "zero"], "--conditions from nominal"),
        (["--policies", "sac_robust", "--sac-robust-model", "missing.zip"], "model file not found: missing.zip"),
        (["--policies", "sac_robust_lead", "--sac-robust-model", "missing.zip"], "model file not found: missing.zip"),
        (["--expert-option", "cat=1"], "--expert-option must be KEY=VALUE with KEY one of replan_budget"),
        (["--expert-option", "replan_budget=-0.1"], "--expert-option replan_budget must be a number > 0, got '-0.1'"),
        (["--expert-option", "replan_budget=0.06", "--policies", "expert"], "is for re-planning experts, not expert"),
    ],
)
def test_bad_arguments_are_refused_naming_them(argv: list[str], message: str, tmp_path: Path, capsys) -> None:
    assert robustness.main([*argv, "--json", str(tmp_path / "r.json")]) == 2
    assert message in capsys.readouterr().out
