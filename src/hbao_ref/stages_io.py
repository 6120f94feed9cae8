"""Stage dump directories: one EXR per stage plus a ``stages.json`` index.

Written by ``hbao-ref ao --dump-stages DIR`` and ``scripts/make_golden.py``;
read back by :func:`read_stages` and by :func:`hbao_ref.comparison.load_image`.
The layout of every stage (name, shape, dtype, meaning, algorithm step) is
documented in ``docs/stages.md``; the file layout is:

* ``(H, W)`` stages: channel ``Y``;
* ``(H, W, 3)`` vector stages (``positions``, ``normals``, ``normals_half``):
  channels ``X``, ``Y``, ``Z``;
* ``(H, W, N)`` per-direction stages (``sin_h``, ``sin_t``, ``a_max``,
  ``wao``): channels ``k00``, ``k01``, ... (direction ``k`` of ``N``, two
  digits, three from ``N > 100``).

Those channels hold the value rounded to float32 (round to nearest even):
what a viewer shows and what a float32 port compares against. A float64 stage
also carries two residual layers, ``lo1.<ch>`` and ``lo2.<ch>`` (float32),
such that ``float64(<ch>) + float64(lo1.<ch>) + float64(lo2.<ch>)``, added in
that order in float64, is the float64 value **exactly** (a three-term float32
expansion: 24 + 24 + 5 bits cover float64's 53). That holds for every finite
value with ``2**-97 <= |v| < 3.4e38`` (and for 0, NaN and +-inf, whose
residuals are 0); :func:`write_stages` checks it pixel by pixel and records
``"exact"`` per stage in the index (a stage with values outside that range is
still written, rounded, with ``"exact": false`` and its largest error). Two
float32 terms alone would keep only about 48 bits.

``stages.json``::

    {"format": "hbao-ref stage dump", "version": 1,
     "stages": {"<name>": {"file": "<name>.exr", "layout": "scalar|vector|per_direction",
                           "shape": [H, W(, C)], "dtype": "float64|float32|int64",
                           "channels": [...], "exact": true, "max_error": 0.0,
                           "meaning": "...", "step": "..."}, ...},
     "meta": {...}}

The index is written last, and the whole directory is an output of the run's
output transaction (``hbao_ref.io.output_transaction``): it is written under a
temporary name and renamed into place with the run's other outputs, so a
directory with a ``stages.json`` holds a complete dump. An existing directory
may hold only a stage dump (empty, or its index and the files it lists), which
is replaced as a whole.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .io import InputError, atomic_write, output_transaction, read_exr, read_json, write_exr
from .io.channels import decode_channels, join_float64, split_float64, stage_channels
from ._validate import is_real_dtype
from .stages import STAGE_DOCS  # name -> (layout, meaning, algorithm step): the registry, docs/stages.md

__all__ = [
    "STAGE_DOCS",
    "INDEX_NAME",
    "write_stages",
    "read_stages",
    "read_stage",
    "split_float64",
    "join_float64",
    "stage_channels",
    "decode_channels",
    "content_sha256",
]

INDEX_NAME = "stages.json"
FORMAT = "hbao-ref stage dump"
VERSION = 1


def _layout_of(name: str, a: np.ndarray) -> str:
    if a.ndim == 2:
        return "scalar"
    if a.ndim != 3:
        raise InputError(f"stage {name!r}: expected an (H, W) or (H, W, C) array, got shape {a.shape}")
    known = STAGE_DOCS.get(name)
    if known is not None and known[0] != "scalar":
        return known[0]
    return "vector" if a.shape[2] == 3 else "per_direction"


# ---------------------------------------------------------------------------------------------
# Writing and reading a dump directory
# ---------------------------------------------------------------------------------------------


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def write_stages(directory, stages: Mapping[str, np.ndarray | None], *, meta: Mapping | None = None) -> Path:
    """Write a stage dump: one EXR per stage and the ``stages.json`` index (layout: module docstring).

    Parameters
    ----------
    directory : str or os.PathLike
        Created if missing (its parent must exist). Existing files of the same
        names are replaced, each atomically; the index is written last.
    stages : mapping of str to ndarray or None
        As ``hbao(..., return_stages=True)`` or ``render(..., return_stages=True)``
        return them (``None`` entries, e.g. ``normals_half`` without given
        normals, are listed in the index as ``null`` and get no file).
        float64 stages keep their exact value (``lo1``/``lo2`` residual
        layers); float32 stages are stored as they are; integer stages as
        float32 (exact below ``2**24``; checked).
    meta : mapping, optional
        JSON-able data stored under ``"meta"`` in the index (parameters,
        camera, package version...).

    Returns
    -------
    Path of the index file.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from hbao_ref.stages_io import read_stages, write_stages
    >>> dump = os.path.join(tempfile.mkdtemp(), "dump")
    >>> _ = write_stages(dump, {"ao": np.full((2, 3), 0.75)})
    >>> read_stages(dump)["ao"].tolist()
    [[0.75, 0.75, 0.75], [0.75, 0.75, 0.75]]
    """
    d = Path(os.fspath(directory))
    if not isinstance(stages, Mapping) or not stages:
        raise InputError(f"cannot write stage dump '{d}': expected a non-empty mapping of stage names to arrays")
    # Validate everything before writing anything.
    plan = []
    for name, a in stages.items():
        if not isinstance(name, str) or not name or "/" in name or name.startswith(".") or name == "stages":
            raise InputError(f"cannot write stage dump '{d}': bad stage name {name!r}")
        if a is None:
            plan.append((name, None))
            continue
        arr = np.asarray(a)
        if arr.dtype == bool:
            arr = arr.astype(np.int64)
        if not is_real_dtype(arr.dtype):
            raise InputError(f"cannot write stage dump '{d}': stage {name!r} has dtype {arr.dtype}")
        if arr.ndim not in (2, 3) or 0 in arr.shape:
            raise InputError(f"cannot write stage dump '{d}': stage {name!r} must be (H, W) or (H, W, C), got {arr.shape}")
        if np.issubdtype(arr.dtype, np.integer) and arr.size and np.max(np.abs(arr)) >= 2**24:
            raise InputError(f"cannot write stage dump '{d}': integer stage {name!r} has values beyond 2**24")
        plan.append((name, arr))
    # The directory is an output of the open transaction (hbao_ref.io.output_transaction): written
    # into a temporary directory and renamed into place with the run's other outputs, all or nothing.
    # An existing directory may hold only a stage dump, which is replaced as a whole.
    with output_transaction() as tx:
        tmp = Path(tx.temp_for(d, what="stage dump", directory=True))
        index = {}
        for name, arr in plan:
            if arr is None:
                index[name] = None
                continue
            layout = _layout_of(name, arr)
            n = 1 if arr.ndim == 2 else arr.shape[2]
            names = stage_channels(layout, n=n)
            planes = [arr] if arr.ndim == 2 else [arr[..., c] for c in range(n)]
            chans = {}
            exact, err = True, 0.0
            for cname, p in zip(names, planes):
                if p.dtype == np.float64:
                    hi, lo1, lo2, ok, e = split_float64(p)
                    chans[cname] = hi
                    chans[f"lo1.{cname}"] = lo1
                    chans[f"lo2.{cname}"] = lo2
                    exact &= ok
                    err = max(err, e)
                else:
                    chans[cname] = p.astype(np.float32)
            write_exr(tmp / f"{name}.exr", chans)
            doc = STAGE_DOCS.get(name, (layout, "", ""))
            index[name] = {
                "file": f"{name}.exr",
                "layout": layout,
                "shape": list(arr.shape),
                "dtype": str(arr.dtype),
                "channels": names,
                "exact": exact,
                "max_error": err,
                "meaning": doc[1],
                "step": doc[2],
            }
        out = {"format": FORMAT, "version": VERSION, "stages": index}
        if meta is not None:
            out["meta"] = _jsonable(dict(meta))
        text = json.dumps(out, indent=2) + "\n"

        def write(tmp):
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)

        atomic_write(tmp / INDEX_NAME, write, "stage index")
    return d / INDEX_NAME


def _load_index(directory) -> tuple[Path, dict]:
    d = Path(os.fspath(directory))
    p = d / INDEX_NAME
    if not d.is_dir():
        raise InputError(f"stage dump '{d}': no such directory")
    if not p.is_file():
        raise InputError(f"stage dump '{d}': no {INDEX_NAME} (not a stage dump, or an incomplete one)")
    idx = read_json(p, what=f"stage dump '{d}': index")
    if not isinstance(idx, dict) or idx.get("format") != FORMAT or not isinstance(idx.get("stages"), dict):
        raise InputError(f"stage dump '{d}': {INDEX_NAME} is not a {FORMAT!r} index")
    if idx.get("version") != VERSION:
        raise InputError(f"stage dump '{d}': unsupported version {idx.get('version')!r} (expected {VERSION})")
    return d, idx


def read_stage(directory, name: str) -> np.ndarray | None:
    """One stage of a dump, in its recorded dtype and shape (float64 stages exact)."""
    d, idx = _load_index(directory)
    if name not in idx["stages"]:
        raise InputError(f"stage dump '{d}': no stage {name!r} (has {', '.join(idx['stages'])})")
    return _read_entry(d, name, idx["stages"][name])


def _read_entry(d: Path, name: str, e):
    if e is None:
        return None
    path = d / e["file"]
    chans = read_exr(path)
    a = decode_channels(chans, list(e["channels"]), where=f"stage {name!r} in '{path}'")
    shape = tuple(e["shape"])
    if a.shape != shape:
        raise InputError(f"stage {name!r} in '{path}': shape {a.shape} differs from the index's {shape}")
    return a.astype(np.dtype(e["dtype"]))


def read_stages(directory, *, with_meta: bool = False):
    """Read a stage dump written by :func:`write_stages`.

    Returns
    -------
    dict of str to ndarray or None
        In the index's order, each in its recorded dtype and shape (float64
        stages bit-exact). With ``with_meta``, ``(stages, meta)``.
    """
    d, idx = _load_index(directory)
    out = {name: _read_entry(d, name, e) for name, e in idx["stages"].items()}
    return (out, idx.get("meta", {})) if with_meta else out


def content_sha256(path) -> str:
    """SHA-256 of a file's *content*, independent of how its bytes happen to be encoded.

    * ``.exr``: the decoded pixels. For each channel in sorted name order:
      the name, NUL, the dtype (little-endian numpy code, e.g. ``<f4``), NUL,
      the shape as ``"H,W"``, NUL, then the raw little-endian pixel bytes.
      EXR bytes depend on the zlib/libdeflate build that compressed them, so
      two identical images may differ byte-wise; their pixels do not.
    * ``.json``: the parsed value re-serialised canonically
      (``json.dumps(v, sort_keys=True, separators=(",", ":"))``, UTF-8), so line
      endings and indentation do not matter.
    * anything else: the file's bytes.
    """
    import hashlib

    path = Path(os.fspath(path))
    h = hashlib.sha256()
    suffix = path.suffix.lower()
    if suffix == ".exr":
        chans = read_exr(path)
        for name in sorted(chans):
            a = np.ascontiguousarray(chans[name])
            a = a.astype(a.dtype.newbyteorder("<"), copy=False)
            h.update(name.encode() + b"\0" + a.dtype.str.encode() + b"\0")
            h.update(",".join(map(str, a.shape)).encode() + b"\0")
            h.update(a.tobytes())
    elif suffix == ".json":
        v = json.loads(path.read_text(encoding="utf-8"))
        h.update(json.dumps(v, sort_keys=True, separators=(",", ":")).encode())
    else:
        h.update(path.read_bytes())
    return h.hexdigest()
