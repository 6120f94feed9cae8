"""Unit conversions of the blur: the ports' ``Sharpness`` and ``BlurFalloff``, and the half-resolution grid.

:func:`sigma_range_from_sharpness` and :func:`sigma_spatial_from_blur_falloff` map the ``exp2``
weights of HBAO+, scanberg/hbao and nvpro-samples/gl_ssao onto :class:`~hbao_ref.BlurParams`'
natural Gaussians (``docs/blur.md``, "Mapping from the ports"); :func:`half_resolution_shape` is
the shape of the half-resolution grid of :func:`hbao_ref.bilateral_upsample_blur`. All three are
re-exported by :mod:`hbao_ref.blur`. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math

from ._errstate import own_errstate
from ._validate import number as _number

__all__ = ["sigma_range_from_sharpness", "sigma_spatial_from_blur_falloff", "half_resolution_shape"]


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

