"""The expert on many drops, spread over processes.

The expert is single-threaded (CasADi/IPOPT) and takes a fraction of a second to seconds per drop,
so the plan library, the demonstrations and the reachability map hand chunks of drops to a pool of
processes, one per core. Each process builds its expert once (compiling the NLP to C is paid once
per process).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")

_EXPERTS: dict[tuple, Any] = {}


def process_expert(env: Any, jit: bool, library: str = "default") -> Any:
    """This process's :class:`~twinbody_gym.expert.ExpertPolicy` for ``env``'s physics and control
    period, with the plan ``library`` (a path, or the default library where it fits)."""
    from twinbody_gym.expert import ExpertPolicy

    base = env.unwrapped
    key = (base.params, base.dt, jit, library)
    if key not in _EXPERTS:
        _EXPERTS[key] = ExpertPolicy.for_env(env, jit=jit, library=library)
    return _EXPERTS[key]


def default_workers(items: int) -> int:
    """One process per CPU core, at most 8 and at most one per item."""
    return max(1, min(os.cpu_count() or 1, 8, items))


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` fresh (spawned) processes: no fork of a process that holds torch threads."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def iter_chunks(
    fn: Callable[[list[T]], list[Any]],
    items: Sequence[T],
    workers: int,
    chunk: int = 5,
    pool: ProcessPoolExecutor | None = None,
) -> Iterator[tuple[list[T], list[Any]]]:
    """``fn`` over ``items`` in chunks, in ``workers`` processes (in this one if ``workers == 1``).

    Yields each chunk with its results as soon as it and every chunk before it are done, in the
    order of ``items`` whatever the number of workers. ``fn`` takes a list of items and returns one
    result per item; it must be picklable (a module-level function or a ``functools.partial`` of one).
    ``pool``: processes to reuse across calls (their experts stay compiled); by default a new pool.
    """
    chunks = [list(items[i : i + chunk]) for i in range(0, len(items), chunk)]
    if workers <= 1 and pool is None:
        for part in chunks:
            yield part, fn(part)
        return
    with contextlib.nullcontext(pool) if pool is not None else process_pool(workers) as executor:
        futures = [executor.submit(fn, part) for part in chunks]
        try:
            for part, future in zip(chunks, futures):
                yield part, future.result()
        finally:
            for future in futures:  # interrupted: do not start what is still queued
                future.cancel()


def map_chunks(
    fn: Callable[[list[T]], list[Any]],
    items: Sequence[T],
    workers: int,
    chunk: int = 5,
    desc: str = "",
    unit: str = "drop",
    progress: bool = True,
) -> list[Any]:
    """All results of :func:`iter_chunks`, in the order of ``items``, with a progress bar."""
    results: list[Any] = []
    with tqdm(total=len(items), desc=desc, unit=unit, disable=not progress) as bar:
        for part, out in iter_chunks(fn, items, workers, chunk):
            results += out
            bar.update(len(part))
    return results
