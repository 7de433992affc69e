"""One parallel map, two backends: local processes (the default) or a Ray cluster.

The expert is single-threaded (CasADi/IPOPT) and takes a fraction of a second to seconds per drop,
so the plan library, the dataset, the reachability map and evaluations hand chunks of drops to
workers. A worker keeps what it builds (an env, a solver with its compiled NLPs) for the next
chunk, so it is built once per worker. Results come back in the order of the items, whatever the
backend and the number of workers, so a build gives the same rows on either.

| backend | workers | where |
| --- | --- | --- |
| ``"process"`` | ``workers`` spawned processes (default: one per core, at most 8); 1: in this process | this machine |
| ``"ray"`` | the cluster's CPUs, one task per chunk (a task whose worker dies is retried) | ``ray.init(address)``: ``"auto"``, ``"ray://host:10001"``, ``RAY_ADDRESS``, or a local cluster |

Ray is an optional extra (``pip install "twinbody-gym[ray]"``). This module imports nothing of
the package above it.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")


class BackendError(RuntimeError):
    """A backend that cannot start: the ``ray`` extra missing, a cluster that does not answer."""


def default_workers(items: int) -> int:
    """One process per CPU core, at most 8 and at most one per item."""
    return max(1, min(os.cpu_count() or 1, 8, items))


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` fresh (spawned) processes: no fork of a process that holds torch threads."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _chunks(items: Sequence[T], chunk: int) -> list[list[T]]:
    return [list(items[i : i + chunk]) for i in range(0, len(items), chunk)]


class Backend:
    """Where chunks of work run. Use as a context manager around many calls (its workers, and what
    they built, are kept until the block ends); a call outside one starts and stops them itself."""

    name = ""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def iter_chunks(
        self, fn: Callable[[list[T]], list[Any]], items: Sequence[T], chunk: int = 5
    ) -> Iterator[tuple[list[T], list[Any]]]:
        """``fn`` over ``items`` in chunks; yields each chunk with its results as soon as it and
        every chunk before it are done, in the order of ``items``. ``fn`` takes a list of items and
        returns one result per item; it must be picklable (a module-level function or a
        ``functools.partial`` of one)."""
        raise NotImplementedError

    def map(
        self,
        fn: Callable[[list[T]], list[Any]],
        items: Sequence[T],
        chunk: int = 5,
        desc: str = "",
        unit: str = "drop",
        progress: bool = True,
    ) -> list[Any]:
        """All results of :meth:`iter_chunks`, in the order of ``items``, with a progress bar."""
        results: list[Any] = []
        with tqdm(total=len(items), desc=desc, unit=unit, disable=not progress) as bar:
            for part, out in self.iter_chunks(fn, items, chunk):
                results += out
                bar.update(len(part))
        return results


class ProcessBackend(Backend):
    """``workers`` local processes (spawned), or this process alone for ``workers <= 1``.

    Args:
        workers: processes; ``None``: :func:`default_workers` of ``items``.
        items: how many items the work has (bounds the default number of workers).
    """

    name = "process"

    def __init__(self, workers: int | None = None, items: int = 1 << 30) -> None:
        if workers is not None and workers < 1:
            raise BackendError(f"workers must be >= 1, got {workers}")
        self.workers = workers or default_workers(items)
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> ProcessBackend:
        if self.workers > 1 and self._pool is None:
            self._pool = process_pool(self.workers)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def iter_chunks(self, fn, items, chunk=5):
        parts = _chunks(items, chunk)
        if self.workers <= 1:
            for part in parts:
                yield part, fn(part)
            return
        with contextlib.nullcontext(self._pool) if self._pool is not None else process_pool(self.workers) as pool:
            futures = [pool.submit(fn, part) for part in parts]
            try:
                for part, future in zip(parts, futures):
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        raise BackendError(
                            f"a worker process died (killed, or out of memory) while the items from {part[0]!r} on "
                            "were being worked on; what came back before is kept"
                        ) from None
                    yield part, result
            finally:
                for future in futures:  # interrupted: do not start what is still queued
                    future.cancel()


def _reachable(address: str, timeout: float = 5.0) -> bool:
    """Whether something listens at ``host:port`` (so that ``ray.init`` does not wait on nothing)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _call(fn: Callable[[list[T]], list[Any]], part: list[T]) -> list[Any]:
    return fn(part)


