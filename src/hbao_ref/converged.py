"""The converged estimator (docs/algorithm.md, "The converged estimator"): the continuous limit of hbao.

:func:`converged_hbao` marches one sample per texel column (or row) out to
``R_px`` along many un-jittered directions, with every other step (snapping,
tangent, bias, falloff, background, off-screen rule) the sampled estimator's
(:mod:`hbao_ref.march`), so that ``hbao - converged_hbao`` is the sampled
estimator's sampling error. It is re-exported from :mod:`hbao_ref.estimator`
and :mod:`hbao_ref`. Conventions: docs/conventions.md.

References
----------
- L. Bavoil, M. Sainz and R. Dimitrov, "Image-Space Horizon-Based Ambient
  Occlusion", SIGGRAPH 2008 talks (the seed; shared/SEED_DIGEST.md).
"""

from __future__ import annotations

import math

import numpy as np

from ._errstate import own_errstate
from ._validate import float_dtype
from .camera import Camera
from .march import TileConstants, accessibility
from .ndotv import converged_ndotv
from . import converged_march
from .parallel import resolve_workers, shared_ones, use_processes
from .params import HBAOParams, check_params
from .prepare import prepare_params
from .tiles import check_pixels, descending, run_tiles, tile_pixels, tile_plan, tile_positions

__all__ = ["converged_hbao", "plain_march", "CONVERGED_IGNORES", "CONVERGED_EDGE_LIMIT_PX", "SKIP"]

#: Skip the samples that cannot raise the horizon (:mod:`hbao_ref.converged_march`, the default).
#: False marches every sample (:func:`plain_march`): the same result, bit for bit, about 2-3x slower;
#: tests/test_converged_skip.py holds the two equal.
SKIP = True

_UNSET = object()
#: The keywords converged_hbao took before it took an HBAOParams (deprecated; removed in the next release),
#: with the defaults they had then (angle_bias_deg was 0 there, 30 in HBAOParams).
_CONVERGED_KEYWORDS = dict(radius=_UNSET, angle_bias_deg=0.0, falloff="quadratic", offscreen="clamp",
                           background_depth=math.inf, max_radius_px=None)
#: With offscreen="edge_depth" off-screen samples keep moving (their own centres), so the converged march
#: cannot stop where the image ends: it goes to R_px, which must then stay below this (pixels).
CONVERGED_EDGE_LIMIT_PX = 1e5
#: The settings of HBAOParams that have no converged meaning and that converged_hbao ignores (see its docstring).
CONVERGED_IGNORES = ("directions", "steps", "noise", "noise_size", "seed", "snapping", "step_count", "spacing_power",
                     "jitter", "depth_mip", "mip_footprint")


def _converged_params(params, old) -> HBAOParams:
    given = {k: v for k, v in old.items() if v is not _UNSET}
    if not given:
        return check_params(params)
    if params is not None:
        raise ValueError(f"converged_hbao: pass the settings in params, not also as keywords "
                         f"({', '.join(sorted(given))})")
    import warnings

    warnings.warn(f"converged_hbao({', '.join(f'{k}=' for k in sorted(given))}...) is deprecated: pass "
                  f"params=HBAOParams(...) instead (these keywords are removed in the next release)",
                  DeprecationWarning, stacklevel=4)  # past own_errstate's wrapper
    if "radius" not in given:
        raise ValueError("converged_hbao: radius is required with the deprecated keywords")
    kw = {k: v for k, v in _CONVERGED_KEYWORDS.items() if v is not _UNSET}
    kw.update(given)
    return HBAOParams(**kw)


