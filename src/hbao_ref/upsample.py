"""Joint bilateral upsampling of half-resolution AO to full resolution [Kopf et al. 07].

The seed, "Filtering and resolution" (docs/algorithm.md, "Blur"): AO is
computed at half resolution from a half-resolution depth image; the blur still
runs at full resolution and reads full-resolution eye depth, which stops AO
bleeding across edges. :func:`bilateral_upsample_blur` is the cross bilateral
blur of :mod:`hbao_ref.blur` (same weights, same :class:`~hbao_ref.BlurParams`)
whose taps are half-resolution pixels; it is re-exported from
:mod:`hbao_ref.blur`. Grid and pixel conventions: ``docs/conventions.md``;
design notes: ``docs/blur.md``; the slow twin is ``tests/reference/blur.py``.

``BlurParams.upsample="nearest_depth"`` upsamples by NVIDIA's nearest-depth rule first,
then runs the full-resolution blur.

References
----------
Kopf, J., Cohen, M. F., Lischinski, D., & Uyttendaele, M. (2007). Joint bilateral upsampling. SIGGRAPH.
Bavoil, L., Sainz, M., & Dimitrov, R. (2008). Image-space horizon-based ambient occlusion. SIGGRAPH talks.
Jansen, J., & Bavoil, L. (2011). Fast rendering of opacity-mapped particles using DirectX 11 tessellation
and mixed resolutions. NVIDIA SDK 11 white paper (nearest-depth upsampling).
"""

from __future__ import annotations

import math

import numpy as np

from ._errstate import own_errstate
from ._blur_full import cross_bilateral
from ._blur_geometry import Geometry, geometry
from ._blur_inputs import ao_image, depth_image, normals_image, options, working_dtype
from ._blur_kernel import (Range, accumulate, axis_taps, finish, ln_spatial, need_box, needed, pad_arrays, pad_normals,
                           pass_1d)
from .blur_units import half_resolution_shape
from .params import BlurParams

__all__ = ["bilateral_upsample_blur"]


def _half_centres(q, n_full):
    """Full-resolution coordinate of the centre of half-resolution index ``q`` (any integer).

    Always ``2q + 1``, the middle of the block ``2q..2q+1``, also for the last block of an odd
    size (which covers one pixel): that is where the half-resolution camera
    (:func:`hbao_ref.half_camera`) puts the pixel, so where its AO was computed. Indices outside
    the image (virtual taps of ``border="nearest"``) lie on the same regular grid.
    """
    del n_full  # the grid is regular; kept for the callers' symmetry
    return 2.0 * np.asarray(q) + 1.0


