"""A slow, obviously correct per-pixel transcription of docs/algorithm.md, steps 1-8.

Written from the algorithm text, not from src/: plain Python floats and the
math module, one pixel, one direction, one sample at a time. The vectorised
estimator must agree with it to 1e-10 in float64.
"""

from __future__ import annotations

import math

import numpy as np


def _is_background(d, background_depth):
    return not math.isfinite(d) or d <= 0 or d >= background_depth


def _unproject(cam, i, j, d):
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


def _pos(depth, cam, i, j, background_depth):
    H, W = depth.shape
    if not (0 <= i < H and 0 <= j < W):
        return None
    d = float(depth[i, j])
    if _is_background(d, background_depth):
        return None
    return _unproject(cam, i, j, d)


def _min_diff(P, Pa, Pb):
    """SDK min_diff: V1 = Pa - P, V2 = P - Pb; the shorter, V1 only if strictly shorter."""
    v1 = None if Pa is None else _sub(Pa, P)
    v2 = None if Pb is None else _sub(P, Pb)
    if v1 is None:
        return v2
    if v2 is None:
        return v1
    return v1 if _dot(v1, v1) < _dot(v2, v2) else v2


def reconstructed_normal(depth, cam, i, j, background_depth=math.inf):
    P = _pos(depth, cam, i, j, background_depth)
    V = _view(cam, P)
    tu = _min_diff(P, _pos(depth, cam, i, j + 1, background_depth), _pos(depth, cam, i, j - 1, background_depth))
    tv = _min_diff(P, _pos(depth, cam, i - 1, j, background_depth), _pos(depth, cam, i + 1, j, background_depth))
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


def used_normal(depth, cam, i, j, normals, background_depth=math.inf):
    if normals is None:
        return reconstructed_normal(depth, cam, i, j, background_depth)
    g = tuple(float(v) for v in normals[i, j])
    length = math.sqrt(sum(v * v for v in g)) if all(math.isfinite(v) for v in g) else math.nan
    if not math.isfinite(length) or length < 1e-6:
        return reconstructed_normal(depth, cam, i, j, background_depth)
    n = (g[0] / length, g[1] / length, g[2] / length)
    P = _pos(depth, cam, i, j, background_depth)
    if _dot(n, _view(cam, P)) < 0:
        n = (-n[0], -n[1], -n[2])
    return n


def projected_radius(cam, R, d, max_radius_px=None):
    r = R * cam.fy if cam.ortho else R * cam.fy / d
    if max_radius_px is not None:
        r = min(r, max_radius_px)
    return r


def sample_term(P, n, V, S, R, bias_rad):
    """The seed's AO(S) = sin(phi) - sin(t + bias) for one sample, or None if it does not count.

    Also returns r = |S - P| / R. The tangent T is the line where the tangent
    plane cuts the sample's slice, the plane through P spanned by the view
    vector V and D = S - P: T = (n.V) D - (n.D) V.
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
    t = math.atan2(T[2], math.hypot(T[0], T[1]))
    tb = min(t + bias_rad, math.pi / 2)
    return sin_phi - math.sin(tb), r


def hbao_pixel(depth, cam, params, i, j, normals=None, noise=None):
    """Accessibility A of pixel (i, j), steps 1-8 of docs/algorithm.md."""
    H, W = depth.shape
    bgd = params.background_depth
    d = float(depth[i, j])
    if _is_background(d, bgd):
        return 1.0
    P = _unproject(cam, i, j, d)  # step 1
    n = used_normal(depth, cam, i, j, normals, bgd)  # step 2
    V = _view(cam, P)
    R_px = projected_radius(cam, params.radius, d, params.max_radius_px)  # step 3
    if R_px < 1:
        return 1.0
    nsteps = min(params.steps, math.floor(R_px))
    step = R_px / (nsteps + 1)
    if noise is None:
        u, s = 0.0, 0.0
    else:
        u, s = float(noise[i % noise.shape[0], j % noise.shape[1], 0]), float(noise[i % noise.shape[0], j % noise.shape[1], 1])
    bias = math.radians(params.angle_bias_deg)
    N = params.directions
    total = 0.0
    for k in range(N):  # step 4
        theta = 2 * math.pi * (k + u) / N
        dx, dy = math.cos(theta), -math.sin(theta)
        a_max, wao = 0.0, 0.0
        for m in range(nsteps):  # step 6
            dist = (m + 1 + s) * step
            x, y = j + 0.5 + dist * dx, i + 0.5 + dist * dy
            col, row = math.floor(x), math.floor(y)
            if not (0 <= col < W and 0 <= row < H):  # step 7
                if params.offscreen == "skip":
                    continue
                col, row = min(max(col, 0), W - 1), min(max(row, 0), H - 1)
            S = _pos(depth, cam, row, col, bgd)
            if S is None:
                continue
            term = sample_term(P, n, V, S, params.radius, bias)
            if term is None:
                continue
            a, r = term
            if a > a_max:
                W_r = 1 - r * r if params.falloff == "quadratic" else 1.0
                wao += W_r * (a - a_max)
                a_max = a
        total += wao
    return min(max(1 - total / N, 0.0), 1.0)  # step 8


def hbao_loop(depth, cam, params, normals=None, noise=None):
    depth = np.asarray(depth, dtype=np.float64)
    out = np.empty(depth.shape)
    for i in range(depth.shape[0]):
        for j in range(depth.shape[1]):
            out[i, j] = hbao_pixel(depth, cam, params, i, j, normals, noise)
    return out
