"""Files as files: input checks, format sniffing, input specs, size limits, JSON files.

Part of :mod:`hbao_ref.io` (``docs/io.md``): everything here is about the file, not its pixels.
:class:`InputError` is the one error every reader and writer of the package raises. Outputs
(atomic, all or nothing) are :mod:`._outputs`.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable
from pathlib import Path

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


#: The core's hard limit on the number of pixels of one image (``hbao_ref.estimator.prepare``).
MAX_PIXELS = 2**31 - 1
#: Peak working memory of ``render`` per pixel, rounded up: measured 427 bytes/pixel with
#: tracemalloc on the 320 x 240 bundled scenes (``docs/stability.md``, "Files"). An image whose
#: ``pixels * BYTES_PER_PIXEL`` exceeds the machine's physical memory is rejected before its pixels
#: are read, instead of failing later with a MemoryError (or being killed) half-way through.
BYTES_PER_PIXEL = 512


def _physical_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None


def _check_image_size(rows: int, cols: int, what: str, where: str) -> None:
    """InputError if an image of ``rows x cols`` pixels is too large to process (see MAX_PIXELS)."""
    n = int(rows) * int(cols)
    if n > MAX_PIXELS:
        raise InputError(
            f"{what} {where}: image is {cols}x{rows} (W x H) = {n} pixels, too large: at most {MAX_PIXELS} are supported"
        )
    mem = _physical_memory()
    if mem is not None and n * BYTES_PER_PIXEL > mem:
        raise InputError(
            f"{what} {where}: image is {cols}x{rows} (W x H) = {n} pixels, too large to process in memory "
            f"(needs about {n * BYTES_PER_PIXEL / 2**30:.1f} GiB, this machine has {mem / 2**30:.1f} GiB)"
        )


class InputError(ValueError):
    """A file or parameter that hbao-ref cannot use.

    The message names the file and the channel, or the parameter. A command
    line front end maps it to exit status 2.
    """


@contextlib.contextmanager
def _input_error(prefix: str = ""):
    """The one place io turns a ``ValueError`` of :mod:`hbao_ref._validate` into its :class:`InputError`
    (the message, which names the parameter, after ``prefix``: the file, for a value read from one)."""
    try:
        yield
    except InputError:
        raise
    except ValueError as e:
        raise InputError(f"{prefix}{e}") from None


def _where(path, channel=None) -> str:
    s = f"'{path}'"
    if channel is not None:
        s += f", channel {channel!r}" if isinstance(channel, str) else f", channels {', '.join(map(repr, channel))}"
    return s


# =============================================================================================
# JSON files
# =============================================================================================

#: Integers longer than this (in digits) are refused in JSON files: beyond float64's range (1.8e308).
JSON_MAX_DIGITS = 309


def _parse_int(s: str) -> int:
    digits = len(s.lstrip("-"))
    if digits > JSON_MAX_DIGITS:
        raise ValueError(f"an integer with {digits} digits (at most {JSON_MAX_DIGITS} are accepted)")
    return int(s)


def read_json(path, *, what: str = "JSON file"):
    """Read a JSON file; every failure (missing, empty, undecodable, malformed, nested too deeply,
    an integer too long) is an :class:`InputError` naming ``what`` and the file."""
    path = _check_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{what} {_where(path)}: cannot be read: {e}") from None
    if not text.strip():
        raise InputError(f"{what} {_where(path)}: empty file")
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as e:
        raise InputError(f"{what} {_where(path)}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise InputError(f"{what} {_where(path)}: JSON nested too deeply") from None
    except (ValueError, OverflowError, MemoryError) as e:
        raise InputError(f"{what} {_where(path)}: unusable JSON: {e}") from None


# =============================================================================================
# Sniffing and spec parsing
# =============================================================================================


def _check_file(path, what: str) -> Path:
    path = Path(os.fspath(path))
    if not path.exists():
        raise InputError(f"{what} {_where(path)}: no such file")
    if not path.is_file():
        raise InputError(f"{what} {_where(path)}: not a regular file")
    try:
        size = path.stat().st_size
    except OSError as e:  # pragma: no cover - race
        raise InputError(f"{what} {_where(path)}: {e.strerror or e}") from e
    if size == 0:
        raise InputError(f"{what} {_where(path)}: empty file")
    return path


def _sniff(path: Path, what: str) -> str:
    """``'exr'``, ``'png'`` or ``'tiff'`` from the file's first bytes (not its name)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as e:
        raise InputError(f"{what} {_where(path)}: cannot read: {e.strerror or e}") from e
    if head[:4] == _EXR_MAGIC:
        return "exr"
    if head == _PNG_MAGIC:
        return "png"
    if head[:4] in _TIFF_MAGICS:
        return "tiff"
    hint = ""
    if path.suffix.lower() == ".exr":
        hint = " (the name ends in .exr but the content does not start with the OpenEXR magic number)"
    raise InputError(f"{what} {_where(path)}: not an OpenEXR, PNG or TIFF file{hint}")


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


def _exr_names_quiet(path: str) -> list[str] | None:
    from .exr import _exr_channels

    try:
        if Path(path).is_file() and _sniff(Path(path), "file") == "exr":
            return list(_exr_channels(Path(path), header_only=True))
    except (InputError, OSError):
        return None
    return None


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
        names = _exr_names_quiet(head)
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
