"""The blur's geometry terms: a normal term and a range term against the centre's tangent plane.

Both are off by default (``BlurParams.normal_power = 0``, ``range_reference = "depth"``); then
:func:`geometry` returns ``None`` and the passes of :mod:`hbao_ref._blur_kernel` run the seed's
depth-only blur. The derivation, the sources (SVGF's normal weight, HBAO+'s depth slope) and the
measured costs: ``docs/blur.md``, "Geometry terms". Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np

from ._blur_inputs import normals_image
from .camera import Camera

__all__ = ["Geometry", "geometry"]

#: Smallest ``|A_p|`` of the plane term, ``A_p = n_p . dP/dd`` (see Geometry): below it the centre's
#: plane is seen edge-on and the depth it predicts is undefined; the sign is kept (0 counts as facing).
_MIN_PLANE_A = 1e-6


class Geometry:
    """Per-centre data of the geometry terms: the centre's normal and its plane coefficients.

    Normal term (``power > 0``): ``w *= max(0, n_p . n_q)^power``.

    Plane term (``plane``): the range term's ``z_q - z_p`` becomes the plane residual::

        e = (z_q - z_p) + z_q (hx ox + hy oy) + (gx ox + gy oy)

    with ``(ox, oy)`` the offset in full-resolution pixels from the centre to the position of the
    sample the tap reads. With ``P(x, y, d)`` the eye-space point of pixel position ``(x, y)`` at
    depth ``d`` (``camera.unproject``: ``X = (x - cx)(ax d + bx)``, ``Y = -(y - cy)(ay d + by)``,
    ``Z = -d``), ``n . P = d A(x, y) + B(x, y)``, both affine in ``(x, y)``, and ``e`` is
    ``n_p . (P_q - P_p) / A_p``: the tap's signed distance to the centre's plane over
    ``A_p = n_p . dP/dd``. Hence ``hx = n_x ax / A_p``, ``hy = -n_y ay / A_p``, ``gx = n_x bx / A_p``,
    ``gy = -n_y by / A_p`` (``g = 0`` for a perspective camera, ``h = 0`` for an orthographic one).
    A tap on the plane has ``e = 0`` exactly in exact arithmetic; the centre tap has ``e = 0``
    exactly. For a perspective camera ``e = (z_q - z_pred) z_p / z_pred``, ``z_pred`` the depth
    the plane predicts at the tap: the relative range term then reads ``(z_q - z_pred) / z_pred``.
    """

    def __init__(self, normals, camera, shape, valid, work, power, plane, n_offset):
        self.n = normals  # (nx, ny, nz) of the centres, or None without the normal term
        self.power = float(power)
        self.h = self.g = None
        self.slack = (0.0, 0.0)
        if plane:
            nx, ny, nz = (c.astype(np.float64) for c in normals)
            ax, bx, ay, by = camera.unproject_coefficients()
            h, w = shape
            x = np.arange(w, dtype=np.float64)[None, :] + 0.5
            y = np.arange(h, dtype=np.float64)[:, None] + 0.5
            a = nx * (x - camera.cx) * ax - ny * (y - camera.cy) * ay - nz
            a = np.where(np.abs(a) >= _MIN_PLANE_A, a, np.where(a > 0, _MIN_PLANE_A, -_MIN_PLANE_A))
            cx_, cy_ = (bx, by) if camera.ortho else (ax, ay)
            c = (np.where(valid, nx * cx_ / a, 0.0), np.where(valid, -ny * cy_ / a, 0.0))
            big = float(n_offset) * float(max(np.abs(c[0]).max(), np.abs(c[1]).max()))
            c = tuple(v.astype(work) for v in c)
            if camera.ortho:
                self.g, self.slack = c, (0.0, big)
            else:
                self.h, self.slack = c, (big, 0.0)
        self.plane = plane

    def view(self, index):
        out = Geometry.__new__(Geometry)
        out.power, out.plane, out.slack = self.power, self.plane, self.slack
        out.n = None if self.n is None else tuple(c[index] for c in self.n)
        out.h = None if self.h is None else tuple(c[index] for c in self.h)
        out.g = None if self.g is None else tuple(c[index] for c in self.g)
        return out


def geometry(p, normals, camera, valid, work, name="normals", n_offset=None):
    """The :class:`Geometry` of a call, or ``None`` when both terms are off (the seed's blur).

    ``n_offset``: a bound on ``|ox| + |oy|`` of every tap (default ``2 radius_px + 2``).
    """
    if not p.uses_normals:
        return None

    need = [f"normal_power={p.normal_power!r}"] if p.normal_power > 0 else []
    if p.range_reference == "plane":
        need.append("range_reference='plane'")
    if normals is None:
        raise ValueError(f"{name} is needed by BlurParams({', '.join(need)}): pass {name}=(H, W, 3) eye-space normals")
    if p.range_reference == "plane":
        if camera is None:
            raise ValueError("camera is needed by BlurParams(range_reference='plane'): pass camera=hbao_ref.Camera")
        if not isinstance(camera, Camera):
            raise ValueError(f"camera must be a hbao_ref.Camera, got {type(camera).__name__}")
        if camera.shape != valid.shape:
            raise ValueError(f"camera is for {camera.shape} images but the depth has shape {valid.shape}")
    n = normals_image(name, normals, valid, work)
    off = 2 * p.radius_px + 2 if n_offset is None else n_offset
    return Geometry(n, camera, valid.shape, valid, work, p.normal_power, p.range_reference == "plane", off)

