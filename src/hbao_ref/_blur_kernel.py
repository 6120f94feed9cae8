"""The blur's kernel: the weights and the accumulation that every blur and upsampling pass shares.

A pass is a list of taps, each a slice of padded arrays aligned with the output grid, and
:func:`accumulate` sums ``w A_q`` and ``w B_q`` over them block of rows by block of rows, with
``w = exp(ln_s - t^2)`` (:class:`Range`: the range term's coefficients). :func:`pass_1d` is one
separable pass and :func:`exact_2d` the exact 2-D filter of the full-resolution blur
(:mod:`hbao_ref._blur_full`); :mod:`hbao_ref.upsample` builds its half-resolution taps from the
same pieces. Everything here trusts its input (checked by :mod:`hbao_ref._blur_inputs`). Design
notes and timings: ``docs/blur.md``; conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math

import numpy as np

from .parallel import resolve_workers, run_parallel

__all__ = ["T_MAX", "SKIP_BACKGROUND", "needed", "Range", "profile_factor", "accumulate", "need_box", "pass_1d", "exact_2d", "finish", "pad_arrays", "pad_normals",
           "ln_spatial", "axis_taps"]

# |dz| * k, with k = 1 / (sqrt(2) sigma_r), beyond which the range weight exp(-t^2) is exactly 0 in
# float32 and in float64 (exp(-1600) underflows in both: float64 reaches its smallest subnormal at
# exp(-745)). Clamping t to this bound therefore changes no weight; it only keeps t^2 finite.
T_MAX = 40.0


class Range:
    """Per-centre coefficients of the range term ``exp(-t^2)``, ``t = (z_q - z_p) * k(p)``.

    ``k = 1 / (sqrt(2) sigma_r)``. ``sigma_r`` is clamped to ``[tiny, max / 1000]`` of the working
    dtype (only absurd inputs reach the clamp) so that ``k`` and ``clip = T_MAX / k`` are finite;
    ``k = 0`` at background centres (their output is overwritten). When ``zmax * kmax`` (a bound on
    ``|t|``) is small enough that ``t^2`` cannot overflow, ``clip`` is ``None`` (the fast path);
    otherwise ``dz`` is clamped to ``[-clip, clip]`` first, which changes no weight (see T_MAX).
    """

    def __init__(self, zc, valid, sigma_range, mode, work, zmax, slack=None, profile=None):
        fi = np.finfo(work)
        lo, hi = float(fi.tiny), float(fi.max) / 1e3
        if mode == "absolute":
            s = min(max(float(sigma_range), lo), hi)
            k = np.asarray(1.0 / (math.sqrt(2.0) * s), dtype=work)
            kmax = float(k)
        else:
            # computed on the rectangle that holds the foreground (needed), 0 around it as at any
            # background centre: elementwise, so the same bits as over the whole grid
            h, w = zc.shape
            box = (0, h, 0, w) if needed(valid) is None else need_box(valid, 0, h)
            k = np.zeros((h, w), dtype=work)
            if box is not None:
                r0, r1, c0, c1 = box

                def band(a):
                    # k = 1 / (sqrt(2) clip(z sigma_r, lo, hi)) on rows a..a+step of the box, in place
                    # (the operations of the plain form, in its order: the same bits); bands in threads
                    sl = (slice(a, min(a + step, r1)), slice(c0, c1))
                    z64 = zc[sl].astype(np.float64)
                    if sigma_range > 1.0:
                        np.minimum(z64, hi / sigma_range, out=z64)
                    np.multiply(z64, sigma_range, out=z64)
                    np.clip(z64, lo, hi, out=z64)
                    np.multiply(z64, math.sqrt(2.0), out=z64)
                    np.divide(1.0, z64, out=z64)
                    np.copyto(k[sl], z64, casting="unsafe", where=valid[sl])

                step = max(1, _BLOCK // max(1, c1 - c0))
                run_parallel(band, range(r0, r1, step), resolve_workers(None))
            kmax = float(k.max())
        if profile is not None:  # the sharpness profile scales k per centre (profile_factor)
            k = np.where(valid, np.asarray(k, np.float64) * profile_factor(zc, *profile), 0.0).astype(work)
            kmax = float(k.max())
        self.k = k
        bound = float(zmax) * kmax  # |t| <= |dz| k <= zmax * kmax (all depths used lie in [0, zmax])
        if slack is not None:  # the plane residual (Geometry): |e| <= zmax (1 + h_max o_max) + g_max o_max
            hs, gs = slack
            bound = (float(zmax) * (1.0 + hs) + gs) * kmax
        if bound * bound < float(fi.max) / 4:
            self.clip = self.neg_clip = None
        else:
            with_k = np.where(k > 0, k, 1).astype(work)
            self.clip = (np.asarray(T_MAX, dtype=work) / with_k).astype(work)
            self.neg_clip = -self.clip

    @staticmethod
    def of(p, zc, valid, work, zmax, slack=None):
        """The :class:`Range` of ``BlurParams`` ``p`` over centres ``zc`` (``None``: no range term)."""
        if math.isinf(p.sigma_range):
            return None
        prof = None if p.range_profile_scale == 1.0 else (p.range_profile_scale, p.range_profile_near, p.range_profile_far)
        return Range(zc, valid, p.sigma_range, p.range_mode, work, zmax, slack, prof)

    def view(self, index):
        """The coefficients of a sub-grid ``zc[index]`` (used by the half-resolution classes)."""
        out = Range.__new__(Range)
        out.k = self.k if self.k.ndim == 0 else self.k[index]
        if self.clip is None:
            out.clip = out.neg_clip = None
        else:
            out.clip = self.clip if self.clip.ndim == 0 else self.clip[index]
            out.neg_clip = -out.clip
        return out



def profile_factor(zc, scale, near, far):
    """HBAO+'s sharpness profile (``Blur_Common.hlsl``, ``GetSharpness``): the factor on the range term's
    sharpness at centre depth ``zc``, ``scale + (1 - scale) clamp((zc - near) / (far - near), 0, 1)``
    (float64)."""
    with np.errstate(over="ignore"):  # a ramp narrower than a depth's ulp: the step, clipped to [0, 1]
        t = np.clip((np.asarray(zc, np.float64) - near) / (far - near), 0.0, 1.0)
    return scale + (1.0 - scale) * t


def _clamped_offsets(n, k):
    """Offset from each index ``i`` of an axis of ``n`` to the sample that tap ``i + k`` reads (border clamped)."""
    i = np.arange(n)
    return (np.clip(i + k, 0, n - 1) - i).astype(np.float64)



def _rows(x, r0, r1):
    """Rows ``r0:r1`` of an array aligned with the output grid (scalars and single rows broadcast)."""
    if np.ndim(x) == 0 or x.shape[0] == 1:
        return x
    return x[r0:r1]


def _cut(x, r0, r1, c0, c1):
    """The rectangle ``r0:r1, c0:c1`` of an array aligned with the output grid (scalars, single rows
    and single columns broadcast)."""
    if np.ndim(x) == 0:
        return x
    if x.shape[0] != 1:
        x = x[r0:r1]
    if x.shape[1] != 1:
        x = x[:, c0:c1]
    return x


# Output elements per block of rows (all taps of a block run before the next block): the working
# set stays cache-resident while the Python overhead per block stays small. 2^16 measured fastest of
# 2^12..2^21 on the development machine, 1.1-1.5x faster than whole-image passes (docs/blur.md).
_BLOCK = 1 << 16


class _Block:
    """One block of :func:`accumulate`'s output, rows ``r0:r1`` and columns ``c0:c1``: its scratch
    (``w`` and ``spares`` more), its views of ``num`` and ``den``, and the centre's depth and range
    constants cut to it."""

    def __init__(self, r0, r1, num, den, zc, rng, work, spares, c0=0, c1=None):
        c1 = num.shape[1] if c1 is None else c1
        self.r0, self.r1, self.c0, self.c1 = r0, r1, c0, c1
        self.w = np.empty((r1 - r0, c1 - c0), dtype=work)
        self.tmp = tuple(np.empty_like(self.w) for _ in range(spares))
        self.nu, self.de = num[r0:r1, c0:c1], den[r0:r1, c0:c1]
        self.zc = self.rows(zc)
        self.rng = rng
        if rng is not None:
            self.k = self.rows(rng.k)
            if rng.clip is not None:
                self.lo, self.hi = self.rows(rng.neg_clip), self.rows(rng.clip)

    def rows(self, x):
        """``x`` (aligned with the output grid, or broadcasting to it) cut to the block."""
        return _cut(x, self.r0, self.r1, self.c0, self.c1)

    def weight(self, ln_s):
        """``w = exp(ln_s - (k clip(w))^2)``, ``w`` holding the tap's depth residual on entry; or
        ``exp(ln_s)`` without a range term."""
        w = self.w
        if self.rng is None:
            w[...] = np.exp(ln_s)
            return
        if self.rng.clip is not None:
            np.clip(w, self.lo, self.hi, out=w)
        np.multiply(w, self.k, out=w)
        np.multiply(w, w, out=w)
        np.subtract(ln_s, w, out=w)
        np.exp(w, out=w)

    def add(self, a_q, b_q):
        """``num += w A_q``, ``den += w B_q`` over the block's rows."""
        tmp = self.tmp[0]
        np.multiply(self.w, self.rows(a_q), out=tmp)
        self.nu += tmp
        np.multiply(self.w, self.rows(b_q), out=tmp)
        self.de += tmp


