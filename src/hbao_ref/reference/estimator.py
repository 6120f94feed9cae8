"""A slow, obviously correct per-pixel transcription of docs/algorithm.md, steps 1-8, with every switch.

The specification a port author can read: written from the algorithm text,
not from the fast path (it imports nothing of hbao_ref but ``HBAOParams``):
plain Python floats and the math module, one pixel, one direction, one sample
at a time. :func:`hbao_pixel` is the estimator at one pixel, steps 1-8, each
marked with its step; :func:`hbao_loop` runs it over an image. The vectorised
estimator, :func:`hbao_ref.hbao`, must agree with it to 1e-10 in float64
(tests/test_estimator.py, tests/test_conventions.py, tests/test_sampling.py).
Conventions (frames, pixel centres, noise layout): docs/conventions.md.

The switches of ``HBAOParams`` (docs/algorithm.md, "Port conventions"):

- ``angle_bias_mode``: ``"angle"`` sin(min(t + bias, 90 deg)); ``"tangent"``
  tan h0 = tan t + tan(bias), sin h0 = tan h0 / sqrt(1 + tan^2 h0);
- ``tangent``: ``"slice"`` the tangent of each sample's slice (V, D) and the
  seed's update on a = sin phi - sin(t + bias); ``"direction"`` one tangent per
  direction, ``T = dx dPdu + dy dPdv``, ``tan t = T.z / |T.xy|``, ``tan S = D.z / |D.xy|``,
  and the SDK's update ``if tan S > tan h: ao += W(r)(sin S - sin h); h = S``;
- ``snapping``: ``"sample"`` each sample snapped from the pixel centre;
  ``"step"`` round(jitter step dir) + m round(step dir) texels;
- ``offscreen``: ``"clamp"``, ``"skip"``, ``"edge_depth"`` (the off-screen texel's
  own centre, unprojected with the depth of the clamped edge texel; also for
  the neighbours of normals and tangents);
- ``step_count``: ``"floor"`` or ``"sdk"`` (the SDK's ComputeSteps);
- ``sky_depth``: background texels read as geometry at that depth;
- ``contrast``: the output clamp(1 - contrast (1 - A), 0, 1);
- the sample placement (docs/algorithm.md, "Sample placement"):
  ``spacing_power`` p, sample m at (n + 1) step ((m + 1 + s) / (n + 1))^p;
  ``jitter`` "direction" s_k = frac(s + frac(k phi)), "step"
  s_km = frac(s + frac((k + m N) phi)); ``depth_mip="nearest"``: an on-screen
  sample texel replaced by the least (d / R, flat index) of the square of
  half-width 2^L - 1 around it, clipped to the image, found by brute force.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import HBAOParams

__all__ = ["hbao_pixel", "hbao_loop", "reconstructed_normal", "used_normal", "direction_tangents", "projected_radius",
           "step_plan", "biased_horizon", "sample_term", "placed_texel", "PHI", "is_background", "unproject",
           "sample_jitter", "pixel_loop"]


def is_background(d, background_depth):
    """The foreground rule of docs/conventions.md for one depth value: background is not finite, <= 0,
    or at or beyond ``background_depth``."""
    return not math.isfinite(d) or d <= 0 or d >= background_depth


def unproject(cam, i, j, d):
    """Step 1 at the centre of texel (i, j) (which may lie off the image) with depth d."""
    x, y = j + 0.5, i + 0.5
    if cam.ortho:
        return ((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy, -d)
    return ((x - cam.cx) * d / cam.fx, -(y - cam.cy) * d / cam.fy, -d)


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(v):
    length = math.sqrt(_dot(v, v))
    if not math.isfinite(length) or length == 0:
        return None
    return (v[0] / length, v[1] / length, v[2] / length)


def _view(cam, P):
    if cam.ortho:
        return (0.0, 0.0, 1.0)
    return _unit((-P[0], -P[1], -P[2]))


def _pos(depth, cam, i, j, background_depth, sky_depth=None):
    """The point of texel (i, j): None outside the image, or at a background texel (unless sky_depth)."""
    H, W = depth.shape
    if not (0 <= i < H and 0 <= j < W):
        return None
    d = float(depth[i, j])
    if is_background(d, background_depth):
        if sky_depth is None:
            return None
        d = sky_depth
    return unproject(cam, i, j, d)


def _fetch_depth(depth, cam, i, j, params):
    """The depth a neighbour fetch of texel (i, j) sees, by the off-screen and sky rules (None: not usable).

    Inside the image: the texel's depth (background: sky_depth, or None).
    Outside: None, except with offscreen="edge_depth", where the texel keeps its
    own (off-screen) centre and takes the depth of the clamped edge texel.
    """
    H, W = depth.shape
    bgd, sky = params.background_depth, params.sky_depth
    if not (0 <= i < H and 0 <= j < W):
        if params.offscreen != "edge_depth":
            return None
        i, j = min(max(i, 0), H - 1), min(max(j, 0), W - 1)
    d = float(depth[i, j])
    if is_background(d, bgd):
        return sky  # None without sky_depth
    return d


def _fetch(depth, cam, i, j, params):
    """The point a fetch of texel (i, j) sees (its own centre, at :func:`_fetch_depth`), or None."""
    d = _fetch_depth(depth, cam, i, j, params)
    return None if d is None else unproject(cam, i, j, d)


def _diff(cam, i, j, d, di, dj, g):
    """Q - P for the texel (i + di, j + dj) at depth g and P at (i, j), depth d.

    Written from the unprojection X = (x - cx) d / fx (perspective) or (x - cx) / fx (orthographic),
    with the integer offset and the depth difference kept apart, so that two neighbours at the same
    depth on either side give exact mirror images where their lengths are equal:
    X_Q - X_P = dj g / fx + (x - cx)(g - d) / fx (orthographic: dj / fx), Y likewise with a minus,
    Z_Q - Z_P = -(g - d).
    """
    x, y = j + 0.5, i + 0.5
    dd = g - d
    if cam.ortho:
        return (dj / cam.fx, -(di / cam.fy), -dd)
    return (dj * g / cam.fx + (x - cam.cx) * dd / cam.fx, -(di * g / cam.fy + (y - cam.cy) * dd / cam.fy), -dd)


def _neg(v):
    return None if v is None else (-v[0], -v[1], -v[2])


def _min_diff(v1, v2):
    """SDK min_diff of V1 = P[+1] - P and V2 = P - P[-1] (None: not usable): the shorter, V1 only if
    strictly shorter (a tie goes to V2)."""
    if v1 is None:
        return v2
    if v2 is None:
        return v1
    return v1 if _dot(v1, v1) < _dot(v2, v2) else v2


#: right, left, up, down (row, column offsets)
_OFFSETS = ((0, 1), (0, -1), (-1, 0), (1, 0))


def _neighbour_diffs(depth, cam, i, j, d, params):
    """Q - P for P's right, left, up and down neighbours as the switches see them (None: not usable)."""
    out = []
    for di, dj in _OFFSETS:
        g = _fetch_depth(depth, cam, i + di, j + dj, params)
        out.append(None if g is None else _diff(cam, i, j, d, di, dj, g))
    return out