def _tap_range(parity, r):
    """Half-res offsets ``k`` (relative to ``i // 2``) whose block overlaps ``[i - r, i + r]``, ``i % 2 == parity``.

    Block ``a`` covers ``2a, 2a+1``; it overlaps iff ``2a + 1 >= i - r`` and ``2a <= i + r``, i.e.
    ``ceil((parity - r - 1) / 2) <= k <= floor((parity + r) / 2)``. Equivalently: the taps whose
    (regular) centre is within ``r + 0.5`` full-res pixels of the centre of ``i``.
    """
    return -((r + 1 - parity) // 2), (parity + r) // 2


def _fallback(ii, jj, z_full, zh, vh, ah, r, border, geo=None):
    """AO for valid full-res pixels ``(ii, jj)`` whose total weight is 0 (see bilateral_upsample_blur).

    With the plane term (``geo.plane``) the distance in depth is ``|e|``, the plane residual of
    :class:`hbao_ref._blur_geometry.Geometry`, instead of ``|dz|``.
    """
    plane = geo is not None and geo.plane
    if plane:
        coef = tuple(c[ii, jj].astype(np.float64) for c in (geo.h if geo.h is not None else geo.g))
    hh, wh = zh.shape
    h, w = z_full.shape
    zc = z_full[ii, jj].astype(np.float64)
    best_dz = np.full(ii.shape, np.inf)
    best_d2 = np.full(ii.shape, np.inf)
    best_ao = np.ones(ii.shape, dtype=np.float64)
    a0, b0, pi, pj = ii // 2, jj // 2, ii % 2, jj % 2
    lo_y, hi_y = _tap_range(pi, r)
    lo_x, hi_x = _tap_range(pj, r)
    # Offsets beyond the half image's size only repeat an edge texel further away (border="nearest":
    # never nearer, so never chosen) or read nothing ("skip"): the loops stop at the image's size.
    kmax = (r + 1) // 2
    ky_max, kx_max = min(kmax, hh - 1), min(kmax, wh - 1)
    for ky in range(-ky_max, ky_max + 1):
        qa = a0 + ky
        ok_y = (ky >= lo_y) & (ky <= hi_y)
        if border == "skip":
            ok_y &= (qa >= 0) & (qa < hh)
        dy = _half_centres(qa, h) - (ii + 0.5)
        qa = np.clip(qa, 0, hh - 1)
        oy = _half_centres(qa, h) - (ii + 0.5)  # to the sample read
        for kx in range(-kx_max, kx_max + 1):
            qb = b0 + kx
            ok = ok_y & (kx >= lo_x) & (kx <= hi_x)
            if border == "skip":
                ok &= (qb >= 0) & (qb < wh)
            dx = _half_centres(qb, w) - (jj + 0.5)
            qb = np.clip(qb, 0, wh - 1)
            ok &= vh[qa, qb]
            zq = zh[qa, qb].astype(np.float64)
            if plane:
                ox = _half_centres(qb, w) - (jj + 0.5)
                s = coef[0] * ox + coef[1] * oy
                adz = np.abs(zq - zc + (zq * s if geo.h is not None else s))
            else:
                adz = np.abs(zc - zq)
            d2 = dx * dx + dy * dy
            better = ok & ((adz < best_dz) | ((adz == best_dz) & (d2 < best_d2)))
            best_dz = np.where(better, adz, best_dz)
            best_d2 = np.where(better, d2, best_d2)
            best_ao = np.where(better, ah[qa, qb], best_ao)
    return best_ao


@own_errstate
def bilateral_upsample_blur(ao_half, depth_half, depth_full, params: BlurParams | None = None, *,
                            normals_full=None, normals_half=None, camera=None, background_depth=math.inf,
                            dtype=None, **deprecated):
    """Joint bilateral upsampling blur of half-resolution AO to full resolution [Kopf et al. 07].

    Seed, "Filtering and resolution": AO is rendered at half resolution from a half-resolution
    depth image; the blur still runs at full resolution and reads full-resolution eye depth, which
    stops AO bleeding across edges. This is the cross bilateral blur of
    :func:`cross_bilateral_blur` whose taps are half-resolution pixels.

    Grid convention: for a full image of shape ``(H, W)`` the half image has shape
    ``(ceil(H/2), ceil(W/2))`` (:func:`half_resolution_shape`); half pixel ``(a, b)`` covers full
    pixels ``2a..2a+1`` x ``2b..2b+1`` clipped to the image, and its centre, in full-resolution
    pixel coordinates (``docs/conventions.md``: full pixel ``(i, j)`` is centred at
    ``(j + 0.5, i + 0.5)``), is the centre of the block it covers: ``x = 2b + 1``, ``y = 2a + 1``,
    also for the last column (row) of an odd ``W`` (``H``), which covers one pixel: the regular grid
    of :func:`hbao_ref.half_camera`, where that pixel's AO was computed.

    Exact form (``separable=False``): for full-res output pixel ``p = (i, j)`` and half-res tap ``q``::

        w(p, q) = exp(-|c_q - c_p|^2 / (2 sigma_s^2)) * exp(-(depth_half[q] - depth_full[p])^2 / (2 sigma_r(p)^2))

    with ``c`` the centres above (distances in full-res pixels), ``sigma_r(p)`` as in
    :func:`cross_bilateral_blur` with ``depth_full[p]``. The taps are the half-res pixels whose block
    overlaps the full-res window ``[i - r, i + r] x [j - r, j + r]`` (the same footprint as the
    full-res kernel; equivalently, centres within ``r + 0.5`` px per axis): ``r + 1`` taps per axis,
    about ``r / 2`` on each side (``r = 1``: the two nearest centres, as bilinear; ``r = 0``: the one
    block containing ``p``, nearest-neighbour upsampling). On the 2:1 grid this footprint cannot be
    symmetric about ``p`` (``r = 7``, even row: centres at ``-7.5, -5.5, ..., 6.5`` px), a mean shift
    of the normalised spatial weights of ``-0.112`` px (``+0.112`` for odd rows/columns) with the
    default sigma; see ``docs/blur.md``.

    ``params.upsample="nearest_depth"`` (default ``"joint"``, everything described here)
    replaces all this by NVIDIA's nearest-depth upsampling to full resolution followed by
    :func:`cross_bilateral_blur` with the same params (``docs/blur.md``, "Half resolution"): per
    full-res pixel, the four half-res samples of its bilinear footprint (centres ``2q + 1``),
    interpolated bilinearly if all are valid and within ``sigma_r(p)`` in depth, else the one
    nearest in depth.

    Separable form (``separable=True``, the seed's blur X then blur Y at full resolution): the X
    pass, for every full-res pixel ``p``, filters the half-res row ``i // 2`` along x with the
    weights above (range term against ``depth_full[p]``) and keeps both sums ``N(p) = sum w ao``
    and ``D(p) = sum w``. The Y pass is the full-resolution Y pass of :func:`cross_bilateral_blur`
    over rows ``i - r .. i + r``, weighting each row ``i'`` by
    ``exp(-(i'-i)^2/2 sigma_s^2) exp(-(depth_full[i', j] - depth_full[p])^2 / 2 sigma_r(p)^2)``, and
    returns ``sum w N / sum w D``: carrying ``D`` (instead of normalising the X pass) lets a row
    whose half-res row holds no tap at its depth (a depth edge inside a 2x2 block) drop out instead
    of passing on the AO of the other surface.

    Parameters
    ----------
    ao_half : (ceil(H/2), ceil(W/2)) array_like, real
        Half-resolution accessibility in ``[0, 1]`` (clipped on input), finite where
        ``depth_half`` is valid.
    depth_half : (ceil(H/2), ceil(W/2)) array_like, real (not bool)
        The half-resolution linear eye depth the AO was computed from. Background taps (same rule
        as ``docs/conventions.md``) have zero weight.
    depth_full : (H, W) array_like, real (not bool)
        Full-resolution linear eye depth; background full-res pixels output exactly 1.
    normals_full : (H, W, 3) array_like, optional
        Full-resolution eye-space normals, needed by either geometry term (``params.normal_power``,
        ``params.range_reference="plane"``), as in :func:`cross_bilateral_blur`: the centre's
        normal and plane.
    normals_half : (ceil(H/2), ceil(W/2), 3) array_like, optional
        The half-resolution normals (those the half-resolution AO was computed with), needed by the
        normal term: a tap's normal.
    camera : Camera, optional
        The full-resolution camera, needed by ``range_reference="plane"``; a half-res tap lies at
        its centre ``(2b + 1, 2a + 1)`` (in the separable X pass: on half-res row ``i // 2``).
    params, background_depth, dtype, **deprecated
        As in :func:`cross_bilateral_blur`; ``params.radius_px`` and ``params.sigma_spatial`` are in
        full-resolution pixels. ``border="nearest"`` repeats the edge half-res pixel at the virtual
        centre ``2q + 1``; ``"skip"`` drops taps outside the half-res image (in the separable Y
        pass, rows outside the full-res image). ``dtype`` defaults from ``ao_half``.

    Returns
    -------
    (H, W) ndarray of ``dtype``
        Full-resolution accessibility in ``[0, 1]``, exactly 1 at background pixels, never NaN.

    Raises
    ------
    ValueError
        Naming the parameter, as :func:`cross_bilateral_blur`; also if ``ao_half`` and
        ``depth_half`` differ in shape or are not ``half_resolution_shape(depth_full.shape)``.

    Notes
    -----
    Fallback: unlike the full-res blur, a valid full-res pixel has no guaranteed tap (its own block
    may be background at half resolution, or every tap's range weight may underflow). Where the
    total weight is exactly 0 the output is the AO of the valid half-res tap of the exact footprint
    (border rule included) with the smallest ``|depth_half[q] - depth_full[p]|``, ties going to the
    smaller spatial distance, then to the first in row-major offset order; this is the limit of
    the normalised filter as ``sigma_r -> 0``, so the fallback continues the filter. If the
    footprint holds no valid tap at all the output is 1 (no information: treated as unoccluded,
    like background). Both forms use this rule. No 0/0 is ever evaluated. With
    ``range_reference="plane"`` the depth distance of the rule is ``|e|``, the plane residual.

    Examples
    --------
    >>> import numpy as np
    >>> from hbao_ref import BlurParams, bilateral_upsample_blur, downsample_depth
    >>> depth = np.ones((8, 8)); depth[:, 4:] = 3.0
    >>> depth_half, _ = downsample_depth(depth)
    >>> ao_half = np.where(depth_half < 2, 0.2, 0.9)
    >>> out = bilateral_upsample_blur(ao_half, depth_half, depth, BlurParams(radius_px=2))
    >>> out.shape, bool(np.allclose(out, np.where(depth < 2, 0.2, 0.9)))
    ((8, 8), True)

    Conventions: ``docs/conventions.md``; design notes and measurements: ``docs/blur.md``.

    References
    ----------
    Seed digest, "Filtering and resolution" (docs/algorithm.md, "Blur"); Kopf et al. 2007.
    """
    p, bd = options(params, deprecated, background_depth, half=True)
    ao_arr = np.asarray(ao_half)
    work = working_dtype(ao_arr.dtype, dtype)
    zf, vf = depth_image("depth_full", depth_full, work, bd)
    zh, vh = depth_image("depth_half", depth_half, work, bd)
    h, w = zf.shape
    hh, wh = half_resolution_shape(zf.shape)
    if zh.shape != (hh, wh):
        raise ValueError(
            f"depth_half has shape {zh.shape} but depth_full {zf.shape} needs (ceil(H/2), ceil(W/2)) = {(hh, wh)}"
        )
    ah = ao_image("ao_half", ao_arr, vh, work)
    if not vf.any():
        return np.ones((h, w), dtype=work)

    # offsets to half-res samples are at most r + 1.5 px per axis
    geo = geometry(p, normals_full, camera, vf, work, name="normals_full", n_offset=2 * p.radius_px + 4)
    nh = None
    if p.upsample != "nearest_depth" and geo is not None and geo.power > 0:
        if normals_half is None:
            raise ValueError(f"normals_half is needed by BlurParams(normal_power={p.normal_power!r}): pass "
                             "normals_half=(ceil(H/2), ceil(W/2), 3) eye-space normals (downsample_depth gives them)")
        nh = normals_image("normals_half", normals_half, vh, work)
    return _upsample(ah, zh, vh, zf, vf, p, work, geo, nh, camera)


def _upsample(ah, zh, vh, zf, vf, p, work, geo=None, nh=None, camera=None):
    """The body of :func:`bilateral_upsample_blur` on checked arrays: half-resolution AO ``ah`` (0 at
    background), depth ``zh`` and mask ``vh``, full-resolution depth ``zf`` (0 at background) and
    mask ``vf`` (with at least one pixel), all in the working dtype ``work``; ``geo`` the
    :class:`hbao_ref._blur_geometry.Geometry` of the full-resolution centres, ``nh`` the
    half-resolution normals (normal term), ``camera`` the full-resolution camera. Trusts its input.
    """
    h, w = zf.shape
    hh, wh = ah.shape
    r, sigma = p.radius_px, p.effective_sigma_spatial
    bh = vh.astype(work)
    zmax = max(float(zf.max()), float(zh.max()))
    if p.upsample == "nearest_depth":  # upsample first, then the full-resolution blur
        up = _nearest_depth(ah, vh, zh, zf, vf, p, work)
        if r == 0:
            return up
        # the full-resolution blur of the checked arrays: AO 0 at background, as ao_image gives it, and
        # the geometry of cross_bilateral_blur's own taps (offsets up to 2 r + 2 px)
        full_geo = None if geo is None else Geometry(geo.n, camera, vf.shape, vf, work, geo.power, geo.plane,
                                                     2 * r + 2)
        return cross_bilateral(np.where(vf, up, 0).astype(work), zf, vf, p, work, full_geo)
    rng = Range.of(p, zf, vf, work, zmax, None if geo is None else geo.slack)
    # >= every |offset| of _tap_range, or of _half_taps where the footprint is wider than the image
    pad = (min((r + 2) // 2, hh), min((r + 2) // 2, wh))

    if p.separable:
        num, den = _upsample_separable(ah, bh, zh, zf, vf, rng, r, sigma, p.border, pad, work, geo, nh)
    else:
        num, den = _upsample_exact(ah, bh, zh, zf, vf, rng, r, sigma, p.border, pad, work, geo, nh)

    out = finish(num, den, vf, work)
    need = vf & ~(den > 0)
    if need.any():
        ii, jj = np.nonzero(need)
        out[ii, jj] = _fallback(ii, jj, zf, zh, vh, ah, r, p.border, geo).astype(work)
    return out


def _bilinear_axis(n_full, n_half, border):
    """The two half-res indices of the bilinear footprint of every full-res index and their weights.

    Full-res ``i`` (centre ``i + 0.5``) lies at half-res coordinate ``u = (i - 0.5) / 2`` on the
    grid of centres ``2q + 1``: taps ``q0 = floor(u)``, ``q0 + 1``, weights ``1 - f``, ``f`` with
    ``f = u - q0`` (0.25 or 0.75). Taps outside ``[0, n_half)`` are the edge one (``"nearest"``)
    or get weight 0 (``"skip"``).
    """
    i = np.arange(n_full, dtype=np.float64)
    u = (i - 0.5) / 2.0
    q0 = np.floor(u).astype(np.int64)
    f = u - q0
    q = [q0, q0 + 1]
    wt = [1.0 - f, f]
    if border == "skip":
        wt = [np.where((qq >= 0) & (qq < n_half), ww, 0.0) for qq, ww in zip(q, wt)]
    return [np.clip(qq, 0, n_half - 1) for qq in q], wt


def _nearest_depth(ah, vh, zh, zf, vf, p, work):
    """NVIDIA's nearest-depth upsampling of half-res AO (``BlurParams.upsample="nearest_depth"``).

    For full-res pixel ``p`` take the (up to) four half-res samples of its bilinear footprint
    (:func:`_bilinear_axis`). If all of them with non-zero weight are valid and within
    ``sigma_r(p)`` of ``depth_full[p]`` in depth (``sigma_range * z_p`` or ``sigma_range``: the
    blur's own range scale; ``inf``: always), the output is their bilinear interpolation;
    otherwise it is the AO of the valid one nearest in depth (ties: the first of
    ``(q0, q0)``, ``(q0, q0+1)``, ``(q0+1, q0)``, ``(q0+1, q0+1)`` in (row, column)); with none valid, 1.
    """
    h, w = zf.shape
    hh, wh = ah.shape
    (qy, wy), (qx, wx) = _bilinear_axis(h, hh, p.border), _bilinear_axis(w, wh, p.border)
    # computed on the rectangle that holds the foreground (elementwise: the same bits), 1 around it
    r0, r1, c0, c1 = (0, h, 0, w) if needed(vf) is None else need_box(vf, 0, h)
    qy, wy = [q[r0:r1] for q in qy], [q[r0:r1] for q in wy]
    qx, wx = [q[c0:c1] for q in qx], [q[c0:c1] for q in wx]
    z64 = zf[r0:r1, c0:c1].astype(np.float64)
    shape = z64.shape
    if math.isinf(p.sigma_range):
        tol = np.inf
    else:
        tol = p.sigma_range * z64 if p.range_mode == "relative" else p.sigma_range
    num = np.zeros(shape)
    den = np.zeros(shape)
    all_ok = np.ones(shape, dtype=bool)
    best_dz = np.full(shape, np.inf)
    best_ao = np.ones(shape)
    for a in (0, 1):
        for b in (0, 1):
            ii, jj = qy[a][:, None], qx[b][None, :]
            wt = wy[a][:, None] * wx[b][None, :]
            v = vh[ii, jj]
            zq = zh[ii, jj].astype(np.float64)
            aq = ah[ii, jj].astype(np.float64)
            dz = np.where(v, np.abs(zq - z64), np.inf)
            used = wt > 0
            all_ok &= ~used | (v & (dz <= tol))
            num += np.where(v, wt * aq, 0.0)
            den += np.where(v, wt, 0.0)
            better = v & used & (dz < best_dz)
            best_dz = np.where(better, dz, best_dz)
            best_ao = np.where(better, aq, best_ao)
    out = np.where(all_ok & (den > 0), num / np.where(den > 0, den, 1.0), best_ao)
    full = np.ones((h, w), dtype=work)
    full[r0:r1, c0:c1] = np.where(vf[r0:r1, c0:c1], np.clip(out, 0, 1), 1.0).astype(work)
    return full


def _half_taps(parity, r, n_half, border, sigma):
    """``(k, ln_w)`` of one axis of the half-resolution footprint when it is wider than the half image
    (``axis_taps``: ``dx = 2k + 0.5 - parity`` for every pixel of that parity), else ``None``."""
    lo, hi = _tap_range(parity, r)
    if lo >= -(n_half - 1) and hi <= n_half - 1:
        return None
    return axis_taps(lo, hi, n_half, border, lambda k: float(ln_spatial(2.0 * k + 0.5 - parity, sigma)))


def _parity_taps(parity, r, n_half, n_full, full, border, sigma):
    """``(k, ln_w)`` of one axis for the full-resolution pixels ``full`` of one parity: every half-res tap
    ``k`` and its log spatial weight, a float shared by all of them (:func:`_half_taps`, a footprint wider
    than the half image) or a ``(len(full),)`` array (from the half-res centres, :func:`_half_centres`)."""
    taps = _half_taps(parity, r, n_half, border, sigma)
    if taps is not None:
        yield from taps
        return
    lo, hi = _tap_range(parity, r)
    for k in range(lo, hi + 1):
        yield k, ln_spatial(_half_centres(np.arange(full.size) + k, n_full) - (full + 0.5), sigma)


def _half_offsets(k, full, n_half):
    """Offset (full-res px) from full-res pixels ``full`` of one parity to the half-res sample that tap
    ``k`` (relative to ``full // 2``) reads, the border clamped: ``2 clip(full // 2 + k) + 1 - (full + 0.5)``."""
    return _half_centres(np.clip(full // 2 + k, 0, n_half - 1), None) - (full + 0.5)


def _upsample_exact(ah, bh, zh, zf, vf, rng, r, sigma, border, pad, work, geo=None, nh=None):
    h, w = zf.shape
    hh, wh = ah.shape
    pad_y, pad_x = pad
    ap, bp, zp = pad_arrays((ah, bh, zh), ((pad_y, pad_y), (pad_x, pad_x)), border)
    nhp = pad_normals(nh, ((pad_y, pad_y), (pad_x, pad_x)), border)
    num = np.zeros((h, w), dtype=work)
    den = np.zeros((h, w), dtype=work)
    for pi in (0, 1):
        rows = np.arange(pi, h, 2)
        n = rows.size
        if n == 0:
            continue
        for pj in (0, 1):
            cols = np.arange(pj, w, 2)
            m = cols.size
            if m == 0:
                continue
            index = (slice(pi, None, 2), slice(pj, None, 2))
            zc = zf[index]
            sub = None if rng is None else rng.view(index)
            gsub = None if geo is None else geo.view(index)

            def taps(pi=pi, pj=pj, rows=rows, cols=cols, n=n, m=m):
                for ky, ln_y in _parity_taps(pi, r, hh, h, rows, border, sigma):
                    ln_y = ln_y[:, None] if np.ndim(ln_y) else ln_y
                    for kx, ln_x in _parity_taps(pj, r, wh, w, cols, border, sigma):
                        ln_x = ln_x[None, :] if np.ndim(ln_x) else ln_x
                        ln_s = np.asarray(ln_y + ln_x)
                        sl = (slice(pad_y + ky, pad_y + ky + n), slice(pad_x + kx, pad_x + kx + m))
                        if geo is None:
                            yield ln_s.astype(work), ap[sl], bp[sl], zp[sl]
                        else:
                            off = (_half_offsets(kx, cols, wh).astype(work)[None, :],
                                   _half_offsets(ky, rows, hh).astype(work)[:, None])
                            yield (ln_s.astype(work), ap[sl], bp[sl], zp[sl], off,
                                   None if nhp is None else tuple(c[sl] for c in nhp))

            nu, de = accumulate(taps(), zc, sub, (n, m), work, gsub, need=needed(vf[index]))
            num[index] = nu
            den[index] = de
    return num, den


def _upsample_separable(ah, bh, zh, zf, vf, rng, r, sigma, border, pad, work, geo=None, nh=None):
    h, w = zf.shape
    # X pass: full-res rows i read half-res row i // 2 (no row padding needed), padded along x.
    wh = ah.shape[1]
    pad = pad[1]
    ap, bp, zp = pad_arrays((ah, bh, zh), ((0, 0), (pad, pad)), border)
    rows_half = np.arange(h) // 2
    ap, bp, zp = ap[rows_half], bp[rows_half], zp[rows_half]
    nhp = pad_normals(nh, ((0, 0), (pad, pad)), border)
    if nhp is not None:
        nhp = tuple(c[rows_half] for c in nhp)
    # the sample read by row i lies at y = 2 (i // 2) + 1, i.e. (i // 2) * 2 + 1 - (i + 0.5) px from the centre
    oy_half = (_half_centres(rows_half, None) - (np.arange(h) + 0.5)).astype(work)[:, None]
    nx = np.zeros((h, w), dtype=work)
    dx_sum = np.zeros((h, w), dtype=work)
    for pj in (0, 1):
        cols = np.arange(pj, w, 2)
        m = cols.size
        if m == 0:
            continue
        index = (slice(None), slice(pj, None, 2))
        sub = None if rng is None else rng.view(index)
        gsub = None if geo is None else geo.view(index)

        def taps(pj=pj, cols=cols, m=m):
            for kx, ln_x in _parity_taps(pj, r, wh, w, cols, border, sigma):
                sl = (slice(None), slice(pad + kx, pad + kx + m))
                ln_x = np.asarray(ln_x)
                ln_x = (ln_x[None, :] if ln_x.ndim else ln_x).astype(work)
                if geo is None:
                    yield ln_x, ap[sl], bp[sl], zp[sl]
                else:
                    off = (_half_offsets(kx, cols, wh).astype(work)[None, :], oy_half)
                    yield ln_x, ap[sl], bp[sl], zp[sl], off, None if nhp is None else tuple(c[sl] for c in nhp)

        nu, de = accumulate(taps(), zf[index], sub, (h, m), work, gsub, need=needed(vf[index]))
        nx[index] = nu
        dx_sum[index] = de
    # Y pass at full resolution: rows weighted by full-res depth, sums carried (see docstring).
    vfw = vf.astype(work)
    return pass_1d(nx * vfw, dx_sum * vfw, zf, rng, r, sigma, border, 0, work, geo, need=needed(vf))
