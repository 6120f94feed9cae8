"""Slow, obviously correct per-pixel versions of hbao_ref.blur (the twin of src/hbao_ref/blur.py).

They follow the docstrings of ``hbao_ref.blur`` literally: one pixel, one tap at a time, Python
floats and ``math.exp``. tests/test_blur.py holds the vectorised functions equal to them to 1e-12
in float64. Written from the docstrings and docs/blur.md, not from src/.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["sharpness_of", "ref_blur", "ref_upsample", "ref_nearest_depth", "half_centre", "footprint", "Geometry"]




def _is_valid(z, bd=math.inf):
    return math.isfinite(z) and z > 0 and z < bd


def sharpness_of(zp, profile):
    """HBAO+'s GetSharpness as a factor on the sharpness (docs/blur.md, "The sharpness profile"):
    lerp(scale, 1, saturate((zp - near) / (far - near))); ``profile`` (scale, near, far) or None (1)."""
    if profile is None:
        return 1.0
    scale, near, far = profile
    t = min(max((zp - near) / (far - near), 0.0), 1.0)
    return scale * (1.0 - t) + 1.0 * t


def _range_w(zq, zp, sigma_range, mode, dz=None, profile=None):
    if math.isinf(sigma_range):
        return 1.0
    sr = sigma_range * zp if mode == "relative" else sigma_range
    dz = zq - zp if dz is None else dz
    x = dz * sharpness_of(zp, profile) / sr  # the sharpness 1 / sr, scaled by the profile
    return math.exp(-(x * x) / 2.0)


class Geometry:
    """The geometry terms of issue 15, per pixel and per tap, from their definitions (docs/blur.md).

    * normal term: ``min(1, max(0, n_p . n_q))^power`` with unit normals;
    * plane term: the range term reads ``e = n_p . (P_q - P_p) / A_p`` instead of ``z_q - z_p``:
      ``P_q`` the eye-space point of the sample the tap reads (at that sample's own position and
      depth), ``P_p`` the centre's, ``A_p = n_p . (P(x_p, y_p, 1) - P(x_p, y_p, 0))`` (how far the
      centre's point leaves its own plane per unit of depth; ``|A_p|`` at least 1e-6, sign kept).
    """

    def __init__(self, normals=None, camera=None, power=0.0, reference="depth"):
        self.normals, self.camera, self.power, self.reference = normals, camera, power, reference
        if camera is not None:
            self.coef = tuple(float(c) for c in camera.unproject_coefficients())

    def on(self):
        return self.power > 0 or self.reference == "plane"

    @staticmethod
    def unit(n):
        n = [float(c) for c in n]
        length = math.sqrt(sum(c * c for c in n))
        return [c / length for c in n]

    def normal_w(self, n_p, n_q):
        if self.power == 0:
            return 1.0
        dot = sum(a * b for a, b in zip(self.unit(n_p), self.unit(n_q)))
        return min(1.0, max(0.0, dot)) ** self.power

    def point(self, x, y, d):
        """Eye-space point of pixel position (x, y) at depth d (docs/conventions.md, "Camera")."""
        ax, bx, ay, by = self.coef
        return [(x - self.camera.cx) * (ax * d + bx), -(y - self.camera.cy) * (ay * d + by), -d]

    def residual(self, zq, zp, xq, yq, xp, yp, n_p):
        """The range term's depth difference: ``z_q - z_p``, or the plane residual ``e``."""
        if self.reference != "plane":
            return zq - zp
        n = self.unit(n_p)
        pq, pp = self.point(xq, yq, zq), self.point(xp, yp, zp)
        p1, p0 = self.point(xp, yp, 1.0), self.point(xp, yp, 0.0)
        a = sum(c * (u - v) for c, u, v in zip(n, p1, p0))
        if abs(a) < 1e-6:
            a = 1e-6 if a > 0 else -1e-6
        return sum(c * (u - v) for c, u, v in zip(n, pq, pp)) / a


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
             border="nearest", bd=math.inf, normals=None, camera=None, normal_power=0.0, reference="depth",
             profile=None):
    sigma = (r + 1) / 2 if sigma_s is None else sigma_s
    h, w = ao.shape
    z = [[float(depth[i, j]) for j in range(w)] for i in range(h)]
    valid = [[_is_valid(z[i][j], bd) for j in range(w)] for i in range(h)]
    a = [[min(max(float(ao[i, j]), 0.0), 1.0) if valid[i][j] else 0.0 for j in range(w)] for i in range(h)]
    out = np.ones((h, w))
    geo = Geometry(normals, camera, normal_power, reference)

    def weight(d2, zq, zp, q=None, p=None):
        """``q``, ``p``: the (row, col) of the sample read and of the centre (for the geometry terms)."""
        if not geo.on():
            return _spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode, profile=profile)
        (qi, qj), (pi, pj) = q, p
        e = geo.residual(zq, zp, qj + 0.5, qi + 0.5, pj + 0.5, pi + 0.5, normals[pi, pj])
        return (_spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode, dz=e, profile=profile)
                * geo.normal_w(normals[pi, pj], normals[qi, qj]))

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
                        wt = weight(dx * dx + dy * dy, z[qi][qj], z[i][j], (qi, qj), (i, j))
                        num += wt * a[qi][qj]
                        den += wt
                out[i, j] = min(max(num / den, 0.0), 1.0)
        return out

    def slope_shift(i, j, di, dj, d):
        """HBAO+'s depth slope (reference="slope"): the tap at distance d on the side (di, dj) reads
        its depth minus d times the step to the first tap on that side; None (the tap is dropped) if
        that first tap is background or outside a "skip" border."""
        if reference != "slope" or d == 0:
            return 0.0
        ni, nj = _tap(i + di, h, border), _tap(j + dj, w, border)
        if ni is None or nj is None or not valid[ni][nj]:
            return None
        return (z[ni][nj] - z[i][j]) * d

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
                shift = slope_shift(i, j, 0, 1 if dx > 0 else -1, abs(dx))
                if shift is None:
                    continue
                zq = z[i][qj] - shift
                wt = weight(dx * dx, zq, z[i][j], (i, qj), (i, j))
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
                shift = slope_shift(i, j, 1 if dy > 0 else -1, 0, abs(dy))
                if shift is None:
                    continue
                zq = z[qi][j] - shift
                wt = weight(dy * dy, zq, z[i][j], (qi, j), (i, j))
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


