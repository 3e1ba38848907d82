"""Threads: how many CPUs this process may use, and work shared between threads.

numpy's ufuncs, ``scipy.fft`` and numpy's random generators release the interpreter while they work,
so the rows of a batch (fields, kriging nodes) computed on threads run on several cores. Each row is
computed by one thread from its own inputs (a field from its own generator), so the numbers do not
depend on how the rows are shared: :func:`row_blocks` only decides who computes which.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["cpus", "share", "row_blocks", "map_on", "on_threads", "run_tasks"]

T = TypeVar("T")

#: this process's share of the machine when it is one of several workers (:func:`share`), or None
_SHARE: int | None = None


def cpus() -> int:
    """The CPUs this process may run on: its affinity on Linux (else the machine's count), at most its
    :func:`share` when it is one of a pool's workers."""
    try:
        n = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        n = max(1, os.cpu_count() or 1)
    return n if _SHARE is None else min(n, _SHARE)


def share(n: int | None) -> None:
    """Let this process use at most ``n`` CPUs from now on (None: all it may run on). A pool of ``w``
    worker processes gives each ``cpus() // w`` in its initializer, so their threads together do not
    outnumber the CPUs."""
    global _SHARE
    _SHARE = None if n is None else max(1, int(n))


def row_blocks(rows: int, least_per_thread: int, threads: int | None = None) -> list[tuple[int, int]]:
    """``rows`` cut into contiguous ``(start, stop)`` blocks, one per thread: as many as have at least
    ``least_per_thread`` rows each (fewer do not repay starting a thread), at most ``threads``
    (default :func:`cpus`), their sizes within one row of each other. Always at least one block."""
    most = cpus() if threads is None else max(1, int(threads))
    n = max(1, min(most, int(rows) // max(1, int(least_per_thread))))
    cut = [round(i * rows / n) for i in range(n + 1)]
    return list(zip(cut[:-1], cut[1:]))


def map_on(work: Callable[[object], T], items, threads: int) -> list[T]:
    """``work(item)`` for each of ``items``, results in their order, on up to ``threads`` threads (1:
    in this thread, in order); an item's exception is raised here."""
    items = list(items)
    threads = max(1, min(int(threads), len(items)))
    if threads < 2:
        return [work(item) for item in items]
    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(work, items))


def on_threads(work: Callable[[int, int], T], blocks: list[tuple[int, int]]) -> list[T]:
    """``work(start, stop)`` for each block, in order; on one thread per block when there are several."""
    return map_on(lambda block: work(*block), blocks, len(blocks))


def run_tasks(tasks: Mapping[str, Callable[[], T]], threads: int) -> dict[str, T]:
    """Each task's result by name; on up to ``threads`` threads (1: in this thread, in order)."""
    return dict(zip(tasks, map_on(lambda task: task(), tasks.values(), threads)))
