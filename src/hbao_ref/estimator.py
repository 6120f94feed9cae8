"""The horizon-based estimator (seed: "The horizon-based estimator"; steps 1-8 of docs/algorithm.md).

For each pixel ``P`` and each of ``N`` screen directions, march the depth
image, snap every sample to its texel, unproject it with that texel's depth,
and integrate the rise of the horizon with the seed's per-sample attenuation::

    a(S)  = sin(phi(S)) - sin(t(S) + bias)          # the seed's AO(S)
    if a(S) > a_max:  WAO += W(r) * (a(S) - a_max);  a_max = a(S)
    A     = 1 - mean over directions of WAO

``phi(S)`` is the elevation of ``D = S - P`` above the eye-space XY plane
(``sin phi = D.z / |D|``) and ``t(S)`` the elevation of the tangent plane in
the sample's own slice: the plane through ``P`` spanned by the view vector
``V`` and ``D`` (the plane that holds the eye, ``P`` and ``S``), cut by the
tangent plane, ``T = (n.V) D - (n.D) V``. So every sample is compared with the
tangent in the direction it really lies in. On a plane ``D`` lies in the
tangent plane and ``a(S) = 0`` exactly (up to rounding): snapping alone
creates no occlusion. When every sample lies on the nominal slice,
``t(S) = t`` and this is the seed's recurrence word for word.

The port conventions of :class:`~hbao_ref.HBAOParams` (``angle_bias_mode``,
``tangent="direction"`` with the SDK's update rule, ``snapping="step"``,
``offscreen="edge_depth"``, ``step_count="sdk"``, ``sky_depth``,
``contrast``) switch single steps to NVIDIA's SDK forms; the defaults are the
above, bit for bit. See docs/algorithm.md for the derivation and the source of
each step and switch; conventions (frames, pixel centres, noise layout) are in
docs/conventions.md; the slow twin, one pixel at a time, is
:mod:`hbao_ref.reference.estimator`.

Layout (docs/architecture.md): steps 1-3 are :mod:`hbao_ref.prepare`
(:func:`prepare`, :class:`Prepared`), the per-sample update of steps 5-7 and
step 8 are :mod:`hbao_ref.march`, the tiles :mod:`hbao_ref.tiles`. This
module is :func:`hbao`: its tile body is the sequence of steps, each marked
with the step of docs/algorithm.md and the seed slide it follows, and the
stage recording (:data:`STAGES`, from the registry :mod:`hbao_ref.stages`).
:func:`converged_hbao` is :mod:`hbao_ref.converged`'s, re-exported here.

Vectorisation: Python loops run over tiles of pixels, directions and steps,
never over pixels; each tile is sorted by its step count so that the pixels
still marching at step ``j`` are a prefix of the tile.

References
----------
- L. Bavoil, M. Sainz and R. Dimitrov, "Image-Space Horizon-Based Ambient
  Occlusion", SIGGRAPH 2008 talks (the seed; shared/SEED_DIGEST.md).
- L. Bavoil and M. Sainz, NVIDIA DirectX 10 SDK sample "Horizon-Based Ambient
  Occlusion", ``HorizonBasedAOEngine.fx`` (normal and quality modes), and its
  DirectX 11 successor (the HBAO sample's ``HorizonOcclusion``/``ComputeSteps``).
"""

from __future__ import annotations

import math

import numpy as np

from ._errstate import own_errstate
from ._placement import Placement, mip_levels
from ._validate import float_dtype
from .camera import Camera
from .converged import CONVERGED_EDGE_LIMIT_PX, CONVERGED_IGNORES, converged_hbao
from .geometry import check_depth
from .march import TileConstants, accessibility, round_half_away
from .ndotv import hbao_ndotv_unchecked
from .noise import resolve_noise, tile_noise
from .parallel import resolve_workers, shared_ones, use_processes
from .params import HBAOParams, check_params
from .prepare import (COORD_BOUND, MAX_RADIUS_PX, Prepared, check_camera, check_normals, prepare, prepare_options,
                      prepare_unchecked, sample_counts)
from .stages import STAGES
from .tiles import check_pixels, descending, run_tiles, tile_pixels, tile_plan, tile_positions

__all__ = ["hbao", "hbao_unchecked", "converged_hbao", "prepare", "Prepared"]
#: Also importable from here, as before the estimator was split into modules: the set-up's constants,
#: the converged estimator's, and the stage table.
REEXPORTED = (COORD_BOUND, MAX_RADIUS_PX, CONVERGED_EDGE_LIMIT_PX, CONVERGED_IGNORES, STAGES)

