"""twinbody_gym.parallel: results in the order of the items, whatever the number of processes."""

from __future__ import annotations

import functools
import os

import pytest

from twinbody_gym.parallel import BackendError, ProcessBackend, default_workers, map_chunks


def _scaled(factor: int, items: list[int]) -> list[int]:
    if any(i < 0 for i in items):
        raise ValueError(f"negative item in {items}")
    return [factor * i for i in items]


def test_map_chunks_keeps_the_order_in_one_and_two_processes() -> None:
    items = list(range(13))
    work = functools.partial(_scaled, 3)
    expected = [3 * i for i in items]
    assert map_chunks(work, items, workers=1, chunk=4, progress=False) == expected
    assert map_chunks(work, items, workers=2, chunk=4, progress=False) == expected


def test_map_chunks_raises_the_workers_error() -> None:
    with pytest.raises(ValueError, match="negative item"):
        map_chunks(functools.partial(_scaled, 1), [1, 2, -1], workers=2, chunk=1, progress=False)


def test_default_workers_never_exceeds_the_items() -> None:
    assert default_workers(1) == 1
    assert 1 <= default_workers(100) <= 8


def _dies_on(bad: int, items: list[int]) -> list[int]:
    if bad in items:
        os._exit(1)  # as a worker killed by the system would
    return items


def test_a_dead_worker_is_a_clear_error_after_what_came_back() -> None:
    got = []
    with pytest.raises(BackendError, match="a worker process died"):
        for part, _ in ProcessBackend(2).iter_chunks(functools.partial(_dies_on, 6), list(range(10)), chunk=2):
            got += part
    assert got == list(range(len(got))) and len(got) <= 6  # in order, and nothing from the dead chunk on
