"""Reading and writing images and camera files: the boundary of hbao-ref.

Everything the core does not understand is converted here, once, into the
conventions of ``docs/conventions.md`` (linear eye depth ``d = -Z > 0`` with
background ``+inf``; unit OpenGL eye-space normals facing the camera;
``(row, col)`` images, row 0 at the top). The file formats, the channel
discovery rules, the depth and normal encodings and the camera-file schema are
documented in ``docs/io.md``.

* EXR goes through the official ``OpenEXR`` bindings (``OpenEXR.File``), all
  parts of multipart files included; never through imageio, which without its
  FreeImage binary silently writes a TIFF named ``.exr``.
* PNG and TIFF go through imageio's pillow plugin.
* Every failure caused by a file or a parameter raises :class:`InputError`
  (a ``ValueError``) whose message names the file and the channel or the
  parameter.
* Every write is atomic: the data go to a temporary file in the destination's
  directory which is then ``os.replace``-d onto the destination; on any
  failure the temporary file is removed and an existing destination is left
  untouched.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import secrets
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Camera
from .geometry import view_vectors
from .params import is_real_dtype

__all__ = [
    "InputError",
    "CameraFile",
    "DEPTH_ENCODINGS",
    "NORMAL_ENCODINGS",
    "BLENDER_BACKGROUND",
    "parse_spec",
    "read_exr",
    "write_exr",
    "read_image",
    "find_depth_channel",
    "find_normal_channels",
    "depth_to_linear",
    "linear_to_depth",
    "normals_to_eye",
    "normals_from_eye",
    "orient_normals",
    "read_depth",
    "read_normals",
    "write_ao_exr",
    "write_png",
    "load_camera",
    "save_camera",
]

#: Depth encodings understood by :func:`depth_to_linear` (see ``docs/io.md``).
DEPTH_ENCODINGS = (
    "linear",
    "ray",
    "gl_window",
    "gl_window_reversed",
    "gl_ndc",
    "gl_ndc_reversed",
    "d3d",
    "d3d_reversed",
)

#: Normal encodings understood by :func:`normals_to_eye` (see ``docs/io.md``).
NORMAL_ENCODINGS = (
    "eye_gl",
    "eye_dx",
    "world",
    "packed_eye_gl",
    "packed_eye_dx",
    "packed_world",
)

#: Blender writes this depth for pixels that hit nothing; values ``>=`` it are background.
BLENDER_BACKGROUND = 1e10

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_MIN_NORMAL_LENGTH = 1e-6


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


def _where(path, channel=None) -> str:
    s = f"'{path}'"
    if channel is not None:
        s += f", channel {channel!r}" if isinstance(channel, str) else f", channels {', '.join(map(repr, channel))}"
    return s


# =============================================================================================
# Atomic writes
# =============================================================================================


def _atomic_write(path, write: Callable[[str], None], what: str) -> Path:
    """Call ``write(tmp)`` for a fresh temporary file next to ``path``, then replace ``path`` with it.

    On any exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(os.fspath(path))
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"cannot write {what} {_where(path)}: directory '{parent}' does not exist")
    if path.is_dir():
        raise InputError(f"cannot write {what} {_where(path)}: it is a directory")
    # Keep the real suffix last: writers that pick a format by extension see the right one.
    tmp = parent / f".{path.stem}.{secrets.token_hex(6)}.tmp{path.suffix}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as e:
        raise InputError(f"cannot write {what} {_where(path)}: {e.strerror or e}") from e
    os.close(fd)
    try:
        write(str(tmp))
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise InputError(f"cannot write {what} {_where(path)}: the writer produced no data")
        os.replace(tmp, path)
    except BaseException as e:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        if isinstance(e, InputError):
            raise
        if isinstance(e, (OSError, RuntimeError, TypeError, ValueError)):
            raise InputError(f"cannot write {what} {_where(path)}: {e}") from e
        raise
    return path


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


# =============================================================================================
# EXR
# =============================================================================================


class _NeedMore(Exception):
    pass


def _exr_header_part_count(buf: bytes) -> int:
    """Number of part headers in an EXR file's raw header bytes (``_NeedMore`` if cut short)."""
    if len(buf) < 8:
        raise _NeedMore
    version = int.from_bytes(buf[4:8], "little")
    multipart = bool(version & 0x1000)
    pos = 8

    def cstring(p):
        end = buf.find(b"\x00", p)
        if end < 0:
            raise _NeedMore
        return buf[p:end], end + 1

    count = 0
    while True:
        if pos >= len(buf):
            raise _NeedMore
        if multipart and buf[pos] == 0:  # an empty header ends the header list
            return count
        # one header: attributes until a lone NUL
        while True:
            name, pos = cstring(pos)
            if not name:
                break
            _type, pos = cstring(pos)
            if pos + 4 > len(buf):
                raise _NeedMore
            size = int.from_bytes(buf[pos : pos + 4], "little", signed=True)
            if size < 0:
                raise ValueError("negative attribute size")
            pos += 4 + size
            if pos > len(buf):
                raise _NeedMore
        count += 1
        if not multipart:
            return count


def _exr_expected_parts(path: Path) -> int:
    size = path.stat().st_size
    n = 1 << 16
    with open(path, "rb") as f:
        while True:
            f.seek(0)
            buf = f.read(n)
            try:
                return _exr_header_part_count(buf)
            except _NeedMore:
                if len(buf) >= size:
                    raise InputError(f"EXR file {_where(path)}: truncated (the header is cut short)") from None
                n *= 4
            except ValueError as e:
                raise InputError(f"EXR file {_where(path)}: corrupt header ({e})") from None


@dataclass(frozen=True)
class _ExrChannel:
    name: str  # the key it is known by in this file (see docs/io.md)
    raw: str  # the channel name stored in its part
    part: int
    part_name: str
    pixels: np.ndarray | None
    sampling: tuple[int, int]
    data_window: tuple[tuple[int, int], tuple[int, int]]
    display_window: tuple[tuple[int, int], tuple[int, int]]

    def aliases(self) -> set[str]:
        a = {self.name, self.raw}
        if self.part_name:
            a.add(f"{self.part_name}.{self.raw}")
        return a


def _box(b) -> tuple[tuple[int, int], tuple[int, int]]:
    lo, hi = b
    return (int(lo[0]), int(lo[1])), (int(hi[0]), int(hi[1]))