#: Skip pixels with nothing to march and compact the tile as step counts run out (the default).
#: False marches every foreground pixel with masks instead: the same result, bit for bit, slower;
#: tests/test_estimator.py holds the two equal.
COMPACT = True


@own_errstate
def hbao(depth, camera: Camera, params: HBAOParams | None = None, *, normals=None, noise=None,
         dtype=np.float64, pixels=None, workers: int | None = None, return_stages: bool = False,
         progress: bool = False):
    """Horizon-based ambient occlusion of a depth image (the sampled estimator).

    Parameters
    ----------
    depth : (H, W) array_like
        Linear eye depth ``d = -Z_eye``; background where non-finite, ``<= 0``
        or ``>= params.background_depth``. Any real float or integer dtype.
    camera : Camera
        The camera that produced ``depth`` (``camera.shape == depth.shape``).
    params : HBAOParams, optional
        Estimator parameters (defaults: ``HBAOParams()``), the port-convention
        switches included (``HBAOParams.preset``; docs/porting.md, section 6).
        ``estimator="ndotv"`` runs the HBAO+ lineage's N.V estimator instead
        (:mod:`hbao_ref.ndotv`; docs/algorithm.md, "The N.V
        estimator"), with the same arguments and results (``progress`` unused).
    normals : (H, W, 3) array_like, optional
        Unit eye-space normals facing the camera; cleaned by the rule in
        docs/conventions.md. ``None``: face normals reconstructed from depth.
    noise : (h, w, 2) array_like, optional
        A caller-supplied noise tile (rotation fraction, jitter) in ``[0, 1)``,
        used instead of ``params.noise``; layout as :func:`noise_texture`.
    dtype : float32 or float64
        Working and output dtype (float64 is the reference precision).
    pixels : (K, 2) int array_like, optional
        ``(row, col)`` of the only pixels to evaluate; the result is then a
        ``(K,)`` array (the same values the full image has there).
    workers : int, optional
        Workers over tiles of pixels (default: the number of CPUs, at most 8):
        forked worker processes sharing the output where that is safe and the
        image is large, else threads (:data:`hbao_ref.parallel.PROCESSES`).
        The result does not depend on it, bit for bit.
    return_stages : bool
        Also return a dict of every intermediate stage (see :data:`STAGES`),
        for finding the first stage where a port departs from the reference.
    progress : bool
        Show a progress bar (tqdm) over tiles when standard error is a terminal.

    Returns
    -------
    (H, W) ndarray of ``dtype``
        Ambient accessibility in ``[0, 1]`` (1 = unoccluded); background is
        exactly 1. With ``return_stages``, ``(ao, stages)``.

    Conventions: docs/conventions.md. Algorithm and sources: docs/algorithm.md.

    >>> import numpy as np
    >>> from hbao_ref import Camera, HBAOParams
    >>> depth = np.full((16, 16), 4.0)
    >>> depth[:, 8:] = 3.0  # a step: the right half is nearer
    >>> ao = hbao(depth, Camera.perspective(60, 16, 16), HBAOParams(radius=2.0, directions=8, steps=4))
    >>> ao.shape, ao.dtype
    ((16, 16), dtype('float64'))
    >>> bool(ao[8, 7] < 1.0 == ao[8, 0])  # the far side is occluded next to the step, not far from it
    True
    """
    params = check_params(params)
    # The checks, once, at the entry (the depth is copied here and only here); then the unchecked body.
    dt = float_dtype(dtype).type
    noise_tile = resolve_noise(params, noise)
    check_camera(camera)
    d = check_depth(depth, camera=camera)
    given = check_normals(normals, d.shape)
    workers = resolve_workers(workers)
    if return_stages and pixels is not None:
        raise ValueError("return_stages needs the whole image: pass pixels=None")
    sel = None if pixels is None else check_pixels(pixels, camera.shape)
    return hbao_unchecked(d, camera, params, normals=given, noise=noise_tile, dtype=dt, pixels=sel, workers=workers,
                          return_stages=return_stages, progress=progress)


