"""OpenEXR reading and writing, and the channel discovery rules (``docs/io.md``).

Part of :mod:`hbao_ref.io`. EXR goes through the official ``OpenEXR`` bindings
(``OpenEXR.File``), all parts of multipart files included; never through imageio, which
without its FreeImage binary silently writes a TIFF named ``.exr``.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import is_real_dtype
from ._files import InputError, check_file, sniff_format, file_label
from ._outputs import atomic_write

__all__ = [
    "read_exr",
    "read_channels",
    "write_exr",
    "AmbiguousChannels",
    "find_depth_channel",
    "find_normal_channels",
    "exr_channels",
    "exr_names_quiet",
    "decoded_channels",
    "lookup_channel",
    "resolve_normal_choice",
]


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
                    raise InputError(f"EXR file {file_label(path)}: truncated (the header is cut short)") from None
                n *= 4
            except ValueError as e:
                raise InputError(f"EXR file {file_label(path)}: corrupt header ({e})") from None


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


@contextlib.contextmanager
def _library_output():
    """Capture what the OpenEXR library says during a read, as ``[stdout text, stderr text]``.

    The bindings print warnings on ``sys.stdout``; the C library writes its messages (up to 16
    lines for a truncated file) straight to file descriptor 2, which ``contextlib.redirect_stderr``
    cannot catch. So fd 2 itself is pointed at a temporary file (``os.dup2``) for the duration and
    restored after; the caller reports one line naming the file. fd 2 is process-wide: another
    thread writing to stderr meanwhile is captured too.
    """
    said: list[str] = []
    chatter = io.StringIO()
    saved = sink = None
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        sink = tempfile.TemporaryFile()
        saved = os.dup(2)
        os.dup2(sink.fileno(), 2)
    except OSError:  # pragma: no cover - no fd 2 to redirect
        saved = None
    try:
        with contextlib.redirect_stdout(chatter):
            yield said
    finally:
        err = ""
        if saved is not None:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            err = sink.read(1 << 16).decode("utf-8", "replace")
        if sink is not None:
            sink.close()
        said[:] = [chatter.getvalue(), err]


def _library_says(said: list[str], path: Path) -> str:
    """The library's first stderr message, as a short suffix for an error (empty when it said nothing)."""
    lines = [ln.strip() for ln in (said[1] if len(said) > 1 else "").splitlines() if ln.strip()]
    if not lines:
        return ""
    first = lines[0]
    for prefix in (f"{path}: ", f"{os.fspath(path)}:"):
        if first.startswith(prefix):
            first = first[len(prefix):].strip()
    if len(first) > 160:
        first = first[:157] + "..."
    more = f" (+{len(lines) - 1} more line(s))" if len(lines) > 1 else ""
    return f" [OpenEXR: {first}{more}]"


def exr_channels(path: Path, *, header_only: bool = False) -> dict[str, _ExrChannel]:
    """All channels of all parts of an EXR file, keyed by their names in this file."""
    import OpenEXR

    path = check_file(path, "EXR file")
    if sniff_format(path, "EXR file") != "exr":
        raise InputError(f"EXR file {file_label(path)}: not an OpenEXR file")
    expected = _exr_expected_parts(path)
    # The bindings print "Warning: Exception raised reading pixel data ..." on sys.stdout (and
    # may then return a File with no parts), the C library its messages on fd 2: both are
    # captured (_library_output) and the error is one line naming the file.
    failure = None
    with _library_output() as said:
        try:
            f = OpenEXR.File(str(path), separate_channels=True, header_only=header_only)
            parts = list(f.parts)
        except Exception as e:  # the bindings raise RuntimeError / ValueError for corrupt files
            failure = e
    if failure is not None:
        raise InputError(
            f"EXR file {file_label(path)}: cannot be read (truncated or corrupt?): {failure}{_library_says(said, path)}"
        ) from failure
    stdout_said = " ".join(said[0].split())
    if stdout_said:
        raise InputError(f"EXR file {file_label(path)}: truncated or corrupt: {stdout_said}{_library_says(said, path)}")
    if len(parts) != expected:
        raise InputError(
            f"EXR file {file_label(path)}: truncated or corrupt: its header lists {expected} part(s) "
            f"but only {len(parts)} could be read"
        )
    raw_parts = []
    for i, p in enumerate(parts):
        try:
            hdr = p.header
            pname = p.name() or ""
            storage = hdr.get("type")
            if storage is not None and "deep" in str(storage).lower():
                raise InputError(f"EXR file {file_label(path)}: part {i} ({pname!r}) is a deep image, which is not supported")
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
            raise InputError(f"EXR file {file_label(path)}: part {i} cannot be read (truncated or corrupt?): {e}") from e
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
                        f"EXR file {file_label(path)}: channel names repeat across parts and part {i} has no name"
                    )
                key = f"{pname}.{raw}"
            if key in out:
                raise InputError(f"EXR file {file_label(path)}: channel name {key!r} occurs twice (duplicate part names?)")
            out[key] = _ExrChannel(key, raw, i, pname, pix, samp, dw, disp)
    return out


