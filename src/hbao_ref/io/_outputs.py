"""Outputs: one transaction per run, all or nothing (``docs/stability.md``, "The file contract").

Part of :mod:`hbao_ref.io`. Every writer of the package (EXR, PNG, camera files, stage dumps, the
compare reports) goes through :func:`atomic_write`, which writes into the open
:func:`output_transaction` (or a one-file transaction of its own):

* every target is validated first: no output may resolve to an input or to another output (same
  real path or same inode); a non-regular file (device, FIFO, socket, directory) is never
  replaced; a symlink is written through (its target is replaced, the link stays);
* every output goes to a temporary ``.hbao-ref-tmp-<pid>@<host>-<8 hex>-<name>`` (at most ``NAME_MAX``
  bytes, the name shortened to fit) in its destination's directory, created when the target is
  validated, so an unwritable destination fails before any work;
* only when every output has been written are they renamed into place, keeping the permission
  bits (and, as root, the owner) of the files they replace; on any failure, on SIGINT and on
  SIGTERM the temporaries are removed and the old outputs stay as they were;
* SIGKILL cannot be caught: its temporaries are swept (:func:`sweep_stale`) by the next run on
  the same machine and in the same PID namespace that writes into the same directory, once their
  process is gone.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import errno
import hashlib
import os
import re
import secrets
import shutil
import signal
import socket
import stat
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from .._compat import keyword_only_options
from ._files import InputError, file_label, read_json

#: Every temporary file or directory hbao-ref creates starts with this, then ``<pid>@<host>-<8 hex>-``.
TMP_PREFIX = ".hbao-ref-tmp-"
#: The longest file name (bytes) of Linux file systems; temporaries are shortened to fit.
NAME_MAX = 255
#: A temporary's name: pid, the writer's host identity (:func:`host_identity`), 8 random hex digits.
#: Names without an identity (``<pid>-<8 hex>-``, written before the identity was part of the name)
#: are recognised as temporaries but never swept: whose they are cannot be told.
_TMP_RE = re.compile(r"^\.hbao-ref-tmp-(\d+)(?:@([0-9a-f]{8}))?-[0-9a-f]{8}-")
_HOST_ID: list[str] = []


def host_identity() -> str:
    """8 hex digits naming this machine and PID namespace: what a temporary's pid is relative to.

    The SHA-256 of the host name and the PID namespace (``/proc/self/ns/pid``, Linux). A pid says
    whether a process is alive only inside its own PID namespace on its own machine, so
    :func:`sweep_stale` judges only temporaries that carry this identity (docs/stability.md,
    "Temporaries"): a directory shared by several machines or containers (docs/batch.md's cluster
    recipe) never loses another writer's live temporaries. Conventions: docs/conventions.md.
    """
    if not _HOST_ID:
        try:
            ns = os.readlink("/proc/self/ns/pid")
        except OSError:
            ns = ""
        _HOST_ID.append(hashlib.sha256(f"{socket.gethostname()}\0{ns}".encode()).hexdigest()[:8])
    return _HOST_ID[0]
_CURRENT: contextvars.ContextVar = contextvars.ContextVar("hbao_ref_outputs", default=None)


class Terminated(SystemExit):
    """SIGTERM arrived while an :func:`output_transaction` was open (exit status 143).

    Raised by the transaction's own SIGTERM handler, so that the temporaries are removed;
    the transaction then hands the signal on to the handler it replaced.
    """


def _tmp_name(name: str, tag: str = "") -> str:
    """A fresh temporary name for ``name``: recognisable, unique, at most NAME_MAX bytes, suffix kept."""
    prefix = f"{TMP_PREFIX}{os.getpid()}@{host_identity()}-{secrets.token_hex(4)}-{tag}"
    stem, suffix = os.path.splitext(name)
    if len(os.fsencode(suffix)) > 32:
        stem, suffix = name, ""
    while stem and len(os.fsencode(prefix + stem + suffix)) > NAME_MAX:
        stem = stem[:-1]
    return prefix + stem + suffix


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, another user's
        return True
    return True


def sweep_stale(directory) -> list[str]:
    """Remove the temporaries of dead hbao-ref processes (e.g. killed by SIGKILL) from ``directory``.

    Only entries named ``.hbao-ref-tmp-<pid>@<host>-<8 hex>-...`` whose ``<host>`` is this machine's
    and PID namespace's (:func:`host_identity`) and whose ``<pid>`` is not a live process are
    removed; another machine's or namespace's temporaries are left to it. Called for every
    directory an output transaction writes into. Returns the names removed.
    """
    removed = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    me = host_identity()
    for n in names:
        m = _TMP_RE.match(n)
        if not m or m.group(2) != me or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        p = os.path.join(directory, n)
        try:
            if os.path.isdir(p) and not os.path.islink(p):
                shutil.rmtree(p)
            else:
                os.unlink(p)
            removed.append(n)
        except OSError:
            pass
    return removed


def _identity(path) -> tuple[str, tuple[int, int] | None]:
    real = os.path.realpath(os.fspath(path))
    try:
        st = os.stat(real)
        return real, (st.st_dev, st.st_ino)
    except OSError:
        return real, None


def _same(a, b) -> bool:
    return a[0] == b[0] or (a[1] is not None and a[1] == b[1])


def _inside(a: str, directory: str) -> bool:
    return a.startswith(directory.rstrip(os.sep) + os.sep)


_KINDS = ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def _kind_of(mode: int) -> str:
    return next((s for test, s in _KINDS if test(mode)), "not a regular file")


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def _exchange(a: str, b: str) -> bool:
    """Swap two directory entries atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), b)


