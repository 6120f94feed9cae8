"""Guards of ``hbao-ref batch`` against bad input, hangs and leftovers (docs/batch.md, docs/stability.md).

Part of :mod:`hbao_ref.batch`: the scheduler address checked before connecting, paths made absolute on
the client, inputs that are not regular files never opened, the outputs a worker wrote verified by the
client, SIGTERM handled like SIGINT, and the temporaries of a stopped local cluster swept. Conventions:
docs/conventions.md.
"""

from __future__ import annotations

import contextlib
import os
import stat

from ._batch_frames import sha256_file
from ._batch_manifest import file_kind

__all__ = ["check_scheduler", "regular_or_missing", "sigterm_as_interrupt", "absolute", "kind_of", "sweep",
           "verified"]


def check_scheduler(scheduler) -> str:
    """The ``--scheduler`` address, refused (``ValueError`` naming it) unless Dask can connect to it from here."""
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"--scheduler {scheduler!r}: expected an address such as tcp://host:8786")
    addr = scheduler.strip()
    scheme = addr.split("://", 1)[0] if "://" in addr else "tcp"
    if scheme == "inproc":
        raise ValueError(f"--scheduler {addr}: inproc:// addresses exist only inside one process; give the "
                         "scheduler's tcp:// address")
    if scheme == "tls":
        import dask

        if not dask.config.get("distributed.comm.tls.client.cert", None) and not dask.config.get(
                "distributed.comm.tls.ca-file", None):
            raise ValueError(f"--scheduler {addr}: a tls:// scheduler needs a TLS configuration "
                             "(distributed.comm.tls in the Dask config)")
    if scheme not in ("tcp", "tls", "ws", "wss"):
        raise ValueError(f"--scheduler {addr}: the {scheme}:// protocol is not supported here; give the "
                         "scheduler's tcp:// address")
    return addr


def regular_or_missing(p: str) -> bool:
    """True when ``p`` is a regular file or does not exist (a FIFO, device or directory is neither)."""
    try:
        return stat.S_ISREG(os.stat(p).st_mode)
    except OSError:
        return True


@contextlib.contextmanager
def sigterm_as_interrupt():
    """While the batch runs (main thread): SIGTERM unwinds it as SIGINT does, so the cluster is shut down and
    no temporary is left; the signal is then handed to the handler it replaced (by default the process ends
    by SIGTERM, status 143)."""
    import signal
    import threading

    from .io import Terminated

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.getsignal(signal.SIGTERM)
    if old is signal.SIG_IGN or old is None:
        yield
        return

    def on_sigterm(signum, frame):
        raise Terminated(128 + signal.SIGTERM)

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except Terminated:
        signal.signal(signal.SIGTERM, old)
        old = None
        signal.raise_signal(signal.SIGTERM)  # the default action ends the process here
        raise
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def absolute(p: str) -> str:
    """A path (or pattern, or ``FILE:CHANNEL`` spec) made absolute against the client's working directory."""
    return os.path.join(os.getcwd(), p) if not os.path.isabs(p) else p


def kind_of(p: str) -> str:
    return file_kind(os.stat(p).st_mode)


def sweep(dirs) -> None:
    """Remove the temporaries that this machine's dead processes left in ``dirs`` (a stopped local cluster's)."""
    from .io import sweep_stale

    for d in dirs:
        sweep_stale(d)


def verified(res: dict, outs, worker) -> dict:
    """The worker's result with ``"seen"``: the SHA-256 of each output as the client reads it. The manifest
    records only these; an output the client cannot see, or sees with other bytes than the worker
    wrote, fails the frame (the worker sees other paths than the client: docs/batch.md, "On a cluster")."""
    seen = {}
    told = {os.path.realpath(p): h for p, h in res["outputs"].items()}
    for p in outs:
        try:
            seen[p] = sha256_file(p)
        except OSError:
            seen[p] = None
        if seen[p] is None or seen[p] != told.get(os.path.realpath(p)):
            return dict(res, error=f"{p}: the worker{' ' + worker if worker else ''} wrote this frame, but its "
                                   "output is not here (do the workers see the client's paths? docs/batch.md)")
    return dict(res, seen=seen)
