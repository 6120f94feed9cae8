"""Steps 1 and 2 of the estimator: eye-space positions and the normals used.

* Step 1 (seed appendix, "eye-space position of a sample"): every pixel centre
  is unprojected with its own linear depth (``docs/conventions.md``):
  :func:`hbao_ref.pixels.positions_at` at any list of pixels (what the
  estimator uses), :meth:`hbao_ref.Camera.eye_positions` for a whole image.
* Step 2 (seed, "Normals": use the per-pixel face normal, never the smoothed
  one; SDK ``min_diff``): when no normals are given, the face normal is
  reconstructed from one-sided differences of eye-space positions, keeping
  along each image axis the difference with the smaller length, so that a
  depth edge does not bend it. Given normals are cleaned by the one rule in
  ``docs/conventions.md``.

Everything here works in float64 whatever the estimator's working dtype: it is
per-pixel set-up, cheap next to the march. The per-pixel normal code itself is in
:mod:`hbao_ref.pixels` (evaluated at any list of pixels, which the estimator's
tiles need); :func:`reconstruct_normals` runs it over a whole image.
"""

from __future__ import annotations

import numpy as np

from ._compat import keyword_only_options
from ._errstate import own_errstate
from .camera import Camera
from ._validate import is_real_dtype
from .pixels import normals_at, view_at

__all__ = ["background_mask", "view_vectors", "reconstruct_normals", "reconstruct_normals_unchecked", "check_depth"]

@keyword_only_options
@own_errstate
def check_depth(depth, *, camera: Camera | None = None, name: str = "depth") -> np.ndarray:
    """Validate a depth image and return it as float64 (a copy; the input is never modified).

    Accepts any real floating or integer dtype, any memory layout; rejects
    boolean, complex and object arrays and anything that is not 2-D. With a
    camera, the shape must be ``camera.shape``.
    """
    a = np.asarray(depth)
    if a.dtype == np.bool_:
        raise ValueError(f"{name} must be a real-valued array, got boolean")
    if not is_real_dtype(a.dtype):
        raise ValueError(f"{name} must be a real-valued array, got dtype {a.dtype}")
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) array, got shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    if camera is not None and a.shape != camera.shape:
        raise ValueError(f"{name} has shape {a.shape} but the camera is {camera.height}x{camera.width} (H, W) = {camera.shape}")
    return np.array(a, dtype=np.float64, order="C", copy=True)


@own_errstate
def background_mask(depth: np.ndarray, *, background_depth: float = np.inf) -> np.ndarray:
    """True where a pixel is background: depth non-finite, ``<= 0`` or ``>= background_depth``."""
    d = np.asarray(depth, dtype=np.float64)
    bg = ~np.isfinite(d)
    with np.errstate(invalid="ignore"):
        bg |= ~(d > 0) | (d >= background_depth)
    return bg


@own_errstate
def view_vectors(P: np.ndarray, camera: Camera) -> np.ndarray:
    """Unit vectors from each point toward the camera: ``-P/|P|`` (perspective), ``+Z`` (orthographic).

    ``P`` is ``(..., 3)``; NaN (background) points get ``+Z``. Computed by
    :func:`hbao_ref.pixels.view_at`, the estimator's own code.
    """
    P = np.asarray(P, dtype=np.float64)
    V = view_at(tuple(P[..., k].reshape(-1) for k in range(3)), camera)
    return np.stack(V, axis=-1).reshape(P.shape)


@own_errstate
def reconstruct_normals(depth, camera: Camera, *, background_depth: float = np.inf, normals=None) -> np.ndarray:
    """The normals the estimator uses, for a whole depth image: ``(H, W, 3)`` float64.

    Without ``normals``: per-pixel face normals from eye-space positions (SDK
    ``min_diff`` tangents): ``n = normalise(dP/dx x dP/dy_up)`` with ``dP/dx`` the
    shorter of ``P[i, j+1] - P`` and ``P - P[i, j-1]`` and ``dP/dy_up`` the shorter
    of ``P[i-1, j] - P`` and ``P - P[i+1, j]`` (row ``i - 1`` is up; the second
    on a tie, as the SDK); background neighbours and the image border are never
    used. A pixel with only one usable axis gets the normal closest to the view
    vector that is perpendicular to that tangent; a pixel with none gets the
    view vector. With ``normals``: those, cleaned by the rule of
    ``docs/conventions.md`` (non-finite or shorter than ``hbao_ref.pixels.MIN_NORMAL_LENGTH`` ->
    reconstructed; normalised; facing away -> flipped).

    Normals face the camera; background pixels get NaN. The computation is
    :func:`hbao_ref.pixels.normals_at` over every pixel, the very code the
    estimator runs tile by tile. See ``docs/conventions.md``.

    >>> import numpy as np
    >>> from hbao_ref import Camera
    >>> n = reconstruct_normals(np.full((4, 4), 3.0), Camera.orthographic(2.0, 4, 4))
    >>> n[1, 1].tolist() == [0.0, 0.0, 1.0]  # a plane facing an orthographic camera: +Z, toward the eye
    True
    """
    d = check_depth(depth, camera=camera)
    given = None
    if normals is not None:
        given = np.asarray(normals)
        if given.shape != d.shape + (3,):
            raise ValueError(f"normals must have shape {d.shape + (3,)} (H, W, 3) to match depth, got {given.shape}")
    return reconstruct_normals_unchecked(d, camera, background_depth=background_depth, normals=given)


@own_errstate
def reconstruct_normals_unchecked(d: np.ndarray, camera: Camera, *, background_depth: float, normals) -> np.ndarray:
    """:func:`reconstruct_normals` without the checks: it trusts its input, as the entry that checked it.

    ``d`` is :func:`check_depth`'s float64 ``(H, W)`` array (not copied again), ``normals`` None or an
    ``(H, W, 3)`` array. Conventions: ``docs/conventions.md``.
    """
    bg = background_mask(d, background_depth=background_depth)
    n = normals_at(d.reshape(-1), bg.reshape(-1), camera, np.arange(d.size), normals=normals)
    return np.stack(n, axis=-1).reshape(d.shape + (3,))