#: Whether the passes skip the output pixels whose result is thrown away (background: their output
#: is 1, and as taps they weigh 0): :func:`needed` gives the mask the passes compute on. ``False``
#: runs the plain computation over every pixel, the twin the tests hold the skipping bit-equal to.
SKIP_BACKGROUND = True


def needed(valid):
    """The output pixels a pass must compute: ``valid`` (the foreground), or ``None`` (every pixel)
    when :data:`SKIP_BACKGROUND` is off."""
    return valid if SKIP_BACKGROUND else None


def need_box(need, r0, r1):
    """The rectangle ``(r0', r1', c0, c1)`` of rows ``r0:r1`` of the mask ``need`` that holds all of
    its true pixels (the rows from the first to the last that have one, the columns likewise), or
    ``None`` when those rows have none."""
    rows = np.flatnonzero(need[r0:r1].any(axis=1))
    if rows.size == 0:
        return None
    r0, r1 = r0 + int(rows[0]), r0 + int(rows[-1]) + 1
    cols = np.flatnonzero(need[r0:r1].any(axis=0))
    return r0, r1, int(cols[0]), int(cols[-1]) + 1


def _blocks(run, shape, zc, rng, work, workers, spares=1, need=None):
    """``(num, den)``, zero, filled by ``run(block)`` for every :class:`_Block` of rows of ``shape``.

    Blocks of rows are independent (they write disjoint rows of num and den), so they run in
    threads (hbao_ref.parallel) and the result does not depend on the number of workers. With
    ``need`` (a boolean mask of ``shape``) a block is cut to the rectangle of its rows that holds
    every needed pixel (:func:`need_box`), and a block with none is skipped: num and den stay 0
    outside those rectangles. Every element computed goes through the same operations as
    without ``need`` (each of them is elementwise), so it gets the same bits.
    """
    h, w_ = shape
    num = np.zeros(shape, dtype=work)
    den = np.zeros(shape, dtype=work)
    step = max(1, _BLOCK // w_)

    def block(r0):
        r1 = min(r0 + step, h)
        if need is None:
            return run(_Block(r0, r1, num, den, zc, rng, work, spares))
        box = need_box(need, r0, r1)
        if box is not None:
            run(_Block(box[0], box[1], num, den, zc, rng, work, spares, box[2], box[3]))

    run_parallel(block, range(0, h, step), resolve_workers(workers))
    return num, den


def accumulate(taps, zc, rng, shape, work, geo=None, workers=None, need=None):
    """``num = sum_q w A_q``, ``den = sum_q w B_q`` with ``w = exp(ln_s - t^2)`` (or ``exp(ln_s)``).

    ``taps`` yields ``(ln_s, A_q, B_q, z_q)``: the log spatial weight (scalar or array), the tap's
    value and weight multipliers (``A = ao * valid``, ``B = valid`` for a plain pass) and its depth,
    each already aligned with the output grid (a slice of a padded array). The image is processed
    in blocks of rows, all taps of one block at a time. With ``geo`` (a :class:`Geometry`) each tap
    also carries ``((ox, oy), (nx_q, ny_q, nz_q))``: its offset to the sample read (scalars or
    arrays broadcasting to the grid) and that sample's normal; ``t`` then uses the plane residual
    and ``w`` is multiplied by the normal term (see Geometry).

    ``need`` (a boolean mask of ``shape``, or ``None``: every pixel): the output pixels whose sums
    are wanted. Elsewhere ``num`` and ``den`` may be left 0 (see :func:`_blocks`); the sums at the
    needed pixels are the same bits either way.
    """
    if geo is not None:
        return _accumulate_geometry(taps, zc, rng, shape, work, geo, workers, need)
    taps = list(taps)

    def run(b):
        for ln_s, a_q, b_q, z_q in taps:
            if rng is not None:
                np.subtract(b.rows(z_q), b.zc, out=b.w)
            b.weight(b.rows(ln_s))
            b.add(a_q, b_q)

    return _blocks(run, shape, zc, rng, work, workers, need=need)


def _accumulate_geometry(taps, zc, rng, shape, work, geo, workers=None, need=None):
    """:func:`accumulate` with the geometry terms (kept apart so that the seed's blur runs unchanged)."""
    taps = list(taps)
    plane = rng is not None and geo.plane
    power = geo.power

    def zero(o):
        return np.ndim(o) == 0 and float(o) == 0.0

    def run(b):
        w, (tmp, tmp2) = b.w, b.tmp
        if plane:
            coef = geo.h if geo.h is not None else geo.g
            cx, cy = (b.rows(c) for c in coef)
        if power > 0:
            ncx, ncy, ncz = (b.rows(c) for c in geo.n)
        for ln_s, a_q, b_q, z_q, (ox, oy), n_q in taps:
            ln_s = b.rows(ln_s)
            zq = b.rows(z_q)
            if rng is not None:
                np.subtract(zq, b.zc, out=w)
                if plane and not (zero(ox) and zero(oy)):
                    # e = dz + z_q (hx ox + hy oy)  (perspective)  or  dz + gx ox + gy oy  (orthographic)
                    with np.errstate(over="ignore"):  # only reached by absurd depths; then clipped below
                        first = True
                        for c, o in ((cx, ox), (cy, oy)):
                            if zero(o):
                                continue
                            o = b.rows(o)
                            if first:
                                np.multiply(c, o, out=tmp)
                                first = False
                            else:
                                np.multiply(c, o, out=tmp2)
                                tmp += tmp2
                        if geo.h is not None:
                            tmp *= zq
                        w += tmp
            b.weight(ln_s)
            if power > 0:
                nqx, nqy, nqz = (b.rows(c) for c in n_q)
                np.multiply(ncx, nqx, out=tmp)
                np.multiply(ncy, nqy, out=tmp2)
                tmp += tmp2
                np.multiply(ncz, nqz, out=tmp2)
                tmp += tmp2
                np.clip(tmp, 0, 1, out=tmp)
                w *= _power(tmp, power, tmp2)
            b.add(a_q, b_q)

    return _blocks(run, shape, zc, rng, work, workers, spares=2, need=need)


def _power(x, p, spare):
    """``x ** p`` for ``x`` in [0, 1], overwriting ``x`` (and ``spare``): binary exponentiation for an
    integral ``p`` (a few multiplies; ``np.power`` costs about as much as the rest of a tap), else
    ``np.power``."""
    if p != int(p):
        return np.power(x, p, out=x)
    e, have = int(p), False
    while e:
        if e & 1:
            if have:
                np.multiply(spare, x, out=spare)
            else:
                spare[...] = x
                have = True
        e >>= 1
        if e:
            np.multiply(x, x, out=x)
    return spare


def pad_normals(n, pad_width, border):
    """Pad the three normal components like ``pad_arrays`` pads depth (the outside has zero weight under "skip")."""
    if n is None:
        return None
    return tuple(np.pad(c, pad_width, mode="edge") for c in n)


def pad_arrays(arrays, pad_width, border):
    """Pad ``(A, B, z)``: ``"nearest"`` repeats the edge; ``"skip"`` gives the outside zero weight."""
    a, b, z = arrays
    if border == "nearest":
        return tuple(np.pad(x, pad_width, mode="edge") for x in (a, b, z))
    return (np.pad(a, pad_width), np.pad(b, pad_width), np.pad(z, pad_width, mode="edge"))


def ln_spatial(d, sigma):
    """``ln`` of the spatial Gaussian, ``-d^2 / (2 sigma^2)`` (``d`` in full-resolution pixels)."""
    return -(np.asarray(d, dtype=np.float64) ** 2) / (2.0 * sigma * sigma)


def axis_taps(lo, hi, n, border, ln):
    """The offsets ``k`` in ``[lo, hi]`` of one axis that can matter on an axis of ``n`` samples.

    Returns ``(k, ln_w)`` pairs, ``ln_w`` the log spatial weight ``ln(k)`` (a scalar). An offset
    ``k >= n - 1`` reads, for every sample ``i`` in ``[0, n)``, a tap at or beyond the last one
    (``k <= -(n - 1)``: at or before the first), so a kernel wider than the axis does no more work
    than the axis' size can matter:

    * ``border="skip"``: offsets with ``|k| >= n`` read nothing and are dropped (exact);
    * ``border="nearest"``: all of ``n - 1 .. hi`` read the same edge sample (value, depth, valid),
      so they are one tap at ``k = n - 1`` whose weight is the sum of theirs,
      ``ln_w = logsumexp(ln(k))`` (the same sum, added in another order); likewise below.

    When the kernel fits (``-(n - 1) <= lo``, ``hi <= n - 1``) every offset is returned as it is.
    """
    top = n - 1
    if lo >= -top and hi <= top:
        return [(k, ln(k)) for k in range(lo, hi + 1)]
    inner = range(max(lo, -top), min(hi, top) + 1)
    if border == "skip":
        return [(k, ln(k)) for k in inner]

    def merged(ks):
        v = np.array([ln(k) for k in ks], dtype=np.float64)
        m = float(v.max())
        return m + math.log(float(np.exp(v - m).sum()))

    if top == 0:  # one sample: every offset reads it
        return [(0, merged(range(lo, hi + 1)))]
    out = []
    for k in inner:
        if k == top and hi > top:
            out.append((k, merged(range(top, hi + 1))))
        elif k == -top and lo < -top:
            out.append((k, merged(range(lo, -top + 1))))
        else:
            out.append((k, ln(k)))
    return out


def pass_1d(a, b, z, rng, r, sigma, border, axis, work, geo=None, workers=None, need=None, slope=False):
    """One separable pass along ``axis`` (1 = X, 0 = Y) over the full-resolution grid (``need``: see
    :func:`accumulate`). ``slope``: HBAO+'s depth slope (``Blur_Common.hlsl``, ``USE_DEPTH_SLOPE``):
    tap ``k`` reads the depth ``z_q - s |k|``, ``s`` the depth step to the first tap on its side
    (``z_{+-1} - z_p``); where that first tap is background (HBAO+: a slope to the far plane) or
    outside a ``"skip"`` border, every tap of that side weighs 0."""
    h, w = a.shape
    n = w if axis == 1 else h
    if slope:  # every offset keeps its own R: no merging of the taps beyond the image
        ln_s = ln_spatial(np.arange(-r, r + 1), sigma)
        ks = [(k, float(ln_s[k + r])) for k in range(-r, r + 1)]
    elif r <= n - 1:
        ln_s = ln_spatial(np.arange(-r, r + 1), sigma)
        ks = [(k, float(ln_s[k + r])) for k in range(-r, r + 1)]
    else:  # the kernel is wider than the image: the taps that can matter (axis_taps)
        ks = axis_taps(-r, r, n, border, lambda k: float(ln_spatial(k, sigma)))
    e = max(abs(k) for k, _ in ks)
    pw = ((0, 0), (e, e)) if axis == 1 else ((e, e), (0, 0))
    ap, bp, zp = pad_arrays((a, b, z), pw, border)
    if geo is not None:
        npad = pad_normals(geo.n if geo.power > 0 else None, pw, border)

    def cut(k):
        return (slice(None), slice(e + k, e + k + w)) if axis == 1 else (slice(e + k, e + k + h), slice(None))

    if slope and r > 0:
        side, keep = {}, {}
        for s in (1, -1):
            sl = cut(s)
            keep[s] = (bp[sl] > 0).astype(work)
            side[s] = np.where(keep[s] > 0, zp[sl] - z, 0).astype(work)

    def taps():
        for k, ln_w in ks:
            sl = cut(k)
            aq, bq, zq = ap[sl], bp[sl], zp[sl]
            if slope and k != 0:
                s = 1 if k > 0 else -1
                aq, bq, zq = aq * keep[s], bq * keep[s], (zq - side[s] * abs(k)).astype(work)
            if geo is None:
                yield ln_w, aq, bq, zq
                continue
            o = _clamped_offsets(n, k).astype(work)  # to the sample read (the edge one beyond the border)
            off = (o[None, :], 0.0) if axis == 1 else (0.0, o[:, None])
            yield ln_w, aq, bq, zq, off, None if npad is None else tuple(c[sl] for c in npad)

    return accumulate(taps(), z, rng, a.shape, work, geo, workers, need)


def exact_2d(a, b, z, rng, r, sigma, border, work, geo=None, need=None):
    """The exact non-separable ``(2r+1)^2`` filter over the full-resolution grid (``need``: see
    :func:`accumulate`)."""
    h, w = a.shape

    def extra(ky, kx, sl):
        oy, ox = _clamped_offsets(h, ky).astype(work)[:, None], _clamped_offsets(w, kx).astype(work)[None, :]
        return (ox, oy), None if npad is None else tuple(c[sl] for c in npad)

    if r <= min(h, w) - 1:
        ap, bp, zp = pad_arrays((a, b, z), ((r, r), (r, r)), border)
        npad = None if geo is None else pad_normals(geo.n if geo.power > 0 else None, ((r, r), (r, r)), border)

        def taps():
            for ky in range(-r, r + 1):
                for kx in range(-r, r + 1):
                    sl = (slice(r + ky, r + ky + h), slice(r + kx, r + kx + w))
                    if geo is None:
                        yield -(kx * kx + ky * ky) / (2.0 * sigma * sigma), ap[sl], bp[sl], zp[sl]
                    else:
                        yield (-(kx * kx + ky * ky) / (2.0 * sigma * sigma), ap[sl], bp[sl], zp[sl],
                               *extra(ky, kx, sl))

        return accumulate(taps(), z, rng, a.shape, work, geo, need=need)
    # Wider than the image: the 2-D Gaussian is a product, so each axis' taps merge on their own
    # (the merged taps read one edge sample, at one position, so the geometry terms merge too).
    ln1 = lambda k: -(k * k) / (2.0 * sigma * sigma)  # noqa: E731
    ys, xs = axis_taps(-r, r, h, border, ln1), axis_taps(-r, r, w, border, ln1)
    ey, ex = max(abs(k) for k, _ in ys), max(abs(k) for k, _ in xs)
    ap, bp, zp = pad_arrays((a, b, z), ((ey, ey), (ex, ex)), border)
    npad = None if geo is None else pad_normals(geo.n if geo.power > 0 else None, ((ey, ey), (ex, ex)), border)

    def taps_wide():
        for ky, ln_y in ys:
            for kx, ln_x in xs:
                sl = (slice(ey + ky, ey + ky + h), slice(ex + kx, ex + kx + w))
                if geo is None:
                    yield ln_y + ln_x, ap[sl], bp[sl], zp[sl]
                else:
                    yield (ln_y + ln_x, ap[sl], bp[sl], zp[sl], *extra(ky, kx, sl))

    return accumulate(taps_wide(), z, rng, a.shape, work, geo, need=need)



def finish(num, den, valid, work):
    out = np.ones(num.shape, dtype=work)
    np.divide(num, den, out=out, where=valid & (den > 0))
    np.clip(out, 0, 1, out=out)
    return out
