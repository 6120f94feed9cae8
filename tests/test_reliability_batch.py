"""``hbao-ref batch`` under the file contract, without hangs, with one-line errors (docs/stability.md, docs/batch.md).

Every case runs the real command line (``python -m hbao_ref batch``) in its own session, with a
timeout after which the whole process group is killed (a hang fails the test, it never blocks the
suite), and checks the exit status, the message and every file afterwards. Frames are 16x12, so a
run that computes takes about a second of CPU plus the start of a one-worker local cluster.

Cases that need a cluster start a real ``dask scheduler`` and ``dask worker`` processes on
127.0.0.1. The multi-machine recipe of docs/batch.md is run with its workers in two PID namespaces
(``unshare --pid --fork --mount-proc``, root only; skipped otherwise) writing into one directory.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="needs the 'distributed' extra: pip install 'hbao-ref[distributed]'")

from hbao_ref.io import write_exr  # noqa: E402

ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0
BIN = Path(sys.executable).parent
H, W = 12, 16
FRAMES = (1, 2, 3)
#: Cheap estimator settings: the cases are about files and processes, not about the AO.
FAST = ["--directions", "2", "--steps", "2", "--no-blur", "--quiet"]
TMP_PREFIX = ".hbao-ref-tmp-"
SRC = Path(__file__).resolve().parents[1] / "src"


def env_for_children():
    """The children import the same hbao_ref as the tests (PYTHONPATH, else this checkout's src/)."""
    return dict(os.environ, DASK_DISTRIBUTED__LOGGING__DISTRIBUTED="error",
                PYTHONPATH=os.environ.get("PYTHONPATH") or str(SRC))


class Result:
    def __init__(self, returncode, stdout, stderr, seconds):
        self.returncode, self.stdout, self.stderr, self.seconds = returncode, stdout, stderr, seconds


def _kill_group(p):
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, signal.SIGKILL)


def run(argv, *, cwd=None, timeout=90, env=None):
    """Run ``argv`` in a new session; on timeout kill the whole group and fail the test."""
    t0 = time.monotonic()
    p = subprocess.Popen([str(a) for a in argv], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env or env_for_children())
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(p)
        out, err = p.communicate()
        pytest.fail(f"{' '.join(map(str, argv[:6]))} ...: still running after {timeout} s (a hang); "
                    f"stderr: {err[-2000:]}")
    finally:
        _kill_group(p)  # workers it may have left behind
    return Result(p.returncode, out, err, time.monotonic() - t0)


def batch(*args, cwd=None, timeout=90):
    return run([sys.executable, "-m", "hbao_ref", "batch", *args], cwd=cwd, timeout=timeout)


def ao(*args, cwd=None, timeout=90):
    return run([sys.executable, "-m", "hbao_ref", "ao", *args], cwd=cwd, timeout=timeout)


def python(code, timeout=90):
    return run([sys.executable, "-c", code], timeout=timeout)


def one_line_error(r, *needles):
    """Exit 2 with exactly one line on stderr (no traceback) holding every needle."""
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])
    return lines[0]


def temporaries(*dirs):
    return sorted(n for d in dirs for n in os.listdir(d) if n.startswith(TMP_PREFIX))


def state(p: Path):
    """What a path is: its kind, and its bytes or link target (to check nothing was changed)."""
    st = os.lstat(p)
    if stat.S_ISLNK(st.st_mode):
        return ("link", os.readlink(p))
    if stat.S_ISREG(st.st_mode):
        return ("file", p.read_bytes(), st.st_mtime_ns)
    return (stat.S_IFMT(st.st_mode), st.st_rdev)


def make_frames(d: Path, frames=FRAMES, shape=(H, W), seed=1):
    rng = np.random.default_rng(seed)
    d.mkdir(parents=True, exist_ok=True)
    for f in frames:
        write_exr(d / f"depth.{f:04d}.exr", {"Z": (2 + 0.3 * rng.random(shape)).astype(np.float32)})
    return d


@pytest.fixture
def shot(tmp_path):
    """Three 16x12 depth frames and an empty output directory."""
    make_frames(tmp_path)
    (tmp_path / "out").mkdir()
    return tmp_path


def pattern(d):
    return ["--depth", str(d / "depth.####.exr"), "--fovy", "60"]