def exr_names_quiet(path: str) -> list[str] | None:
    """The channel names of an EXR file, or ``None`` when ``path`` is not a readable EXR file."""
    try:
        if Path(path).is_file() and sniff_format(Path(path), "file") == "exr":
            return list(exr_channels(Path(path), header_only=True))
    except (InputError, OSError):
        return None
    return None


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
    return {k: c.pixels for k, c in exr_channels(Path(os.fspath(path))).items()}


def decoded_channels(chans: dict[str, _ExrChannel], names: list[str]) -> list[_ExrChannel]:
    """The channels :func:`read_channels` decodes to get ``names``: those alone where it can, else all."""
    import OpenEXR

    sel = [chans[n] for n in names]
    single = len({c.part for c in chans.values()}) == 1
    if single and hasattr(OpenEXR, "InputFile") and all(c.sampling == (1, 1) for c in sel):
        return sel
    return list(chans.values())


_EXR_DTYPES = {0: np.uint32, 1: np.float16, 2: np.float32}  # Imath.PixelType: UINT, HALF, FLOAT


def read_channels(path, names: Iterable[str], *, header: dict | None = None) -> dict[str, np.ndarray]:
    """Read only the named channels of an OpenEXR file (keys as :func:`read_exr` names them).

    A single-part file is read channel by channel through the bindings' ``InputFile.channel``,
    so only the channels asked for are decoded: memory is bounded by what is used, not by the
    file's other channels. The ``File`` API of the bindings cannot select channels, so a
    multipart file (or bindings without ``InputFile``) is decoded whole, as :func:`read_exr`
    does (``docs/io.md``, "Memory").

    Parameters
    ----------
    path : str or os.PathLike
    names : iterable of str
        Channel keys of this file.
    header : dict, optional
        The file's channels from a header-only read (``exr_channels(path, header_only=True)``),
        when the caller has it already.

    Raises
    ------
    InputError
        Missing, truncated, corrupt or non-EXR file; unknown channel names.
    """
    import OpenEXR

    path = Path(os.fspath(path))
    chans = header if header is not None else exr_channels(path, header_only=True)
    names = list(names)
    for n in names:
        if n not in chans:
            raise InputError(f"EXR file {file_label(path, n)}: no such channel; channels: {', '.join(sorted(chans))}")
    sel = [chans[n] for n in names]
    if len(decoded_channels(chans, names)) != len(sel):
        full = exr_channels(path)
        return {n: full[n].pixels for n in names}
    out: dict[str, np.ndarray] = {}
    failure = None
    with _library_output() as said:
        try:
            f = OpenEXR.InputFile(str(path))
            try:
                if not f.isComplete():
                    raise InputError("the file is incomplete (truncated)")
                types = f.header()["channels"]
                for c in sel:
                    (x0, y0), (x1, y1) = c.data_window
                    t = types[c.raw].type
                    a = np.frombuffer(f.channel(c.raw, t), dtype=_EXR_DTYPES[int(t.v)])
                    out[c.name] = a.reshape(y1 - y0 + 1, x1 - x0 + 1)
            finally:
                f.close()
        except MemoryError:
            raise
        except Exception as e:  # OSError / TypeError / ValueError from the bindings
            failure = e
    if failure is not None:
        raise InputError(
            f"EXR file {file_label(path)}: cannot be read (truncated or corrupt?): {failure}{_library_says(said, path)}"
        ) from failure
    return out


