"""The N.V estimator of the HBAO+ lineage (``HBAOParams(estimator="ndotv")``; docs/algorithm.md, N1-N6).

HBAO+ (NVIDIAGameWorks/HBAOPlus ``CoarseAO_PS.hlsl``) and its public GLSL
sample (nvpro-samples/gl_ssao ``hbao.frag.glsl``) do not integrate horizons:
every sample ``S`` of every direction adds::

    term(S) = clamp(n.V/|V| - ndotv_bias, 0, 1) * clamp(1 - |V|^2/R^2, 0, 1),   V = S - P
    AO      = sum_k sum_m w_m term(S_km) / (N n) / (1 - ndotv_bias)
    A       = clamp(1 - 2 contrast AO, 0, 1) ** power

with the march radius ``march_radius_scale * R_px``, ``n`` samples per
direction by ``step_count`` (``"fixed"``: always ``steps``), sample ``m`` at
``(m + 1 + s) step`` or ``1 + (m + s) step`` texels (``march_start``), and,
with ``deinterleave=4``, the march on the quarter-resolution grid of the
pixel's layer ``(y mod 4, x mod 4)``. Positions, normals and the fetch rules
are the horizon estimator's (steps 1, 2, 6'' and 7 of docs/algorithm.md).
Conventions: docs/conventions.md. The slow twin is hbao_ref/reference/ndotv.py.

Vectorisation: a Python loop over tiles of pixels, directions and steps; every
operation is over the pixels of a tile. A sample's offset ``D' = (S - P) / R``
is rebuilt from its integer texel offset and the depth difference, as the
horizon march does (docs/algorithm.md, "How the vectorised code evaluates it").

References
----------
- L. Bavoil, NVIDIA HBAO+ 4.0, ``CoarseAO_PS.hlsl``, ``ConstantBuffers.cpp``.
- nvpro-samples/gl_ssao, ``hbao.frag.glsl`` and ``ssao.cpp`` (after Bavoil's
  DeinterleavedTexturing sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._errstate import own_errstate
from ._placement import jitter_shift
from ._validate import float_dtype
from .noise import resolve_noise, tile_noise
from .parallel import resolve_workers, run_parallel
from .geometry import check_depth
from .params import HBAOParams
from .prepare import COORD_BOUND, check_camera, check_normals, prepare, prepare_options, prepare_unchecked
from .stages import STAGES
from .tiles import check_pixels

__all__ = ["hbao_ndotv", "hbao_ndotv_unchecked", "converged_ndotv", "march_radius_px", "sample_plan", "STAGE_MEANINGS",
           "CONVERGED_LIMIT_PX", "CONVERGED_NDOTV_IGNORES"]

#: What the stage dumps hold under ``estimator="ndotv"`` (the names and shapes of the horizon's; docs/algorithm.md).
STAGE_MEANINGS = {
    "radius_px": "the march radius R_m = march_radius_scale R_px after max_radius_px, full-resolution pixels (N2)",
    "steps": "samples per direction n (N3); 0 = not marched",
    "rotation": "rotation fraction u read from the noise (the layer's texel under deinterleave=4, N5)",
    "jitter": "jitter s read from the noise (the layer's texel under deinterleave=4, N5)",
    "sin_h": "NaN: no horizon",
    "sin_t": "NaN: no horizon",
    "a_max": "0: no horizon",
    "wao": "sum over the samples of direction k of w_m term(S) (N1, N6), before the division by N n",
    "ao": "A = clamp(1 - 2 contrast AO, 0, 1) ** power (N6)",
}

#: Pixels per tile.
TILE = 1 << 14


def march_radius_px(radius_px: np.ndarray, params: HBAOParams) -> np.ndarray:
    """N2: the march radius ``R_m`` (full-resolution pixels) from step 3's unclamped ``R_px``.

    Conventions: docs/conventions.md.
    """
    r = params.march_radius_scale * np.asarray(radius_px, dtype=np.float64)
    if params.max_radius_px is not None and params.step_count != "sdk":
        r = np.minimum(r, params.max_radius_px)
    return r


def sample_plan(radius_g: np.ndarray, jitter, params: HBAOParams):
    """N3: samples per direction (int64) and step length (float64 grid texels) for the grid radius ``R_g``.

    Conventions: docs/conventions.md.
    """
    r = np.asarray(radius_g, dtype=np.float64)
    if params.step_count == "fixed":
        return np.full(r.shape, params.steps, np.int64), r / (params.steps + 1)
    if params.step_count == "floor":
        ns = np.where(r >= 1, np.minimum(params.steps, np.floor(r)), 0).astype(np.int64)
        return ns, r / (ns + 1)
    n = np.minimum(float(params.steps), r)  # "sdk": step 3' on R_g and M / G
    step = r / (n + 1)
    if params.max_radius_px is not None:
        M = params.max_radius_px / params.deinterleave
        with np.errstate(divide="ignore", invalid="ignore"):
            cut = M / step < n
            n = np.where(cut, np.maximum(np.floor(M / step + jitter), 1.0), n)
            step = np.where(cut, M / n, step)
    ns = np.where(r > 1, np.floor(n), 0).astype(np.int64)
    return ns, step


def _in_layer(x, size, G):
    """Clamp integer indices ``x`` to the nearest index of their residue class mod ``G`` inside ``[0, size)``."""
    if G == 1:
        return np.clip(x, 0, size - 1)
    r = np.mod(x, G)
    q = (x - r) // G
    q_max = (size - r + G - 1) // G - 1
    return r + G * np.clip(q, 0, q_max)


def _noise_at(noise_tile, rows, cols, G):
    """Rotation and jitter (float64) of pixels (rows, cols): the layer's texel under deinterleave=4 (N5)."""
    if noise_tile is None:
        z = np.zeros(rows.shape)
        return z, z
    if G == 4:
        rows, cols = rows % 4, cols % 4
    return tile_noise(noise_tile, rows, cols)


