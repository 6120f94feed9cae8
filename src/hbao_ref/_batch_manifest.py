"""The manifest of ``hbao-ref batch`` (docs/batch.md, "Outputs, manifest, resume").

Part of :mod:`hbao_ref.batch`. The manifest is a file of the file contract (docs/stability.md): it is
written only when it is a new file or an existing hbao-ref manifest, recognised by its first line
(:data:`HEADER`; or, in a manifest written before the header existed, an entry), and never when it
is anything else (a user's file, a FIFO, a device, a directory). Its first line is the header, then
one JSON line per finished frame, appended and fsync-ed as soon as the frame is written; a torn last
line is ignored. It is rewritten only when an entry must change (a torn line or a superseded entry
to drop), so a no-op re-run touches no file. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

from ._batch_frames import sha256_file

#: The first line of every manifest: what the file is, so that no other file is taken for one.
HEADER = {"hbao-ref": "batch manifest", "version": 1}
_HEADER_LINE = json.dumps(HEADER, sort_keys=True)
#: Keys of an entry (a manifest without the header line starts with one).
_ENTRY_KEYS = {"frame", "exr", "key", "outputs"}
#: The most bytes read of a first line to recognise a manifest.
_FIRST_LINE_MAX = 1 << 16


def file_kind(mode: int) -> str:
    """What a non-regular file is, for messages (\"a FIFO\", \"a directory\", ...)."""
    for test, s in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                    (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return s
    return "not a regular file"


def _parse(line: bytes):
    """A JSON line, or None when it is not one (malformed, not UTF-8, nested too deeply)."""
    try:
        return json.loads(line)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None


def _is_entry(e) -> bool:
    return isinstance(e, dict) and isinstance(e.get("exr"), str) and isinstance(e.get("outputs"), dict)


def check_manifest(path, what: str = "--manifest") -> bool:
    """Refuse (``ValueError`` naming ``what`` and the file) a manifest path that is not a new file or an
    existing hbao-ref manifest; a symlink is judged by its target (and written through). True if it exists.

    Nothing is opened but a regular file, so a FIFO never blocks.
    """
    shown = os.fspath(path)
    real = os.path.realpath(shown)
    if not os.path.lexists(real):
        return False  # a new file (or a dangling link, which creates its target as the shell's > does)
    try:
        st = os.stat(real)
    except OSError as e:
        raise ValueError(f"{what} '{shown}': {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what} '{shown}': it is {file_kind(st.st_mode)}, not an hbao-ref manifest; refusing to "
                         "touch it (give a new file)")
    try:
        with open(real, "rb") as f:
            first = f.read(_FIRST_LINE_MAX).split(b"\n", 1)[0]
    except OSError as e:
        raise ValueError(f"{what} '{shown}': {e.strerror or e}") from None
    e = _parse(first)
    if e == HEADER or (_is_entry(e) and _ENTRY_KEYS <= set(e)):
        return True
    raise ValueError(f"{what} '{shown}': it exists and is not an hbao-ref manifest (its first line is not "
                     f"{_HEADER_LINE}); refusing to overwrite it (give a new file, or remove it)")


def read_manifest(path: Path, what: str = "--manifest") -> tuple[dict, bool]:
    """``(entries, rewrite)``: entries by output EXR (relative to the manifest's directory), later lines
    winning; ``rewrite`` when the file holds something an append cannot fix (a torn last line, a
    superseded entry), so that it must be rewritten before anything is appended.

    A line that is not an entry anywhere but last (nested too deeply, malformed) raises ``ValueError``
    naming the manifest and the line: a torn line can only be the last.
    """
    entries = {}
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return entries, False
    lines = data.split(b"\n")
    torn = lines[-1] != b""  # no final newline: the last line was cut short
    if not torn:
        lines = lines[:-1]
    rewrite = torn
    for n, line in enumerate(lines, 1):
        e = _parse(line)
        if n == 1 and e == HEADER:
            continue
        if not _is_entry(e):
            if n == len(lines) and torn:
                continue
            raise ValueError(f"{what} '{os.fspath(path)}': line {n} is not a manifest entry; the file is damaged "
                             "(remove the line, or the file to recompute every frame)")
        if e["exr"] in entries:
            rewrite = True  # superseded: the rewrite keeps the last
        entries[e["exr"]] = e
    return entries, rewrite


def rewrite_manifest(path: Path, entries: dict) -> None:
    """Replace the manifest (through the output transaction: atomic, symlinks written through) by the header
    and ``entries``."""
    from .io import atomic_write

    text = _HEADER_LINE + "\n" + "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries.values())

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    atomic_write(path, write, "manifest")


def append_manifest(path: Path, entry: dict) -> None:
    """Append ``entry`` (fsync-ed); a new manifest gets the header first, in the same write."""
    line = (json.dumps(entry, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
    try:
        if os.fstat(fd).st_size == 0:
            line = (_HEADER_LINE + "\n").encode() + line
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def rel(path, base: Path) -> str:
    return os.path.relpath(os.path.abspath(path), os.path.abspath(base))


def outputs_unchanged(entry: dict, base: Path) -> bool:
    for rel, digest in entry["outputs"].items():
        p = base / rel
        try:
            if not p.is_file() or sha256_file(p) != digest:
                return False
        except OSError:
            return False
    return True