def written(out: Path):
    return sorted(n for n in os.listdir(out) if n.startswith("ao."))


# ============================================================================= class 1: the manifest

def _not_a_manifest(kind, d: Path) -> Path:
    p = d / "notes.txt"
    if kind == "text":
        p.write_text("my notes\nline two\n")
    elif kind == "jsonl":
        p = d / "log.jsonl"
        p.write_text('{"event": "start"}\n{"event": "stop"}\n')
    elif kind == "symlink":
        target = d / "target.txt"
        target.write_text("keep me\n")
        p = d / "link.jsonl"
        p.symlink_to(target)
    elif kind == "fifo":
        p = d / "fifo.jsonl"
        os.mkfifo(p)
    elif kind == "device":
        p = d / "dev.jsonl"
        os.mknod(p, 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # the null device's numbers, a node of our own
    elif kind == "directory":
        p = d / "dir.jsonl"
        p.mkdir()
    return p


@pytest.mark.parametrize("kind", ["text", "jsonl", "symlink", "fifo", "device", "directory"])
def test_a_manifest_that_is_not_a_manifest_is_refused_and_kept(shot, kind):
    if kind == "device" and not ROOT_USER:
        pytest.skip("making a device node needs root")
    m = _not_a_manifest(kind, shot)
    before = state(m)
    target_before = state(shot / "target.txt") if kind == "symlink" else None
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--manifest", m, "--workers", "1", *FAST,
              timeout=60)
    one_line_error(r, "--manifest")
    assert state(m) == before
    if target_before is not None:
        assert state(shot / "target.txt") == target_before
    assert written(shot / "out") == [] and temporaries(shot, shot / "out") == []


def test_the_default_manifest_path_is_under_the_contract_too(shot):
    m = shot / "out" / "hbao-ref-batch.jsonl"
    m.write_text("a file of the user's that happens to have this name\n")
    before = state(m)
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--workers", "1", *FAST, timeout=60)
    one_line_error(r, str(m))
    assert state(m) == before and written(shot / "out") == []


def test_a_manifest_is_recognised_and_a_no_op_rerun_touches_no_file(shot):
    out = shot / "out"
    args = [*pattern(shot), "-o", out / "ao.####.exr", "--workers", "1", *FAST]
    r = batch(*args)
    assert r.returncode == 0, r.stderr
    m = out / "hbao-ref-batch.jsonl"
    files = {n: state(out / n) for n in os.listdir(out)}
    assert "hbao-ref-batch.jsonl" in files and len(written(out)) == 3
    time.sleep(0.05)  # a rewrite would get a later mtime
    r = batch(*args)
    assert r.returncode == 0, r.stderr
    assert {n: state(out / n) for n in os.listdir(out)} == files  # not rewritten, nothing new
    # A manifest named with --manifest is recognised the same way, and a symlink to it is written through.
    link = shot / "link.jsonl"
    link.symlink_to(m)
    (out / "ao.0002.exr").unlink()
    r = batch(*args, "--manifest", link)
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and os.readlink(link) == str(m)
    assert len(written(out)) == 3


def test_a_no_op_rerun_works_on_a_read_only_output_directory(shot):
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode != 0:
        pytest.skip("needs unshare -rm (user and mount namespaces) for a read-only bind mount")
    out = shot / "out"
    args = [*pattern(shot), "-o", out / "ao.####.exr", "--workers", "1", *FAST]
    assert batch(*args).returncode == 0
    files = {n: state(out / n) for n in os.listdir(out)}
    script = (f'mount --bind "{out}" "{out}" && mount -o remount,bind,ro "{out}" && exec "$@"')
    r = run(["unshare", "-rm", "sh", "-c", script, "sh", sys.executable, "-m", "hbao_ref", "batch", *args])
    assert r.returncode == 0, r.stderr
    assert {n: state(out / n) for n in os.listdir(out)} == files


# ============================================================================= class 2: every file batch reads is an input