def reconstructed_normal(depth, cam, i, j, *, background_depth=math.inf, params=None):
    """Step 2 without given normals: the ``min_diff`` face normal of pixel (i, j), facing the camera."""
    if params is None:  # the default switches: neighbours outside the image or in the background unused
        params = HBAOParams(background_depth=background_depth)
    P = _pos(depth, cam, i, j, params.background_depth)
    V = _view(cam, P)
    right, left, up, down = _neighbour_diffs(depth, cam, i, j, -P[2], params)
    tu = _min_diff(right, _neg(left))
    tv = _min_diff(up, _neg(down))
    n = None
    if tu is not None and tv is not None:
        n = _unit(_cross(tu, tv))
    if n is None:
        t = tu if tu is not None else tv
        t = None if t is None else _unit(t)
        if t is not None:
            vt = _dot(V, t)
            n = _unit((V[0] - vt * t[0], V[1] - vt * t[1], V[2] - vt * t[2]))
    if n is None:
        n = V
    if _dot(n, V) < 0:
        n = (-n[0], -n[1], -n[2])
    return n


def used_normal(depth, cam, i, j, normals, *, background_depth=math.inf, params=None):
    """Step 2: the given normal cleaned by the rule of docs/conventions.md, or the reconstructed one."""
    if normals is None:
        return reconstructed_normal(depth, cam, i, j, background_depth=background_depth, params=params)
    g = tuple(float(v) for v in normals[i, j])
    length = math.sqrt(sum(v * v for v in g)) if all(math.isfinite(v) for v in g) else math.nan
    if not math.isfinite(length) or length < 1e-6:
        return reconstructed_normal(depth, cam, i, j, background_depth=background_depth, params=params)
    n = (g[0] / length, g[1] / length, g[2] / length)
    bgd = background_depth if params is None else params.background_depth
    P = _pos(depth, cam, i, j, bgd)
    if _dot(n, _view(cam, P)) < 0:
        n = (-n[0], -n[1], -n[2])
    return n


