"""``hbao-ref batch``: AO of frame sequences on Dask's ``distributed``, resumable (docs/batch.md).

The engine is Dask's `distributed <https://distributed.dask.org>`_ scheduler,
an optional dependency (``pip install 'hbao-ref[distributed]'``). Without a
client this module starts a :class:`distributed.LocalCluster` of worker
*processes* (the estimator holds the GIL between NumPy calls, so threads
scale poorly: docs/performance.md) and shuts it down at the end; with one, it
uses the caller's cluster (``dask scheduler`` / ``dask worker``).

* **One frame = one ``hbao-ref ao``.** The batch is one :class:`hbao_ref.jobs.AOJob`
  whose file names are frame patterns; each frame's job (the patterns with the
  frame number put in) goes to a worker as its JSON, with every field of its
  :class:`~hbao_ref.params.HBAOParams` and :class:`~hbao_ref.params.BlurParams`,
  and is run there by :func:`hbao_ref.jobs.run_ao_job`, the function
  ``hbao-ref ao`` calls; so a frame is bit for bit what ``hbao-ref ao`` writes
  for it with the same options (tests/test_batch.py runs the CLI for every
  field of both classes and every preset to check).
* **Frame patterns.** ``####`` (one ``#`` per digit, as Nuke, Houdini and
  Blender write them) and printf ``%04d`` / ``%d``; every token in a pattern
  is replaced by the frame number. ``%%`` is a literal ``%``.
* **Outputs.** A frame's EXR and PNG are written in one output transaction
  (:func:`hbao_ref.io.output_transaction`): both go to temporaries and are
  renamed into place only once both are complete, so a failed frame leaves the
  old outputs (``docs/stability.md``, "The file contract"). The directories of
  the output patterns and of the manifest are made if missing.
* **Manifest.** ``hbao-ref-batch.jsonl`` in the output directory: one JSON line
  per finished frame, appended (and fsync-ed) as soon as the frame is written,
  holding the frame's *key* (:func:`frame_key`: the SHA-256 of the frame's job
  serialised with every field, of :data:`MANIFEST_KEY_SCHEMA` and of the input
  files' contents) and the SHA-256 of each output file. A re-run skips a frame
  whose key is unchanged and whose outputs still hash to what the manifest
  recorded, without opening them for writing; anything else is recomputed. A
  torn last line (a run killed mid-append) is ignored, so killing a run loses
  at most the frames in flight.
* **Failures.** A frame that fails (corrupt EXR, size mismatch, ...) is reported
  with the one-line reason ``hbao-ref ao`` would print; the other frames still
  complete. A worker that dies is the scheduler's business: it re-runs the
  worker's tasks elsewhere (``distributed.scheduler.allowed-failures`` times).

Big single images: :func:`converged_bands` splits a converged truth
(:func:`hbao_ref.converged_hbao`) into row bands over the cluster; the depth
is scattered once to every worker (``broadcast=True``), each band computes
only its own rows, and the result equals the single-process call bit for bit.

Frame patterns, reports and the frame task live in ``hbao_ref._batch_frames``, the manifest in
``hbao_ref._batch_manifest``; the public names are imported from here. The ``hbao-ref batch``
command itself (argv -> job -> :func:`run_job_batch`) is in the ``cli`` package, the top layer.

Conventions: docs/conventions.md; file formats: docs/io.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._batch_frames import (MAX_FRAMES, BatchReport, FrameReport, check_pattern, discover_frames, frame_list,
                            frame_path, frame_task, has_frame_token, parse_frames, sha256_file)
from ._batch_guards import absolute, check_scheduler, kind_of, regular_or_missing, sigterm_as_interrupt, sweep, verified
from ._batch_manifest import append_manifest, check_manifest, outputs_unchanged, read_manifest, rel, rewrite_manifest
from ._compat import moved_to_cli
from .jobs import AOJob
from .params import BlurParams, HBAOParams

__all__ = ["FrameReport", "BatchReport", "run_batch", "run_job_batch", "frame_key", "converged_bands", "frame_path",
           "parse_frames", "has_frame_token", "discover_frames", "client_for", "MANIFEST_NAME", "MANIFEST_KEY_SCHEMA",
           "SCHEDULER_TIMEOUT", "MAX_FRAMES",
           "INSTALL_HINT"]

#: File name of the manifest in the output directory.
MANIFEST_NAME = "hbao-ref-batch.jsonl"
#: What to run when ``distributed`` is missing.
INSTALL_HINT = "pip install 'hbao-ref[distributed]'"
#: Version of the manifest key's layout (:func:`frame_key`). Keys of another layout never match, so a
#: manifest written before the key held every field of the job makes every frame recompute once.
MANIFEST_KEY_SCHEMA = 2
#: Seconds to wait for a scheduler to answer and for its first worker (``--scheduler-timeout``): Dask's own
#: connect timeout is 30 s, and a worker that is starting joins within seconds; without a bound a
#: scheduler with no worker made the batch wait for ever, printing nothing.
SCHEDULER_TIMEOUT = 60.0

# ----------------------------------------------------------------------------- clients

def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ImportError(f"hbao-ref batch needs Dask's distributed: {INSTALL_HINT}") from None
    return distributed


@contextlib.contextmanager
def client_for(*, scheduler: str | None = None, workers: int | None = None, timeout: float = SCHEDULER_TIMEOUT):
    """A ``distributed.Client``: connected to ``scheduler`` (``tcp://host:port``) once it has a worker, or to a
    new :class:`distributed.LocalCluster` of ``workers`` single-threaded worker processes (default: the
    number of CPUs, at most :data:`hbao_ref.parallel.MAX_WORKERS`), shut down on exit.

    ``timeout`` bounds, in seconds, the wait for the scheduler to answer and for its first worker; past
    it a ``ValueError`` names ``--scheduler``.
    """
    distributed = _import_distributed()
    import logging

    from ._validate import integer, number
    from .parallel import MAX_WORKERS

    if scheduler is not None:
        addr = check_scheduler(scheduler)
        timeout = number("scheduler_timeout", timeout, lo=0, lo_open=True, hi=86400.0)
        try:
            client = distributed.Client(addr, timeout=timeout)
        except Exception as e:  # noqa: BLE001 - any failure to connect is the address's, named so
            line = str(e).splitlines()[0] if str(e) else ""
            raise ValueError(f"--scheduler {addr}: cannot connect: {type(e).__name__}: {line}"[:400]) from None
        try:
            try:
                client.wait_for_workers(1, timeout=timeout)
            except TimeoutError:
                raise ValueError(f"--scheduler {addr}: no worker joined the scheduler within {timeout:g} s "
                                 "(--scheduler-timeout)") from None
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else min(os.cpu_count() or 1, MAX_WORKERS)
    n = integer("workers", n, lo=1, hi=MAX_WORKERS)
    # No dashboard; the scheduler's small HTTP server (health, metrics) on a free port, not 8787,
    # which another cluster on this machine may hold. Localhost only. Dask's own logs only when critical:
    # a frame's failure is reported by the batch in one line, and a cluster shut down mid-frame (SIGINT,
    # SIGTERM) made the workers log heartbeat tracebacks at ERROR.
    with _no_malloc_trim():
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address=None, silence_logs=logging.CRITICAL,
                                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        try:
            client = distributed.Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


#: Set by Dask's nanny in every worker process it spawns (``distributed.nanny.pre-spawn-environ``).
_MALLOC_TRIM = "MALLOC_TRIM_THRESHOLD_"


@contextlib.contextmanager
def _no_malloc_trim():
    """Start the local cluster's workers without ``MALLOC_TRIM_THRESHOLD_`` (docs/performance.md, "Batch").

    Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_=65536`` in each worker process before spawning it. Any
    value of that variable turns off glibc's dynamic mmap threshold, so each of the estimator's large
    NumPy temporaries is a fresh ``mmap``, page-faulted, then ``munmap``-ed. Measured here (one
    320x240 frame of data/blender_seq, 1 thread, paired, median of 6 at load 5): 2.46 s in-process,
    5.95 s in a worker with Dask's default, 3.00 s in a worker without the variable; in a plain
    subprocess, setting it alone doubled the frame (docs/performance.md). The nanny also copies the
    variable into the *parent's* ``os.environ`` and never removes it, so a cluster started later
    from the same process inherits it even when the config entry is unset. So the config entry is
    unset *and* the variable is out of ``os.environ`` for the life of the cluster (a worker that the
    nanny restarts is spawned without it too); the parent's value, if any, is put back at the end.
    The parent itself is unaffected: glibc reads the variable once, at start-up.
    """
    import dask

    old = os.environ.pop(_MALLOC_TRIM, None)
    try:
        with dask.config.set({f"distributed.nanny.pre-spawn-environ.{_MALLOC_TRIM}": None}):
            yield
    finally:
        if old is not None:
            os.environ[_MALLOC_TRIM] = old


# ----------------------------------------------------------------------------- the batch

def _check_directory(path, what: str) -> None:
    parent = Path(path).absolute().parent
    existing = next(a for a in (parent, *parent.parents) if os.path.lexists(a))
    if not existing.is_dir():  # a missing directory is made; one that cannot be is refused now
        raise ValueError(f"{what} {path}: cannot make its directory: {existing} is not a directory")


def _check_output_target(path: str, what: str, inputs: set) -> None:
    p = Path(path)
    _check_directory(p, what)
    if os.path.lexists(p):
        if p.is_symlink():
            raise ValueError(f"{what} {path}: is a symbolic link; batch writes only regular files")
        if not p.is_file():
            raise ValueError(f"{what} {path}: not a regular file; refusing to replace it")
    if os.path.realpath(p) in inputs:
        raise ValueError(f"{what} {path}: is one of the inputs; refusing to overwrite it")


def _input_files(job: AOJob) -> list[str]:
    """The files ``job`` reads (a spec that cannot be parsed yet is taken whole: the frame reports it)."""
    try:
        return [p for _, p in job.inputs]
    except ValueError:
        return [os.fspath(v) for v in (job.depth, job.normals, job.camera) if v is not None]


def frame_key(job: AOJob, base, digests: dict) -> str:
    """The manifest key of a frame: SHA-256 of :data:`MANIFEST_KEY_SCHEMA`, the version, the frame's job
    (:meth:`~hbao_ref.jobs.AOJob.to_dict`: every field; its outputs relative to ``base``, the manifest's
    directory, so that a moved output tree still resumes) and the SHA-256 of each input file."""
    from . import __version__

    rel_job = job.map_paths(lambda p: rel(p, base), role="output")
    src = {"key_schema": MANIFEST_KEY_SCHEMA, "hbao_ref": __version__, "job": rel_job.to_dict(), "inputs": digests}
    return hashlib.sha256(json.dumps(src, sort_keys=True).encode()).hexdigest()


def run_batch(depth: str, output: str, *, frames=None, png: str | None = None, normals: str | None = None,
              camera: str | None = None, fovy: float | None = None, ortho_height: float | None = None,
              params: HBAOParams | None = None, blur: BlurParams | None = BlurParams(),
              depth_encoding: str = "linear", near: float | None = None, far: float | None = None,
              normal_encoding: str | None = None, no_normals: bool = False, resolution: str = "full",
              float32: bool = False, threads: int = 1, client=None, scheduler: str | None = None,
              workers: int | None = None, manifest: str | None = None, progress: bool = False,
              on_failure=None, scheduler_timeout: float = SCHEDULER_TIMEOUT) -> BatchReport:
    """AO of a frame sequence, one ``hbao-ref ao`` per frame, on a Dask cluster; resumable.

    The arguments make one :class:`~hbao_ref.jobs.AOJob` of frame patterns, run by
    :func:`run_job_batch`.

    Parameters
    ----------
    depth, normals, camera : str
        Frame patterns (``####``, ``%04d``; see :func:`frame_path`) of the
        inputs, with the meaning of ``hbao-ref ao``'s ``--depth``,
        ``--normals`` and ``--camera``. ``camera`` without a token is one
        camera for every frame. Exactly one of ``camera``, ``fovy``,
        ``ortho_height``.
    output, png : str
        Patterns of the AO EXR and PNG preview of each frame; their
        directories are made if missing. The manifest goes in ``output``'s
        directory (which must not depend on the frame) unless ``manifest``
        names another file.
    frames : iterable of int or str, optional
        Frame numbers, or ``"FIRST-LAST"``; default: the frames whose depth
        files exist.
    params, blur
        :class:`~hbao_ref.params.HBAOParams` (default ``HBAOParams()``) and
        :class:`~hbao_ref.params.BlurParams` (``None``: no blur), as in
        :func:`hbao_ref.render`.
    depth_encoding, near, far, normal_encoding, no_normals, resolution, float32
        As ``hbao-ref ao``'s options of the same names (docs/io.md).
    threads, client, scheduler, workers, manifest, progress, on_failure, scheduler_timeout
        As for :func:`run_job_batch`.

    Returns
    -------
    BatchReport
        One :class:`FrameReport` per frame, in frame order.

    Raises
    ------
    ValueError
        Bad patterns, frames, parameters or output targets (before anything is
        computed); per-frame failures are reported, not raised.
    ImportError
        ``distributed`` is not installed (:data:`INSTALL_HINT`).
    """
    from ._validate import boolean

    job = AOJob(depth=depth, output=output, png=png, normals=normals, camera=camera, fovy=fovy,
                ortho_height=ortho_height, params=HBAOParams() if params is None else params, blur=blur,
                depth_encoding=depth_encoding, near=near, far=far, normal_encoding=normal_encoding,
                no_normals=no_normals, resolution=resolution,
                dtype="float32" if boolean("float32", float32) else "float64")
    return run_job_batch(job, frames=frames, threads=threads, client=client, scheduler=scheduler, workers=workers,
                         manifest=manifest, progress=progress, on_failure=on_failure,
                         scheduler_timeout=scheduler_timeout)


def _frame_list(job: AOJob, frames) -> list[int]:
    if frames is None:
        found = discover_frames(job.depth)
        if not found:
            raise ValueError(f"--depth {job.depth}: no files match this frame pattern" if has_frame_token(job.depth)
                             else f"--depth {job.depth}: not a frame pattern (#### or %04d); give --frames")
        if len(found) > MAX_FRAMES:
            raise ValueError(f"--depth {job.depth}: {len(found)} frames; a batch takes at most {MAX_FRAMES} "
                             "(give --frames)")
        return found
    return frame_list(frames)


def run_job_batch(job: AOJob, *, frames=None, threads: int = 1, client=None, scheduler: str | None = None,
                  workers: int | None = None, manifest: str | None = None, progress: bool = False,
                  on_failure=None, scheduler_timeout: float = SCHEDULER_TIMEOUT, inputs=()) -> BatchReport:
    """Run ``job`` once per frame on a Dask cluster, each frame's job its file patterns with the frame
    number put in (:func:`frame_path`); resumable.

    Each frame's job goes to a worker as its JSON (:meth:`~hbao_ref.jobs.AOJob.to_json`, every field)
    and is run there by :func:`hbao_ref.jobs.run_ao_job`, so a frame is bit for bit what ``hbao-ref ao``
    writes for it with the same options. The directories of the outputs and of the manifest are made
    when a frame is computed (as Blender's, Houdini's and Nuke's renders do); a directory that cannot
    be made (a file in its place) is refused before anything is computed.

    Parameters
    ----------
    job : AOJob
        The inputs and outputs as frame patterns (``####``, ``%04d``; a path without a token is the same
        file for every frame, e.g. one camera), the parameters, the resolution and the precision.
    frames : iterable of int or str, optional
        Frame numbers, or ``"FIRST-LAST"``; default: the frames whose depth files exist.
    threads : int
        Threads per frame (``ao --workers``); the result does not depend on it.
    client : distributed.Client, optional
        The cluster to use (left open). Default: connect to ``scheduler``
        (``tcp://host:port``, the CLI's ``--scheduler``) if given, else start
        a ``LocalCluster`` of ``workers`` worker processes; either is only
        done when some frame needs computing, and closed at the end.
    manifest : str, optional
        The manifest file (default: :data:`MANIFEST_NAME` in the output's directory).
    progress : bool
        A progress bar (frames done, rate, ETA) on standard error.
    on_failure : callable, optional
        Called with each failed :class:`FrameReport` as it fails.
    scheduler_timeout : float
        Seconds to wait for ``scheduler`` to answer and for its first worker (default
        :data:`SCHEDULER_TIMEOUT`); past it a ``ValueError`` names ``--scheduler``.
    inputs : iterable of str
        Other files read to make ``job`` (``--params``, ``--blur-params``): no output and no manifest
        may be one of them (docs/stability.md, "The file contract").

    Every path is made absolute here, on the client, before anything is sent: a worker has its own
    working directory. Frames asked for whose depth file does not exist are reported as ``"missing"``
    and never sent. After a frame is written, the client hashes its outputs itself and records in the
    manifest only what it sees; a worker that wrote elsewhere (another file system, another
    directory) fails the frame. SIGTERM is handled like SIGINT: the cluster is shut down, temporaries
    left by its workers are swept, and the process then ends by SIGTERM.

    Returns
    -------
    BatchReport
        One :class:`FrameReport` per frame, in frame order.

    Raises
    ------
    ValueError
        Bad patterns, frames, output targets, manifest or scheduler (before anything is computed);
        per-frame failures are reported, not raised.
    ImportError
        ``distributed`` is not installed (:data:`INSTALL_HINT`).
    """
    from ._validate import integer
    from .parallel import MAX_WORKERS

    t_start = time.perf_counter()
    if not isinstance(job, AOJob):
        raise ValueError(f"job must be an AOJob, got {type(job).__name__}")
    if job.dump_stages is not None:
        raise ValueError("a batch writes no stage dumps (dump_stages must be None)")
    threads = integer("threads", threads, lo=1, hi=MAX_WORKERS)
    if workers is not None:
        workers = integer("workers", workers, lo=1, hi=MAX_WORKERS)
    for what, pat in (*job.inputs, *job.outputs, *((("--manifest", manifest),) if manifest is not None else ())):
        check_pattern(what, pat)
    shown = job  # the patterns as given, for the report; the work uses absolute paths (the client's)
    job = job.map_paths(absolute)
    frames_ = _frame_list(job, frames)
    if len(frames_) > 1:
        for what, pat in (*job.outputs, *(("--depth", p) for w, p in job.inputs if w == "--depth"),
                          *(("--normals", p) for w, p in job.inputs if w == "--normals")):
            if not has_frame_token(pat):
                raise ValueError(f"{what} {pat}: has no frame token (#### or %04d) but there are "
                                 f"{len(frames_)} frames (every frame would {'read' if what != '--output' and what != '--png' else 'write'} "
                                 "this one file)")
    if manifest is None:
        out_dir = os.path.dirname(job.output) or "."
        if has_frame_token(out_dir):
            raise ValueError(f"--output {shown.output}: the directory depends on the frame; give --manifest")
        manifest_path = Path(out_dir) / MANIFEST_NAME
        manifest_what = "manifest"
    else:
        manifest_path = Path(absolute(os.fspath(manifest)))
        manifest_what = "--manifest"
    base = manifest_path.parent
    # Files read to make the job (--params, --blur-params), and files shared by every frame (a camera
    # without a token): inputs too; the shared ones must be regular files, or every frame would fail.
    read_files = [os.path.abspath(os.fspath(p)) for p in inputs if p is not None]
    for what, p in job.inputs:
        if not has_frame_token(p) and not regular_or_missing(p):
            raise ValueError(f"{what} {p}: is {kind_of(p)}; only regular files are read")

    # Per frame: its job, its input files and its outputs; frames without a depth file are missing.
    frame_jobs, missing = {}, []
    explicit = frames is not None
    depth_pattern = dict(job.inputs)["--depth"]
    for f in frames_:
        if explicit and not os.path.lexists(frame_path(depth_pattern, f)):
            missing.append(f)  # never sent: no job is made for it
            continue
        frame_jobs[f] = job.map_paths(lambda p, f=f: frame_path(p, f))
    all_inputs = {os.path.realpath(p) for j in frame_jobs.values() for p in _input_files(j) if os.path.exists(p)}
    all_inputs |= {os.path.realpath(p) for p in read_files}
    seen = set()
    for j in frame_jobs.values():
        for what, p in j.outputs:
            _check_output_target(p, what, all_inputs)
            rp = os.path.realpath(p)
            if rp in seen:
                raise ValueError(f"{what} {p}: written twice (by two frames, or as both EXR and PNG)")
            seen.add(rp)
    if os.path.realpath(manifest_path) in seen | all_inputs:
        raise ValueError(f"{manifest_what} {manifest_path}: is an input or an output; refusing to overwrite it")
    _check_directory(manifest_path, manifest_what)
    check_manifest(manifest_path, manifest_what)

    entries, must_rewrite = read_manifest(manifest_path, manifest_what)
    if must_rewrite:  # a torn last line or superseded entries: the only case the manifest is rewritten
        rewrite_manifest(manifest_path, entries)

    shown_patterns = [p for _, p in shown.outputs]
    reports = {f: FrameReport(f, "missing", tuple(frame_path(p, f) for p in shown_patterns)) for f in missing}
    todo = []
    for f, j in frame_jobs.items():
        digests = {}
        for p in _input_files(j):
            if not regular_or_missing(p):
                digests[p] = None  # a FIFO or device is never opened here: the frame reports it (ao's message)
                continue
            try:
                digests[p] = sha256_file(p)
            except OSError:
                digests[p] = None  # the frame will report it (hbao-ref ao's message)
        key = frame_key(j, base, digests)
        outs = tuple(p for _, p in j.outputs)
        shown_outs = tuple(p for _, p in shown.map_paths(lambda p, f=f: frame_path(p, f)).outputs)
        e = entries.get(rel(j.output, base))
        if (e is not None and e.get("key") == key and None not in digests.values()
                and sorted(e["outputs"]) == sorted(rel(p, base) for p in outs) and outputs_unchanged(e, base)):
            reports[f] = FrameReport(f, "skipped", shown_outs)
            continue
        todo.append((f, j, key, outs, shown_outs))

    if todo:
        with contextlib.ExitStack() as stack:
            stack.enter_context(sigterm_as_interrupt())
            out_dirs = {manifest_path.parent, *(Path(p).parent for _, _, _, outs, _ in todo for p in outs)}
            if client is None:
                stack.callback(sweep, out_dirs)  # after the local cluster is gone: its workers' temporaries
            if client is None and scheduler is not None:
                client = stack.enter_context(client_for(scheduler=scheduler, timeout=scheduler_timeout))
            elif client is None:
                client = stack.enter_context(client_for(workers=workers))
            # the directories of the outputs and the manifest, made now that the frames will be written
            for d in out_dirs:
                d.mkdir(parents=True, exist_ok=True)
            _run_frames(client, todo, threads, base, manifest_path, reports, progress, on_failure)
    return BatchReport(tuple(reports[f] for f in frames_), time.perf_counter() - t_start, str(manifest_path))


def _run_frames(client, todo, threads, base, manifest_path, reports, progress, on_failure):
    distributed = _import_distributed()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="hbao-ref batch", unit="frame", file=sys.stderr, dynamic_ncols=True)
    info = {}
    futures = []
    try:
        for f, j, key, outs, shown_outs in todo:
            # absolute paths (made on the client): a worker of a running cluster has its own working directory
            fut = client.submit(frame_task, f, j.to_json(), threads, key=f"hbao-frame-{f}-{key[:16]}", pure=False)
            info[fut.key] = (f, key, outs, shown_outs)
            futures.append(fut)
        for fut in distributed.as_completed(futures):
            f, key, outs, shown_outs = info[fut.key]
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001 - a crashed or killed task is a failed frame, not a crash
                line = str(e).splitlines()[0] if str(e) else ""
                res = {"frame": f, "error": f"{type(e).__name__}: {line}".rstrip(": "), "seconds": 0.0}
            worker = None
            with contextlib.suppress(Exception):
                worker = next(iter(client.who_has(fut).get(fut.key, ())), None)
            if res["error"] is None:
                res = verified(res, outs, worker)
            if res["error"] is None:
                entry = {"frame": f, "exr": rel(outs[0], base), "key": key,
                         "seconds": round(res["seconds"], 4), "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                        time.gmtime())}
                entry["outputs"] = {rel(p, base): h for p, h in res["seen"].items()}
                append_manifest(manifest_path, entry)
                reports[f] = FrameReport(f, "written", shown_outs, seconds=res["seconds"], worker=worker)
            else:
                reports[f] = FrameReport(f, "failed", shown_outs, error=res["error"], seconds=res["seconds"],
                                         worker=worker)
                if on_failure is not None:
                    on_failure(reports[f])
            fut.release()
            if bar is not None:
                bar.update(1)
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        if bar is not None:
            bar.close()


# ----------------------------------------------------------------------------- big single images

def _converged_rows(depth, camera, params: HBAOParams, directions: int, normals, r0: int, r1: int, dtype):
    """Rows ``r0:r1`` of :func:`hbao_ref.converged_hbao` (the one call site; returns ``(r1 - r0, W)``)."""
    from .estimator import converged_hbao

    W = camera.width
    rows, cols = np.mgrid[r0:r1, 0:W]
    pixels = np.stack([rows.ravel(), cols.ravel()], axis=1)
    a = converged_hbao(depth, camera, params, directions=directions, normals=normals, pixels=pixels, dtype=dtype,
                       workers=1)
    return a.reshape(r1 - r0, W)


def _band_task(depth, camera, params, directions, normals, r0, r1, dtype):
    return r0, _converged_rows(depth, camera, params, directions, normals, r0, r1, dtype)


def converged_bands(depth, camera, params: HBAOParams | None = None, *, directions: int = 256, normals=None,
                    bands: int | None = None, client=None, workers: int | None = None,
                    dtype=np.float64) -> np.ndarray:
    """:func:`hbao_ref.converged_hbao` split into row bands over a Dask cluster.

    The depth (and normals) are scattered once to every worker
    (``client.scatter(..., broadcast=True)``); each band task computes only its
    own rows (``converged_hbao(..., pixels=...)``) and returns them. Pixels are
    independent in :func:`~hbao_ref.converged_hbao`, so the result equals the
    single-process call bit for bit (tests/test_batch.py).

    Parameters
    ----------
    depth, camera, normals
        As for :func:`hbao_ref.converged_hbao` (docs/conventions.md).
    params : HBAOParams, optional
        ``radius``, ``angle_bias_deg``, ``falloff``, ``offscreen``,
        ``background_depth`` and ``max_radius_px`` are used (noise and steps
        do not apply to the converged estimator).
    directions : int
        Directions of the converged estimator (default 256).
    bands : int, optional
        Row bands (default: 4 per worker, at most the number of rows).
    client : distributed.Client, optional
        Default: a new LocalCluster of ``workers`` processes, shut down at the end.

    Returns
    -------
    ndarray, shape (H, W), of ``dtype``
        Ambient accessibility in ``[0, 1]``.
    """
    from .camera import Camera

    params = HBAOParams() if params is None else params
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a hbao_ref.Camera, got {type(camera).__name__}")
    H, W = camera.shape
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(client_for(workers=workers))
        nworkers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        nb = bands if bands is not None else 4 * nworkers
        if isinstance(nb, bool) or int(nb) != nb or nb < 1:
            raise ValueError(f"bands must be an integer >= 1, got {bands!r}")
        nb = min(int(nb), H)
        edges = [round(i * H / nb) for i in range(nb + 1)]
        # hash=False: a fresh key per call. With the default content hash, a second call on the same depth
        # reuses the key that the first call's futures are still releasing, and the bands lose their input.
        d_fut = client.scatter(np.asarray(depth), broadcast=True, hash=False)
        n_fut = None if normals is None else client.scatter(np.asarray(normals), broadcast=True, hash=False)
        futs = [client.submit(_band_task, d_fut, camera, params, directions, n_fut, edges[i], edges[i + 1], dtype,
                              pure=False) for i in range(nb) if edges[i + 1] > edges[i]]
        out = None
        for r0, rows in client.gather(futs):
            if out is None:
                out = np.empty((H, W), dtype=rows.dtype)
            out[r0:r0 + rows.shape[0]] = rows
    return out


def __getattr__(name):
    # the command line's own functions moved to the cli package (_compat.MOVED_TO_CLI), with a DeprecationWarning
    return moved_to_cli(__name__, name)
