"""The expert on many drops, spread over processes.

The expert is single-threaded (CasADi/IPOPT) and slow per drop (seconds), so the demonstrations and
the reachability map hand chunks of drops to a pool of processes, one per core. Each process builds
its expert once: compiling the NLP to C takes about a minute.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")

_EXPERTS: dict[tuple, Any] = {}


def process_expert(env: Any, jit: bool) -> Any:
    """This process's :class:`~agents.expert.ExpertPolicy` for ``env``'s physics and control period."""
    from agents.expert import ExpertPolicy
    from twinbody_gym.optimal_control import LandingOCP

    base = env.unwrapped
    key = (base.params, base.dt, jit)
    if key not in _EXPERTS:
        _EXPERTS[key] = ExpertPolicy.for_env(env, ocp=LandingOCP(base.params, control_period=base.dt, jit=jit))
    return _EXPERTS[key]


def default_workers(items: int) -> int:
    """One process per CPU core, at most 8 and at most one per item."""
    return max(1, min(os.cpu_count() or 1, 8, items))


def map_chunks(
    fn: Callable[[list[T]], list[Any]],
    items: Sequence[T],
    workers: int,
    chunk: int = 5,
    desc: str = "",
    unit: str = "drop",
    progress: bool = True,
) -> list[Any]:
    """``fn`` over ``items`` in chunks, in ``workers`` processes (in this one if ``workers == 1``).

    ``fn`` takes a list of items and returns one result per item; the results come back in the
    order of ``items``, whatever the number of workers. ``fn`` must be picklable (a module-level
    function or a ``functools.partial`` of one).
    """
    chunks = [list(items[i : i + chunk]) for i in range(0, len(items), chunk)]
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)
    results: list[Any] = []
    try:
        if workers <= 1:
            for part in chunks:
                results += fn(part)
                bar.update(len(part))
        else:
            context = multiprocessing.get_context("spawn")  # no fork of a process that holds torch threads
            with ProcessPoolExecutor(workers, mp_context=context) as pool:
                for part, future in zip(chunks, [pool.submit(fn, part) for part in chunks]):
                    results += future.result()
                    bar.update(len(part))
    finally:
        bar.close()
    return results
