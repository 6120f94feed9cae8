"""A thread pool over independent work items (tiles of pixels, blocks of rows).

NumPy releases the GIL inside its array kernels, so two threads keep both
cores of the target machine busy (measured in docs/performance.md). Items
write disjoint parts of the output and do not depend on each other, so the
result is the same, bit for bit, for any number of workers.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["resolve_workers", "run_parallel", "MAX_WORKERS"]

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