def _as_exr_array(name, a, path, dtype):
    arr = np.asarray(a)
    if not is_real_dtype(arr.dtype):
        raise InputError(f"cannot write EXR {file_label(path, name)}: expected a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or 0 in arr.shape:
        raise InputError(f"cannot write EXR {file_label(path, name)}: expected a non-empty 2-D (rows, cols) array, got shape {arr.shape}")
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
        raise InputError(f"cannot write EXR {file_label(path)}: expected a non-empty mapping of channel names to arrays")
    dtype = np.float16 if half else np.float32
    arrays = {}
    shape = None
    for name, a in channels.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"cannot write EXR {file_label(path)}: channel names must be non-empty strings, got {name!r}")
        arr = _as_exr_array(name, a, path, dtype)
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise InputError(
                f"cannot write EXR {file_label(path, name)}: shape {arr.shape} differs from the other channels' {shape}"
            )
        arrays[name] = arr

    def write(tmp):
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, arrays).write(tmp)

    atomic_write(path, write, "EXR")


# =============================================================================================
# Channel discovery
# =============================================================================================

_DEPTH_RULES = "'Z', 'depth', '<prefix>.Depth.Z' or 'depth.Z' (any case for 'depth'), then a lone 'Y' or 'R'"
_NORMAL_RULES = "'<prefix>.X/Y/Z' with the prefix ending in 'N', 'Normal' or 'Normals' (any case), then 'R,G,B'"
_XYZ_SETS = (("X", "Y", "Z"), ("x", "y", "z"), ("R", "G", "B"), ("r", "g", "b"))


class AmbiguousChannels(InputError):
    """More than one channel (or group of channels) fits the discovery rules: the caller must choose."""


def _ambiguous(kind, where, cands, spec_hint):
    listed = ", ".join(cands)
    e = AmbiguousChannels(f"{kind} in {where}: ambiguous, candidates {listed}; choose one with '{spec_hint}:CHANNEL'")
    e.kind, e.where, e.candidates = kind, where, list(cands)
    return e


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


def lookup_channel(chans: dict[str, _ExrChannel], name: str, path: Path, kind: str) -> _ExrChannel:
    if name in chans:
        return chans[name]
    hits = [c for c in chans.values() if name in c.aliases()]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise _ambiguous(kind, file_label(path, name), sorted(c.name for c in hits), str(path))
    raise InputError(f"{kind} {file_label(path, name)}: no such channel; channels: {', '.join(sorted(chans))}")


def resolve_normal_choice(chans, choice: str, path: Path) -> tuple[str, str, str]:
    parts = [c.strip() for c in choice.split(",")]
    if len(parts) == 3:
        return tuple(lookup_channel(chans, p, path, "normal channel").name for p in parts)
    if len(parts) != 1:
        raise InputError(
            f"normal channels {file_label(path, choice)}: expected a prefix or three comma-separated channel names"
        )
    aliases: dict[str, str] = {}
    for c in chans.values():
        for a in c.aliases():
            aliases.setdefault(a, c.name)
    groups = _groups_for_prefix(set(aliases), choice)
    if len(groups) > 1:
        raise _ambiguous("normal channels", file_label(path, choice), [",".join(g) for g in groups], str(path))
    if not groups:
        raise InputError(
            f"normal channels {file_label(path, choice)}: no channels {choice}.X/Y/Z or {choice}.R/G/B; "
            f"channels: {', '.join(sorted(chans))}"
        )
    return tuple(aliases[g] for g in groups[0])