@dataclass(frozen=True)
class _TermConstants:
    """N1's per-image constants (the unprojection over R, the bias, the falloff) and the term of a batch
    of samples, for the estimator and its converged limit alike."""

    ax: np.floating
    ay: np.floating
    bx: np.floating
    by: np.floating
    tiny: np.floating
    bias: np.floating
    quadratic: bool
    dtype: type

    @classmethod
    def of(cls, camera, R, params: HBAOParams, dt):
        ax, bx, ay, by = camera.unproject_coefficients()
        return cls(dt(ax), dt(ay), dt(bx / R), dt(by / R), dt(np.finfo(dt).tiny), dt(params.ndotv_bias),
                   params.falloff == "quadratic", dt)

    def term(self, dp, g, dcol, drow, kx, ky, nx, ny, nz, *, bound: bool):
        """N1 for samples at texel offsets (dcol, drow) with depth g from pixels at depth dp (in units of R).

        ``bound``: clip V's x and y to COORD_BOUND first. An off-screen texel kept at its own centre
        (``offscreen="edge_depth"``) can lie up to R_px (1e15 px) away, |V.x| up to 1e34, whose square
        overflows float32; beyond COORD_BOUND the sample is far outside the radius (W = 0), so the
        bound changes no term.
        """
        Dz = dp - g
        Dx = dcol * (self.ax * g + self.bx) - kx * Dz
        Dy = -drow * (self.ay * g + self.by) + ky * Dz
        if bound:
            np.clip(Dx, -COORD_BOUND, COORD_BOUND, out=Dx)
            np.clip(Dy, -COORD_BOUND, COORD_BOUND, out=Dy)
        vv = Dx * Dx + Dy * Dy + Dz * Dz
        ndv = (nx * Dx + ny * Dy + nz * Dz) / np.sqrt(vv + self.tiny)
        a = np.clip(ndv - self.bias, 0, 1)
        w = np.clip(1 - vv, 0, 1) if self.quadratic else (vv < 1).astype(self.dtype)
        return a * w


