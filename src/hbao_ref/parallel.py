"""Threads or worker processes over independent work items (tiles of pixels, blocks of rows).

NumPy releases the GIL inside its array kernels, so threads overlap the
kernels; but the Python between the many short calls of the march holds the
GIL and serialises them (two threads gave only 1.06-1.34x over one on this
project's 2-core machine). :func:`run_processes` runs the items in forked
worker processes instead: they inherit the inputs (copy on write, nothing is
copied or pickled) and write into an output in shared memory
(:func:`shared_ones`). Measured in docs/performance.md ("Cores").
Items write disjoint parts of the output and do not depend on each other, so
the result is the same, bit for bit, for any number of workers, threads or
processes.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import threading

import numpy as np

__all__ = ["resolve_workers", "run_parallel", "run_processes", "use_processes", "shared_ones", "MAX_WORKERS",
           "PROCESSES", "MIN_PROCESS_PIXELS"]

#: Where :func:`use_processes` sends the estimator's tiles: ``"auto"`` (processes where they can be
#: forked safely and the work is large enough, else threads), ``"threads"`` or ``"processes"``
#: (always, where fork exists; tests and benchmarks set it).
PROCESSES = "auto"
#: ``"auto"``: pixels below which threads are used (forking two workers costs a few milliseconds).
MIN_PROCESS_PIXELS = 1 << 17

#: Upper bound of ``workers``: more threads than this only add scheduling (the tile plan rounds the
#: tile count up to a multiple of the workers, so 1e20 workers would ask for 1e20 tiles).
MAX_WORKERS = 1024


def resolve_workers(workers) -> int:
    """``None`` -> the number of CPUs (at most 8); otherwise an integer in ``[1, MAX_WORKERS]``, checked."""
    if workers is None:
        return max(1, min(os.cpu_count() or 1, 8))
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers must be an integer in [1, {MAX_WORKERS}] or None, got {workers!r}")
    return int(workers)


def run_parallel(fn, items, workers: int, *, on_done=None) -> None:
    """Call ``fn(item)`` for every item, in ``workers`` threads; ``on_done()`` after each (progress)."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        for it in items:
            fn(it)
            if on_done is not None:
                on_done()
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        for f in [pool.submit(fn, it) for it in items]:
            f.result()
            if on_done is not None:
                on_done()


def _can_fork() -> bool:
    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def use_processes(workers: int, pixels: int) -> bool:
    """Whether :data:`PROCESSES` sends ``pixels`` pixels of tiles to ``workers`` worker processes.

    ``"auto"``: only with at least 2 workers, at least :data:`MIN_PROCESS_PIXELS` pixels, where
    ``fork`` exists, outside a daemonic process (a Dask or multiprocessing worker may not have
    children), and while this process runs a single thread (forking a process whose other threads
    may hold locks can deadlock the child). Otherwise threads.
    """
    if workers <= 1 or PROCESSES == "threads" or not _can_fork():
        return False
    if PROCESSES == "processes":
        return True
    return pixels >= MIN_PROCESS_PIXELS and threading.active_count() == 1


def shared_ones(n: int, dtype) -> np.ndarray:
    """A ``(n,)`` array of ones in anonymous shared memory: forked workers' writes to it are seen here."""
    dt = np.dtype(dtype)
    buf = mmap.mmap(-1, max(1, n * dt.itemsize))
    out = np.frombuffer(buf, dtype=dt, count=n)
    out[...] = 1
    return out


_JOB = None  # (fn, items) of the running run_processes, inherited by its forked workers


def _run_item(i):
    fn, items = _JOB
    fn(items[i])


def run_processes(fn, items, workers: int, *, on_done=None) -> None:
    """Call ``fn(item)`` for every item in ``workers`` forked processes (``on_done()`` after each).

    ``fn`` runs in a child that inherits this process's memory as it was at the call (copy on
    write): its results must go to memory shared with the parent (:func:`shared_ones`). Items are
    handed out one at a time, as workers become free; an exception in a worker is raised here.
    """
    global _JOB
    items = list(items)
    _JOB = (fn, items)
    try:
        with multiprocessing.get_context("fork").Pool(min(workers, len(items))) as pool:
            for _ in pool.imap_unordered(_run_item, range(len(items))):
                if on_done is not None:
                    on_done()
    finally:
        _JOB = None