def _exr_channels(path: Path, *, header_only: bool = False) -> dict[str, _ExrChannel]:
    """All channels of all parts of an EXR file, keyed by their names in this file."""
    import OpenEXR

    path = _check_file(path, "EXR file")
    if _sniff(path, "EXR file") != "exr":
        raise InputError(f"EXR file {_where(path)}: not an OpenEXR file")
    expected = _exr_expected_parts(path)
    # The bindings print "Warning: Exception raised reading pixel data ..." on sys.stdout (and
    # may then return a File with no parts): capture it and make it part of the error.
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter):
            f = OpenEXR.File(str(path), separate_channels=True, header_only=header_only)
            parts = list(f.parts)
    except Exception as e:  # the bindings raise RuntimeError / ValueError for corrupt files
        raise InputError(f"EXR file {_where(path)}: cannot be read (truncated or corrupt?): {e}") from e
    said = " ".join(chatter.getvalue().split())
    if said:
        raise InputError(f"EXR file {_where(path)}: truncated or corrupt: {said}")
    if len(parts) != expected:
        raise InputError(
            f"EXR file {_where(path)}: truncated or corrupt: its header lists {expected} part(s) "
            f"but only {len(parts)} could be read"
        )
    raw_parts = []
    for i, p in enumerate(parts):
        try:
            hdr = p.header
            pname = p.name() or ""
            storage = hdr.get("type")
            if storage is not None and "deep" in str(storage).lower():
                raise InputError(f"EXR file {_where(path)}: part {i} ({pname!r}) is a deep image, which is not supported")
            dw = _box(hdr["dataWindow"])
            disp = _box(hdr.get("displayWindow", hdr["dataWindow"]))
            chans = []
            if header_only:
                for c in hdr["channels"]:
                    chans.append((c.name, None, (int(c.xSampling), int(c.ySampling))))
            else:
                for key, c in p.channels.items():
                    chans.append((key, c.pixels, (int(c.xSampling), int(c.ySampling))))
        except InputError:
            raise
        except Exception as e:
            raise InputError(f"EXR file {_where(path)}: part {i} cannot be read (truncated or corrupt?): {e}") from e
        raw_parts.append((pname, dw, disp, chans))

    # Keys: a channel keeps its stored name, unless some stored name occurs in more than one part;
    # then every channel of every part is qualified as "<part name>.<channel>" (unless it already
    # starts with its part's name), so that a group such as X/Y/Z stays together.
    seen: set[str] = set()
    collide = False
    for _, _, _, chans in raw_parts:
        names_here = {raw for raw, _, _ in chans}
        collide |= bool(seen & names_here)
        seen |= names_here
    out: dict[str, _ExrChannel] = {}
    for i, (pname, dw, disp, chans) in enumerate(raw_parts):
        for raw, pix, samp in chans:
            key = raw
            if collide and not (pname and raw.startswith(pname + ".")):
                if not pname:
                    raise InputError(
                        f"EXR file {_where(path)}: channel names repeat across parts and part {i} has no name"
                    )
                key = f"{pname}.{raw}"
            if key in out:
                raise InputError(f"EXR file {_where(path)}: channel name {key!r} occurs twice (duplicate part names?)")
            out[key] = _ExrChannel(key, raw, i, pname, pix, samp, dw, disp)
    return out


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of every part of an OpenEXR file.

    Parameters
    ----------
    path : str or os.PathLike
        The file. Its content decides the format, not its name.

    Returns
    -------
    dict of str to ndarray
        Channel name -> ``(rows, cols)`` array of the data window, in the
        stored type (``float16`` for half, ``float32`` for float, ``uint32``).
        Row 0 is the top row (``docs/conventions.md``). A channel keeps its
        stored name unless some name occurs in more than one part; then every
        channel of every part is named ``"<part name>.<channel>"`` (a name
        that already starts with its part's name is kept) (``docs/io.md``).

    Raises
    ------
    InputError
        Missing, empty, truncated, corrupt or non-EXR file; deep images.
    """
    return {k: c.pixels for k, c in _exr_channels(Path(os.fspath(path))).items()}


def _as_exr_array(name, a, path, dtype):
    arr = np.asarray(a)
    if not is_real_dtype(arr.dtype):
        raise InputError(f"cannot write EXR {_where(path, name)}: expected a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or 0 in arr.shape:
        raise InputError(f"cannot write EXR {_where(path, name)}: expected a non-empty 2-D (rows, cols) array, got shape {arr.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(arr, dtype=dtype)


def write_exr(path, channels: Mapping[str, np.ndarray], *, half: bool = False) -> None:
    """Write a single-part scanline OpenEXR file (ZIP compression), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination. Written through a temporary file in the same directory
        and ``os.replace``; on failure nothing is left behind and an existing
        file is untouched.
    channels : mapping of str to array_like
        Channel name -> ``(rows, cols)`` real array, all the same shape, row 0
        at the top (``docs/conventions.md``). Non-finite values are written
        as they are.
    half : bool
        Store ``float16`` (values beyond +/-65504 become +/-inf) instead of
        ``float32``.

    Raises
    ------
    InputError
        Empty mapping, bad names, wrong shapes or dtypes, unwritable path.
    """
    import OpenEXR

    path = Path(os.fspath(path))
    if not isinstance(channels, Mapping) or not channels:
        raise InputError(f"cannot write EXR {_where(path)}: expected a non-empty mapping of channel names to arrays")
    dtype = np.float16 if half else np.float32
    arrays = {}
    shape = None
    for name, a in channels.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"cannot write EXR {_where(path)}: channel names must be non-empty strings, got {name!r}")
        arr = _as_exr_array(name, a, path, dtype)
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise InputError(
                f"cannot write EXR {_where(path, name)}: shape {arr.shape} differs from the other channels' {shape}"
            )
        arrays[name] = arr

    def write(tmp):
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, arrays).write(tmp)

    _atomic_write(path, write, "EXR")


# =============================================================================================
# Channel discovery
# =============================================================================================

_DEPTH_RULES = "'Z', 'depth', '<prefix>.Depth.Z' or 'depth.Z' (any case for 'depth'), then a lone 'Y' or 'R'"
_NORMAL_RULES = "'<prefix>.X/Y/Z' with the prefix ending in 'N', 'Normal' or 'Normals' (any case), then 'R,G,B'"
_XYZ_SETS = (("X", "Y", "Z"), ("x", "y", "z"), ("R", "G", "B"), ("r", "g", "b"))


def _ambiguous(kind, where, cands, spec_hint):
    listed = ", ".join(cands)
    return InputError(
        f"{kind} in {where}: ambiguous, candidates {listed}; choose one with '{spec_hint}:CHANNEL'"
    )


def find_depth_channel(names: Iterable[str], *, source: str = "file") -> str:
    """Pick the depth channel among channel names (rules in ``docs/io.md``).

    Tier 1: ``Z``, ``depth``, ``depth.Z`` and ``<anything>.Depth.Z``
    (``depth`` in any case; Blender writes ``ViewLayer.Depth.Z``). Tier 2,
    only when tier 1 is empty: a top-level ``Y``, or a top-level ``R`` in a
    file without top-level ``G`` and ``B``. More than one candidate in the
    first non-empty tier is an error listing them.

    Parameters
    ----------
    names : iterable of str
        Channel names (as :func:`read_exr` gives them).
    source : str
        The file, for messages.

    Raises
    ------
    InputError
        No candidate or several.
    """
    names = list(names)
    tier1 = []
    for n in names:
        comps = n.split(".")
        if len(comps) == 1:
            hit = comps[0] in ("Z", "z") or comps[0].lower() == "depth"
        else:
            hit = comps[-1] in ("Z", "z") and comps[-2].lower() == "depth"
        if hit:
            tier1.append(n)
    tier2 = []
    if not tier1:
        top = set(names)
        if "Y" in top:
            tier2.append("Y")
        if "R" in top and not ("G" in top or "B" in top):
            tier2.append("R")
    for tier in (tier1, tier2):
        if len(tier) == 1:
            return tier[0]
        if len(tier) > 1:
            raise _ambiguous("depth channel", f"'{source}'", sorted(tier), source)
    raise InputError(
        f"depth channel in '{source}': none found (looked for {_DEPTH_RULES}); "
        f"channels: {', '.join(sorted(names)) or '(none)'}; choose one with '{source}:CHANNEL'"
    )


def _groups_for_prefix(names: set[str], prefix: str) -> list[tuple[str, str, str]]:
    out = []
    for s in _XYZ_SETS:
        trio = tuple(f"{prefix}.{c}" for c in s)
        if all(t in names for t in trio):
            out.append(trio)
    return out


def find_normal_channels(names: Iterable[str], *, source: str = "file") -> tuple[str, str, str]:
    """Pick the three normal channels (x, y, z) among channel names (rules in ``docs/io.md``).

    Tier 1: ``<prefix>.X``, ``.Y``, ``.Z`` (or ``.R/.G/.B``, or lower case)
    where the prefix's last component is ``N``, ``Normal`` or ``Normals`` in
    any case (``N.X``, ``Normal.X``, Blender's ``ViewLayer.Normal.X``). Tier
    2, only when tier 1 is empty: top-level ``R``, ``G``, ``B``. More than one
    candidate group in the first non-empty tier is an error listing them.

    Raises
    ------
    InputError
        No candidate group or several.
    """
    names = list(names)
    nset = set(names)
    prefixes = sorted({n.rsplit(".", 1)[0] for n in names if "." in n})
    tier1 = []
    for p in prefixes:
        if p.split(".")[-1].lower() in ("n", "normal", "normals"):
            tier1.extend(_groups_for_prefix(nset, p))
    tier2 = [("R", "G", "B")] if not tier1 and {"R", "G", "B"} <= nset else []
    for tier in (tier1, tier2):
        if len(tier) == 1:
            return tier[0]
        if len(tier) > 1:
            raise _ambiguous("normal channels", f"'{source}'", [",".join(t) for t in tier], source)
    raise InputError(
        f"normal channels in '{source}': none found (looked for {_NORMAL_RULES}); "
        f"channels: {', '.join(sorted(names)) or '(none)'}; choose with '{source}:PREFIX' or '{source}:X,Y,Z'"
    )


def _lookup(chans: dict[str, _ExrChannel], name: str, path: Path, kind: str) -> _ExrChannel:
    if name in chans:
        return chans[name]
    hits = [c for c in chans.values() if name in c.aliases()]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise _ambiguous(kind, _where(path, name), sorted(c.name for c in hits), str(path))
    raise InputError(f"{kind} {_where(path, name)}: no such channel; channels: {', '.join(sorted(chans))}")


def _resolve_normal_choice(chans, choice: str, path: Path) -> tuple[str, str, str]:
    parts = [c.strip() for c in choice.split(",")]
    if len(parts) == 3:
        return tuple(_lookup(chans, p, path, "normal channel").name for p in parts)
    if len(parts) != 1:
        raise InputError(
            f"normal channels {_where(path, choice)}: expected a prefix or three comma-separated channel names"
        )
    aliases: dict[str, str] = {}
    for c in chans.values():
        for a in c.aliases():
            aliases.setdefault(a, c.name)
    groups = _groups_for_prefix(set(aliases), choice)
    if len(groups) > 1:
        raise _ambiguous("normal channels", _where(path, choice), [",".join(g) for g in groups], str(path))
    if not groups:
        raise InputError(
            f"normal channels {_where(path, choice)}: no channels {choice}.X/Y/Z or {choice}.R/G/B; "
            f"channels: {', '.join(sorted(chans))}"
        )
    return tuple(aliases[g] for g in groups[0])


# =============================================================================================
# Generic image reading (EXR / PNG / TIFF)
# =============================================================================================


def _read_pillow(path: Path, what: str) -> np.ndarray:
    import imageio.v3 as iio

    try:
        # The size is in the header: checked before decoding (docs/stability.md, "Files").
        from PIL import Image

        with Image.open(path) as im:
            cols, rows = im.size
    except Exception as e:
        raise InputError(f"{what} {_where(path)}: cannot be read (truncated or corrupt?): {e}") from e
    _check_image_size(rows, cols, what, _where(path))
    try:
        a = np.asarray(iio.imread(path, plugin="pillow", index=0))
    except MemoryError:
        raise InputError(f"{what} {_where(path)}: too large to read into memory") from None
    except Exception as e:
        raise InputError(f"{what} {_where(path)}: cannot be read (truncated or corrupt?): {e}") from e
    if a.ndim not in (2, 3) or 0 in a.shape:
        raise InputError(f"{what} {_where(path)}: unexpected image shape {a.shape}")
    return a


def _unorm(a: np.ndarray, path: Path, what: str) -> tuple[np.ndarray, bool]:
    """Float64 values; integers are UNORM-normalised to [0, 1]. Returns (values, was_integer)."""
    if a.dtype == bool:
        raise InputError(f"{what} {_where(path)}: boolean image")
    if a.dtype in (np.uint8, np.uint16):
        return a.astype(np.float64) / np.iinfo(a.dtype).max, True
    if np.issubdtype(a.dtype, np.floating):
        return a.astype(np.float64), False
    raise InputError(f"{what} {_where(path)}: unsupported pixel type {a.dtype} (use float, uint8 or uint16)")


def read_image(spec, *, kind: str = "depth") -> tuple[np.ndarray, str, bool]:
    """Read the depth (``(H, W)``) or normal (``(H, W, 3)``) samples named by ``spec``, unconverted.

    Parameters
    ----------
    spec : str, os.PathLike or (path, channel)
        ``"FILE"`` or ``"FILE:CHANNEL"`` (:func:`parse_spec`); channels are
        chosen by the discovery rules of ``docs/io.md`` when not given.
        Channel choices exist only for EXR.
    kind : {"depth", "normals"}

    Returns
    -------
    values : ndarray of float64
        ``(H, W)`` or ``(H, W, 3)``, row 0 at the top. Half and float EXR
        channels are widened; 8/16-bit PNG/TIFF samples are normalised to
        ``[0, 1]`` (``v / 255`` or ``v / 65535``).
    where : str
        ``"'FILE', channel 'NAME'"`` for messages.
    integer : bool
        True when the samples came from an integer (PNG/TIFF) image.
    """
    if kind not in ("depth", "normals"):
        raise InputError(f"kind must be 'depth' or 'normals', got {kind!r}")
    path, choice = parse_spec(spec)
    what = "depth file" if kind == "depth" else "normals file"
    path = _check_file(path, what)
    fmt = _sniff(path, what)
    if fmt == "exr":
        # Robustness (docs/stability.md, "Files"): the size is checked from the header before any
        # pixel is read, and a MemoryError while reading becomes an InputError naming the file.
        for c in _exr_channels(path, header_only=True).values():
            (x0, y0), (x1, y1) = c.data_window
            _check_image_size(y1 - y0 + 1, x1 - x0 + 1, what, _where(path))
        try:
            chans = _exr_channels(path)
        except MemoryError:
            raise InputError(f"{what} {_where(path)}: too large to read into memory") from None
        if kind == "depth":
            name = _lookup(chans, choice, path, "depth channel").name if choice else find_depth_channel(chans, source=str(path))
            names = (name,)
        else:
            names = _resolve_normal_choice(chans, choice, path) if choice else find_normal_channels(chans, source=str(path))
        sel = [chans[n] for n in names]
        where = _where(path, names[0] if len(names) == 1 else names)
        for c in sel:
            if c.sampling != (1, 1):
                raise InputError(f"{what} {_where(path, c.name)}: subsampled channel ({c.sampling}) is not supported")
            if c.data_window != c.display_window:
                raise InputError(
                    f"{what} {_where(path, c.name)}: data window {c.data_window} differs from display window "
                    f"{c.display_window}; crop/pad the image first"
                )
            if c.pixels.dtype.kind != "f":
                raise InputError(f"{what} {_where(path, c.name)}: channel type {c.pixels.dtype} is not half or float")
        if len({c.pixels.shape for c in sel}) > 1:
            raise InputError(f"{what} {where}: channels have different sizes")
        arrays = [c.pixels.astype(np.float64) for c in sel]
        values = arrays[0] if kind == "depth" else np.stack(arrays, axis=-1)
        return values, where, False
    if choice is not None:
        raise InputError(f"{what} {_where(path, choice)}: channel choices are only supported for EXR files")
    raw = _read_pillow(path, what)
    values, integer = _unorm(raw, path, what)
    where = _where(path)
    if kind == "depth":
        if values.ndim == 3:
            c = values[..., : min(3, values.shape[-1])]
            if not np.array_equal(c, np.broadcast_to(c[..., :1], c.shape), equal_nan=True):
                raise InputError(f"{what} {where}: a depth image must be single-channel (or grey), got shape {raw.shape}")
            values = values[..., 0]
    else:
        if values.ndim != 3 or values.shape[-1] not in (3, 4):
            raise InputError(f"{what} {where}: a normal image must be RGB or RGBA, got shape {raw.shape}")
        values = values[..., :3]
    return values, where, integer


# =============================================================================================
# Depth encodings
# =============================================================================================


def _check_encoding(encoding, allowed, what):
    if encoding not in allowed:
        raise InputError(f"{what} encoding must be one of {', '.join(allowed)}; got {encoding!r}")


def _near_far(near, far):
    try:
        n = float(near)
        f = float(far)
    except (TypeError, ValueError):
        raise InputError(f"near/far must be numbers, got near={near!r}, far={far!r}") from None
    if not (math.isfinite(n) and n > 0):
        raise InputError(f"near must be finite and > 0, got {near!r}")
    if math.isnan(f) or not f > n:
        raise InputError(f"far must be > near (or inf), got near={near!r}, far={far!r}")
    return n, f


def _matrix(name, m, shape=(4, 4)) -> np.ndarray:
    try:
        a = np.array(m, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a {shape[0]}x{shape[1]} matrix of numbers") from None
    if a.shape != shape:
        raise InputError(f"{name} must be a {shape[0]}x{shape[1]} matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite")
    return a


@dataclass(frozen=True)
class _ZMap:
    """``z_ndc = -a + b / d`` (perspective) or ``z_ndc = -a d + b`` (orthographic); stored value ``v``:
    ``z_ndc = scale * v + offset``; valid stored values in ``[lo, hi]``, far end at ``far_value``."""

    a: float
    b: float
    ortho: bool
    scale: float
    offset: float
    lo: float
    hi: float
    reversed: bool

    @property
    def far_value(self) -> float:
        return self.lo if self.reversed else self.hi

    @property
    def near_value(self) -> float:
        return self.hi if self.reversed else self.lo


def _zmap(encoding, camera, near, far, projection) -> _ZMap:
    reversed_ = encoding.endswith("_reversed")
    family = encoding[: -len("_reversed")] if reversed_ else encoding
    # NDC range and the stored-value -> NDC map
    if family == "gl_window":
        zlo, zhi, scale, offset, vlo, vhi = -1.0, 1.0, 2.0, -1.0, 0.0, 1.0
    elif family == "gl_ndc":
        zlo, zhi, scale, offset, vlo, vhi = -1.0, 1.0, 1.0, 0.0, -1.0, 1.0
    else:  # d3d
        zlo, zhi, scale, offset, vlo, vhi = 0.0, 1.0, 1.0, 0.0, 0.0, 1.0
    if projection is not None:
        if near is not None or far is not None:
            raise InputError("give either near/far or projection for hardware depth, not both")
        P = _matrix("projection", projection)
        if abs(P[2, 0]) > 1e-12 or abs(P[2, 1]) > 1e-12:
            raise InputError("projection: P[2,0] and P[2,1] must be 0 (oblique near planes are not supported)")
        if np.allclose(P[3], [0, 0, -1, 0], atol=1e-12):
            ortho = False
            a, b = P[2, 2], P[2, 3]
            if b == 0:
                raise InputError("projection: P[2,3] is 0, depth cannot be recovered")
            is_rev = b > 0
        elif np.allclose(P[3], [0, 0, 0, 1], atol=1e-12):
            ortho = True
            a, b = P[2, 2], P[2, 3]
            if a == 0:
                raise InputError("projection: P[2,2] is 0, depth cannot be recovered")
            is_rev = a > 0
        else:
            raise InputError(
                f"projection: last row must be (0, 0, -1, 0) or (0, 0, 0, 1), got {P[3].tolist()}"
            )
        if camera is not None and camera.ortho != ortho:
            raise InputError(
                f"projection is {'orthographic' if ortho else 'perspective'} but the camera is "
                f"{'orthographic' if camera.ortho else 'perspective'}"
            )
        if is_rev != reversed_:
            want = family + "_reversed" if is_rev else family
            raise InputError(
                f"projection is {'reversed-Z (depth decreases with distance)' if is_rev else 'standard (depth grows with distance)'} "
                f"but the depth encoding is {encoding!r}; use {want!r}"
            )
        return _ZMap(float(a), float(b), ortho, scale, offset, vlo, vhi, reversed_)
    if near is None or far is None:
        raise InputError(f"depth encoding {encoding!r} needs near and far (far may be inf) or a projection matrix")
    if camera is None:
        raise InputError(f"depth encoding {encoding!r} with near/far needs the camera (perspective or orthographic)")
    n, f = _near_far(near, far)
    zn, zf = (zhi, zlo) if reversed_ else (zlo, zhi)
    if camera.ortho:
        if math.isinf(f):
            raise InputError("far = inf is impossible for an orthographic camera")
        a = (zn - zf) / (f - n)
        b = zn + a * n
    elif math.isinf(f):
        b = (zn - zf) * n
        a = -zf
    else:
        b = (zn - zf) * n * f / (f - n)
        a = b / n - zn
    return _ZMap(a, b, camera.ortho, scale, offset, vlo, vhi, reversed_)


def _ray_scale(camera: Camera, shape) -> np.ndarray:
    """``|ray| / |ray_z|`` for each pixel-centre ray (1 for orthographic cameras)."""
    if camera is None:
        raise InputError("depth encoding 'ray' needs the camera")
    if tuple(shape) != camera.shape:
        raise InputError(f"depth has shape {tuple(shape)} but the camera expects {camera.shape}")
    if camera.ortho:
        return np.ones(camera.shape)
    xs, ys = camera.pixel_centers(np.float64)
    u = (xs - camera.cx) / camera.fx
    v = (ys - camera.cy) / camera.fy
    return np.sqrt(1.0 + u * u + v * v)


def depth_to_linear(
    values,
    encoding: str = "linear",
    *,
    camera: Camera | None = None,
    near: float | None = None,
    far: float | None = None,
    projection=None,
    background: float | None = BLENDER_BACKGROUND,
) -> np.ndarray:
    """Convert stored depth samples into linear eye depth (``docs/conventions.md``).

    Parameters
    ----------
    values : array_like
        Stored samples (any shape; ``(H, W)`` matching ``camera`` for ``"ray"``).
    encoding : str
        One of :data:`DEPTH_ENCODINGS` (``docs/io.md``):

        * ``"linear"``: eye depth ``d = -Z``;
        * ``"ray"``: distance from the eye along the pixel-centre ray,
          ``d = r |ray_z| / |ray|`` (orthographic: distance from the eye
          plane, ``d = r``);
        * ``"gl_window"``: OpenGL window depth in ``[0, 1]`` (what
          ``glReadPixels(GL_DEPTH_COMPONENT)`` or a depth texture gives with
          ``glDepthRange(0, 1)``), ``z_ndc = 2 v - 1``;
        * ``"gl_ndc"``: OpenGL NDC depth ``z_clip / w_clip`` in ``[-1, 1]``;
        * ``"d3d"``: Direct3D / Vulkan / ``glClipControl(GL_ZERO_TO_ONE)``
          depth in ``[0, 1]`` (NDC = window);
        * ``"*_reversed"``: the same with near and far swapped (1 at near, 0
          at far for the ``[0, 1]`` ones).
    camera : Camera, optional
        Needed for ``"ray"``, and for hardware depth given by near/far (to
        know perspective from orthographic).
    near, far : float, optional
        Clip planes of a hardware depth buffer; ``far = inf`` for an infinite
        far plane (perspective only).
    projection : (4, 4) array_like, optional
        Instead of near/far: the OpenGL-style (row-major, column vectors,
        eye looking down ``-Z``) projection matrix that produced the buffer,
        whose z row maps into the encoding's NDC range. Linear depth is its z
        row inverted: perspective ``d = P23 / (z_ndc + P22)``, orthographic
        ``d = (P23 - z_ndc) / P22``. Reversed matrices need a ``*_reversed``
        encoding (checked).
    background : float or None
        For ``"linear"`` and ``"ray"``: stored values ``>=`` this are
        background (default ``1e10``, Blender's sky). ``None``: no threshold.

    Returns
    -------
    ndarray of float64
        Linear eye depth; background (non-finite or ``<= 0`` samples, the
        threshold above, hardware values at or beyond the far-plane value,
        outside the encoding's range) is exactly ``+inf``.
    """
    _check_encoding(encoding, DEPTH_ENCODINGS, "depth")
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("depth values must be a real numeric array") from None
    if encoding in ("linear", "ray"):
        if near is not None or far is not None or projection is not None:
            raise InputError(f"depth encoding {encoding!r} takes no near/far/projection")
        with np.errstate(invalid="ignore"):
            d = v / _ray_scale(camera, v.shape) if encoding == "ray" else v.copy()
            bad = ~np.isfinite(v) | (v <= 0)
            if background is not None:
                bad |= v >= float(background)
            bad |= ~np.isfinite(d) | (d <= 0)
        d[bad] = np.inf
        return d
    zm = _zmap(encoding, camera, near, far, projection)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        z = zm.scale * v + zm.offset
        d = (zm.b - z) / zm.a if zm.ortho else zm.b / (z + zm.a)
        if zm.reversed:
            bad = ~(v > zm.lo) | ~(v <= zm.hi)
        else:
            bad = ~(v >= zm.lo) | ~(v < zm.hi)
        bad |= ~np.isfinite(d) | (d <= 0)
    d[bad] = np.inf
    return d


def linear_to_depth(
    depth,
    encoding: str = "linear",
    *,
    camera: Camera | None = None,
    near: float | None = None,
    far: float | None = None,
    projection=None,
) -> np.ndarray:
    """Inverse of :func:`depth_to_linear`: encode linear eye depth.

    Parameters are those of :func:`depth_to_linear`. Background (non-finite or
    ``<= 0`` depth) becomes ``+inf`` for ``"linear"``/``"ray"`` and the
    far-plane value for hardware encodings (``1``; ``0`` reversed; ``-1`` for
    ``"gl_ndc_reversed"``). Hardware values are clipped to the encoding's
    range (depth beyond the far plane gives the far-plane value, i.e.
    background).
    """
    _check_encoding(encoding, DEPTH_ENCODINGS, "depth")
    try:
        d = np.asarray(depth, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("depth must be a real numeric array") from None
    bg = ~np.isfinite(d) | (d <= 0)
    if encoding in ("linear", "ray"):
        if near is not None or far is not None or projection is not None:
            raise InputError(f"depth encoding {encoding!r} takes no near/far/projection")
        with np.errstate(invalid="ignore", over="ignore"):
            out = d * _ray_scale(camera, d.shape) if encoding == "ray" else d.copy()
        out[bg] = np.inf
        return out
    zm = _zmap(encoding, camera, near, far, projection)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        z = -zm.a * d + zm.b if zm.ortho else -zm.a + zm.b / d
        v = (z - zm.offset) / zm.scale
        v = np.clip(v, zm.lo, zm.hi)
    v[bg] = zm.far_value
    return v


# =============================================================================================
# Normal encodings
# =============================================================================================


def _camera_to_world(m, name="camera_to_world") -> np.ndarray:
    M = _matrix(name, m)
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


def _unit_or_zero(n: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        length = np.sqrt(np.sum(n * n, axis=-1, keepdims=True))
        ok = np.isfinite(length) & (length >= _MIN_NORMAL_LENGTH) & np.all(np.isfinite(n), axis=-1, keepdims=True)
        out = np.where(ok, n / np.where(ok, length, 1.0), 0.0)
    return out


def normals_to_eye(values, encoding: str = "eye_gl", *, camera_to_world=None) -> np.ndarray:
    """Decode stored normals into unit OpenGL eye-space normals (``docs/conventions.md``).

    Parameters
    ----------
    values : array_like, shape (..., 3)
        Stored normals.
    encoding : str
        One of :data:`NORMAL_ENCODINGS` (``docs/io.md``):

        * ``"eye_gl"``: OpenGL eye space (``+X`` right, ``+Y`` up, ``+Z``
          toward the viewer);
        * ``"eye_dx"``: Direct3D view space (left-handed: ``+X`` right,
          ``+Y`` up, ``+Z`` forward, into the screen), so ``Z`` is negated;
        * ``"world"``: world space; ``camera_to_world`` (row-major, the
          camera's ``matrix_world`` in Blender) maps eye to world, and
          ``n_eye = M^T n_world`` with ``M`` its 3x3 part (exact for
          rotations, and the correct normal transform under scale too);
        * ``"packed_*"``: the same after ``n = 2 c - 1`` (``c`` in
          ``[0, 1]``); a packed ``(0, 0, 0)`` is "no normal".
    camera_to_world : (4, 4) array_like, optional
        Required for the world encodings.

    Returns
    -------
    ndarray of float64, shape (..., 3)
        Unit normals; non-finite or shorter than ``1e-6`` ones are zero
        vectors (the core replaces them by reconstructed normals). Not yet
        oriented toward the camera: see :func:`orient_normals`.
    """
    _check_encoding(encoding, NORMAL_ENCODINGS, "normal")
    try:
        n = np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("normals must be a real numeric array") from None
    if n.ndim < 1 or n.shape[-1] != 3:
        raise InputError(f"normals must have shape (..., 3), got {n.shape}")
    base = encoding[len("packed_") :] if encoding.startswith("packed_") else encoding
    if encoding.startswith("packed_"):
        missing = np.all(n == 0, axis=-1, keepdims=True)
        n = np.where(missing, 0.0, 2.0 * n - 1.0)
    if base == "world":
        if camera_to_world is None:
            raise InputError(f"normal encoding {encoding!r} needs camera_to_world")
        M = _camera_to_world(camera_to_world)
        with np.errstate(invalid="ignore", over="ignore"):
            n = n @ M[:3, :3]  # row vectors: (M^T n)^T = n^T M
    elif camera_to_world is not None:
        raise InputError(f"camera_to_world is only used with world-space normals, not {encoding!r}")
    if base == "eye_dx":
        n[..., 2] = -n[..., 2]
    return _unit_or_zero(n)


def normals_from_eye(normals, encoding: str = "eye_gl", *, camera_to_world=None) -> np.ndarray:
    """Inverse of :func:`normals_to_eye`: encode unit OpenGL eye-space normals.

    World: ``n_world = M^{-T} n_eye``, normalised; packed: ``c = (n + 1) / 2``.
    Zero (missing) normals stay zero (packed: ``(0, 0, 0)``).
    """
    _check_encoding(encoding, NORMAL_ENCODINGS, "normal")
    n = np.array(normals, dtype=np.float64)
    if n.ndim < 1 or n.shape[-1] != 3:
        raise InputError(f"normals must have shape (..., 3), got {n.shape}")
    n = _unit_or_zero(n)
    missing = np.all(n == 0, axis=-1, keepdims=True)
    base = encoding[len("packed_") :] if encoding.startswith("packed_") else encoding
    if base == "eye_dx":
        n[..., 2] = -n[..., 2]
    elif base == "world":
        if camera_to_world is None:
            raise InputError(f"normal encoding {encoding!r} needs camera_to_world")
        M = _camera_to_world(camera_to_world)
        n = _unit_or_zero(n @ np.linalg.inv(M[:3, :3]))  # row vectors: (M^-T n)^T = n^T M^-1
    if encoding.startswith("packed_"):
        n = np.where(missing, 0.0, (n + 1.0) / 2.0)
    return n


def orient_normals(normals, depth, camera: Camera) -> np.ndarray:
    """Flip normals that face away from the camera.

    A normal is flipped when ``n . V < 0`` with ``V`` the direction from the
    surface point to the camera: ``V = -P`` (``P`` the eye-space position of
    the pixel, from ``depth`` and ``camera``) for a perspective camera and
    ``V = (0, 0, 1)`` for an orthographic one. Background pixels (non-finite
    or non-positive depth) and zero normals are left as they are. The view
    vectors are the core's (``hbao_ref.geometry.view_vectors``), so the core's
    own orientation step leaves the result unchanged. See
    ``docs/conventions.md``.
    """
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a Camera, got {type(camera).__name__}")
    n = np.array(normals, dtype=np.float64)
    d = np.asarray(depth, dtype=np.float64)
    if n.shape != camera.shape + (3,):
        raise InputError(f"normals have shape {n.shape} but the camera expects {camera.shape + (3,)}")
    if d.shape != camera.shape:
        raise InputError(f"depth has shape {d.shape} but the camera expects {camera.shape}")
    fg = np.isfinite(d) & (d > 0)
    V = view_vectors(camera.eye_positions(np.where(fg, d, 1.0)), camera)  # the core's own rule
    flip = fg & (np.sum(n * V, axis=-1) < 0)
    n[flip] = -n[flip]
    return n


# =============================================================================================
# High-level readers
# =============================================================================================


def _size_str(shape) -> str:
    return f"{shape[1]}x{shape[0]} (W x H)"


def read_depth(
    spec,
    *,
    camera: Camera | None = None,
    encoding: str = "linear",
    near: float | None = None,
    far: float | None = None,
    projection=None,
    background: float | None = BLENDER_BACKGROUND,
) -> np.ndarray:
    """Read a depth image and convert it into linear eye depth.

    Parameters
    ----------
    spec : str, os.PathLike or (path, channel)
        ``"FILE"`` or ``"FILE:CHANNEL"`` (:func:`parse_spec`); EXR channels
        are discovered by the rules of ``docs/io.md`` when not named (Blender:
        ``ViewLayer.Depth.Z``). PNG/TIFF: the grey image.
    camera : Camera, optional
        When given the image must have the camera's size. Required for
        ``"ray"`` and for hardware depth with near/far.
    encoding, near, far, projection, background
        See :func:`depth_to_linear`. 8/16-bit images are read as UNORM
        ``[0, 1]`` and are accepted only for hardware encodings (their linear
        units would be unknown).

    Returns
    -------
    ndarray of float64, shape (H, W)
        Linear eye depth ``d = -Z`` (``docs/conventions.md``), background
        exactly ``+inf``.

    Raises
    ------
    InputError
        Any problem with the file, its channels or the parameters; the
        message names the file and channel.
    """
    _check_encoding(encoding, DEPTH_ENCODINGS, "depth")
    values, where, integer = read_image(spec, kind="depth")
    if integer and encoding in ("linear", "ray"):
        raise InputError(
            f"depth file {where}: 8/16-bit integer image with encoding {encoding!r}: units unknown; "
            "store linear depth as float (EXR or float TIFF) or use a hardware encoding"
        )
    if camera is not None and values.shape != camera.shape:
        raise InputError(f"depth file {where}: image is {_size_str(values.shape)} but the camera is {_size_str(camera.shape)}")
    try:
        return depth_to_linear(
            values, encoding, camera=camera, near=near, far=far, projection=projection, background=background
        )
    except InputError as e:
        raise InputError(f"depth file {where}: {e}") from None


def read_normals(
    spec,
    *,
    depth,
    camera: Camera,
    encoding: str = "eye_gl",
    camera_to_world=None,
) -> np.ndarray:
    """Read a normal image and convert it into unit eye-space normals facing the camera.

    Parameters
    ----------
    spec : str, os.PathLike or (path, channel)
        ``"FILE"``, ``"FILE:PREFIX"`` (channels ``PREFIX.X/Y/Z`` or
        ``PREFIX.R/G/B``) or ``"FILE:A,B,C"`` (three channel names, x y z);
        discovered by the rules of ``docs/io.md`` when not named (Blender:
        ``ViewLayer.Normal.X/Y/Z``, world space). PNG/TIFF: the RGB image,
        8/16-bit read as UNORM ``[0, 1]`` (use a ``packed_*`` encoding).
    depth : (H, W) array_like
        Linear eye depth (as :func:`read_depth` returns), used to orient the
        normals; must have the same size as the normal image.
    camera : Camera
        The camera; must have the image's size.
    encoding : str
        One of :data:`NORMAL_ENCODINGS` (:func:`normals_to_eye`).
    camera_to_world : (4, 4) array_like, optional
        For world-space encodings (row-major, Blender's ``matrix_world``).

    Returns
    -------
    ndarray of float64, shape (H, W, 3)
        Unit OpenGL eye-space normals facing the camera
        (``docs/conventions.md``); missing ones (non-finite or length below
        ``1e-6``) are zero vectors for the core to replace.
    """
    _check_encoding(encoding, NORMAL_ENCODINGS, "normal")
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a Camera, got {type(camera).__name__}")
    values, where, _integer = read_image(spec, kind="normals")
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"normals file {where}: depth must be a 2-D array, got shape {d.shape}")
    if values.shape[:2] != d.shape:
        raise InputError(
            f"normals file {where}: image is {_size_str(values.shape)} but the depth is {_size_str(d.shape)}"
        )
    if values.shape[:2] != camera.shape:
        raise InputError(
            f"normals file {where}: image is {_size_str(values.shape)} but the camera is {_size_str(camera.shape)}"
        )
    try:
        n = normals_to_eye(values, encoding, camera_to_world=camera_to_world)
    except InputError as e:
        raise InputError(f"normals file {where}: {e}") from None
    return orient_normals(n, d, camera)


# =============================================================================================
# Writers for results
# =============================================================================================


def _unit_interval(name, img, path, *, tol=1e-6) -> np.ndarray:
    try:
        a = np.asarray(img)
    except Exception:
        raise InputError(f"cannot write {_where(path)}: {name} is not an array") from None
    if not is_real_dtype(a.dtype):
        raise InputError(f"cannot write {_where(path)}: {name} must be a real numeric array, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(f"cannot write {_where(path)}: {name} has {int(np.sum(~np.isfinite(a)))} non-finite value(s)")
    if a.size and (a.min() < -tol or a.max() > 1 + tol):
        raise InputError(
            f"cannot write {_where(path)}: {name} must lie in [0, 1], got values in [{a.min():.6g}, {a.max():.6g}]"
        )
    return np.clip(a, 0.0, 1.0)


def write_ao_exr(path, ao, *, half: bool = False) -> None:
    """Write an accessibility image as a single-channel grey EXR (channel ``"Y"``), atomically.

    ``Y`` alone is OpenEXR's luminance-only layout, which viewers show as a
    grey image. Values are stored linearly (``docs/conventions.md``:
    1 = unoccluded).

    Parameters
    ----------
    path : str or os.PathLike
    ao : (H, W) array_like
        Finite values in ``[0, 1]`` (``1e-6`` of slack, clipped).
    half : bool
        ``float16`` instead of ``float32``.

    Raises
    ------
    InputError
        Wrong shape, non-finite or out-of-range values, unwritable path;
        nothing is written then.
    """
    path = Path(os.fspath(path))
    a = np.asarray(ao)
    if a.ndim != 2 or 0 in a.shape:
        raise InputError(f"cannot write {_where(path)}: ao must be a non-empty (H, W) array, got shape {a.shape}")
    a = _unit_interval("ao", a, path)
    write_exr(path, {"Y": a}, half=half)


def write_png(path, img, *, bits: int = 8) -> None:
    """Write an image in ``[0, 1]`` as a PNG (imageio, pillow plugin), atomically.

    Parameters
    ----------
    path : str or os.PathLike
    img : array_like
        ``(H, W)`` grey, or ``(H, W, 3)`` / ``(H, W, 4)``; finite values in
        ``[0, 1]`` (``1e-6`` of slack). Stored as ``round(v * (2^bits - 1))``,
        with no transfer curve (the value itself, as the SDK displays AO).
        A ``uint8`` (``bits=8``) or ``uint16`` (``bits=16``) array is written
        as it is. Row 0 is the top row.
    bits : {8, 16}
        16 only for grey images (16-bit RGB does not round-trip through
        imageio/pillow).

    Raises
    ------
    InputError
        Wrong shape, non-finite or out-of-range values, unwritable path;
        nothing is written then.
    """
    import imageio.v3 as iio

    path = Path(os.fspath(path))
    if bits not in (8, 16):
        raise InputError(f"cannot write {_where(path)}: bits must be 8 or 16, got {bits!r}")
    a = np.asarray(img)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))) or 0 in a.shape:
        raise InputError(f"cannot write {_where(path)}: image must be (H, W), (H, W, 3) or (H, W, 4), got shape {a.shape}")
    if bits == 16 and a.ndim == 3:
        raise InputError(f"cannot write {_where(path)}: 16-bit PNG is supported for grey images only")
    itype = np.uint8 if bits == 8 else np.uint16
    if a.dtype == itype:
        q = np.ascontiguousarray(a)  # already quantised
    else:
        a = _unit_interval("image", a, path)
        q = np.rint(a * np.iinfo(itype).max).astype(itype)

    def write(tmp):
        iio.imwrite(tmp, q, plugin="pillow", extension=".png")

    _atomic_write(path, write, "PNG")


# =============================================================================================
# Camera files
# =============================================================================================

_CAMERA_KEYS = {
    "width",
    "height",
    "fovy_deg",
    "aspect",
    "projection",
    "ortho_height",
    "ortho_width",
    "fx",
    "fy",
    "cx",
    "cy",
    "ortho",
    "camera_to_world",
    "near",
    "far",
}


@dataclass(frozen=True, eq=False)
class CameraFile:
    """What a camera JSON file holds (schema: ``docs/io.md``).

    Attributes
    ----------
    camera : Camera
        The camera (``docs/conventions.md``).
    camera_to_world : ndarray (4, 4) or None
        Row-major eye-to-world matrix (Blender's ``matrix_world``), for
        world-space normals.
    near, far : float or None
        Clip planes of hardware depth buffers (``far`` may be ``inf``).
    projection : ndarray (4, 4) or None
        The OpenGL projection matrix, when the file gave one.
    path : Path or None
        The file it came from.
    """

    camera: Camera
    camera_to_world: np.ndarray | None = None
    near: float | None = None
    far: float | None = None
    projection: np.ndarray | None = None
    path: Path | None = None

    def depth_kwargs(self) -> dict:
        """Keyword arguments for hardware depth in :func:`read_depth`: near/far if known, else the projection."""
        if self.near is not None:
            return {"near": self.near, "far": self.far}
        if self.projection is not None:
            return {"projection": self.projection}
        return {}


def _json_number(src, key, v, *, allow_inf=False) -> float:
    if isinstance(v, str) and allow_inf and v.strip().lower() in ("inf", "+inf", "infinity"):
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"camera file {_where(src)}: {key!r} must be a number, got {v!r}")
    f = float(v)
    if math.isnan(f) or (math.isinf(f) and not (allow_inf and f > 0)):
        raise InputError(f"camera file {_where(src)}: {key!r} must be finite, got {v!r}")
    return f


def _json_int(src, key, v) -> int:
    if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
        raise InputError(f"camera file {_where(src)}: {key!r} must be a positive integer, got {v!r}")
    if v < 1:
        raise InputError(f"camera file {_where(src)}: {key!r} must be a positive integer, got {v!r}")
    return int(v)


def _planes_of(P: np.ndarray) -> list[tuple[float, float]]:
    """(d at NDC lo, d at NDC hi) for the GL [-1, 1] and the [0, 1] readings of a projection's z row."""
    a, b = P[2, 2], P[2, 3]
    ortho = np.allclose(P[3], [0, 0, 0, 1], atol=1e-12)
    out = []
    for lo, hi in ((-1.0, 1.0), (0.0, 1.0)):
        with np.errstate(divide="ignore", invalid="ignore"):
            if ortho:
                ds = tuple((b - z) / a if a != 0 else math.nan for z in (lo, hi))
            else:
                ds = tuple(b / (z + a) if z + a != 0 else math.inf for z in (lo, hi))
        out.append(tuple(float(x) for x in ds))
    return out


def _close(x, y, rtol=1e-3):
    if math.isinf(x) or math.isinf(y):
        return x == y
    return abs(x - y) <= rtol * max(abs(x), abs(y))


def _camera_from_dict(d: dict, src) -> CameraFile:
    if not isinstance(d, dict):
        raise InputError(f"camera file {_where(src)}: expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - _CAMERA_KEYS)
    if unknown:
        raise InputError(
            f"camera file {_where(src)}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(sorted(_CAMERA_KEYS))}"
        )
    for k in ("width", "height"):
        if k not in d:
            raise InputError(f"camera file {_where(src)}: missing {k!r}")
    w = _json_int(src, "width", d["width"])
    h = _json_int(src, "height", d["height"])
    models = [m for m, keys in (("fovy_deg", ("fovy_deg",)), ("ortho_height", ("ortho_height",)),
                                ("intrinsics", ("fx", "fy", "cx", "cy")), ("projection", ("projection",)))
              if any(k in d for k in keys)]
    if not models:
        raise InputError(
            f"camera file {_where(src)}: missing the camera: give 'fovy_deg', 'projection', 'ortho_height' "
            "or 'fx'/'fy'/'cx'/'cy'"
        )
    for k, owner in (("aspect", "fovy_deg"), ("ortho_width", "ortho_height"), ("ortho", "intrinsics")):
        if k in d and owner not in models:
            raise InputError(f"camera file {_where(src)}: {k!r} is only allowed with {owner!r}")
    projection = None
    cams = {}
    for model in models:
        try:
            if model == "fovy_deg":
                fovy = _json_number(src, "fovy_deg", d["fovy_deg"])
                if not 0.0 < fovy < 180.0:
                    raise InputError(f"camera file {_where(src)}: 'fovy_deg' must lie in (0, 180), got {d['fovy_deg']!r}")
                aspect = _json_number(src, "aspect", d["aspect"]) if "aspect" in d else None
                cams[model] = Camera.perspective(fovy, w, h, aspect=aspect)
            elif model == "projection":
                projection = _matrix(f"camera file '{src}': 'projection'", d["projection"])
                cams[model] = Camera.from_projection(projection, w, h)
            elif model == "ortho_height":
                vh = _json_number(src, "ortho_height", d["ortho_height"])
                vw = _json_number(src, "ortho_width", d["ortho_width"]) if "ortho_width" in d else None
                cams[model] = Camera.orthographic(vh, w, h, view_width=vw)
            else:
                missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
                if missing:
                    raise InputError(f"camera file {_where(src)}: missing {', '.join(map(repr, missing))}")
                vals = {k: _json_number(src, k, d[k]) for k in ("fx", "fy", "cx", "cy")}
                ortho = d.get("ortho", False)
                if not isinstance(ortho, bool):
                    raise InputError(f"camera file {_where(src)}: 'ortho' must be true or false, got {ortho!r}")
                cams[model] = Camera(w, h, vals["fx"], vals["fy"], vals["cx"], vals["cy"], ortho)
        except InputError:
            raise
        except ValueError as e:
            raise InputError(f"camera file {_where(src)}: {model}: {e}") from None
    # Redundant descriptions (e.g. fovy_deg and Blender's float32 projection) must agree.
    cam = cams[models[0]]
    for model in models[1:]:
        other = cams[model]
        tol = 1e-4 * max(w, h)
        if other.ortho != cam.ortho or not np.allclose(
            [other.fx, other.fy, other.cx, other.cy], [cam.fx, cam.fy, cam.cx, cam.cy], rtol=1e-4, atol=tol
        ):
            raise InputError(
                f"camera file {_where(src)}: {models[0]!r} and {model!r} describe different cameras "
                f"({cam} vs {other})"
            )
    near = far = None
    if ("near" in d) != ("far" in d):
        raise InputError(
            f"camera file {_where(src)}: give both 'near' and 'far' or neither "
            "(\"far\": \"inf\" for an infinite far plane)"
        )
    if "near" in d:
        near = _json_number(src, "near", d["near"])
        far = _json_number(src, "far", d["far"], allow_inf=True)
        if not near > 0:
            raise InputError(f"camera file {_where(src)}: 'near' must be > 0, got {d['near']!r}")
        if not far > near:
            raise InputError(f"camera file {_where(src)}: 'far' must be > 'near', got near={near}, far={far}")
        if cam.ortho and math.isinf(far):
            raise InputError(f"camera file {_where(src)}: 'far' = inf is impossible for an orthographic camera")
        if projection is not None:
            ok = any(
                (_close(p, near) and _close(q, far)) or (_close(p, far) and _close(q, near))
                for p, q in _planes_of(projection)
            )
            if not ok:
                raise InputError(
                    f"camera file {_where(src)}: 'near'/'far' ({near}, {far}) disagree with the clip planes of "
                    f"'projection' ({_planes_of(projection)[0]} read as OpenGL)"
                )
    c2w = None
    if "camera_to_world" in d:
        c2w = _camera_to_world(d["camera_to_world"], f"camera file '{src}': 'camera_to_world'")
        c2w.setflags(write=False)
    if projection is not None:
        projection.setflags(write=False)
    return CameraFile(cam, c2w, near, far, projection, Path(src) if src is not None else None)


def load_camera(path) -> CameraFile:
    """Read a camera JSON file (schema: ``docs/io.md``).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    CameraFile

    Raises
    ------
    InputError
        Missing or empty file, malformed JSON, missing or unknown keys,
        nonsense values (e.g. ``width <= 0``, ``fovy_deg`` outside
        ``(0, 180)``); the message names the file and the key.
    """
    path = _check_file(path, "camera file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"camera file {_where(path)}: cannot be read: {e}") from e
    if not text.strip():
        raise InputError(f"camera file {_where(path)}: empty file")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"camera file {_where(path)}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    return _camera_from_dict(d, path)


def save_camera(
    path,
    camera: Camera | CameraFile,
    *,
    projection=None,
    camera_to_world=None,
    near: float | None = None,
    far: float | None = None,
) -> None:
    """Write a camera JSON file (schema: ``docs/io.md``), atomically.

    Parameters
    ----------
    path : str or os.PathLike
    camera : Camera or CameraFile
        A :class:`CameraFile` supplies the other fields (keyword arguments
        then must not be given).
    projection : (4, 4) array_like, optional
        Written instead of the intrinsics; must describe ``camera``.
    camera_to_world : (4, 4) array_like, optional
    near, far : float, optional
        Both or neither; ``far = inf`` is written as ``"inf"``.

    Notes
    -----
    Without a projection the camera is written exactly as intrinsics
    (``fx``, ``fy``, ``cx``, ``cy``, ``ortho``). The result is validated by
    the same code :func:`load_camera` uses before anything is written.
    """
    path = Path(os.fspath(path))
    if isinstance(camera, CameraFile):
        if any(x is not None for x in (projection, camera_to_world, near, far)):
            raise InputError(f"cannot write camera file {_where(path)}: give a CameraFile or keyword fields, not both")
        cf = camera
        camera, projection, camera_to_world, near, far = cf.camera, cf.projection, cf.camera_to_world, cf.near, cf.far
    if not isinstance(camera, Camera):
        raise InputError(f"cannot write camera file {_where(path)}: expected a Camera, got {type(camera).__name__}")
    d: dict = {"width": camera.width, "height": camera.height}
    if projection is not None:
        P = _matrix("projection", projection)
        try:
            back = Camera.from_projection(P, camera.width, camera.height)
        except ValueError as e:
            raise InputError(f"cannot write camera file {_where(path)}: projection: {e}") from None
        if back.ortho != camera.ortho or not np.allclose(
            [back.fx, back.fy, back.cx, back.cy], [camera.fx, camera.fy, camera.cx, camera.cy], rtol=1e-9, atol=1e-9
        ):
            raise InputError(f"cannot write camera file {_where(path)}: projection does not describe the camera")
        d["projection"] = P.tolist()
    else:
        d.update(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy)
        if camera.ortho:
            d["ortho"] = True
    if (near is None) != (far is None):
        raise InputError(f"cannot write camera file {_where(path)}: give both near and far or neither")
    if near is not None:
        d["near"] = float(near)
        d["far"] = "inf" if math.isinf(float(far)) else float(far)
    if camera_to_world is not None:
        d["camera_to_world"] = _matrix("camera_to_world", camera_to_world).tolist()
    _camera_from_dict(json.loads(json.dumps(d)), path)  # validate before writing
    text = json.dumps(d, indent=2) + "\n"

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    _atomic_write(path, write, "camera file")