def _ndotv_prepared(prep, params: HBAOParams, noise_tile, dt, sel=None, stages=None, workers=1) -> np.ndarray:
    """N1-N6 for the flat pixel indices ``sel`` (default: all) of a prepared image; returns a flat array.

    ``prep`` must come from :func:`hbao_ref.prepare.prepare` without ``max_radius_px``
    (N2 applies it after the scale). ``stages``: a dict to fill (see :data:`STAGE_MEANINGS`).
    """
    cam = prep.camera
    H, W = cam.shape
    G = params.deinterleave
    N = params.directions
    R = prep.radius
    size = H * W if sel is None else sel.size
    out = np.ones(size, dtype=dt)
    rpx_all = march_radius_px(prep.radius_px.reshape(-1), params)
    ax, ay = cam.unproject_coefficients()[::2]
    n1 = _TermConstants.of(cam, R, params, dt)
    skip, edge = params.offscreen == "skip", params.offscreen == "edge_depth"
    if params.small_scale_ao is None:
        w_first = w_rest = None
    else:
        w_first, w_rest = dt(2.0 * params.small_scale_ao), dt(params.large_scale_ao)
    scale = 1.0 / (1.0 - params.ndotv_bias)
    depth_r = prep.depth_r

    def tile(bounds):
        start, stop = bounds
        pos = np.arange(start, stop)
        idx = pos if sel is None else sel[pos]
        fg = ~prep.background[idx]
        rows, cols = np.divmod(idx, W)
        rot64, jit64 = _noise_at(noise_tile, rows, cols, G)
        ns, step64 = sample_plan(rpx_all[idx] / G, jit64, params)
        ns = np.where(fg, ns, 0)
        if stages is not None:
            stages["radius_px"][idx] = np.where(fg, rpx_all[idx], 0.0)
            stages["steps"][idx] = ns
            stages["rotation"][idx], stages["jitter"][idx] = rot64, jit64
        keep = np.flatnonzero(ns >= 1)
        if keep.size == 0:
            return
        pos, idx, ns, rows, cols = pos[keep], idx[keep], ns[keep], rows[keep], cols[keep]
        rot, j64 = rot64[keep].astype(dt), jit64[keep]
        step = step64[keep].astype(dt)
        _, _, nrm = prep.geometry_at(idx)
        nx, ny, nz = (c.astype(dt) for c in nrm)
        dp = depth_r[idx]
        kx = ((cols + 0.5 - cam.cx) * ax).astype(dt)
        ky = ((rows + 0.5 - cam.cy) * ay).astype(dt)
        total = np.zeros(idx.size, dt)
        for k in range(N):
            theta = (dt(2 * math.pi) * (dt(k) + rot)) / dt(N)
            dx, dy = np.cos(theta), -np.sin(theta)
            wsum = np.zeros(idx.size, dt)
            for m in range(int(ns.max())):
                shift = jitter_shift(params.jitter, k, m, N)
                s = (np.mod(j64 + shift, 1.0) if shift else j64).astype(dt)
                t = (dt(m + 1) + s) * step if params.march_start == "step" else dt(1) + (dt(m) + s) * step
                o_col = np.floor(t * dx + dt(0.5)).astype(np.int64)
                o_row = np.floor(t * dy + dt(0.5)).astype(np.int64)
                r_s, c_s = rows + G * o_row, cols + G * o_col  # N5: the full-resolution texel
                inside = (r_s >= 0) & (r_s < H) & (c_s >= 0) & (c_s < W)
                r_f, c_f = _in_layer(r_s, H, G), _in_layer(c_s, W, G)  # the texel fetched
                if not edge:  # "clamp": the fetched texel's own point; "skip" masks the off-screen ones
                    r_s, c_s = r_f, c_f
                dcol, drow = (c_s - cols).astype(dt), (r_s - rows).astype(dt)
                term = n1.term(dp, depth_r[r_f * W + c_f], dcol, drow, kx, ky, nx, ny, nz, bound=edge)
                if skip:
                    term = np.where(inside, term, dt(0))
                if ns.min() <= m:
                    term = np.where(ns > m, term, dt(0))
                if w_first is not None:
                    term = term * (w_first if m == 0 else w_rest)
                wsum += term
            if stages is not None:
                stages["wao"][idx, k] = wsum
            total += wsum
        ao = total / (dt(N) * ns.astype(dt)) * dt(scale)
        A = np.clip(1 - dt(2.0 * params.contrast) * ao, 0, 1)
        if params.power != 1.0:
            A = A ** dt(params.power)
        out[pos] = A

    run_parallel(tile, [(s, min(s + TILE, size)) for s in range(0, size, TILE)], max(1, workers))
    return out