@own_errstate
def hbao_unchecked(d: np.ndarray, camera: Camera, params: HBAOParams, *, normals, noise, dtype, pixels, workers: int,
                   return_stages: bool, progress):
    """:func:`hbao` without the checks: it trusts its input, as the entry that checked it (in the manner
    of scikit-image's ``denoise_bilateral`` and ``_denoise_bilateral``).

    ``d``: :func:`hbao_ref.geometry.check_depth`'s float64 ``(H, W)`` array (not copied again);
    ``camera``: checked by :func:`hbao_ref.prepare.check_camera`; ``normals``:
    :func:`hbao_ref.prepare.check_normals`' result or None; ``noise``: :func:`hbao_ref.noise.resolve_noise`'s
    tile or None; ``dtype``: ``np.float32`` or ``np.float64``; ``pixels``: flat pixel indices
    (:func:`hbao_ref.tiles.check_pixels`) or None; ``workers``: :func:`hbao_ref.parallel.resolve_workers`'
    count. Returns what :func:`hbao` returns. Conventions: docs/conventions.md.
    """
    if params.estimator == "ndotv":  # the HBAO+ lineage's N.V estimator (docs/algorithm.md, "The N.V estimator")
        return hbao_ndotv_unchecked(d, camera, params, normals=normals, noise=noise, dtype=dtype, pixels=pixels,
                                    workers=workers, return_stages=return_stages)
    prep = prepare_unchecked(d, camera, normals, dtype=dtype, **prepare_options(params))
    if return_stages:
        stages = _new_stages(prep, params, noise, dtype)
        ao = _hbao_prepared(prep, params, noise, dtype, stages=stages, workers=workers,
                            progress=progress).reshape(camera.shape)
        return ao, _finish_stages(stages, ao, camera.shape, params.directions)
    if pixels is None:
        return _hbao_prepared(prep, params, noise, dtype, workers=workers, progress=progress).reshape(camera.shape)
    return _hbao_prepared(prep, params, noise, dtype, pixels, workers=workers, progress=progress)


def _new_stages(prep: Prepared, params: HBAOParams, noise_tile, dt):
    H, W = prep.camera.shape
    N = params.directions
    n = H * W
    st = {
        "sin_h": np.full((n, N), np.nan, dt),
        "sin_t": np.full((n, N), np.nan, dt),
        "a_max": np.zeros((n, N), dt),
        "wao": np.zeros((n, N), dt),
    }
    P, _, nrm = prep.geometry_at(np.arange(n))
    st["positions"] = np.stack(P, axis=-1).reshape(H, W, 3)
    st["normals"] = np.stack(nrm, axis=-1).reshape(H, W, 3)
    st["radius_px"] = prep.radius_px.copy()
    if noise_tile is None:
        st["rotation"] = np.zeros((H, W))
        st["jitter"] = np.zeros((H, W))
    else:
        i, j = np.mgrid[0:H, 0:W]
        st["rotation"], st["jitter"] = tile_noise(noise_tile, i, j)
    st["steps"] = sample_counts(prep.radius_px, st["jitter"], params)[0]
    return st


def _finish_stages(st, ao, shape, N):
    H, W = shape
    for k in ("sin_h", "sin_t", "a_max", "wao"):
        st[k] = st[k].reshape(H, W, N)
    st["ao"] = ao.copy()
    return {k: st[k] for k in STAGES}


