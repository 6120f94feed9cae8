"""The seed's whole pipeline (seed, "Pipeline and parameters"):

    AO (full or half resolution) -> blur X -> blur Y -> colour adjustment

Each stage is its own public function, so a notebook or a GPU port can stop
after any of them: :func:`hbao_ref.hbao` (AO), :func:`hbao_ref.downsample_depth`
and :func:`hbao_ref.half_camera` (half resolution),
:func:`hbao_ref.cross_bilateral_blur` and
:func:`hbao_ref.bilateral_upsample_blur` (blur), :func:`apply_ao` (colour).
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np

from ._errstate import own_errstate
from .blur import bilateral_upsample_blur, cross_bilateral_blur
from .camera import Camera
from ._validate import float_dtype, is_real_dtype
from .estimator import hbao_unchecked
from .geometry import check_depth, reconstruct_normals_unchecked
from .noise import resolve_noise
from .parallel import resolve_workers
from .params import BlurParams, HBAOParams, check_params
from .prepare import check_camera, check_normals
from .resolution import downsample_depth_unchecked, half_camera

__all__ = ["render", "apply_ao", "RESOLUTIONS"]

RESOLUTIONS = ("full", "half")


@own_errstate
def apply_ao(color, ao):
    """The seed's colour adjustment: linear colour multiplied by accessibility, ``C' = C * A``.

    Parameters
    ----------
    color : (H, W) or (H, W, C) array_like
        Linear (not sRGB-encoded) colour; any number of channels. To darken
        only the ambient term of a shading model, pass that term instead.
    ao : (H, W) array_like
        Accessibility in ``[0, 1]`` (``docs/conventions.md``).

    Returns
    -------
    ndarray, float64 (or color's float dtype), color's shape.

    Conventions: ``docs/conventions.md``.

    Examples
    --------
    >>> import numpy as np
    >>> from hbao_ref import apply_ao
    >>> color = np.full((2, 2, 3), 0.5)
    >>> ao = np.array([[1.0, 0.5], [0.25, 0.0]])
    >>> apply_ao(color, ao)[..., 0].tolist()
    [[0.5, 0.25], [0.125, 0.0]]
    """
    c = np.asarray(color)
    a = np.asarray(ao)
    if not is_real_dtype(c.dtype):
        raise ValueError(f"color must be a real-valued array, got dtype {c.dtype}")
    if c.shape[:2] != a.shape or c.ndim not in (2, 3):
        raise ValueError(f"color must have shape (H, W) or (H, W, C) with (H, W) = {a.shape}, got {c.shape}")
    out_dtype = c.dtype if np.issubdtype(c.dtype, np.floating) else np.float64
    a = a.astype(out_dtype)
    return c.astype(out_dtype) * (a if c.ndim == 2 else a[..., None])


@own_errstate
def render(depth, camera: Camera, params: HBAOParams | None = None, *, normals=None,
           blur: BlurParams | None = BlurParams(), resolution: str = "full", dtype=np.float64,
           workers: int | None = None, return_stages: bool = False, progress: bool = False, color=None):
    """AO of a depth image through the whole pipeline: estimator, blur, colour.

    Parameters
    ----------
    depth : (H, W) array_like
        Linear eye depth (``docs/conventions.md``).
    camera : Camera
    params : HBAOParams, optional
        Estimator parameters (default ``HBAOParams()``).
    normals : (H, W, 3) array_like, optional
        Unit eye-space normals; default: reconstructed from depth.
    blur : BlurParams or None
        The cross bilateral blur (default ``BlurParams()``, 3x3; the seed's 15x15 is
        ``BlurParams(radius_px=7)``); ``None``: no blur
        (at half resolution the AO is then upsampled nearest-neighbour, the
        ``radius_px = 0`` case of :func:`bilateral_upsample_blur`). Its geometry
        terms (``normal_power``, ``range_reference="plane"``) read the normals the
        estimator used (``normals`` cleaned, or reconstructed from depth; at half
        resolution also the half-resolution ones) and ``camera``.
    resolution : {"full", "half"}
        ``"half"``: AO from the half-resolution depth (:func:`hbao_ref.downsample_depth`,
        :func:`half_camera`), blurred at full resolution with full-resolution
        depth (joint bilateral upsampling).
    dtype : float32 or float64
        Working and output dtype.
    workers : int, optional
        Workers for the estimator, processes or threads (:func:`hbao_ref.hbao`; the result does not depend on it).
    progress : bool
        Progress bar for the estimator (terminal only).
    color : array_like, optional
        Deprecated (one release): adjusts ``color`` by AO and returns ``(ao, color_out)`` (plus the
        stages), the pre-0.2 shape, with a ``DeprecationWarning``. Use ``apply_ao(color, ao)``.
    return_stages : bool
        Also return a dict of the intermediate images: the estimator's stages
        (``hbao(..., return_stages=True)``; at half resolution they are the
        half-resolution image's), plus ``"raw_ao"`` (the estimator's output, at
        its own resolution), ``"blurred_ao"`` (the final AO) and, at half
        resolution, ``"depth_half"`` and ``"normals_half"``.

    Returns
    -------
    ao : (H, W) ndarray of ``dtype``
        Final accessibility in ``[0, 1]`` (1 = unoccluded, background exactly 1).
    (ao, stages)
        With ``return_stages=True``: that array and the dict of stages. Nothing else changes the
        shape of the result; colour is :func:`apply_ao`'s job.

    Conventions: ``docs/conventions.md``; the stages: ``docs/stages.md``.

    Examples
    --------
    >>> import numpy as np
    >>> from hbao_ref import Camera, HBAOParams, render
    >>> cam = Camera.perspective(fovy_deg=60, width=32, height=24)
    >>> depth = np.full((24, 32), 2.0)          # a wall facing the camera: nothing occludes it
    >>> ao = render(depth, cam, HBAOParams(radius=0.5))
    >>> ao.shape, float(ao.min())
    ((24, 32), 1.0)
    >>> ao, stages = render(depth, cam, HBAOParams(radius=0.5), return_stages=True)
    >>> sorted(stages)[:3]
    ['a_max', 'ao', 'blurred_ao']
    """
    params = check_params(params)
    if blur is not None and not isinstance(blur, BlurParams):
        raise ValueError(f"blur must be a BlurParams or None, got {type(blur).__name__}")
    if resolution not in RESOLUTIONS:
        raise ValueError(f"resolution must be one of {', '.join(map(repr, RESOLUTIONS))}, got {resolution!r}")
    # The checks, once, at the entry: the depth is copied here and only here, then trusted below.
    check_camera(camera)
    d = check_depth(depth, camera=camera)
    dt = float_dtype(dtype).type
    noise_tile = resolve_noise(params, None)
    given = check_normals(normals, d.shape)
    workers = resolve_workers(workers)
    stages = {}
    if resolution == "full":
        raw = hbao_unchecked(d, camera, params, normals=given, noise=noise_tile, dtype=dt, pixels=None,
                             workers=workers, return_stages=return_stages, progress=progress)
        if return_stages:
            raw, stages = raw
        if blur is None:
            ao = raw
        else:
            geo = {}
            if blur.uses_normals:  # the normals the estimator used (given and cleaned, or reconstructed)
                geo = dict(normals=reconstruct_normals_unchecked(d, camera, background_depth=params.background_depth,
                                                                 normals=given), camera=camera)
            ao = cross_bilateral_blur(raw, d, params=blur, background_depth=params.background_depth, dtype=dtype,
                                      **geo)
    else:
        dh, nh = downsample_depth_unchecked(d, normals=given, background_depth=params.background_depth)
        cam_h = half_camera(camera)
        p_h = params if params.max_radius_px is None else params.replace(max_radius_px=max(1.0, params.max_radius_px / 2))
        raw = hbao_unchecked(dh, cam_h, p_h, normals=check_normals(nh, dh.shape), noise=noise_tile, dtype=dt,
                             pixels=None, workers=workers, return_stages=return_stages, progress=progress)
        if return_stages:
            raw, stages = raw
            stages["depth_half"] = dh
            stages["normals_half"] = nh
        up = blur if blur is not None else BlurParams(radius_px=0)
        geo = {}
        if up.uses_normals:  # full-res normals, and the half-res normals the estimator used
            bd = params.background_depth
            geo = dict(normals_full=reconstruct_normals_unchecked(d, camera, background_depth=bd, normals=given),
                       normals_half=reconstruct_normals_unchecked(dh, cam_h, background_depth=bd, normals=nh),
                       camera=camera)
        ao = bilateral_upsample_blur(raw, dh, d, params=up, background_depth=params.background_depth, dtype=dtype,
                                     **geo)
    ao = np.asarray(ao, dtype=dtype)
    if return_stages:
        stages["raw_ao"] = raw
        stages["blurred_ao"] = ao
    if color is not None:
        import warnings

        warnings.warn("render(..., color=...) is deprecated: use apply_ao(color, render(...))", DeprecationWarning,
                      stacklevel=2)
        out = (ao, apply_ao(color, ao))
        return out + (stages,) if return_stages else out
    return (ao, stages) if return_stages else ao