@dataclass
class _Target:
    shown: str  # the path as given, for messages
    what: str  # the option or role, for messages
    dest: str  # the resolved destination: symlinks are written through
    tmp: str
    is_dir: bool
    old: os.stat_result | None  # the file it replaces
    written: bool = False


class OutputTransaction:
    """The outputs of one run: validated first, written to temporaries, renamed into place together.

    Use :func:`output_transaction`. Every writer of :mod:`hbao_ref.io` (and ``write_stages``, the
    compare reports) writes through the open transaction, so a run that fails or is interrupted at
    any output leaves every old output as it was. The contract is in ``docs/stability.md``.
    """

    def __init__(self):
        self._inputs: list[tuple[str, str, tuple]] = []
        self._targets: list[_Target] = []
        self._made_dirs: list[str] = []
        self._done = False

    # ------------------------------------------------------------------ validation
    def add_input(self, path, *, what: str = "input") -> None:
        """Record a file (or every file of a directory) read by the run: no output may be it."""
        if path is None:
            return
        p = os.fspath(path)
        real, ident = _identity(p)
        self._inputs.append((p, what, (real, ident)))
        if os.path.isdir(real):
            for root, _dirs, files in os.walk(real):
                for f in files:
                    q = os.path.join(root, f)
                    self._inputs.append((q, what, _identity(q)))

    def _refuse(self, shown, what, why):
        raise InputError(f"cannot write {what} {file_label(shown)}: {why}")

    def _check_identity(self, shown, what, ident, is_dir):
        for p, w, other in self._inputs:
            if _same(ident, other):
                self._refuse(shown, what, f"it is the input {w} {file_label(p)}; refusing to overwrite an input")
            if is_dir and _inside(other[0], ident[0]):
                self._refuse(shown, what, f"the input {w} {file_label(p)} lies inside it")
        for t in self._targets:
            other = _identity(t.dest)
            if _same(ident, (t.dest, other[1])):
                self._refuse(shown, what, f"it is the same file as {t.what} {file_label(t.shown)}")
            if (is_dir and _inside(t.dest, ident[0])) or (t.is_dir and _inside(ident[0], t.dest)):
                self._refuse(shown, what, f"it overlaps the output directory of {t.what} {file_label(t.shown)}")

    def output(self, path, *, what: str = "output", directory: bool = False) -> Path:
        """Register an output (a file, or a stage-dump directory) and create its temporary now.

        Refused (:class:`InputError`): an output that resolves to an input or to another output
        (same real path or same inode), a non-regular file (device, FIFO, socket, directory), a
        missing parent directory, an existing directory output holding anything but a stage dump,
        a destination whose directory cannot be written. Returns the temporary to write into.
        """
        shown = os.fspath(path)
        if not shown:
            self._refuse(shown, what, "empty file name")
        if shown.endswith(os.sep) and not directory:
            self._refuse(shown, what, "the name ends in '/' (a directory)")
        real, ident = _identity(shown)
        for t in self._targets:
            if t.dest == real and t.is_dir == directory and t.what == what:
                return Path(t.tmp)
        self._check_identity(shown, what, (real, ident), directory)
        parent = os.path.dirname(real) or "."
        if not os.path.isdir(parent):
            self._refuse(shown, what, f"directory '{os.path.dirname(shown) or parent}' does not exist")
        old = None
        if os.path.lexists(real):
            try:
                old = os.stat(real)
            except OSError as e:
                self._refuse(shown, what, e.strerror or str(e))
            if directory:
                if not stat.S_ISDIR(old.st_mode):
                    self._refuse(shown, what, f"it exists and is {_kind_of(old.st_mode)}, not a directory")
                _check_dump_dir(real, shown, what)
            elif not stat.S_ISREG(old.st_mode):
                self._refuse(shown, what, f"it is {_kind_of(old.st_mode)}; only regular files are replaced")
        sweep_stale(parent)
        tmp = os.path.join(parent, _tmp_name(os.path.basename(real)))
        try:
            if directory:
                os.mkdir(tmp, 0o700)
            else:
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        except OSError as e:
            self._refuse(shown, what, e.strerror or str(e))
        self._targets.append(_Target(shown, what, real, tmp, directory, old))
        return Path(tmp)

    def output_dir(self, path, *, what: str = "output directory") -> Path:
        """Make sure the directory ``path`` exists (with its parents), for outputs to go into.

        Directories made here are removed again (when empty) if the run does not commit.
        """
        shown = os.fspath(path)
        p = os.path.abspath(shown)
        missing = []
        while not os.path.lexists(p):
            missing.append(p)
            p = os.path.dirname(p)
        if not os.path.isdir(p):
            self._refuse(shown, what, f"'{p}' is not a directory")
        for d in reversed(missing):
            try:
                os.mkdir(d)
            except OSError as e:
                self._refuse(shown, what, f"cannot create '{d}': {e.strerror or e}")
            self._made_dirs.append(d)
        return Path(shown)

    # ------------------------------------------------------------------ writing
    def temp_for(self, path, *, what: str, directory: bool = False) -> str:
        """The temporary a writer writes ``path`` into (registering ``path`` if the run did not)."""
        p = os.fspath(path)
        real = os.path.realpath(p)
        if any(t.is_dir and os.path.dirname(real) == t.tmp for t in self._targets):
            return p  # a file inside a directory output's temporary: the whole directory is committed
        for t in self._targets:
            if t.dest == real and t.is_dir == directory:
                t.written = True
                return t.tmp
        tmp = self.output(p, what=what, directory=directory)
        self._targets[-1].written = True
        return str(tmp)

    # ------------------------------------------------------------------ commit / abort
    def _final_mode(self, t: _Target) -> None:
        if t.old is not None:
            os.chmod(t.tmp, stat.S_IMODE(t.old.st_mode))
            if os.geteuid() == 0 and (t.old.st_uid, t.old.st_gid) != (0, 0):
                with contextlib.suppress(OSError):
                    os.chown(t.tmp, t.old.st_uid, t.old.st_gid)
        else:
            os.chmod(t.tmp, (0o777 if t.is_dir else 0o666) & ~_umask())

    def commit(self) -> None:
        """Rename every written temporary into place (SIGTERM is held off meanwhile); undo on failure."""
        if self._done:
            return
        blocked = _block_sigterm()
        done: list[tuple[_Target, str | None]] = []  # (target, what the old content became)
        try:
            for t in self._targets:
                if not t.written:
                    continue
                if not os.path.lexists(t.tmp) or (not t.is_dir and os.path.getsize(t.tmp) == 0):
                    raise InputError(f"cannot write {t.what} {file_label(t.shown)}: the writer produced no data")
                self._final_mode(t)
                if not t.is_dir:
                    backup = None
                    if t.old is not None:
                        backup = os.path.join(os.path.dirname(t.dest), _tmp_name(os.path.basename(t.dest), "old-"))
                        try:
                            os.link(t.dest, backup)
                        except OSError:
                            backup = None
                    os.replace(t.tmp, t.dest)
                    done.append((t, backup))
                elif t.old is not None:
                    if not _exchange(t.tmp, t.dest):
                        aside = os.path.join(os.path.dirname(t.dest), _tmp_name(os.path.basename(t.dest), "old-"))
                        os.rename(t.dest, aside)
                        os.rename(t.tmp, t.dest)
                        t.tmp = aside
                    done.append((t, t.tmp))  # the old directory now sits at t.tmp
                else:
                    os.rename(t.tmp, t.dest)
                    done.append((t, None))
        except BaseException as e:
            _undo(done)
            self._done = True
            self._cleanup()
            _unblock_sigterm(blocked)
            if isinstance(e, OSError):
                raise InputError(f"cannot write the outputs: {e.strerror or e} ({e.filename}); none was changed") from e
            raise
        self._done = True
        for t, old in done:
            if old is not None:
                _remove(old)
        _unblock_sigterm(blocked)

    def abort(self) -> None:
        """Remove every temporary (and directories made by :meth:`output_dir`); outputs stay as they were."""
        self._done = True
        self._cleanup()

    def _cleanup(self) -> None:
        for t in self._targets:
            if t.tmp != t.dest:
                _remove(t.tmp)
        for d in reversed(self._made_dirs):
            with contextlib.suppress(OSError):
                os.rmdir(d)