def _new_stages(prep, params: HBAOParams, dt):
    """The stage arrays of :func:`_ndotv_prepared` (flat), with positions and normals filled."""
    H, W = prep.camera.shape
    n, N = H * W, params.directions
    P, _, nrm = prep.geometry_at(np.arange(n))
    return {
        "positions": np.stack(P, axis=-1).reshape(H, W, 3),
        "normals": np.stack(nrm, axis=-1).reshape(H, W, 3),
        "radius_px": np.zeros(n),
        "steps": np.zeros(n, np.int64),
        "rotation": np.zeros(n),
        "jitter": np.zeros(n),
        "sin_h": np.full((n, N), np.nan, dt),
        "sin_t": np.full((n, N), np.nan, dt),
        "a_max": np.zeros((n, N), dt),
        "wao": np.zeros((n, N), dt),
    }


def _finish_stages(st, ao, shape, N, names):
    H, W = shape
    for k in ("radius_px", "steps", "rotation", "jitter"):
        st[k] = st[k].reshape(H, W)
    for k in ("sin_h", "sin_t", "a_max", "wao"):
        st[k] = st[k].reshape(H, W, N)
    st["ao"] = ao.copy()
    return {k: st[k] for k in names}


@own_errstate
def hbao_ndotv(depth, camera, params: HBAOParams, *, normals=None, noise=None, dtype=np.float64, pixels=None,
               workers: int | None = None, return_stages: bool = False):
    """:func:`hbao_ref.hbao` for ``params.estimator == "ndotv"`` (the same arguments and results).

    Conventions: docs/conventions.md; the estimator: docs/algorithm.md, "The N.V estimator".
    """
    if not isinstance(params, HBAOParams) or params.estimator != "ndotv":
        raise ValueError(f"params must be an HBAOParams with estimator='ndotv', got {params!r}")
    dt = float_dtype(dtype).type
    noise_tile = resolve_noise(params, noise)
    check_camera(camera)
    d = check_depth(depth, camera=camera)
    given = check_normals(normals, d.shape)
    if return_stages and pixels is not None:
        raise ValueError("return_stages needs the whole image: pass pixels=None")
    sel = None if pixels is None else check_pixels(pixels, camera.shape)
    return hbao_ndotv_unchecked(d, camera, params, normals=given, noise=noise_tile, dtype=dt, pixels=sel,
                                workers=resolve_workers(workers), return_stages=return_stages)


def hbao_ndotv_unchecked(d, camera, params: HBAOParams, *, normals, noise, dtype, pixels, workers: int,
                         return_stages: bool):
    """:func:`hbao_ndotv` without the checks (its inputs as :func:`hbao_ref.estimator.hbao_unchecked` takes them).

    Conventions: docs/conventions.md.
    """
    # N2 clamps the scaled radius: prepare must leave R_px unclamped.
    prep = prepare_unchecked(d, camera, normals, dtype=dtype, **{**prepare_options(params), "max_radius_px": None})
    if return_stages:
        st = _new_stages(prep, params, dtype)
        ao = _ndotv_prepared(prep, params, noise, dtype, stages=st, workers=workers).reshape(camera.shape)
        return ao, _finish_stages(st, ao, camera.shape, params.directions, list(STAGES))
    out = _ndotv_prepared(prep, params, noise, dtype, pixels, workers=workers)
    return out.reshape(camera.shape) if pixels is None else out


#: Upper bound of the converged march radius (pixels): every texel out to R_m is visited, also past the
#: image's border (clamped or edge-depth texels still add their term to the mean), so the work grows with R_m.
CONVERGED_LIMIT_PX = 1e5
#: The settings that ``converged_hbao`` ignores under ``estimator="ndotv"``: they only choose samples.
CONVERGED_NDOTV_IGNORES = ("directions", "steps", "noise", "noise_size", "seed", "step_count", "march_start",
                           "deinterleave", "jitter", "small_scale_ao", "angle_bias_deg")


