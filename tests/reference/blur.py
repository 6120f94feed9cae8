"""Slow, obviously correct per-pixel versions of hbao_ref.blur (the twin of src/hbao_ref/blur.py).

They follow the docstrings of ``hbao_ref.blur`` literally: one pixel, one tap at a time, Python
floats and ``math.exp``. tests/test_blur.py holds the vectorised functions equal to them to 1e-12
in float64. Written from the docstrings and docs/blur.md, not from src/.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ref_blur", "ref_upsample", "half_centre", "footprint"]




def _is_valid(z, bd=math.inf):
    return math.isfinite(z) and z > 0 and z < bd


def _range_w(zq, zp, sigma_range, mode):
    if math.isinf(sigma_range):
        return 1.0
    sr = sigma_range * zp if mode == "relative" else sigma_range
    return math.exp(-((zq - zp) ** 2) / (2.0 * sr * sr))


def _spatial_w(d2, sigma):
    return math.exp(-d2 / (2.0 * sigma * sigma))


def _tap(i, n, border):
    """Index of tap ``i`` in ``[0, n)``: clamped ("nearest") or None when outside ("skip")."""
    if 0 <= i < n:
        return i
    if border == "nearest":
        return min(max(i, 0), n - 1)
    return None


def ref_blur(ao, depth, *, r, sigma_s=None, sigma_range=0.05, mode="relative", separable=True,
             border="nearest", bd=math.inf):
    sigma = (r + 1) / 2 if sigma_s is None else sigma_s
    h, w = ao.shape
    z = [[float(depth[i, j]) for j in range(w)] for i in range(h)]
    valid = [[_is_valid(z[i][j], bd) for j in range(w)] for i in range(h)]
    a = [[min(max(float(ao[i, j]), 0.0), 1.0) if valid[i][j] else 0.0 for j in range(w)] for i in range(h)]
    out = np.ones((h, w))

    def weight(d2, zq, zp):
        return _spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode)

    if not separable:
        for i in range(h):
            for j in range(w):
                if not valid[i][j]:
                    continue
                num = den = 0.0
                for dy in range(-r, r + 1):
                    for dx in range(-r, r + 1):
                        qi, qj = _tap(i + dy, h, border), _tap(j + dx, w, border)
                        if qi is None or qj is None or not valid[qi][qj]:
                            continue
                        wt = weight(dx * dx + dy * dy, z[qi][qj], z[i][j])
                        num += wt * a[qi][qj]
                        den += wt
                out[i, j] = min(max(num / den, 0.0), 1.0)
        return out

    t = [[0.0] * w for _ in range(h)]
    for i in range(h):  # X pass
        for j in range(w):
            if not valid[i][j]:
                continue
            num = den = 0.0
            for dx in range(-r, r + 1):
                qj = _tap(j + dx, w, border)
                if qj is None or not valid[i][qj]:
                    continue
                wt = weight(dx * dx, z[i][qj], z[i][j])
                num += wt * a[i][qj]
                den += wt
            t[i][j] = num / den
    for i in range(h):  # Y pass over the X-pass output
        for j in range(w):
            if not valid[i][j]:
                continue
            num = den = 0.0
            for dy in range(-r, r + 1):
                qi = _tap(i + dy, h, border)
                if qi is None or not valid[qi][j]:
                    continue
                wt = weight(dy * dy, z[qi][j], z[i][j])
                num += wt * t[qi][j]
                den += wt
            out[i, j] = min(max(num / den, 0.0), 1.0)
    return out


def half_centre(q, n_full):
    """Centre of half-res index q in full-res pixel coordinates: 2q + 1, the half camera's regular grid."""
    return 2.0 * q + 1.0


def footprint(i, r):
    """Half-res indices whose block {2q, 2q+1} overlaps the full-res window [i - r, i + r]."""
    return [q for q in range(i // 2 - r - 2, i // 2 + r + 3) if 2 * q + 1 >= i - r and 2 * q <= i + r]


def ref_upsample(ao_h, depth_h, depth_f, *, r, sigma_s=None, sigma_range=0.05, mode="relative",
                 separable=True, border="nearest", bd=math.inf):
    sigma = (r + 1) / 2 if sigma_s is None else sigma_s
    h, w = depth_f.shape
    hh, wh = ao_h.shape
    assert (hh, wh) == ((h + 1) // 2, (w + 1) // 2)
    zf = [[float(depth_f[i, j]) for j in range(w)] for i in range(h)]
    vf = [[_is_valid(zf[i][j], bd) for j in range(w)] for i in range(h)]
    zh = [[float(depth_h[a, b]) for b in range(wh)] for a in range(hh)]
    vh = [[_is_valid(zh[a][b], bd) for b in range(wh)] for a in range(hh)]
    ah = [[min(max(float(ao_h[a, b]), 0.0), 1.0) if vh[a][b] else 0.0 for b in range(wh)] for a in range(hh)]
    out = np.ones((h, w))

    def weight(d2, zq, zp):
        return _spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode)

    if separable:
        n_x = [[0.0] * w for _ in range(h)]
        d_x = [[0.0] * w for _ in range(h)]
        for i in range(h):  # X pass: full-res pixel, half-res row i // 2, sums kept
            a = i // 2
            for j in range(w):
                if not vf[i][j]:
                    continue
                for b in footprint(j, r):
                    bc = _tap(b, wh, border)
                    if bc is None or not vh[a][bc]:
                        continue
                    dx = half_centre(b, w) - (j + 0.5)
                    wt = weight(dx * dx, zh[a][bc], zf[i][j])
                    n_x[i][j] += wt * ah[a][bc]
                    d_x[i][j] += wt
    for i in range(h):
        for j in range(w):
            if not vf[i][j]:
                continue
            num = den = 0.0
            if separable:
                for dy in range(-r, r + 1):  # Y pass at full resolution over the carried sums
                    qi = _tap(i + dy, h, border)
                    if qi is None or not vf[qi][j]:
                        continue
                    wt = weight(dy * dy, zf[qi][j], zf[i][j])
                    num += wt * n_x[qi][j]
                    den += wt * d_x[qi][j]
            else:
                for a in footprint(i, r):
                    ac = _tap(a, hh, border)
                    if ac is None:
                        continue
                    dy = half_centre(a, h) - (i + 0.5)
                    for b in footprint(j, r):
                        bc = _tap(b, wh, border)
                        if bc is None or not vh[ac][bc]:
                            continue
                        dx = half_centre(b, w) - (j + 0.5)
                        wt = weight(dx * dx + dy * dy, zh[ac][bc], zf[i][j])
                        num += wt * ah[ac][bc]
                        den += wt
            if den > 0:
                out[i, j] = min(max(num / den, 0.0), 1.0)
                continue
            # Fallback: the valid footprint tap nearest in depth, then in space, then first; else 1.
            best = (math.inf, math.inf, 1.0)
            for a in footprint(i, r):
                ac = _tap(a, hh, border)
                if ac is None:
                    continue
                for b in footprint(j, r):
                    bc = _tap(b, wh, border)
                    if bc is None or not vh[ac][bc]:
                        continue
                    adz = abs(zf[i][j] - zh[ac][bc])
                    d2 = (half_centre(b, w) - (j + 0.5)) ** 2 + (half_centre(a, h) - (i + 0.5)) ** 2
                    if adz < best[0] or (adz == best[0] and d2 < best[1]):
                        best = (adz, d2, ah[ac][bc])
            out[i, j] = best[2]
    return out