@own_errstate
def converged_hbao(depth, camera: Camera, params: HBAOParams | None = None, *, directions: int = 256, normals=None,
                   pixels=None, dtype=np.float64, progress: bool = False, workers: int | None = None,
                   radius=_UNSET, angle_bias_deg=_UNSET, falloff=_UNSET, offscreen=_UNSET, background_depth=_UNSET,
                   max_radius_px=_UNSET):
    """The continuous limit of :func:`hbao`: no noise, a sample at every texel, many directions.

    Direction ``k`` of ``N`` is at angle ``2 pi k / N`` (no rotation); along it
    the march visits one sample per texel column (or row, whichever axis the
    direction is closer to) at distances ``m / max(|cos|, |sin|)``,
    ``m = 1, 2, ...`` while the distance is ``<= R_px``. Everything else
    (snapping to the texel, tangent, bias, falloff, background, off-screen
    rule) is the sampled estimator's, so the difference between the two is the
    sampled estimator's sampling error. See docs/algorithm.md.

    Which settings of ``params`` have a converged meaning:

    - honoured: ``radius``, ``angle_bias_deg``, ``angle_bias_mode``, ``falloff``,
      ``tangent`` (``"direction"``: one tangent per direction along ``(cos, -sin)``,
      and the SDK's update rule), ``offscreen`` (all three), ``sky_depth``,
      ``background_depth``, ``contrast``, and ``max_radius_px``, which always
      clamps the radius here;
    - ignored, having no converged meaning (:data:`CONVERGED_IGNORES`):
      ``directions`` (the keyword sets them), ``steps``, the noise
      (``noise``, ``noise_size``, ``seed``), ``snapping`` (the march above
      defines where the samples are) and ``step_count`` (``"sdk"`` only changes
      how a finite number of steps is chosen; the limit marches to ``R_px``),
      and the sample placement: ``spacing_power`` and ``jitter``
      (every texel is visited, so no spacing or jitter is left to choose) and
      ``depth_mip``, ``mip_footprint`` (samples one texel apart stand for a
      footprint of half-width 1/2 texel: level 0, the texel itself).
    - ``estimator="ndotv"``: the mean of the N.V term over every texel of each
      direction out to the march radius (:func:`hbao_ref.ndotv.converged_ndotv`;
      ignored there: :data:`hbao_ref.ndotv.CONVERGED_NDOTV_IGNORES`).

    Parameters
    ----------
    depth, camera, normals
        As for :func:`hbao` (docs/conventions.md).
    params : HBAOParams, optional
        Estimator settings (default ``HBAOParams()``), read as above.
    directions : int
        Number of directions (default 256).
    pixels : (K, 2) int array_like, optional
        ``(row, col)`` of the pixels to evaluate; returns a ``(K,)`` array.
        Default: every pixel, an ``(H, W)`` array.
    dtype : float32 or float64
        Working and output dtype.
    progress : bool
        Show a progress bar over directions (when standard error is a terminal).
    workers : int, optional
        Threads over tiles (default: the number of CPUs); the result does not depend on it.
    radius, angle_bias_deg, falloff, offscreen, background_depth, max_radius_px
        Deprecated (one release): the settings as keywords, with the old
        defaults (``angle_bias_deg=0``); they raise a ``DeprecationWarning``.

    Returns
    -------
    ndarray of ``dtype``
        Ambient accessibility in ``[0, 1]``.

    Conventions: docs/conventions.md.

    >>> import numpy as np
    >>> from hbao_ref import Camera, HBAOParams
    >>> a = converged_hbao(np.full((8, 8), 5.0), Camera.perspective(60, 8, 8), HBAOParams(radius=1.0), directions=8)
    >>> bool(np.all(a > 1 - 1e-9))  # a plane facing the camera occludes nothing
    True
    """
    old = dict(radius=radius, angle_bias_deg=angle_bias_deg, falloff=falloff, offscreen=offscreen,
               background_depth=background_depth, max_radius_px=max_radius_px)
    base = _converged_params(params, old)
    if base.estimator == "ndotv":  # the N.V estimator's limit (docs/algorithm.md, "The N.V estimator")
        base.replace(directions=directions)  # checks the count like the horizon's
        return converged_ndotv(depth, camera, base, directions=directions, normals=normals, pixels=pixels,
                               dtype=dtype, workers=workers)
    p = base.replace(directions=directions, steps=1, noise="none", snapping="sample", step_count="floor",
                     spacing_power=1.0, jitter="pixel", depth_mip="none", mip_footprint=1.0)
    dt = float_dtype(dtype).type
    # Steps 1-3 (seed appendix "eye-space position"; "Normals"; "AO radius R ... projected"), as hbao's.
    prep = prepare_params(depth, camera, p, normals, dt)
    H, W = camera.shape
    rpx = prep.radius_px.reshape(-1)
    sel = None if pixels is None else check_pixels(pixels, camera.shape)
    out = np.ones(H * W if sel is None else sel.size, dtype=dt)
    N = p.directions
    if p.offscreen == "edge_depth" and rpx.size and rpx.max() > CONVERGED_EDGE_LIMIT_PX:
        raise ValueError(f"converged_hbao with offscreen='edge_depth' marches every texel out to R_px, here up to "
                         f"{rpx.max():.3g} px; set max_radius_px <= {CONVERGED_EDGE_LIMIT_PX:g}")
    workers = resolve_workers(workers)
    # Worker processes (forked; they write the output in shared memory) or threads, as hbao's; a pixel
    # here costs about N directions of R_px samples, not hbao's directions x steps: judged by pixels x N.
    processes = use_processes(workers, (H * W if sel is None else sel.size) * N)
    if processes:
        out = shared_ones(out.size, dt)
    plan = tile_plan((H, W), sel, tile_pixels(dt, processes=processes), workers=workers)
    # Skip the samples that cannot rise (hbao_ref.converged_march), where a bound exists for the settings.
    skip = SKIP and converged_march.supported(p, camera)

    def tile(item):
        pos, idx = tile_positions(item, W, sel)
        # Sort by radius (descending): along any direction, the pixels still marching are a prefix.
        r = rpx[idx]
        keep = np.flatnonzero(r >= 1)
        keep = keep[descending(r[keep], math.inf)]
        if keep.size == 0:
            return
        pos, idx, r = pos[keep], idx[keep], r[keep]
        tc = TileConstants(prep, idx, dt, p)  # steps 1, 2 and 5's per-pixel terms, as hbao's

        def m_limit(c, s, unit):
            """The last step of direction ``(c, s)`` (``unit`` pixels per step)."""
            m_max = int(math.floor(r[0] / unit)) if r.size else 0
            # Past the distance at which every coordinate that moves has left the image, each sample
            # is the same clamped texel (offscreen="clamp") or is ignored ("skip"), so it changes
            # nothing: stop there. (A coordinate that moves less than 1/4 texel over the whole
            # radius never leaves its texel.) Without this a radius larger than the image marches
            # R_px samples per direction, up to MAX_RADIUS_PX = 1e15. With "edge_depth" the samples
            # keep moving off the image (their own centres), so the march goes on to R_px.
            if not tc.edge:
                reach = 0.0
                for v, size in ((c, W), (s, H)):
                    if r.size and abs(v) * r[0] >= 0.25:
                        reach = max(reach, size / abs(v))
                m_max = min(m_max, int(math.floor(reach / unit)) + 1)
            return m_max

        march = converged_march.march_tile if skip else plain_march
        total = march(prep, tc, r, N, dt, p, m_limit)
        # Step 8, as hbao's: A = clip(1 - mean_k WAO_k, 0, 1).
        out[pos] = accessibility(total, N, p.contrast, dt)

    run_tiles(tile, plan, workers, progress=progress, processes=processes)
    if processes:
        out = out.copy()  # a plain array, not a view of the shared mapping
    return out.reshape(H, W) if pixels is None else out


