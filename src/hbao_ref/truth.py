"""Ray-traced ground truth for ambient occlusion, with Monte-Carlo error bars.

:func:`raytraced_ao` estimates, for each shading point ``P`` with unit normal
``n``, the ambient **accessibility** ``A`` in ``[0, 1]`` (1 = unoccluded; see
``docs/conventions.md``) of a triangle soup, by casting rays with Embree
(through ``embreex``, an optional dependency: ``pip install hbao-ref[truth]``).
Every estimate comes with its Monte-Carlo standard error (:class:`TruthAO`).

Definitions
-----------
Let ``R`` be the AO radius, ``t(w)`` the distance from the (offset) origin to
the first triangle along direction ``w`` (``+inf`` when there is none),
``hit(w) = [t(w) < R]`` and ``W`` the falloff::

    falloff="quadratic":  W(r) = 1 - r^2
    falloff="none":       W(r) = 1

    A = 1 - E_w[ W(t(w)/R) * hit(w) ]

where ``w`` is drawn over the hemisphere around ``n`` with

* ``weighting="uniform"`` (HBAO's own definition): density ``1/(2 pi)``,
  i.e. uniform in solid angle;
* ``weighting="cosine"`` (what Blender Cycles' AO pass and XeGTAO's reference
  compute; Cycles' is binary, i.e. ``falloff="none"``): density
  ``cos(theta)/pi``, ``theta`` the angle between ``w`` and ``n``.

Why "uniform" is HBAO's definition.  In a slice of screen direction ``theta``
HBAO accumulates ``sin h - sin t`` (``h`` horizon elevation, ``t`` tangent
elevation, both measured from the plane orthogonal to the view axis) and
outputs ``1 - 1/(2 pi) Integral_0^{2 pi} (sin h - sin t) dtheta``.  With the
normal aligned with the view axis, parameterise the hemisphere by azimuth
``theta`` and elevation ``e`` in ``[0, pi/2]``; the solid-angle element is
``dOmega = cos(e) de dtheta`` and the hemisphere has solid angle ``2 pi``.  The
fraction of the hemisphere's solid angle lying between the tangent and the
horizon (the directions a height field blocks) is::

    (1/(2 pi)) Integral_0^{2 pi} Integral_t^h cos(e) de dtheta
        = (1/(2 pi)) Integral_0^{2 pi} (sin h - sin t) dtheta,

exactly HBAO's integral: HBAO with ``W = 1`` is uniform-solid-angle binary
occlusion of a height field.  With per-sample attenuation HBAO sums
``W(r_i) (sin h_i - sin h_{i-1})``: the elevation band a sample adds is
weighted by the falloff at that sample's distance, which for a height field
sampled densely is the first-hit distance of the rays in that band, i.e. the
``weighting="uniform"``, ``falloff="quadratic"`` definition above (up to the
sample spacing).

Sampling
--------
Per point, ``samples`` directions are split into ``replicas`` independent
randomised replicas of ``m = samples // replicas`` points each.  A replica
is the first ``m`` points of the 2-D Sobol' sequence (a (0,2)-sequence in
base 2: for ``m = 2^k`` every dyadic box of area ``1/m`` holds exactly one
point), randomised per point and per replica by a hash-based Owen
(nested-uniform) scramble (Burley 2020, "Practical Hash-based Owen
Scrambling", JCGT 9(4); hash from Vegdahl 2021, "Building a Better LK Hash")
followed by a uniformly random digital shift (XOR).  Both are nested digit
permutations, so the stratification survives; the XOR with a uniform random
32-bit word makes every point *exactly* uniform on the ``2^-32`` grid; the
top 24 bits are used, at the centres of the ``2^-24`` cells (exact in
float32, never 0 or 1), so each replica mean is an unbiased estimate (up to
that ``2^-24`` quantisation).  ``(u1, u2)`` in ``(0, 1)^2`` are mapped to the hemisphere by the
exact area-preserving maps::

    uniform: cos(theta) = u1,        phi = 2 pi u2   (Archimedes)
    cosine:  cos(theta) = sqrt(u1),  phi = 2 pi u2   (Malley: uniform disk
                                                      lifted to the hemisphere)

and rotated into the frame ``(b1, b2, n)`` of Duff, Burgess, Christensen,
Hery, Kensler, Liani & Villemin 2017, "Building an Orthonormal Basis,
Revisited", JCGT 6(1) (the branch-free fix of Frisvad 2012).  All random
numbers come from ``numpy.random.default_rng(seed)``, drawn once per point
before batching, so results are deterministic and independent of ``batch``
and ``threads``.

Error estimate
--------------
With stratified / QMC points the i.i.d. formula ``sqrt(p(1-p)/N)``
over-estimates the error (often by 2-4x at 256 samples).  The standard error
reported is the randomised-QMC estimate from the spread of the ``K =
replicas`` independent, unbiased replica means ``m_k``::

    A      = 1 - mean_k m_k
    stderr = std(m_1..m_K, ddof=1) / sqrt(K)

It is unbiased for the variance (not for the standard deviation) and noisy
itself: with ``K = 8`` its relative spread is about ``1/sqrt(2 (K-1))``,
about 27 %, and ``(A - A_true) / stderr`` is roughly Student-t with ``K - 1``
degrees of freedom (so ``|error| < 4 stderr`` about 99.5 % of the time).  A
point whose replicas all agree (e.g. fully open, fully blocked) reports
``stderr = 0``.  Averages of many points have much better error bars:
``sqrt(sum stderr_i^2) / n`` (points are independent).

Self-intersection
-----------------
The ray origin is ``P + offset * n``; ``t`` is measured from that origin.
Default ``offset = max(1e-4 * R, 1e-5 * L)`` where ``L`` is the largest
coordinate magnitude of the scene (after centring it on its bounding box;
Embree works in float32, whose spacing at ``L`` is ``L * 2^-23``).  The
embreex binding exposes no ``tnear``, hence the moved origin.  With shading
normals on a tessellated curved surface some low rays still hit the point's
own or neighbouring triangles: that is the geometry, not a bug.

Queries: ``falloff="none"`` uses Embree occlusion queries with ``tfar = R``
(any-hit, the fast path); ``"quadratic"`` uses closest-hit distance queries
with ``tfar = R`` (``W(min(t, R)/R)`` is 0 for a miss).  Triangles are
two-sided; the scene is built with Embree's robust (watertight) flag.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from ._errstate import own_errstate

from . import _validate as _v

__all__ = ["TruthAO", "raytraced_ao", "wall_accessibility", "sobol_2d", "orthonormal_basis"]

FALLOFFS = ("quadratic", "none")
WEIGHTINGS = ("uniform", "cosine")

_INSTALL_HINT = (
    "hbao_ref.truth needs the optional ray tracer embreex (Embree): pip install hbao-ref[truth]"
)


class TruthAO(NamedTuple):
    """Result of :func:`raytraced_ao`; unpacks as ``A, stderr = raytraced_ao(...)``.

    Attributes
    ----------
    A : ndarray
        Estimated accessibility, shape = the points' leading shape, float64.
    stderr : ndarray
        Its Monte-Carlo standard error (randomised-QMC estimate from the
        spread of independent replicas; see the module docstring), same shape.
    """

    A: np.ndarray
    stderr: np.ndarray


def _import_embree():
    try:
        from embreex import mesh_construction, rtcore_scene
    except ImportError as exc:  # pragma: no cover - exercised only without embreex
        raise ImportError(_INSTALL_HINT) from exc
    return rtcore_scene, mesh_construction


# ---------------------------------------------------------------------------
# Low-discrepancy points
# ---------------------------------------------------------------------------

_REV8 = np.array([int(f"{i:08b}"[::-1], 2) for i in range(256)], dtype=np.uint8)


def _reverse_bits(x: np.ndarray) -> np.ndarray:
    """Reverse the 32 bits of each element of a uint32 array."""
    x = np.ascontiguousarray(x, dtype=np.uint32)
    return _REV8[x.view(np.uint8)].view(np.uint32).byteswap()


def _sobol_direction_numbers_dim2() -> np.ndarray:
    # Second Sobol' dimension: primitive polynomial x + 1, m_1 = 1,
    # m_k = 2 m_{k-1} XOR m_{k-1}  ->  1, 3, 5, 15, 17, 51, ...;  V_k = m_k / 2^k.
    m = [1]
    for _ in range(31):
        m.append((2 * m[-1]) ^ m[-1])
    return np.array([mk << (32 - k) for k, mk in enumerate(m, start=1)], dtype=np.uint32)


_V2 = _sobol_direction_numbers_dim2()


@own_errstate
def sobol_2d(n: int) -> np.ndarray:
    """The first ``n`` points of the unscrambled 2-D Sobol' sequence as ``(n, 2)`` uint32.

    A value ``v`` stands for ``v / 2^32``.  Dimension 0 is the base-2 van der
    Corput sequence, dimension 1 the Sobol' dimension with polynomial ``x + 1``
    (for ``n = 2^k`` the same point set as ``scipy.stats.qmc.Sobol(2,
    scramble=False)``, which enumerates it in Gray-code order).
    """
    n = int(n)
    if n < 0 or n > 2**32:
        raise ValueError(f"n must be in [0, 2^32], got {n}")
    i = np.arange(n, dtype=np.uint64).astype(np.uint32)
    out = np.empty((n, 2), dtype=np.uint32)
    out[:, 0] = _reverse_bits(i)
    y = np.zeros(n, dtype=np.uint32)
    for k in range(max(n - 1, 0).bit_length()):
        y ^= np.where((i >> np.uint32(k)) & np.uint32(1), _V2[k], np.uint32(0))
    out[:, 1] = y
    return out


def _lk_permutation(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    # Laine-Karras style hash; constants from Vegdahl 2021, "Building a Better
    # LK Hash".  Each output bit depends only on the same and lower input bits,
    # which (after bit reversal) is a nested-uniform (Owen) scramble structure.
    x = x ^ (x * np.uint32(0x3D20ADEA))
    x = x + seed
    x = x * ((seed >> np.uint32(16)) | np.uint32(1))
    x = x ^ (x * np.uint32(0x05526C56))
    x = x ^ (x * np.uint32(0x53A22864))
    return x


def _owen_scramble_reversed(rx: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Owen-scramble the values whose bit reversals are ``rx`` (broadcast against ``seed``)."""
    return _reverse_bits(_lk_permutation(rx, seed))


