"""Steps 1-2 evaluated at a list of pixels: positions, view vectors and the normals used.

The estimator works on tiles of flat pixel indices (only the pixels it marches:
never the background, never a pixel whose radius is under a pixel), so it
needs the set-up of those pixels only, and no full-image ``(H, W, 3)`` array:
that is what keeps the memory of a 4K image bounded. These functions compute
the set-up at flat indices ``idx``; :func:`hbao_ref.reconstruct_normals` runs
them over a whole image. ``tests/test_estimator.py`` holds them equal to the
slow loop of :mod:`hbao_ref.reference.estimator`.

Vectors are handled as three 1-D coordinate arrays (a "column" triple): on a
``(K, 3)`` array every reduction over the last axis of length 3 is several
times slower than the same arithmetic on columns (measured: docs/performance.md).

Robustness: for positions near float64's range (``|coordinate| > 1e150`` or
subnormal stencils), an exact power-of-two scaling
(:func:`_exponent`) is applied first; it changes no result for ordinary values, bit for bit.

Conventions: ``docs/conventions.md``; algorithm: ``docs/algorithm.md`` steps 1-2.
"""

from __future__ import annotations

import numpy as np

from ._errstate import own_errstate
from .camera import Camera

__all__ = ["positions_at", "view_at", "reconstructed_normals_at", "normals_at", "direction_tangents_at"]

#: Given normals shorter than this are degenerate and replaced by reconstructed ones.
MIN_NORMAL_LENGTH = 1e-6


def _exponent(m: np.ndarray) -> np.ndarray:
    """Integer ``e`` with ``m * 2**-e`` in ``[0.5, 1)``; 0 where ``m`` is 0, NaN or infinite.

    Robustness helper (docs/stability.md): vectors are divided by ``2**e`` (their largest component's
    binade) before squaring, which is exact, so lengths neither overflow (components up to
    DBL_MAX) nor underflow (subnormal components), and for ordinary values every result is the
    same, bit for bit, as without the scaling.
    """
    m = np.where(np.isfinite(m) & (m > 0), m, 1.0)
    return np.frexp(m)[1]


# Coordinates whose squares and cross products stay far inside float64 without scaling.
_SAFE_HI = 1e150
_SAFE_LO = 1e-140


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _where(mask, a, b):
    return tuple(np.where(mask, u, v) for u, v in zip(a, b))


def _normalise(v):
    """Unit vector and a mask of where it exists (finite, non-zero); 0 elsewhere."""
    length = np.sqrt(_dot(v, v))
    ok = np.isfinite(length) & (length > 0)
    safe = np.where(ok, length, 1.0)
    return tuple(np.where(ok, c / safe, 0.0) for c in v), ok


def _absmax(*vs):
    """Largest |coordinate| of several column triples, NaN ignored (fmax)."""
    m = None
    for v in vs:
        for c in v:
            a = np.abs(c)
            m = a if m is None else np.fmax(m, a)
    return m


def _needs_scaling(m) -> bool:
    fin = m[np.isfinite(m) & (m > 0)]
    return bool(fin.size) and bool(fin.max() > _SAFE_HI or fin.min() < _SAFE_LO)


def _scale(vs, m):
    """Divide every triple by 2**e, e from m (per pixel; exact)."""
    e = _exponent(m)
    return [tuple(np.ldexp(c, -e) for c in v) for v in vs]


@own_errstate
def positions_at(depth: np.ndarray, background: np.ndarray, camera: Camera, rows, cols, *, edge_depth=False,
                 sky_depth=None):
    """Eye-space positions ``(X, Y, Z)`` (three ``(K,)`` float64 arrays) of pixels ``(rows, cols)``.

    NaN where the pixel is background or outside the image. ``depth`` and
    ``background`` are the flat ``(H*W,)`` float64 depth and mask. The fetch
    rules of ``HBAOParams`` (docs/algorithm.md, step 7): ``edge_depth`` gives a
    texel outside the image its own centre and the depth of the clamped edge
    texel; ``sky_depth`` gives background texels that depth.
    """
    W, H = camera.width, camera.height
    rows = np.asarray(rows)
    cols = np.asarray(cols)
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    if not edge_depth and sky_depth is None:
        j = np.where(inside, rows * W + cols, 0)
        ok = inside & ~background[j]
        d = np.where(ok, depth[j], np.nan)
    else:
        if edge_depth:
            j = np.clip(rows, 0, H - 1) * W + np.clip(cols, 0, W - 1)
            ok = np.ones(j.shape, dtype=bool)
        else:
            j = np.where(inside, rows * W + cols, 0)
            ok = inside
        bg = background[j]
        if sky_depth is None:
            ok = ok & ~bg
            d = np.where(ok, depth[j], np.nan)
        else:
            d = np.where(ok, np.where(bg, sky_depth, depth[j]), np.nan)
            ok = ok & np.isfinite(d)
    ax, bx, ay, by = camera.unproject_coefficients()
    # Saturating (docs/stability.md, "Huge depth"): a finite depth near DBL_MAX gives +/-DBL_MAX, not inf.
    with np.errstate(over="ignore", invalid="ignore"):
        X = (cols + 0.5 - camera.cx) * (ax * d + bx)
        Y = -(rows + 0.5 - camera.cy) * (ay * d + by)
    Z = -d
    if not (np.isfinite(X[ok]).all() and np.isfinite(Y[ok]).all()):
        big = np.finfo(np.float64).max
        X = np.where(ok, np.nan_to_num(X, nan=0.0, posinf=big, neginf=-big), np.nan)
        Y = np.where(ok, np.nan_to_num(Y, nan=0.0, posinf=big, neginf=-big), np.nan)
    return (X, Y, Z)


