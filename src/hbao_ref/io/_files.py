"""Files as files: input checks, format sniffing, size limits, JSON files; the checks of arrays given to io.

Part of :mod:`hbao_ref.io` (``docs/io.md``): everything here is about the file, not its pixels.
:class:`InputError` is the one error every reader and writer of the package raises. Outputs
(atomic, all or nothing) are :mod:`._outputs`.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np

from .._validate import is_real_dtype

EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


#: The core's hard limit on the number of pixels of one image (``hbao_ref.estimator.prepare``).
MAX_PIXELS = 2**31 - 1
#: Peak working memory of ``render`` per pixel, rounded up: measured 427 bytes/pixel with
#: tracemalloc on the 320 x 240 bundled scenes (``docs/stability.md``, "Files"). An image whose
#: ``pixels * BYTES_PER_PIXEL`` exceeds the machine's physical memory is rejected before its pixels
#: are read, instead of failing later with a MemoryError (or being killed) half-way through.
BYTES_PER_PIXEL = 512


def physical_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None


def check_image_size(rows: int, cols: int, what: str, where: str) -> None:
    """InputError if an image of ``rows x cols`` pixels is too large to process (see MAX_PIXELS)."""
    n = int(rows) * int(cols)
    if n > MAX_PIXELS:
        raise InputError(
            f"{what} {where}: image is {cols}x{rows} (W x H) = {n} pixels, too large: at most {MAX_PIXELS} are supported"
        )
    mem = physical_memory()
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
def input_error(prefix: str = ""):
    """The one place io turns a ``ValueError`` of :mod:`hbao_ref._validate` into its :class:`InputError`
    (the message, which names the parameter, after ``prefix``: the file, for a value read from one)."""
    try:
        yield
    except InputError:
        raise
    except ValueError as e:
        raise InputError(f"{prefix}{e}") from None


_input_error = input_error  # the name hbao_ref.comparison imports (kept until it imports input_error)


def file_label(path, channel=None) -> str:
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
    path = check_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{what} {file_label(path)}: cannot be read: {e}") from None
    if not text.strip():
        raise InputError(f"{what} {file_label(path)}: empty file")
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as e:
        raise InputError(f"{what} {file_label(path)}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise InputError(f"{what} {file_label(path)}: JSON nested too deeply") from None
    except (ValueError, OverflowError, MemoryError) as e:
        raise InputError(f"{what} {file_label(path)}: unusable JSON: {e}") from None


# =============================================================================================
# Sniffing and spec parsing
# =============================================================================================


def check_file(path, what: str) -> Path:
    path = Path(os.fspath(path))
    if not path.exists():
        raise InputError(f"{what} {file_label(path)}: no such file")
    if not path.is_file():
        raise InputError(f"{what} {file_label(path)}: not a regular file")
    try:
        size = path.stat().st_size
    except OSError as e:  # pragma: no cover - race
        raise InputError(f"{what} {file_label(path)}: {e.strerror or e}") from e
    if size == 0:
        raise InputError(f"{what} {file_label(path)}: empty file")
    return path


def sniff_format(path: Path, what: str) -> str:
    """``'exr'``, ``'png'`` or ``'tiff'`` from the file's first bytes (not its name)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as e:
        raise InputError(f"{what} {file_label(path)}: cannot read: {e.strerror or e}") from e
    if head[:4] == EXR_MAGIC:
        return "exr"
    if head == _PNG_MAGIC:
        return "png"
    if head[:4] in _TIFF_MAGICS:
        return "tiff"
    hint = ""
    if path.suffix.lower() == ".exr":
        hint = " (the name ends in .exr but the content does not start with the OpenEXR magic number)"
    raise InputError(f"{what} {file_label(path)}: not an OpenEXR, PNG or TIFF file{hint}")


# Checks of arrays and matrices given to io (shared by the encodings, the camera files and the readers)


def check_encoding(encoding, allowed, what):
    """``encoding`` must be one of ``allowed`` (the message names ``what``'s encoding)."""
    if encoding not in allowed:
        raise InputError(f"{what} encoding must be one of {', '.join(allowed)}; got {encoding!r}")


def check_matrix(name, m, shape=(4, 4)) -> np.ndarray:
    """``m`` as a finite float64 matrix of ``shape`` (the message names ``name``)."""
    try:
        a = np.array(m, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a {shape[0]}x{shape[1]} matrix of numbers") from None
    if a.shape != shape:
        raise InputError(f"{name} must be a {shape[0]}x{shape[1]} matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite")
    return a


def camera_to_world_matrix(m, name="camera_to_world") -> np.ndarray:
    """``m`` as a 4x4 camera-to-world matrix: finite, last row ``(0, 0, 0, 1)``, a regular 3x3 part."""
    M = check_matrix(name, m)
    if not np.allclose(M[3], [0, 0, 0, 1], atol=1e-6):
        raise InputError(
            f"{name}: last row must be (0, 0, 0, 1), got {M[3].tolist()} "
            "(it is row-major, like Blender's matrix_world; a transposed matrix has the translation in the last row)"
        )
    R = M[:3, :3]
    det = np.linalg.det(R)
    scale = np.abs(R).max()
    if not np.isfinite(det) or abs(det) <= 1e-12 * max(scale, 1e-300) ** 3:
        raise InputError(f"{name}: the 3x3 part is singular")
    return M


def real_array(a, what: str, *, allow_bool: bool = False) -> np.ndarray:
    """``np.asarray(a)``, which must be real numeric (:func:`hbao_ref._validate.is_real_dtype`; bools with
    ``allow_bool``): io's one check of an array given to it. ``what`` leads the message."""
    try:
        arr = np.asarray(a)
    except Exception:  # ragged nested sequences, objects whose __array__ fails
        raise InputError(f"{what} must be a real numeric array, got {type(a).__name__}") from None
    if not (is_real_dtype(arr.dtype) or (allow_bool and arr.dtype.kind == "b")):
        raise InputError(f"{what} must be a real numeric array, got dtype {arr.dtype}")
    return arr
