"""Cross bilateral blur of an AO image and joint bilateral upsampling of half-resolution AO.

The seed, "Filtering and resolution" (docs/algorithm.md, "Blur"):

* **Cross bilateral filter** [Petschnigg et al. 04, Eisemann & Durand 04]: the
  AO image is blurred with a Gaussian whose weights also depend on eye depth,
  so that the blur does not cross depth edges. "Strictly it is not separable,
  but it is applied in X and then in Y." :func:`cross_bilateral_blur` gives both
  the seed's separable X-then-Y pass (``separable=True``) and the exact 2-D
  filter it approximates (``separable=False``).
* **Half-resolution AO** [Kopf et al. 07, joint bilateral upsampling]: AO is
  computed at half resolution from a half-resolution depth image; the blur
  still runs at full resolution and reads full-resolution eye depth, which stops
  AO bleeding across edges. :func:`bilateral_upsample_blur` does that; it lives in
  :mod:`hbao_ref.upsample` and is re-exported here.

Weights (``w`` for output pixel ``p`` and tap ``q``)::

    w(p, q) = exp(-|x_q - x_p|^2 / (2 sigma_s^2)) * exp(-(z_q - z_p)^2 / (2 sigma_r(p)^2))

with ``|x_q - x_p|`` in full-resolution pixels, ``z`` linear eye depth,
``sigma_r(p) = sigma_range * z_p`` (``range_mode="relative"``, scale invariant)
or ``sigma_range`` (``"absolute"``, depth units), and the weights normalised to
sum 1 over the taps. ``sigma_range = inf`` switches the range term off (a plain
Gaussian). Pixel, depth and background conventions: ``docs/conventions.md``.
Design notes and measured numbers: ``docs/blur.md``.

Layout: this module checks and converts the inputs (:mod:`hbao_ref._blur_inputs`) and calls
:func:`hbao_ref._blur_full.cross_bilateral`, which trusts them; the weights and the accumulation
are in :mod:`hbao_ref._blur_kernel`, the geometry terms in :mod:`hbao_ref._blur_geometry`, the unit
conversions in :mod:`hbao_ref.blur_units` (re-exported here). ``docs/blur.md`` lists them.

Implementation: vectorised NumPy; Python loops run over kernel offsets only
(``2 r + 1`` per separable pass, ``(2 r + 1)^2`` for the exact filter), never
over pixels. A slow per-pixel loop version of every path lives in
``tests/reference/blur.py`` and ``tests/test_blur.py`` holds these functions equal to it.

References
----------
Petschnigg, G., et al. (2004). Digital photography with flash and no-flash image pairs. SIGGRAPH.
Eisemann, E., & Durand, F. (2004). Flash photography enhancement via intrinsic relighting. SIGGRAPH.
Kopf, J., Cohen, M. F., Lischinski, D., & Uyttendaele, M. (2007). Joint bilateral upsampling. SIGGRAPH.
Bavoil, L., Sainz, M., & Dimitrov, R. (2008). Image-space horizon-based ambient occlusion. SIGGRAPH talks.
Dammertz, H., Sewtz, D., Hanika, J., & Lensch, H. P. A. (2010). Edge-avoiding a-trous wavelet transform
for fast global illumination filtering. HPG.
Schied, C., et al. (2017). Spatiotemporal variance-guided filtering. HPG (SVGF).
NVIDIA HBAO+ (NVIDIAGameWorks/HBAOPlus), src/shaders/src/Blur_Common.hlsl: the depth-slope blur.

Geometry terms (off by default; ``docs/blur.md``): a normal term
``max(0, n_p . n_q)^p`` and a range term measured against the centre pixel's tangent plane
instead of its depth (``BlurParams.normal_power``, ``BlurParams.range_reference``).
"""

from __future__ import annotations

import math

import numpy as np

from ._blur_full import cross_bilateral
from ._blur_geometry import geometry
from ._blur_inputs import ao_image, depth_image, options, working_dtype
from ._errstate import own_errstate
from .blur_units import half_resolution_shape, sigma_range_from_sharpness, sigma_spatial_from_blur_falloff
from .params import BlurParams
from .upsample import bilateral_upsample_blur

__all__ = [
    "cross_bilateral_blur",
    "bilateral_upsample_blur",
    "half_resolution_shape",
    "sigma_range_from_sharpness",
    "sigma_spatial_from_blur_falloff",
]