class RayBackend(Backend):
    """Tasks on a Ray cluster: one task per chunk, results in order.

    Args:
        address: the cluster (``"auto"``, ``"host:6379"``, ``"ray://host:10001"``); ``None``: the
            ``RAY_ADDRESS`` environment variable, or else a local cluster started here.
        num_cpus: CPUs of a local cluster started here (default: all); ignored when joining one.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise BackendError(
                'the Ray backend needs the ray extra: pip install "twinbody-gym[ray]" (or pip install ray)'
            ) from None
        self._ray = ray
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus = num_cpus
        self._started = False

    def __enter__(self) -> RayBackend:
        ray = self._ray
        if ray.is_initialized():
            return self
        if self.address not in (None, "auto", "local") and not _reachable(self.address):
            raise BackendError(f"no Ray cluster answers at {self.address}; start one (ray start --head) or fix --address")
        try:
            kwargs = {"num_cpus": self.num_cpus} if self.address is None else {}
            ray.init(address=self.address, log_to_driver=False, include_dashboard=False, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise BackendError(f"cannot join the Ray cluster at {self.address}: {err}") from None
        self._started = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False

    def iter_chunks(self, fn, items, chunk=5):
        with contextlib.ExitStack() as stack:
            if not self._ray.is_initialized():
                stack.enter_context(self)
            task = self._ray.remote(num_cpus=1)(_call)
            fn_ref = self._ray.put(fn)  # shipped once, not with every chunk
            parts = _chunks(items, chunk)
            refs = [task.remote(fn_ref, part) for part in parts]
            try:
                for part, ref in zip(parts, refs):
                    yield part, self._ray.get(ref)
            finally:
                for ref in refs:  # interrupted: drop what has not run
                    self._ray.cancel(ref)


#: The backends by name.
BACKENDS: dict[str, type[Backend]] = {"process": ProcessBackend, "ray": RayBackend}


def make_backend(name: str = "process", workers: int | None = None, items: int = 1 << 30, address: str | None = None):
    """A backend by name: ``"process"`` (``workers`` processes) or ``"ray"`` (the cluster at
    ``address``; ``workers``: CPUs of a local cluster started here)."""
    if name == "process":
        if address is not None:
            raise BackendError("--address is for --backend ray")
        return ProcessBackend(workers, items)
    if name == "ray":
        return RayBackend(address, num_cpus=workers)
    raise BackendError(f"unknown backend {name!r}; choose from {', '.join(BACKENDS)}")


def add_backend_arguments(parser: argparse.ArgumentParser, workers: int | None = None) -> None:
    """``--workers``, ``--backend`` and ``--address``, the same in every command that spreads work
    (``workers``: the default number of processes; ``None``: one per core, at most 8)."""
    shown = "one per core, at most 8" if workers is None else str(workers)
    parser.add_argument("--workers", type=int, default=workers, help=f"processes (default: {shown})")
    parser.add_argument("--backend", choices=tuple(BACKENDS), default="process", help="where the work runs (default: process)")
    parser.add_argument(
        "--address", default=None, help="Ray cluster to join (--backend ray; default: RAY_ADDRESS, else a local one)"
    )


def backend_from_args(args: argparse.Namespace, items: int = 1 << 30) -> Backend:
    return make_backend(args.backend, args.workers, items, args.address)


def map_chunks(
    fn: Callable[[list[T]], list[Any]],
    items: Sequence[T],
    workers: int | None = None,
    chunk: int = 5,
    desc: str = "",
    unit: str = "drop",
    progress: bool = True,
    backend: Backend | None = None,
) -> list[Any]:
    """:meth:`Backend.map` on ``backend`` (default: ``workers`` local processes)."""
    backend = backend or ProcessBackend(workers, len(items))
    return backend.map(fn, items, chunk, desc, unit, progress)
