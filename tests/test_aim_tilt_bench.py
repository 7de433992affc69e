"""bench/aim_tilt.py: the goal DAgger's flights on the model toward aimed-off goals, scored by set of rings."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("aim_tilt", ROOT / "bench" / "aim_tilt.py")
aim_tilt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(aim_tilt)


def _row(seed: int, kind: str, landed: list[bool]) -> dict:
    return {"seed": seed, "goal_kind": kind, "landed": landed}


def test_a_set_lands_a_drop_when_the_goal_or_one_of_its_rings_flights_lands():
    # Two rings of two axes: flights [goal, ring 3 (2), ring 6 (2)].
    rows = [
        _row(0, "face", [True, False, False, False, False]),  # as asked
        _row(1, "face", [False, True, False, False, False]),  # the 3° ring only
        _row(2, "orientation", [False, False, False, False, True]),  # the 6° ring only
        _row(3, "orientation", [False, False, False, False, False]),  # nothing
    ]
    table = aim_tilt.tally(rows, (3.0, 6.0), 2, ((3.0,), (6.0,), (3.0, 6.0)))
    assert table["as asked"] == {"face": 1, "orientation": 0, "all": 1}
    assert table["aimed 3 deg"] == {"face": 2, "orientation": 0, "all": 2}
    assert table["aimed 6 deg"] == {"face": 1, "orientation": 1, "all": 2}
    assert table["aimed 3+6 deg"] == {"face": 2, "orientation": 1, "all": 3}


def test_with_members_a_set_lands_a_drop_when_the_ensemble_or_a_member_lands_one_of_its_flights():
    rows = [
        {**_row(0, "face", [False, True, False]), "members_landed": [[False] * 3, [False] * 3]},
        {**_row(1, "face", [False, False, False]), "members_landed": [[False] * 3, [False, True, False]]},
        {**_row(2, "face", [False, False, False]), "members_landed": [[False, False, True], [False] * 3]},
        {**_row(3, "face", [False, False, False]), "members_landed": [[False] * 3, [False] * 3]},
    ]
    # One ring of two axes: flights [goal, ring 3 (2)], for the ensemble and for each member.
    table = aim_tilt.tally(rows, (3.0,), 2, ((3.0,),))
    assert table["aimed 3 deg"]["all"] == 1
    assert table["aimed 3 deg, members"] == {"face": 3, "all": 3}


def test_the_flights_are_those_of_the_policy_on_the_model(tmp_path):
    out = tmp_path / "aim.json"
    assert aim_tilt.main(["--seed", "3006205", "--episodes", "2", "--rings", "3", "--sets", "3", "--axes", "2",
                          "--members", "--workers", "1", "--json", str(out)]) == 0  # fmt: skip
    result = json.loads(out.read_text())
    first = result["drops"][0]
    # Drop 3,006,205 of E: its face goal missed as asked, landed aimed (tests/test_aiming.py).
    assert first["seed"] == 3006205 and first["goal_kind"] == "face" and len(first["landed"]) == 3
    assert first["landed"][0] is False and any(first["landed"][1:])
    assert result["table"]["aimed 3 deg"]["all"] >= result["table"]["as asked"]["all"] + 1
    # Each member of the ensemble flown alone toward the same goals.
    assert len(first["members_landed"]) >= 2 and all(len(m) == 3 for m in first["members_landed"])
    assert result["table"]["aimed 3 deg, members"]["all"] >= result["table"]["aimed 3 deg"]["all"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rings", "3,x"], "--rings"),
        (["--rings", "0"], "tilts"),
        (["--rings", "3", "--sets", "6"], "must be one of --rings"),
        (["--episodes", "0"], "--episodes"),
    ],
)
def test_bad_arguments_are_refused_by_name(args, message, capsys):
    with pytest.raises(SystemExit):
        aim_tilt.main(args)
    assert message in capsys.readouterr().err
