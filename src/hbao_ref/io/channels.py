"""Stage channels in OpenEXR: a float64 value as three float32 terms, and the channel names of a layout.

Part of :mod:`hbao_ref.io`, pure arrays in and out. A float64 stage is stored as its value rounded to
float32 in channel ``<ch>`` plus two float32 residual layers ``lo1.<ch>`` and ``lo2.<ch>`` whose sum,
in that order in float64, is the value exactly (:func:`split_float64`, :func:`join_float64`); a
stage's channels are ``Y``, ``X, Y, Z`` or ``k00, k01, ...`` (:func:`stage_channels`). The dump
directories that use them: :mod:`hbao_ref.stages_io`, ``docs/stages.md``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .._compat import keyword_only_options
from ._files import InputError

__all__ = ["VECTOR_CHANNELS", "RESIDUAL_LAYERS", "split_float64", "join_float64", "stage_channels", "decode_channels"]

#: The channels of an ``(H, W, 3)`` stage.
VECTOR_CHANNELS = ("X", "Y", "Z")
#: The residual layers of a float64 stage: ``lo1.<ch>``, ``lo2.<ch>``.
RESIDUAL_LAYERS = ("lo1", "lo2")


# ---------------------------------------------------------------------------------------------
# float64 <-> three float32 terms
# ---------------------------------------------------------------------------------------------


def split_float64(a) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, float]:
    """Split float64 values into float32 ``(hi, lo1, lo2)`` with ``hi + lo1 + lo2 == a`` (in float64).

    Returns ``(hi, lo1, lo2, exact, max_error)``. Non-finite values go to
    ``hi`` with zero residuals. ``exact`` is False when some finite value
    lies outside ``[2**-97, 3.4e38)`` in magnitude (float32 cannot carry all
    its bits); ``max_error`` is then the largest absolute reconstruction error.

    >>> import numpy as np
    >>> from hbao_ref.stages_io import join_float64, split_float64
    >>> x = np.array([1 / 3, np.pi])
    >>> hi, lo1, lo2, exact, max_error = split_float64(x)
    >>> hi.dtype, exact
    (dtype('float32'), True)
    >>> bool(np.array_equal(join_float64(hi, lo1, lo2), x))
    True
    """
    x = np.asarray(a, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        hi = x.astype(np.float32)
        fin = np.isfinite(x) & np.isfinite(hi)
        r1 = np.where(fin, x - hi.astype(np.float64), 0.0)
        lo1 = r1.astype(np.float32)
        r2 = r1 - lo1.astype(np.float64)
        lo2 = r2.astype(np.float32)
    back = join_float64(hi, lo1, lo2)
    same = (back == x) | (np.isnan(back) & np.isnan(x))
    exact = bool(np.all(same))
    if exact:
        err = 0.0
    else:
        with np.errstate(invalid="ignore"):
            d = np.abs(back - x)
        d = d[~same]
        err = float(np.max(np.where(np.isfinite(d), d, np.inf))) if d.size else 0.0
    return hi, lo1, lo2, exact, err


def join_float64(hi, *lo) -> np.ndarray:
    """``hi + lo1 + lo2`` in float64 (the inverse of :func:`split_float64`), ``lo = (lo1, lo2)``;
    missing (or ``None``) terms are 0."""
    out = np.asarray(hi, dtype=np.float64).copy()
    with np.errstate(invalid="ignore"):
        for t in lo:
            if t is not None:
                t = np.asarray(t, dtype=np.float64)
                add = np.isfinite(out) & (t != 0)  # adding +0 would turn -0.0 into +0.0
                out[add] = out[add] + t[add]
    return out


# ---------------------------------------------------------------------------------------------
# Layouts
# ---------------------------------------------------------------------------------------------


@keyword_only_options
def stage_channels(layout: str, *, n: int = 1) -> list[str]:
    """Channel names of a stage: ``["Y"]``, ``["X", "Y", "Z"]`` or ``["k00", ..., "k<N-1>"]``."""
    if layout == "scalar":
        return ["Y"]
    if layout == "vector":
        return list(VECTOR_CHANNELS)
    if layout == "per_direction":
        width = max(2, len(str(n - 1)))
        return [f"k{k:0{width}d}" for k in range(n)]
    raise InputError(f"unknown stage layout {layout!r}")


@keyword_only_options
def decode_channels(chans: Mapping[str, np.ndarray], names: list[str], *, where: str = "file") -> np.ndarray:
    """Stack the named channels (with their ``lo1.``/``lo2.`` residuals when present) into float64.

    ``(H, W)`` for one name, ``(H, W, C)`` otherwise.
    """
    out = []
    for c in names:
        if c not in chans:
            raise InputError(f"{where}: missing channel {c!r} (has {', '.join(sorted(chans))})")
        terms = [chans.get(f"{lo}.{c}") for lo in RESIDUAL_LAYERS]
        out.append(join_float64(chans[c], *terms))
    shapes = {a.shape for a in out}
    if len(shapes) != 1:
        raise InputError(f"{where}: channels have different sizes")
    return out[0] if len(out) == 1 else np.stack(out, axis=-1)
