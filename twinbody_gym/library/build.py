"""Building a plan library: drops solved in batches over workers, resumable, on any backend.

Build or extend one (all cores, progress bar, resumable)::

    python -m twinbody_gym.library build --drops 3000 --out twinbody_gym/data/plans_TwinBody-v0.npz
    python -m twinbody_gym.library build --env TwinBody-Goal-v0 --drops 2000 \
        --out twinbody_gym/data/plans_TwinBody-Goal-v0.npz
    python -m twinbody_gym.library build --drops 3000 --out big.npz --backend ray --address auto
    python -m twinbody_gym.library build --from shipped --drops 5000 --out runs/library/plans_5000.npz
    python -m twinbody_gym.library build --warm-from shipped --clearance 0.004 --drops 3000 \
        --out runs/library/plans_c4mm.npz   # the shipped library's solved drops with a 4 mm margin
    python -m twinbody_gym.library info twinbody_gym/data/plans_TwinBody-v0.npz
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinbody_gym.goals import GOAL_KINDS, goal_kind
from twinbody_gym.ids import ENV_ID
from twinbody_gym.library.format import LibraryError, PlanRecord, same
from twinbody_gym.library.plans import DEFAULT_LIBRARIES, DEFAULT_LIBRARY, SOLVED, PlanLibrary, shipped_library
from twinbody_gym.ocp import DEFAULT_STAGES, LandingOCP, TerminalSet
from twinbody_gym.parallel import Backend, BackendError, ProcessBackend, add_backend_arguments, backend_from_args
from twinbody_gym.seeds import LIBRARY_SEED_BASE

_WORKER: dict[str, Any] = {}
#: A terminal clearance from this (m) up is no margin but a different posture (the bodies are 8 mm thick).
CLEARANCE_MAX = 0.02


def check_clearance(clearance: float) -> None:
    """Raise ``ValueError`` naming ``clearance`` unless it is a terminal clearance in [0, CLEARANCE_MAX) m."""
    if not (isinstance(clearance, (int, float)) and 0 <= clearance < CLEARANCE_MAX):
        raise ValueError(f"clearance must be in [0, {CLEARANCE_MAX}) m, got {clearance!r}")


@dataclass(frozen=True)
class BuildSolver:
    """How a build solves its drops, the same in every worker.

    Attributes:
        jit: compile the dynamics (66 s per worker, then each solve about 5x faster).
        clearance: the terminal set's R-body clearance (m, :class:`~twinbody_gym.ocp.TerminalSet`)
            where it is not the default: a margin for learners, which land within a few millimetres
            of their labels' plans. The ``relaxed`` stage, which would undercut it, is left out.
        max_error_deg, max_rate: the terminal set's orientation and rate margins (degrees, rad/s)
            where they are not the default (5°, 0.5 rad/s: half the criterion's): margins for
            learners too, which land within a few degrees of their labels' plans. On an env of many
            goals the three margins are those of its goals whose set is the criterion (face goals,
            goals that fix the hinge angles; :attr:`LandingOCP.criterion`); orientation goals keep Ψ.
        warm_from: a library whose plans start every drop instead of the build's earlier batches,
            and only them (the ``library`` stage alone, no cascade): a library re-solved with a new
            clearance starts each drop from its own old plan, and a drop that does not converge from
            there is recorded unsolved rather than searched for seconds.
    """

    jit: bool = True
    clearance: float | None = None
    warm_from: str | None = None
    max_error_deg: float | None = None
    max_rate: float | None = None

    def __post_init__(self) -> None:
        if self.clearance is not None:
            check_clearance(self.clearance)
        self.margins()  # a bad margin is refused here, naming it

    def margins(self) -> TerminalSet | None:
        """The criterion with the build's margins, or None where it has none."""
        given = {"clearance": self.clearance, "max_error_deg": self.max_error_deg, "max_rate": self.max_rate}
        given = {k: v for k, v in given.items() if v is not None}
        return TerminalSet(**given) if given else None

    def ocp(self, base: Any) -> LandingOCP:
        """The solver of the (unwrapped) env ``base``'s drops."""
        margins = self.margins()
        if margins is None and self.warm_from is None:
            return LandingOCP(base.params, control_period=base.dt, jit=self.jit)
        stages = ("library",) if self.warm_from is not None else tuple(s for s in DEFAULT_STAGES if s != "relaxed")
        sets = {"terminal": margins} if single_target(base) is not None else {"criterion": margins}
        return LandingOCP(base.params, control_period=base.dt, stages=stages, jit=self.jit, **sets)


def solve_seeds(env_id: str, out: str, batch_start: int, solver: BuildSolver, seeds: list[int]) -> list[PlanRecord]:
    """Solve drops in a worker, warm-started from the library's batches before ``batch_start`` (or
    from ``solver.warm_from``). Each worker builds its env and solver once (compiling the NLP is paid
    once per worker)."""
    import gymnasium as gym

    import twinbody_gym  # noqa: F401  (registers the envs)

    if _WORKER.get("key") != (env_id, solver):
        env = gym.make(env_id)
        ocp = solver.ocp(env.unwrapped)
        if solver.warm_from is not None:
            ocp.library = PlanLibrary.load(solver.warm_from)
        _WORKER.clear()
        _WORKER.update(key=(env_id, solver), env=env, ocp=ocp)
    env, ocp = _WORKER["env"], _WORKER["ocp"]
    if solver.warm_from is None and _WORKER.get("batch") != (out, batch_start):
        path = Path(out)
        ocp.library = PlanLibrary.load(path).before(batch_start) if path.exists() else None
        _WORKER["batch"] = (out, batch_start)
    records = []
    for seed in seeds:
        env.reset(seed=seed)
        drop = env.unwrapped.drop
        records.append(PlanRecord.from_solution(seed, drop, ocp.solve(drop)))
    return records


def check_goal_kinds(goal_kinds: tuple[str, ...], env_id: str, base: Any) -> tuple[str, ...]:
    """``goal_kinds``, or a ``ValueError`` naming what is wrong with them for ``env_id``."""
    unknown = [k for k in goal_kinds if k not in GOAL_KINDS]
    if unknown or not goal_kinds:
        raise ValueError(f"unknown goal kind(s) {unknown or list(goal_kinds)}; known: {list(GOAL_KINDS)}")
    target = single_target(base)
    if target is not None:
        raise ValueError(f"goal kinds apply to an env of many goals; {env_id}'s drops all have the target {target!r}")
    return tuple(goal_kinds)


def drop_goal_kind(env: Any, seed: int) -> str:
    """The kind of the goal that ``env.reset(seed=seed)`` draws."""
    env.reset(seed=seed)
    return goal_kind(env.unwrapped.target)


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
    start_from: Path | None = None,
    clearance: float | None = None,
    warm_from: Path | None = None,
    max_error_deg: float | None = None,
    max_rate: float | None = None,
    goal_kinds: tuple[str, ...] | None = None,
) -> PlanLibrary:
    """Build or extend the library at ``out`` to the drops ``LIBRARY_SEED_BASE + [0, drops)``.

    ``start_from``: a library of the same env and OCP settings (the shipped one, say) that a new
    ``out`` starts as, so that only the drops it lacks are solved; ``start_from`` itself is not
    written. Ignored once ``out`` exists (a resumed build goes on from ``out``).

    ``clearance``, ``max_error_deg``, ``max_rate`` and ``warm_from``: see :class:`BuildSolver`. With
    ``warm_from``, only the drops it holds solved are solved (a margin on the terminal set only
    shrinks it: a drop not solved without the margin is not tried with it).

    ``goal_kinds`` (an env of many goals): solve only the drops whose goal is of these kinds
    (:data:`~twinbody_gym.goals.GOAL_KINDS`), where the data is thin; the others are left out, and
    a later build without it solves them.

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
    source = None if warm_from is None else str(Path(warm_from).resolve())
    solver = BuildSolver(jit, clearance, source, max_error_deg, max_rate)
    kinds = None if goal_kinds is None else check_goal_kinds(goal_kinds, env_id, base)
    header = PlanLibrary.header_for(solver.ocp(base), env_id, single_target(base))
    if start_from is not None and not out.exists():
        PlanLibrary.load(start_from, base.params, base.dt, single_target(base)).save(out)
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
    if kinds is not None:
        seeds = [s for s in seeds if drop_goal_kind(env, s) in kinds]
    if warm_from is not None:
        source = PlanLibrary.load(warm_from, base.params, base.dt, single_target(base))
        solved_before = set(source.solved_seeds())
        seeds = [s for s in seeds if s in solved_before]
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
            work = functools.partial(solve_seeds, env_id, str(out.resolve()), batch_start, solver)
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


def library_argument(value: str | Path | None, env_id: str) -> Path | None:
    """A ``--from`` or ``--warm-from`` value: a library file, or ``"shipped"``, the env's shipped one."""
    if value is None:
        return None
    return shipped_library(env_id) if str(value) == "shipped" else Path(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m twinbody_gym.library", description="Build, extend or describe a plan library of solved drops."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="solve drops of an env into a library (resumes an interrupted build)")
    b.add_argument("--out", type=Path, default=None, help="default: the shipped library of --env")
    b.add_argument("--drops", type=int, default=3000, help="library size to reach (default 3000)")
    b.add_argument("--env", default=ENV_ID)
    b.add_argument(
        "--from", dest="start_from", default=None, metavar="LIBRARY",
        help="a new --out starts as a copy of this library ('shipped': the env's shipped one); its drops are not solved again",
    )  # fmt: skip
    b.add_argument("--batch", type=int, default=200, help="drops per batch (later batches start from earlier ones)")
    # The terminal set's margins for learners' labels (on the goal env: its criterion goals').
    for field, metavar, what in (
        ("clearance", "M", "R-body clearance (m)"),
        ("max_error_deg", "DEG", "orientation margin (degrees)"),
        ("max_rate", "RAD_S", "rate margin (rad/s)"),
    ):
        default = getattr(TerminalSet(), field)
        b.add_argument(f"--{field.replace('_', '-')}", type=float, default=None, metavar=metavar,
                       help=f"the terminal set's {what}, default {default:g}: a margin for learners")  # fmt: skip
    b.add_argument(
        "--goal-kinds", default=None, metavar="KINDS",
        help=f"an env of many goals: only the drops whose goal is of these kinds, comma-separated (of {', '.join(GOAL_KINDS)})",
    )  # fmt: skip
    b.add_argument(
        "--warm-from", type=Path, default=None, metavar="LIBRARY",
        help="start every drop from this library's plans ('shipped': the env's shipped one) and solve only the drops it solved",
    )  # fmt: skip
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
                            progress=args.progress, backend=backend, clearance=args.clearance,
                            max_error_deg=args.max_error_deg, max_rate=args.max_rate,
                            goal_kinds=None if args.goal_kinds is None else tuple(args.goal_kinds.split(",")),
                            start_from=library_argument(args.start_from, args.env),
                            warm_from=library_argument(args.warm_from, args.env))  # fmt: skip
            print(f"{args.out}: {len(library)} drops ({time.time() - start:.0f} s this run)")
        else:
            library = PlanLibrary.load(args.path)
        print(json.dumps(library.summary(), indent=1))
    except (LibraryError, BackendError, ValueError) as err:
        print(f"error: {err}")
        return 2
    return 0
