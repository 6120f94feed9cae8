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