def plain_march(prep, tc: TileConstants, r, N: int, dt, p: HBAOParams, m_limit):
    """``sum_k WAO_k`` of one tile (pixels sorted by radius, descending): every step of every direction.

    The plain converged march, the slow twin of :func:`hbao_ref.converged_march.march_tile`.
    Conventions: docs/conventions.md.
    """
    size = tc.idx.size
    total = np.zeros(size, dt)
    for k in range(N):
        # Step 4, converged: direction k at 2 pi k / N, no rotation; one sample per texel of the major axis.
        theta = 2 * math.pi * k / N
        c, s = math.cos(theta), -math.sin(theta)
        unit = 1.0 / max(abs(c), abs(s))  # pixels per step: one texel along the major axis
        m_max = m_limit(c, s, unit)
        counts = np.searchsorted(-r, -(np.arange(1, m_max + 1) * unit), side="right")
        horizon = None
        if tc.direction:  # step 5″ (tangent="direction"): one tangent per direction
            horizon = tc.horizon(np.full(size, dt(c), dtype=dt), np.full(size, dt(s), dtype=dt))
        # Step 6 (seed "Per-sample attenuation"), with steps 5 and 7 in TileConstants.sample, as hbao's.
        a_max = np.zeros(size, dt)
        wao = np.zeros(size, dt)
        for m in range(1, m_max + 1):
            n = int(counts[m - 1])
            if n == 0:
                break
            dist = dt(m * unit)
            ox = np.full(n, dist * dt(c), dtype=dt)
            tc.sample(n, ox, np.full(n, dist * dt(s), dtype=dt), a_max[:n], wao[:n], horizon=horizon)
        total += wao
    return total
