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


def _fetch_depth(depth: np.ndarray, background: np.ndarray, camera: Camera, rows, cols, *, edge_depth=False,
                 sky_depth=None):
    """The depth a fetch of texels ``(rows, cols)`` sees, by the rules of :func:`positions_at`; NaN: not usable."""
    W, H = camera.width, camera.height
    rows = np.asarray(rows)
    cols = np.asarray(cols)
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    if not edge_depth and sky_depth is None:
        j = np.where(inside, rows * W + cols, 0)
        ok = inside & ~background[j]
        return np.where(ok, depth[j], np.nan)
    if edge_depth:
        j = np.clip(rows, 0, H - 1) * W + np.clip(cols, 0, W - 1)
        ok = np.ones(j.shape, dtype=bool)
    else:
        j = np.where(inside, rows * W + cols, 0)
        ok = inside
    bg = background[j]
    if sky_depth is None:
        return np.where(ok & ~bg, depth[j], np.nan)
    d = np.where(ok, np.where(bg, sky_depth, depth[j]), np.nan)
    return np.where(np.isfinite(d), d, np.nan)


_BIG = np.finfo(np.float64).max


def _saturate(v, ok):
    """Non-finite coordinates of usable entries: +/-inf to +/-DBL_MAX, NaN (``0 * inf``) to 0 (docs/stability.md)."""
    return tuple(np.where(ok, np.nan_to_num(c, nan=0.0, posinf=_BIG, neginf=-_BIG), np.nan) for c in v)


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
    rows = np.asarray(rows)
    cols = np.asarray(cols)
    d = _fetch_depth(depth, background, camera, rows, cols, edge_depth=edge_depth, sky_depth=sky_depth)
    ok = np.isfinite(d)
    ax, bx, ay, by = camera.unproject_coefficients()
    # Saturating (docs/stability.md, "Huge depth"): a finite depth near DBL_MAX gives +/-DBL_MAX, not inf.
    with np.errstate(over="ignore", invalid="ignore"):
        X = (cols + 0.5 - camera.cx) * (ax * d + bx)
        Y = -(rows + 0.5 - camera.cy) * (ay * d + by)
    Z = -d
    if not (np.isfinite(X[ok]).all() and np.isfinite(Y[ok]).all()):
        X = np.where(ok, np.nan_to_num(X, nan=0.0, posinf=_BIG, neginf=-_BIG), np.nan)
        Y = np.where(ok, np.nan_to_num(Y, nan=0.0, posinf=_BIG, neginf=-_BIG), np.nan)
    return (X, Y, Z)


def _offset_diff(camera: Camera, rows, cols, dP, dr: int, dc: int, g):
    """``Q - P`` for the texel ``(rows + dr, cols + dc)`` at depth ``g`` and ``P`` at ``(rows, cols)``, depth ``dP``.

    Formed from the integer texel offset and the depth difference (as the march forms ``S - P``),
    never by subtracting two unprojected positions: with ``X = kx (ax d + bx)``, ``kx = x - cx``,

        X_Q - X_P = dc (ax g + bx) + kx ax (g - dP),   Y likewise (negated),   Z_Q - Z_P = -(g - dP).

    So the two one-sided differences of a pixel whose neighbours have the same depth are exact
    mirror images wherever their lengths are equal in exact arithmetic (an orthographic view, or the
    principal point's column and row): their lengths then tie exactly, and the ``min_diff`` rule,
    not the last ulp, decides. NaN where ``g`` is NaN (the neighbour is not usable).
    """
    ax, bx, ay, by = camera.unproject_coefficients()
    kx = cols + 0.5 - camera.cx
    ky = rows + 0.5 - camera.cy
    with np.errstate(over="ignore", invalid="ignore"):
        dd = g - dP
        v = (dc * (ax * g + bx) + kx * (ax * dd), -(dr * (ay * g + by) + ky * (ay * dd)), -dd)
    ok = np.isfinite(dd)
    if not all(np.isfinite(c[ok]).all() for c in v[:2]):
        v = _saturate(v, ok)
    return v


