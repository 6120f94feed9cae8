"""Unit conversions of the blur: the ports' ``Sharpness`` and ``BlurFalloff``, and the half-resolution grid.

:func:`sigma_range_from_sharpness` and :func:`sigma_spatial_from_blur_falloff` map the ``exp2``
weights of HBAO+, scanberg/hbao and nvpro-samples/gl_ssao onto :class:`~hbao_ref.BlurParams`'
natural Gaussians (``docs/blur.md``, "Mapping from the ports"); :func:`gl_ssao_blur` and
:func:`hbao_plus_blur` are the ``BlurParams`` of those two ports' blurs; :func:`half_resolution_shape`
is the shape of the half-resolution grid of :func:`hbao_ref.bilateral_upsample_blur`. The
conversions and the shape are re-exported by :mod:`hbao_ref.blur`. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math

from ._errstate import own_errstate
from ._validate import choice as _choice
from ._validate import number as _number
from .params import BlurParams

__all__ = ["sigma_range_from_sharpness", "sigma_spatial_from_blur_falloff", "half_resolution_shape", "gl_ssao_blur",
           "hbao_plus_blur"]


@own_errstate
def sigma_range_from_sharpness(sharpness) -> float:
    """Absolute range sigma equivalent to the ``Sharpness`` of HBAO+/scanberg/gl_ssao blurs.

    Those ports weigh a tap by ``w = exp2(-r^2 * BlurFalloff - (Sharpness * dz)^2)`` with ``dz``
    the eye-depth difference to the centre. The range factor maps exactly onto ours::

        exp2(-(s dz)^2) = exp(-ln(2) s^2 dz^2) = exp(-dz^2 / (2 sigma^2))
        =>  sigma = 1 / (s * sqrt(2 ln 2))

    Use the result with ``range_mode="absolute"`` (it is in the depth units the port's ``dz`` is
    in; gl_ssao uploads ``Sharpness = blurSharpness / meters2viewspace``, so pass that quotient).

    Parameters
    ----------
    sharpness : float
        The shader's ``Sharpness`` (> 0, per depth unit); ``0`` turns the range term off there,
        which here is ``sigma_range = inf`` and is what is returned for ``0``.

    Returns
    -------
    float
        ``sigma_range`` in depth units (``inf`` for ``sharpness == 0``).

    Raises
    ------
    ValueError
        If ``sharpness`` is negative or not finite.

    Examples
    --------
    >>> import math
    >>> from hbao_ref import sigma_range_from_sharpness
    >>> s, dz = 4.0, 0.3
    >>> sigma = sigma_range_from_sharpness(s)
    >>> math.isclose(2.0 ** -((s * dz) ** 2), math.exp(-dz**2 / (2 * sigma**2)))   # the shader's weight
    True

    Conventions: ``docs/conventions.md``.
    """
    s = _number("sharpness", sharpness, lo=0.0)
    if s == 0.0:
        return math.inf
    return 1.0 / (s * math.sqrt(2.0 * math.log(2.0)))


@own_errstate
def sigma_spatial_from_blur_falloff(blur_falloff) -> float:
    """Spatial sigma (pixels) equivalent to the ``BlurFalloff`` of HBAO+/scanberg/gl_ssao blurs.

    Those ports use ``exp2(-r^2 * BlurFalloff)`` with ``BlurFalloff = 1 / (2 sigma_b^2)``; since
    ``exp2(-r^2 f) = exp(-r^2 / (2 sigma^2))`` with ``sigma = 1 / sqrt(2 f ln 2) = sigma_b / sqrt(ln 2)``,
    their kernel is ``1 / sqrt(ln 2) = 1.2011`` times wider than a natural Gaussian with the same
    ``sigma_b``. (``BlurParams``' default ``(radius_px + 1) / 2`` is HBAO+'s ``sigma_b`` used in a
    natural Gaussian, i.e. a slightly narrower kernel than HBAO+'s; see ``docs/blur.md``.)

    Parameters
    ----------
    blur_falloff : float
        The shader's ``BlurFalloff`` (> 0, per pixel squared).

    Returns
    -------
    float
        ``sigma_spatial`` in pixels.

    Examples
    --------
    >>> import math
    >>> from hbao_ref.blur import sigma_spatial_from_blur_falloff
    >>> f, r = 0.05, 3.0
    >>> sigma = sigma_spatial_from_blur_falloff(f)
    >>> math.isclose(2.0 ** (-r * r * f), math.exp(-r * r / (2 * sigma**2)))
    True

    Conventions: ``docs/conventions.md``.
    """
    f = _number("blur_falloff", blur_falloff, lo=0.0, lo_open=True)
    return 1.0 / math.sqrt(2.0 * f * math.log(2.0))


def half_resolution_shape(shape) -> tuple[int, int]:
    """Shape of the half-resolution image of a full image of shape ``(H, W)``: ``(ceil(H/2), ceil(W/2))``.

    Half-resolution pixel ``(a, b)`` covers full-resolution pixels ``2a..2a+1`` x ``2b..2b+1``
    (clipped to the image: for an odd size the last half-resolution row/column covers a single
    full-resolution row/column). See :func:`bilateral_upsample_blur` for where its centre lies.

    Examples
    --------
    >>> from hbao_ref import half_resolution_shape
    >>> half_resolution_shape((1200, 1600)), half_resolution_shape((5, 7))
    ((600, 800), (3, 4))

    Conventions: ``docs/conventions.md``.
    """
    try:
        h, w = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be a pair (H, W), got {shape!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"shape must be positive, got {shape!r}")
    return ((h + 1) // 2, (w + 1) // 2)


def _port_sharpness(sharpness, meters_to_view_space) -> float:
    s = _number("sharpness", sharpness, lo=0.0)
    m = _number("meters_to_view_space", meters_to_view_space, lo=0.0, lo_open=True)
    return s / m


def gl_ssao_blur(*, sharpness=40.0, meters_to_view_space=1.0) -> BlurParams:
    """The :class:`~hbao_ref.BlurParams` of nvpro-samples/gl_ssao's blur (``hbao_blur.frag.glsl``).

    gl_ssao (at 2f33fb0) blurs the AO in X, then in Y, at full resolution, each pass over the taps
    ``r = 1..3`` on both sides of the centre (``KERNEL_RADIUS = 3``) with the centre's weight 1::

        w = exp2(-r^2 BlurFalloff - ((d_q - d_p) g_Sharpness)^2),  BlurFalloff = 1 / (2 (KERNEL_RADIUS / 2)^2)

    ``d`` the linear view depth (stored beside the AO, so the Y pass reads the same depths), the
    X pass normalised before the Y pass, the textures clamped to the edge; the host uploads
    ``g_Sharpness = blurSharpness / meters2viewspace`` with ``blurSharpness = 40`` and
    ``meters2viewspace = 1`` (``ssao.cpp``, ``Tweak`` and ``drawHbaoBlur``). That is, exactly:
    ``radius_px=3``, ``sigma_spatial = sigma_spatial_from_blur_falloff(1 / 4.5)`` (1.8017 px),
    ``sigma_range = sigma_range_from_sharpness(g_Sharpness)`` read as ``range_mode="absolute"``,
    ``border="nearest"``, ``separable=True``. gl_ssao has no background: with hbao-ref's, a
    background pixel outputs 1 and weighs 0 as a tap (``docs/conventions.md``); a port that puts
    the sky at the far plane gives its taps weights of about 0 there. What is not modelled: the
    half-float (``GL_RG16F``) AO and depth texture.

    Parameters
    ----------
    sharpness : float
        ``blurSharpness`` (>= 0; 0 turns the range term off), per view-space unit.
    meters_to_view_space : float
        ``meters2viewspace`` (> 0).

    Examples
    --------
    >>> from hbao_ref.blur_units import gl_ssao_blur
    >>> b = gl_ssao_blur()
    >>> b.radius_px, round(b.sigma_spatial, 4), b.range_mode, round(b.sigma_range, 5)
    (3, 1.8017, 'absolute', 0.02123)

    Conventions: ``docs/conventions.md``; sources and tests: ``docs/blur.md``, "The blurs of gl_ssao
    and HBAO+".
    """
    s = _port_sharpness(sharpness, meters_to_view_space)
    return BlurParams(radius_px=3, sigma_spatial=sigma_spatial_from_blur_falloff(1.0 / (2.0 * 1.5 * 1.5)),
                      sigma_range=sigma_range_from_sharpness(s), range_mode="absolute", border="nearest",
                      separable=True)


def hbao_plus_blur(*, sharpness, radius=2, meters_to_view_space=1.0, depth_slope="none",
                   sharpness_profile=None) -> BlurParams:
    """The :class:`~hbao_ref.BlurParams` of HBAO+'s blur (NVIDIAGameWorks/HBAOPlus, ``Blur_Common.hlsl``).

    HBAO+ blurs in X, then in Y, over the taps ``R = 1..KERNEL_RADIUS`` on both sides
    (``KERNEL_RADIUS`` 2 or 4, ``GFSDK_SSAO_BLUR_RADIUS_2/4``), the centre weighing 1::

        w = exp2(-R^2 BlurFalloff - ((z_q - z_p) Sharpness)^2),  BlurFalloff = 1 / (2 ((KERNEL_RADIUS + 1) / 2)^2)

    (``CrossBilateralWeight``) with ``Sharpness = max(Params.Sharpness, 0) / MetersToViewSpaceUnits``
    (``ConstantBuffers.cpp``, ``SetBlurConstants``) and point samples clamped to the edge. That is
    ``radius_px = radius``, ``sigma_spatial = sigma_spatial_from_blur_falloff(BlurFalloff)``,
    ``sigma_range = sigma_range_from_sharpness(Sharpness)``, ``range_mode="absolute"``,
    ``border="nearest"``. What is not modelled, and how far it is from this:

    * the depth slope (``USE_DEPTH_SLOPE``, always on in HBAO+): each side's taps are compared with
      the centre's depth extrapolated linearly from the first tap of that side, ``SampleDepth -=
      DepthSlope * R`` (``CrossBilateralWeight``, ``ProcessRadius1``). ``depth_slope="slope"`` gives
      ``range_reference="slope"``, exactly that; ``"plane"`` gives ``range_reference="plane"``, the
      same idea made exact from the normal and the camera (``docs/blur.md``, "Geometry terms"; it
      needs ``normals=`` and ``camera=``); ``"none"`` (default) compares with the centre's depth;
    * for ``radius=4``, the adaptive sampling (``USE_ADAPTIVE_SAMPLING``): the taps beyond
      ``R = 2`` are one bilinear sample at 3.5 px weighted as ``R = 3``; here they are the point
      taps 3 and 4;
    * the bilinear tap is the one departure left: measured on the bunny against the independent
      port of ``tests/ports`` it moves the image by 2.2e-3 RMSE (``docs/blur.md``).

    The sharpness profile is modelled exactly (``GetSharpness``, ``ENABLE_SHARPNESS_PROFILE``;
    ``GFSDK_SSAO_BlurSharpnessProfile``): ``sharpness_profile=(scale, near, far)`` gives
    ``range_profile_scale=scale``, ``range_profile_near=near``, ``range_profile_far=far``: the
    sharpness at centre depth ``z`` is ``lerp(Sharpness * scale, Sharpness, saturate((z - near) /
    (far - near)))``. HBAO+'s host clamps ``scale`` and ``near`` to ``>= 0`` and ``far`` to at least
    ``near + EPSILON`` (``SetBlurConstants``); here such values raise instead.

    Parameters
    ----------
    sharpness : float
        ``GFSDK_SSAO_BlurParameters::Sharpness`` (>= 0; 0 turns the range term off).
    radius : {2, 4}
        ``KERNEL_RADIUS``.
    meters_to_view_space : float
        ``MetersToViewSpaceUnits`` (> 0).
    depth_slope : {"none", "slope", "plane"}
        See above (``"slope"`` is HBAO+'s own).
    sharpness_profile : tuple of 3 floats or None
        ``(ForegroundSharpnessScale, ForegroundViewDepth, BackgroundViewDepth)`` of an enabled
        ``SharpnessProfile`` (HBAO+'s defaults when enabled: ``(4, 0, 1)``), in view-space depth
        units; ``None`` (default, HBAO+'s ``Enable = false``): off.

    Examples
    --------
    >>> from hbao_ref.blur_units import hbao_plus_blur
    >>> b = hbao_plus_blur(sharpness=16.0)
    >>> b.radius_px, round(b.sigma_spatial, 4), b.range_mode, b.range_reference
    (2, 1.8017, 'absolute', 'depth')

    Conventions: ``docs/conventions.md``; sources and tests: ``docs/blur.md``, "The blurs of gl_ssao
    and HBAO+".
    """
    s = _port_sharpness(sharpness, meters_to_view_space)
    if radius not in (2, 4) or isinstance(radius, bool):
        raise ValueError(f"radius must be 2 or 4 (HBAO+'s GFSDK_SSAO_BLUR_RADIUS_2/4), got {radius!r}")
    slope = _choice("depth_slope", depth_slope, ("none", "slope", "plane"))
    sigma_b = (radius + 1) / 2.0
    prof = {}
    if sharpness_profile is not None:
        try:
            scale, near, far = sharpness_profile
        except (TypeError, ValueError):
            raise ValueError(f"sharpness_profile must be (scale, near, far), got {sharpness_profile!r}") from None
        prof = dict(range_profile_scale=scale, range_profile_near=near, range_profile_far=far)
    return BlurParams(radius_px=int(radius), sigma_spatial=sigma_spatial_from_blur_falloff(1.0 / (2.0 * sigma_b * sigma_b)),
                      sigma_range=sigma_range_from_sharpness(s), range_mode="absolute", border="nearest",
                      separable=True, range_reference="depth" if slope == "none" else slope, **prof)
