"""A nearest-surface depth pyramid at full resolution (docs/algorithm.md, "Sample placement").

Level ``L`` holds, for every texel, the flat index of the *nearest* texel (least
depth) of the square of half-width ``2^L - 1`` texels centred on it, clipped to
the image; ties go to the least flat index, so the answer is the minimum of the
total order ``(depth, row * W + col)`` and does not depend on how it is
computed. ``hbao(..., params)`` with ``depth_mip="nearest"`` moves each sample to
that texel of its footprint: the sample keeps a real surface point (its own
texel's position and depth), so a plane stays a plane, which a min-depth value
read at the sample's own texel would not.

This is hierarchical-Z's min reduction (the nearest surface over a footprint),
kept at full resolution and centred on each texel instead of a power-of-two
MIP chain aligned to blocks; each level is built from the one below by two
separable passes of three candidates, offset by ``2^(L-1)`` texels. XeGTAO
(GameTechDev/XeGTAO, ``XeGTAO.hlsli``) also reads far samples from a depth MIP,
``mipLevel = clamp(log2(sampleOffsetLength) - DepthMIPSamplingOffset, 0, ...)``,
but filters its MIP with a weighted average (``XeGTAO_DepthMIPFilter``), not
the minimum. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import numpy as np

__all__ = ["nearest_texels"]

#: The highest level built: half-width 63 texels (a 127 x 127 footprint).
MAX_LEVEL = 6


def _pick(best_i, best_v, cand_i, cand_v):
    """In place: take the candidate where it is before the best in the order (value, index)."""
    take = (cand_v < best_v) | ((cand_v == best_v) & (cand_i < best_i))
    np.copyto(best_i, cand_i, where=take)
    np.copyto(best_v, cand_v, where=take)


def _shifted(a, off, axis):
    """``a`` read at ``x + off`` along ``axis``, clamped to the edge (a copy made by slicing, no gather)."""
    out = np.empty_like(a)
    n = a.shape[axis]
    k = min(abs(off), n)

    def sl(start, stop):
        return (slice(None),) * axis + (slice(start, stop),)

    if off > 0:
        out[sl(0, n - k)] = a[sl(k, n)]
        out[sl(n - k, n)] = a[sl(n - 1, n)]
    else:
        out[sl(k, n)] = a[sl(0, n - k)]
        out[sl(0, k)] = a[sl(0, 1)]
    return out


def nearest_texels(depth, *, levels: int) -> np.ndarray:
    """Flat index of the nearest texel over a square footprint at each level (the module docstring).

    Parameters
    ----------
    depth : (H, W) array_like
        Depth (any real dtype, NaN-free: background as a large value).
    levels : int
        The highest level, in ``[0, 6]``.

    Returns
    -------
    (levels + 1, H * W) int64 ndarray
        Row ``L``: for each texel (flat, row-major), the flat index of the least
        ``(depth, index)`` in the square of half-width ``2^L - 1`` around it.

    Conventions (flat indices ``row * W + col``): docs/conventions.md.

    >>> import numpy as np
    >>> d = np.array([[3.0, 2.0, 5.0, 1.0]])
    >>> nearest_texels(d, levels=1).tolist()  # level 1: the 3-wide window
    [[0, 1, 2, 3], [1, 1, 3, 3]]
    """
    d = np.asarray(depth)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth must be a non-empty (H, W) array, got shape {d.shape}")
    if not isinstance(levels, (int, np.integer)) or isinstance(levels, bool) or not 0 <= levels <= MAX_LEVEL:
        raise ValueError(f"levels must be an integer in [0, {MAX_LEVEL}], got {levels!r}")
    H, W = d.shape
    out = np.empty((levels + 1, H * W), dtype=np.int64)
    idx = np.arange(H * W, dtype=np.int64).reshape(H, W)
    val = d.copy()
    out[0] = idx.reshape(-1)
    for L in range(1, levels + 1):
        step = 1 << (L - 1)
        # The squares of half-width 2^(L-1) - 1 at x - step, x, x + step (clamped: the clipped square at the
        # edge) tile the square of half-width 2^L - 1 at x, first along rows, then along columns.
        for axis in (1, 0):
            bi, bv = idx.copy(), val.copy()
            for off in (-step, step):
                _pick(bi, bv, _shifted(idx, off, axis), _shifted(val, off, axis))
            idx, val = bi, bv
        out[L] = idx.reshape(-1)
    return out