def _plane_offset_diff(camera: Camera, rows, cols, dP, dr: int, dc: int, n):
    """``Q - P`` for the point ``Q`` of the tangent plane (normal ``n`` through ``P``) on the ray of texel
    ``(rows + dr, cols + dc)``, where the plane faces that ray (``n . ray < 0``); NaN elsewhere.

    With the ray of ``P``'s texel ``ray_P = (kx ax, -ky ay, -1)``, the offset of the rays per unit
    depth ``o_r = (dc ax, -dr ay, 0)`` and at depth 0 ``o_b = (dc bx, -dr by, 0)``:
    ``Q - P = o_b + t ray_P + (dP + t) o_r`` with ``t = depth(Q) - dP``, and ``n . (Q - P) = 0`` gives
    ``t = -(n . o_b + dP n . o_r) / (n . (ray_P + o_r))``, free of cancellation (the SDK's ``tangent_eye_pos``).
    """
    ax, bx, ay, by = camera.unproject_coefficients()
    kx = cols + 0.5 - camera.cx
    ky = rows + 0.5 - camera.cy
    ray = (kx * ax, -ky * ay, -np.ones(np.shape(kx)))
    o_r = (dc * ax, -dr * ay, 0.0)
    o_b = (dc * bx, -dr * by, 0.0)
    A = n[0] * (ray[0] + o_r[0]) + n[1] * (ray[1] + o_r[1]) + n[2] * ray[2]
    ok = A < 0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        t = np.where(ok, -(n[0] * o_b[0] + n[1] * o_b[1] + dP * (n[0] * o_r[0] + n[1] * o_r[1]))
                     / np.where(ok, A, -1.0), np.nan)
        dt = dP + t
        v = (o_b[0] + t * ray[0] + dt * o_r[0], o_b[1] + t * ray[1] + dt * o_r[1], t * ray[2])
    ok = ok & np.isfinite(t)
    if not all(np.isfinite(c[ok]).all() for c in v):
        v = _saturate(v, ok)
    return v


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


def _min_diff(fwd, bwd, *, scale=True):
    """SDK min_diff of the one-sided differences ``V1 = fwd``, ``V2 = bwd``: the shorter, ``V1`` only if
    strictly shorter (ties go to the second); NaN sides unused.

    With ``scale``, both are first divided by the same power of two where their squares could
    overflow or underflow (exact, so ties stay ties; the direction of a normal built from them is
    unchanged). Tangents whose lengths matter (``T = dx dPdu + dy dPdv``) are not rescaled.
    """
    f, b = fwd, bwd
    if scale:
        m = _absmax(fwd, bwd)
        if _needs_scaling(m):
            f, b = _scale([fwd, bwd], m)
    l_f = _dot(f, f)
    l_b = _dot(b, b)
    ok_f = np.isfinite(l_f)
    ok_b = np.isfinite(l_b)
    use_f = ok_f & (~ok_b | (l_f < np.where(ok_b, l_b, np.inf)))
    ok = ok_f | ok_b
    out = _where(use_f, f, b)
    return tuple(np.where(ok, c, 0.0) for c in out), ok


def _axis_diffs(camera, rows, cols, dP, depths, dr, dc):
    """The forward ``Q[+1] - P`` and backward ``P - Q[-1]`` differences along one axis, from neighbour depths."""
    fwd = _offset_diff(camera, rows, cols, dP, dr, dc, depths[0])
    back = _offset_diff(camera, rows, cols, dP, -dr, -dc, depths[1])
    return fwd, tuple(-c for c in back)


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
    dP = -P[2]
    nb = [_fetch_depth(depth, background, camera, rows + dr, cols + dc, edge_depth=edge_depth, sky_depth=sky_depth)
          for dr, dc in _NEIGHBOURS]  # right, left, up, down
    tu, ok_u = _min_diff(*_axis_diffs(camera, rows, cols, dP, nb[0:2], 0, 1))
    tv, ok_v = _min_diff(*_axis_diffs(camera, rows, cols, dP, nb[2:4], -1, 0))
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
    if not bg.any():  # the estimator's tiles: foreground only
        return tuple(c * sign + 0.0 for c in n)  # + 0.0: no -0 components
    return tuple(np.where(bg, np.nan, c * sign + 0.0) for c in n)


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
    rows3 = np.take(flat, idx, axis=0)  # one gather of whole rows (3x faster than three column gathers)
    a = tuple(rows3[:, k].astype(np.float64) for k in range(3))
    finite = np.isfinite(a[0]) & np.isfinite(a[1]) & np.isfinite(a[2])
    if not finite.all():
        a = tuple(np.where(finite, c, 0.0) for c in a)
    m = _absmax(a)
    q, e = a, None
    if _needs_scaling(m):
        e = _exponent(m)
        q = tuple(np.ldexp(c, -e) for c in a)
    qlen = np.sqrt(_dot(q, q))
    # |n| = 2**e |q| >= MIN_NORMAL_LENGTH, tested without overflow (unscaled: e = 0, |n| = |q|)
    length = qlen if e is None else np.ldexp(qlen, np.minimum(e, 0))
    good = finite & (m > 0) & (length >= MIN_NORMAL_LENGTH)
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


def _neg(v):
    return tuple(-c for c in v)


#: With given normals and a perspective camera, :func:`direction_tangents_at` first tries
#: :func:`_facing_plane_tangents`, the same arithmetic with the terms the four neighbours share formed
#: once (every value equal to the general path's, tests/test_estimator.py; 2.0x faster on a tile of
#: 65536 pixels, bench/setup_parts.py). False: the general path only (the twin).
FAST_TANGENTS = True


