"""Reading depth, normal and compared images, and writing AO images (``docs/io.md``).

Part of :mod:`hbao_ref.io`: the file readers of :mod:`.exr` (and pillow for PNG/TIFF)
combined with the conversions of :mod:`.encodings`.

* PNG and TIFF go through imageio's pillow plugin.
* :func:`load_image` reads an image to compare (``hbao_ref.comparison``), stage dumps included
  (``docs/stages.md``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..camera import Camera
from . import _files
from ._files import (BYTES_PER_PIXEL, EXR_MAGIC, InputError, check_encoding, check_file, check_image_size, file_label, real_array,
                     sniff_format)
from ._outputs import atomic_write
from .channels import decode_channels, stage_channels
from .encodings import BLENDER_BACKGROUND, DEPTH_ENCODINGS, NORMAL_ENCODINGS, depth_to_linear, normals_to_eye, orient_normals
from .exr import decoded_channels, exr_channels, lookup_channel, resolve_normal_choice, read_channels, find_depth_channel, find_normal_channels, read_exr, write_exr
from .specs import parse_spec

__all__ = [
    "read_image",
    "read_depth",
    "read_normals",
    "write_ao_exr",
    "write_png",
    "load_image",
    "as_float_array",
]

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
        raise InputError(f"{what} {file_label(path)}: cannot be read (truncated or corrupt?): {e}") from e
    check_image_size(rows, cols, what, file_label(path))
    try:
        a = np.asarray(iio.imread(path, plugin="pillow", index=0))
    except MemoryError:
        raise InputError(f"{what} {file_label(path)}: too large to read into memory") from None
    except Exception as e:
        raise InputError(f"{what} {file_label(path)}: cannot be read (truncated or corrupt?): {e}") from e
    if a.ndim not in (2, 3) or 0 in a.shape:
        raise InputError(f"{what} {file_label(path)}: unexpected image shape {a.shape}")
    return a


def _unorm(a: np.ndarray, path: Path, what: str) -> tuple[np.ndarray, bool]:
    """Float64 values; integers are UNORM-normalised to [0, 1]. Returns (values, was_integer)."""
    if a.dtype == bool:
        raise InputError(f"{what} {file_label(path)}: boolean image")
    if a.dtype in (np.uint8, np.uint16):
        return a.astype(np.float64) / np.iinfo(a.dtype).max, True
    if np.issubdtype(a.dtype, np.floating):
        return a.astype(np.float64), False
    raise InputError(f"{what} {file_label(path)}: unsupported pixel type {a.dtype} (use float, uint8 or uint16)")


def _check_decode_size(decoded, what: str, where: str) -> None:
    """InputError if decoding these EXR channels, then processing the image, cannot fit in memory.

    Counted at 4 bytes per sample (float and uint; half takes 2), plus :data:`BYTES_PER_PIXEL`
    per pixel of the image for the run itself (docs/io.md, "Memory").
    """
    mem = _files.physical_memory()
    if mem is None or not decoded:
        return
    need = 0
    for c in decoded:
        (x0, y0), (x1, y1) = c.data_window
        need += 4 * (y1 - y0 + 1) * (x1 - x0 + 1)
    (x0, y0), (x1, y1) = decoded[0].data_window
    run = BYTES_PER_PIXEL * (y1 - y0 + 1) * (x1 - x0 + 1)
    if need + run > mem:
        raise InputError(
            f"{what} {where}: too large to read: decoding {len(decoded)} channel(s) takes about "
            f"{need / 2**30:.1f} GiB and the run about {run / 2**30:.1f} GiB more, this machine has {mem / 2**30:.1f} GiB"
        )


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
    path = check_file(path, what)
    fmt = sniff_format(path, what)
    if fmt == "exr":
        # Robustness (docs/stability.md, "Files"): the size is checked from the header before any
        # pixel is read, only the channels used are decoded where the bindings allow it, the memory
        # that decoding takes is bounded first, and a MemoryError becomes an InputError naming the file.
        chans = exr_channels(path, header_only=True)
        for c in chans.values():
            (x0, y0), (x1, y1) = c.data_window
            check_image_size(y1 - y0 + 1, x1 - x0 + 1, what, file_label(path))
        if kind == "depth":
            name = lookup_channel(chans, choice, path, "depth channel").name if choice else find_depth_channel(chans, source=str(path))
            names = (name,)
        else:
            names = resolve_normal_choice(chans, choice, path) if choice else find_normal_channels(chans, source=str(path))
        sel = [chans[n] for n in names]
        where = file_label(path, names[0] if len(names) == 1 else names)
        for c in sel:
            if c.sampling != (1, 1):
                raise InputError(f"{what} {file_label(path, c.name)}: subsampled channel ({c.sampling}) is not supported")
            if c.data_window != c.display_window:
                raise InputError(
                    f"{what} {file_label(path, c.name)}: data window {c.data_window} differs from display window "
                    f"{c.display_window}; crop/pad the image first"
                )
        _check_decode_size(decoded_channels(chans, list(names)), what, file_label(path))
        try:
            pixels = read_channels(path, names, header=chans)
        except MemoryError:
            raise InputError(f"{what} {file_label(path)}: too large to read into memory") from None
        for n in names:
            if pixels[n].dtype.kind != "f":
                raise InputError(f"{what} {file_label(path, n)}: channel type {pixels[n].dtype} is not half or float")
        if len({pixels[n].shape for n in names}) > 1:
            raise InputError(f"{what} {where}: channels have different sizes")
        arrays = [pixels[n].astype(np.float64) for n in names]
        values = arrays[0] if kind == "depth" else np.stack(arrays, axis=-1)
        return values, where, False
    if choice is not None:
        raise InputError(f"{what} {file_label(path, choice)}: channel choices are only supported for EXR files")
    raw = _read_pillow(path, what)
    values, integer = _unorm(raw, path, what)
    where = file_label(path)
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

    Examples
    --------
    A linear depth EXR (channel ``Z``) whose last pixel is Blender's sky (``1e10``):

    >>> import os, tempfile
    >>> import numpy as np
    >>> from hbao_ref.io import read_depth, write_exr
    >>> path = os.path.join(tempfile.mkdtemp(), "depth.exr")
    >>> write_exr(path, {"Z": np.array([[1.5, 2.0, 1e10]])})
    >>> read_depth(path).tolist()
    [[1.5, 2.0, inf]]
    """
    check_encoding(encoding, DEPTH_ENCODINGS, "depth")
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
            values, encoding=encoding, camera=camera, near=near, far=far, projection=projection, background=background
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
    check_encoding(encoding, NORMAL_ENCODINGS, "normal")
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
        n = normals_to_eye(values, encoding=encoding, camera_to_world=camera_to_world)
    except InputError as e:
        raise InputError(f"normals file {where}: {e}") from None
    return orient_normals(n, d, camera)


