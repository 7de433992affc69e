"""Where a learned policy falls short of the expert on TwinBody-Goal-v0: by goal kind, by the turn
the goal asks for at release, and by the release height.

Reads ``evaluate.py --env TwinBody-Goal-v0 --json`` reports holding both policies (or one report
per policy, ``--a`` and ``--b`` in the same order, of the same drops). Each drop is reset again
(``reset(seed=s)``; nothing is flown) for what the goal asks of it: the **turn**, the target's
orientation error at release (:meth:`~twinbody_gym.targets.Target.orientation_error`: for a face
goal the angle of the face's normal from straight down, for an orientation goal the geodesic angle
to the goal's attitude), and the release height. Among the drops the baseline (``--a-policy``, the
expert) lands, the table counts those the candidate (``--b-policy``) lands too, by kind and turn,
then by kind and height: the candidate's misses where the baseline lands are the gap.

    python bench/goal_gap.py --a docs/report/goal_report.json --json bench/results/goal_gap_report.json

Last line: ``b_over_a: X``, the candidate's landings over the baseline's on all the drops.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

import twinbody_gym  # noqa: F401  (registers the envs)
from twinbody_gym.goals import GOAL_KINDS, target_from_observation
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.wrappers import make_flat

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/: the paired reader of reports

from paired_landings import paired_reports

#: Bin edges of the turn at release (degrees) and of the release height (m).
TURN_EDGES = (0.0, 20.0, 40.0, 60.0, 90.0, 180.0)
HEIGHT_EDGES = (0.0, 0.8, 1.1, 1.4, math.inf)


def what_is_asked(seeds: list[int]) -> dict[int, tuple[float, float]]:
    """Each drop's turn at release (degrees) and release height (m), from a fresh reset."""
    env = make_flat(GOAL_ENV_ID)
    out = {}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        target = target_from_observation(obs)
        turn = math.degrees(target.orientation_error(obs[Obs.R_L].reshape(3, 3)))
        out[seed] = (turn, float(obs[Obs.com_height]))
    return out


def _labels(edges: tuple[float, ...]) -> list[str]:
    """The bins' names, in order: ``"20-40"``, ..., ``">=1.4"`` for an open last bin."""
    return [f"{lo:g}-{hi:g}" if math.isfinite(hi) else f">={lo:g}" for lo, hi in itertools.pairwise(edges)]


def _bin(value: float, edges: tuple[float, ...]) -> str:
    return _labels(edges)[int(np.searchsorted(edges, value, side="right")) - 1]


def gap(a_paths: list[Path], b_paths: list[Path], a_policy: str, b_policy: str) -> dict:
    """The table: per kind, per turn bin and per height bin, drops, the baseline's landings and,
    of those, the candidate's."""
    a, b = {}, {}
    for *_, a_drops, b_drops in paired_reports(a_paths, b_paths, a_policy, b_policy, env=GOAL_ENV_ID):
        a.update(a_drops)
        b.update(b_drops)
    asked = what_is_asked(sorted(a))
    table: dict[str, dict[str, dict[str, int]]] = {}
    for seed, record in a.items():
        turn, height = asked[seed]
        for axis, cell in (("turn", _bin(turn, TURN_EDGES)), ("height", _bin(height, HEIGHT_EDGES))):
            row = table.setdefault(f"{record['goal_kind']} by {axis}", {}).setdefault(cell, {"drops": 0, "a": 0, "b": 0})
            row["drops"] += 1
            row["a"] += bool(record["success"])
            row["b"] += bool(record["success"] and b[seed]["success"])
    rank = {axis: {label: i for i, label in enumerate(_labels(edges))} for axis, edges in (("turn", TURN_EDGES), ("height", HEIGHT_EDGES))}
    order = [(f"{k} by {axis}", axis) for axis in ("turn", "height") for k in GOAL_KINDS]
    table = {k: dict(sorted(table[k].items(), key=lambda c: rank[axis][c[0]])) for k, axis in order if k in table}
    total = {"drops": len(a), "a_landed": sum(r["success"] for r in a.values()), "b_landed": sum(r["success"] for r in b.values())}
    return {"a_policy": a_policy, "b_policy": b_policy, "reports": [str(p) for p in a_paths], "table": table, "total": total}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a", type=Path, nargs="+", required=True, help="the baseline's reports")
    parser.add_argument("--b", type=Path, nargs="+", default=None, help="the candidate's reports (default: --a's)")
    parser.add_argument("--a-policy", default="expert", help="the baseline's row (default expert)")
    parser.add_argument("--b-policy", default="dagger", help="the candidate's row (default dagger)")
    parser.add_argument("--json", type=Path, default=None, help="write the table here")
    args = parser.parse_args(argv)
    try:
        result = gap(args.a, args.b or args.a, args.a_policy, args.b_policy)
    except (OSError, ValueError, KeyError) as err:
        print(f"goal_gap: error: {err}", file=sys.stderr)
        return 2
    print(f"{'':36} {'drops':>6} {args.a_policy:>8} {'of them ' + args.b_policy:>16}")
    for name, cells in result["table"].items():
        for cell, row in cells.items():
            print(f"{name + ' ' + cell:36} {row['drops']:6d} {row['a']:8d} {row['b']:16d}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    total = result["total"]
    print(f"b_over_a: {total['b_landed'] / max(total['a_landed'], 1):.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
