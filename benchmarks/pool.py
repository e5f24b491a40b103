"""Run a benchmark's independent points on several processes, with results in submission order.

Every point of the benchmarks carries its own seed (a scene spec, an instance drawn beforehand), so
a point's result does not depend on which process runs it or when: ``jobs=1`` (in this process, no
pool) and ``jobs=2`` give the same records; only the measured times differ.

``concurrent.futures.ProcessPoolExecutor`` does the scheduling; this module adds the three things
the benchmarks need around it: one BLAS thread per worker (the points are small and the machine is
shared), ``spawn`` workers (no fork of a parent that may hold GTSAM's or OpenBLAS's threads), and
longest-first submission (the pool hands points out in order, so the big ones must not come last).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

#: thread pools of the numerical libraries a worker may load; one thread each
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_jobs() -> int:
    """Worker processes by default: 2 (the machine and CI have 2 cores), fewer on a 1-core machine."""
    return max(1, min(2, os.cpu_count() or 1))


def _init_worker() -> None:
    for var in _THREAD_VARS:
        os.environ[var] = "1"


def pool_map(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int,
             cost: Callable[[Any], float] | None = None) -> list[Any]:
    """``[fn(x) for x in items]``, on ``jobs`` processes when ``jobs > 1``.

    Args:
        fn: a module-level function (picklable) of one argument.
        items: picklable arguments.
        jobs: worker processes; 1 runs in this process.
        cost: estimated cost of an item; items are submitted most expensive first so that the
            last to finish is a small one. The returned list is in ``items``' order regardless.
    """
    if jobs < 1:
        raise ValueError(f"jobs={jobs} but expected >= 1")
    if jobs == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    order = sorted(range(len(items)), key=lambda i: -cost(items[i])) if cost else list(range(len(items)))
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    # spawned children copy os.environ at start: set the thread counts before the pool exists
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    try:
        pool = ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=get_context("spawn"),
                                   initializer=_init_worker)
        try:
            futures = {i: pool.submit(fn, items[i]) for i in order}
            return [futures[i].result() for i in range(len(items))]
        finally:
            # on a failed point, do not wait for the points not started yet
            pool.shutdown(wait=True, cancel_futures=True)
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value