def _plane_diff(cam, i, j, d, di, dj, n):
    """Q - P for the point Q of the tangent plane (normal n through P) on the view ray of texel
    (i + di, j + dj), if the ray faces the plane (the SDK's ``tangent_eye_pos``); else None.

    Q - P is :func:`_diff` with Q's depth g = d + t unknown; it is linear in t:
    Q - P = _diff(g = d) + t r, r = the ray of texel (i + di, j + dj) per unit depth
    (_diff(g = d + 1) - _diff(g = d)). The plane n . (Q - P) = 0 gives t = -n . _diff(g = d) / (n . r);
    the ray faces the plane when n . r < 0.
    """
    q0 = _diff(cam, i, j, d, di, dj, d)  # Q at P's own depth
    x, y = j + dj + 0.5, i + di + 0.5
    r = (0.0, 0.0, -1.0) if cam.ortho else ((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy, -1.0)
    A = _dot(n, r)
    if not A < 0:
        return None
    t = -_dot(n, q0) / A
    return (q0[0] + t * r[0], q0[1] + t * r[1], q0[2] + t * r[2])


def direction_tangents(depth, cam, i, j, normals, n, params):
    """dPdu (per texel to the right) and dPdv (per texel up), the SDK's min_diff tangent basis.

    Reconstructed normals: min_diff of the neighbours as :func:`_fetch_depth` sees them;
    an axis with no usable neighbour takes the tangent-plane points of the normal
    used (:func:`_plane_diff`). Given normals: every neighbour is the tangent-plane
    point on its ray (the SDK's normal-and-depth path), or its fetched point where
    the ray does not face the plane. Either axis may be None (no tangent).
    """
    P = _pos(depth, cam, i, j, params.background_depth)
    d = -P[2]
    fetched = _neighbour_diffs(depth, cam, i, j, d, params)
    planar = [_plane_diff(cam, i, j, d, di, dj, n) for di, dj in _OFFSETS]
    if normals is not None:
        nb = [q if q is not None else f for q, f in zip(planar, fetched)]
        tu, tv = _min_diff(nb[0], _neg(nb[1])), _min_diff(nb[2], _neg(nb[3]))
    else:
        tu = _min_diff(fetched[0], _neg(fetched[1]))
        tv = _min_diff(fetched[2], _neg(fetched[3]))
        if tu is None:
            tu = _min_diff(planar[0], _neg(planar[1]))
        if tv is None:
            tv = _min_diff(planar[2], _neg(planar[3]))
    return tu, tv


def projected_radius(cam, R, d, *, max_radius_px=None):
    """Step 3: R_px = R fy / d (orthographic R fy), clamped to ``max_radius_px`` when given."""
    r = R * cam.fy if cam.ortho else R * cam.fy / d
    if max_radius_px is not None:
        r = min(r, max_radius_px)
    return r


def step_plan(params, R_px, jitter):
    """(samples per direction, step length in pixels) of step 3, by ``params.step_count``.

    ``"floor"``: n = min(steps, floor(R_px)), step = R_px / (n + 1); 0 samples when R_px < 1.
    ``"sdk"`` (the SDK's ComputeSteps): n = min(steps, R_px), step = R_px / (n + 1); with
    M = max_radius_px, if M / step < n: n = max(floor(M / step + jitter), 1), step = M / n;
    floor(n) samples; none when R_px <= 1. (R_px is not clamped to M in this mode.)
    """
    if params.step_count == "floor":
        if R_px < 1:
            return 0, 0.0
        n = min(params.steps, math.floor(R_px))
        return n, R_px / (n + 1)
    if R_px <= 1:
        return 0, 0.0
    n = min(float(params.steps), R_px)
    step = R_px / (n + 1)
    M = params.max_radius_px
    if M is not None and M / step < n:
        n = max(math.floor(M / step + jitter), 1)
        step = M / n
    return math.floor(n), step


def biased_horizon(tan_t_num, tan_t_den, bias_rad, mode):
    """(tan h0, sin h0) of the horizon started at the tangent tan t = num / den (den >= 0), by angle_bias_mode.

    ``"angle"``: h0 = min(t + bias, 90 deg), and h0 = 90 deg gives sin h0 = 1 exactly;
    ``"tangent"``: tan h0 = tan t + tan(bias), sin h0 = tan h0 / sqrt(1 + tan^2 h0).
    """
    if mode == "angle":
        h0 = math.atan2(tan_t_num, tan_t_den) + bias_rad
        if h0 >= math.pi / 2:
            return math.inf, 1.0
        return math.tan(h0), math.sin(h0)
    tan_t = tan_t_num / tan_t_den if tan_t_den > 0 else math.copysign(math.inf, tan_t_num)
    tan_h0 = tan_t + math.tan(bias_rad)
    if math.isinf(tan_h0):
        return tan_h0, math.copysign(1.0, tan_h0)
    return tan_h0, tan_h0 / math.hypot(1.0, tan_h0)


def sample_term(P, n, V, S, R, bias_rad, *, mode="angle"):
    """The seed's AO(S) = sin(phi) - sin(t + bias) for one sample, or None if it does not count.

    Also returns ``r = |S - P| / R``. The tangent T is the line where the tangent
    plane cuts the sample's slice, the plane through P spanned by the view
    vector V and D = S - P: T = (n.V) D - (n.D) V. ``mode`` is angle_bias_mode.
    """
    D = _sub(S, P)
    d2 = _dot(D, D)
    if d2 == 0:
        return None
    r = math.sqrt(d2) / R
    if not r < 1:
        return None
    sin_phi = D[2] / math.sqrt(d2)
    nV, nD = _dot(n, V), _dot(n, D)
    T = (nV * D[0] - nD * V[0], nV * D[1] - nD * V[1], nV * D[2] - nD * V[2])
    if _dot(T, T) == 0:
        return None
    return sin_phi - biased_horizon(T[2], math.hypot(T[0], T[1]), bias_rad, mode)[1], r


def _round(x):
    """Round half away from zero (HLSL/GLSL ``round`` as the SDK's snap_uv_offset uses it)."""
    return math.copysign(math.floor(abs(x) + 0.5), x)


def _sample_texel(depth, cam, params, row, col):
    """The point a sample at texel (row, col) reads (None: the sample is ignored), by the off-screen rule."""
    H, W = depth.shape
    if not (0 <= col < W and 0 <= row < H):  # step 7
        if params.offscreen == "skip":
            return None
        if params.offscreen == "clamp":
            row, col = min(max(row, 0), H - 1), min(max(col, 0), W - 1)
    return _fetch(depth, cam, row, col, params)


PHI = 0.6180339887498948482  # the R1 sequence's step (XeGTAO.hlsli)


def sample_jitter(params, s, k, m):
    """The jitter of sample m of direction k (``params.jitter``)."""
    if params.jitter == "pixel":
        return s
    shift = (k * PHI) % 1.0 if params.jitter == "direction" else ((k + m * params.directions) * PHI) % 1.0
    return (s + shift) % 1.0


def _nearest_in_footprint(depth, params, row, col, half):
    """The texel of least (d / R, flat index) in the square of half-width 2^L - 1 around (row, col)."""
    H, W = depth.shape
    L = max(0, min(6, math.floor(math.log2(1.0 + params.mip_footprint * half))))
    h = 2**L - 1
    sky = params.sky_depth
    best = None
    for r in range(max(0, row - h), min(H, row + h + 1)):
        for c in range(max(0, col - h), min(W, col + h + 1)):
            d = float(depth[r, c])
            if is_background(d, params.background_depth):
                d = math.inf if sky is None else sky
            key = (d / params.radius, r * W + c)
            if best is None or key < best:
                best = key
    return divmod(best[1], W)


def placed_texel(depth, params, i, j, m, nsteps, step, s, k, dx, dy):
    """(row, col) of sample m of direction k with snapping="sample", every sampling option (spacing, jitter, depth MIP)."""
    sk = sample_jitter(params, s, k, m)
    p, n1 = params.spacing_power, nsteps + 1
    dist = (m + 1 + sk) * step if p == 1.0 else n1 * ((m + 1 + sk) / n1) ** p * step
    row, col = math.floor(i + 0.5 + dist * dy), math.floor(j + 0.5 + dist * dx)
    H, W = depth.shape
    if params.depth_mip == "nearest" and 0 <= row < H and 0 <= col < W:
        half = 0.5 * step if p == 1.0 else 0.5 * step * n1 * (((m + 1 + sk) / n1) ** p - ((m + sk) / n1) ** p)
        row, col = _nearest_in_footprint(depth, params, row, col, half)
    return row, col


def hbao_pixel(depth, cam, params, i, j, *, normals=None, noise=None):
    """Accessibility A of pixel (i, j), steps 1-8 of docs/algorithm.md: the horizon estimator
    (``estimator="horizon"``; :func:`hbao_ref.reference.ndotv.ndotv_pixel` is the N.V estimator's,
    and :func:`hbao_ref.reference.accessibility` picks by ``params.estimator``)."""
    if params.estimator != "horizon":
        raise ValueError(f"hbao_pixel is the horizon estimator; estimator={params.estimator!r} is "
                         "hbao_ref.reference.ndotv's (or call hbao_ref.reference.accessibility)")
    bgd = params.background_depth
    d = float(depth[i, j])
    if is_background(d, bgd):
        return 1.0
    P = unproject(cam, i, j, d)  # step 1
    n = used_normal(depth, cam, i, j, normals, background_depth=bgd, params=params)  # step 2
    V = _view(cam, P)
    max_r = params.max_radius_px if params.step_count == "floor" else None  # "sdk" cuts the steps instead
    R_px = projected_radius(cam, params.radius, d, max_radius_px=max_r)  # step 3
    if noise is None:
        u, s = 0.0, 0.0
    else:
        u, s = float(noise[i % noise.shape[0], j % noise.shape[1], 0]), float(noise[i % noise.shape[0], j % noise.shape[1], 1])
    nsteps, step = step_plan(params, R_px, s)
    if nsteps == 0:
        return 1.0
    bias = math.radians(params.angle_bias_deg)
    N = params.directions
    if params.tangent == "direction":
        tu, tv = direction_tangents(depth, cam, i, j, normals, n, params)
    total = 0.0
    for k in range(N):  # step 4
        theta = 2 * math.pi * (k + u) / N
        dx, dy = math.cos(theta), -math.sin(theta)
        if params.snapping == "step":
            jx, jy = _round(s * step * dx), _round(s * step * dy)  # the jitter offset, in whole texels
            sx, sy = _round(step * dx), _round(step * dy)  # the step vector, in whole texels
        if params.tangent == "direction":
            wao = _direction_sdk(depth, cam, params, i, j, P, tu, tv, nsteps, step, s, dx, dy,
                                 (jx, jy, sx, sy) if params.snapping == "step" else None, bias, k)
            total += wao
            continue
        a_max, wao = 0.0, 0.0
        for m in range(nsteps):  # step 6
            if params.snapping == "step":
                col, row = j + int(jx + (m + 1) * sx), i + int(jy + (m + 1) * sy)
            else:
                row, col = placed_texel(depth, params, i, j, m, nsteps, step, s, k, dx, dy)
            S = _sample_texel(depth, cam, params, row, col)
            if S is None:
                continue
            term = sample_term(P, n, V, S, params.radius, bias, mode=params.angle_bias_mode)
            if term is None:
                continue
            a, r = term
            if a > a_max:
                W_r = 1 - r * r if params.falloff == "quadratic" else 1.0
                wao += W_r * (a - a_max)
                a_max = a
        total += wao
    return min(max(1 - params.contrast * (total / N), 0.0), 1.0)  # step 8


def _direction_sdk(depth, cam, params, i, j, P, tu, tv, nsteps, step, s, dx, dy, snapped, bias, k=0):
    """WAO of one direction under tangent="direction": the SDK's normal-mode loop, literally."""
    if snapped is None:
        ux, uy = step * dx, step * dy  # the step vector in pixels (x right, y down)
    else:
        ux, uy = snapped[2], snapped[3]
    # T = dx dPdu + dy dPdv with v up: the up component of the step is -uy.
    T = [0.0, 0.0, 0.0]
    for comp, t in ((ux, tu), (-uy, tv)):
        if t is not None:
            T = [T[0] + comp * t[0], T[1] + comp * t[1], T[2] + comp * t[2]]
    Txy = math.hypot(T[0], T[1])
    if Txy == 0 and T[2] == 0:
        return 0.0  # no tangent: tan t = 0/0, no sample rises (the SDK's NaN comparisons)
    tan_h, sin_h = biased_horizon(T[2], Txy, bias, params.angle_bias_mode)
    wao = 0.0
    for m in range(nsteps):
        if snapped is None:
            row, col = placed_texel(depth, params, i, j, m, nsteps, step, s, k, dx, dy)
        else:
            col, row = j + int(snapped[0] + (m + 1) * snapped[2]), i + int(snapped[1] + (m + 1) * snapped[3])
        S = _sample_texel(depth, cam, params, row, col)
        if S is None:
            continue
        D = _sub(S, P)
        d2 = _dot(D, D)
        if d2 == 0 or not d2 < params.radius ** 2:
            continue
        Dxy = math.hypot(D[0], D[1])
        tan_S = D[2] / Dxy if Dxy > 0 else math.copysign(math.inf, D[2])
        if tan_S > tan_h:
            sin_S = math.copysign(1.0, D[2]) if math.isinf(tan_S) else tan_S / math.hypot(1.0, tan_S)
            r = math.sqrt(d2) / params.radius
            W_r = 1 - r * r if params.falloff == "quadratic" else 1.0
            wao += W_r * (sin_S - sin_h)
            tan_h, sin_h = tan_S, sin_S
    return wao


def pixel_loop(pixel, depth, cam, params, *, normals=None, noise=None):
    """``pixel(depth, cam, params, i, j, normals=..., noise=...)`` at every pixel: an ``(H, W)`` float64 image."""
    depth = np.asarray(depth, dtype=np.float64)
    out = np.empty(depth.shape)
    for i in range(depth.shape[0]):
        for j in range(depth.shape[1]):
            out[i, j] = pixel(depth, cam, params, i, j, normals=normals, noise=noise)
    return out


def hbao_loop(depth, cam, params, *, normals=None, noise=None):
    """:func:`hbao_pixel` at every pixel: the accessibility image, ``(H, W)`` float64."""
    return pixel_loop(hbao_pixel, depth, cam, params, normals=normals, noise=noise)
