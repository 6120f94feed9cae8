"""The full-resolution cross bilateral blur on checked arrays: the banded separable path, the
whole-image passes (with the geometry terms) and the exact 2-D filter.

:func:`cross_bilateral` is the body of :func:`hbao_ref.cross_bilateral_blur` once its inputs are
checked and converted (:mod:`hbao_ref._blur_inputs`); :func:`hbao_ref.bilateral_upsample_blur`'s
``upsample="nearest_depth"`` path calls it too. Design notes and timings: ``docs/blur.md``.
"""

from __future__ import annotations


import numpy as np

from ._blur_kernel import Range, accumulate, exact_2d, finish, ln_spatial, needed, pad_arrays, pass_1d
from .parallel import resolve_workers, run_parallel

__all__ = ["BAND", "separable_bands", "cross_bilateral"]

#: Output rows of a band of :func:`separable_bands`: about 2^19 elements (2 MiB of float32), so that
#: a band's arrays stay in the cache between its passes (docs/performance.md, "The blur in bands").
BAND = 1 << 19


def separable_bands(a, b, z, valid, p, work):
    """The separable blur (X pass, normalise, Y pass, finish) band by band, no whole-image pass.

    A band of output rows ``r0:r1`` needs the X pass of rows ``r0 - r .. r1 + r`` (clipped to the
    image; the Y pass pads beyond the image's top and bottom as the whole-image pass does), so each
    band recomputes the X pass on its ``2 r`` halo rows. Every element goes through the same
    operations in the same order as in the whole-image passes (the X pass is row by row, the range
    coefficients pixel by pixel; ``Range``'s clip, decided per band, changes no weight): the same
    bits. Bands run in threads (:mod:`hbao_ref.parallel`), each band's passes in one thread.

    Background is skipped (:func:`hbao_ref._blur_kernel.needed`): a band without foreground is 1
    (what ``finish`` gives there), and each pass computes only the rectangles of its blocks that
    hold foreground pixels; a background pixel's X-pass value is 0 (``t``) and its output 1 either
    way, and background taps add ``w * 0 = +0`` to the sums. So the bits are those of the full
    computation.
    """
    h, w = z.shape
    r, sigma, border = p.radius_px, p.effective_sigma_spatial, p.border
    rows = max(1, BAND // w)
    zmax = z.max()
    ln_s = ln_spatial(np.arange(-r, r + 1), sigma)
    ks = [(k, float(ln_s[k + r])) for k in range(-r, r + 1)]
    out = np.empty((h, w), dtype=work)

    def band(r0):
        r1 = min(r0 + rows, h)
        if needed(valid) is not None and not valid[r0:r1].any():
            out[r0:r1] = 1
            return
        lo, hi = max(0, r0 - r), min(h, r1 + r)
        zb, vb = z[lo:hi], valid[lo:hi]
        rng = Range.of(p, zb, vb, work, zmax)
        num, den = pass_1d(a[lo:hi], b[lo:hi], zb, rng, r, sigma, border, 1, work, workers=1, need=needed(vb))
        t = np.zeros(zb.shape, dtype=work)
        np.divide(num, den, out=t, where=vb)  # den >= 1 where valid (see cross_bilateral_blur's Notes)
        # Y pass over rows r0 - r .. r1 + r of t, padded where they leave the image (as pass_1d pads)
        tp, bp, zp = pad_arrays((t, b[lo:hi], zb), ((r - (r0 - lo), r - (hi - r1)), (0, 0)), border)
        n = r1 - r0
        taps = [(ln_w, tp[r + k:r + k + n], bp[r + k:r + k + n], zp[r + k:r + k + n]) for k, ln_w in ks]
        sub = None if rng is None else rng.view((slice(r0 - lo, r1 - lo), slice(None)))
        num, den = accumulate(taps, z[r0:r1], sub, (n, w), work, workers=1, need=needed(valid[r0:r1]))
        out[r0:r1] = finish(num, den, valid[r0:r1], work)

    run_parallel(band, range(0, h, rows), resolve_workers(None))
    return out



def cross_bilateral(a, z, valid, p, work, geo=None):
    """The cross bilateral blur of checked arrays (the body of :func:`hbao_ref.cross_bilateral_blur`).

    ``a``: AO in ``[0, 1]``, 0 at background pixels; ``z``: depth, 0 at background; ``valid``: the
    foreground mask, with at least one pixel; all ``(H, W)`` in the working dtype ``work``
    (:mod:`hbao_ref._blur_inputs` gives them). ``p`` is the call's ``BlurParams`` and ``geo`` its
    :class:`hbao_ref._blur_geometry.Geometry` (``None``: the depth-only blur). Trusts its input.
    """
    r, sigma = p.radius_px, p.effective_sigma_spatial
    b = valid.astype(work)
    slope = p.range_reference == "slope"  # separable (checked by _blur_inputs)
    if p.separable and geo is None and r <= min(z.shape) - 1 and not slope:
        return separable_bands(a, b, z, valid, p, work)
    # the slope's residual z_q - z_p - s R lies in [-zmax (1 + r), zmax (1 + r)]: the plane's slack form
    rng = Range.of(p, z, valid, work, z.max(), (float(r), 0.0) if slope else None if geo is None else geo.slack)

    if p.separable:
        num, den = pass_1d(a, b, z, rng, r, sigma, p.border, 1, work, geo, need=needed(valid), slope=slope)
        t = np.zeros(z.shape, dtype=work)
        np.divide(num, den, out=t, where=valid)  # den >= 1 where valid (see Notes; >= 0.99 with normals)
        num, den = pass_1d(t, b, z, rng, r, sigma, p.border, 0, work, geo, need=needed(valid), slope=slope)
    else:
        num, den = exact_2d(a, b, z, rng, r, sigma, p.border, work, geo, need=needed(valid))
    return finish(num, den, valid, work)
