"""Threads or worker processes over independent work items (tiles of pixels, blocks of rows).

NumPy releases the GIL inside its array kernels, so threads overlap the
kernels; but the Python between the many short calls of the march holds the
GIL and serialises them (two threads gave only 1.06-1.34x over one on this
project's 2-core machine). :func:`run_processes` runs the items in forked
worker processes instead, and in the caller beside them: they inherit the
inputs (copy on write, nothing is copied or pickled) and write into an output
in shared memory (:func:`shared_ones`). Measured in docs/performance.md ("Cores").
Items write disjoint parts of the output and do not depend on each other, so
the result is the same, bit for bit, for any number of workers, threads or
processes.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import pickle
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


def run_processes(fn, items, workers: int, *, on_done=None) -> None:
    """Call ``fn(item)`` for every item in this process and ``workers - 1`` forked ones (``on_done()`` after each).

    ``fn`` runs either here or in a child that inherits this process's memory as it was at the
    call (copy on write): its results must go to memory shared with the parent
    (:func:`shared_ones`). Items are handed out one at a time, as workers become free, from a
    counter in shared memory; the caller takes items too, which saves one fork and a pool's start
    (docs/performance.md, "Part by part": 1.02-1.12x on the AO against a pool of ``workers``
    children). An exception here or in a worker stops the handing out, and is raised here once
    every worker has finished its item.
    """
    items = list(items)
    n = len(items)
    if n == 0:
        return
    state = np.frombuffer(mmap.mmap(-1, 16), dtype=np.int64, count=2)  # next item, items done
    state[:] = 0
    lock = multiprocessing.get_context("fork").Lock()

    def take() -> int:
        with lock:
            i = int(state[0])
            state[0] = i + 1
        return i

    def work(report=None) -> None:
        while (i := take()) < n:
            fn(items[i])
            with lock:
                state[1] += 1
            if report is not None:
                report()

    reported = 0

    def report():
        nonlocal reported
        if on_done is not None:
            done = int(state[1])
            for _ in range(done - reported):
                on_done()
            reported = done

    children = []
    error = None
    try:  # a failed fork, like an error in the caller's own items, still waits for the workers forked
        for _ in range(min(workers, n) - 1):
            r, w = os.pipe()
            try:
                pid = os.fork()
            except OSError:
                os.close(r)
                os.close(w)
                raise
            if pid == 0:  # the worker: its items, then its exception (pickled) down the pipe, and out
                os.close(r)
                code = 0
                try:
                    work()
                except BaseException as e:  # noqa: BLE001 (everything is reported to the caller)
                    code = 1
                    with lock:
                        state[0] = n  # no more items for anyone
                    try:
                        data = pickle.dumps(e)
                    except Exception:  # noqa: BLE001
                        data = pickle.dumps(RuntimeError(f"in a worker process: {e!r}"))
                    try:
                        with os.fdopen(w, "wb") as f:
                            f.write(data)
                    except OSError:
                        pass
                finally:
                    os._exit(code)
            os.close(w)
            children.append((pid, r))
        work(report)
    except BaseException as e:  # noqa: BLE001 (raised below, after the workers)
        error = e
        with lock:
            state[0] = n  # no more items for anyone
    for pid, r in children:
        with os.fdopen(r, "rb") as f:
            data = f.read()
        _, status = os.waitpid(pid, 0)
        if error is None and (data or status != 0):
            error = pickle.loads(data) if data else RuntimeError(
                f"a worker process (pid {pid}) ended with status {status} before finishing its items")
    if error is not None:
        raise error
    report()