def _remove(p: str) -> None:
    with contextlib.suppress(OSError):
        if os.path.isdir(p) and not os.path.islink(p):
            shutil.rmtree(p)
        elif os.path.lexists(p):
            os.unlink(p)


def _undo(done) -> None:
    for t, old in reversed(done):
        with contextlib.suppress(OSError):
            if not t.is_dir:
                if old is not None:
                    os.replace(old, t.dest)
                else:
                    os.unlink(t.dest)
            elif old is not None:
                if not _exchange(old, t.dest):
                    shutil.rmtree(t.dest)
                    os.rename(old, t.dest)
            else:
                os.rename(t.dest, t.tmp)


def _check_dump_dir(real: str, shown: str, what: str) -> None:
    """An existing directory output may hold nothing but a stage dump (its index and the files it lists)."""
    names = set(os.listdir(real))
    if not names:
        return
    index = os.path.join(real, "stages.json")
    allowed = {"stages.json"}
    if os.path.isfile(index):
        d = read_json(index, what="stage index")
        stages = d.get("stages", {}) if isinstance(d, dict) else {}
        allowed |= {e["file"] for e in stages.values() if isinstance(e, dict) and isinstance(e.get("file"), str)}
    extra = sorted(n for n in names - allowed if not _TMP_RE.match(n))
    if extra:
        raise InputError(
            f"cannot write {what} {file_label(shown)}: it holds files that are not part of a stage dump "
            f"({', '.join(extra[:3])}{', ...' if len(extra) > 3 else ''}); it is replaced as a whole, so "
            "give a new or empty directory"
        )


