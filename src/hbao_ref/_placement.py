"""Where the samples of a direction go, under the sampling options ``spacing_power``, ``jitter`` and
``depth_mip`` (docs/algorithm.md, "Sample placement").

The seed puts sample ``j`` of a direction at ``(j + 1 + s) step`` pixels, ``s``
the pixel's jitter; the tile loop of :mod:`hbao_ref.estimator` keeps that
default path as it is and asks :class:`Placement` for the offsets only when
``params.placed``:

- ``spacing_power = p``: ``(n + 1) step ((j + 1 + s) / (n + 1))^p``
  (XeGTAO's ``s = pow(s, SampleDistributionPower)``);
- ``jitter``: ``s`` per pixel, ``frac(s + frac(k phi))`` per direction,
  ``frac(s + frac((k + j N) phi))`` per step (XeGTAO's ``stepNoise``, the R1
  sequence, ``phi = 0.6180339887498948482``);
- ``depth_mip = "nearest"``: a sample whose texel is inside the image is moved
  to the nearest texel of its footprint (:func:`hbao_ref.depth_mip.nearest_texels`),
  returned as a whole-texel offset, which the sample's snapping keeps exactly.

The slow twin is :mod:`hbao_ref.reference.estimator`. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math

import numpy as np

from .depth_mip import MAX_LEVEL, nearest_texels
from .prepare import sample_counts

__all__: list[str] = []

#: The golden ratio's fractional part, the R1 sequence's step (XeGTAO.hlsli: 0.6180339887498948482).
PHI = 0.6180339887498948482


def jitter_shift(mode: str, k: int, j: int, N: int) -> float:
    """The shift added (mod 1) to the pixel's jitter for direction ``k``, step ``j`` of ``N`` directions."""
    if mode == "pixel":
        return 0.0
    if mode == "direction":
        return (k * PHI) % 1.0
    return ((k + j * N) * PHI) % 1.0


def mip_levels(prep, params):
    """The nearest-texel offsets ``depth_mip="nearest"`` needs for ``prep``: ``(drow, dcol)`` int8 tables
    of shape ``(levels + 1, H * W)`` (None without it), up to the largest footprint any sample has."""
    if params.depth_mip == "none":
        return None
    rpx = prep.radius_px.reshape(-1)
    rpx = rpx[rpx >= 1]
    spacing = 0.0
    if rpx.size:
        if params.step_count == "floor":
            ns, step = sample_counts(rpx, None, params)
            n1, p = ns + 1.0, params.spacing_power
            # The largest spacing of two samples of a pixel: the last (p >= 1) or the first (p < 1) of them.
            widest = 1 - (ns / n1) ** p if p >= 1 else (1 / n1) ** p
            spacing = float(np.max(step * n1 * widest))
        else:  # the SDK's cut step counts: bounded by the radius
            spacing = float(rpx.max())
    half = 0.5 * params.mip_footprint * min(spacing, 1e6)
    top = min(MAX_LEVEL, int(math.floor(math.log2(1.0 + half))))
    H, W = prep.camera.shape
    t = nearest_texels(prep.depth_r.reshape(H, W), levels=top)
    # As whole-texel offsets from each texel (|offset| <= 63: int8), the form the march adds to its samples.
    here = np.arange(H * W, dtype=np.int64)
    tr, tc = np.divmod(t, W)
    hr, hc = np.divmod(here, W)
    return (tr - hr).astype(np.int8), (tc - hc).astype(np.int8)


class Placement:
    """The offsets of one tile's samples (prefix-sliceable like the tile): see the module docstring."""

    def __init__(self, params, tc, jitter64, ns, step_px, dt, levels):
        self.mode = params.jitter
        self.N = params.directions
        self.p = params.spacing_power
        self.scale = params.mip_footprint
        self.dt = dt
        self.j64 = jitter64  # float64 jitter of the tile's pixels (zeros without noise)
        self.ns1 = (ns + 1).astype(dt)
        self.step64 = step_px.astype(np.float64)
        self.tc = tc
        self.levels = levels
        self._cache = {}
        self._bases = {}

    def offsets(self, k, j, n, dx, dy):
        """``(ox, oy)`` pixels of sample ``j`` of direction ``k`` for the first ``n`` pixels (step vector dx, dy)."""
        m, s = self._multiplier(k, j)
        ox, oy = m[:n] * dx[:n], m[:n] * dy[:n]
        if self.levels is None:
            return ox, oy
        return self._nearest(k, j, n, s, ox, oy)

    def _multiplier(self, k, j):
        """Sample j's distance in steps and its jitter, for the whole tile; with jitter="pixel" they do not
        depend on the direction, so they are computed once per step and kept."""
        key = j if self.mode == "pixel" else (k, j)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        if self.mode != "pixel":
            self._cache.clear()
        dt = self.dt
        shift = jitter_shift(self.mode, k, j, self.N)
        s = np.mod(self.j64 + shift, 1.0).astype(dt) if shift else self.j64.astype(dt)
        if self.p == 1.0:
            m = dt(j + 1) + s
        else:
            m = self.ns1 * ((dt(j + 1) + s) / self.ns1) ** dt(self.p)
        self._cache[key] = (m, s)
        return m, s

    def _level_base(self, k, j, s):
        """``L * H * W`` per pixel of the tile: where sample j's level starts in the flat offset tables."""
        key = j if self.mode == "pixel" else (k, j)
        hit = self._bases.get(key)
        if hit is not None:
            return hit
        if self.mode != "pixel":
            self._bases.clear()
        # Half the spacing to the previous sample (same jitter), in pixels, times mip_footprint.
        if self.p == 1.0:
            half = 0.5 * self.step64
        else:
            s64 = s.astype(np.float64)
            ns1 = self.ns1.astype(np.float64)
            half = 0.5 * self.step64 * ns1 * (((j + 1 + s64) / ns1) ** self.p - ((j + s64) / ns1) ** self.p)
        level = np.floor(np.log2(1.0 + self.scale * half))
        dr = self.levels[0]
        base = np.clip(level, 0, dr.shape[0] - 1).astype(np.intp) * dr.shape[1]
        self._bases[key] = base
        return base

    def _nearest(self, k, j, n, s, ox, oy):
        tc = self.tc
        W, H = tc.width, tc.height
        # The sample's texel, as TileConstants.sample snaps it: (col + c, row + r).
        c = np.floor(ox + 0.5)
        r = np.floor(oy + 0.5)
        col = c + tc.col[:n]
        row = r + tc.row[:n]
        inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
        flat = np.where(inside, row * W + col, 0).astype(np.intp)
        flat += self._level_base(k, j, s)[:n]
        dr, dc = self.levels
        ox = np.where(inside, c + dc.reshape(-1)[flat], ox)
        oy = np.where(inside, r + dr.reshape(-1)[flat], oy)
        return ox, oy