@pytest.mark.parametrize("which", ["params", "blur-params"])
def test_batch_never_overwrites_its_params_files(shot, which):
    p = shot / f"{which}.json"
    p.write_text(json.dumps({"radius": 0.5} if which == "params" else {"radius_px": 1}))
    before = state(p)
    depth = shot / "depth.0001.exr"
    for out_opt in (["-o", p], ["-o", shot / "out" / "a.exr", "--png", p], ["-o", shot / "out" / "a.exr",
                                                                             "--manifest", p]):
        r = batch("--depth", depth, "--fovy", "60", "--frames", "1", f"--{which}", p, *out_opt, "--workers", "1",
                  "--quiet", timeout=60)
        one_line_error(r, str(p))
        assert state(p) == before
    assert written(shot / "out") == []


# ============================================================================= class 6: FIFOs fail only their frame

def test_a_fifo_frame_fails_alone_and_does_not_block(shot):
    (shot / "depth.0002.exr").unlink()
    os.mkfifo(shot / "depth.0002.exr")
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--frames", "1-3", "--workers", "1", *FAST,
              timeout=60)
    assert r.returncode == 2, r.stderr
    assert "frame 2" in r.stderr and "depth.0002.exr" in r.stderr and "Traceback" not in r.stderr
    assert written(shot / "out") == ["ao.0001.exr", "ao.0003.exr"]
    assert stat.S_ISFIFO(os.lstat(shot / "depth.0002.exr").st_mode)


def test_a_fifo_camera_is_one_line_and_does_not_block(shot):
    os.mkfifo(shot / "cam.json")
    r = batch("--depth", shot / "depth.####.exr", "--camera", shot / "cam.json", "-o", shot / "out" / "ao.####.exr",
              "--workers", "1", *FAST, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "cam.json" in r.stderr and "Traceback" not in r.stderr
    assert stat.S_ISFIFO(os.lstat(shot / "cam.json").st_mode)


# ============================================================================= class 8 and 9: bounded work

def test_workers_are_bounded_like_ao(shot):
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--workers", "1000000000", *FAST, timeout=60)
    one_line_error(r, "--workers")
    assert written(shot / "out") == []
    code = ("from hbao_ref.batch import run_batch\n"
            "try:\n"
            f"    run_batch({str(shot / 'depth.####.exr')!r}, {str(shot / 'out' / 'ao.####.exr')!r}, fovy=60,"
            " workers=10**9)\n"
            "except ValueError as e:\n    print('ValueError:', e)\n")
    r = python(code, timeout=60)
    assert "ValueError" in r.stdout and "workers" in r.stdout, (r.stdout, r.stderr)


def test_missing_frames_are_resolved_on_the_client_in_one_line(shot):
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--frames", "1-3000", "--workers", "1",
              "--directions", "2", "--steps", "2", "--no-blur", timeout=90)
    assert r.returncode == 2, r.stderr[-2000:]
    assert written(shot / "out") == ["ao.0001.exr", "ao.0002.exr", "ao.0003.exr"]
    lines = (r.stdout + r.stderr).splitlines()
    assert len(lines) < 20, f"{len(lines)} lines"
    assert any("4-3000" in ln for ln in lines), lines


def test_frames_are_bounded(shot):
    for frames in ("0-99999999", "1-" + "9" * 30, "9" * 5000):
        r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--frames", frames, "--workers", "1", *FAST,
                  timeout=60)
        one_line_error(r, "--frames")
    code = ("from hbao_ref.batch import run_batch\n"
            "for fr in (range(10**7), [1, 2] * 10**6 + list(range(3, 10**7))):\n"
            "    try:\n"
            f"        run_batch({str(shot / 'depth.####.exr')!r}, {str(shot / 'out' / 'ao.####.exr')!r}, fovy=60,"
            " frames=fr, workers=1)\n"
            "    except ValueError as e:\n        print('ValueError:', e)\n")
    r = python(code, timeout=90)
    assert r.stdout.count("ValueError") == 2 and "frames" in r.stdout, (r.stdout, r.stderr[-2000:])
    assert written(shot / "out") == []


# ============================================================================= class 10 and 7: the scheduler

@pytest.mark.parametrize("address", ["ucx://127.0.0.1:1", "tls://127.0.0.1:1", "garbage", "inproc://nothing",
                                     "tcp://", "tcp://127.0.0.1:99999"])
def test_bad_scheduler_addresses_exit_2_naming_scheduler(shot, address):
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--scheduler", address, *FAST, timeout=90)
    one_line_error(r, "--scheduler")
    assert written(shot / "out") == []


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port, proc, timeout=60):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, "the scheduler exited"
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    pytest.fail("the scheduler did not start")