@own_errstate
def converged_ndotv(depth, camera, params: HBAOParams, *, directions: int = 256, normals=None, pixels=None,
                    dtype=np.float64, workers: int | None = None):
    """The continuous limit of ``estimator="ndotv"`` (docs/algorithm.md, "The N.V estimator", converged meaning).

    Direction ``k`` of ``N`` at ``2 pi k / N``; along it one sample per texel of
    the major axis at ``m u`` pixels, ``u = 1 / max(|cos|, |sin|)``, ``m = 1, 2, ...``
    while ``m u <= R_m`` (``R_m = march_radius_scale R_px``, clamped by
    ``max_radius_px``), at full resolution. The direction's mean is the Riemann
    sum ``(u / R_m) sum_m term``, so it tends to the mean of the term over the
    segment ``[0, R_m]``; off-screen samples count as the sampled estimator's
    do (``"skip"``: 0). Every sample weighs ``large_scale_ao`` when
    ``small_scale_ao`` is set (the first sample's share of a direction tends to
    0), else 1. ``A = clamp(1 - 2 contrast AO / (1 - ndotv_bias), 0, 1) ** power``
    with ``AO`` the mean over directions; ``A = 1`` where ``R_m < 1``.
    Ignored: :data:`CONVERGED_NDOTV_IGNORES`. Conventions: docs/conventions.md.
    """
    dt = float_dtype(dtype).type
    prep = prepare(depth, camera, radius=params.radius, normals=normals,
                        background_depth=params.background_depth, max_radius_px=None, dtype=dt,
                        edge_depth=params.offscreen == "edge_depth", sky_depth=params.sky_depth)
    H, W = camera.shape
    rm = params.march_radius_scale * prep.radius_px.reshape(-1)
    if params.max_radius_px is not None:
        rm = np.minimum(rm, params.max_radius_px)
    if rm.size and rm.max() > CONVERGED_LIMIT_PX:
        raise ValueError(f"max_radius_px: converged_hbao with estimator='ndotv' visits every texel out to the march "
                         f"radius, here up to {rm.max():.3g} px; set max_radius_px <= {CONVERGED_LIMIT_PX:g}")
    sel = None if pixels is None else check_pixels(pixels, camera.shape)
    size = H * W if sel is None else sel.size
    out = np.ones(size, dtype=dt)
    N = directions
    R = prep.radius
    ax, ay = camera.unproject_coefficients()[::2]
    n1 = _TermConstants.of(camera, R, params, dt)
    skip, edge = params.offscreen == "skip", params.offscreen == "edge_depth"
    weight = 1.0 if params.small_scale_ao is None else params.large_scale_ao
    depth_r = prep.depth_r

    def tile(bounds):
        start, stop = bounds
        pos = np.arange(start, stop)
        idx = pos if sel is None else sel[pos]
        r = np.where(prep.background[idx], 0.0, rm[idx])
        keep = np.flatnonzero(r >= 1)
        if keep.size == 0:
            return
        pos, idx, r = pos[keep], idx[keep], r[keep]
        rows, cols = np.divmod(idx, W)
        _, _, nrm = prep.geometry_at(idx)
        nx, ny, nz = (c.astype(dt) for c in nrm)
        dp = depth_r[idx]
        kx = ((cols + 0.5 - camera.cx) * ax).astype(dt)
        ky = ((rows + 0.5 - camera.cy) * ay).astype(dt)
        total = np.zeros(idx.size)
        for k in range(N):
            theta = 2 * math.pi * k / N
            c, s = math.cos(theta), -math.sin(theta)
            unit = 1.0 / max(abs(c), abs(s))
            wsum = np.zeros(idx.size, dt)
            for m in range(1, int(math.floor(r.max() / unit)) + 1):
                dist = m * unit
                o_col = math.floor(dist * c + 0.5)
                o_row = math.floor(dist * s + 0.5)
                r_s, c_s = rows + o_row, cols + o_col
                inside = (r_s >= 0) & (r_s < H) & (c_s >= 0) & (c_s < W)
                r_f, c_f = np.clip(r_s, 0, H - 1), np.clip(c_s, 0, W - 1)
                if not edge:
                    r_s, c_s = r_f, c_f
                dcol, drow = (c_s - cols).astype(dt), (r_s - rows).astype(dt)
                term = n1.term(dp, depth_r[r_f * W + c_f], dcol, drow, kx, ky, nx, ny, nz, bound=False)
                live = dist <= r
                if skip:
                    live &= inside
                wsum += np.where(live, term, dt(0))
            total += wsum.astype(np.float64) * (unit / r)
        ao = total / N * (weight / (1.0 - params.ndotv_bias))
        A = np.clip(1 - 2.0 * params.contrast * ao, 0, 1)
        if params.power != 1.0:
            A = A ** params.power
        out[pos] = A.astype(dt)

    run_parallel(tile, [(s, min(s + TILE, size)) for s in range(0, size, TILE)], resolve_workers(workers))
    return out.reshape(H, W) if pixels is None else out
