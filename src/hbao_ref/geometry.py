"""Steps 1 and 2 of the estimator: eye-space positions and the normals used.

* Step 1 (seed appendix, "eye-space position of a sample"): every pixel centre
  is unprojected with its own linear depth (``docs/conventions.md``).
* Step 2 (seed, "Normals": use the per-pixel face normal, never the smoothed
  one; SDK ``min_diff``): when no normals are given, the face normal is
  reconstructed from one-sided differences of eye-space positions, keeping
  along each image axis the difference with the smaller length, so that a
  depth edge does not bend it. Given normals are cleaned by the one rule in
  ``docs/conventions.md``.

Everything here works in float64 whatever the estimator's working dtype: it is
per-pixel set-up, cheap next to the march.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera

__all__ = ["background_mask", "eye_positions", "view_vectors", "reconstruct_normals", "prepare_normals", "check_depth"]

#: Given normals shorter than this are degenerate and replaced by reconstructed ones.
MIN_NORMAL_LENGTH = 1e-6


def check_depth(depth, camera: Camera | None = None, name: str = "depth") -> np.ndarray:
    """Validate a depth image and return it as float64 (a copy; the input is never modified).

    Accepts any real floating or integer dtype, any memory layout; rejects
    boolean, complex and object arrays and anything that is not 2-D. With a
    camera, the shape must be ``camera.shape``.
    """
    a = np.asarray(depth)
    if a.dtype == np.bool_:
        raise ValueError(f"{name} must be a real-valued array, got boolean")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"{name} must be a real-valued array, got dtype {a.dtype}")
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) array, got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    if camera is not None and a.shape != camera.shape:
        raise ValueError(f"{name} has shape {a.shape} but the camera is {camera.height}x{camera.width} (H, W) = {camera.shape}")
    return np.array(a, dtype=np.float64, order="C", copy=True)


def background_mask(depth: np.ndarray, background_depth: float = np.inf) -> np.ndarray:
    """True where a pixel is background: depth non-finite, ``<= 0`` or ``>= background_depth``."""
    d = np.asarray(depth, dtype=np.float64)
    bg = ~np.isfinite(d)
    with np.errstate(invalid="ignore"):
        bg |= ~(d > 0) | (d >= background_depth)
    return bg


def eye_positions(depth: np.ndarray, camera: Camera, background: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` float64 eye-space positions of all pixel centres; background pixels are NaN."""
    d = np.where(background, 1.0, depth)
    ax, bx, ay, by = camera.unproject_coefficients()
    x = np.arange(camera.width, dtype=np.float64) + 0.5
    y = np.arange(camera.height, dtype=np.float64) + 0.5
    P = np.empty(depth.shape + (3,))
    # Robustness (docs/stability.md, "Huge depth"): for a finite depth near float64's maximum,
    # X = (x - cx) d / fx can overflow. Such a coordinate is saturated at +/-DBL_MAX (and the
    # 0 * inf of a pixel centre on the principal point, whose true value is 0, becomes 0), so a
    # valid pixel always has a finite position and no overflow warning is raised.
    with np.errstate(over="ignore", invalid="ignore"):
        P[..., 0] = (x[None, :] - camera.cx) * (ax * d + bx)
        P[..., 1] = -(y[:, None] - camera.cy) * (ay * d + by)
    P[..., 2] = -d
    if not np.isfinite(P).all():
        big = np.finfo(np.float64).max
        np.nan_to_num(P, copy=False, nan=0.0, posinf=big, neginf=-big)
    P[background] = np.nan
    return P