@own_errstate
def view_at(P, camera: Camera):
    """Unit view vectors (toward the camera) of positions ``P`` (a column triple), as geometry.view_vectors."""
    X = P[0]
    if camera.ortho:
        return (np.zeros_like(X), np.zeros_like(X), np.ones_like(X))
    Q = P
    m = _absmax(P)
    if _needs_scaling(m):
        (Q,) = _scale([P], m)
    length = np.sqrt(_dot(Q, Q))
    ok = np.isfinite(length) & (length > 0)
    safe = np.where(ok, length, 1.0)
    return (np.where(ok, -Q[0] / safe, 0.0), np.where(ok, -Q[1] / safe, 0.0), np.where(ok, -Q[2] / safe, 1.0))


def _min_diff(Q, Qa, Qb):
    """SDK min_diff: V1 = Qa - Q, V2 = Q - Qb, the shorter (V1 only if strictly shorter); NaN sides unused."""
    fwd = _sub(Qa, Q)
    bwd = _sub(Q, Qb)
    l_f = _dot(fwd, fwd)
    l_b = _dot(bwd, bwd)
    ok_f = np.isfinite(l_f)
    ok_b = np.isfinite(l_b)
    use_f = ok_f & (~ok_b | (l_f < np.where(ok_b, l_b, np.inf)))
    ok = ok_f | ok_b
    out = _where(use_f, fwd, bwd)
    return tuple(np.where(ok, c, 0.0) for c in out), ok


#: The four neighbours of the tangent basis, (row, col) offsets: right, left, up, down.
_NEIGHBOURS = ((0, 1), (0, -1), (-1, 0), (1, 0))


@own_errstate
def reconstructed_normals_at(depth, background, camera: Camera, idx, *, P=None, V=None, edge_depth=False,
                             sky_depth=None):
    """Face normals (SDK ``min_diff``) of flat pixels ``idx`` — geometry.reconstruct_normals at those pixels.

    Returns a column triple; NaN at background pixels. ``edge_depth`` and
    ``sky_depth``: the neighbour fetch rules of :func:`positions_at`.
    """
    rows, cols = np.divmod(np.asarray(idx), camera.width)
    if P is None:
        P = positions_at(depth, background, camera, rows, cols)
    if V is None:
        V = view_at(P, camera)
    stencil = [P] + [positions_at(depth, background, camera, rows + dr, cols + dc, edge_depth=edge_depth,
                                  sky_depth=sky_depth) for dr, dc in _NEIGHBOURS]  # P, right, left, up, down
    m = _absmax(*stencil)
    if _needs_scaling(m):
        stencil = _scale(stencil, m)
    Q, right, left, up, down = stencil
    tu, ok_u = _min_diff(Q, right, left)
    tv, ok_v = _min_diff(Q, up, down)
    n, ok_n = _normalise(_cross(tu, tv))
    both = ok_u & ok_v & ok_n
    if not both.all():
        # One axis only (or collinear tangents): the normal nearest V perpendicular to the tangent.
        t, ok_t = _normalise(_where(ok_u, tu, tv))
        vt = _dot(V, t)
        mv, ok_m = _normalise(tuple(v - vt * c for v, c in zip(V, t)))
        n = _where(both, n, _where(ok_t & ok_m, mv, V))
    return _face_camera(n, V, P)


def _face_camera(n, V, P):
    flip = _dot(n, V) < 0
    sign = np.where(flip, -1.0, 1.0)
    bg = ~np.isfinite(P[2])
    return tuple(np.where(bg, np.nan, c * sign) for c in n)


