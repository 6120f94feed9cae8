"""Cross bilateral blur of an AO image and joint bilateral upsampling of half-resolution AO.

The seed, "Filtering and resolution" (docs/algorithm.md, "Blur"):

* **Cross bilateral filter** [Petschnigg et al. 04, Eisemann & Durand 04]: the
  AO image is blurred with a Gaussian whose weights also depend on eye depth,
  so that the blur does not cross depth edges. "Strictly it is not separable,
  but it is applied in X and then in Y." :func:`cross_bilateral_blur` gives both
  the seed's separable X-then-Y pass (``separable=True``) and the exact 2-D
  filter it approximates (``separable=False``).
* **Half-resolution AO** [Kopf et al. 07, joint bilateral upsampling]: AO is
  computed at half resolution from a half-resolution depth image; the blur
  still runs at full resolution and reads full-resolution eye depth, which stops
  AO bleeding across edges. :func:`bilateral_upsample_blur` does that; it lives in
  :mod:`hbao_ref.upsample` and is re-exported here.

Weights (``w`` for output pixel ``p`` and tap ``q``)::

    w(p, q) = exp(-|x_q - x_p|^2 / (2 sigma_s^2)) * exp(-(z_q - z_p)^2 / (2 sigma_r(p)^2))

with ``|x_q - x_p|`` in full-resolution pixels, ``z`` linear eye depth,
``sigma_r(p) = sigma_range * z_p`` (``range_mode="relative"``, scale invariant)
or ``sigma_range`` (``"absolute"``, depth units), and the weights normalised to
sum 1 over the taps. ``sigma_range = inf`` switches the range term off (a plain
Gaussian). Pixel, depth and background conventions: ``docs/conventions.md``.
Design notes and measured numbers: ``docs/blur.md``.

Implementation: vectorised NumPy; Python loops run over kernel offsets only
(``2 r + 1`` per separable pass, ``(2 r + 1)^2`` for the exact filter), never
over pixels. A slow per-pixel loop version of every path lives in
``tests/reference/blur.py`` and ``tests/test_blur.py`` holds these functions equal to it.

References
----------
Petschnigg, G., et al. (2004). Digital photography with flash and no-flash image pairs. SIGGRAPH.
Eisemann, E., & Durand, F. (2004). Flash photography enhancement via intrinsic relighting. SIGGRAPH.
Kopf, J., Cohen, M. F., Lischinski, D., & Uyttendaele, M. (2007). Joint bilateral upsampling. SIGGRAPH.
Bavoil, L., Sainz, M., & Dimitrov, R. (2008). Image-space horizon-based ambient occlusion. SIGGRAPH talks.
Dammertz, H., Sewtz, D., Hanika, J., & Lensch, H. P. A. (2010). Edge-avoiding a-trous wavelet transform
for fast global illumination filtering. HPG.
Schied, C., et al. (2017). Spatiotemporal variance-guided filtering. HPG (SVGF).
NVIDIA HBAO+ (NVIDIAGameWorks/HBAOPlus), src/shaders/src/Blur_Common.hlsl: the depth-slope blur.

Geometry terms (issue 15, off by default; ``docs/blur.md``): a normal term
``max(0, n_p . n_q)^p`` and a range term measured against the centre pixel's tangent plane
instead of its depth (``BlurParams.normal_power``, ``BlurParams.range_reference``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from ._errstate import own_errstate
from .parallel import resolve_workers, run_parallel
from ._validate import number as _number
from ._validate import real_image, working_dtype
from .params import BlurParams

__all__ = [
    "cross_bilateral_blur",
    "bilateral_upsample_blur",
    "half_resolution_shape",
    "sigma_range_from_sharpness",
    "sigma_spatial_from_blur_falloff",
]

# |dz| * k, with k = 1 / (sqrt(2) sigma_r), beyond which the range weight exp(-t^2) is exactly 0 in
# float32 and in float64 (exp(-1600) underflows in both: float64 reaches its smallest subnormal at
# exp(-745)). Clamping t to this bound therefore changes no weight; it only keeps t^2 finite.
_T_MAX = 40.0

# --------------------------------------------------------------------------------------------------
# Parameter helpers


@own_errstate
def sigma_range_from_sharpness(sharpness) -> float:
    """Absolute range sigma equivalent to the ``Sharpness`` of HBAO+/scanberg/gl_ssao blurs.

    Those ports weigh a tap by ``w = exp2(-r^2 * BlurFalloff - (Sharpness * dz)^2)`` with ``dz``
    the eye-depth difference to the centre. The range factor maps exactly onto ours::

        exp2(-(s dz)^2) = exp(-ln(2) s^2 dz^2) = exp(-dz^2 / (2 sigma^2))
        =>  sigma = 1 / (s * sqrt(2 ln 2))

    Use the result with ``range_mode="absolute"`` (it is in the depth units the port's ``dz`` is
    in; gl_ssao uploads ``Sharpness = blurSharpness / meters2viewspace``, so pass that quotient).

    Parameters
    ----------
    sharpness : float
        The shader's ``Sharpness`` (> 0, per depth unit); ``0`` turns the range term off there,
        which here is ``sigma_range = inf`` and is what is returned for ``0``.

    Returns
    -------
    float
        ``sigma_range`` in depth units (``inf`` for ``sharpness == 0``).

    Raises
    ------
    ValueError
        If ``sharpness`` is negative or not finite.

    Examples
    --------
    >>> import math
    >>> from hbao_ref import sigma_range_from_sharpness
    >>> s, dz = 4.0, 0.3
    >>> sigma = sigma_range_from_sharpness(s)
    >>> math.isclose(2.0 ** -((s * dz) ** 2), math.exp(-dz**2 / (2 * sigma**2)))   # the shader's weight
    True

    Conventions: ``docs/conventions.md``.
    """
    s = _number("sharpness", sharpness, lo=0.0)
    if s == 0.0:
        return math.inf
    return 1.0 / (s * math.sqrt(2.0 * math.log(2.0)))


@own_errstate
def sigma_spatial_from_blur_falloff(blur_falloff) -> float:
    """Spatial sigma (pixels) equivalent to the ``BlurFalloff`` of HBAO+/scanberg/gl_ssao blurs.

    Those ports use ``exp2(-r^2 * BlurFalloff)`` with ``BlurFalloff = 1 / (2 sigma_b^2)``; since
    ``exp2(-r^2 f) = exp(-r^2 / (2 sigma^2))`` with ``sigma = 1 / sqrt(2 f ln 2) = sigma_b / sqrt(ln 2)``,
    their kernel is ``1 / sqrt(ln 2) = 1.2011`` times wider than a natural Gaussian with the same
    ``sigma_b``. (``BlurParams``' default ``(radius_px + 1) / 2`` is HBAO+'s ``sigma_b`` used in a
    natural Gaussian, i.e. a slightly narrower kernel than HBAO+'s; see ``docs/blur.md``.)

    Parameters
    ----------
    blur_falloff : float
        The shader's ``BlurFalloff`` (> 0, per pixel squared).

    Returns
    -------
    float
        ``sigma_spatial`` in pixels.

    Examples
    --------
    >>> import math
    >>> from hbao_ref.blur import sigma_spatial_from_blur_falloff
    >>> f, r = 0.05, 3.0
    >>> sigma = sigma_spatial_from_blur_falloff(f)
    >>> math.isclose(2.0 ** (-r * r * f), math.exp(-r * r / (2 * sigma**2)))
    True

    Conventions: ``docs/conventions.md``.
    """
    f = _number("blur_falloff", blur_falloff, lo=0.0, lo_open=True)
    return 1.0 / math.sqrt(2.0 * f * math.log(2.0))


def half_resolution_shape(shape) -> tuple[int, int]:
    """Shape of the half-resolution image of a full image of shape ``(H, W)``: ``(ceil(H/2), ceil(W/2))``.

    Half-resolution pixel ``(a, b)`` covers full-resolution pixels ``2a..2a+1`` x ``2b..2b+1``
    (clipped to the image: for an odd size the last half-resolution row/column covers a single
    full-resolution row/column). See :func:`bilateral_upsample_blur` for where its centre lies.

    Examples
    --------
    >>> from hbao_ref import half_resolution_shape
    >>> half_resolution_shape((1200, 1600)), half_resolution_shape((5, 7))
    ((600, 800), (3, 4))

    Conventions: ``docs/conventions.md``.
    """
    try:
        h, w = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be a pair (H, W), got {shape!r}") from None
    if h < 1 or w < 1:
        raise ValueError(f"shape must be positive, got {shape!r}")
    return ((h + 1) // 2, (w + 1) // 2)


def _options(params, deprecated, background_depth):
    """The validated ``BlurParams`` and background depth of a call.

    ``deprecated`` holds the pre-0.2 keyword form (the fields of ``BlurParams`` as keywords): it is
    accepted for one release, with a ``DeprecationWarning``, and only without ``params``.
    """
    if deprecated:
        names = {f.name for f in dataclasses.fields(BlurParams)}
        unknown = sorted(set(deprecated) - names)
        if unknown:
            raise TypeError(f"unexpected keyword argument(s) {', '.join(unknown)}")
        if params is not None:
            raise ValueError(f"give the blur's settings in params (a BlurParams), not also as keywords: "
                             f"{', '.join(sorted(deprecated))}")
        warnings.warn("passing the blur's settings as keywords is deprecated: pass "
                      f"params=BlurParams({', '.join(f'{k}=...' for k in sorted(deprecated))})",
                      DeprecationWarning, stacklevel=3)
        params = BlurParams(**deprecated)
    elif params is None:
        params = BlurParams()
    if not isinstance(params, BlurParams):
        raise ValueError(f"params must be a BlurParams or None, got {type(params).__name__}")
    return params, _number("background_depth", background_depth, lo=0.0, lo_open=True, allow_inf=True)


def _working_dtype(ao_dtype, dtype) -> np.dtype:
    return working_dtype(ao_dtype, dtype)


def _real_2d(name, x):
    return real_image(name, x, 2)


def _depth_image(name, x, work, background_depth):
    """Depth in the working dtype, background replaced by 0, and the validity mask.

    Background (``docs/conventions.md``) is decided on the depth *in the working dtype*: a finite
    float64 depth beyond float32's range is infinite in float32 and so background there. The
    conversion is done without cast-overflow warnings.
    """
    a = real_image(name, x, 2, allow_bool=False)
    big = float(np.finfo(work).max)  # a Python float: comparing 1e300 with a float32 scalar casts it
    if a.dtype.kind == "f" and np.finfo(a.dtype).max > big:
        over = np.abs(a) > big  # NaN compares False
        if over.any():
            a = np.where(over, np.copysign(np.inf, a), a)
    z = a.astype(work)
    valid = np.isfinite(z) & (z > 0)
    if background_depth <= big:
        valid &= z < np.float64(background_depth)  # compared in float64: exact for either dtype
    z = np.where(valid, z, work.type(0))
    return z, valid


def _ao_image(name, x, valid, work):
    """AO clipped to [0, 1] in the working dtype, 0 at background pixels (whose AO is never read)."""
    a = _real_2d(name, x)
    if a.dtype.kind != "f":
        a = a.astype(np.float64)
    if a.shape != valid.shape:
        raise ValueError(f"{name} has shape {a.shape} but its depth has shape {valid.shape}")
    bad = ~np.isfinite(a) & valid
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite where depth is valid; {name}[{i}, {j}] = {a[i, j]!r}")
    a = np.where(valid, np.clip(np.where(valid, a, 0), 0, 1), 0)
    return a.astype(work)


class _Range:
    """Per-centre coefficients of the range term ``exp(-t^2)``, ``t = (z_q - z_p) * k(p)``.

    ``k = 1 / (sqrt(2) sigma_r)``. ``sigma_r`` is clamped to ``[tiny, max / 1000]`` of the working
    dtype (only absurd inputs reach the clamp) so that ``k`` and ``clip = _T_MAX / k`` are finite;
    ``k = 0`` at background centres (their output is overwritten). When ``zmax * kmax`` (a bound on
    ``|t|``) is small enough that ``t^2`` cannot overflow, ``clip`` is ``None`` (the fast path);
    otherwise ``dz`` is clamped to ``[-clip, clip]`` first, which changes no weight (see _T_MAX).
    """

    def __init__(self, zc, valid, sigma_range, mode, work, zmax, slack=None):
        fi = np.finfo(work)
        lo, hi = float(fi.tiny), float(fi.max) / 1e3
        if mode == "absolute":
            s = min(max(float(sigma_range), lo), hi)
            k = np.asarray(1.0 / (math.sqrt(2.0) * s), dtype=work)
            kmax = float(k)
        else:
            z64 = zc.astype(np.float64)
            if sigma_range > 1.0:
                z64 = np.minimum(z64, hi / sigma_range)
            sr = np.clip(z64 * sigma_range, lo, hi)
            k = np.where(valid, 1.0 / (math.sqrt(2.0) * sr), 0.0).astype(work)
            kmax = float(k.max())
        self.k = k
        bound = float(zmax) * kmax  # |t| <= |dz| k <= zmax * kmax (all depths used lie in [0, zmax])
        if slack is not None:  # the plane residual (_Geometry): |e| <= zmax (1 + h_max o_max) + g_max o_max
            hs, gs = slack
            bound = (float(zmax) * (1.0 + hs) + gs) * kmax
        if bound * bound < float(fi.max) / 4:
            self.clip = self.neg_clip = None
        else:
            with_k = np.where(k > 0, k, 1).astype(work)
            self.clip = (np.asarray(_T_MAX, dtype=work) / with_k).astype(work)
            self.neg_clip = -self.clip

    def view(self, index):
        """The coefficients of a sub-grid ``zc[index]`` (used by the half-resolution classes)."""
        out = _Range.__new__(_Range)
        out.k = self.k if self.k.ndim == 0 else self.k[index]
        if self.clip is None:
            out.clip = out.neg_clip = None
        else:
            out.clip = self.clip if self.clip.ndim == 0 else self.clip[index]
            out.neg_clip = -out.clip
        return out


# --------------------------------------------------------------------------------------------------
# The geometry terms (issue 15): a normal term and a plane-referenced range term

#: Smallest ``|A_p|`` of the plane term, ``A_p = n_p . dP/dd`` (see _Geometry): below it the centre's
#: plane is seen edge-on and the depth it predicts is undefined; the sign is kept (0 counts as facing).
_MIN_PLANE_A = 1e-6


def _normals_image(name, x, valid, work):
    """Unit normals ``(nx, ny, nz)`` (each ``(H, W)`` in the working dtype), 0 at background pixels.

    Normalised in float64 first; a valid pixel's normal must be finite and at least 1e-6 long.
    """
    a = real_image(name, x, 3, allow_bool=False)
    if a.shape != valid.shape + (3,):
        raise ValueError(f"{name} must have shape {valid.shape + (3,)} (H, W, 3) to match the depth, got {a.shape}")
    n = a.astype(np.float64)
    length = np.sqrt(np.sum(np.where(valid[..., None], n, 0.0) ** 2, axis=-1))
    bad = valid & ~(np.isfinite(length) & (length >= 1e-6))
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite and non-zero where depth is valid; {name}[{i}, {j}] = "
                         f"{a[i, j].tolist()!r}")
    n = np.where(valid[..., None], n / np.where(valid, length, 1.0)[..., None], 0.0)
    return tuple(np.ascontiguousarray(n[..., c]).astype(work) for c in range(3))


class _Geometry:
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
        out = _Geometry.__new__(_Geometry)
        out.power, out.plane, out.slack = self.power, self.plane, self.slack
        out.n = None if self.n is None else tuple(c[index] for c in self.n)
        out.h = None if self.h is None else tuple(c[index] for c in self.h)
        out.g = None if self.g is None else tuple(c[index] for c in self.g)
        return out


def _geometry(p, normals, camera, valid, work, name="normals", n_offset=None):
    """The :class:`_Geometry` of a call, or ``None`` when both terms are off (the seed's blur).

    ``n_offset``: a bound on ``|ox| + |oy|`` of every tap (default ``2 radius_px + 2``).
    """
    if not p.uses_normals:
        return None
    from .camera import Camera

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
    n = _normals_image(name, normals, valid, work)
    off = 2 * p.radius_px + 2 if n_offset is None else n_offset
    return _Geometry(n, camera, valid.shape, valid, work, p.normal_power, p.range_reference == "plane", off)


def _clamped_offsets(n, k):
    """Offset from each index ``i`` of an axis of ``n`` to the sample that tap ``i + k`` reads (border clamped)."""
    i = np.arange(n)
    return (np.clip(i + k, 0, n - 1) - i).astype(np.float64)


# --------------------------------------------------------------------------------------------------
# The accumulation kernel shared by every path


def _rows(x, r0, r1):
    """Rows ``r0:r1`` of an array aligned with the output grid (scalars and single rows broadcast)."""
    if np.ndim(x) == 0 or x.shape[0] == 1:
        return x
    return x[r0:r1]


# Output elements per block of rows (all taps of a block run before the next block): the working
# set stays cache-resident while the Python overhead per block stays small. 2^16 measured fastest of
# 2^12..2^21 on the development machine, 1.1-1.5x faster than whole-image passes (docs/blur.md).
_BLOCK = 1 << 16


class _Block:
    """One block of output rows ``r0:r1`` of :func:`_accumulate`: its scratch rows (``w`` and
    ``spares`` more), its views of ``num`` and ``den``, and the centre's depth and range constants
    cut to its rows."""

    def __init__(self, r0, r1, num, den, zc, rng, work, spares):
        self.r0, self.r1 = r0, r1
        self.w = np.empty((r1 - r0, num.shape[1]), dtype=work)
        self.tmp = tuple(np.empty_like(self.w) for _ in range(spares))
        self.nu, self.de = num[r0:r1], den[r0:r1]
        self.zc = _rows(zc, r0, r1)
        self.rng = rng
        if rng is not None:
            self.k = _rows(rng.k, r0, r1)
            if rng.clip is not None:
                self.lo, self.hi = _rows(rng.neg_clip, r0, r1), _rows(rng.clip, r0, r1)

    def rows(self, x):
        return _rows(x, self.r0, self.r1)

    def weight(self, ln_s):
        """``w = exp(ln_s - (k clip(w))^2)``, ``w`` holding the tap's depth residual on entry; or
        ``exp(ln_s)`` without a range term."""
        w = self.w
        if self.rng is None:
            w[...] = np.exp(ln_s)
            return
        if self.rng.clip is not None:
            np.clip(w, self.lo, self.hi, out=w)
        np.multiply(w, self.k, out=w)
        np.multiply(w, w, out=w)
        np.subtract(ln_s, w, out=w)
        np.exp(w, out=w)

    def add(self, a_q, b_q):
        """``num += w A_q``, ``den += w B_q`` over the block's rows."""
        tmp = self.tmp[0]
        np.multiply(self.w, a_q[self.r0:self.r1], out=tmp)
        self.nu += tmp
        np.multiply(self.w, b_q[self.r0:self.r1], out=tmp)
        self.de += tmp


def _blocks(run, shape, zc, rng, work, workers, spares=1):
    """``(num, den)``, zero, filled by ``run(block)`` for every :class:`_Block` of rows of ``shape``.

    Blocks of rows are independent (they write disjoint rows of num and den), so they run in
    threads (hbao_ref.parallel) and the result does not depend on the number of workers.
    """
    h, w_ = shape
    num = np.zeros(shape, dtype=work)
    den = np.zeros(shape, dtype=work)
    step = max(1, _BLOCK // w_)
    run_parallel(lambda r0: run(_Block(r0, min(r0 + step, h), num, den, zc, rng, work, spares)),
                 range(0, h, step), resolve_workers(workers))
    return num, den


def _accumulate(taps, zc, rng, shape, work, geo=None, workers=None):
    """``num = sum_q w A_q``, ``den = sum_q w B_q`` with ``w = exp(ln_s - t^2)`` (or ``exp(ln_s)``).

    ``taps`` yields ``(ln_s, A_q, B_q, z_q)``: the log spatial weight (scalar or array), the tap's
    value and weight multipliers (``A = ao * valid``, ``B = valid`` for a plain pass) and its depth,
    each already aligned with the output grid (a slice of a padded array). The image is processed
    in blocks of rows, all taps of one block at a time. With ``geo`` (a :class:`_Geometry`) each tap
    also carries ``((ox, oy), (nx_q, ny_q, nz_q))``: its offset to the sample read (scalars or
    arrays broadcasting to the grid) and that sample's normal; ``t`` then uses the plane residual
    and ``w`` is multiplied by the normal term (see _Geometry).
    """
    if geo is not None:
        return _accumulate_geometry(taps, zc, rng, shape, work, geo, workers)
    taps = list(taps)

    def run(b):
        for ln_s, a_q, b_q, z_q in taps:
            if rng is not None:
                np.subtract(z_q[b.r0:b.r1], b.zc, out=b.w)
            b.weight(b.rows(ln_s))
            b.add(a_q, b_q)

    return _blocks(run, shape, zc, rng, work, workers)


def _accumulate_geometry(taps, zc, rng, shape, work, geo, workers=None):
    """:func:`_accumulate` with the geometry terms (kept apart so that the seed's blur runs unchanged)."""
    taps = list(taps)
    plane = rng is not None and geo.plane
    power = geo.power

    def zero(o):
        return np.ndim(o) == 0 and float(o) == 0.0

    def run(b):
        w, (tmp, tmp2) = b.w, b.tmp
        if plane:
            coef = geo.h if geo.h is not None else geo.g
            cx, cy = (b.rows(c) for c in coef)
        if power > 0:
            ncx, ncy, ncz = (b.rows(c) for c in geo.n)
        for ln_s, a_q, b_q, z_q, (ox, oy), n_q in taps:
            ln_s = b.rows(ln_s)
            zq = z_q[b.r0:b.r1]
            if rng is not None:
                np.subtract(zq, b.zc, out=w)
                if plane and not (zero(ox) and zero(oy)):
                    # e = dz + z_q (hx ox + hy oy)  (perspective)  or  dz + gx ox + gy oy  (orthographic)
                    with np.errstate(over="ignore"):  # only reached by absurd depths; then clipped below
                        first = True
                        for c, o in ((cx, ox), (cy, oy)):
                            if zero(o):
                                continue
                            o = b.rows(o)
                            if first:
                                np.multiply(c, o, out=tmp)
                                first = False
                            else:
                                np.multiply(c, o, out=tmp2)
                                tmp += tmp2
                        if geo.h is not None:
                            tmp *= zq
                        w += tmp
            b.weight(ln_s)
            if power > 0:
                nqx, nqy, nqz = (c[b.r0:b.r1] for c in n_q)
                np.multiply(ncx, nqx, out=tmp)
                np.multiply(ncy, nqy, out=tmp2)
                tmp += tmp2
                np.multiply(ncz, nqz, out=tmp2)
                tmp += tmp2
                np.clip(tmp, 0, 1, out=tmp)
                w *= _power(tmp, power, tmp2)
            b.add(a_q, b_q)

    return _blocks(run, shape, zc, rng, work, workers, spares=2)


def _power(x, p, spare):
    """``x ** p`` for ``x`` in [0, 1], overwriting ``x`` (and ``spare``): binary exponentiation for an
    integral ``p`` (a few multiplies; ``np.power`` costs about as much as the rest of a tap), else
    ``np.power``."""
    if p != int(p):
        return np.power(x, p, out=x)
    e, have = int(p), False
    while e:
        if e & 1:
            if have:
                np.multiply(spare, x, out=spare)
            else:
                spare[...] = x
                have = True
        e >>= 1
        if e:
            np.multiply(x, x, out=x)
    return spare


def _pad_normals(n, pad_width, border):
    """Pad the three normal components like ``_pad`` pads depth (the outside has zero weight under "skip")."""
    if n is None:
        return None
    return tuple(np.pad(c, pad_width, mode="edge") for c in n)


def _pad(arrays, pad_width, border):
    """Pad ``(A, B, z)``: ``"nearest"`` repeats the edge; ``"skip"`` gives the outside zero weight."""
    a, b, z = arrays
    if border == "nearest":
        return tuple(np.pad(x, pad_width, mode="edge") for x in (a, b, z))
    return (np.pad(a, pad_width), np.pad(b, pad_width), np.pad(z, pad_width, mode="edge"))


def _ln_spatial(d, sigma):
    """``ln`` of the spatial Gaussian, ``-d^2 / (2 sigma^2)`` (``d`` in full-resolution pixels)."""
    return -(np.asarray(d, dtype=np.float64) ** 2) / (2.0 * sigma * sigma)


def _axis_taps(lo, hi, n, border, ln):
    """The offsets ``k`` in ``[lo, hi]`` of one axis that can matter on an axis of ``n`` samples.

    Returns ``(k, ln_w)`` pairs, ``ln_w`` the log spatial weight ``ln(k)`` (a scalar). An offset
    ``k >= n - 1`` reads, for every sample ``i`` in ``[0, n)``, a tap at or beyond the last one
    (``k <= -(n - 1)``: at or before the first), so a kernel wider than the axis does no more work
    than the axis' size can matter:

    * ``border="skip"``: offsets with ``|k| >= n`` read nothing and are dropped (exact);
    * ``border="nearest"``: all of ``n - 1 .. hi`` read the same edge sample (value, depth, valid),
      so they are one tap at ``k = n - 1`` whose weight is the sum of theirs,
      ``ln_w = logsumexp(ln(k))`` (the same sum, added in another order); likewise below.

    When the kernel fits (``-(n - 1) <= lo``, ``hi <= n - 1``) every offset is returned as it is.
    """
    top = n - 1
    if lo >= -top and hi <= top:
        return [(k, ln(k)) for k in range(lo, hi + 1)]
    inner = range(max(lo, -top), min(hi, top) + 1)
    if border == "skip":
        return [(k, ln(k)) for k in inner]

    def merged(ks):
        v = np.array([ln(k) for k in ks], dtype=np.float64)
        m = float(v.max())
        return m + math.log(float(np.exp(v - m).sum()))

    if top == 0:  # one sample: every offset reads it
        return [(0, merged(range(lo, hi + 1)))]
    out = []
    for k in inner:
        if k == top and hi > top:
            out.append((k, merged(range(top, hi + 1))))
        elif k == -top and lo < -top:
            out.append((k, merged(range(lo, -top + 1))))
        else:
            out.append((k, ln(k)))
    return out


def _pass_1d(a, b, z, rng, r, sigma, border, axis, work, geo=None, workers=None):
    """One separable pass along ``axis`` (1 = X, 0 = Y) over the full-resolution grid."""
    h, w = a.shape
    n = w if axis == 1 else h
    if r <= n - 1:
        ln_s = _ln_spatial(np.arange(-r, r + 1), sigma)
        ks = [(k, float(ln_s[k + r])) for k in range(-r, r + 1)]
    else:  # the kernel is wider than the image: the taps that can matter (_axis_taps)
        ks = _axis_taps(-r, r, n, border, lambda k: float(_ln_spatial(k, sigma)))
    e = max(abs(k) for k, _ in ks)
    pw = ((0, 0), (e, e)) if axis == 1 else ((e, e), (0, 0))
    ap, bp, zp = _pad((a, b, z), pw, border)
    if geo is not None:
        npad = _pad_normals(geo.n if geo.power > 0 else None, pw, border)

    def taps():
        for k, ln_w in ks:
            sl = (slice(None), slice(e + k, e + k + w)) if axis == 1 else (slice(e + k, e + k + h), slice(None))
            if geo is None:
                yield ln_w, ap[sl], bp[sl], zp[sl]
                continue
            o = _clamped_offsets(n, k).astype(work)  # to the sample read (the edge one beyond the border)
            off = (o[None, :], 0.0) if axis == 1 else (0.0, o[:, None])
            yield ln_w, ap[sl], bp[sl], zp[sl], off, None if npad is None else tuple(c[sl] for c in npad)

    return _accumulate(taps(), z, rng, a.shape, work, geo, workers)


def _exact_2d(a, b, z, rng, r, sigma, border, work, geo=None):
    """The exact non-separable ``(2r+1)^2`` filter over the full-resolution grid."""
    h, w = a.shape

    def extra(ky, kx, sl):
        oy, ox = _clamped_offsets(h, ky).astype(work)[:, None], _clamped_offsets(w, kx).astype(work)[None, :]
        return (ox, oy), None if npad is None else tuple(c[sl] for c in npad)

    if r <= min(h, w) - 1:
        ap, bp, zp = _pad((a, b, z), ((r, r), (r, r)), border)
        npad = None if geo is None else _pad_normals(geo.n if geo.power > 0 else None, ((r, r), (r, r)), border)

        def taps():
            for ky in range(-r, r + 1):
                for kx in range(-r, r + 1):
                    sl = (slice(r + ky, r + ky + h), slice(r + kx, r + kx + w))
                    if geo is None:
                        yield -(kx * kx + ky * ky) / (2.0 * sigma * sigma), ap[sl], bp[sl], zp[sl]
                    else:
                        yield (-(kx * kx + ky * ky) / (2.0 * sigma * sigma), ap[sl], bp[sl], zp[sl],
                               *extra(ky, kx, sl))

        return _accumulate(taps(), z, rng, a.shape, work, geo)
    # Wider than the image: the 2-D Gaussian is a product, so each axis' taps merge on their own
    # (the merged taps read one edge sample, at one position, so the geometry terms merge too).
    ln1 = lambda k: -(k * k) / (2.0 * sigma * sigma)  # noqa: E731
    ys, xs = _axis_taps(-r, r, h, border, ln1), _axis_taps(-r, r, w, border, ln1)
    ey, ex = max(abs(k) for k, _ in ys), max(abs(k) for k, _ in xs)
    ap, bp, zp = _pad((a, b, z), ((ey, ey), (ex, ex)), border)
    npad = None if geo is None else _pad_normals(geo.n if geo.power > 0 else None, ((ey, ey), (ex, ex)), border)

    def taps_wide():
        for ky, ln_y in ys:
            for kx, ln_x in xs:
                sl = (slice(ey + ky, ey + ky + h), slice(ex + kx, ex + kx + w))
                if geo is None:
                    yield ln_y + ln_x, ap[sl], bp[sl], zp[sl]
                else:
                    yield (ln_y + ln_x, ap[sl], bp[sl], zp[sl], *extra(ky, kx, sl))

    return _accumulate(taps_wide(), z, rng, a.shape, work, geo)


#: Output rows of a band of :func:`_separable_bands`: about 2^19 elements (2 MiB of float32), so that
#: a band's arrays stay in the cache between its passes (docs/performance.md, "The blur in bands").
_BAND = 1 << 19


def _separable_bands(a, b, z, valid, p, work):
    """The separable blur (X pass, normalise, Y pass, finish) band by band, no whole-image pass.

    A band of output rows ``r0:r1`` needs the X pass of rows ``r0 - r .. r1 + r`` (clipped to the
    image; the Y pass pads beyond the image's top and bottom as the whole-image pass does), so each
    band recomputes the X pass on its ``2 r`` halo rows. Every element goes through the same
    operations in the same order as in the whole-image passes (the X pass is row by row, the range
    coefficients pixel by pixel; ``_Range``'s clip, decided per band, changes no weight): the same
    bits. Bands run in threads (:mod:`hbao_ref.parallel`), each band's passes in one thread.
    """
    h, w = z.shape
    r, sigma, border = p.radius_px, p.effective_sigma_spatial, p.border
    rows = max(1, _BAND // w)
    zmax = z.max()
    ln_s = _ln_spatial(np.arange(-r, r + 1), sigma)
    ks = [(k, float(ln_s[k + r])) for k in range(-r, r + 1)]
    out = np.empty((h, w), dtype=work)

    def band(r0):
        r1 = min(r0 + rows, h)
        lo, hi = max(0, r0 - r), min(h, r1 + r)
        zb, vb = z[lo:hi], valid[lo:hi]
        rng = None if math.isinf(p.sigma_range) else _Range(zb, vb, p.sigma_range, p.range_mode, work, zmax)
        num, den = _pass_1d(a[lo:hi], b[lo:hi], zb, rng, r, sigma, border, 1, work, workers=1)
        t = np.zeros(zb.shape, dtype=work)
        np.divide(num, den, out=t, where=vb)  # den >= 1 where valid (see cross_bilateral_blur's Notes)
        # Y pass over rows r0 - r .. r1 + r of t, padded where they leave the image (as _pass_1d pads)
        tp, bp, zp = _pad((t, b[lo:hi], zb), ((r - (r0 - lo), r - (hi - r1)), (0, 0)), border)
        n = r1 - r0
        taps = [(ln_w, tp[r + k:r + k + n], bp[r + k:r + k + n], zp[r + k:r + k + n]) for k, ln_w in ks]
        sub = None if rng is None else rng.view((slice(r0 - lo, r1 - lo), slice(None)))
        num, den = _accumulate(taps, z[r0:r1], sub, (n, w), work, workers=1)
        out[r0:r1] = _finish(num, den, valid[r0:r1], work)

    run_parallel(band, range(0, h, rows), resolve_workers(None))
    return out


def _finish(num, den, valid, work):
    out = np.ones(num.shape, dtype=work)
    np.divide(num, den, out=out, where=valid & (den > 0))
    np.clip(out, 0, 1, out=out)
    return out


# --------------------------------------------------------------------------------------------------
# Full-resolution cross bilateral blur


@own_errstate
def cross_bilateral_blur(ao, depth, params: BlurParams | None = None, *, normals=None, camera=None,
                         background_depth=math.inf, dtype=None, **deprecated):
    """Cross bilateral blur of an AO image guided by linear eye depth (the seed's blur; default 3x3).

    Seed, "Filtering and resolution": a cross bilateral filter [Petschnigg et al. 04, Eisemann &
    Durand 04] blurs AO with a depth-dependent Gaussian so that edges do not blur; "strictly it is
    not separable, but it is applied in X and then in Y".

    For output pixel ``p`` and tap ``q = p + (dx, dy)``, ``|dx|, |dy| <= radius_px``::

        w(p, q) = exp(-(dx^2 + dy^2) / (2 sigma_s^2)) * exp(-(z_q - z_p)^2 / (2 sigma_r(p)^2))
        A'(p)   = sum_q w(p, q) A(q) / sum_q w(p, q)

    with ``sigma_r(p) = sigma_range * z_p`` (``"relative"``: scaling all depths by ``k > 0`` gives the
    same result) or ``sigma_range`` (``"absolute"``, depth units); ``sigma_range = inf`` drops the
    range factor (a plain Gaussian). ``separable=True`` is the seed's X pass followed by a Y pass
    over the X-pass output, the Y pass still weighting by the full-resolution depth of its centre
    and taps (``w = exp(-dy^2/2 sigma_s^2) exp(-(z_(i+dy, j) - z_p)^2 / 2 sigma_r(p)^2)``);
    ``separable=False`` is the exact 2-D filter it approximates.

    Parameters
    ----------
    ao : (H, W) array_like, real
        Ambient accessibility in ``[0, 1]`` (values outside are clipped to ``[0, 1]`` on input).
        Must be finite wherever ``depth`` is valid; ignored at background pixels.
    depth : (H, W) array_like, real (not bool)
        Linear eye depth ``d = -Z_eye`` (``docs/conventions.md``). Background pixels (non-finite,
        ``<= 0`` or ``>= background_depth``) neither give nor receive: their output is exactly 1 and
        they have zero weight as taps.
    params : BlurParams or None, optional
        The blur's settings (default ``BlurParams()``: 3x3; the seed's 15x15 is ``radius_px=7``): ``radius_px`` (kernel
        radius ``r >= 0``, ``2 r + 1`` taps per axis), ``sigma_spatial`` (pixels; ``None`` means
        ``(radius_px + 1) / 2``), ``sigma_range`` (> 0, ``inf`` allowed) read per ``range_mode``
        (``"relative"``: ``sigma_r = sigma_range * depth[centre]``; ``"absolute"``: depth units),
        ``separable`` (X pass then Y pass, or the exact ``(2r+1)^2`` filter) and ``border`` (taps
        outside the image: ``"nearest"`` repeats the edge pixel, value, depth and background status,
        scipy.ndimage's ``mode='nearest'``, at its virtual position so its spatial weight uses the
        offset; ``"skip"`` drops them and the weights are renormalised over the rest).
        The geometry terms (issue 15; ``docs/blur.md``), both off by default (then the output is
        the seed's depth-only blur bit for bit): ``normal_power = p > 0`` multiplies ``w`` by
        ``min(1, max(0, n_p . n_q))^p`` (SVGF's normal weight); ``range_reference="plane"``
        replaces ``z_q - z_p`` in the range term by the plane residual
        ``e = n_p . (P_q - P_p) / (n_p . dP/dd at p)``: the tap's distance to the centre's tangent
        plane, in depth units (0 for every tap on that plane; for a perspective camera
        ``e = (z_q - z_pred) z_p / z_pred``, ``z_pred`` the depth the plane predicts at the tap).
        ``P_q`` is the eye-space point of the sample the tap reads (with ``border="nearest"``
        beyond the edge: the edge pixel, at its own position).
    normals : (H, W, 3) array_like, optional
        Eye-space normals (``docs/conventions.md``; normalised here, finite and non-zero where
        depth is valid), needed by either geometry term.
    camera : Camera, optional
        The camera of the image (``camera.shape == depth.shape``), needed by ``range_reference="plane"``.
    background_depth : float, optional
        Depth at or beyond which a pixel is background (> 0, default ``inf``).
    **deprecated
        The fields of ``BlurParams`` as keywords (``radius_px=``, ``sigma_range=``, ...), the
        pre-0.2 form: accepted for one release with a ``DeprecationWarning``, and only without
        ``params``.
    dtype : {None, float32, float64}, optional
        Working and output dtype. Default: ``ao``'s floating dtype (float16 -> float32, longdouble
        -> float64), float64 for integer or boolean ``ao``. ``depth`` is converted to it.

    Returns
    -------
    (H, W) ndarray of ``dtype``
        Blurred accessibility in ``[0, 1]``, exactly 1 at background pixels, never NaN.

    Raises
    ------
    ValueError
        Naming the parameter: shapes differ or are not 2-D/non-empty, ``radius_px < 0`` or not an
        integer, ``sigma_spatial``/``sigma_range <= 0`` or NaN, unknown ``range_mode``/``border``,
        bad ``background_depth``/``dtype``, non-finite ``ao`` at a valid pixel, boolean ``depth``;
        ``normals``/``camera`` missing where a geometry term needs them, of the wrong shape, or
        (normals) non-finite or zero at a valid pixel.

    Notes
    -----
    The weight sum of a valid pixel is at least 1, so the normalisation never divides by zero: the
    centre tap ``q = p`` is inside the image, not background, and has ``dx = dy = 0`` and
    ``z_q - z_p = 0`` exactly, so its weight is ``exp(0) = 1``; every other weight is ``>= 0``. In
    the separable form the same holds for each pass (the Y pass's centre is again ``p``, whose
    X-pass value is finite because its own X-pass sum is ``>= 1``). With the normal term the
    centre's weight is ``(n_p . n_p)^p``, 1 up to rounding (above 0.99 for every allowed ``p``).

    Examples
    --------
    Two surfaces with a depth edge between columns 3 and 4; the blur smooths each one but does not
    mix them:

    >>> import numpy as np
    >>> from hbao_ref import BlurParams, cross_bilateral_blur
    >>> depth = np.ones((8, 8)); depth[:, 4:] = 3.0
    >>> ao = np.where(depth < 2, 0.2, 0.9)
    >>> bool(np.allclose(cross_bilateral_blur(ao, depth, BlurParams(radius_px=2)), ao))
    True
    >>> plain = cross_bilateral_blur(ao, depth, BlurParams(radius_px=2, sigma_range=np.inf))  # a plain Gaussian
    >>> bool(0.2 < plain[0, 3] < 0.9)
    True

    A crease has continuous depth; the normal term keeps it (wall +Z above row 4, floor +Y below):

    >>> depth = np.full((8, 8), 3.0)
    >>> normals = np.zeros((8, 8, 3)); normals[:4, :, 2] = 1; normals[4:, :, 1] = 1
    >>> ao = np.where(normals[..., 2] > 0, 0.8, 0.3)
    >>> out = cross_bilateral_blur(ao, depth, BlurParams(radius_px=2, normal_power=8), normals=normals)
    >>> bool(np.allclose(out, ao)), bool(np.allclose(cross_bilateral_blur(ao, depth, BlurParams(radius_px=2)), ao))
    (True, False)

    Conventions: ``docs/conventions.md``; design notes and timings: ``docs/blur.md``.

    References
    ----------
    Seed digest, "Filtering and resolution" (docs/algorithm.md, "Blur"); Petschnigg et al.
    2004; Eisemann & Durand 2004. Geometry terms: Dammertz et al. 2010; Schied et al. 2017 (SVGF);
    HBAO+'s depth slope, NVIDIAGameWorks/HBAOPlus ``src/shaders/src/Blur_Common.hlsl`` (docs/blur.md).
    """
    p, bd = _options(params, deprecated, background_depth)
    ao_arr = np.asarray(ao)
    work = _working_dtype(ao_arr.dtype, dtype)
    z, valid = _depth_image("depth", depth, work, bd)
    a = _ao_image("ao", ao_arr, valid, work)
    if not valid.any():
        return np.ones(z.shape, dtype=work)

    r, sigma = p.radius_px, p.effective_sigma_spatial
    b = valid.astype(work)
    geo = _geometry(p, normals, camera, valid, work)
    if p.separable and geo is None and r <= min(z.shape) - 1:
        return _separable_bands(a, b, z, valid, p, work)
    rng = None
    if not math.isinf(p.sigma_range):
        rng = _Range(z, valid, p.sigma_range, p.range_mode, work, z.max(), None if geo is None else geo.slack)

    if p.separable:
        num, den = _pass_1d(a, b, z, rng, r, sigma, p.border, 1, work, geo)
        t = np.zeros(z.shape, dtype=work)
        np.divide(num, den, out=t, where=valid)  # den >= 1 where valid (see Notes; >= 0.99 with normals)
        num, den = _pass_1d(t, b, z, rng, r, sigma, p.border, 0, work, geo)
    else:
        num, den = _exact_2d(a, b, z, rng, r, sigma, p.border, work, geo)
    return _finish(num, den, valid, work)


# bilateral_upsample_blur lives in upsample.py (it reuses this module's weights and passes); re-exported here.
from .upsample import bilateral_upsample_blur  # noqa: E402,F401
