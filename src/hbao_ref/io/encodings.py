"""Depth and normal encodings: pure conversions, arrays in and arrays out (``docs/io.md``).

Part of :mod:`hbao_ref.io`. Every stored encoding is turned into the conventions of
``docs/conventions.md`` (linear eye depth ``d = -Z > 0``, background ``+inf``; unit OpenGL
eye-space normals facing the camera) and back. Nothing here touches a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._compat import keyword_only_options
from ..camera import Camera
from ..geometry import view_vectors
from ._files import InputError, camera_to_world_matrix, check_encoding, check_matrix, real_array

__all__ = [
    "DEPTH_ENCODINGS",
    "NORMAL_ENCODINGS",
    "BLENDER_BACKGROUND",
    "depth_to_linear",
    "linear_to_depth",
    "normals_to_eye",
    "normals_from_eye",
    "orient_normals",
]

#: Depth encodings understood by :func:`depth_to_linear` (see ``docs/io.md``).
DEPTH_ENCODINGS = (
    "linear",
    "ray",
    "gl_window",
    "gl_window_reversed",
    "gl_ndc",
    "gl_ndc_reversed",
    "d3d",
    "d3d_reversed",
)

#: Normal encodings understood by :func:`normals_to_eye` (see ``docs/io.md``).
NORMAL_ENCODINGS = (
    "eye_gl",
    "eye_dx",
    "world",
    "packed_eye_gl",
    "packed_eye_dx",
    "packed_world",
)

#: Blender writes this depth for pixels that hit nothing; values ``>=`` it are background.
BLENDER_BACKGROUND = 1e10

from ..pixels import MIN_NORMAL_LENGTH as _MIN_NORMAL_LENGTH  # the core's one rule (docs/conventions.md)


# =============================================================================================
# Depth encodings
# =============================================================================================


def _near_far(near, far):
    try:
        n = float(near)
        f = float(far)
    except (TypeError, ValueError):
        raise InputError(f"near/far must be numbers, got near={near!r}, far={far!r}") from None
    if not (math.isfinite(n) and n > 0):
        raise InputError(f"near must be finite and > 0, got {near!r}")
    if math.isnan(f) or not f > n:
        raise InputError(f"far must be > near (or inf), got near={near!r}, far={far!r}")
    return n, f


@dataclass(frozen=True)
class _ZMap:
    """``z_ndc = -a + b / d`` (perspective) or ``z_ndc = -a d + b`` (orthographic); stored value ``v``:
    ``z_ndc = scale * v + offset``; valid stored values in ``[lo, hi]``, far end at ``far_value``."""

    a: float
    b: float
    ortho: bool
    scale: float
    offset: float
    lo: float
    hi: float
    reversed: bool

    @property
    def far_value(self) -> float:
        return self.lo if self.reversed else self.hi

    @property
    def near_value(self) -> float:
        return self.hi if self.reversed else self.lo


def _zmap(encoding, camera, near, far, projection) -> _ZMap:
    reversed_ = encoding.endswith("_reversed")
    family = encoding[: -len("_reversed")] if reversed_ else encoding
    # NDC range and the stored-value -> NDC map
    if family == "gl_window":
        zlo, zhi, scale, offset, vlo, vhi = -1.0, 1.0, 2.0, -1.0, 0.0, 1.0
    elif family == "gl_ndc":
        zlo, zhi, scale, offset, vlo, vhi = -1.0, 1.0, 1.0, 0.0, -1.0, 1.0
    else:  # d3d
        zlo, zhi, scale, offset, vlo, vhi = 0.0, 1.0, 1.0, 0.0, 0.0, 1.0
    if projection is not None:
        if near is not None or far is not None:
            raise InputError("give either near/far or projection for hardware depth, not both")
        P = check_matrix("projection", projection)
        if abs(P[2, 0]) > 1e-12 or abs(P[2, 1]) > 1e-12:
            raise InputError("projection: P[2,0] and P[2,1] must be 0 (oblique near planes are not supported)")
        if np.allclose(P[3], [0, 0, -1, 0], atol=1e-12):
            ortho = False
            a, b = P[2, 2], P[2, 3]
            if b == 0:
                raise InputError("projection: P[2,3] is 0, depth cannot be recovered")
            is_rev = b > 0
        elif np.allclose(P[3], [0, 0, 0, 1], atol=1e-12):
            ortho = True
            a, b = P[2, 2], P[2, 3]
            if a == 0:
                raise InputError("projection: P[2,2] is 0, depth cannot be recovered")
            is_rev = a > 0
        else:
            raise InputError(
                f"projection: last row must be (0, 0, -1, 0) or (0, 0, 0, 1), got {P[3].tolist()}"
            )
        if camera is not None and camera.ortho != ortho:
            raise InputError(
                f"projection is {'orthographic' if ortho else 'perspective'} but the camera is "
                f"{'orthographic' if camera.ortho else 'perspective'}"
            )
        if is_rev != reversed_:
            want = family + "_reversed" if is_rev else family
            raise InputError(
                f"projection is {'reversed-Z (depth decreases with distance)' if is_rev else 'standard (depth grows with distance)'} "
                f"but the depth encoding is {encoding!r}; use {want!r}"
            )
        return _ZMap(float(a), float(b), ortho, scale, offset, vlo, vhi, reversed_)
    if near is None or far is None:
        raise InputError(f"depth encoding {encoding!r} needs near and far (far may be inf) or a projection matrix")
    if camera is None:
        raise InputError(f"depth encoding {encoding!r} with near/far needs the camera (perspective or orthographic)")
    n, f = _near_far(near, far)
    zn, zf = (zhi, zlo) if reversed_ else (zlo, zhi)
    if camera.ortho:
        if math.isinf(f):
            raise InputError("far = inf is impossible for an orthographic camera")
        a = (zn - zf) / (f - n)
        b = zn + a * n
    elif math.isinf(f):
        b = (zn - zf) * n
        a = -zf
    else:
        b = (zn - zf) * n * f / (f - n)
        a = b / n - zn
    return _ZMap(a, b, camera.ortho, scale, offset, vlo, vhi, reversed_)


def _ray_scale(camera: Camera, shape) -> np.ndarray:
    """``|ray| / |ray_z|`` for each pixel-centre ray (1 for orthographic cameras)."""
    if camera is None:
        raise InputError("depth encoding 'ray' needs the camera")
    if tuple(shape) != camera.shape:
        raise InputError(f"depth has shape {tuple(shape)} but the camera expects {camera.shape}")
    if camera.ortho:
        return np.ones(camera.shape)
    xs, ys = camera.pixel_centers(dtype=np.float64)
    u = (xs - camera.cx) / camera.fx
    v = (ys - camera.cy) / camera.fy
    return np.sqrt(1.0 + u * u + v * v)


@keyword_only_options
def depth_to_linear(
    values,
    *,
    encoding: str = "linear",
    camera: Camera | None = None,
    near: float | None = None,
    far: float | None = None,
    projection=None,
    background: float | None = BLENDER_BACKGROUND,
) -> np.ndarray:
    """Convert stored depth samples into linear eye depth (``docs/conventions.md``).

    Parameters
    ----------
    values : array_like
        Stored samples (any shape; ``(H, W)`` matching ``camera`` for ``"ray"``).
    encoding : str
        One of :data:`DEPTH_ENCODINGS` (``docs/io.md``):

        * ``"linear"``: eye depth ``d = -Z``;
        * ``"ray"``: distance from the eye along the pixel-centre ray,
          ``d = r |ray_z| / |ray|`` (orthographic: distance from the eye
          plane, ``d = r``);
        * ``"gl_window"``: OpenGL window depth in ``[0, 1]`` (what
          ``glReadPixels(GL_DEPTH_COMPONENT)`` or a depth texture gives with
          ``glDepthRange(0, 1)``), ``z_ndc = 2 v - 1``;
        * ``"gl_ndc"``: OpenGL NDC depth ``z_clip / w_clip`` in ``[-1, 1]``;
        * ``"d3d"``: Direct3D / Vulkan / ``glClipControl(GL_ZERO_TO_ONE)``
          depth in ``[0, 1]`` (NDC = window);
        * ``"*_reversed"``: the same with near and far swapped (1 at near, 0
          at far for the ``[0, 1]`` ones).
    camera : Camera, optional
        Needed for ``"ray"``, and for hardware depth given by near/far (to
        know perspective from orthographic).
    near, far : float, optional
        Clip planes of a hardware depth buffer; ``far = inf`` for an infinite
        far plane (perspective only).
    projection : (4, 4) array_like, optional
        Instead of near/far: the OpenGL-style (row-major, column vectors,
        eye looking down ``-Z``) projection matrix that produced the buffer,
        whose z row maps into the encoding's NDC range. Linear depth is its z
        row inverted: perspective ``d = P23 / (z_ndc + P22)``, orthographic
        ``d = (P23 - z_ndc) / P22``. Reversed matrices need a ``*_reversed``
        encoding (checked).
    background : float or None
        For ``"linear"`` and ``"ray"``: stored values ``>=`` this are
        background (default ``1e10``, Blender's sky). ``None``: no threshold.

    Returns
    -------
    ndarray of float64
        Linear eye depth; background (non-finite or ``<= 0`` samples, the
        threshold above, hardware values at or beyond the far-plane value,
        outside the encoding's range) is exactly ``+inf``.

    Examples
    --------
    OpenGL window depth ``(z_ndc + 1) / 2`` with ``near = 0.5``, ``far = 100``; the far plane is
    background:

    >>> import numpy as np
    >>> from hbao_ref import Camera
    >>> from hbao_ref.io import depth_to_linear, linear_to_depth
    >>> cam = Camera.perspective(fovy_deg=60, width=2, height=2)
    >>> stored = np.array([[0.502513, 0.753769], [0.879397, 1.0]])
    >>> depth_to_linear(stored, encoding="gl_window", camera=cam, near=0.5, far=100.0).round(3).tolist()
    [[1.0, 2.0], [4.0, inf]]
    >>> linear_to_depth(np.array([1.0, np.inf]), encoding="gl_window", camera=cam, near=0.5, far=100.0).round(6).tolist()
    [0.502513, 1.0]
    """
    check_encoding(encoding, DEPTH_ENCODINGS, "depth")
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("depth values must be a real numeric array") from None
    if encoding in ("linear", "ray"):
        if near is not None or far is not None or projection is not None:
            raise InputError(f"depth encoding {encoding!r} takes no near/far/projection")
        with np.errstate(invalid="ignore"):
            d = v / _ray_scale(camera, v.shape) if encoding == "ray" else v.copy()
            bad = ~np.isfinite(v) | (v <= 0)
            if background is not None:
                bad |= v >= float(background)
            bad |= ~np.isfinite(d) | (d <= 0)
        d[bad] = np.inf
        return d
    zm = _zmap(encoding, camera, near, far, projection)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        z = zm.scale * v + zm.offset
        d = (zm.b - z) / zm.a if zm.ortho else zm.b / (z + zm.a)
        if zm.reversed:
            bad = ~(v > zm.lo) | ~(v <= zm.hi)
        else:
            bad = ~(v >= zm.lo) | ~(v < zm.hi)
        bad |= ~np.isfinite(d) | (d <= 0)
    d[bad] = np.inf
    return d


@keyword_only_options
def linear_to_depth(
    depth,
    *,
    encoding: str = "linear",
    camera: Camera | None = None,
    near: float | None = None,
    far: float | None = None,
    projection=None,
) -> np.ndarray:
    """Inverse of :func:`depth_to_linear`: encode linear eye depth.

    Parameters are those of :func:`depth_to_linear`. Background (non-finite or
    ``<= 0`` depth) becomes ``+inf`` for ``"linear"``/``"ray"`` and the
    far-plane value for hardware encodings (``1``; ``0`` reversed; ``-1`` for
    ``"gl_ndc_reversed"``). Hardware values are clipped to the encoding's
    range (depth beyond the far plane gives the far-plane value, i.e.
    background).
    """
    check_encoding(encoding, DEPTH_ENCODINGS, "depth")
    try:
        d = np.asarray(depth, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("depth must be a real numeric array") from None
    bg = ~np.isfinite(d) | (d <= 0)
    if encoding in ("linear", "ray"):
        if near is not None or far is not None or projection is not None:
            raise InputError(f"depth encoding {encoding!r} takes no near/far/projection")
        with np.errstate(invalid="ignore", over="ignore"):
            out = d * _ray_scale(camera, d.shape) if encoding == "ray" else d.copy()
        out[bg] = np.inf
        return out
    zm = _zmap(encoding, camera, near, far, projection)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        z = -zm.a * d + zm.b if zm.ortho else -zm.a + zm.b / d
        v = (z - zm.offset) / zm.scale
        v = np.clip(v, zm.lo, zm.hi)
    v[bg] = zm.far_value
    return v


# =============================================================================================
# Normal encodings
# =============================================================================================


def _unit_or_zero(n: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        length = np.sqrt(np.sum(n * n, axis=-1, keepdims=True))
        ok = np.isfinite(length) & (length >= _MIN_NORMAL_LENGTH) & np.all(np.isfinite(n), axis=-1, keepdims=True)
        out = np.where(ok, n / np.where(ok, length, 1.0), 0.0)
    return out


def _normals_array(values) -> np.ndarray:
    """``values`` as a float64 copy of shape ``(..., 3)``: the one check of stored normals in io (the
    core's, of eye-space normals given to ``hbao``, is ``hbao_ref.estimator._check_normals``)."""
    a = real_array(values, "normals", allow_bool=True)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise InputError(f"normals must have shape (..., 3), got {a.shape}")
    return np.array(a, dtype=np.float64)


@keyword_only_options
def normals_to_eye(values, *, encoding: str = "eye_gl", camera_to_world=None) -> np.ndarray:
    """Decode stored normals into unit OpenGL eye-space normals (``docs/conventions.md``).

    Parameters
    ----------
    values : array_like, shape (..., 3)
        Stored normals.
    encoding : str
        One of :data:`NORMAL_ENCODINGS` (``docs/io.md``):

        * ``"eye_gl"``: OpenGL eye space (``+X`` right, ``+Y`` up, ``+Z``
          toward the viewer);
        * ``"eye_dx"``: Direct3D view space (left-handed: ``+X`` right,
          ``+Y`` up, ``+Z`` forward, into the screen), so ``Z`` is negated;
        * ``"world"``: world space; ``camera_to_world`` (row-major, the
          camera's ``matrix_world`` in Blender) maps eye to world, and
          ``n_eye = M^T n_world`` with ``M`` its 3x3 part (exact for
          rotations, and the correct normal transform under scale too);
        * ``"packed_*"``: the same after ``n = 2 c - 1`` (``c`` in
          ``[0, 1]``); a packed ``(0, 0, 0)`` is "no normal".
    camera_to_world : (4, 4) array_like, optional
        Required for the world encodings.

    Returns
    -------
    ndarray of float64, shape (..., 3)
        Unit normals; non-finite or shorter than ``1e-6`` ones are zero
        vectors (the core replaces them by reconstructed normals). Not yet
        oriented toward the camera: see :func:`orient_normals`.

    Examples
    --------
    >>> import numpy as np
    >>> from hbao_ref.io import normals_to_eye
    >>> normals_to_eye(np.array([0.5, 0.5, 1.0]), encoding="packed_eye_gl").tolist()
    [0.0, 0.0, 1.0]
    >>> normals_to_eye(np.array([0.0, 0.0, 2.0]), encoding="eye_dx").tolist()   # D3D: +Z into the screen
    [0.0, 0.0, -1.0]
    """
    check_encoding(encoding, NORMAL_ENCODINGS, "normal")
    n = _normals_array(values)
    base = encoding[len("packed_") :] if encoding.startswith("packed_") else encoding
    if encoding.startswith("packed_"):
        missing = np.all(n == 0, axis=-1, keepdims=True)
        n = np.where(missing, 0.0, 2.0 * n - 1.0)
    if base == "world":
        if camera_to_world is None:
            raise InputError(f"normal encoding {encoding!r} needs camera_to_world")
        M = camera_to_world_matrix(camera_to_world)
        with np.errstate(invalid="ignore", over="ignore"):
            n = n @ M[:3, :3]  # row vectors: (M^T n)^T = n^T M
    elif camera_to_world is not None:
        raise InputError(f"camera_to_world is only used with world-space normals, not {encoding!r}")
    if base == "eye_dx":
        n[..., 2] = -n[..., 2]
    return _unit_or_zero(n)


@keyword_only_options
def normals_from_eye(normals, *, encoding: str = "eye_gl", camera_to_world=None) -> np.ndarray:
    """Inverse of :func:`normals_to_eye`: encode unit OpenGL eye-space normals.

    World: ``n_world = M^{-T} n_eye``, normalised; packed: ``c = (n + 1) / 2``.
    Zero (missing) normals stay zero (packed: ``(0, 0, 0)``).

    >>> import numpy as np
    >>> from hbao_ref.io import normals_from_eye
    >>> normals_from_eye(np.array([[0.0, 0.6, 0.8], [0.0, 0.0, 0.0]]), encoding="packed_eye_gl").tolist()
    [[0.5, 0.8, 0.9], [0.0, 0.0, 0.0]]
    """
    check_encoding(encoding, NORMAL_ENCODINGS, "normal")
    n = _normals_array(normals)
    n = _unit_or_zero(n)
    missing = np.all(n == 0, axis=-1, keepdims=True)
    base = encoding[len("packed_") :] if encoding.startswith("packed_") else encoding
    if base == "eye_dx":
        n[..., 2] = -n[..., 2]
    elif base == "world":
        if camera_to_world is None:
            raise InputError(f"normal encoding {encoding!r} needs camera_to_world")
        M = camera_to_world_matrix(camera_to_world)
        n = _unit_or_zero(n @ np.linalg.inv(M[:3, :3]))  # row vectors: (M^-T n)^T = n^T M^-1
    if encoding.startswith("packed_"):
        n = np.where(missing, 0.0, (n + 1.0) / 2.0)
    return n


def orient_normals(normals, depth, camera: Camera) -> np.ndarray:
    """Flip normals that face away from the camera.

    A normal is flipped when ``n . V < 0`` with ``V`` the direction from the
    surface point to the camera: ``V = -P`` (``P`` the eye-space position of
    the pixel, from ``depth`` and ``camera``) for a perspective camera and
    ``V = (0, 0, 1)`` for an orthographic one. Background pixels (non-finite
    or non-positive depth) and zero normals are left as they are. The view
    vectors are the core's (``hbao_ref.geometry.view_vectors``), so the core's
    own orientation step leaves the result unchanged. See
    ``docs/conventions.md``.
    """
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a Camera, got {type(camera).__name__}")
    n = np.array(normals, dtype=np.float64)
    d = np.asarray(depth, dtype=np.float64)
    if n.shape != camera.shape + (3,):
        raise InputError(f"normals have shape {n.shape} but the camera expects {camera.shape + (3,)}")
    if d.shape != camera.shape:
        raise InputError(f"depth has shape {d.shape} but the camera expects {camera.shape}")
    fg = np.isfinite(d) & (d > 0)
    V = view_vectors(camera.eye_positions(np.where(fg, d, 1.0)), camera)  # the core's own rule
    flip = fg & (np.sum(n * V, axis=-1) < 0)
    n[flip] = -n[flip]
    return n
