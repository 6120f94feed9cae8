"""A plain NumPy transcription of the "ndotv" estimator as its specification states it, in the oracle's frame.

Used by the lineage port tests only where ``HBAOParams`` has no such preset yet, and always as a
cross-check of the preset: it reads nothing of hbao-ref's estimator (only ``Camera``'s pixel
centres and unprojection). Frame and noise: docs/conventions.md (direction ``k`` at
``theta = 2 pi (k + u) / N``, screen step ``(cos theta, -sin theta)``; pixel ``(i, j)`` reads noise
texel ``(i % h, j % w)``).

Per pixel with eye position ``P`` and unit normal ``N`` (min_diff face normal, strict "<"):

* ``R_px = march_radius_scale * R * fy / d`` (``* R * fy`` orthographic); with ``deinterleave=4``
  the march runs in quarter-res texels, ``R_g = R_px / 4``;
* ``step = R_g / (steps + 1)``; sample ``m`` at ``t = 1 + (m + s) step`` ("pixel") or
  ``(m + 1 + s) step`` ("step"); offset ``o = round(t (cos, -sin))``, the sample the full-res pixel
  ``(i, j) + g o`` (``g`` = 1 or 4), unprojected at its own centre with the depth of the texel
  clamped inside the image (or inside the pixel's layer), background at ``sky_depth``;
* term ``clamp(N.V/|V| - bias, 0, 1) clamp(1 - |V|^2/R^2, 0, 1)``, weight ``2 s_small`` for the first
  sample of a direction and ``large`` for the others when ``small_scale_ao`` is set, else 1;
* ``A = clamp(1 - 2 sum / (N steps (1 - bias)), 0, 1) ** power``.
"""

from __future__ import annotations

import numpy as np

PRESETS = {
    # ssao.cpp m_tweak defaults and hbao.frag.glsl constants
    "gl_ssao": dict(directions=8, steps=4, ndotv_bias=0.1, power=1.5, march_radius_scale=0.5, march_start="pixel",
                    deinterleave=1, small_scale_ao=None, large_scale_ao=1.0),
    "gl_ssao_cacheaware": dict(directions=8, steps=4, ndotv_bias=0.1, power=1.5, march_radius_scale=0.5,
                               march_start="pixel", deinterleave=4, small_scale_ao=None, large_scale_ao=1.0),
    # GFSDK_SSAO.h defaults, ConstantBuffers.cpp 77 and 93-98
    "hbao_plus": dict(directions=8, steps=4, ndotv_bias=0.1, power=2.0, march_radius_scale=1.0, march_start="pixel",
                      deinterleave=4, small_scale_ao=1.0, large_scale_ao=1.0),
}


def ndotv_ao(depth, camera, *, radius, sky_depth, noise, preset, **overrides):
    """The specification's AO for ``preset`` (a key of :data:`PRESETS`), float64, ``(H, W)``."""
    p = dict(PRESETS[preset], **overrides)
    H, W = camera.shape
    fg = np.isfinite(depth) & (depth > 0)
    d = np.where(fg, depth, sky_depth).astype(np.float64)
    ii, jj = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")

    def eye(i, j, di=None):
        """Eye position at pixel (i, j) (may be off-screen) with the depth of the clamped texel."""
        ci, cj = np.clip(i, 0, H - 1), np.clip(j, 0, W - 1)
        z = d[ci, cj] if di is None else di
        X, Y, Z = camera.unproject(j + 0.5, i + 0.5, z)
        return np.stack([X, Y, Z], -1)

    P = eye(ii, jj)

    def shorter(fwd_pt, back_pt):
        f = fwd_pt - P
        b = P - back_pt
        return np.where((np.sum(f * f, -1) < np.sum(b * b, -1))[..., None], f, b)

    du = shorter(eye(ii, jj + 1), eye(ii, jj - 1))
    dv = shorter(eye(ii - 1, jj), eye(ii + 1, jj))  # one texel up is +Y
    N = np.cross(du, dv)
    N /= np.linalg.norm(N, axis=-1, keepdims=True)

    R = float(radius)
    rpx = p["march_radius_scale"] * (R * camera.fy if camera.ortho else R * camera.fy / d)
    g = p["deinterleave"]
    step = (rpx / g) / (p["steps"] + 1)
    tile = np.asarray(noise, np.float64)
    th, tw = tile.shape[:2]
    u = tile[ii % th, jj % tw, 0]
    s = tile[ii % th, jj % tw, 1]
    bias = p["ndotv_bias"]
    total = np.zeros((H, W))
    for k in range(p["directions"]):
        theta = 2 * np.pi * (k + u) / p["directions"]
        cx, cy = np.cos(theta), -np.sin(theta)
        for m in range(p["steps"]):
            t = (1 + (m + s) * step) if p["march_start"] == "pixel" else (m + 1 + s) * step
            ox, oy = np.rint(t * cx).astype(np.int64), np.rint(t * cy).astype(np.int64)
            si, sj = ii + g * oy, jj + g * ox
            if g == 1:
                S = eye(si, sj)
            else:  # clamp inside the pixel's layer: texel (i % 4 + 4 q)
                qi = np.clip(ii // 4 + oy, 0, (H + 3) // 4 - 1) * 4 + ii % 4
                qj = np.clip(jj // 4 + ox, 0, (W + 3) // 4 - 1) * 4 + jj % 4
                S = eye(si, sj, d[np.minimum(qi, H - 1), np.minimum(qj, W - 1)])
            V = S - P
            vv = np.sum(V * V, -1)
            with np.errstate(invalid="ignore", divide="ignore"):
                c = np.where(vv > 0, np.sum(N * V, -1) / np.sqrt(vv), 0.0)
            term = np.clip(c - bias, 0, 1) * np.clip(1 - vv / (R * R), 0, 1)
            if p["small_scale_ao"] is None:
                w = 1.0
            else:
                w = 2 * p["small_scale_ao"] if m == 0 else p["large_scale_ao"]
            total += w * term
    ao = total / (p["directions"] * p["steps"]) / (1 - bias)
    a = np.clip(1 - 2 * ao, 0, 1) ** p["power"]
    return np.where(fg, a, np.nan)
