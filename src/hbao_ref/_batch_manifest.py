"""The manifest of ``hbao-ref batch`` (docs/batch.md, "Outputs, manifest, resume").

Part of :mod:`hbao_ref.batch`. One JSON line per finished frame, appended and fsync-ed as soon as the
frame is written; a torn last line is ignored. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ._batch_frames import sha256_file

# ----------------------------------------------------------------------------- manifest

def read_manifest(path: Path) -> dict:
    """Entries by output EXR (relative to the manifest's directory); later lines win, torn lines are ignored."""
    entries = {}
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return entries
    for line in data.split(b"\n"):
        try:
            e = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(e, dict) and isinstance(e.get("exr"), str) and isinstance(e.get("outputs"), dict):
            entries[e["exr"]] = e
    return entries


def rewrite_manifest(path: Path, entries: dict) -> None:
    from .io import atomic_write

    text = "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries.values())

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    if not entries:
        if path.exists():
            path.unlink()
        return
    atomic_write(path, write, "manifest")


def append_manifest(path: Path, entry: dict) -> None:
    line = (json.dumps(entry, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
    try:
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