# =============================================================================================
# Writers for results
# =============================================================================================


def _unit_interval(name, img, path, *, tol=1e-6) -> np.ndarray:
    a = real_array(img, f"cannot write {file_label(path)}: {name}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(f"cannot write {file_label(path)}: {name} has {int(np.sum(~np.isfinite(a)))} non-finite value(s)")
    if a.size and (a.min() < -tol or a.max() > 1 + tol):
        raise InputError(
            f"cannot write {file_label(path)}: {name} must lie in [0, 1], got values in [{a.min():.6g}, {a.max():.6g}]"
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

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from hbao_ref.io import load_image, write_ao_exr
    >>> path = os.path.join(tempfile.mkdtemp(), "ao.exr")
    >>> write_ao_exr(path, np.array([[1.0, 0.25]]))
    >>> load_image(path).tolist()
    [[1.0, 0.25]]
    """
    path = Path(os.fspath(path))
    a = np.asarray(ao)
    if a.ndim != 2 or 0 in a.shape:
        raise InputError(f"cannot write {file_label(path)}: ao must be a non-empty (H, W) array, got shape {a.shape}")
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
        raise InputError(f"cannot write {file_label(path)}: bits must be 8 or 16, got {bits!r}")
    a = np.asarray(img)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))) or 0 in a.shape:
        raise InputError(f"cannot write {file_label(path)}: image must be (H, W), (H, W, 3) or (H, W, 4), got shape {a.shape}")
    if bits == 16 and a.ndim == 3:
        raise InputError(f"cannot write {file_label(path)}: 16-bit PNG is supported for grey images only")
    itype = np.uint8 if bits == 8 else np.uint16
    if a.dtype == itype:
        q = np.ascontiguousarray(a)  # already quantised
    else:
        a = _unit_interval("image", a, path)
        q = np.rint(a * np.iinfo(itype).max).astype(itype)

    def write(tmp):
        iio.imwrite(tmp, q, plugin="pillow", extension=".png")

    atomic_write(path, write, "PNG")


# =============================================================================================
# Images to compare (hbao_ref.comparison)
# =============================================================================================


def as_float_array(a, what: str) -> np.ndarray:
    arr = real_array(a, what)
    if arr.ndim not in (2, 3) or 0 in arr.shape:
        raise InputError(f"{what}: expected a non-empty (H, W) or (H, W, C) array, got shape {arr.shape}")
    return arr.astype(np.float64)


_as_float_array = as_float_array  # the name hbao_ref.comparison imports (kept until it imports as_float_array)


def _exr_choice(chans: Mapping[str, np.ndarray], choice: str | None, where: str) -> list[str]:
    """The channel names an EXR image is compared on (see :func:`load_image`)."""
    base = sorted(n for n in chans if not (n.startswith("lo1.") or n.startswith("lo2.")))
    if choice is not None:
        if choice in chans:
            return [choice]
        parts = [c.strip() for c in choice.split(",")]
        if len(parts) > 1 and all(p in chans for p in parts):
            return parts
        group = [n for n in base if n.startswith(choice + ".")]
        if group:
            return group
        raise InputError(f"{where}: no channel {choice!r} (has {', '.join(base)})")
    per_dir = sorted(n for n in base if len(n) >= 3 and n[0] == "k" and n[1:].isdigit())
    if per_dir and len(per_dir) == len(base):
        want = stage_channels("per_direction", n=len(per_dir))
        if per_dir == want:
            return want
    if set(base) == {"X", "Y", "Z"}:
        return ["X", "Y", "Z"]
    if len(base) == 1:
        return base
    if "Y" in base and not {"X", "Z"} & set(base):
        return ["Y"]
    rgb = [c for c in ("R", "G", "B") if c in base]
    if rgb and "R" in rgb:
        first = chans["R"]
        if all(np.array_equal(chans[c], first, equal_nan=True) for c in rgb):
            return ["R"]  # a grey image stored as RGB(A)
    raise InputError(f"{where}: cannot tell which channel to compare (has {', '.join(base)}); "
                     "name it as FILE:CHANNEL")


def load_image(src, *, what: str = "image") -> np.ndarray:
    """An image to compare, as float64 ``(H, W)`` or ``(H, W, C)``.

    Parameters
    ----------
    src : array_like, str, os.PathLike or (path, channel)
        An array, or a file spec ``FILE`` / ``FILE:CHANNEL``
        (:func:`hbao_ref.io.parse_spec`).

        * OpenEXR: a named channel, a ``PREFIX`` (its ``PREFIX.*`` channels) or
          ``A,B,C``; without a name, the stage layouts of ``docs/stages.md``
          (``k00``... per direction, ``X,Y,Z``), a single channel, ``Y``, or
          ``R`` of a grey RGB(A) image. Residual layers ``lo1.*``/``lo2.*``
          (float64 stage dumps and golden outputs) are added back, so golden
          references are read exactly in float64.
        * PNG/TIFF: the grey image, 8/16-bit samples read as ``v / 255`` or
          ``v / 65535``.
    """
    if not isinstance(src, (str, os.PathLike, tuple)):
        return as_float_array(src, what)
    path, choice = parse_spec(src)
    if not path.exists():
        raise InputError(f"{what} '{path}': no such file")
    if path.is_dir():
        raise InputError(f"{what} '{path}': is a directory (compare two stage dumps with compare_stages)")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic == EXR_MAGIC:
        chans = read_exr(path)
        where = f"{what} '{path}'"
        names = _exr_choice(chans, choice, where)
        for n in names:
            if chans[n].dtype.kind != "f":
                raise InputError(f"{where}, channel {n!r}: type {chans[n].dtype} is not half or float")
        return decode_channels(chans, names, where=where)
    values, _w, _int = read_image(src if not isinstance(src, os.PathLike) else path, kind="depth")
    return values.astype(np.float64)
