"""``hbao-ref batch`` on a real Dask cluster: a ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1.

Truths: each frame is compared, byte for byte, with what the real ``hbao-ref ao`` CLI (a separate process)
writes for that frame with the same options; the converged bands with the single-process ``converged_hbao``.
Frames are 64x48 crops of the bundled Blender scene, so the whole module runs in seconds of CPU.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="needs the 'distributed' extra: pip install 'hbao-ref[distributed]'")

from hbao_ref import Camera, HBAOParams, converged_hbao  # noqa: E402
from hbao_ref.batch import (MANIFEST_NAME, converged_bands, discover_frames,  # noqa: E402
                            frame_path, parse_frames, run_batch)
from hbao_ref.io import save_camera, write_exr  # noqa: E402
from hbao_ref.params import NDOTV_FIELDS  # noqa: E402
from hbao_ref.scenes import load_scene  # noqa: E402

FRAMES = [1, 2, 3, 4]
H, W = 48, 64
BIN = Path(sys.executable).parent
#: Non-default estimator and blur options, so that passing them through is tested too.
OPTS = ["--radius", "0.4", "--directions", "5", "--steps", "4", "--bias", "10", "--blur-radius", "3"]


# ----------------------------------------------------------------------------- data

@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """Five 64x48 frames: depth and eye-space normals (separate EXRs) and a camera file each (a moving crop)."""
    d = tmp_path_factory.mktemp("seq")
    depth, cam, normals = load_scene("blender")
    for f in FRAMES:
        r0, c0 = 70 + 6 * f, 90 + 14 * f
        write_exr(d / f"depth.{f:04d}.exr", {"Z": depth[r0:r0 + H, c0:c0 + W]})
        n = normals[r0:r0 + H, c0:c0 + W]
        write_exr(d / f"normals.{f:04d}.exr", {"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]})
        # the crop's own intrinsics: the principal point moves with the crop
        c = Camera(width=W, height=H, fx=cam.fx, fy=cam.fy, cx=cam.cx - c0, cy=cam.cy - r0)
        save_camera(d / f"camera.{f:04d}.json", c)
    return d


def inputs(seq):
    return ["--depth", str(seq / "depth.####.exr"), "--normals", str(seq / "normals.%04d.exr"),
            "--camera", str(seq / "camera.####.json")]


def run_cli(*args, timeout=240):
    return subprocess.run([str(BIN / "hbao-ref"), *map(str, args)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def reference(seq, tmp_path_factory):
    """{(opts, frame): (exr bytes, png bytes)} from the real `hbao-ref ao`, computed on demand and kept."""
    d = tmp_path_factory.mktemp("ref")
    cache = {}

    def get(frame, opts=tuple(OPTS)):
        k = (tuple(opts), frame)
        if k not in cache:
            exr, png = d / f"{len(cache)}.exr", d / f"{len(cache)}.png"
            r = run_cli("ao", "--depth", seq / f"depth.{frame:04d}.exr", "--normals", seq / f"normals.{frame:04d}.exr",
                        "--camera", seq / f"camera.{frame:04d}.json", *opts, "-o", exr, "--png", png, "--quiet")
            assert r.returncode == 0, r.stderr
            cache[k] = (exr.read_bytes(), png.read_bytes())
        return cache[k]

    return get


def assert_frames_equal(out, reference, frames=FRAMES, opts=tuple(OPTS)):
    for f in frames:
        exr, png = reference(f, opts)
        assert (out / f"ao.{f:04d}.exr").read_bytes() == exr, f"frame {f}: EXR differs from hbao-ref ao"
        assert (out / f"ao.{f:04d}.png").read_bytes() == png, f"frame {f}: PNG differs from hbao-ref ao"


# ----------------------------------------------------------------------------- a real cluster

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_cluster(nworkers=2):
    """`dask scheduler` and `nworkers` x `dask worker --nworkers 1 --nthreads 1` on 127.0.0.1 (subprocesses).

    Workers run without a nanny, so the process we hold is the worker itself (SIGKILL kills it for good).
    Everything is terminated, then killed, on the way out, even when the test fails.
    """
    procs = []
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__LOGGING__DISTRIBUTED="error")
    try:
        procs.append(subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env))
        workers = []
        for _ in range(nworkers):
            p = subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nworkers", "1", "--nthreads", "1",
                                  "--host", "127.0.0.1", "--no-nanny", "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
            procs.append(p)
            workers.append(p)
        with distributed.Client(addr, timeout="60s") as c:
            c.wait_for_workers(nworkers, timeout=120)
        yield addr, workers
    finally:
        for p in procs[::-1]:  # workers first, then the scheduler
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def cluster_procs():
    with dask_cluster(2) as (addr, workers):
        yield addr, workers


@pytest.fixture(scope="module")
def cluster(cluster_procs):
    return cluster_procs[0]


# ----------------------------------------------------------------------------- patterns

def test_frame_patterns(tmp_path):
    assert frame_path("a.####.exr", 7) == "a.0007.exr"
    assert frame_path("a.#.exr", 123) == "a.123.exr"  # a longer number is written whole
    assert frame_path("d_%03d/a.%03d.exr", 5) == "d_005/a.005.exr"
    assert frame_path("a.%d.exr", 42) == "a.42.exr"
    assert frame_path("100%%.#.exr", 1) == "100%.1.exr"
    assert parse_frames("3-5") == [3, 4, 5] and parse_frames("9") == [9]
    for bad in ("5-3", "a-b", "-1", ""):
        with pytest.raises(ValueError, match="--frames"):
            parse_frames(bad)
    for name in ("a.0001.exr", "a.0002.exr", "a.0010.exr", "a.12.exr", "a.00003.exr", "b.0004.exr"):
        (tmp_path / name).write_bytes(b"x")
    # '####' names 4-digit frames (and longer numbers written whole), never '12' or '00003'
    assert discover_frames(str(tmp_path / "a.####.exr")) == [1, 2, 10]
    assert discover_frames(str(tmp_path / "a.%04d.exr") + ":Z") == [1, 2, 10]
    assert discover_frames(str(tmp_path / "a.%d.exr")) == [12]


# ----------------------------------------------------------------------------- the cluster runs

def test_cluster_frames_equal_single_frame_ao(seq, tmp_path, cluster, reference):
    out = tmp_path / "out"
    out.mkdir()
    r = run_cli("batch", *inputs(seq), *OPTS, "-o", out / "ao.####.exr", "--png", out / "ao.####.png",
                "--scheduler", cluster)
    assert r.returncode == 0, r.stderr
    assert_frames_equal(out, reference)
    assert "4 frames: 4 written, 0 skipped" in r.stdout
    for f in FRAMES:  # the per-frame report names each frame and the worker that wrote it
        assert f"frame {f:>6}  written " in r.stdout
    assert r.stdout.count("on tcp://127.0.0.1:") == 4
    # the manifest: one line per frame with the key and the outputs' hashes
    header, *lines = [json.loads(x) for x in (out / MANIFEST_NAME).read_text().splitlines()]
    assert header == {"hbao-ref": "batch manifest", "version": 1}
    assert sorted(e["frame"] for e in lines) == FRAMES
    assert all(set(e["outputs"]) == {f"ao.{e['frame']:04d}.exr", f"ao.{e['frame']:04d}.png"} for e in lines)


def _stat(out):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(out.iterdir()) if p.suffix in (".exr", ".png")}


def test_resume_skips_untouched_and_recomputes_changes(seq, tmp_path, cluster, reference):
    src = tmp_path / "in"
    src.mkdir()
    for p in seq.iterdir():  # a private copy: this test changes one input
        (src / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "out"
    out.mkdir()
    args = ["batch", *inputs(src), "-o", out / "ao.####.exr", "--png", out / "ao.####.png", "--scheduler", cluster]
    r = run_cli(*args, *OPTS)
    assert r.returncode == 0, r.stderr
    before = _stat(out)
    time.sleep(0.05)  # a rewrite would now change mtime_ns even on a coarse clock
    r = run_cli(*args, *OPTS)
    assert r.returncode == 0, r.stderr
    assert "0 written, 4 skipped" in r.stdout
    assert _stat(out) == before  # untouched: same bytes, same mtime_ns

    # a torn last line (a run killed mid-append), a tampered output (frame 4) and a changed input (frame 2):
    # exactly those two frames are recomputed, the others are not touched
    with open(out / MANIFEST_NAME, "a") as f:
        f.write('{"frame": 3, "exr": "ao.00')
    (out / "ao.0004.png").write_bytes(b"not the png")
    (src / "depth.0002.exr").write_bytes((seq / "depth.0003.exr").read_bytes())
    r = run_cli(*args, *OPTS)
    assert r.returncode == 0, r.stderr
    assert "2 written, 2 skipped" in r.stdout
    assert "frame      2  written" in r.stdout and "frame      4  written" in r.stdout
    after = _stat(out)
    for name in after:
        if "0001" in name or "0003" in name:
            assert after[name] == before[name], name
    assert after["ao.0002.exr"][1] != before["ao.0002.exr"][1]
    assert_frames_equal(out, reference, frames=[1, 3, 4])

    # changed parameters (frame 2's input restored): every frame is recomputed, equal to hbao-ref ao with them
    (src / "depth.0002.exr").write_bytes((seq / "depth.0002.exr").read_bytes())
    opts2 = [*OPTS[:-2], "--blur-radius", "1"]
    r = run_cli(*args, *opts2)
    assert r.returncode == 0, r.stderr
    assert "4 written, 0 skipped" in r.stdout
    assert_frames_equal(out, reference, opts=tuple(opts2))


def test_corrupt_frame_is_reported_and_the_others_complete(seq, tmp_path, cluster, reference):
    src = tmp_path / "in"
    src.mkdir()
    for p in seq.iterdir():
        (src / p.name).write_bytes(p.read_bytes())
    good = (src / "depth.0003.exr").read_bytes()
    (src / "depth.0003.exr").write_bytes(good[: len(good) // 2])  # truncated
    out = tmp_path / "out"
    out.mkdir()
    r = run_cli("batch", *inputs(src), *OPTS, "-o", out / "ao.####.exr", "--png", out / "ao.####.png",
                "--scheduler", cluster, "--quiet")
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    # one line for the frame, naming the file; one summary line naming the failed frames; nothing else
    assert len(err) == 2, r.stderr
    assert err[0].startswith("hbao-ref batch: frame 3: ") and "depth.0003.exr" in err[0]
    assert err[1].endswith("failed frames: 3") and "3 written" in err[1]
    assert not (out / "ao.0003.exr").exists() and not (out / "ao.0003.png").exists()
    assert_frames_equal(out, reference, frames=[1, 2, 4])
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []  # no temporaries left
    # fixed input: the re-run computes frame 3 only
    (src / "depth.0003.exr").write_bytes(good)
    r = run_cli("batch", *inputs(src), *OPTS, "-o", out / "ao.####.exr", "--png", out / "ao.####.png",
                "--scheduler", cluster)
    assert r.returncode == 0 and "1 written, 3 skipped" in r.stdout, r.stdout + r.stderr
    assert_frames_equal(out, reference)


def test_default_local_cluster(seq, tmp_path, reference):
    """No --scheduler: a LocalCluster of worker processes is started and shut down; same bytes."""
    out = tmp_path / "out"
    out.mkdir()
    r = run_cli("batch", *inputs(seq), *OPTS, "-o", out / "ao.####.exr", "--png", out / "ao.####.png",
                "--workers", "2", "--frames", "2-4")
    assert r.returncode == 0, r.stderr
    assert "3 frames: 3 written" in r.stdout
    assert_frames_equal(out, reference, frames=[2, 3, 4])
    assert not (out / "ao.0001.exr").exists()


def test_output_directories_are_made(seq, tmp_path, cluster, reference, capsys):
    """`-o new/dir/ao.####.exr` without a mkdir: batch makes the directories of its output patterns (a
    frame token in a directory too) and of its manifest, as a renderer's output node does."""
    from hbao_ref.cli import main

    def run(*args):
        capsys.readouterr()
        rc = main(["batch", *inputs(seq), *OPTS, *map(str, args), "--scheduler", cluster])
        o = capsys.readouterr()
        assert rc == 0, o.err
        return o.out

    exr, png = tmp_path / "new" / "dir" / "ao.####.exr", tmp_path / "previews" / "%04d" / "ao.png"
    args = ["-o", exr, "--png", png, "--manifest", tmp_path / "m" / "manifest.jsonl"]
    assert "4 frames: 4 written" in run(*args)
    for f in FRAMES:
        assert (Path(frame_path(str(exr), f)).read_bytes(), Path(frame_path(str(png), f)).read_bytes()) == reference(f)
    assert (tmp_path / "m" / "manifest.jsonl").is_file()
    assert "0 written, 4 skipped" in run(*args)
    # the default manifest goes into the EXR pattern's directory, made if missing
    run("-o", tmp_path / "other" / "ao.####.exr", "--frames", "1")
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == ["ao.0001.exr", MANIFEST_NAME]


