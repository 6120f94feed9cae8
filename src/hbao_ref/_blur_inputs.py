"""The checks and conversions at the blur's entry (:func:`hbao_ref.cross_bilateral_blur`,
:func:`hbao_ref.bilateral_upsample_blur`): settings, depth, AO and normals.

Each function validates one input (a ``ValueError`` names the parameter, through
:mod:`hbao_ref._validate`) and returns it converted to the working dtype; the passes behind them
(:mod:`hbao_ref._blur_kernel`) trust what these return. Background and dtype rules:
``docs/conventions.md``, ``docs/blur.md`` ("Design decisions").
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ._validate import number as _number
from ._validate import real_image, working_dtype
from .params import BlurParams

__all__ = ["options", "working_dtype", "depth_image", "ao_image", "normals_image"]


def options(params, deprecated, background_depth, half=False):
    """The validated ``BlurParams`` and background depth of a call.

    ``deprecated`` holds the pre-0.2 keyword form (the fields of ``BlurParams`` as keywords): it is
    accepted for one release, with a ``DeprecationWarning``, and only without ``params``.
    """
    if deprecated:
        names = {f.name for f in dataclasses.fields(BlurParams)}
        unknown = sorted(set(deprecated) - names)
        if unknown:
            raise TypeError(f"unexpected keyword argument(s) {', '.join(unknown)}")
        if params is not None:
            raise ValueError(f"give the blur's settings in params (a BlurParams), not also as keywords: "
                             f"{', '.join(sorted(deprecated))}")
        warnings.warn("passing the blur's settings as keywords is deprecated: pass "
                      f"params=BlurParams({', '.join(f'{k}=...' for k in sorted(deprecated))})",
                      DeprecationWarning, stacklevel=3)
        params = BlurParams(**deprecated)
    elif params is None:
        params = BlurParams()
    if not isinstance(params, BlurParams):
        raise ValueError(f"params must be a BlurParams or None, got {type(params).__name__}")
    if params.range_reference == "slope" and (not params.separable or (half and params.upsample == "joint")):
        raise ValueError("range_reference='slope' (HBAO+'s depth slope, per side of a 1-D pass) needs separable=True"
                         + (" and upsample='nearest_depth'" if half else ""))
    return params, _number("background_depth", background_depth, lo=0.0, lo_open=True, allow_inf=True)


def _real_2d(name, x):
    return real_image(name, x, 2)


def depth_image(name, x, work, background_depth):
    """Depth in the working dtype, background replaced by 0, and the validity mask.

    Background (``docs/conventions.md``) is decided on the depth *in the working dtype*: a finite
    float64 depth beyond float32's range is infinite in float32 and so background there. The
    conversion is done without cast-overflow warnings.
    """
    a = real_image(name, x, 2, allow_bool=False)
    big = float(np.finfo(work).max)  # a Python float: comparing 1e300 with a float32 scalar casts it
    # fmax/fmin skip NaN: two reductions tell whether any depth is beyond the working dtype's range
    if a.dtype.kind == "f" and np.finfo(a.dtype).max > big and (np.fmax.reduce(a, axis=None) > big
                                                                 or np.fmin.reduce(a, axis=None) < -big):
        over = np.abs(a) > big  # NaN compares False
        a = np.where(over, np.copysign(np.inf, a), a)
    z = a.astype(work)  # the one copy of the depth
    valid = np.isfinite(z) & (z > 0)
    if background_depth <= big:
        valid &= z < np.float64(background_depth)  # compared in float64: exact for either dtype
    np.copyto(z, work.type(0), where=~valid)
    return z, valid


def ao_image(name, x, valid, work):
    """AO clipped to [0, 1] in the working dtype, 0 at background pixels (whose AO is never read)."""
    a = _real_2d(name, x)
    if a.dtype.kind != "f":
        a = a.astype(np.float64)
    if a.shape != valid.shape:
        raise ValueError(f"{name} has shape {a.shape} but its depth has shape {valid.shape}")
    bad = ~np.isfinite(a) & valid
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite where depth is valid; {name}[{i}, {j}] = {a[i, j]!r}")
    a = np.where(valid, a, 0)  # the one copy of the AO (two with a dtype conversion)
    np.clip(a, 0, 1, out=a)
    return a.astype(work, copy=False)



def normals_image(name, x, valid, work):
    """Unit normals ``(nx, ny, nz)`` (each ``(H, W)`` in the working dtype), 0 at background pixels.

    Normalised in float64 first; a valid pixel's normal must be finite and at least 1e-6 long.
    """
    a = real_image(name, x, 3, allow_bool=False)
    if a.shape != valid.shape + (3,):
        raise ValueError(f"{name} must have shape {valid.shape + (3,)} (H, W, 3) to match the depth, got {a.shape}")
    n = a.astype(np.float64)
    length = np.sqrt(np.sum(np.where(valid[..., None], n, 0.0) ** 2, axis=-1))
    bad = valid & ~(np.isfinite(length) & (length >= 1e-6))
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite and non-zero where depth is valid; {name}[{i}, {j}] = "
                         f"{a[i, j].tolist()!r}")
    n = np.where(valid[..., None], n / np.where(valid, length, 1.0)[..., None], 0.0)
    return tuple(np.ascontiguousarray(n[..., c]).astype(work) for c in range(3))