def _facing_plane_tangents(camera: Camera, rows, cols, dP, n):
    """``(dPdu, dPdv)`` of given normals ``n`` when every neighbour's ray faces its plane, else None.

    The usual case of :func:`direction_tangents_at` with given normals, for a perspective camera
    (``bx = by = 0``): :func:`_plane_offset_diff` of the four neighbours, then ``min_diff``, with
    the same operations on the same values (a zero's sign aside), but the ray, ``n . ray`` and
    ``dP (n . o_r)`` formed once instead of once per neighbour. None (the caller takes the general
    path) where a ray does not face its plane, or a difference or its square is not finite.
    """
    ax, _, ay, _ = camera.unproject_coefficients()
    kx = cols + 0.5 - camera.cx
    ky = rows + 0.5 - camera.cy
    r0 = kx * ax
    r1 = -ky * ay
    n0, n1, n2 = n
    n0r0, n1r1 = n0 * r0, n1 * r1
    # dP (n . o_r): o_r = (dc ax, -dr ay, 0); left and down are the exact negatives of right and up.
    Xn = dP * (n0 * ax)
    Yn = dP * (n1 * ay)
    out = []
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for horizontal in (True, False):
            sides = []
            for sign in (1.0, -1.0):  # right, left / up, down
                if horizontal:
                    A = n0 * (r0 + sign * ax) + n1r1 - n2
                    t = (-sign * Xn) / A
                else:
                    A = n0r0 + n1 * (r1 + sign * ay) - n2
                    t = (-sign * Yn) / A
                if not (A < 0).all():
                    return None
                dt = dP + t
                if horizontal:
                    v = (t * r0 + dt * (sign * ax), t * r1, -t)
                else:
                    v = (t * r0, t * r1 + dt * (sign * ay), -t)
                sides.append(v)
            f, b = sides[0], tuple(-c for c in sides[1])
            l_f, l_b = _dot(f, f), _dot(b, b)
            if not (np.isfinite(l_f).all() and np.isfinite(l_b).all()):
                return None  # also catches a non-finite t or difference
            use_f = l_f < l_b
            out.append(tuple(np.where(use_f, u, w) for u, w in zip(f, b)))
    return out[0], out[1]


def direction_tangents_at(depth, background, camera: Camera, idx, n, P, *, given: bool, edge_depth=False,
                          sky_depth=None):
    """The SDK's screen-aligned tangent basis ``dPdu`` (per texel right), ``dPdv`` (per texel up) at pixels ``idx``.

    ``tangent="direction"`` (docs/algorithm.md, step 5): ``T = dx dPdu + dy dPdv``.
    Depth only (``given`` false): ``min_diff`` of the neighbours as
    :func:`positions_at` fetches them; an axis with no usable neighbour takes
    the tangent-plane points (:func:`_plane_offset_diff`) of the normal ``n`` used.
    With given normals: every neighbour is its tangent-plane point where the ray
    faces the plane, else its fetched point (the SDK's normal-and-depth path).
    An axis with neither is 0. Every difference is formed from the texel offset
    and the depth difference (:func:`_offset_diff`), so exact ties stay exact.
    Returns two column triples (float64).
    """
    rows, cols = np.divmod(np.asarray(idx), camera.width)
    dP = -P[2]
    if given and FAST_TANGENTS and not camera.ortho:
        fast = _facing_plane_tangents(camera, rows, cols, dP, n)
        if fast is not None:
            return fast
    planar = [_plane_offset_diff(camera, rows, cols, dP, dr, dc, n) for dr, dc in _NEIGHBOURS]  # Q - P
    if given and all(np.isfinite(q[2]).all() for q in planar):
        # Every ray faces its plane (the usual case): the fetched points would not be used.
        tu, _ = _min_diff(planar[0], _neg(planar[1]), scale=False)
        tv, _ = _min_diff(planar[2], _neg(planar[3]), scale=False)
        return tu, tv
    fetched = [_offset_diff(camera, rows, cols, dP, dr, dc,
                            _fetch_depth(depth, background, camera, rows + dr, cols + dc, edge_depth=edge_depth,
                                         sky_depth=sky_depth)) for dr, dc in _NEIGHBOURS]
    if given:
        nb = [_where(np.isfinite(q[2]), q, f) for q, f in zip(planar, fetched)]
        tu, _ = _min_diff(nb[0], _neg(nb[1]), scale=False)
        tv, _ = _min_diff(nb[2], _neg(nb[3]), scale=False)
        return tu, tv
    tu, ok_u = _min_diff(fetched[0], _neg(fetched[1]), scale=False)
    tv, ok_v = _min_diff(fetched[2], _neg(fetched[3]), scale=False)
    pu, _ = _min_diff(planar[0], _neg(planar[1]), scale=False)
    pv, _ = _min_diff(planar[2], _neg(planar[3]), scale=False)
    return _where(ok_u, tu, pu), _where(ok_v, tv, pv)