@own_errstate
def cross_bilateral_blur(ao, depth, params: BlurParams | None = None, *, normals=None, camera=None,
                         background_depth=math.inf, dtype=None, **deprecated):
    """Cross bilateral blur of an AO image guided by linear eye depth (the seed's blur; default 3x3).

    Seed, "Filtering and resolution": a cross bilateral filter [Petschnigg et al. 04, Eisemann &
    Durand 04] blurs AO with a depth-dependent Gaussian so that edges do not blur; "strictly it is
    not separable, but it is applied in X and then in Y".

    For output pixel ``p`` and tap ``q = p + (dx, dy)``, ``|dx|, |dy| <= radius_px``::

        w(p, q) = exp(-(dx^2 + dy^2) / (2 sigma_s^2)) * exp(-(z_q - z_p)^2 / (2 sigma_r(p)^2))
        A'(p)   = sum_q w(p, q) A(q) / sum_q w(p, q)

    with ``sigma_r(p) = sigma_range * z_p`` (``"relative"``: scaling all depths by ``k > 0`` gives the
    same result) or ``sigma_range`` (``"absolute"``, depth units); ``sigma_range = inf`` drops the
    range factor (a plain Gaussian). ``separable=True`` is the seed's X pass followed by a Y pass
    over the X-pass output, the Y pass still weighting by the full-resolution depth of its centre
    and taps (``w = exp(-dy^2/2 sigma_s^2) exp(-(z_(i+dy, j) - z_p)^2 / 2 sigma_r(p)^2)``);
    ``separable=False`` is the exact 2-D filter it approximates.

    Parameters
    ----------
    ao : (H, W) array_like, real
        Ambient accessibility in ``[0, 1]`` (values outside are clipped to ``[0, 1]`` on input).
        Must be finite wherever ``depth`` is valid; ignored at background pixels.
    depth : (H, W) array_like, real (not bool)
        Linear eye depth ``d = -Z_eye`` (``docs/conventions.md``). Background pixels (non-finite,
        ``<= 0`` or ``>= background_depth``) neither give nor receive: their output is exactly 1 and
        they have zero weight as taps.
    params : BlurParams or None, optional
        The blur's settings (default ``BlurParams()``: 3x3; the seed's 15x15 is ``radius_px=7``): ``radius_px`` (kernel
        radius ``r >= 0``, ``2 r + 1`` taps per axis), ``sigma_spatial`` (pixels; ``None`` means
        ``(radius_px + 1) / 2``), ``sigma_range`` (> 0, ``inf`` allowed) read per ``range_mode``
        (``"relative"``: ``sigma_r = sigma_range * depth[centre]``; ``"absolute"``: depth units),
        ``separable`` (X pass then Y pass, or the exact ``(2r+1)^2`` filter) and ``border`` (taps
        outside the image: ``"nearest"`` repeats the edge pixel, value, depth and background status,
        scipy.ndimage's ``mode='nearest'``, at its virtual position so its spatial weight uses the
        offset; ``"skip"`` drops them and the weights are renormalised over the rest).
        The geometry terms (``docs/blur.md``), both off by default (then the output is
        the seed's depth-only blur bit for bit): ``normal_power = p > 0`` multiplies ``w`` by
        ``min(1, max(0, n_p . n_q))^p`` (SVGF's normal weight); ``range_reference="plane"``
        replaces ``z_q - z_p`` in the range term by the plane residual
        ``e = n_p . (P_q - P_p) / (n_p . dP/dd at p)``: the tap's distance to the centre's tangent
        plane, in depth units (0 for every tap on that plane; for a perspective camera
        ``e = (z_q - z_pred) z_p / z_pred``, ``z_pred`` the depth the plane predicts at the tap).
        ``P_q`` is the eye-space point of the sample the tap reads (with ``border="nearest"``
        beyond the edge: the edge pixel, at its own position). ``range_reference="slope"`` is
        HBAO+'s depth slope (separable only: tap ``k`` reads ``z_q - (z_{sign k} - z_p) |k|``) and
        ``range_profile_*`` HBAO+'s sharpness profile (``docs/blur.md``, "The blurs of gl_ssao and HBAO+").
    normals : (H, W, 3) array_like, optional
        Eye-space normals (``docs/conventions.md``; normalised here, finite and non-zero where
        depth is valid), needed by either geometry term.
    camera : Camera, optional
        The camera of the image (``camera.shape == depth.shape``), needed by ``range_reference="plane"``.
    background_depth : float, optional
        Depth at or beyond which a pixel is background (> 0, default ``inf``).
    **deprecated
        The fields of ``BlurParams`` as keywords (``radius_px=``, ``sigma_range=``, ...), the
        pre-0.2 form: accepted for one release with a ``DeprecationWarning``, and only without
        ``params``.
    dtype : {None, float32, float64}, optional
        Working and output dtype. Default: ``ao``'s floating dtype (float16 -> float32, longdouble
        -> float64), float64 for integer or boolean ``ao``. ``depth`` is converted to it.

    Returns
    -------
    (H, W) ndarray of ``dtype``
        Blurred accessibility in ``[0, 1]``, exactly 1 at background pixels, never NaN.

    Raises
    ------
    ValueError
        Naming the parameter: shapes differ or are not 2-D/non-empty, ``radius_px < 0`` or not an
        integer, ``sigma_spatial``/``sigma_range <= 0`` or NaN, unknown ``range_mode``/``border``,
        bad ``background_depth``/``dtype``, non-finite ``ao`` at a valid pixel, boolean ``depth``;
        ``normals``/``camera`` missing where a geometry term needs them, of the wrong shape, or
        (normals) non-finite or zero at a valid pixel.

    Notes
    -----
    The weight sum of a valid pixel is at least 1, so the normalisation never divides by zero: the
    centre tap ``q = p`` is inside the image, not background, and has ``dx = dy = 0`` and
    ``z_q - z_p = 0`` exactly, so its weight is ``exp(0) = 1``; every other weight is ``>= 0``. In
    the separable form the same holds for each pass (the Y pass's centre is again ``p``, whose
    X-pass value is finite because its own X-pass sum is ``>= 1``). With the normal term the
    centre's weight is ``(n_p . n_p)^p``, 1 up to rounding (above 0.99 for every allowed ``p``).

    Examples
    --------
    Two surfaces with a depth edge between columns 3 and 4; the blur smooths each one but does not
    mix them:

    >>> import numpy as np
    >>> from hbao_ref import BlurParams, cross_bilateral_blur
    >>> depth = np.ones((8, 8)); depth[:, 4:] = 3.0
    >>> ao = np.where(depth < 2, 0.2, 0.9)
    >>> bool(np.allclose(cross_bilateral_blur(ao, depth, BlurParams(radius_px=2)), ao))
    True
    >>> plain = cross_bilateral_blur(ao, depth, BlurParams(radius_px=2, sigma_range=np.inf))  # a plain Gaussian
    >>> bool(0.2 < plain[0, 3] < 0.9)
    True

    A crease has continuous depth; the normal term keeps it (wall +Z above row 4, floor +Y below):

    >>> depth = np.full((8, 8), 3.0)
    >>> normals = np.zeros((8, 8, 3)); normals[:4, :, 2] = 1; normals[4:, :, 1] = 1
    >>> ao = np.where(normals[..., 2] > 0, 0.8, 0.3)
    >>> out = cross_bilateral_blur(ao, depth, BlurParams(radius_px=2, normal_power=8), normals=normals)
    >>> bool(np.allclose(out, ao)), bool(np.allclose(cross_bilateral_blur(ao, depth, BlurParams(radius_px=2)), ao))
    (True, False)

    Conventions: ``docs/conventions.md``; design notes and timings: ``docs/blur.md``.

    References
    ----------
    Seed digest, "Filtering and resolution" (docs/algorithm.md, "Blur"); Petschnigg et al.
    2004; Eisemann & Durand 2004. Geometry terms: Dammertz et al. 2010; Schied et al. 2017 (SVGF);
    HBAO+'s depth slope, NVIDIAGameWorks/HBAOPlus ``src/shaders/src/Blur_Common.hlsl`` (docs/blur.md).
    """
    p, bd = options(params, deprecated, background_depth)
    ao_arr = np.asarray(ao)
    work = working_dtype(ao_arr.dtype, dtype)
    z, valid = depth_image("depth", depth, work, bd)
    a = ao_image("ao", ao_arr, valid, work)
    if not valid.any():
        return np.ones(z.shape, dtype=work)
    return cross_bilateral(a, z, valid, p, work, geometry(p, normals, camera, valid, work))
