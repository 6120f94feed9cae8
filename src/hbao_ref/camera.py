"""The pinhole (or orthographic) camera: pixel centres + linear depth <-> eye space.

Every convention used here is defined once in ``docs/conventions.md``:

* images are indexed ``(row, col)``, row 0 at the top; the centre of pixel
  ``(i, j)`` is at ``x = j + 0.5``, ``y = i + 0.5`` (``x`` right, ``y`` down);
* eye space is right-handed, OpenGL style: camera at the origin looking down
  ``-Z``, ``+X`` right, ``+Y`` up;
* ``depth`` is linear eye depth ``d = -z_eye > 0``.

A camera is described by four numbers in pixels, ``fx, fy, cx, cy``:

* perspective:  ``x = cx + fx * X / d``,  ``y = cy - fy * Y / d``;
* orthographic: ``x = cx + fx * X``,      ``y = cy - fy * Y``
  (``fx``, ``fy`` are then pixels per eye-space unit).

Unprojection is the inverse; both forms are written as
``X = (x - cx) * (ax * d + bx)``, ``Y = -(y - cy) * (ay * d + by)`` with
``(ax, bx) = (1/fx, 0)`` for perspective and ``(0, 1/fx)`` for orthographic, so
the estimator needs no branch on the projection.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from ._compat import keyword_only_options
from ._errstate import own_errstate

from . import _validate as _v

__all__ = ["Camera"]


#: Largest image side: the estimator takes at most 2**31 - 1 pixels (estimator.prepare).
MAX_SIDE = 2**31 - 1
#: The range of focal lengths / scales ``fx``, ``fy`` (pixels, or pixels per unit): float64's
#: normal numbers, so that ``1 / fx`` (the unprojection's coefficient) is finite and normal too.
MIN_F, MAX_F = float(np.finfo(np.float64).tiny), 1.0 / float(np.finfo(np.float64).tiny)


def _positive_finite(name: str, value) -> float:
    return _v.number(name, value, lo=0.0, lo_open=True)


def _finite(name: str, value) -> float:
    return _v.number(name, value)


def _size(name: str, value) -> int:
    return _v.integer(name, value, lo=1, hi=MAX_SIDE)


def _focal(name: str, value) -> float:
    """A focal length or scale (pixels): finite and in float64's normal range, so 1 / value is too."""
    return _v.number(name, value, lo=MIN_F, hi=MAX_F)


def _derived(what: str, value: float, source: str) -> float:
    """A focal length computed from ``source`` (e.g. ``fovy_deg=...``), checked to be a usable one."""
    if not (math.isfinite(value) and MIN_F <= value <= MAX_F):
        raise ValueError(f"{source} gives {what} = {value!r} px, outside [{MIN_F:.3g}, {MAX_F:.3g}] "
                         f"(float64's normal range, so that 1/{what} is finite)")
    return value


