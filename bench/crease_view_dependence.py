#!/usr/bin/env python
"""Converged HBAO on a floor-wall crease with nothing hidden: the model error that is not hidden geometry.

An infinite floor (z = 0, x > 0) meets an infinite wall (x = 0) and the camera
sees both faces, so the depth buffer holds all the geometry within R of every
floor point used here: pixels on the floor whose sampling disc lies inside
the image, at distance ``0.05 R < d < 0.9 R`` from the wall.  For those the
uniform-weighted accessibility has a closed form
(``hbao_ref.truth.wall_accessibility(d / R, weighting="uniform",
falloff="quadratic")``).  The script prints, for three views, converged HBAO
(bias 0, 256 directions) and the ray tracer (512 rays) against it::

    python bench/crease_view_dependence.py      # a few seconds

The ray tracer matches the closed form (to its noise); converged HBAO does
not, and the error grows as the floor is seen more obliquely.  That is
consistent with HBAO's slice weighting: its slices are planes through the
view vector, weighted uniformly in screen angle, which equals uniform solid
angle only when the normal faces the camera (``hbao_ref.truth``'s
docstring).  Part of it (the largest single-pixel errors, next to the crease)
may be the one-texel discretisation of the march.  Not separated here.
"""

import numpy as np

import hbao_ref
from hbao_ref import Camera
from hbao_ref.truth import raytraced_ao, wall_accessibility

R = 0.25
W, H = 320, 240
VIEWS = [("facing the wall, from above", [2.0, 0.0, 1.2]),
         ("45 deg to the wall", [1.5, 1.5, 0.8]),
         ("low, grazing the floor", [2.5, 0.6, 0.35])]


def quad(c, u, v):
    c, u, v = (np.asarray(x, float) for x in (c, u, v))
    p = [c - u - v, c + u - v, c + u + v, c - u + v]
    return np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]])


def look_at(eye, target):
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    return np.stack([r, np.cross(r, f), -f])  # rows: the eye axes in world coordinates


def main():
    from embreex import mesh_construction, rtcore_scene

    L = 50.0
    world = np.concatenate([quad([L, 0, 0], [L, 0, 0], [0, L, 0]),    # floor, x in (0, 2L)
                            quad([0, 0, L], [0, L, 0], [0, 0, L])])   # wall x = 0, z in (0, 2L)
    cam = Camera.perspective(fovy_deg=55, width=W, height=H)
    ii, jj = np.mgrid[0:H, 0:W]
    rays = np.stack([(jj + 0.5 - cam.cx) / cam.fx, -(ii + 0.5 - cam.cy) / cam.fy, -np.ones((H, W))], -1).reshape(-1, 3)
    print(f"R = {R}; error = estimate - closed form (uniform, quadratic); mean, RMS, max |error| over the pixels")
    print(f"{'view':30s} {'pixels':>6s} {'occlusion':>9s} | {'HBAO mean':>9s} {'RMS':>7s} {'max':>7s} | "
          f"{'ray-traced mean':>15s} {'RMS':>7s}")
    for name, eye in VIEWS:
        eye = np.asarray(eye, float)
        M = look_at(eye, [0.3, 0.0, 0.0])
        tri = (world - eye) @ M.T
        sc = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(sc, tri.astype(np.float32))
        hit = sc.run(np.zeros_like(rays, dtype=np.float32), rays.astype(np.float32), output=1)
        prim = hit["primID"]
        depth = np.where(prim >= 0, hit["tfar"], np.inf).reshape(H, W)
        n_world = np.where((prim < 2)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
        normals = (n_world @ M.T).reshape(H, W, 3)
        fg = np.isfinite(depth)
        P = cam.eye_positions(depth)
        x_world = ((P.reshape(-1, 3) @ M) + eye)[:, 0].reshape(H, W)
        rpx = np.where(fg, R * cam.fy / depth, 0)
        to_border = np.minimum.reduce([jj + 0.5, W - jj - 0.5, ii + 0.5, H - ii - 0.5])
        a = x_world / R
        sel = fg & (prim < 2).reshape(H, W) & (to_border > rpx + 2) & (a > 0.05) & (a < 0.9)
        pix = np.argwhere(sel)
        pix = pix[np.random.default_rng(0).choice(len(pix), min(400, len(pix)), replace=False)]
        conv = hbao_ref.converged_hbao(depth, cam, hbao_ref.HBAOParams(radius=R, angle_bias_deg=0.0),
                                       normals=normals, pixels=pix)
        rt, _ = raytraced_ao(tri, P[pix[:, 0], pix[:, 1]], normals[pix[:, 0], pix[:, 1]], radius=R,
                             falloff="quadratic", samples=512, replicas=8)
        closed = wall_accessibility(a[pix[:, 0], pix[:, 1]], weighting="uniform", falloff="quadratic")
        e, f = conv - closed, rt - closed
        print(f"{name:30s} {len(pix):6d} {np.mean(1 - closed):9.4f} | {e.mean():+9.4f} {np.sqrt(np.mean(e**2)):7.4f} "
              f"{np.abs(e).max():7.4f} | {f.mean():+15.4f} {np.sqrt(np.mean(f**2)):7.4f}")


if __name__ == "__main__":
    main()