@contextlib.contextmanager
def processes():
    """Popen objects started in their own sessions; every group is terminated, then killed, on the way out."""
    procs = []
    try:
        yield procs
    finally:
        for p in procs[::-1]:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                _kill_group(p)
                p.wait()
            _kill_group(p)


def start(procs, argv, **kw):
    p = subprocess.Popen([str(a) for a in argv], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True, env=env_for_children(), **kw)
    procs.append(p)
    return p


def scheduler(procs):
    port = free_port()
    p = start(procs, [BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"])
    _wait_for_port(port, p)
    return f"tcp://127.0.0.1:{port}"


def test_a_scheduler_without_workers_times_out_naming_scheduler(shot):
    with processes() as procs:
        addr = scheduler(procs)
        r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--scheduler", addr,
                  "--scheduler-timeout", "3", *FAST, timeout=90)
    line = one_line_error(r, "--scheduler")
    assert "worker" in line and "unrecognized" not in line
    assert written(shot / "out") == []
    r = batch("--help", timeout=60)
    assert "--scheduler-timeout" in r.stdout


def test_a_nested_json_line_in_a_manifest_exits_2_naming_it(shot):
    out = shot / "out"
    args = [*pattern(shot), "-o", out / "ao.####.exr", "--workers", "1", *FAST]
    assert batch(*args).returncode == 0
    m = out / "hbao-ref-batch.jsonl"
    lines = m.read_text().splitlines(keepends=True)
    m.write_text("".join(lines[:2]) + "[" * 100000 + "]" * 100000 + "\n" + "".join(lines[2:]))
    before = state(m)
    r = batch(*args)
    one_line_error(r, str(m))
    assert state(m) == before


# ============================================================================= class 3 and 13: a real cluster

def _dask_worker(addr, cwd, *, namespace=None):
    """``dask worker`` argv; in a new PID namespace (root) whose worker pid is ``namespace`` or more."""
    worker = [BIN / "dask", "worker", addr, "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1",
              "--no-nanny", "--no-dashboard"]
    if namespace is None:
        return worker
    # Start `namespace` short processes first, so that this namespace's pids differ from the other's.
    bump = f"i=0; while [ $i -lt {namespace} ]; do /bin/true; i=$((i+1)); done; "
    return ["unshare", "--pid", "--fork", "--mount-proc", "sh", "-c",
            bump + '"$@"; status=$?; exit $status', "sh", *worker]


def _wait_workers(addr, n, timeout=120):
    with distributed.Client(addr, timeout="60s") as c:
        c.wait_for_workers(n, timeout=timeout)


def test_relative_paths_are_the_clients_not_the_workers(tmp_path):
    """A worker started in shotB, a batch run from shotA with relative patterns: shotA's frames, shotA's outputs."""
    a, b = make_frames(tmp_path / "shotA", seed=1), make_frames(tmp_path / "shotB", seed=2)
    (a / "out").mkdir()
    (b / "out").mkdir()
    with processes() as procs:
        addr = scheduler(procs)
        start(procs, _dask_worker(addr, b), cwd=b)
        _wait_workers(addr, 1)
        r = batch("--depth", "depth.####.exr", "--fovy", "60", "-o", "out/ao.####.exr", "--scheduler", addr, *FAST,
                  cwd=a, timeout=120)
    assert r.returncode == 0, r.stderr
    assert written(a / "out") == ["ao.0001.exr", "ao.0002.exr", "ao.0003.exr"]
    assert os.listdir(b / "out") == []
    ref = tmp_path / "ref.exr"
    assert ao("--depth", a / "depth.0002.exr", "--fovy", "60", "--directions", "2", "--steps", "2", "--no-blur",
              "-o", ref, "--quiet").returncode == 0
    assert (a / "out" / "ao.0002.exr").read_bytes() == ref.read_bytes()


def _pidns_available():
    if not ROOT_USER or shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", "true"], capture_output=True, timeout=30)
    return r.returncode == 0


needs_pidns = pytest.mark.skipif(not _pidns_available(),
                                 reason="needs root and unshare --pid --fork --mount-proc (PID namespaces)")


@needs_pidns
def test_writers_in_two_pid_namespaces_share_one_directory(tmp_path):
    """A run in one PID namespace keeps its temporaries while a run in another writes into the same directory.

    The second namespace's pids are bumped past the first's, so that a sweep judging by pid alone
    takes the other namespace's live temporaries for a dead process's. The first run is stopped
    (SIGSTOP) while its temporaries exist (the stage dump's is a directory it writes into later),
    the second runs to the end, then the first goes on and must complete.
    """
    rng = np.random.default_rng(7)
    write_exr(tmp_path / "big.exr", {"Z": (2 + rng.random((240, 320))).astype(np.float32)})
    write_exr(tmp_path / "small.exr", {"Z": (2 + rng.random((12, 16))).astype(np.float32)})
    shared = tmp_path / "shared"
    shared.mkdir()
    bump = "i=0; while [ $i -lt 300 ]; do /bin/true; i=$((i+1)); done; "
    slow = ["unshare", "--pid", "--fork", "--mount-proc", "sh", "-c", bump + '"$@"; exit $?', "sh",
            sys.executable, "-m", "hbao_ref", "ao", "--depth", tmp_path / "big.exr", "--fovy", "60",
            "--directions", "16", "--steps", "8", "-o", shared / "slow.exr", "--png", shared / "slow.png",
            "--dump-stages", shared / "slow_dump", "--quiet"]
    with processes() as procs:
        p = subprocess.Popen([str(a) for a in slow], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, env=env_for_children())
        procs.append(p)
        t0 = time.monotonic()
        while len(temporaries(shared)) < 3:  # the EXR, the PNG and the stage dump's directory
            assert p.poll() is None, ("the run ended before its temporaries were seen", p.communicate())
            assert time.monotonic() - t0 < 120, "no temporaries appeared"
            time.sleep(0.02)
        os.killpg(p.pid, signal.SIGSTOP)
        try:
            fast = run(["unshare", "--pid", "--fork", "--mount-proc", sys.executable, "-m", "hbao_ref", "ao",
                        "--depth", tmp_path / "small.exr", "--fovy", "60", "-o", shared / "fast.exr", "--quiet"],
                       timeout=120)
        finally:
            os.killpg(p.pid, signal.SIGCONT)
        assert fast.returncode == 0, fast.stderr
        out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert sorted(os.listdir(shared)) == ["fast.exr", "slow.exr", "slow.png", "slow_dump"]


@needs_pidns
def test_the_cluster_recipe_with_workers_in_two_pid_namespaces(tmp_path):
    """docs/batch.md's recipe: a scheduler, workers in two PID namespaces (two "machines"), one shared directory.

    Every frame is written, bit for bit as ``hbao-ref ao`` writes it, and no temporary is left.
    """
    frames = tuple(range(1, 9))
    shot = make_frames(tmp_path / "shot", frames=frames, shape=(48, 64))
    (shot / "out").mkdir()
    opts = ["--directions", "8", "--steps", "6", "--no-blur"]
    with processes() as procs:
        addr = scheduler(procs)
        start(procs, _dask_worker(addr, tmp_path, namespace=0), cwd=tmp_path)
        start(procs, _dask_worker(addr, tmp_path, namespace=300), cwd=tmp_path)
        _wait_workers(addr, 2)
        r = batch("--depth", shot / "depth.####.exr", "--fovy", "60", "-o", shot / "out" / "ao.####.exr",
                  "--png", shot / "out" / "ao.####.png", "--scheduler", addr, *opts, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert temporaries(shot / "out") == []
    ref = tmp_path / "ref"
    ref.mkdir()
    for f in frames:
        e, p = ref / f"{f}.exr", ref / f"{f}.png"
        assert ao("--depth", shot / f"depth.{f:04d}.exr", "--fovy", "60", *opts, "-o", e, "--png", p,
                  "--quiet").returncode == 0
        assert (shot / "out" / f"ao.{f:04d}.exr").read_bytes() == e.read_bytes(), f"frame {f}"
        assert (shot / "out" / f"ao.{f:04d}.png").read_bytes() == p.read_bytes(), f"frame {f}"


# ============================================================================= class 12: SIGTERM

def test_sigterm_is_handled_like_sigint(tmp_path):
    """SIGTERM mid-run: the run ends by SIGTERM, no temporary is left, no resource-tracker warning, no worker."""
    shot = make_frames(tmp_path / "shot", frames=tuple(range(1, 7)), shape=(120, 160))
    out = shot / "out"
    out.mkdir()
    argv = [sys.executable, "-m", "hbao_ref", "batch", "--depth", shot / "depth.####.exr", "--fovy", "60",
            "-o", out / "ao.####.exr", "--png", out / "ao.####.png", "--workers", "2", "--directions", "16",
            "--steps", "8", "--quiet"]
    p = subprocess.Popen([str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env_for_children())
    try:
        t0 = time.monotonic()
        while not temporaries(out):
            assert p.poll() is None, ("the run ended before it was interrupted", p.communicate())
            assert time.monotonic() - t0 < 120, "no frame started"
            time.sleep(0.02)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
        gone_by = time.monotonic() + 30
        while time.monotonic() < gone_by:  # every worker process goes with the run
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            pytest.fail("processes of the run are still alive 30 s after it ended")
    finally:
        _kill_group(p)
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode in (-signal.SIGTERM, 128 + signal.SIGTERM), (p.returncode, err)
    assert temporaries(out) == []
    assert "resource_tracker" not in err and "leaked" not in err and "Traceback" not in err, err
    # What was written is complete: each frame has both its files, or neither.
    names = set(os.listdir(out))
    for f in range(1, 7):
        assert (f"ao.{f:04d}.exr" in names) == (f"ao.{f:04d}.png" in names)


# ============================================================================= class 14: the smaller ones

def test_an_absurd_padding_names_the_option(shot):
    r = batch(*pattern(shot), "-o", str(shot / "out" / "a.%099999999999d.exr"), "--workers", "1", *FAST, timeout=60)
    one_line_error(r, "--output")
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--png", str(shot / "out" / "a.%0999999d.png"),
              "--workers", "1", *FAST, timeout=60)
    one_line_error(r, "--png")


def test_threads_are_bounded_before_anything_runs(shot):
    r = batch(*pattern(shot), "-o", shot / "out" / "ao.####.exr", "--threads", "100000", "--workers", "1", *FAST,
              timeout=60)
    line = one_line_error(r, "--threads")
    assert "worker" not in line.replace("--workers", "")
    assert written(shot / "out") == []


def test_a_depth_without_a_frame_token_for_several_frames_is_refused(shot):
    r = batch("--depth", shot / "depth.0001.exr", "--fovy", "60", "--frames", "1-3", "-o",
              shot / "out" / "ao.####.exr", "--workers", "1", *FAST, timeout=60)
    one_line_error(r, "--depth")
    assert written(shot / "out") == []


def test_a_hash_sign_can_be_escaped(tmp_path):
    d = tmp_path / "take#2"
    make_frames(d, frames=(1, 2))
    (d / "out").mkdir()
    esc = str(d).replace("#", "\\#")
    r = batch("--depth", esc + "/depth.####.exr", "--fovy", "60", "-o", esc + "/out/ao.####.exr", "--workers", "1",
              *FAST, timeout=90)
    assert r.returncode == 0, r.stderr
    assert written(d / "out") == ["ao.0001.exr", "ao.0002.exr"]
    from hbao_ref.batch import frame_path

    assert frame_path("take\\#2/ao.####.exr", 7) == "take#2/ao.0007.exr"


def test_run_batch_validates_resolution_and_float32(shot):
    code = ("from hbao_ref.batch import run_batch\n"
            "for kw in (dict(resolution='quarter'), dict(float32='no'), dict(float32=2), dict(resolution=None)):\n"
            "    try:\n"
            f"        run_batch({str(shot / 'depth.####.exr')!r}, {str(shot / 'out' / 'ao.####.exr')!r}, fovy=60,"
            " workers=1, **kw)\n"
            "        print('accepted', kw)\n"
            "    except ValueError as e:\n        print('ValueError:', e)\n")
    r = python(code, timeout=90)
    lines = r.stdout.splitlines()
    assert len(lines) == 4 and all(ln.startswith("ValueError") for ln in lines), (r.stdout, r.stderr[-2000:])
    assert "resolution" in lines[0] and "float32" in lines[1] and "float32" in lines[2]
    assert written(shot / "out") == []
