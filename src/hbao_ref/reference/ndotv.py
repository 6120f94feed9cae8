"""A slow, obviously correct per-pixel transcription of docs/algorithm.md, "The N.V estimator" (N1-N6).

Written from the algorithm text, not from the vectorised code: plain Python
floats and the math module, one pixel, one direction, one sample at a time.
The normal (given and cleaned, or reconstructed with ``min_diff`` under the
fetch rules) is the horizon estimator's slow loop's
(:func:`hbao_ref.reference.estimator.used_normal`, step 2); what is new here:

- N1: term(S) = clamp(n.V/|V| - ndotv_bias, 0, 1) W, W = clamp(1 - |V|^2/R^2, 0, 1)
  ("none": 1 inside R, else 0), 0 at V = 0 and at a background texel;
- N2: R_m = march_radius_scale R_px, clamped by max_radius_px ("floor", "fixed"),
  divided by 4 under deinterleave=4 (and so is max_radius_px);
- N3: "fixed" n = steps, step = R_g / (steps + 1); "floor" and "sdk" as step 3 / 3';
- N4: t_m = (m + 1 + s) step or 1 + (m + s) step, offset floor(t cos + 1/2), floor(-t sin + 1/2);
- N5: deinterleave=4: the sample is texel (i + 4 o_row, j + 4 o_col), clamped inside
  the layer, noise from texel (i mod 4, j mod 4);
- N6: weights 2 small, large, ...; AO = sum / (N n) / (1 - bias);
  A = clamp(1 - 2 contrast AO, 0, 1) ** power;
- the converged limit (:func:`converged_pixel`): the Riemann mean of the term
  along each direction out to R_m, at full resolution.

Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math


from .estimator import is_background, pixel_loop, sample_jitter, unproject, used_normal

__all__ = ["ndotv_pixel", "ndotv_loop", "converged_pixel", "march_radius", "plan", "sample_point", "term", "weight"]

MAX_RADIUS_PX = 1e15  # step 3: the projected radius is capped here


def _pos(depth, cam, i, j, background_depth, sky_depth):
    """The point of on-screen texel (i, j): None at a background texel, unless sky_depth."""
    d = float(depth[i, j])
    if is_background(d, background_depth):
        if sky_depth is None:
            return None
        d = sky_depth
    return unproject(cam, i, j, d)


def march_radius(cam, params, d):
    """N2: the march radius R_m in full-resolution pixels at depth d."""
    r = params.radius * cam.fy if cam.ortho else params.radius * cam.fy / d
    r = params.march_radius_scale * min(r, MAX_RADIUS_PX)
    if params.max_radius_px is not None and params.step_count != "sdk":
        r = min(r, params.max_radius_px)
    return r


def plan(params, R_g, jitter):
    """N3: (samples per direction, step length in grid texels) for the grid radius R_g."""
    G = params.deinterleave
    if params.step_count == "fixed":
        return params.steps, R_g / (params.steps + 1)
    if params.step_count == "floor":
        if R_g < 1:
            return 0, 0.0
        n = min(params.steps, math.floor(R_g))
        return n, R_g / (n + 1)
    if R_g <= 1:  # "sdk": step 3' on R_g and M / G
        return 0, 0.0
    n = min(float(params.steps), R_g)
    step = R_g / (n + 1)
    if params.max_radius_px is not None:
        M = params.max_radius_px / G
        if M / step < n:
            n = max(math.floor(M / step + jitter), 1)
            step = M / n
    return math.floor(n), step


def _clamp_in_layer(x, size, G):
    """The nearest index of x's residue class mod G inside [0, size)."""
    r = x % G
    q = (x - r) // G
    q_max = (size - r + G - 1) // G - 1
    return r + G * min(max(q, 0), q_max)


def sample_point(depth, cam, params, row, col):
    """The point a sample at full-resolution texel (row, col) reads (None: it gives 0), by N5's off-screen rule."""
    H, W = depth.shape
    bgd, sky = params.background_depth, params.sky_depth
    if 0 <= row < H and 0 <= col < W:
        return _pos(depth, cam, row, col, bgd, sky)
    if params.offscreen == "skip":
        return None
    G = params.deinterleave
    cr, cc = _clamp_in_layer(row, H, G), _clamp_in_layer(col, W, G)
    if params.offscreen == "clamp":
        return _pos(depth, cam, cr, cc, bgd, sky)
    d = float(depth[cr, cc])  # "edge_depth": the off-screen texel's own centre, the layer's edge depth
    if is_background(d, bgd):
        if sky is None:
            return None
        d = sky
    return unproject(cam, row, col, d)