@own_errstate
def normals_at(depth, background, camera: Camera, idx, *, normals=None, P=None, V=None, edge_depth=False,
               sky_depth=None):
    """The normals the estimator uses at flat pixels ``idx`` (geometry.reconstruct_normals over those pixels).

    ``normals`` is the caller's ``(H, W, 3)`` array (validated by the caller)
    or None. Returns a column triple; NaN at background pixels. ``edge_depth``,
    ``sky_depth``: the neighbour fetch rules of :func:`positions_at`.
    """
    idx = np.asarray(idx)
    if P is None:
        rows, cols = np.divmod(idx, camera.width)
        P = positions_at(depth, background, camera, rows, cols)
    if V is None:
        V = view_at(P, camera)
    rules = dict(edge_depth=edge_depth, sky_depth=sky_depth)
    if normals is None:
        return reconstructed_normals_at(depth, background, camera, idx, P=P, V=V, **rules)
    flat = np.asarray(normals).reshape(-1, 3)
    a = tuple(flat[idx, k].astype(np.float64) for k in range(3))
    finite = np.isfinite(a[0]) & np.isfinite(a[1]) & np.isfinite(a[2])
    a = tuple(np.where(finite, c, 0.0) for c in a)
    m = _absmax(a)
    q = a
    e = np.zeros(idx.shape, dtype=np.int64)
    if _needs_scaling(m):
        e = _exponent(m)
        q = tuple(np.ldexp(c, -e) for c in a)
    qlen = np.sqrt(_dot(q, q))
    # |n| = 2**e |q| >= MIN_NORMAL_LENGTH, tested without overflow
    good = finite & (m > 0) & (np.ldexp(qlen, np.minimum(e, 0)) >= MIN_NORMAL_LENGTH)
    safe = np.where(good, qlen, 1.0)
    n = tuple(c / safe for c in q)
    if not good.all():
        bad = ~good
        sub = reconstructed_normals_at(depth, background, camera, idx[bad], P=tuple(c[bad] for c in P),
                                       V=tuple(c[bad] for c in V), **rules)
        n = tuple(np.where(bad, 0.0, c) for c in n)
        for c, s in zip(n, sub):
            c[bad] = s
    return _face_camera(n, V, P)


def _plane_points(camera: Camera, rows, cols, n, P):
    """Points of the tangent planes (normals ``n`` through ``P``) on the view rays of texels ``(rows, cols)``.

    The SDK's ``tangent_eye_pos``: the ray's point scaled onto the plane where
    the plane faces the ray (``N . ray < 0``); NaN elsewhere.
    """
    ax, bx, ay, by = camera.unproject_coefficients()
    kx = cols + 0.5 - camera.cx
    ky = -(rows + 0.5 - camera.cy)
    base = (kx * bx, ky * by, np.zeros(np.shape(kx)))  # the ray at depth 0
    ray = (kx * ax, ky * ay, -np.ones(np.shape(kx)))  # per unit depth
    A = _dot(n, ray)
    ok = A < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(ok, (_dot(n, P) - _dot(n, base)) / np.where(ok, A, -1.0), np.nan)
    return tuple(b + d * r for b, r in zip(base, ray))


def direction_tangents_at(depth, background, camera: Camera, idx, n, P, *, given: bool, edge_depth=False,
                          sky_depth=None):
    """The SDK's screen-aligned tangent basis ``dPdu`` (per texel right), ``dPdv`` (per texel up) at pixels ``idx``.

    ``tangent="direction"`` (docs/algorithm.md, step 5): ``T = dx dPdu + dy dPdv``.
    Depth only (``given`` false): ``min_diff`` of the neighbours as
    :func:`positions_at` fetches them; an axis with no usable neighbour takes
    the tangent-plane points (:func:`_plane_points`) of the normal ``n`` used.
    With given normals: every neighbour is its tangent-plane point where the ray
    faces the plane, else its fetched point (the SDK's normal-and-depth path).
    An axis with neither is 0. Returns two column triples (float64).
    """
    rows, cols = np.divmod(np.asarray(idx), camera.width)
    planar = [_plane_points(camera, rows + dr, cols + dc, n, P) for dr, dc in _NEIGHBOURS]
    if given and all(np.isfinite(q[2]).all() for q in planar):
        # Every ray faces its plane (the usual case): the fetched points would not be used.
        nb = planar
        tu, _ = _min_diff(P, nb[0], nb[1])
        tv, _ = _min_diff(P, nb[2], nb[3])
        return tu, tv
    fetched = [positions_at(depth, background, camera, rows + dr, cols + dc, edge_depth=edge_depth,
                            sky_depth=sky_depth) for dr, dc in _NEIGHBOURS]
    if given:
        nb = [_where(np.isfinite(q[2]), q, f) for q, f in zip(planar, fetched)]
        tu, _ = _min_diff(P, nb[0], nb[1])
        tv, _ = _min_diff(P, nb[2], nb[3])
        return tu, tv
    tu, ok_u = _min_diff(P, fetched[0], fetched[1])
    tv, ok_v = _min_diff(P, fetched[2], fetched[3])
    pu, _ = _min_diff(P, planar[0], planar[1])
    pv, _ = _min_diff(P, planar[2], planar[3])
    return _where(ok_u, tu, pu), _where(ok_v, tv, pv)