def _owen_scramble(x: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Hash-based nested-uniform scramble (Burley 2020): reverse, LK-permute, reverse."""
    return _owen_scramble_reversed(_reverse_bits(x), seed)


def _to_unit24(x: np.ndarray) -> np.ndarray:
    # float32: the top 24 bits, at cell centres of the 2^-24 grid (exact in
    # float32, in (0, 1)); still exactly uniform on that grid after the shift
    return ((x >> np.uint32(8)).astype(np.float32) + np.float32(0.5)) * np.float32(2.0**-24)


# ---------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------


@own_errstate
def orthonormal_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangents ``(b1, b2)`` with ``(b1, b2, n)`` a right-handed orthonormal frame.

    Duff et al. 2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1),
    Listing 3 (continuous except on the plane ``n_z = 0`` where the sign flips).
    ``n``: ``(..., 3)`` unit vectors.
    """
    n = np.asarray(n, dtype=np.float64)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)  # copysign(1, z), with +0 -> +1
    a = -1.0 / (sign + z)
    b = x * y * a
    b1 = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=-1)
    b2 = np.stack([b, sign + y * y * a, -y], axis=-1)
    return b1, b2


@own_errstate
def wall_accessibility(a, *, weighting: str = "uniform", falloff: str = "none"):
    """Closed-form accessibility next to an infinite wall (used to test the ray tracer).

    Scene: the shading point on an infinite floor (normal ``n`` = floor normal),
    an infinite wall perpendicular to the floor at distance ``d`` from the
    point, AO radius ``R``, ``a = d / R`` (values >= 1 give ``A = 1``).
    The floor itself never occludes the upper hemisphere.

    Derivation (``R = 1``; wall the plane ``x = a``; ``w_x`` the direction's
    component towards the wall; the ray hits at ``t = a / w_x`` when
    ``w_x > 0``, so it is occluded within ``R`` iff ``w_x > a``):

    * uniform, none: ``{w_x > a}`` is a spherical cap about ``+x`` of area
      ``2 pi (1 - a)``, half of it above the floor; over the hemisphere's
      ``2 pi``: occlusion ``(1 - a) / 2``.
    * cosine, none: ``cos(theta) dOmega`` is the area element of the
      hemisphere projected onto the floor's unit disk (Malley), so the
      occlusion is the area of the disk segment ``x > a`` over ``pi``:
      ``(acos a - a sqrt(1 - a^2)) / pi``.
    * uniform, quadratic: ``W = 1 - t^2 = 1 - a^2 / w_x^2``.  With ``alpha`` the
      angle from ``+x`` (``w_x = cos alpha``; the upper half of the cap is half
      of the azimuths about ``+x``),
      ``Integral_{cap, upper} w_x^-2 dOmega = pi Integral_0^{acos a}
      sin(alpha) / cos^2(alpha) dalpha = pi (1/a - 1)``; occlusion
      ``(1/(2 pi)) [pi (1 - a) - a^2 pi (1/a - 1)] = (1 - a)^2 / 2``.
    * cosine, quadratic: on the projected disk,
      ``Integral_{x > a} x^-2 dx dy = Integral_a^1 2 sqrt(1 - x^2) / x^2 dx =
      2 (sqrt(1 - a^2) / a - acos a)`` (antiderivative
      ``-sqrt(1 - x^2)/x - asin x``); occlusion
      ``[(1 + 2 a^2) acos a - 3 a sqrt(1 - a^2)] / pi``.

    Returns ``A = 1 - occlusion`` (float64 array or scalar).
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    if falloff not in FALLOFFS:
        raise ValueError(f"falloff must be one of {FALLOFFS}, got {falloff!r}")
    a = np.clip(np.asarray(a, dtype=np.float64), 0.0, 1.0)
    s = np.sqrt(1.0 - a * a)
    if weighting == "uniform":
        occ = (1.0 - a) / 2.0 if falloff == "none" else (1.0 - a) ** 2 / 2.0
    elif falloff == "none":
        occ = (np.arccos(a) - a * s) / np.pi
    else:
        occ = ((1.0 + 2.0 * a * a) * np.arccos(a) - 3.0 * a * s) / np.pi
    out = 1.0 - occ
    return float(out) if out.ndim == 0 else out


# ---------------------------------------------------------------------------
# The ray tracer
# ---------------------------------------------------------------------------


def _check_int(name, value, lo):
    return _v.integer(name, value, lo=lo)


@own_errstate
def raytraced_ao(
    triangles,
    points,
    normals,
    *,
    radius: float,
    falloff: str = "quadratic",
    weighting: str = "uniform",
    samples: int = 256,
    replicas: int = 8,
    seed: int = 0,
    offset: float | None = None,
    batch: int = 2**21,
    threads: int | None = None,
) -> TruthAO:
    """Ray-traced ambient accessibility with per-point Monte-Carlo standard errors.

    ``A = 1 - E_w[W(t(w)/R) * [t(w) < R]]``, with ``w`` uniform in solid angle
    over the hemisphere about the normal (``weighting="uniform"``, HBAO's
    definition) or cosine-distributed (``"cosine"``, Cycles' AO pass),
    ``t(w)`` the first-hit distance from the offset origin and
    ``W(r) = 1 - r^2`` (``falloff="quadratic"``) or ``W = 1`` (``"none"``).
    Full definitions, sampling and error-estimate design: module docstring.

    Parameters
    ----------
    triangles : array_like, shape (T, 3, 3)
        Triangle soup (vertex coordinates), in the same frame as ``points``
        (eye space for the bundled scenes).  Two-sided.  ``T = 0`` gives
        ``A = 1``.
    points : array_like, shape (..., 3)
        Shading points (finite).
    normals : array_like, shape (..., 3)
        Normals at the points, same shape; normalised here (must be finite
        and non-zero).  Rays go into the hemisphere they point to.
    radius : float
        AO radius ``R`` > 0, same units as the points.
    falloff : {"quadratic", "none"}
    weighting : {"uniform", "cosine"}
    samples : int
        Rays per point; a multiple of ``replicas``.  ``samples // replicas``
        a power of two gives the best stratification.
    replicas : int
        Independent randomised replicas (>= 2) used for the standard error.
    seed : int
        Seed of ``numpy.random.default_rng``; equal seeds give equal results.
    offset : float or None
        Origin offset along the normal; ``None``:
        ``max(1e-4 * R, 1e-5 * L)``, ``L`` the scene's coordinate magnitude.
    batch : int
        Rays in flight at once, shared among the threads (bounds memory:
        under 150 bytes per ray, about 200 MB at the default 2^21).
    threads : int or None
        Worker threads for Embree (it releases the GIL); ``None``: all CPUs.

    Returns
    -------
    TruthAO
        ``(A, stderr)``, float64 arrays of the points' leading shape.
    """
    if falloff not in FALLOFFS:
        raise ValueError(f"falloff must be one of {FALLOFFS}, got {falloff!r}")
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    if isinstance(radius, bool):
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    R = float(radius)
    if not (math.isfinite(R) and R > 0):
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    samples = _check_int("samples", samples, 1)
    replicas = _check_int("replicas", replicas, 2)
    if samples % replicas or samples < replicas:
        raise ValueError(f"samples ({samples}) must be a positive multiple of replicas ({replicas})")
    batch = _check_int("batch", batch, 1)
    if threads is None:
        threads = os.cpu_count() or 1
    else:
        threads = _check_int("threads", threads, 1)
    m = samples // replicas

    tri = np.asarray(triangles, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (T, 3, 3), got {tri.shape}")
    if not np.all(np.isfinite(tri)):
        raise ValueError("triangles must be finite")
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    if pts.ndim < 1 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
    if nrm.shape != pts.shape:
        raise ValueError(f"normals must have the points' shape {pts.shape}, got {nrm.shape}")
    lead = pts.shape[:-1]
    pts = pts.reshape(-1, 3)
    nrm = nrm.reshape(-1, 3)
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(nrm))):
        raise ValueError("points and normals must be finite (drop background pixels first)")
    length = np.linalg.norm(nrm, axis=1)
    if np.any(length < 1e-12):
        raise ValueError("normals must be non-zero")
    nrm = nrm / length[:, None]
    P = pts.shape[0]

    rtcore_scene, mesh_construction = _import_embree()

    if P == 0 or tri.shape[0] == 0:
        return TruthAO(np.ones(lead), np.zeros(lead))

    # Centre the scene on its bounding box: Embree is float32.
    verts = tri.reshape(-1, 3)
    centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
    L = max(float(np.abs(verts - centre).max()), float(np.abs(pts - centre).max()))
    if offset is None:
        off = max(1e-4 * R, 1e-5 * L)
    else:
        if isinstance(offset, bool):
            raise ValueError(f"offset must be a finite number >= 0, got {offset!r}")
        off = float(offset)
        if not (math.isfinite(off) and off >= 0):
            raise ValueError(f"offset must be a finite number >= 0, got {offset!r}")

    scene = rtcore_scene.EmbreeScene(robust=True)
    mesh_construction.TriangleMesh(scene, np.ascontiguousarray(tri - centre, dtype=np.float32))
    query = "OCCLUDED" if falloff == "none" else "DISTANCE"
    # first call commits the scene (not thread-safe); trace one ray single-threaded
    scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32),
              query=query, dists=np.array([R], np.float32))

    # Randomisation keys, drawn once for all points (independent of batching):
    # [..., 0:2] Owen-scramble seeds of dims 0 and 1, [..., 2:4] digital shifts.
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, 2**32, size=(P, replicas, 4), dtype=np.uint32)
    base = sobol_2d(m)  # (m, 2)

    origins_all = (pts + off * nrm - centre).astype(np.float32)
    b1_all, b2_all = (b.astype(np.float32) for b in orthonormal_basis(nrm))
    n_all = nrm.astype(np.float32)
    rbase = _reverse_bits(base)  # (m, 2): the scramble works on bit-reversed digits
    Rf = np.float32(R)

    def block(p0: int, p1: int):
        """Generate, trace and reduce the rays of points p0:p1 (runs in a worker thread)."""
        pb = p1 - p0
        k = keys[p0:p1, :, :, None]  # (pb, K, 4, 1)
        # Owen scramble (reverse o LK o reverse; the first reverse is rbase) + digital shift
        x1 = _owen_scramble_reversed(rbase[:, 0], k[:, :, 0]) ^ k[:, :, 2]  # (pb, K, m)
        x2 = _owen_scramble_reversed(rbase[:, 1], k[:, :, 1]) ^ k[:, :, 3]
        u1, u2 = _to_unit24(x1).reshape(pb, samples), _to_unit24(x2).reshape(pb, samples)
        del x1, x2
        cz = u1 if weighting == "uniform" else np.sqrt(u1)
        sz = np.sqrt(np.maximum(np.float32(0), np.float32(1) - cz * cz))
        u2 *= np.float32(2 * np.pi)
        lx = sz * np.cos(u2)
        ly = sz * np.sin(u2)
        del u1, u2, sz
        dirs = np.empty((pb, samples, 3), dtype=np.float32)
        for c in range(3):
            d = dirs[:, :, c]
            np.multiply(lx, b1_all[p0:p1, c, None], out=d)
            d += ly * b2_all[p0:p1, c, None]
            d += cz * n_all[p0:p1, c, None]
        del lx, ly, cz
        orig = np.empty((pb, samples, 3), dtype=np.float32)
        orig[...] = origins_all[p0:p1, None, :]
        res = scene.run(orig.reshape(-1, 3), dirs.reshape(-1, 3), query=query,
                        dists=np.full(pb * samples, Rf, dtype=np.float32))
        if falloff == "none":
            occ = (res != -1).astype(np.float64)
        else:
            r = np.minimum(res.astype(np.float64), R) / R
            occ = 1.0 - r * r
        rep = occ.reshape(pb, replicas, m).mean(axis=2)  # replica means (pb, K)
        return p0, p1, 1.0 - rep.mean(axis=1), rep.std(axis=1, ddof=1) / math.sqrt(replicas)

    A = np.empty(P)
    se = np.empty(P)
    # `batch` rays in flight in total, shared among the threads
    per_block = max(1, batch // (samples * threads))
    # with few points, still give every thread some work
    per_block = min(per_block, max(1, -(-P // threads)))
    ranges = [(p0, min(P, p0 + per_block)) for p0 in range(0, P, per_block)]
    if threads > 1 and len(ranges) > 1:
        with ThreadPoolExecutor(threads) as pool:
            results = pool.map(lambda r: block(*r), ranges)
            for p0, p1, a, e in results:
                A[p0:p1], se[p0:p1] = a, e
    else:
        for p0, p1 in ranges:
            _, _, A[p0:p1], se[p0:p1] = block(p0, p1)
    np.clip(A, 0.0, 1.0, out=A)
    return TruthAO(A.reshape(lead), se.reshape(lead))
