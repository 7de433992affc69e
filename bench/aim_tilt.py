"""How far to aim off: the goal DAgger's flights on the model toward aimed-off goals (``agents.aiming``).

On ``--episodes`` drops from ``--seed`` of ``--env``, flies the shipped DAgger on the model (the
nominal copy :class:`~agents.aiming.AimedPolicy` flies) toward the drop's goal and toward its
aimed-off goals on every ring of ``--rings`` (tilts in degrees; :data:`~agents.aiming.AIM_AXES`
axes a ring unless ``--axes``), and records which flights land; with ``--members``, it flies each
of the ensemble's members alone toward the same goals too (``AimedPolicy`` tries them where the
ensemble lands none).
``AimedPolicy`` with a set of rings lands a drop of the nominal env when one of the flights of its
rings (or the goal's own) lands there, so each set of ``--sets`` (rings joined by ``+``) is scored
by that: landings by goal kind, as asked and aimed, and aimed with the members. Pick the rings on
drops that will not measure them.

    python bench/aim_tilt.py --seed 3006200 --episodes 400 --rings 3,6,10 --sets 3,6,10,3+6,3+6+10 \\
        --members --workers 2 --json bench/results/aim_tilt.json

Last line: ``aimed_over_dagger: X``, the landings with the shipped rings
(:data:`~agents.aiming.AIM_TILTS`), and the members if flown, over the landings as asked.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path
from typing import Any

from agents.aiming import AIM_AXES, AIM_TILTS, AimedPolicy, aim_offsets
from agents.registry import make_aimed, one_thread_a_worker
from twinbody_gym.ids import GOAL_ENV_ID
from twinbody_gym.parallel import add_backend_arguments, backend_from_args
from twinbody_gym.wrappers import make_flat


@functools.lru_cache(maxsize=1)
def _worker(env_id: str, rings: tuple[float, ...], axes: int) -> tuple[Any, AimedPolicy]:
    """The env and its shipped DAgger aimed with ``rings`` (degrees), once per worker process."""
    one_thread_a_worker()  # the workers share the cores
    env = make_flat(env_id)
    return env, make_aimed(env, tilts=tuple(math.radians(t) for t in rings), axes=axes)


def ring_name(rings: tuple[float, ...]) -> str:
    """``"3+6"`` for the rings of 3° and 6° (tilts in degrees)."""
    return "+".join(f"{t:g}" for t in rings)


def fly(
    seeds: list[int], env_id: str, rings: tuple[float, ...], axes: int, members: bool = False
) -> list[dict[str, Any]]:
    """For each drop of ``seeds``: its goal kind, and whether each flight on the model lands (the goal
    first, then ``axes`` aimed-off goals per ring of ``rings``, degrees); with ``members``, the same
    for each member of the ensemble alone (``members_landed``)."""
    env, aimed = _worker(env_id, rings, axes)
    pilots = aimed.pilots[1:] if members else []
    rows = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        options = aimed.guess.drop_options(obs)
        landed = aimed.landings(options, aimed.offsets)
        row = {"seed": seed, "goal_kind": info.get("goal_kind"), "landed": landed}
        if members:
            row["members_landed"] = [aimed.landings(options, aimed.offsets, m) for m in pilots]
        rows.append(row)
    return rows


def tally(
    rows: list[dict[str, Any]], rings: tuple[float, ...], axes: int, sets: tuple[tuple[float, ...], ...]
) -> dict[str, Any]:
    """Landings by goal kind as asked and aimed with each set of rings (each a subset of ``rings``)."""
    kinds = sorted({str(r["goal_kind"]) for r in rows})

    def count(flights: list[int], members: bool = False) -> dict[str, int]:
        def lands(row: dict[str, Any]) -> bool:
            flown = [row["landed"], *(row.get("members_landed", []) if members else [])]
            return any(landed[i] for landed in flown for i in flights)

        hit = [lands(r) for r in rows]
        by_kind = {k: sum(h for h, r in zip(hit, rows) if str(r["goal_kind"]) == k) for k in kinds}
        return {**by_kind, "all": sum(hit)}

    table = {"as asked": count([0])}
    for chosen in sets:
        flights = [0] + [1 + rings.index(t) * axes + j for t in chosen for j in range(axes)]
        table[f"aimed {ring_name(chosen)} deg"] = count(flights)
        if any("members_landed" in r for r in rows):
            table[f"aimed {ring_name(chosen)} deg, members"] = count(flights, members=True)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=GOAL_ENV_ID, help=f"the env (default {GOAL_ENV_ID})")
    parser.add_argument("--seed", type=int, default=3006200, help="the first drop's seed (default: the drops E)")
    parser.add_argument("--episodes", type=int, default=400, help="how many drops (default 400)")
    parser.add_argument("--rings", default="3,6,10", help="the rings flown: tilts in degrees, comma-separated")
    parser.add_argument("--sets", default="3,6,10,3+6,3+6+10", help="sets of those rings scored, + within a set")
    parser.add_argument("--axes", type=int, default=AIM_AXES, help=f"tilt axes a ring (default {AIM_AXES})")
    parser.add_argument(
        "--members", action="store_true", help="fly each of the ensemble's members alone toward the same goals too"
    )
    parser.add_argument("--json", type=Path, default=None, help="write the table and the drops here")
    add_backend_arguments(parser)
    args = parser.parse_args(argv)
    try:
        rings = tuple(float(t) for t in args.rings.split(","))
        sets = tuple(tuple(float(t) for t in chosen.split("+")) for chosen in args.sets.split(","))
        aim_offsets(tuple(math.radians(t) for t in rings), args.axes)  # the policy's own check, before any worker
    except ValueError as err:
        parser.error(f"--rings {args.rings!r}, --sets {args.sets!r}: {err}")
    if not all(t in rings for chosen in sets for t in chosen):
        parser.error(f"every ring of --sets {args.sets!r} must be one of --rings {args.rings!r}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    seeds = list(range(args.seed, args.seed + args.episodes))
    work = functools.partial(fly, env_id=args.env, rings=rings, axes=args.axes, members=args.members)
    with backend_from_args(args, items=len(seeds)) as backend:
        rows = backend.map(work, seeds, chunk=10, desc="aim")
    table = tally(rows, rings, args.axes, sets)
    for name, row in table.items():
        print(f"{name:>16}: {json.dumps(row)}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        result = {
            "env": args.env,
            "seed": args.seed,
            "episodes": args.episodes,
            "rings": rings,
            "axes": args.axes,
            "members": args.members,
            "table": table,
            "drops": rows,
        }
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    default = f"aimed {ring_name(tuple(round(math.degrees(t), 6) for t in AIM_TILTS))} deg"
    default += ", members" if args.members else ""
    if default in table and table["as asked"]["all"]:
        print(f"aimed_over_dagger: {table[default]['all'] / table['as asked']['all']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
