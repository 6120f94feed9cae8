"""Analytic test scenes: depth images computed from closed-form geometry, independently of src/."""

from __future__ import annotations

import numpy as np

from hbao_ref import Camera


def pixel_rays(cam: Camera):
    """Eye-space direction (X/d, Y/d) of every pixel centre for a perspective camera."""
    x = np.arange(cam.width) + 0.5
    y = np.arange(cam.height) + 0.5
    return np.meshgrid((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy)


def plane_depth(cam: Camera, normal, point):
    """Linear depth of the plane through ``point`` with ``normal`` (eye space), at every pixel centre.

    Perspective: the pixel ray is ``d * (u, v, -1)``; ``n . (d (u, v, -1) - p) = 0``.
    Orthographic: the point is ``(X, Y, -d)``; ``n . ((X, Y, -d) - p) = 0``.
    """
    n = np.asarray(normal, dtype=np.float64)
    p = np.asarray(point, dtype=np.float64)
    c = n @ p
    if cam.ortho:
        x = np.arange(cam.width) + 0.5
        y = np.arange(cam.height) + 0.5
        X, Y = np.meshgrid((x - cam.cx) / cam.fx, -(y - cam.cy) / cam.fy)
        return (n[0] * X + n[1] * Y - c) / n[2]
    u, v = pixel_rays(cam)
    return c / (n[0] * u + n[1] * v - n[2])


def tilted_normal(tilt_deg: float, azimuth_deg: float):
    """Unit normal tilted ``tilt_deg`` from the view axis (+Z), toward azimuth ``azimuth_deg`` in the XY plane."""
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    return np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)])


def random_scene(rng: np.random.Generator, H: int = 11, W: int = 13, ortho: bool = False, background: bool = True):
    """A small bumpy terrain with a depth step and (optionally) background pixels of every kind."""
    if ortho:
        cam = Camera.orthographic(rng.uniform(4, 8), W, H)
    else:
        cam = Camera.perspective(rng.uniform(40, 90), W, H)
    i, j = np.mgrid[0:H, 0:W]
    d = 3.0 + 0.3 * np.sin(0.7 * j + rng.uniform(0, 6)) * np.cos(0.5 * i) + 0.05 * rng.standard_normal((H, W))
    d += np.where(j > W // 2 + rng.integers(-2, 3), rng.uniform(0.3, 1.5), 0.0)  # a depth step
    d += 0.08 * i  # a floor receding upward in the picture
    if background:
        k = rng.choice(H * W, size=6, replace=False)
        d.flat[k] = [np.inf, np.nan, 0.0, -1.0, 45.0, -np.inf]  # 45 is background when background_depth <= 45
    return d, cam


def random_normals(rng, shape):
    n = rng.standard_normal(shape + (3,))
    n[..., 2] = np.abs(n[..., 2]) + 0.5
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
