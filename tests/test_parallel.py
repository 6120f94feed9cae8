"""Worker processes and threads give the same bits (issue 18, "past the GIL"; hbao_ref.parallel).

The estimator's tiles run in threads or in forked worker processes that write the output in
shared memory. A worker whose writes did not reach the parent would leave ones (or a tile of
ones) behind; a tile run twice or by the wrong worker would not change the bits, so the
reference is the single-worker, single-thread result, and every mode, worker count and tile size
must give it exactly.
"""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest

import hbao_ref
from hbao_ref import HBAOParams, hbao, parallel, render
from scenes import random_scene
from hbao_ref.synthetic import sphere_scene

pytestmark = pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")


@pytest.fixture
def counted(monkeypatch):
    """Counts the calls of parallel.run_processes (so a test knows that processes ran)."""
    calls = []
    real = parallel.run_processes

    def run(fn, items, workers, **kw):
        calls.append(len(list(items)))
        return real(fn, items, workers, **kw)

    monkeypatch.setattr(hbao_ref.tiles, "run_processes", run)
    return calls


@pytest.mark.parametrize("params,dtype", [(HBAOParams(radius=1.5), np.float32), (HBAOParams(radius=1.5), np.float64),
                                          (HBAOParams(radius=1.5, angle_bias_mode="tangent", tangent="direction"),
                                           np.float32),
                                          (HBAOParams.preset("sdk_normal", radius=1.5), np.float32),
                                          (HBAOParams(radius=1.5, offscreen="skip"), np.float32)],
                         ids=["default", "default-f64", "seed", "sdk_normal", "skip"])
def test_processes_threads_and_workers_give_the_same_bits(monkeypatch, counted, params, dtype):
    rng = np.random.default_rng(5)
    depth, cam = random_scene(rng, H=40, W=50)
    monkeypatch.setattr(parallel, "PROCESSES", "threads")
    ref = hbao(depth, cam, params, dtype=dtype, workers=1)
    assert np.mean(ref < 0.99) > 0.2  # occluded: a tile left at 1 would show
    monkeypatch.setattr(hbao_ref.tiles, "TILE", 97)
    for mode in ("threads", "processes"):
        monkeypatch.setattr(parallel, "PROCESSES", mode)
        for w in (1, 2, 3):
            assert hbao(depth, cam, params, dtype=dtype, workers=w).tobytes() == ref.tobytes(), (mode, w)
    assert len(counted) == 2 and min(counted) > 10  # processes ran (workers 2 and 3; 1 worker runs here)


def test_pipeline_in_processes_equals_threads(monkeypatch, counted):
    d, cam, n = sphere_scene(96, 64, sky_fraction=0.3)
    p = HBAOParams(radius=0.5)
    monkeypatch.setattr(hbao_ref.tiles, "TILE", 500)
    out = {}
    for mode in ("threads", "processes"):
        monkeypatch.setattr(parallel, "PROCESSES", mode)
        for res in ("full", "half"):
            out[mode, res] = render(d, cam, p, normals=n, dtype=np.float32, resolution=res, workers=2).tobytes()
    assert out["threads", "full"] == out["processes", "full"] and out["threads", "half"] == out["processes", "half"]
    assert len(counted) == 2


def _boom(item):
    if item == 3:
        raise ValueError(f"tile {item} failed in {os.getpid()}")


def test_a_worker_error_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="tile 3 failed"):
        parallel.run_processes(_boom, range(6), 2)


def test_shared_ones_are_seen_from_a_worker():
    out = parallel.shared_ones(10, np.float32)

    def write(i):
        out[i] = i

    parallel.run_processes(write, range(10), 2)
    assert out.tolist() == list(range(10))


def test_auto_uses_processes_only_where_safe_and_worth_it(monkeypatch):
    monkeypatch.setattr(parallel, "PROCESSES", "auto")
    assert not parallel.use_processes(1, 10**7)  # one worker: no pool
    assert not parallel.use_processes(2, parallel.MIN_PROCESS_PIXELS - 1)  # too small to pay for the fork
    import threading

    ev = threading.Event()
    t = threading.Thread(target=ev.wait)
    t.start()
    try:
        assert not parallel.use_processes(2, 10**7)  # another thread runs: fork could deadlock the child
    finally:
        ev.set()
        t.join()
    if threading.active_count() == 1:
        assert parallel.use_processes(2, 10**7)
    monkeypatch.setattr(parallel, "PROCESSES", "threads")
    assert not parallel.use_processes(2, 10**7)


def _record_pid(out):
    def fn(i):
        import time

        time.sleep(0.01)
        out[i] = os.getpid()
    return fn


def test_the_caller_takes_items_beside_its_workers():
    out = parallel.shared_ones(24, np.float64)
    done = []
    parallel.run_processes(_record_pid(out), range(24), 3, on_done=lambda: done.append(1))
    pids = set(out.astype(int).tolist())
    assert os.getpid() in pids and len(pids) == 3  # the caller and two forked workers
    assert len(done) == 24  # on_done once per item, whoever ran it


def _caller_fails(parent, seen):
    def fn(i):
        import time

        if os.getpid() == parent:
            time.sleep(0.02)  # the workers take their items meanwhile
            raise KeyError(f"item {i} in the caller")
        seen[i] = os.getpid()
        time.sleep(0.05)
    return fn


def test_an_error_in_the_caller_waits_for_the_workers():
    seen = parallel.shared_ones(8, np.float64)
    with pytest.raises(KeyError, match="in the caller"):
        parallel.run_processes(_caller_fails(os.getpid(), seen), range(8), 3)
    workers = {int(p) for p in seen.tolist() if p != 1}
    assert workers  # the workers took items
    for pid in workers:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)  # each was waited for: it is no longer a child of this process


class _Unpicklable(Exception):
    def __reduce__(self):
        raise TypeError("cannot pickle")


def _worker_only(parent, how):
    def fn(i):
        if os.getpid() != parent:
            if how == "exit":
                os._exit(3)
            raise _Unpicklable("nope")
        import time

        time.sleep(0.01)
    return fn


@pytest.mark.parametrize("how,match", [("exit", "ended with status"), ("unpicklable", "in a worker process")])
def test_a_worker_that_dies_or_cannot_report_is_an_error(how, match):
    with pytest.raises(RuntimeError, match=match):
        parallel.run_processes(_worker_only(os.getpid(), how), range(8), 2)


def test_a_failed_fork_waits_for_the_workers_already_forked(monkeypatch):
    out = parallel.shared_ones(8, np.float64)
    real_fork, forked = os.fork, []

    def fork():
        if forked:
            raise OSError(11, "Resource temporarily unavailable")
        pid = real_fork()
        if pid:
            forked.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", fork)
    with pytest.raises(OSError, match="temporarily unavailable"):
        parallel.run_processes(_record_pid(out), range(8), 3)
    assert len(forked) == 1
    with pytest.raises(ChildProcessError):
        os.waitpid(forked[0], os.WNOHANG)  # the worker that was forked has been waited for
