"""Half-resolution AO (seed, "Half-resolution AO"): the half-resolution depth image and camera.

The seed renders AO "at half resolution from a half-resolution depth image";
the blur then runs at full resolution reading full-resolution eye depth
(:func:`hbao_ref.blur.bilateral_upsample_blur`, joint bilateral upsampling).

How the half-resolution depth is made: each half-resolution pixel ``(a, b)``
covers the full-resolution block ``2a..2a+1 x 2b..2b+1`` (clipped for odd
sizes, :func:`hbao_ref.blur.half_resolution_shape`) and takes the depth of the
block's **nearest valid pixel** (minimum depth; background only if the whole
block is background), together with that same pixel's normal. Why:

* no depth is invented — an average of a foreground and a background pixel
  is a point floating in the air between them, which would occlude both;
* the nearest surface wins, as it would in a depth test, so thin foreground
  objects (rails, wires, leaves) survive the downsampling;
* depth and normal stay a pair from one real pixel.

The half-resolution camera is the full camera scaled by 1/2:
``fx/2, fy/2, cx/2, cy/2``, size ``(ceil(H/2), ceil(W/2))``; half pixel
``(a, b)`` is centred at full-resolution ``(2b + 1, 2a + 1)``. Projected
radius, step counts and noise are therefore all computed in the
half-resolution image's own pixels; ``max_radius_px`` is given in
full-resolution pixels and halved (as the scanberg port does).
"""

from __future__ import annotations

import numpy as np

from ._compat import keyword_only_options
from ._errstate import own_errstate
from .camera import Camera
from .geometry import background_mask, check_depth

__all__ = ["half_camera", "downsample_depth", "downsample_depth_unchecked", "downsample_blocks", "FAST"]


@own_errstate
def half_camera(camera: Camera) -> Camera:
    """The camera of the half-resolution image (``docs/conventions.md``; see module doc).

    Examples
    --------
    >>> from hbao_ref import Camera, half_camera
    >>> half = half_camera(Camera.perspective(fovy_deg=60, width=1600, height=1200))
    >>> half.shape
    (600, 800)
    """
    return Camera((camera.width + 1) // 2, (camera.height + 1) // 2, camera.fx / 2, camera.fy / 2,
                  camera.cx / 2, camera.cy / 2, ortho=camera.ortho)


@own_errstate
@keyword_only_options
def downsample_depth(depth, *, normals=None, background_depth: float = np.inf):
    """Half-resolution depth (and normals): the nearest valid pixel of each 2x2 block.

    Parameters
    ----------
    depth : (H, W) array_like
        Linear eye depth (``docs/conventions.md``).
    normals : (H, W, 3) array_like, optional
        Normals, picked from the same pixel as the depth.
    background_depth : float
        Background threshold (as :class:`hbao_ref.HBAOParams`).

    Returns
    -------
    depth_half : (ceil(H/2), ceil(W/2)) float64
        ``+inf`` where the whole block is background.
    normals_half : (ceil(H/2), ceil(W/2), 3) float64 or None

    Examples
    --------
    The nearest surface of each block wins, and a block is background only if all of it is:

    >>> import numpy as np
    >>> from hbao_ref import downsample_depth
    >>> depth = np.array([[1.0, 2.0, np.inf, np.inf],
    ...                   [3.0, 4.0, np.inf, 5.0]])
    >>> depth_half, normals_half = downsample_depth(depth)
    >>> depth_half.tolist(), normals_half is None
    ([[1.0, 5.0]], True)
    """
    return downsample_depth_unchecked(check_depth(depth), normals=normals, background_depth=background_depth)


#: The first-minimum picks by comparisons of the four strided views of the blocks (the default), or
#: by ``argmin`` over a copy of the blocks (:func:`downsample_blocks`, the slow twin). The same result,
#: bit for bit (tests/test_pipeline.py); 3.6x faster at 1600x1200 with normals (bench/setup_parts.py).
FAST = True


@own_errstate
def downsample_depth_unchecked(d: np.ndarray, *, normals, background_depth: float):
    """:func:`downsample_depth` of :func:`hbao_ref.geometry.check_depth`'s float64 array ``d``, trusted
    (not checked nor copied again); ``normals`` are checked here. Conventions: ``docs/conventions.md``."""
    if not FAST:
        return downsample_blocks(d, normals=normals, background_depth=background_depth)
    H, W = d.shape
    h, w = (H + 1) // 2, (W + 1) // 2
    key = np.where(background_mask(d, background_depth=background_depth), np.inf, d)
    if (2 * h, 2 * w) != (H, W):  # pad odd sizes with background so that every block is 2x2
        pad = np.full((2 * h, 2 * w), np.inf)
        pad[:H, :W] = key
        key = pad
    # The block's texels in row-major order; a later one wins only if strictly nearer: argmin's first
    # minimum (key holds no NaN: background is +inf). A pick other than the first is a finite depth,
    # so it is never in the padding.
    dh = key[0::2, 0::2].copy()
    pick = np.zeros((h, w), np.intp)
    for k, (i, j) in enumerate(((0, 1), (1, 0), (1, 1)), 1):
        v = key[i::2, j::2]
        nearer = v < dh
        np.copyto(dh, v, where=nearer)
        pick[nearer] = k
    if normals is None:
        return dh, None
    n = np.asarray(normals)
    if n.shape != (H, W, 3):
        raise ValueError(f"normals must have shape {(H, W, 3)} to match depth, got {n.shape}")
    # The flat index of each picked texel, gathered as rows of the (H*W, 3) normals (one gather,
    # part of the 3.6x above, instead of indexing with a row and a column array).
    flat = 2 * W * np.arange(h)[:, None] + 2 * np.arange(w)[None, :]
    flat += (pick >> 1) * W
    flat += pick & 1
    nh = np.take(n.reshape(H * W, 3), flat.reshape(-1), axis=0).reshape(h, w, 3)
    return dh, np.asarray(nh, dtype=np.float64)


def downsample_blocks(d: np.ndarray, *, normals, background_depth: float):
    """The slow twin of :func:`downsample_depth_unchecked`: ``argmin`` over a copy of the 2x2 blocks.

    Conventions: ``docs/conventions.md``.
    """
    H, W = d.shape
    h, w = (H + 1) // 2, (W + 1) // 2
    bg = background_mask(d, background_depth=background_depth)
    key = np.where(bg, np.inf, d)
    # Pad odd sizes with background so that every block is 2x2.
    pad = np.full((2 * h, 2 * w), np.inf)
    pad[:H, :W] = key
    blocks = pad.reshape(h, 2, w, 2).transpose(0, 2, 1, 3).reshape(h, w, 4)
    pick = np.argmin(blocks, axis=-1)  # first minimum: row-major order within the block
    dh = np.take_along_axis(blocks, pick[..., None], axis=-1)[..., 0]
    if normals is None:
        return dh, None
    n = np.asarray(normals, dtype=np.float64)
    if n.shape != (H, W, 3):
        raise ValueError(f"normals must have shape {(H, W, 3)} to match depth, got {n.shape}")
    padn = np.zeros((2 * h, 2 * w, 3))
    padn[:H, :W] = n
    nb = padn.reshape(h, 2, w, 2, 3).transpose(0, 2, 1, 3, 4).reshape(h, w, 4, 3)
    nh = np.take_along_axis(nb, pick[..., None, None], axis=2)[:, :, 0]
    return dh, nh