def _block_sigterm() -> bool:
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    return True


def _unblock_sigterm(blocked: bool) -> None:
    if blocked:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})


def _on_sigterm(signum, frame):
    raise Terminated(128 + signal.SIGTERM)


@keyword_only_options
@contextlib.contextmanager
def output_transaction(*, inputs: Iterable = ()):
    """Open the output transaction of one run (or join the one already open in this context).

    Every output written inside goes to a temporary ``.hbao-ref-tmp-<pid>@<host>-<hex>-<name>`` next to
    its destination; on leaving the block without an exception they are all renamed into place,
    otherwise all removed. While the outermost transaction is open in the main thread, SIGTERM
    raises :class:`Terminated` (so the temporaries are removed) and is then handed on to the
    handler it replaced (by default: the process ends by SIGTERM).

    Parameters
    ----------
    inputs : iterable of str or os.PathLike
        Files (or directories) the run reads; no output may be one of them.

    Yields
    ------
    OutputTransaction
    """
    outer = _CURRENT.get()
    if outer is not None:
        for p in inputs:
            outer.add_input(p)
        yield outer
        return
    tx = OutputTransaction()
    for p in inputs:
        tx.add_input(p)
    token = _CURRENT.set(tx)
    old = None
    if threading.current_thread() is threading.main_thread():
        cur = signal.getsignal(signal.SIGTERM)
        if cur is not signal.SIG_IGN and cur is not None:
            old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield tx
        tx.commit()
    except BaseException as e:
        tx.abort()
        if old is not None and isinstance(e, Terminated):
            signal.signal(signal.SIGTERM, old)
            old = None
            signal.raise_signal(signal.SIGTERM)  # the default action ends the process here
        raise
    finally:
        _CURRENT.reset(token)
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def atomic_write(path, write: Callable[[str], None], what: str) -> Path:
    """Call ``write(tmp)`` for the temporary of ``path`` in the open output transaction (or a new one).

    The destination is replaced only when the transaction commits; on any exception nothing is.
    """
    path = Path(os.fspath(path))
    with output_transaction() as tx:
        tmp = tx.temp_for(path, what=what)
        try:
            write(str(tmp))
        except InputError:
            raise
        except (OSError, RuntimeError, TypeError, ValueError) as e:
            raise InputError(f"cannot write {what} {file_label(path)}: {e}") from e
        if not os.path.isfile(tmp) or os.path.getsize(tmp) == 0:
            raise InputError(f"cannot write {what} {file_label(path)}: the writer produced no data")
    return path