def test_python_api_with_and_without_client(seq, tmp_path, cluster, reference):
    kw = dict(normals=str(seq / "normals.%04d.exr"), camera=str(seq / "camera.####.json"),
              params=HBAOParams(radius=0.4, directions=5, steps=4, angle_bias_deg=10),
              blur=__import__("hbao_ref").BlurParams(radius_px=3))
    out = tmp_path / "a"
    out.mkdir()
    with distributed.Client(cluster) as c:
        rep = run_batch(str(seq / "depth.####.exr"), str(out / "ao.####.exr"), png=str(out / "ao.####.png"),
                        client=c, **kw)
        assert c.status == "running"  # the caller's client is left open
    assert rep.ok and rep.written == FRAMES and [r.status for r in rep.frames] == ["written"] * 4
    assert_frames_equal(out, reference)
    rep2 = run_batch(str(seq / "depth.####.exr"), str(out / "ao.####.exr"), png=str(out / "ao.####.png"),
                     frames="1-2", **kw)  # nothing to compute: no cluster is even started
    assert rep2.skipped == [1, 2] and rep2.written == []
    out2 = tmp_path / "b"
    out2.mkdir()
    rep3 = run_batch(str(seq / "depth.####.exr"), str(out2 / "ao.####.exr"), png=str(out2 / "ao.####.png"),
                     frames=[4], workers=1, **kw)  # its own LocalCluster
    assert rep3.written == [4]
    assert_frames_equal(out2, reference, frames=[4])


