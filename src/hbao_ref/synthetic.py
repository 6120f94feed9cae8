"""Generated analytic scenes: exact depth and normals of spheres, boxes and planes, any resolution.

Used as the built-in default of ``hbao-ref demo`` when no file is given, and by
the benchmarks (which need any size, e.g. 1600x1200 and 3840x2160). Rays are
cast through pixel centres (``docs/conventions.md``); depth is the planar eye
depth of the nearest hit, normals are the exact eye-space surface normals.
"""

from __future__ import annotations

import numpy as np

from ._errstate import own_errstate
from .camera import Camera

__all__ = ["sphere_scene"]


def _rays(cam: Camera):
    x = np.arange(cam.width) + 0.5
    y = np.arange(cam.height) + 0.5
    u, v = np.meshgrid((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy)
    return u, v


@own_errstate
def sphere_scene(width: int, height: int, *, fovy_deg: float = 60.0, sky_fraction: float = 0.0,
                 seed: int = 0):
    """A floor with a grid of spheres and boxes on it, a back wall, seen from above.

    Parameters
    ----------
    width, height : int
        Image size.
    fovy_deg : float
        Vertical field of view.
    sky_fraction : float in [0, 1)
        Approximate fraction of the frame that shows sky (background, depth
        ``+inf``): the wall is removed and the camera pitched up until that
        fraction of rows sees nothing.
    seed : int
        Placement of the objects.

    Returns
    -------
    depth : (H, W) float64
        Linear eye depth, ``+inf`` for sky.
    camera : Camera
    normals : (H, W, 3) float64
        Unit eye-space normals facing the camera (zeros for sky).
    """
    if not 0.0 <= sky_fraction < 1.0:
        raise ValueError(f"sky_fraction must lie in [0, 1), got {sky_fraction!r}")
    cam = Camera.perspective(fovy_deg, width, height)
    rng = np.random.default_rng(seed)
    u, v = _rays(cam)
    # World: y up, floor y = 0; camera at height 2.2 looking down `pitch` around the X axis.
    half = np.radians(fovy_deg) / 2
    pitch = -np.radians(25.0) if sky_fraction == 0 else (2 * sky_fraction - 1) * half + np.arctan(0.02)
    c, s = np.cos(pitch), np.sin(pitch)
    # eye ray (u, v, -1) -> world: rotate about X by pitch
    dx = u
    dy = v * c + s  # y' = y cos - z sin with z = -1
    dz = v * s - c  # z' = y sin + z cos with z = -1
    origin = np.array([0.0, 3.0, 3.0])
    t_best = np.full(u.shape, np.inf)
    n_best = np.zeros(u.shape + (3,))

    def consider(t, nx, ny, nz):
        nonlocal t_best
        better = (t > 1e-9) & (t < t_best)
        t_best = np.where(better, t, t_best)
        for k, comp in enumerate((nx, ny, nz)):
            n_best[..., k] = np.where(better, comp, n_best[..., k])

    with np.errstate(divide="ignore", invalid="ignore"):
        # floor y = 0, bounded to |x| < 30, -60 < z < 5
        t = -origin[1] / dy
        px, pz = origin[0] + t * dx, origin[2] + t * dz
        t = np.where((np.abs(px) < 30) & (pz > -60) & (pz < 5), t, np.inf)
        consider(t, 0 * t, 0 * t + 1, 0 * t)
        if sky_fraction == 0:
            t = (-25.0 - origin[2]) / dz  # back wall z = -25
            consider(t, 0 * t, 0 * t, 0 * t + 1)
        # spheres resting on the floor and boxes
        for _ in range(40):
            r = rng.uniform(0.3, 1.2)
            cx_, cz_ = rng.uniform(-8, 8), rng.uniform(-22, -3)
            C = np.array([cx_, r, cz_])
            oc = origin - C
            b = oc[0] * dx + oc[1] * dy + oc[2] * dz
            a = dx * dx + dy * dy + dz * dz
            cc = oc @ oc - r * r
            disc = b * b - a * cc
            t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
            hx, hy, hz = origin[0] + t * dx - C[0], origin[1] + t * dy - C[1], origin[2] + t * dz - C[2]
            consider(t, hx / r, hy / r, hz / r)
        for _ in range(15):
            lo = np.array([rng.uniform(-8, 7), 0.0, rng.uniform(-22, -4)])
            hi = lo + np.array([rng.uniform(0.4, 2.0), rng.uniform(0.3, 2.5), rng.uniform(0.4, 2.0)])
            D = (dx, dy, dz)
            tmin = np.full(u.shape, -np.inf)
            tmax = np.full(u.shape, np.inf)
            axis_min = np.zeros(u.shape, dtype=int)
            sign_min = np.zeros(u.shape)
            for k in range(3):
                t1 = (lo[k] - origin[k]) / D[k]
                t2 = (hi[k] - origin[k]) / D[k]
                tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
                upd = tn > tmin
                axis_min = np.where(upd, k, axis_min)
                sign_min = np.where(upd, np.where(t1 < t2, -1.0, 1.0), sign_min)
                tmin = np.maximum(tmin, tn)
                tmax = np.minimum(tmax, tf)
            t = np.where((tmin <= tmax) & (tmin > 0), tmin, np.inf)
            consider(t, np.where(axis_min == 0, sign_min, 0.0), np.where(axis_min == 1, sign_min, 0.0),
                     np.where(axis_min == 2, sign_min, 0.0))
    hit = np.isfinite(t_best)
    # world normal -> eye normal: inverse rotation about X by pitch
    nwx, nwy, nwz = n_best[..., 0], n_best[..., 1], n_best[..., 2]
    ne = np.stack([nwx, nwy * c + nwz * s, -nwy * s + nwz * c], axis=-1)
    # depth: the eye-space ray is (u, v, -1) * t, so planar depth is t
    depth = np.where(hit, t_best, np.inf)
    # face the camera
    P = np.stack([u * depth, v * depth, -depth], axis=-1)
    with np.errstate(invalid="ignore"):
        flip = np.sum(ne * P, axis=-1) > 0
    ne[flip] *= -1
    ne[~hit] = 0.0
    return depth, cam, ne