def term(P, n, S, params):
    """N1 for one sample point S (None counts 0)."""
    if S is None:
        return 0.0
    V = (S[0] - P[0], S[1] - P[1], S[2] - P[2])
    vv = V[0] * V[0] + V[1] * V[1] + V[2] * V[2]
    if vv == 0:
        return 0.0
    ndv = (n[0] * V[0] + n[1] * V[1] + n[2] * V[2]) / math.sqrt(vv)
    a = min(max(ndv - params.ndotv_bias, 0.0), 1.0)
    R2 = params.radius * params.radius
    if params.falloff == "quadratic":
        w = min(max(1.0 - vv / R2, 0.0), 1.0)
    else:
        w = 1.0 if vv < R2 else 0.0
    return a * w


def weight(params, m):
    """N6: the weight of sample m of a direction."""
    if params.small_scale_ao is None:
        return 1.0
    return 2.0 * params.small_scale_ao if m == 0 else params.large_scale_ao


def ndotv_pixel(depth, cam, params, i, j, *, normals=None, noise=None, record=None):
    """Accessibility A of pixel (i, j) under estimator="ndotv" (N1-N6).

    ``record`` (optional dict) receives the pixel's stages: radius_px, steps, wao (list per direction).
    """
    bgd = params.background_depth
    d = float(depth[i, j])
    if is_background(d, bgd):
        return 1.0
    P = unproject(cam, i, j, d)
    n = used_normal(depth, cam, i, j, normals, background_depth=bgd, params=params)
    G = params.deinterleave
    R_m = march_radius(cam, params, d)
    if noise is None:
        u, s = 0.0, 0.0
    else:
        ni, nj = (i % 4, j % 4) if G == 4 else (i, j)  # N5: the layer's noise texel
        texel = noise[ni % noise.shape[0], nj % noise.shape[1]]
        u, s = float(texel[0]), float(texel[1])
    nsteps, step = plan(params, R_m / G, s)
    N = params.directions
    if record is not None:
        record.update(radius_px=R_m, steps=nsteps, wao=[0.0] * N)
    if nsteps == 0:
        return 1.0
    total = 0.0
    for k in range(N):
        theta = 2 * math.pi * (k + u) / N
        dx, dy = math.cos(theta), -math.sin(theta)
        wsum = 0.0
        for m in range(nsteps):
            sk = sample_jitter(params, s, k, m)
            t = (m + 1 + sk) * step if params.march_start == "step" else 1 + (m + sk) * step
            o_col, o_row = math.floor(t * dx + 0.5), math.floor(t * dy + 0.5)
            S = sample_point(depth, cam, params, i + G * o_row, j + G * o_col)
            wsum += weight(params, m) * term(P, n, S, params)
        if record is not None:
            record["wao"][k] = wsum
        total += wsum
    ao = total / (N * nsteps) / (1.0 - params.ndotv_bias)
    A = min(max(1.0 - 2.0 * params.contrast * ao, 0.0), 1.0)
    return A ** params.power


def ndotv_loop(depth, cam, params, *, normals=None, noise=None):
    """:func:`ndotv_pixel` at every pixel: the accessibility image, ``(H, W)`` float64."""
    return pixel_loop(ndotv_pixel, depth, cam, params, normals=normals, noise=noise)


def converged_pixel(depth, cam, params, i, j, *, normals=None, directions=256):
    """The converged limit of "ndotv" at pixel (i, j): every texel of each direction out to R_m, full resolution.

    R_m = march_radius_scale R_px clamped by max_radius_px (always); direction k at 2 pi k / N, samples at
    m u px, u = 1 / max(|cos|, |sin|), while m u <= R_m; the direction's mean (u / R_m) sum term; the
    weight large_scale_ao (small_scale_ao set) or 1; A = clamp(1 - 2 contrast AO / (1 - bias), 0, 1) ** power.
    """
    bgd = params.background_depth
    d = float(depth[i, j])
    if is_background(d, bgd):
        return 1.0
    P = unproject(cam, i, j, d)
    n = used_normal(depth, cam, i, j, normals, background_depth=bgd, params=params)
    r = params.radius * cam.fy if cam.ortho else params.radius * cam.fy / d
    r = params.march_radius_scale * min(r, MAX_RADIUS_PX)
    if params.max_radius_px is not None:
        r = min(r, params.max_radius_px)
    if r < 1:
        return 1.0
    flat = params.replace(deinterleave=1, march_start="step")  # the fetch rules at full resolution
    total = 0.0
    for k in range(directions):
        theta = 2 * math.pi * k / directions
        c, s = math.cos(theta), -math.sin(theta)
        unit = 1.0 / max(abs(c), abs(s))
        m, acc = 1, 0.0
        while m * unit <= r:
            dist = m * unit
            S = sample_point(depth, cam, flat, i + math.floor(dist * s + 0.5), j + math.floor(dist * c + 0.5))
            acc += term(P, n, S, params)
            m += 1
        total += acc * unit / r
    w = 1.0 if params.small_scale_ao is None else params.large_scale_ao
    ao = total / directions * w / (1.0 - params.ndotv_bias)
    return min(max(1.0 - 2.0 * params.contrast * ao, 0.0), 1.0) ** params.power
