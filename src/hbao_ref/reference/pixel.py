"""One pixel's position and normal (steps 1-2 of docs/algorithm.md), in plain Python: the slow twin's ground.

What :mod:`hbao_ref.reference.estimator` and :mod:`hbao_ref.reference.ndotv` both read for a pixel:
its eye-space position (step 1: the pixel centre unprojected with its own depth), the neighbour
fetches by the off-screen and sky rules, and the normal used (step 2: the given one cleaned by the rule
of docs/conventions.md, or the SDK's ``min_diff`` face normal). Written from the text, not from the
fast path; conventions (frames, pixel centres): docs/conventions.md.
"""

from __future__ import annotations

import math

from ..params import HBAOParams

__all__ = ["is_background", "unproject", "sub", "dot", "cross", "unit", "view", "pos", "fetch_depth", "fetch", "diff",
           "neg", "min_diff", "neighbour_diffs", "OFFSETS", "reconstructed_normal", "used_normal", "PHI"]

PHI = 0.6180339887498948482  # the R1 sequence's step (XeGTAO.hlsli)


def is_background(d, background_depth):
    return not math.isfinite(d) or d <= 0 or d >= background_depth


def unproject(cam, i, j, d):
    x, y = j + 0.5, i + 0.5
    if cam.ortho:
        return ((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy, -d)
    return ((x - cam.cx) * d / cam.fx, -(y - cam.cy) * d / cam.fy, -d)


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def unit(v):
    length = math.sqrt(dot(v, v))
    if not math.isfinite(length) or length == 0:
        return None
    return (v[0] / length, v[1] / length, v[2] / length)


def view(cam, P):
    if cam.ortho:
        return (0.0, 0.0, 1.0)
    return unit((-P[0], -P[1], -P[2]))


def pos(depth, cam, i, j, background_depth, *, sky_depth=None):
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


def fetch_depth(depth, cam, i, j, params):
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


def fetch(depth, cam, i, j, params):
    """The point a fetch of texel (i, j) sees (its own centre, at :func:`fetch_depth`), or None."""
    d = fetch_depth(depth, cam, i, j, params)
    return None if d is None else unproject(cam, i, j, d)


def diff(cam, i, j, d, di, dj, g):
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


def neg(v):
    return None if v is None else (-v[0], -v[1], -v[2])


def min_diff(v1, v2):
    """SDK min_diff of V1 = P[+1] - P and V2 = P - P[-1] (None: not usable): the shorter, V1 only if
    strictly shorter (a tie goes to V2)."""
    if v1 is None:
        return v2
    if v2 is None:
        return v1
    return v1 if dot(v1, v1) < dot(v2, v2) else v2


#: right, left, up, down (row, column offsets)
OFFSETS = ((0, 1), (0, -1), (-1, 0), (1, 0))


def neighbour_diffs(depth, cam, i, j, d, params):
    """Q - P for P's right, left, up and down neighbours as the switches see them (None: not usable)."""
    out = []
    for di, dj in OFFSETS:
        g = fetch_depth(depth, cam, i + di, j + dj, params)
        out.append(None if g is None else diff(cam, i, j, d, di, dj, g))
    return out


def reconstructed_normal(depth, cam, i, j, *, background_depth=math.inf, params=None):
    """Step 2 without given normals: the ``min_diff`` face normal of pixel (i, j), facing the camera."""
    if params is None:  # the default switches: neighbours outside the image or in the background unused
        params = HBAOParams(background_depth=background_depth)
    P = pos(depth, cam, i, j, params.background_depth)
    V = view(cam, P)
    right, left, up, down = neighbour_diffs(depth, cam, i, j, -P[2], params)
    tu = min_diff(right, neg(left))
    tv = min_diff(up, neg(down))
    n = None
    if tu is not None and tv is not None:
        n = unit(cross(tu, tv))
    if n is None:
        t = tu if tu is not None else tv
        t = None if t is None else unit(t)
        if t is not None:
            vt = dot(V, t)
            n = unit((V[0] - vt * t[0], V[1] - vt * t[1], V[2] - vt * t[2]))
    if n is None:
        n = V
    if dot(n, V) < 0:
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
    P = pos(depth, cam, i, j, bgd)
    if dot(n, view(cam, P)) < 0:
        n = (-n[0], -n[1], -n[2])
    return n
