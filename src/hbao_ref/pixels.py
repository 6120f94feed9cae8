"""Steps 1-2 evaluated at a list of pixels: positions, view vectors and the normals used.

The estimator works on tiles of flat pixel indices (only the pixels it marches:
never the background, never a pixel whose radius is under a pixel), so it
needs the set-up of those pixels only, and no full-image ``(H, W, 3)`` array:
that is what keeps the memory of a 4K image bounded. These functions compute,
for flat indices ``idx``, exactly what :mod:`hbao_ref.geometry` computes for
whole images (``tests/test_geometry_pixels.py`` holds them equal, and both
equal the slow loop of ``tests/reference_loop.py``).

Conventions: ``docs/conventions.md``; algorithm: ``docs/algorithm.md`` steps 1-2.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .geometry import MIN_NORMAL_LENGTH, _exponent, _normalise, _scaled

__all__ = ["positions_at", "view_at", "reconstructed_normals_at", "normals_at"]

# (row offset, col offset) of the four neighbours: right, left, up, down.
_NEIGHBOURS = ((0, 1), (0, -1), (-1, 0), (1, 0))


def positions_at(depth: np.ndarray, background: np.ndarray, camera: Camera, rows, cols) -> np.ndarray:
    """``(K, 3)`` float64 eye-space positions of pixels ``(rows, cols)``; NaN where background or outside.

    ``depth`` and ``background`` are the flat ``(H*W,)`` float64 depth and mask.
    """
    W, H = camera.width, camera.height
    rows = np.asarray(rows)
    cols = np.asarray(cols)
    inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    j = np.where(inside, rows * W + cols, 0)
    ok = inside & ~background[j]
    d = np.where(ok, depth[j], 1.0)
    ax, bx, ay, by = camera.unproject_coefficients()
    P = np.empty(rows.shape + (3,))
    # Saturating, as geometry.eye_positions: a finite depth near DBL_MAX gives +/-DBL_MAX, not inf.
    with np.errstate(over="ignore", invalid="ignore"):
        P[..., 0] = (cols + 0.5 - camera.cx) * (ax * d + bx)
        P[..., 1] = -(rows + 0.5 - camera.cy) * (ay * d + by)
    P[..., 2] = -d
    if not np.isfinite(P).all():
        big = np.finfo(np.float64).max
        np.nan_to_num(P, copy=False, nan=0.0, posinf=big, neginf=-big)
    P[~ok] = np.nan
    return P


def view_at(P: np.ndarray, camera: Camera) -> np.ndarray:
    """Unit view vectors (toward the camera) of positions ``P`` (``(K, 3)``), as geometry.view_vectors."""
    if camera.ortho:
        V = np.zeros_like(P)
        V[..., 2] = 1.0
        return V
    Q = _scaled(P, _exponent(np.max(np.abs(P), axis=-1)))
    length = np.sqrt(np.sum(Q * Q, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        V = -Q / length
    bad = ~np.isfinite(V).all(axis=-1)
    V[bad] = (0.0, 0.0, 1.0)
    return V


def _min_diff(Q, Qa, Qb):
    """SDK min_diff on scaled stencil points: V1 = Qa - Q, V2 = Q - Qb, the shorter (V1 only if strictly)."""
    fwd = Qa - Q
    bwd = Q - Qb
    l_f = np.sum(fwd * fwd, axis=-1)
    l_b = np.sum(bwd * bwd, axis=-1)
    ok_f = np.isfinite(l_f)
    ok_b = np.isfinite(l_b)
    use_f = ok_f & (~ok_b | (l_f < np.where(ok_b, l_b, np.inf)))
    out = np.where(use_f[..., None], fwd, bwd)
    ok = ok_f | ok_b
    out[~ok] = 0.0
    return out, ok


def reconstructed_normals_at(depth, background, camera: Camera, idx, P=None, V=None) -> np.ndarray:
    """Face normals (SDK ``min_diff``) of flat pixels ``idx``: geometry.reconstruct_normals at those pixels."""
    W = camera.width
    rows, cols = np.divmod(np.asarray(idx), W)
    if P is None:
        P = positions_at(depth, background, camera, rows, cols)
    if V is None:
        V = view_at(P, camera)
    nb = [positions_at(depth, background, camera, rows + dr, cols + dc) for dr, dc in _NEIGHBOURS]
    # One power-of-two scale per pixel for its whole 5-point stencil (exact; see geometry._min_diff).
    m = np.max(np.abs(P), axis=-1)
    for q in nb:
        m = np.fmax(m, np.max(np.abs(q), axis=-1))
    e = _exponent(m)
    Q = _scaled(P, e)
    right, left, up, down = (_scaled(q, e) for q in nb)
    tu, ok_u = _min_diff(Q, right, left)
    tv, ok_v = _min_diff(Q, up, down)
    n, ok_n = _normalise(np.cross(tu, tv))
    both = ok_u & ok_v & ok_n
    t, ok_t = _normalise(np.where(ok_u[..., None], tu, tv))
    mv = V - np.sum(V * t, axis=-1, keepdims=True) * t
    mv, ok_m = _normalise(mv)
    n = np.where(both[..., None], n, np.where((ok_t & ok_m)[..., None], mv, V))
    flip = np.sum(n * V, axis=-1) < 0
    n[flip] = -n[flip]
    n[~np.isfinite(P).all(axis=-1)] = np.nan
    return n


def normals_at(depth, background, camera: Camera, idx, normals=None, P=None, V=None) -> np.ndarray:
    """The normals the estimator uses at flat pixels ``idx`` (geometry.prepare_normals at those pixels).

    ``normals`` is the caller's ``(H, W, 3)`` array (validated by the caller) or None.
    """
    W = camera.width
    idx = np.asarray(idx)
    if P is None:
        rows, cols = np.divmod(idx, W)
        P = positions_at(depth, background, camera, rows, cols)
    if V is None:
        V = view_at(P, camera)
    if normals is None:
        return reconstructed_normals_at(depth, background, camera, idx, P, V)
    a = np.asarray(normals).reshape(-1, 3)[idx].astype(np.float64)
    finite = np.isfinite(a).all(axis=-1)
    m = np.max(np.abs(np.where(finite[..., None], a, 0.0)), axis=-1)
    e = _exponent(m)
    q = _scaled(np.where(finite[..., None], a, 0.0), e)
    qlen = np.sqrt(np.sum(q * q, axis=-1))
    good = finite & (m > 0) & (np.ldexp(qlen, np.minimum(e, 0)) >= MIN_NORMAL_LENGTH)
    n = q / np.where(good, qlen, 1.0)[..., None]
    if not good.all():
        bad = ~good
        n[bad] = reconstructed_normals_at(depth, background, camera, idx[bad], P[bad], V[bad])
    flip = np.sum(n * V, axis=-1) < 0
    n[flip] = -n[flip]
    n[~np.isfinite(P).all(axis=-1)] = np.nan
    return n