def ref_nearest_depth(ao_h, depth_h, depth_f, *, sigma_range=0.05, mode="relative", border="nearest", bd=math.inf):
    """NVIDIA's nearest-depth upsampling, one full-res pixel at a time (docs/blur.md, "Half resolution").

    The bilinear footprint of full-res pixel i (centre i + 0.5) on the grid of half-res centres
    2q + 1: q0 = floor((i - 0.5) / 2), weights 1 - f and f for q0 and q0 + 1, f = (i - 0.5) / 2 - q0.
    Outside the half image: the edge sample ("nearest") or weight 0 ("skip"). If every tap of
    non-zero weight is valid and within sigma_r of the pixel's depth: bilinear; else the valid tap
    nearest in depth (first on ties); none valid: 1.
    """
    h, w = depth_f.shape
    hh, wh = ao_h.shape
    out = np.ones((h, w))

    def axis(i, n_half):
        u = (i - 0.5) / 2.0
        q0 = math.floor(u)
        f = u - q0
        taps = []
        for q, wt in ((q0, 1.0 - f), (q0 + 1, f)):
            if not 0 <= q < n_half:
                if border == "skip":
                    continue
                q = min(max(q, 0), n_half - 1)
            taps.append((q, wt))
        return taps

    for i in range(h):
        for j in range(w):
            zp = float(depth_f[i, j])
            if not _is_valid(zp, bd):
                continue
            tol = math.inf if math.isinf(sigma_range) else (sigma_range * zp if mode == "relative" else sigma_range)
            taps = [(a, b, wa * wb) for a, wa in axis(i, hh) for b, wb in axis(j, wh)]
            taps = [t for t in taps if t[2] > 0]
            ok = all(_is_valid(float(depth_h[a, b]), bd) and abs(float(depth_h[a, b]) - zp) <= tol for a, b, _ in taps)
            if ok and taps:
                num = sum(wt * min(max(float(ao_h[a, b]), 0.0), 1.0) for a, b, wt in taps)
                out[i, j] = min(max(num / sum(wt for _, _, wt in taps), 0.0), 1.0)
                continue
            best = (math.inf, 1.0)
            for a, b, _ in taps:
                zq = float(depth_h[a, b])
                if _is_valid(zq, bd) and abs(zq - zp) < best[0]:
                    best = (abs(zq - zp), min(max(float(ao_h[a, b]), 0.0), 1.0))
            out[i, j] = best[1]
    return out


