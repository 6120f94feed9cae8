#!/usr/bin/env python
"""Benchmark of ``hbao-ref batch``: frames per second on Dask vs the threaded single-process loop.

    .venv/bin/python bench/batch.py [--repeats 3] [--out bench/results/batch.json]

Measures, on this machine, with the real sequence ``data/blender_seq/`` (8 frames, 320x240, the
Blender multilayer EXRs with their cameras, default estimator and blur, radius 0.5):

* **fps** of :func:`hbao_ref.batch.run_batch` on ``LocalCluster``\\ s of 1, 2 and 4 single-threaded
  worker processes (started once, before the timing; each run writes into a fresh directory, so no
  frame is skipped), and of the **yardstick**: the same frames one after another in this process,
  each with ``os.cpu_count()`` threads (``hbao-ref ao``'s default), through the same per-frame
  function. Runs are **paired**: every repeat times the yardstick and then each cluster, in a
  rotating order, and each cluster's ratio to the yardstick of its own repeat is kept; medians are
  reported. The machine may be shared, so only the ratios of a repeat compare like with like.
* **scheduler overhead per frame** at small frames: 40 frames of 32x24 on the 1-worker cluster;
  overhead = (wall time - sum of the frames' own time on the worker) / frames. It holds the
  client's input hashing, the task round trip and the manifest append.
* **data sent per frame**: the pickled size of a task (function reference + its arguments) and of
  its result, which is all that goes through the scheduler and the network; and the bytes a frame
  reads and writes on the (shared) file system: its inputs and outputs.
* the client's SHA-256 rate over the inputs (it hashes every input once per run, for the manifest).

Machine, load and versions are recorded with the numbers (bench/common.py ``provenance``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


from hbao_ref import BlurParams, HBAOParams  # noqa: E402
from hbao_ref._batch_frames import frame_task  # noqa: E402
from hbao_ref.batch import client_for, frame_path, run_batch  # noqa: E402
from hbao_ref.jobs import AOJob  # noqa: E402
from hbao_ref.io import write_exr  # noqa: E402

SEQ = common.DATA / "blender_seq"
DEPTH, CAMERA = str(SEQ / "render.####.exr"), str(SEQ / "camera.####.json")
FRAMES = list(range(1, 9))
PARAMS = HBAOParams(radius=0.5)
BLUR = BlurParams(radius_px=7)  # the seed's 15x15, as measured in docs/batch.md (BlurParams() is 3x3)
WORKERS = (1, 2, 4)


def frame_job(f, depth, camera, out: Path, fovy=None) -> AOJob:
    """The job of frame ``f``, as batch sends it to a worker."""
    return AOJob(depth=frame_path(depth, f), camera=None if camera is None else frame_path(camera, f), fovy=fovy,
                 params=PARAMS, blur=BLUR, output=str(out / f"ao.{f:04d}.exr"), png=str(out / f"ao.{f:04d}.png"))


def yardstick(out: Path, frames, depth, camera, fovy=None) -> float:
    """The frames one after another in this process, each with os.cpu_count() threads. Returns seconds."""
    threads = os.cpu_count() or 1
    t0 = time.perf_counter()
    for f in frames:
        r = frame_task(f, frame_job(f, depth, camera, out, fovy).to_json(), threads)
        assert r["error"] is None, r["error"]
    return time.perf_counter() - t0


def cluster_run(client, out: Path, frames, depth, camera, fovy=None):
    rep = run_batch(depth, str(out / "ao.####.exr"), png=str(out / "ao.####.png"), frames=frames, camera=camera,
                    fovy=fovy, params=PARAMS, blur=BLUR, client=client)
    assert rep.written == list(frames), rep.summary()
    return rep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(common.RESULTS / "batch.json"))
    a = ap.parse_args(argv)
    digest = common.import_everything()
    import dask
    import distributed

    load_before = common.load1()
    tmp = Path(tempfile.mkdtemp(prefix="hbao-bench-batch-"))
    res = {"what": "bench/batch.py", "sequence": "data/blender_seq, 8 frames, 320x240",
           "params": PARAMS.to_dict(), "blur": BLUR.to_dict(), "repeats": a.repeats,
           "dask": dask.__version__, "distributed": distributed.__version__}
    run = 0

    def fresh():
        nonlocal run
        run += 1
        d = tmp / f"run{run}"
        d.mkdir()
        return d

    with client_for(workers=1) as c1, client_for(workers=2) as c2, client_for(workers=4) as c4:
        clients = {1: c1, 2: c2, 4: c4}
        # warm-up: every worker imports hbao_ref and reads once
        yardstick(fresh(), FRAMES[:1], DEPTH, CAMERA)
        for n, c in clients.items():
            cluster_run(c, fresh(), FRAMES[: n], DEPTH, CAMERA)
        paired = []
        for rep in range(a.repeats):
            row = {"load1_before": common.load1()}
            order = list(WORKERS[rep % 3:] + WORKERS[: rep % 3])
            row["yardstick_s"] = yardstick(fresh(), FRAMES, DEPTH, CAMERA)
            for n in order:
                r = cluster_run(clients[n], fresh(), FRAMES, DEPTH, CAMERA)
                row[f"workers{n}_s"] = r.seconds
                row[f"workers{n}_frame_s_median"] = statistics.median(x.seconds for x in r.frames)
            row["order"] = ["yardstick"] + [f"workers{n}" for n in order]
            paired.append(row)
            print(json.dumps(row), flush=True)
        n_fr = len(FRAMES)
        res["paired_runs"] = paired
        res["fps"] = {"yardstick_threads": os.cpu_count(),
                      "yardstick": statistics.median(n_fr / r["yardstick_s"] for r in paired)}
        for n in WORKERS:
            res["fps"][f"workers{n}"] = statistics.median(n_fr / r[f"workers{n}_s"] for r in paired)
            res["fps"][f"workers{n}_over_yardstick"] = statistics.median(r["yardstick_s"] / r[f"workers{n}_s"]
                                                                         for r in paired)

        # scheduler overhead at small frames: 40 frames of 32x24 crops on the 1-worker cluster
        from hbao_ref.scenes import load_scene

        small = tmp / "small"
        small.mkdir()
        depth, cam, _ = load_scene("blender")
        nsmall = 40
        for f in range(nsmall):
            r0, c0 = 80 + (f % 8) * 4, 100 + (f // 8) * 8
            write_exr(small / f"d.{f:04d}.exr", {"Z": depth[r0:r0 + 24, c0:c0 + 32]})
        over = []
        for rep in range(a.repeats):
            r = run_batch(str(small / "d.####.exr"), str(fresh() / "ao.####.exr"), fovy=55.0, params=PARAMS,
                          blur=BLUR, client=c1)
            assert len(r.written) == nsmall
            work = sum(x.seconds for x in r.frames)
            over.append({"wall_s": r.seconds, "worker_s": work, "overhead_per_frame_s": (r.seconds - work) / nsmall})
            loop = yardstick(fresh(), range(nsmall), str(small / "d.####.exr"), None, fovy=55.0)
            over[-1]["in_process_per_frame_s"] = loop / nsmall
            print(json.dumps(over[-1]), flush=True)
        res["small_frames"] = {"frames": nsmall, "size": "32x24", "workers": 1, "runs": over,
                               "overhead_per_frame_s_median": statistics.median(o["overhead_per_frame_s"] for o in over),
                               "in_process_per_frame_s_median": statistics.median(o["in_process_per_frame_s"]
                                                                                   for o in over)}

    # data per frame: what goes through the scheduler (pickled task and result) and the file system
    out = fresh()
    job1 = frame_job(1, DEPTH, CAMERA, out)
    exr, png = job1.output, job1.png
    job = job1.to_json()
    task = pickle.dumps((frame_task, 1, job, 1), protocol=pickle.HIGHEST_PROTOCOL)
    result = pickle.dumps(frame_task(1, job, 1), protocol=pickle.HIGHEST_PROTOCOL)
    ins = [os.path.getsize(frame_path(p, f)) for f in FRAMES for p in (DEPTH, CAMERA)]
    t0 = time.perf_counter()
    nbytes = 0
    for f in FRAMES:
        with open(frame_path(DEPTH, f), "rb") as fh:
            b = fh.read()
        hashlib.sha256(b).hexdigest()
        nbytes += len(b)
    sha = nbytes / (time.perf_counter() - t0)
    res["data_per_frame"] = {
        "task_pickle_bytes": len(task), "result_pickle_bytes": len(result),
        "input_bytes_mean": sum(ins) / len(FRAMES),
        "output_bytes_frame1": os.path.getsize(exr) + os.path.getsize(png),
        "client_sha256_MB_per_s": sha / 1e6,
    }
    res["load1_before"], res["load1_after"] = load_before, common.load1()
    res["provenance"] = common.provenance(digest)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2, default=str) + "\n")
    print(json.dumps({k: res[k] for k in ("fps", "small_frames", "data_per_frame")}, indent=2, default=str))
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
