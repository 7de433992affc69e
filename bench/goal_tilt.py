"""Landings on TwinBody-Goal-v0 by goal kind and by how far the release is from the goal.

A drop's *initial error* is the L-body's orientation error to its goal at release
(``Target.orientation_error``: for a face goal the tilt between the face's normal and the downward
vertical, for an orientation goal the geodesic angle). The farther the release, the more the fall
has to turn the body. This bench reads ``evaluate.py --json`` reports of the goal env and counts
each policy's landings per goal kind and band of initial error, on the same drops for every policy.
With ``--runs``, it also counts the training flights of DAgger runs' last finished round
(``rounds/round_<i>.npz``): their own training drops, flown by the learner, in the same bands. The
two show whether a learner's misses are drops unlike any it trained on or drops it cannot fit.

    python bench/goal_tilt.py --report docs/report/goal_report.json --runs runs/goal_1881/seed0 \\
        --json bench/results/goal_tilt.json

Last line: ``dagger_over_expert_face_tilted: X``, the ``--policy`` policy's landings over the
expert's on the face goals (with and without hinge angles) released at least ``--tilted`` degrees
from them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from twinbody_gym.goals import GOAL_KINDS, goal_kind
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.observation import Obs
from twinbody_gym.wrappers import make_flat

FACE_KINDS = ("face", "face_hinge")


def initial_errors(seeds: list[int]) -> dict[int, tuple[str, float]]:
    """Each drop's goal kind and initial error (degrees), from ``reset(seed=...)`` of the goal env."""
    env = make_flat(GOAL_ENV_ID)
    out = {}
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        target = env.unwrapped.target
        out[int(seed)] = (goal_kind(target), math.degrees(target.orientation_error(obs[Obs.R_L].reshape(3, 3))))
    return out


def band_labels(edges: list[float]) -> list[str]:
    """The bands ``"lo-hi"`` between successive ``edges``, lowest first."""
    return [f"{lo:g}-{hi:g}" for lo, hi in itertools.pairwise(edges)]


def band_of(error_deg: float, edges: list[float]) -> str:
    """The band of ``edges`` that holds ``error_deg`` (the last one closed at its top)."""
    for label, (lo, hi) in zip(band_labels(edges), itertools.pairwise(edges)):
        if lo <= error_deg < hi or (hi == edges[-1] and error_deg == hi):
            return label
    raise ValueError(f"initial error {error_deg!r} deg is outside the bands {edges}")


def count(
    landed: dict[int, bool], drops: dict[int, tuple[str, float]], edges: list[float]
) -> dict[str, dict[str, str]]:
    """``landed/drops`` per goal kind and band, bands lowest first (those without a drop left out)."""
    table: dict[str, dict[str, list[int]]] = {}
    for seed, ok in landed.items():
        kind, error = drops[seed]
        cell = table.setdefault(kind, {}).setdefault(band_of(error, edges), [0, 0])
        cell[0] += int(ok)
        cell[1] += 1
    labels = band_labels(edges)
    return {
        k: {b: f"{table[k][b][0]}/{table[k][b][1]}" for b in labels if b in table[k]} for k in GOAL_KINDS if k in table
    }


def training_flights(run: Path) -> dict[int, bool]:
    """Each training drop's seed and whether the learner landed it, in the run's last finished round."""
    rounds = sorted((run / "rounds").glob("round_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
    if not rounds:
        raise ValueError(f"{run} holds no finished round (rounds/round_<i>.npz)")
    with np.load(rounds[-1]) as saved:
        return {int(s): bool(ok) for s, ok in zip(saved["seed"], saved["success"], strict=True)}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", type=Path, required=True, help=f"an evaluate.py --json report of {GOAL_ENV_ID}")
    parser.add_argument("--runs", type=Path, nargs="*", default=[], help="DAgger run folders: their training flights")
    parser.add_argument("--bands", default="0,60,120,180", help="band edges of the initial error (degrees)")
    parser.add_argument("--policy", default="dagger", help="the policy compared with the expert in the last line")
    parser.add_argument("--tilted", type=float, default=60.0, help="the last line's least initial error (degrees)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    edges = [float(x) for x in args.bands.split(",")]
    if len(edges) < 2 or any(b <= a for a, b in itertools.pairwise(edges)) or edges[0] < 0 or edges[-1] > 180:
        parser.error(f"--bands must be increasing edges within [0, 180] degrees, got {args.bands!r}")
    args.edges = edges
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        return tabulate(args)
    except (OSError, ValueError) as err:  # a missing file, a report it cannot use, a run without rounds, a bad band
        print(f"error: {err}", file=sys.stderr)
        return 2


def tabulate(args: argparse.Namespace) -> int:
    report = json.loads(args.report.read_text())
    if report.get("env") != GOAL_ENV_ID:
        raise ValueError(f"{args.report} is a report of {report.get('env')!r}, not {GOAL_ENV_ID}")
    landed: dict[str, dict[int, bool]] = {}
    for d in report["drops"]:
        landed.setdefault(d["policy"], {})[int(d["seed"])] = bool(d["success"])
    for name in ("expert", args.policy):
        if name not in landed:
            raise ValueError(f"{args.report} holds no drops of policy {name!r} (it has {sorted(landed)})")
    flights = {str(run): training_flights(run) for run in args.runs}
    seeds = sorted({s for by_seed in [*landed.values(), *flights.values()] for s in by_seed})
    drops = initial_errors(seeds)
    out = {
        "report": str(args.report),
        "bands_deg": args.edges,
        "report_drops": {name: count(by_seed, drops, args.edges) for name, by_seed in landed.items()},
        "training_flights": {run: count(by_seed, drops, args.edges) for run, by_seed in flights.items()},
    }
    for title, tables in (("report drops", out["report_drops"]), ("training flights", out["training_flights"])):
        for name, table in tables.items():
            print(f"{title}, {name}:")
            for kind, cells in table.items():
                print(f"  {kind:18s} " + "  ".join(f"{b:>8s}° {c:>7s}" for b, c in cells.items()))
    tilted = [s for s in landed["expert"] if drops[s][0] in FACE_KINDS and drops[s][1] >= args.tilted]
    expert = sum(landed["expert"][s] for s in tilted)
    learned = sum(landed[args.policy].get(s, False) for s in tilted)
    out["face_tilted"] = {
        "least_initial_error_deg": args.tilted,
        "drops": len(tilted),
        "expert": expert,
        args.policy: learned,
    }
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(f"{args.policy}_over_expert_face_tilted: {learned / expert if expert else float('nan'):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
