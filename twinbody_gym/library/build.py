"""Building a plan library: drops solved in batches over workers, resumable, on any backend.

Build or extend one (all cores, progress bar, resumable)::

    python -m twinbody_gym.library build --drops 3000 --out twinbody_gym/data/plans_TwinBody-v0.npz
    python -m twinbody_gym.library build --env TwinBody-Goal-v0 --drops 2000 \
        --out twinbody_gym/data/plans_TwinBody-Goal-v0.npz
    python -m twinbody_gym.library build --drops 3000 --out big.npz --backend ray --address auto
    python -m twinbody_gym.library info twinbody_gym/data/plans_TwinBody-v0.npz
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from pathlib import Path
from typing import Any

from twinbody_gym.ids import ENV_ID
from twinbody_gym.library.format import LibraryError, PlanRecord, same
from twinbody_gym.library.plans import DEFAULT_LIBRARIES, DEFAULT_LIBRARY, SOLVED, PlanLibrary
from twinbody_gym.ocp import LandingOCP
from twinbody_gym.parallel import Backend, BackendError, ProcessBackend, add_backend_arguments, backend_from_args
from twinbody_gym.seeds import LIBRARY_SEED_BASE

_WORKER: dict[str, Any] = {}


def solve_seeds(env_id: str, out: str, batch_start: int, jit: bool, seeds: list[int]) -> list[PlanRecord]:
    """Solve drops in a worker, warm-started from the library's batches before ``batch_start``.
    Each worker builds its env and solver once (compiling the NLP is paid once per worker)."""
    import gymnasium as gym

    import twinbody_gym  # noqa: F401  (registers the envs)

    if _WORKER.get("env_id") != env_id:
        env = gym.make(env_id)
        base = env.unwrapped
        _WORKER.update(env_id=env_id, env=env, ocp=LandingOCP(base.params, control_period=base.dt, jit=jit))
    env, ocp = _WORKER["env"], _WORKER["ocp"]
    if _WORKER.get("batch") != (out, batch_start):
        path = Path(out)
        ocp.library = PlanLibrary.load(path).before(batch_start) if path.exists() else None
        _WORKER["batch"] = (out, batch_start)
    records = []
    for seed in seeds:
        env.reset(seed=seed)
        drop = env.unwrapped.drop
        records.append(PlanRecord.from_solution(seed, drop, ocp.solve(drop)))
    return records


def single_target(base: Any) -> str | None:
    """The face target of every drop of the (unwrapped) env ``base``, or ``None`` where each drop has
    its own goal (``TwinBody-Goal-v0``) or the target is an orientation (the Table I envs)."""
    if getattr(base, "goal_distribution", None) is not None or not base.default_target.yaw_free:
        return None
    return base.default_target.face


def journal_path(out: Path) -> Path:
    return out.with_name(out.name + ".journal")


def read_journal(path: Path) -> list[PlanRecord]:
    """Records of an interrupted batch; a line cut short by the interruption is skipped."""
    records = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                records.append(PlanRecord.from_json(line))
            except (json.JSONDecodeError, TypeError):
                continue
    return records


def append_journal(path: Path, records: list[PlanRecord]) -> None:
    with path.open("a") as f:
        for record in records:
            f.write(record.to_json() + "\n")
        f.flush()
        os.fsync(f.fileno())


def build(
    out: Path,
    drops: int,
    env_id: str = ENV_ID,
    workers: int | None = None,
    batch: int = 200,
    jit: bool = True,
    progress: bool = True,
    backend: Backend | None = None,
) -> PlanLibrary:
    """Build or extend the library at ``out`` to the drops ``LIBRARY_SEED_BASE + [0, drops)``.

    Drops are solved in batches of ``batch`` seeds; every drop of a batch starts from the library
    of the earlier batches (so the result depends neither on the number of workers nor on the
    backend). Each solved drop is appended to ``out.journal`` at once, and ``out`` is rewritten
    (atomically) at the end of each batch: an interrupted build, run again, resumes where it
    stopped and loses no solved drop. A local worker that dies stops the build with a
    :class:`~twinbody_gym.parallel.BackendError`: only the drops being solved at that moment (one
    per worker) are lost, and the resumed build solves them; Ray retries the task of a dead worker.
    ``backend``: where the drops are solved (default: ``workers`` local processes); the Ray
    backend's workers must see ``out`` (the same machine, or a shared file system).
    """
    import gymnasium as gym
    from tqdm.auto import tqdm

    import twinbody_gym  # noqa: F401

    env = gym.make(env_id)
    base = env.unwrapped
    ocp = LandingOCP(base.params, control_period=base.dt)
    header = PlanLibrary.header_for(ocp, env_id, single_target(base))
    if out.exists():
        library = PlanLibrary.load(out, base.params, base.dt, single_target(base))
        if not same(library.header["ocp"], header["ocp"]) or library.header["env_id"] != env_id:
            raise LibraryError(f"{out} was solved with other OCP settings or env: {library.header['ocp']}")
    else:
        library = PlanLibrary.empty(header)
    journal = journal_path(out)
    known = set(library.rows["seed"].tolist())
    library.add([e for e in read_journal(journal) if int(e.seed) not in known])
    done = set(library.rows["seed"].tolist())
    seeds = [LIBRARY_SEED_BASE + i for i in range(drops)]
    todo = [s for s in seeds if s not in done]
    if backend is None:
        backend = ProcessBackend(workers, len(todo))
    bar = tqdm(total=len(seeds), initial=len(seeds) - len(todo), desc="plan library", unit="drop", disable=not progress)
    solved = len(library.solved_seeds())
    with bar, backend:  # one set of workers for the whole build: each compiles its NLPs once
        for b0 in range(0, drops, batch):
            batch_start = LIBRARY_SEED_BASE + b0
            part = [s for s in todo if batch_start <= s < batch_start + batch]
            if not part:
                continue
            if len(library):
                library.save(out)  # the earlier batches, which this batch's workers start from
            journal.unlink(missing_ok=True)
            work = functools.partial(solve_seeds, env_id, str(out.resolve()), batch_start, jit)
            new: list[PlanRecord] = []
            try:
                # One drop per task, journalled at once: an interruption loses only the drops being solved.
                for done_seeds, records in backend.iter_chunks(work, part, chunk=1):
                    append_journal(journal, records)
                    new += records
                    solved += sum(r.status in SOLVED for r in records)
                    bar.update(len(done_seeds))
                    bar.set_postfix(solved=f"{solved}/{len(library) + len(new)}")
            finally:
                library.add(new)  # once per batch: the file is rewritten from it
        library.save(out)
        journal.unlink(missing_ok=True)
    return library


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m twinbody_gym.library", description="Build, extend or describe a plan library of solved drops."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="solve drops of an env into a library (resumes an interrupted build)")
    b.add_argument("--out", type=Path, default=None, help="default: the shipped library of --env")
    b.add_argument("--drops", type=int, default=3000, help="library size to reach (default 3000)")
    b.add_argument("--env", default=ENV_ID)
    b.add_argument("--batch", type=int, default=200, help="drops per batch (later batches start from earlier ones)")
    b.add_argument("--no-jit", dest="jit", action="store_false")
    b.add_argument("--no-progress", dest="progress", action="store_false")
    add_backend_arguments(b)
    i = sub.add_parser("info", help="print a library's summary")
    i.add_argument("path", type=Path, nargs="?", default=DEFAULT_LIBRARY)
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            if args.drops < 1 or args.batch < 1:
                parser.error(f"--drops and --batch must be >= 1, got {args.drops} and {args.batch}")
            if args.out is None:
                args.out = DEFAULT_LIBRARIES.get(args.env, DEFAULT_LIBRARY.with_name(f"plans_{args.env}.npz"))
            start = time.time()
            backend = backend_from_args(args, items=args.drops)
            library = build(args.out, args.drops, args.env, batch=args.batch, jit=args.jit,
                            progress=args.progress, backend=backend)  # fmt: skip
            print(f"{args.out}: {len(library)} drops ({time.time() - start:.0f} s this run)")
        else:
            library = PlanLibrary.load(args.path)
        print(json.dumps(library.summary(), indent=1))
    except (LibraryError, BackendError) as err:
        print(f"error: {err}")
        return 2
    return 0