def ref_upsample(ao_h, depth_h, depth_f, *, r, sigma_s=None, sigma_range=0.05, mode="relative",
                 separable=True, border="nearest", bd=math.inf, normals_full=None, normals_half=None, camera=None,
                 normal_power=0.0, reference="depth", upsample="joint", profile=None):
    if upsample == "nearest_depth":  # upsample, then the full-resolution blur
        up = ref_nearest_depth(ao_h, depth_h, depth_f, sigma_range=sigma_range, mode=mode, border=border, bd=bd)
        if r == 0:
            return up
        return ref_blur(up, depth_f, r=r, sigma_s=sigma_s, sigma_range=sigma_range, mode=mode, separable=separable,
                        border=border, bd=bd, normals=normals_full, camera=camera, normal_power=normal_power,
                        reference=reference, profile=profile)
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
    geo = Geometry(normals_full, camera, normal_power, reference)

    def weight(d2, zq, zp, q=None, p=None, half=True):
        """``q``: (row, col) of the sample read (half-res if ``half``), ``p``: the full-res centre."""
        if not geo.on():
            return _spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode, profile=profile)
        (qi, qj), (pi, pj) = q, p
        if half:  # a half-res sample lies at the centre of its block, (2b + 1, 2a + 1)
            xq, yq, n_q = half_centre(qj, w), half_centre(qi, h), None if normals_half is None else normals_half[qi, qj]
        else:
            xq, yq, n_q = qj + 0.5, qi + 0.5, normals_full[qi, qj]
        e = geo.residual(zq, zp, xq, yq, pj + 0.5, pi + 0.5, normals_full[pi, pj])
        return (_spatial_w(d2, sigma) * _range_w(zq, zp, sigma_range, mode, dz=e, profile=profile)
                * geo.normal_w(normals_full[pi, pj], n_q))

    def fallback_dz(zq, ac, bc, i, j):
        if reference != "plane":
            return abs(zf[i][j] - zq)
        return abs(geo.residual(zq, zf[i][j], half_centre(bc, w), half_centre(ac, h), j + 0.5, i + 0.5,
                                normals_full[i, j]))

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
                    wt = weight(dx * dx, zh[a][bc], zf[i][j], (a, bc), (i, j))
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
                    wt = weight(dy * dy, zf[qi][j], zf[i][j], (qi, j), (i, j), half=False)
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
                        wt = weight(dx * dx + dy * dy, zh[ac][bc], zf[i][j], (ac, bc), (i, j))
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
                    adz = fallback_dz(zh[ac][bc], ac, bc, i, j)
                    d2 = (half_centre(b, w) - (j + 0.5)) ** 2 + (half_centre(a, h) - (i + 0.5)) ** 2
                    if adz < best[0] or (adz == best[0] and d2 < best[1]):
                        best = (adz, d2, ah[ac][bc])
            out[i, j] = best[2]
    return out
