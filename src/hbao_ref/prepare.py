"""Steps 1-3 of the estimator, once per image: the depth checked, the background found, the radius projected.

:func:`prepare` validates a depth image (and given normals) once, finds the
background by the one foreground rule (:func:`hbao_ref.geometry.background_mask`),
projects the eye-space radius ``R`` to pixels (step 3, seed: "AO radius R is
defined in eye space ... projected"; SDK ``step_uv = 0.5 * R * FocalLen / P.z``)
and stores the one buffer the march reads, ``d' = d / R``. The result,
:class:`Prepared`, computes positions (step 1) and normals (step 2) at any
list of pixels (:mod:`hbao_ref.pixels`), so that tiles compute only their own.
:func:`sample_counts` is step 3's number of samples per direction and step
length. :func:`hbao_ref.hbao` and :func:`hbao_ref.converged_hbao` both start
here; the derivation and source of each step are in docs/algorithm.md,
conventions in docs/conventions.md.

References
----------
- L. Bavoil, M. Sainz and R. Dimitrov, "Image-Space Horizon-Based Ambient
  Occlusion", SIGGRAPH 2008 talks (the seed; shared/SEED_DIGEST.md).
- L. Bavoil and M. Sainz, NVIDIA DirectX 10 SDK sample "Horizon-Based Ambient
  Occlusion", ``HorizonBasedAOEngine.fx``, and its DirectX 11 successor
  (``ComputeSteps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._errstate import own_errstate
from ._validate import real_image
from .camera import Camera
from .geometry import background_mask, check_depth
from .params import HBAOParams
from .pixels import direction_tangents_at, normals_at, positions_at, view_at

__all__ = ["prepare", "prepare_unchecked", "prepare_params", "prepare_options", "Prepared", "check_camera",
           "check_normals", "sample_counts", "MAX_RADIUS_PX", "COORD_BOUND"]

#: Projected radii are capped here (pixels) so that no coordinate overflows; no image is this large.
MAX_RADIUS_PX = 1e15


@dataclass
class Prepared:
    """Per-pixel set-up shared by :func:`hbao` and :func:`converged_hbao` (steps 1-3).

    Only per-pixel scalars are stored for the whole image; positions, view
    vectors and normals are computed tile by tile for the pixels that are
    marched (:mod:`hbao_ref.pixels`), so memory stays bounded.

    The march reads one buffer: the linear depth divided by the eye-space
    radius, ``d' = d / R``, in the working dtype. A sample's offset
    ``D' = (S - P) / R`` is rebuilt from its integer texel offset and the depth
    difference (see :meth:`hbao_ref.march.TileConstants.sample`), so ``|D'| = r`` directly, the
    march is invariant to the scale of depth, and float32 loses nothing to the
    cancellation of two large positions. Background texels hold ``far``, a
    depth so large that every offset to them is outside the radius: they never
    occlude (or, with ``sky_depth``, that depth over R). ``edge_depth`` and
    ``sky_depth`` are the fetch rules of the neighbours of normal and tangent
    reconstruction (:func:`hbao_ref.pixels.positions_at`).
    """

    camera: Camera
    depth: np.ndarray  # (H*W,) float64 linear depth (validated copy)
    background: np.ndarray  # (H*W,) bool
    given_normals: np.ndarray | None  # the caller's (H, W, 3) normals, validated, or None
    radius_px: np.ndarray  # (H, W) float64 projected radius (0 at background)
    radius: float  # R
    depth_r: np.ndarray  # (H*W,) d / R in the working dtype; ``far`` at background
    far: float  # the bound of depth_r
    #: offscreen="edge_depth": off-screen neighbours take the edge texel's depth (keyword-only, as the next)
    edge_depth: bool = field(default=False, kw_only=True)
    sky_depth: float | None = field(default=None, kw_only=True)  # background neighbours read at this depth, or None

    def geometry_at(self, idx):
        """Positions, view vectors and normals used at flat pixels ``idx``: column triples of ``(K,)`` float64."""
        rows, cols = np.divmod(idx, self.camera.width)
        P = positions_at(self.depth, self.background, self.camera, rows, cols)
        V = view_at(P, self.camera)
        n = normals_at(self.depth, self.background, self.camera, idx, normals=self.given_normals, P=P, V=V,
                       edge_depth=self.edge_depth, sky_depth=self.sky_depth)
        return P, V, n

    def tangents_at(self, idx, n, P):
        """The SDK's ``dPdu``, ``dPdv`` at flat pixels ``idx`` (:func:`hbao_ref.pixels.direction_tangents_at`)."""
        return direction_tangents_at(self.depth, self.background, self.camera, idx, n, P,
                                     given=self.given_normals is not None, edge_depth=self.edge_depth,
                                     sky_depth=self.sky_depth)


#: Bound of ``|X'|``, ``|Y'|``, ``|Z'|`` (eye-space coordinates in units of R) in the march:
#: sums of three squared differences stay below 3 * (2 * 3e18)^2 < 3.4e38, the float32 limit.
COORD_BOUND = 1e18


def check_camera(camera: Camera) -> Camera:
    """The camera checked at the entry: a :class:`hbao_ref.Camera` of fewer than ``2**31`` pixels."""
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a hbao_ref.Camera, got {type(camera).__name__}")
    if camera.height * camera.width >= 2**31:
        raise ValueError(f"depth has {camera.height * camera.width} pixels; at most 2**31 - 1 are supported")
    return camera


def check_normals(normals, shape):
    """Given normals checked against the depth's ``shape``: an ``(H, W, 3)`` real array, or None."""
    if normals is None:
        return None
    a = real_image("normals", normals, 3, allow_bool=False)
    if a.shape != shape + (3,):
        raise ValueError(f"normals must have shape {shape + (3,)} (H, W, 3) to match depth, got {a.shape}")
    return a