@dataclass(frozen=True)
class Camera:
    """A perspective or orthographic camera for a ``height x width`` image.

    Build one with :meth:`perspective`, :meth:`from_intrinsics`,
    :meth:`from_projection` or :meth:`orthographic`. Conventions (frames, pixel
    centres, depth): ``docs/conventions.md``.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Perspective: focal lengths in pixels. Orthographic: pixels per
        eye-space unit.
    cx, cy : float
        Principal point in pixel coordinates (``x`` right, ``y`` down; the
        image centre is ``(width/2, height/2)``).
    ortho : bool
        True for an orthographic projection (keyword-only).

    >>> cam = Camera.perspective(60.0, 640, 480)
    >>> cam.shape, round(cam.fy, 3)  # (H, W); fy = (H/2) / tan(fovy/2)
    ((480, 640), 415.692)
    >>> x, y, d = cam.project(0.0, 0.0, -2.0)  # a point on the optical axis, 2 units ahead
    >>> float(x), float(y), float(d)  # lands on the image centre
    (320.0, 240.0, 2.0)
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    ortho: bool = field(default=False, kw_only=True)

    def __post_init__(self):
        object.__setattr__(self, "width", _size("width", self.width))
        object.__setattr__(self, "height", _size("height", self.height))
        object.__setattr__(self, "fx", _focal("fx", self.fx))
        object.__setattr__(self, "fy", _focal("fy", self.fy))
        object.__setattr__(self, "cx", _finite("cx", self.cx))
        object.__setattr__(self, "cy", _finite("cy", self.cy))
        object.__setattr__(self, "ortho", _v.boolean("ortho", self.ortho))

    # ------------------------------------------------------------------ builders
    @classmethod
    def perspective(cls, fovy_deg: float, width: int, height: int, *, aspect: float | None = None) -> "Camera":
        """Symmetric perspective camera (the seed's fovy + aspect ratio).

        ``fy = (height / 2) / tan(fovy / 2)``; ``fx = fy * (width / height) / aspect``,
        so with the default ``aspect = width / height`` pixels are square.
        ``fovy_deg`` must lie in (0, 180).
        """
        fovy = _finite("fovy_deg", fovy_deg)
        if not 0.0 < fovy < 180.0:
            raise ValueError(f"fovy_deg must lie in (0, 180), got {fovy_deg!r}")
        width = _size("width", width)
        height = _size("height", height)
        if aspect is None:
            aspect = width / height
        aspect = _positive_finite("aspect", aspect)
        # tan(fovy / 2) is 0 for a subnormal fovy (5e-324 rad/2 rounds to 0) and tiny near it: check
        # the focal lengths it gives, not only the angle (Python floats overflow to inf silently).
        t = math.tan(math.radians(fovy) / 2.0)
        fy = _derived("fy", (height / 2.0) / t if t > 0 else math.inf, f"fovy_deg={fovy_deg!r}")
        fx = _derived("fx", fy * (width / height) / aspect, f"fovy_deg={fovy_deg!r} with aspect={aspect!r}")
        return cls(width, height, fx, fy, width / 2.0, height / 2.0, ortho=False)

    @classmethod
    def from_intrinsics(cls, fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> "Camera":
        """Perspective camera from pixel intrinsics (OpenCV-style numbers).

        ``cx, cy`` are in this package's pixel coordinates, where the centre of
        pixel ``(i, j)`` is ``(j + 0.5, i + 0.5)``; an OpenCV principal point
        (pixel centres at integers) converts as ``cx = cx_cv + 0.5``.
        """
        return cls(width, height, fx, fy, cx, cy, ortho=False)

    @classmethod
    def orthographic(cls, view_height: float, width: int, height: int, *, view_width: float | None = None) -> "Camera":
        """Orthographic camera showing ``view_height`` eye-space units vertically.

        ``view_width`` defaults to ``view_height * width / height`` (square pixels).
        The view is centred on the optical axis.
        """
        vh = _positive_finite("view_height", view_height)
        width = _size("width", width)
        height = _size("height", height)
        vw = vh * width / height if view_width is None else _positive_finite("view_width", view_width)
        src = f"view_height={view_height!r}" if view_width is None else f"view_width={view_width!r}"
        fx = _derived("fx", width / vw if vw > 0 else math.inf, src)
        fy = _derived("fy", height / vh, f"view_height={view_height!r}")
        return cls(width, height, fx, fy, width / 2.0, height / 2.0, ortho=True)

    @classmethod
    def from_projection(cls, matrix, width: int, height: int) -> "Camera":
        """Camera from a 4x4 OpenGL projection matrix (row-major, acting on column vectors).

        Perspective matrices (last row ``(0, 0, -1, 0)``), off-centre ones
        included, and orthographic matrices (last row ``(0, 0, 0, 1)``) are
        accepted; shear terms (``P[0,1]``, ``P[1,0]``) are not.
        """
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise ValueError(f"projection must be a finite 4x4 matrix, got shape {m.shape}")
        width = _size("width", width)
        height = _size("height", height)
        if abs(m[0, 1]) > 1e-12 or abs(m[1, 0]) > 1e-12:
            raise ValueError("projection has a shear term (P[0,1] or P[1,0] != 0), which is not supported")
        last = m[3]
        p = m.tolist()  # Python floats: products overflow to inf without a NumPy warning, then are checked

        def make(fx, fy, cx, cy, ortho):
            try:
                return cls(width, height, fx, fy, cx, cy, ortho=ortho)
            except ValueError as e:
                raise ValueError(f"projection: {e} (from the matrix and the {width}x{height} size)") from None

        if np.allclose(last, [0, 0, -1, 0], atol=1e-12):
            # x_ndc = P00 X/d - P02, y_ndc = P11 Y/d - P12  (d = -Z)
            return make(width * p[0][0] / 2.0, height * p[1][1] / 2.0, width * (1.0 - p[0][2]) / 2.0,
                        height * (1.0 + p[1][2]) / 2.0, False)
        if np.allclose(last, [0, 0, 0, 1], atol=1e-12):
            # x_ndc = P00 X + P03, y_ndc = P11 Y + P13
            return make(width * p[0][0] / 2.0, height * p[1][1] / 2.0, width * (1.0 + p[0][3]) / 2.0,
                        height * (1.0 - p[1][3]) / 2.0, True)
        raise ValueError(
            "projection's last row must be (0, 0, -1, 0) (perspective) or (0, 0, 0, 1) (orthographic), "
            f"got {last.tolist()}"
        )

    # ------------------------------------------------------------------ derived
    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``: the shape of the images this camera sees."""
        return (self.height, self.width)

    def unproject_coefficients(self):
        """``(ax, bx, ay, by)`` with ``X = (x - cx)(ax d + bx)``, ``Y = -(y - cy)(ay d + by)``."""
        if self.ortho:
            return 0.0, 1.0 / self.fx, 0.0, 1.0 / self.fy
        return 1.0 / self.fx, 0.0, 1.0 / self.fy, 0.0

    @keyword_only_options
    @own_errstate
    def projection_matrix(self, *, near: float = 0.1, far: float = 1000.0) -> np.ndarray:
        """The 4x4 OpenGL projection matrix (row-major) of this camera for the given near/far."""
        n = _positive_finite("near", near)
        f = _positive_finite("far", far)
        if not f > n:
            raise ValueError(f"far must be > near, got near={near}, far={far}")
        w, h = self.width, self.height
        # The entries below overflow only for planes near DBL_MAX (2 f n, f + n) or a scale near it
        # (2 fx / w): refuse those rather than return an infinite matrix.
        if not (math.isfinite(2.0 * f * n) and math.isfinite(f + n) and math.isfinite(2.0 * max(self.fx, self.fy))):
            raise ValueError(f"near={near!r}, far={far!r}: the projection matrix of these planes overflows float64")
        m = np.zeros((4, 4))
        m[0, 0] = 2.0 * self.fx / w
        m[1, 1] = 2.0 * self.fy / h
        if self.ortho:
            m[0, 3] = 2.0 * self.cx / w - 1.0
            m[1, 3] = 1.0 - 2.0 * self.cy / h
            m[2, 2] = -2.0 / (f - n)
            m[2, 3] = -(f + n) / (f - n)
            m[3, 3] = 1.0
        else:
            m[0, 2] = 1.0 - 2.0 * self.cx / w
            m[1, 2] = 2.0 * self.cy / h - 1.0
            m[2, 2] = -(f + n) / (f - n)
            m[2, 3] = -2.0 * f * n / (f - n)
            m[3, 2] = -1.0
        return m

    # ------------------------------------------------------------------ mapping
    @keyword_only_options
    @own_errstate
    def pixel_centers(self, *, dtype=np.float64):
        """``(x, y)`` pixel-centre coordinates, each ``(H, W)``: ``x = j + 0.5``, ``y = i + 0.5``."""
        xs = (np.arange(self.width, dtype=np.float64) + 0.5).astype(dtype)
        ys = (np.arange(self.height, dtype=np.float64) + 0.5).astype(dtype)
        return np.broadcast_to(xs[None, :], self.shape), np.broadcast_to(ys[:, None], self.shape)

    @own_errstate
    def unproject(self, x, y, depth):
        """Eye-space ``(X, Y, Z)`` of pixel coordinates ``(x, y)`` at linear depth ``depth``.

        Arrays broadcast; ``Z = -depth``. See ``docs/conventions.md``.
        """
        ax, bx, ay, by = self.unproject_coefficients()
        x = np.asarray(x)
        y = np.asarray(y)
        d = np.asarray(depth)
        X = (x - self.cx) * (ax * d + bx)
        Y = -(y - self.cy) * (ay * d + by)
        return X, Y, -d

    @keyword_only_options
    @own_errstate
    def eye_positions(self, depth, *, dtype=np.float64) -> np.ndarray:
        """``(H, W, 3)`` eye-space positions of every pixel centre of a depth image.

        Non-finite or non-positive depth gives non-finite or meaningless
        positions; the estimator masks such background pixels itself.
        """
        depth = np.asarray(depth)
        if depth.shape != self.shape:
            raise ValueError(f"depth has shape {depth.shape}, camera expects {self.shape}")
        xs, ys = self.pixel_centers(dtype=np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            X, Y, Z = self.unproject(xs, ys, depth.astype(np.float64))
        return np.stack([X, Y, Z], axis=-1).astype(dtype)

    @own_errstate
    def project(self, X, Y, Z):
        """Pixel coordinates ``(x, y)`` and linear depth of eye-space points (``Z < 0`` in front)."""
        X = np.asarray(X, dtype=np.float64)
        Y = np.asarray(Y, dtype=np.float64)
        d = -np.asarray(Z, dtype=np.float64)
        if self.ortho:
            return self.cx + self.fx * X, self.cy - self.fy * Y, d
        return self.cx + self.fx * X / d, self.cy - self.fy * Y / d, d

    @own_errstate
    def radius_to_pixels(self, radius: float, depth):
        """Projected radius in pixels of an eye-space radius at linear depth ``depth``.

        The seed's circle approximation: perspective ``R_px = R * fy / d``
        (``fy = (H/2) / tan(fovy/2)``, i.e. ``R * f_y * (H/2) / d`` with
        ``f_y = 1/tan(fovy/2)``); orthographic ``R_px = R * fy``.

        Deprecated (removed in the next release): :func:`hbao_ref.estimator.prepare`
        computes the projected radius (``Prepared.radius_px``, with the estimator's caps).
        """
        import warnings

        warnings.warn("Camera.radius_to_pixels is deprecated and removed in the next release: use "
                      "hbao_ref.estimator.prepare(...).radius_px", DeprecationWarning, stacklevel=3)  # past own_errstate
        d = np.asarray(depth)
        if self.ortho:
            return np.full(d.shape, radius * self.fy) if d.ndim else radius * self.fy
        return radius * self.fy / d

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "ortho": self.ortho,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        """Inverse of :meth:`to_dict` (the intrinsics form). Camera *files* are read by ``hbao_ref.io``."""
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise ValueError(f"camera dict is missing {', '.join(missing)}")
        return cls(d["width"], d["height"], d["fx"], d["fy"], d["cx"], d["cy"], ortho=d.get("ortho", False))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str) -> "Camera":
        return cls.from_dict(json.loads(text))