def _hbao_prepared(prep: Prepared, params: HBAOParams, noise_tile, dt, sel=None, stages=None, workers=1,
                   progress=False) -> np.ndarray:
    """Steps 3-8 for the flat pixel indices ``sel`` (default: all), tile by tile; returns a flat array."""
    H, W = prep.camera.shape
    N, steps = params.directions, params.steps
    rpx = prep.radius_px.reshape(-1)
    size = H * W if sel is None else sel.size
    # Worker processes (forked; they write the output in shared memory) or threads: parallel.use_processes.
    processes = stages is None and use_processes(workers, size)
    out = shared_ones(size, dt) if processes else np.ones(size, dtype=dt)

    sdk_counts = params.step_count == "sdk"
    step_snap = params.snapping == "step"
    levels = mip_levels(prep, params)  # depth_mip="nearest", else None

    def tile(item):
        pos, idx = tile_positions(item, W, sel)

        # Step 3 (seed "AO radius R ... projected ... approximated by a circle"; SDK numSteps = min(NumSteps,
        # radius in pixels)): samples per direction and step length; none (A = 1) when R_px < 1 (or, step 3′
        # "sdk", <= 1). The SDK's step count depends on the jitter (its dithered cut).
        jit64 = None
        if sdk_counts:
            jit64 = np.zeros(idx.size) if noise_tile is None else tile_noise(noise_tile, idx // W, idx % W)[1]
        ns, step64 = sample_counts(rpx[idx], jit64, params)
        if COMPACT:
            # Skip the pixels with nothing to march, and sort the rest by step count (descending,
            # stable) so the pixels still marching at step j are a prefix of the tile.
            keep = np.flatnonzero(ns >= 1)
            keep = keep[descending(ns[keep], steps)]
        else:  # every foreground pixel, in image order, each step masked to the pixels that take it
            keep = np.flatnonzero(~prep.background[idx])
        if keep.size == 0:
            return
        pos, idx, ns = pos[keep], idx[keep], ns[keep]

        # Steps 1, 2 and 5's per-pixel terms (seed appendix "eye-space position of a sample"; "Normals: use
        # the per-pixel face normal"): P, n and V of the tile's pixels, the terms of the slice tangent.
        tc = TileConstants(prep, idx, dt, params)
        jmax = int(ns.max())  # no step beyond the largest step count of the tile
        counts = [int(np.count_nonzero(ns > j)) if COMPACT else idx.size for j in range(jmax)]
        step_px = step64[keep].astype(dt)

        # Step 4 (seed "rotate the set of directions randomly per pixel and jitter the samples"; SDK
        # tRandom.Load(pos & 63)): the pixel's rotation fraction u and jitter s, from the tiled noise.
        if noise_tile is None:
            rot = np.zeros(idx.size, dt)
            jit = np.zeros(idx.size, dt)
        else:
            r64, j64 = tile_noise(noise_tile, idx // W, idx % W)
            rot, jit = r64.astype(dt), j64.astype(dt)
        # Steps 6‴, 4″ and 6⁗ (XeGTAO's spacing power, R1 jitter and depth MIP) place the samples;
        # None: the seed's (j + 1 + s) step_px.
        place = None if not params.placed else Placement(params, tc, np.zeros(idx.size) if noise_tile is None
                                                         else j64, ns, step64[keep], dt, levels)
        total = np.zeros(idx.size, dt)
        mb, oxb, oyb = np.empty((3, idx.size), dt)  # the samples' offsets, reused by every step
        for k in range(N):
            # Step 4: direction k at theta_k = 2 pi (k + u) / N; screen step (dx, dy) = (cos, -sin) * step_px.
            theta = (dt(2 * math.pi) * (dt(k) + rot)) / dt(N)
            dx = np.cos(theta) * step_px
            dy = -np.sin(theta) * step_px
            if step_snap:
                # Step 4′ (snapping="step", SDK snap_uv_offset): the jitter offset and the step vector each
                # rounded to whole texels; sample j at round(s dx) + (j + 1) round(dx).
                jx, jy = round_half_away(jit * dx), round_half_away(jit * dy)
                dx, dy = round_half_away(dx), round_half_away(dy)
            # Step 5″ (tangent="direction", the SDK's dPdu, dPdv): one tangent per direction, before the march.
            horizon = tc.horizon(dx, dy) if tc.direction else None
            # Step 6 (seed "Per-sample attenuation: WAO += W(S1) AO(S1); if phi(S2) > phi(S1): ..."): the march.
            # TileConstants.sample snaps each sample to its texel (seed appendix), applies step 7's
            # off-screen rule and compares it with step 5's tangent in its own slice.
            a_max = np.zeros(idx.size, dt)
            wao = np.zeros(idx.size, dt)
            record = None if stages is None else _horizon_recorder(stages, idx, k)
            for j in range(jmax):
                n = counts[j]
                if n == 0:
                    break
                if step_snap:
                    ox, oy = jx[:n] + dt(j + 1) * dx[:n], jy[:n] + dt(j + 1) * dy[:n]
                elif place is not None:
                    ox, oy = place.offsets(k, j, n, dx, dy)
                else:
                    m = np.add(dt(j + 1), jit[:n], out=mb[:n])  # sample j at (j + 1 + s) * step_px
                    ox, oy = np.multiply(m, dx[:n], out=oxb[:n]), np.multiply(m, dy[:n], out=oyb[:n])
                tc.sample(n, ox, oy, a_max[:n], wao[:n], record=record, active=None if COMPACT else ns > j,
                          horizon=horizon)
            if stages is not None:
                stages["wao"][idx, k] = wao
                stages["a_max"][idx, k] = a_max
            total += wao

        # Step 8 (SDK HORIZON_BASED_AO_PS: 1.0 - ao / g_NumDir * g_Contrast): A = clip(1 - mean_k WAO_k, 0, 1).
        out[pos] = accessibility(total, N, params.contrast, dt)

    run_tiles(tile, tile_plan((H, W), sel, tile_pixels(dt, processes=processes), workers=workers), workers,
              progress=progress, processes=processes)
    return out.copy() if processes else out  # a plain array, not a view of the shared mapping


def _horizon_recorder(stages, idx, k):
    """A callback for :meth:`hbao_ref.march.TileConstants.sample` that keeps the sines of the sample that set the horizon."""

    def record(n, rises, sin_phi, sin_tb):
        where = idx[:n][rises]
        stages["sin_h"][where, k] = sin_phi[rises]
        stages["sin_t"][where, k] = sin_tb[rises]

    return record