# ----------------------------------------------------------------------------- bad input and atomicity

def test_bad_batch_input_exits_2_with_one_line(seq, tmp_path, capsys):
    """Refused before any cluster is contacted (the scheduler address is a closed port): exit 2, one line."""
    from hbao_ref.cli import main

    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "afile").write_bytes(b"x")
    nowhere = f"tcp://127.0.0.1:{free_port()}"
    cases = [
        (["-o", out / "ao.exr"], "--output"),  # four frames, one name
        (["-o", seq / "depth.####.exr"], "inputs"),  # would overwrite the inputs
        (["-o", out / "ao.####.exr", "--png", out / "ao.####.exr"], "written twice"),
        (["-o", tmp_path / "afile" / "d" / "ao.####.exr"], "not a directory"),  # cannot be made
        (["-o", out / "ao.####.exr", "--manifest", tmp_path / "afile" / "m.jsonl"], "not a directory"),
        (["-o", out / "ao.####.exr", "--frames", "4-2"], "--frames"),
        (["-o", out / "ao.####.exr", "--radius", "-1"], "radius"),
        (["-o", out / "ao.####.exr", "--workers", "2"], "--workers"),
    ]
    for extra, what in cases:
        rc = main(["batch", *map(str, inputs(seq)), "--scheduler", nowhere, *map(str, extra)])
        err = capsys.readouterr().err
        assert rc == 2, (extra, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and what in lines[0], (extra, err)
    assert list(out.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["afile", "out"]
    rc = main(["batch", "--depth", str(tmp_path / "none.####.exr"), "--fovy", "40", "-o", str(out / "ao.####.exr")])
    assert rc == 2 and "no files match" in capsys.readouterr().err
    # a scheduler that is not there: one line naming it, nothing written
    r = subprocess.run([str(BIN / "hbao-ref"), "batch", *map(str, inputs(seq)), "-o", str(out / "ao.####.exr"),
                        "--scheduler", nowhere], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s"))
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert f"--scheduler {nowhere}: cannot connect" in r.stderr
    assert list(out.iterdir()) == []


def test_without_distributed_exits_2_with_the_install_command(seq, tmp_path):
    code = ("import sys; sys.modules['distributed'] = None\n"  # makes `import distributed` raise ImportError
            "from hbao_ref.cli import main\n"
            f"sys.exit(main(['batch', '--depth', {str(seq / 'depth.####.exr')!r}, '--fovy', '40', "
            f"'-o', {str(tmp_path / 'ao.####.exr')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "hbao-ref batch: error: hbao-ref batch needs Dask's distributed: pip install 'hbao-ref[distributed]'"]
    assert list(tmp_path.iterdir()) == []


def test_frame_outputs_all_or_nothing(seq, reference, tmp_path):
    """A frame is written by `hbao-ref ao` in one output transaction: a PNG that cannot be written leaves
    the old EXR; success replaces both, with the bytes `hbao-ref ao` writes, and leaves no temporary."""
    from hbao_ref.cli import main

    exr, png = tmp_path / "ao.exr", tmp_path / "ao.png"
    exr.write_bytes(b"old exr")
    png.mkdir()  # not a regular file: refused
    args = ["ao", "--depth", str(seq / "depth.0001.exr"), "--normals", str(seq / "normals.0001.exr"),
            "--camera", str(seq / "camera.0001.json"), *OPTS, "--quiet"]
    codes = [main([*args, "-o", str(exr), "--png", str(png)])]
    assert codes == [2] and exr.read_bytes() == b"old exr" and png.is_dir()
    png.rmdir()
    png.write_bytes(b"old png")
    codes.append(main([*args, "-o", str(exr), "--png", str(png)]))
    assert codes[-1] == 0
    assert (exr.read_bytes(), png.read_bytes()) == reference(1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ao.exr", "ao.png"]  # no temporaries


# ----------------------------------------------------------------------------- big single images

def test_converged_bands_equal_single_process(cluster):
    depth, cam, normals = load_scene("blender")
    d = depth[60:60 + 40, 100:100 + 56]
    c = Camera(width=56, height=40, fx=cam.fx, fy=cam.fy, cx=cam.cx - 100, cy=cam.cy - 60)
    n = normals[60:60 + 40, 100:100 + 56]
    p = HBAOParams(radius=0.3, angle_bias_deg=10)
    single = converged_hbao(d, c, p, directions=12, normals=n, workers=1)
    with distributed.Client(cluster) as client:
        bands = converged_bands(d, c, p, directions=12, normals=n, bands=7, client=client)
        assert np.array_equal(bands, single)
        no_normals = converged_bands(d, c, p, directions=12, bands=3, client=client)
    assert np.array_equal(no_normals, converged_hbao(d, c, p, directions=12, workers=1))
    assert bands.shape == (40, 56) and bands.dtype == np.float64
    assert not np.array_equal(bands, no_normals)  # the normals were used


# ----------------------------------------------------------------------------- a killed worker (last)

def test_killed_worker_is_retried(seq, tmp_path, cluster_procs, reference):
    """SIGKILL one of two workers while it runs a frame: the scheduler re-runs its tasks on the other.

    Last in the module: it leaves the module's cluster with one worker (enough for any test).
    """
    slow = ["--radius", "0.4", "--directions", "16", "--steps", "16", "--bias", "10", "--blur-radius", "3"]
    out = tmp_path / "out"
    out.mkdir()
    addr, workers = cluster_procs
    with distributed.Client(addr) as c:
        pids = c.run(os.getpid)  # worker address -> pid
    by_pid = {p.pid: p for p in workers}
    assert set(pids.values()) == set(by_pid)
    proc = subprocess.Popen([str(BIN / "hbao-ref"), "batch", *inputs(seq), *slow, "-o", str(out / "ao.####.exr"),
                             "--png", str(out / "ao.####.png"), "--scheduler", addr],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    try:
        with distributed.Client(addr) as c:
            deadline = time.monotonic() + 120
            while killed is None and time.monotonic() < deadline and proc.poll() is None:
                busy = {w: ks for w, ks in c.processing().items() if ks}
                # as soon as both workers hold a frame, kill one of them (its frames are in flight)
                if len(busy) == 2:
                    victim = sorted(busy)[0]
                    os.kill(pids[victim], signal.SIGKILL)
                    killed = (victim, busy[victim])
                time.sleep(0.02)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert killed is not None, "the run ended before a worker could be killed mid-frame"
    assert proc.returncode == 0, stderr
    assert "4 written, 0 skipped (unchanged), 0 failed" in stdout
    # every frame is complete and equals hbao-ref ao, the killed worker's frame included
    assert_frames_equal(out, reference, opts=tuple(slow))
    victim, held = killed
    survivor = next(w for w in pids if w != victim)
    held_frames = {int(str(k).split("-")[2]) for k in held}  # keys are hbao-frame-<frame>-<hash>
    assert held_frames
    assert by_pid[pids[victim]].poll() is not None  # it is dead
    # the frames it held were re-run by the scheduler on the other worker (at least one: a frame that
    # finished in the few milliseconds between the look and the kill may have been kept)
    lines = {f: next(x for x in stdout.splitlines() if x.startswith(f"  frame {f:>6}")) for f in held_frames}
    assert all(" written " in x for x in lines.values())
    assert any(x.endswith(f"on {survivor}") for x in lines.values()), lines


def test_local_cluster_workers_start_without_malloc_trim(monkeypatch):
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which doubled a frame's time
    # (docs/performance.md); it also leaves the variable in the parent's os.environ, where a later
    # cluster inherits it. client_for's workers must not have it, even when the parent does.
    from hbao_ref.batch import client_for

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    with client_for(workers=1) as client:
        seen = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert list(seen.values()) == [None]
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == "65536"  # the parent's value is put back
    # The check can fail: a plain LocalCluster, started the same way, does give its workers the variable.
    plain = dict(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                 scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})  # a free port: 8787 may be taken
    with distributed.LocalCluster(**plain) as cl, distributed.Client(cl) as c:
        assert list(c.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == ["65536"]


# ----------------------------------------------------------------------------- every field: batch == ao

#: Frames of the field tests: two frames of data/blender_seq (Blender multilayer EXRs, world-space normals
#: found in the file, 11 % sky) taken at every 5th pixel, 48x64, so that sky_depth and background_depth act.
FIELD_FRAMES = [1, 2]
DATA = Path(__file__).resolve().parent.parent / "data"

#: Non-default values that need choosing (the default is None or inf; any other field's value is derived
#: from its type or its choices below). A field of HBAOParams or BlurParams without a value fails.
CHOSEN = {"max_radius_px": 4.0, "sky_depth": 1.5, "background_depth": 1.6, "sigma_spatial": 0.7}
#: Options a field only acts beside: its run and the run it must differ from both get them.
CHOSEN.update(ndotv_bias=0.2, march_radius_scale=0.5, small_scale_ao=1.0)
CONTEXT = {"mip_footprint": ["--depth-mip", "nearest"], "upsample": ["--resolution", "half"],
           "step_count": ["--max-radius-px", "4.5"]}
#: The fields of the N.V estimator act only with it (and large_scale_ao only beside small_scale_ao).
CONTEXT.update({name: ["--estimator", "ndotv"] for name in NDOTV_FIELDS})
CONTEXT["large_scale_ao"] = ["--estimator", "ndotv", "--small-scale-ao", "1"]
#: The blur's sharpness profile acts only where its ramp meets the scene's depths (1.1-2.7 here).
CHOSEN.update(range_profile_scale=4.0, range_profile_near=1.5, range_profile_far=3.0)
CONTEXT.update(range_profile_scale=["--range-profile-far", "3"], range_profile_far=["--range-profile-scale", "4"],
               range_profile_near=["--range-profile-scale", "4", "--range-profile-far", "3"])


@pytest.fixture(scope="module")
def blender_frames(tmp_path_factory):
    """``render.####.exr`` (multilayer: ViewLayer.Depth.Z, ViewLayer.Normal.XYZ) and ``camera.####.json``."""
    from hbao_ref.io import load_camera, read_exr

    d = tmp_path_factory.mktemp("blender_frames")
    for f in FIELD_FRAMES:
        ch = read_exr(DATA / "blender_seq" / f"render.{f:04d}.exr")
        write_exr(d / f"render.{f:04d}.exr", {k: ch[k][2::5, 2::5] for k in ch if ".Depth." in k or ".Normal." in k})
        cf = load_camera(DATA / "blender_seq" / f"camera.{f:04d}.json")
        H, W = (n // 5 for n in cf.camera.shape)
        # pixel k of the strided image is centred on 5 (k + 1/2) of the original: the same field of view
        save_camera(d / f"camera.{f:04d}.json", Camera.perspective(55.0, W, H), camera_to_world=cf.camera_to_world)
    return d


def _actions(command):
    """dest -> argparse action of ``hbao-ref COMMAND``."""
    import argparse

    from hbao_ref.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a for a in sub.choices[command]._actions}


def _field_argv(cls_name, name):
    """The options that set field ``name`` of ``cls_name`` to a non-default value in ``ao`` and ``batch``.

    The flag is the option whose destination is the field's name; the value comes from ``CHOSEN``, else
    from the field's type: the first other choice, the other boolean, default + 1, default x 1.5."""
    import dataclasses
    import math

    from hbao_ref import BlurParams

    cls = {"HBAOParams": HBAOParams, "BlurParams": BlurParams}[cls_name]
    field = next(f for f in dataclasses.fields(cls) if f.name == name)
    argv = None
    for command in ("ao", "batch"):
        a = _actions(command).get(name)
        assert a is not None and a.option_strings, f"{cls_name}.{name}: hbao-ref {command} has no option for it"
        d = field.default
        if name in CHOSEN:
            v = CHOSEN[name]
        elif a.choices:
            v = next(c for c in a.choices if c != d)
        elif isinstance(d, bool):
            v = not d
        elif isinstance(d, int):
            v = d + 1
        elif isinstance(d, float) and math.isfinite(d):
            v = d * 1.5 if d else 1.0
        else:
            pytest.fail(f"{cls_name}.{name}: no non-default value; add one to CHOSEN")
        if a.nargs == 0:  # a flag without a value (store_const)
            assert a.const == v, f"{cls_name}.{name}: {a.option_strings[0]} sets {a.const!r}, not {v!r}"
            mine = [a.option_strings[0]]
        else:
            mine = [a.option_strings[0], f"{v:g}" if isinstance(v, float) else str(v)]
        assert argv in (None, mine), f"{cls_name}.{name}: ao and batch spell it differently: {argv} {mine}"
        argv = mine
    return argv


def _field_cases():
    import dataclasses

    from hbao_ref import BlurParams
    from hbao_ref.params import PRESETS

    return ([("HBAOParams", f.name) for f in dataclasses.fields(HBAOParams)]
            + [("BlurParams", f.name) for f in dataclasses.fields(BlurParams)]
            + [("preset", name) for name in PRESETS])


FIELD_CASES = _field_cases()


def _case_argv(kind, name):
    """``(options of the case, options of the run it must differ from)``."""
    if kind == "preset":
        return ["--preset", name], []
    from hbao_ref.cli import _blur_from_args, _params_from_args, build_parser

    ctx = CONTEXT.get(name, [])
    argv = [*ctx, *_field_argv(kind, name)]
    ns = build_parser().parse_args(["ao", "--depth", "x", "--fovy", "40", "-o", "y", *argv])
    _params_from_args(ns), _blur_from_args(ns)  # values the parameters accept
    return argv, ctx


def _frame_inputs(src, f):
    return ["--depth", str(src / f"render.{f:04d}.exr"), "--camera", str(src / f"camera.{f:04d}.json")]


def _seq_inputs(src):
    return ["--depth", str(src / "render.####.exr"), "--camera", str(src / "camera.####.json"),
            "--frames", f"{FIELD_FRAMES[0]}-{FIELD_FRAMES[-1]}"]


@pytest.fixture(scope="module")
def ao_bytes(blender_frames, tmp_path_factory):
    """options -> [(exr bytes, png bytes) per frame] of ``hbao-ref ao`` (the CLI's main, in this process)."""
    from hbao_ref.cli import main

    d = tmp_path_factory.mktemp("ao_bytes")
    cache = {}

    def get(argv):
        k = tuple(argv)
        if k not in cache:
            got = []
            for f in FIELD_FRAMES:
                exr, png = d / f"{len(cache)}_{f}.exr", d / f"{len(cache)}_{f}.png"
                rc = main(["ao", *_frame_inputs(blender_frames, f), *argv, "-o", str(exr), "--png", str(png),
                           "--quiet"])
                assert rc == 0, (argv, f)
                got.append((exr.read_bytes(), png.read_bytes()))
            cache[k] = got
        return cache[k]

    return get


@pytest.fixture(scope="module")
def default_batch(blender_frames, cluster, tmp_path_factory):
    """A batch output directory (frames and manifest) of the defaults, to resume from."""
    from hbao_ref.cli import main

    out = tmp_path_factory.mktemp("default_batch")
    rc = main(["batch", *_seq_inputs(blender_frames), "-o", str(out / "ao.####.exr"), "--png",
               str(out / "ao.####.png"), "--scheduler", cluster, "--quiet"])
    assert rc == 0
    return out


def _batch(capsys, src, argv, out, *cluster_args):
    from hbao_ref.cli import main

    capsys.readouterr()
    rc = main(["batch", *_seq_inputs(src), *argv, "-o", str(out / "ao.####.exr"), "--png", str(out / "ao.####.png"),
               *cluster_args])
    o = capsys.readouterr()
    assert rc == 0, o.err
    return o.out


def _assert_batch_is_ao(out, want, what):
    for f, (exr, png) in zip(FIELD_FRAMES, want):
        assert (out / f"ao.{f:04d}.exr").read_bytes() == exr, f"{what}: frame {f}: EXR differs from hbao-ref ao"
        assert (out / f"ao.{f:04d}.png").read_bytes() == png, f"{what}: frame {f}: PNG differs from hbao-ref ao"


@pytest.mark.parametrize("kind,name", FIELD_CASES, ids=[f"{k}.{n}" for k, n in FIELD_CASES])
def test_every_field_batch_equals_ao_and_a_change_recomputes(kind, name, blender_frames, ao_bytes, default_batch,
                                                            cluster, tmp_path, capsys):
    """For one field (or preset) at a non-default value: a batch on the real cluster, resumed from a batch of
    the defaults, recomputes every frame and writes the bytes of ``hbao-ref ao`` with the same options."""
    import shutil

    argv, base = _case_argv(kind, name)
    want = ao_bytes(argv)
    out = tmp_path / "out"
    shutil.copytree(default_batch, out)
    text = _batch(capsys, blender_frames, argv, out, "--scheduler", cluster)
    n = len(FIELD_FRAMES)
    assert f"{n} frames: {n} written, 0 skipped" in text, f"{kind}.{name}: a changed field must recompute: {text}"
    _assert_batch_is_ao(out, want, f"{kind}.{name} {argv}")
    # the value acts: `ao` with it differs from `ao` without it (else the comparison above could not fail)
    assert want != ao_bytes(base), f"{kind}.{name}: {argv} gives the same AO as {base} on these frames"


def _options(argv):
    """flag -> value (None for a flag without one) of an option list; None when a flag has two values."""
    out, i = {}, 0
    while i < len(argv):
        has_value = i + 1 < len(argv) and not argv[i + 1].startswith("--")
        k, v = argv[i], argv[i + 1] if has_value else None
        if out.get(k, v) != v:
            return None
        out[k] = v
        i += 2 if has_value else 1
    return out


def _grouped_cases():
    """Every field case packed into as few option sets as the parameters accept together."""
    from hbao_ref.cli import _blur_from_args, _params_from_args, build_parser

    groups = []
    for kind, name in FIELD_CASES:
        if kind == "preset":
            continue
        argv, _ = _case_argv(kind, name)
        for g in groups:
            trial = _options([*g, *argv])
            if trial is None:
                continue
            flat = [x for k, v in trial.items() for x in ((k,) if v is None else (k, v))]
            try:
                ns = build_parser().parse_args(["ao", "--depth", "x", "--fovy", "40", "-o", "y", *flat])
                _params_from_args(ns), _blur_from_args(ns)
            except (SystemExit, ValueError):
                continue
            g[:] = flat
            break
        else:
            groups.append(list(argv))
    return groups


def test_every_field_batch_equals_ao_on_the_default_local_cluster(blender_frames, ao_bytes, tmp_path, capsys):
    """The default engine (no --scheduler: a LocalCluster of worker processes), every field at a non-default
    value in a few grouped runs, and every preset apart from them in one more run each would cost a cluster
    start each: the presets run on the real cluster above; here two of them."""
    groups = _grouped_cases()
    assert 1 <= len(groups) <= 4, groups
    for i, argv in enumerate(groups + [["--preset", "dx11"], ["--preset", "low_bias"]]):
        out = tmp_path / f"g{i}"
        out.mkdir()
        text = _batch(capsys, blender_frames, argv, out, "--workers", "1")
        assert "written" in text
        _assert_batch_is_ao(out, ao_bytes(argv), f"group {argv}")


# ----------------------------------------------------------------------------- a manifest of the old key

def test_a_manifest_whose_key_left_fields_out_does_not_skip_its_frames(tmp_path, cluster, monkeypatch, capsys):
    """tests/data/batch_22ac552: two 32x24 frames run as `batch --depth depth.####.exr --fovy 55 --contrast 2
    -o out/ao.####.exr --png out/ao.####.png` by hbao-ref at commit 22ac552, whose frames and manifest key
    left contrast out (run there again, it skipped both frames). The same command resumed by this code
    recomputes both frames, which then equal `hbao-ref ao --contrast 2`."""
    import shutil

    from hbao_ref.cli import main

    shutil.copytree(Path(__file__).resolve().parent / "data" / "batch_22ac552", tmp_path / "b")
    monkeypatch.chdir(tmp_path / "b")
    old = {f: (Path(f"out/ao.{f:04d}.exr").read_bytes(), Path(f"out/ao.{f:04d}.png").read_bytes()) for f in (1, 2)}

    def ao(f, *opts):
        assert main(["ao", "--depth", f"depth.{f:04d}.exr", "--fovy", "55", *opts, "-o", "a.exr", "--png", "a.png",
                     "--quiet"]) == 0
        return Path("a.exr").read_bytes(), Path("a.png").read_bytes()

    # what the old code recorded as contrast 2 is the AO of contrast 1
    assert all(old[f] == ao(f) != ao(f, "--contrast", "2") for f in (1, 2))
    capsys.readouterr()
    assert main(["batch", "--depth", "depth.####.exr", "--fovy", "55", "--contrast", "2", "-o", "out/ao.####.exr",
                 "--png", "out/ao.####.png", "--scheduler", cluster]) == 0
    assert "2 frames: 2 written, 0 skipped" in capsys.readouterr().out
    for f in (1, 2):
        assert (Path(f"out/ao.{f:04d}.exr").read_bytes(), Path(f"out/ao.{f:04d}.png").read_bytes()) == \
            ao(f, "--contrast", "2")