@own_errstate
def prepare(depth, camera: Camera, *, radius: float, normals=None, background_depth: float = math.inf,
            max_radius_px: float | None = None, dtype=np.float64, edge_depth: bool = False,
            sky_depth: float | None = None) -> Prepared:
    """Steps 1-3: validate, find the background, project the radius. See :func:`hbao_ref.hbao`.

    ``max_radius_px`` clamps the radius (pass None for ``step_count="sdk"``, which
    cuts the step count instead); ``edge_depth``, ``sky_depth``: the fetch rules.
    The checks (camera, depth, normals) are made here, once; the depth is copied
    once (:func:`hbao_ref.geometry.check_depth`); then :func:`prepare_unchecked`.
    """
    check_camera(camera)
    d = check_depth(depth, camera=camera)
    given = check_normals(normals, d.shape)
    return prepare_unchecked(d, camera, given, radius=radius, background_depth=background_depth,
                             max_radius_px=max_radius_px, dtype=dtype, edge_depth=edge_depth, sky_depth=sky_depth)


@own_errstate
def prepare_unchecked(d: np.ndarray, camera: Camera, given, *, radius: float, background_depth: float,
                      max_radius_px: float | None, dtype, edge_depth: bool, sky_depth: float | None) -> Prepared:
    """:func:`prepare` without the checks: it trusts its input, as the entry that checked it.

    ``d`` is :func:`hbao_ref.geometry.check_depth`'s float64 ``(H, W)`` array (kept, not copied),
    ``camera`` passed :func:`check_camera`, ``given`` is :func:`check_normals`' result (or None).
    """
    bg = background_mask(d, background_depth=background_depth)
    # R_px = R * fy / d (perspective) or R * fy (orthographic), computed without overflow.
    if camera.ortho:
        rpx = np.full(d.shape, radius * camera.fy)
    elif math.isfinite(radius * camera.fy):
        safe_d = np.where(bg, 1.0, np.maximum(d, radius * camera.fy / MAX_RADIUS_PX))
        rpx = radius * camera.fy / safe_d
    else:
        # R * fy overflows (R near DBL_MAX): the same ratio as fy * (R / d); an overflow there
        # means R_px > DBL_MAX, which the cap below turns into MAX_RADIUS_PX.
        with np.errstate(over="ignore"):
            rpx = camera.fy * (radius / np.where(bg, 1.0, d))
    rpx = np.minimum(rpx, MAX_RADIUS_PX)
    if max_radius_px is not None:
        rpx = np.minimum(rpx, max_radius_px)
    rpx[bg] = 0.0
    # d' = d / R, bounded so that no coordinate X' = (x - cx)(ax d' + bx / R) exceeds COORD_BOUND.
    # A depth that large is far outside the radius of any pixel that is marched (those have d' <= fy).
    ax, _, ay, _ = camera.unproject_coefficients()
    spread = max(abs(camera.cx), abs(camera.width - camera.cx)) * ax + max(abs(camera.cy), abs(camera.height - camera.cy)) * ay
    far = COORD_BOUND / (1.0 + spread)
    with np.errstate(over="ignore"):
        dr = np.where(bg, far, np.minimum(d / radius, far))
        if sky_depth is not None:  # background texels read as geometry at sky_depth
            dr = np.where(bg, min(sky_depth / radius, far), dr)
    return Prepared(camera, d.reshape(-1), bg.reshape(-1), given, rpx, float(radius), dr.reshape(-1).astype(dtype),
                    far, edge_depth=bool(edge_depth), sky_depth=sky_depth)


def prepare_options(params: HBAOParams) -> dict:
    """The keywords of :func:`prepare` (and :func:`prepare_unchecked`) that ``params`` sets, all but ``dtype``."""
    return dict(radius=params.radius, background_depth=params.background_depth,
                max_radius_px=params.max_radius_px if params.step_count == "floor" else None,
                edge_depth=params.offscreen == "edge_depth", sky_depth=params.sky_depth)


def prepare_params(depth, camera, params: HBAOParams, normals, dt) -> Prepared:
    """:func:`prepare` with the settings of ``params``."""
    return prepare(depth, camera, normals=normals, dtype=dt, **prepare_options(params))


def sample_counts(radius_px, jitter, params: HBAOParams):
    """Step 3's samples per direction (int64) and step length in pixels (float64), by ``params.step_count``.

    ``"floor"``: ``n = min(steps, floor(R_px))``, ``step = R_px / (n + 1)``, 0 samples when ``R_px < 1``.
    ``"sdk"`` (the SDK's ``ComputeSteps``): ``n = min(steps, R_px)``, ``step = R_px / (n + 1)``; with
    ``M = max_radius_px``, where ``M / step < n``: ``n = max(floor(M / step + jitter), 1)``,
    ``step = M / n``; ``floor(n)`` samples, none where ``R_px <= 1``.
    """
    r = np.asarray(radius_px, dtype=np.float64)
    if params.step_count == "floor":
        ns = np.minimum(params.steps, np.floor(r)).astype(np.int64)
        return ns, r / (ns + 1)
    n = np.minimum(float(params.steps), r)
    step = r / (n + 1)
    M = params.max_radius_px
    if M is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            q = M / step
            cut = q < n
            n = np.where(cut, np.maximum(np.floor(q + jitter), 1.0), n)
            step = np.where(cut, M / n, step)
    ns = np.where(r > 1, np.floor(n), 0).astype(np.int64)
    return ns, step
