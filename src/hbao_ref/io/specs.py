"""Input specs ``FILE`` and ``FILE:CHANNEL`` (``docs/io.md``).

Part of :mod:`hbao_ref.io`. A spec is split at a ``':'`` only when the part before it is a file
and, if the whole spec is a file too, the part after it names channels of that EXR file
(:func:`hbao_ref.io.exr.exr_names_quiet`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ._files import InputError
from .exr import exr_names_quiet

__all__ = ["parse_spec"]


def _split_candidates(spec: str):
    """``(head, tail)`` splits of ``spec`` at each ``':'``, rightmost first, both sides non-empty."""
    out = []
    i = len(spec)
    while True:
        i = spec.rfind(":", 0, i)
        if i <= 0:
            break
        if i < len(spec) - 1:
            out.append((spec[:i], spec[i + 1 :]))
    return out


def parse_spec(spec) -> tuple[Path, str | None]:
    """Split an input spec ``"FILE"`` or ``"FILE:CHANNEL"`` into ``(path, channel)``.

    Parameters
    ----------
    spec : str, os.PathLike or tuple
        A string is parsed; a path-like object is a bare path (never split);
        a ``(path, channel)`` tuple is returned as is (``channel`` may be
        ``None``).

    Returns
    -------
    (Path, str or None)
        ``channel`` is a channel name (depth), a prefix or a comma-separated
        list of three channel names (normals), or ``None`` for automatic
        discovery (``docs/io.md``).

    Notes
    -----
    Paths may contain ``':'``, so the string is split at a ``':'`` (the
    rightmost first) only where the part before it is an existing file and
    either the whole string is not an existing file or the part after it
    names a channel, a channel prefix or a channel list of that file. When no
    split names an existing file the whole string is the path (reading it
    then reports it missing).
    """
    if isinstance(spec, tuple):
        if len(spec) != 2:
            raise InputError(f"input spec {spec!r}: expected (path, channel)")
        p, c = spec
        if c is not None and (not isinstance(c, str) or not c):
            raise InputError(f"input spec {spec!r}: channel must be a non-empty string or None")
        return Path(os.fspath(p)), c
    if isinstance(spec, os.PathLike):
        return Path(os.fspath(spec)), None
    if not isinstance(spec, str) or not spec:
        raise InputError(f"input spec {spec!r}: expected a non-empty file name")
    whole_exists = os.path.isfile(spec)
    for head, tail in _split_candidates(spec):
        if not os.path.isfile(head):
            continue
        if not whole_exists:
            return Path(head), tail
        names = exr_names_quiet(head)
        if names is not None and _names_channel_choice(names, tail):
            return Path(head), tail
    return Path(spec), None


def _names_channel_choice(names: Iterable[str], choice: str) -> bool:
    names = set(names)
    if choice in names:
        return True
    parts = [c.strip() for c in choice.split(",")]
    if len(parts) == 3 and all(p in names for p in parts):
        return True
    return any(n.startswith(choice + ".") for n in names)