def view_vectors(P: np.ndarray, camera: Camera) -> np.ndarray:
    """Unit vectors from each point toward the camera: ``-P/|P|`` (perspective), ``+Z`` (orthographic)."""
    if camera.ortho:
        V = np.zeros_like(P)
        V[..., 2] = 1.0
        return V
    # Scaled by a power of two first (exact), so |P|^2 cannot overflow for any finite P.
    Q = _scaled(P, _exponent(np.max(np.abs(P), axis=-1)))
    length = np.sqrt(np.sum(Q * Q, axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        V = -Q / length
    # A point at the eye (impossible for depth > 0) or a NaN background point.
    bad = ~np.isfinite(V).all(axis=-1)
    V[bad] = (0.0, 0.0, 1.0)
    return V


def _exponent(m: np.ndarray) -> np.ndarray:
    """Integer ``e`` with ``m * 2**-e`` in ``[0.5, 1)``; 0 where ``m`` is 0, NaN or infinite.

    Robustness helper (docs/stability.md): vectors are divided by ``2**e`` (their largest component's
    binade) before squaring, which is exact, so lengths neither overflow (components up to
    DBL_MAX) nor underflow (subnormal components), and for ordinary values every result is the
    same, bit for bit, as without the scaling.
    """
    m = np.where(np.isfinite(m) & (m > 0), m, 1.0)
    return np.frexp(m)[1]


def _scaled(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``v * 2**-e`` (``e`` per pixel, broadcast over the last axis), exact unless it underflows."""
    return np.ldexp(v, -e[..., None])


def _normalise(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # A NaN or infinite component makes the largest |component| non-finite: not ok.
    m = np.max(np.abs(v), axis=-1)
    ok = np.isfinite(m) & (m > 0)
    q = _scaled(np.where(ok[..., None], v, 1.0), _exponent(m))
    length = np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    out = np.where(ok[..., None], q / length, 0.0)
    return out, ok


def _shifted(P: np.ndarray, axis: int, k: int) -> np.ndarray:
    """``P[idx + k]`` along ``axis`` stored at ``idx`` (``k`` = +1 or -1); NaN where outside the image."""
    out = np.full_like(P, np.nan)
    n = P.shape[axis]
    if n > 1:
        dst = [slice(None)] * 3
        src = [slice(None)] * 3
        if k > 0:
            dst[axis], src[axis] = slice(0, n - 1), slice(1, n)
        else:
            dst[axis], src[axis] = slice(1, n), slice(0, n - 1)
        out[tuple(dst)] = P[tuple(src)]
    return out


def _min_diff(P: np.ndarray, axis: int, sign: int, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SDK ``min_diff`` along an image axis: the shorter of the two one-sided differences.

    ``sign=+1`` differentiates toward increasing index (right, for columns),
    ``sign=-1`` toward decreasing index (up, for rows). Returns the difference
    vectors and a mask of pixels where at least one side was available (both
    ends non-background and inside the image).

    The differences are returned multiplied by ``2**-e`` (``e`` per pixel, from the largest
    coordinate of its stencil, :func:`_exponent`): exact, and what keeps differences and squared
    lengths of positions up to DBL_MAX finite (docs/stability.md). The normal built from them is
    unchanged by a common positive factor.
    """
    Q = _scaled(P, e)
    fwd = _scaled(_shifted(P, axis, sign), e) - Q  # P[idx + sign] - P
    bwd = Q - _scaled(_shifted(P, axis, -sign), e)  # P - P[idx - sign]
    l_f = np.sum(fwd * fwd, axis=-1)
    l_b = np.sum(bwd * bwd, axis=-1)
    ok_f = np.isfinite(l_f)
    ok_b = np.isfinite(l_b)
    # SDK: (length2(V1) < length2(V2)) ? V1 : V2, with V1 the forward difference.
    use_f = ok_f & (~ok_b | (l_f < np.where(ok_b, l_b, np.inf)))
    out = np.where(use_f[..., None], fwd, bwd)
    ok = ok_f | ok_b
    out[~ok] = 0.0
    return out, ok


def reconstruct_normals(P: np.ndarray, camera: Camera) -> np.ndarray:
    """Per-pixel face normals from eye-space positions (SDK ``min_diff`` tangents).

    ``n = normalise(dP/dx x dP/dy_up)`` with ``dP/dx`` the shorter of
    ``P[i, j+1] - P`` and ``P - P[i, j-1]`` and ``dP/dy_up`` the shorter of
    ``P[i-1, j] - P`` and ``P - P[i+1, j]`` (row ``i - 1`` is up); background
    neighbours and the image border are never used. A pixel with only one
    usable axis gets the normal closest to the view vector that is
    perpendicular to that tangent; a pixel with none gets the view vector.
    Normals face the camera. Background pixels get NaN. Shapes ``(H, W, 3)``.
    See ``docs/conventions.md``.
    """
    background = ~np.isfinite(P).all(axis=-1)
    V = view_vectors(P, camera)
    # One power-of-two scale per pixel for its whole 5-point stencil (see _min_diff).
    m = np.max(np.abs(P), axis=-1)  # NaN at background
    for axis in (0, 1):
        for k in (-1, 1):
            m = np.fmax(m, np.max(np.abs(_shifted(P, axis, k)), axis=-1))
    e = _exponent(m)
    tu, ok_u = _min_diff(P, axis=1, sign=+1, e=e)
    tv, ok_v = _min_diff(P, axis=0, sign=-1, e=e)
    n = np.cross(tu, tv)
    n, ok_n = _normalise(n)
    both = ok_u & ok_v & ok_n
    # One axis only (or collinear tangents): the normal nearest V perpendicular to the tangent.
    t = np.where(ok_u[..., None], tu, tv)
    t, ok_t = _normalise(t)
    m = V - np.sum(V * t, axis=-1, keepdims=True) * t
    m, ok_m = _normalise(m)
    n = np.where(both[..., None], n, np.where((ok_t & ok_m)[..., None], m, V))
    flip = np.sum(n * V, axis=-1) < 0
    n[flip] = -n[flip]
    n[background] = np.nan
    return n


def prepare_normals(normals, P: np.ndarray, camera: Camera) -> np.ndarray:
    """The normals the estimator uses: given ones cleaned by the documented rule, else reconstructed.

    Rule (``docs/conventions.md``): a given normal that is not finite or is
    shorter than ``MIN_NORMAL_LENGTH`` is replaced by the reconstructed one; any
    other is normalised; one facing away from the camera is flipped.
    Returns ``(H, W, 3)`` float64 unit normals (NaN at background pixels).
    """
    recon = reconstruct_normals(P, camera)
    if normals is None:
        return recon
    a = np.asarray(normals)
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"normals must be a real-valued (H, W, 3) array, got dtype {a.dtype}")
    if a.shape != P.shape:
        raise ValueError(f"normals must have shape {P.shape} (H, W, 3) to match depth, got {a.shape}")
    a = a.astype(np.float64)
    # Lengths via _normalise's exact power-of-two scaling: a finite normal of any magnitude (up to
    # DBL_MAX, or subnormal) is measured without overflow; |n| = 2**e |q| >= 1e-6 is tested on q.
    finite = np.isfinite(a).all(axis=-1)
    m = np.max(np.abs(np.where(finite[..., None], a, 0.0)), axis=-1)
    e = _exponent(m)
    q = _scaled(np.where(finite[..., None], a, 0.0), e)
    qlen = np.sqrt(np.sum(q * q, axis=-1))
    good = finite & (m > 0) & (np.ldexp(qlen, np.minimum(e, 0)) >= MIN_NORMAL_LENGTH)
    n = np.where(good[..., None], q / np.where(good, qlen, 1.0)[..., None], recon)
    V = view_vectors(P, camera)
    flip = np.sum(n * V, axis=-1) < 0
    n[flip] = -n[flip]
    background = ~np.isfinite(P).all(axis=-1)
    n[background] = np.nan
    return n
