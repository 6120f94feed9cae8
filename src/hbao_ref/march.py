"""The per-sample march of the horizon-based estimator (steps 5-8 of docs/algorithm.md): a tile's constants.

:class:`TileConstants` holds one tile's per-pixel constants (position, normal,
tangent terms, radius) and its :meth:`~TileConstants.sample` is the seed's
per-sample update: snap the sample to its texel, unproject it with that
texel's depth, and integrate the rise of the horizon::

    a(S)  = sin(phi(S)) - sin(t(S) + bias)          # the seed's AO(S)
    if a(S) > a_max:  WAO += W(r) * (a(S) - a_max);  a_max = a(S)

:func:`accessibility` is step 8, the result of the directions' sums, for
both estimators. Step 3's step counts are :func:`hbao_ref.prepare.sample_counts`;
the tile loop that calls these (directions, jitter, steps) is
:mod:`hbao_ref.estimator` and :mod:`hbao_ref.converged`; the derivation and
the source of each step are in docs/algorithm.md, conventions in
docs/conventions.md, the slow twin is :mod:`hbao_ref.reference.estimator`.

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
from typing import TYPE_CHECKING

import numpy as np

from .params import HBAOParams

if TYPE_CHECKING:
    from .prepare import Prepared

#: What hbao and converged_hbao call (the names are those of docs/algorithm.md); not in hbao_ref's namespace.
__all__ = ["TileConstants", "accessibility", "rise", "round_half_away"]


def round_half_away(x):
    """Round half away from zero (the shaders' ``round`` in the SDK's snap_uv_offset), elementwise."""
    return np.copysign(np.floor(np.abs(x) + 0.5), x)


def accessibility(total, directions: int, contrast: float, dt):
    """Step 8 (SDK ``return 1.0 - ao / g_NumDir * g_Contrast``): ``A = clip(1 - (1/N) sum_k WAO_k, 0, 1)``.

    ``total`` is the sum of the directions' WAO, summed in direction order ``k = 0, 1, ...``, in the
    working dtype ``dt``; with ``contrast = c`` other than 1, ``clip(1 - c (1/N) sum_k WAO_k, 0, 1)``,
    the SDK's ``1 - contrast (1 - A)`` (docs/algorithm.md, step 8).
    """
    if contrast == 1.0:
        return np.clip(1 - total / dt(directions), 0, 1)
    return np.clip(1 - dt(contrast) * (total / dt(directions)), 0, 1)


#: Float and bool work rows of :meth:`TileConstants.scratch` (the slice tangent's path uses them all).
_NF, _NB = 20, 2


class TileConstants:
    """Per-pixel constants of one tile for the sample update (prefix-sliceable): the march's state-free part."""

    def __init__(self, prep: Prepared, idx: np.ndarray, dtype, params: HBAOParams):
        cam = prep.camera
        R = prep.radius
        self.width, self.height = cam.width, cam.height
        self.dtype = dtype
        self.idx = idx
        col = (idx % self.width).astype(dtype)
        row = (idx // self.width).astype(dtype)
        self.col, self.row = col, row
        # The flat index row * W + col is exact in the working dtype up to 2^24 (float32) pixels;
        # above, it is formed in integers (float32 would round odd indices to their neighbours).
        self.float_index = self.width * self.height <= 2.0 ** (np.finfo(dtype).nmant + 1)
        # Unprojection in units of R: X' = (x - cx)(ax d' + bx'), Y' = -(y - cy)(ay d' + by').
        ax, bx, ay, by = cam.unproject_coefficients()
        self.ortho = cam.ortho
        self.ax, self.ay = dtype(ax), dtype(ay)
        self.bx, self.by = dtype(bx / R), dtype(by / R)
        self.dp = prep.depth_r[idx]
        self.kx = ((col.astype(np.float64) + 0.5 - cam.cx) * ax).astype(dtype)
        self.ky = ((row.astype(np.float64) + 0.5 - cam.cy) * ay).astype(dtype)
        P, V, nrm = prep.geometry_at(idx)
        self.direction = params.tangent == "direction"
        if self.direction:
            # One tangent per direction from the SDK's dPdu, dPdv (step 5); no per-sample slice.
            tu, tv = prep.tangents_at(idx, nrm, P)
            self.tu = tuple(c.astype(dtype) for c in tu)
            self.tv = tuple(c.astype(dtype) for c in tv)
        else:
            self.nx, self.ny, self.nz = (c.astype(dtype) for c in nrm)
            self.vx, self.vy, self.vz = (c.astype(dtype) for c in V)
            c = nrm[0] * V[0] + nrm[1] * V[1] + nrm[2] * V[2]  # n . V >= 0 (normals face the camera)
            self.c = c.astype(dtype)
        bias_deg = params.angle_bias_deg
        b = math.radians(bias_deg)
        self.cos_b = dtype(math.cos(b))
        self.sin_b = dtype(math.sin(b))
        self.tan_b = dtype(math.tan(b))
        self.biased = bias_deg != 0.0
        self.tangent_bias = params.angle_bias_mode == "tangent"
        self.quadratic = params.falloff == "quadratic"
        self.clamp = params.offscreen == "clamp"
        self.edge = params.offscreen == "edge_depth"
        self.tiny = dtype(np.finfo(dtype).tiny)
        self.depth_r = prep.depth_r
        self._scratch = None  # sample()'s work arrays, allocated at the first sample

    def _biased_sine(self, Tz, Txy2, inv_T):
        """sin h0 of the tangent (Tz, |Txy|) by angle_bias_mode; ``inv_T = 1 / |T|`` (step 5)."""
        if self.tangent_bias:
            # tan h0 = tan t + tan b:  sin h0 = (Tz + tan b |Txy|) / sqrt(|Txy|^2 + (Tz + tan b |Txy|)^2)
            num = np.sqrt(Txy2)
            num *= self.tan_b
            num += Tz
            # num^2 overflows where |T| is huge (a sample far behind, e.g. sky, in float32) and tan b
            # large (bias near 90 deg): there the ratio is formed from num's scale instead,
            # sign(num) / sqrt(1 + (|Txy| / num)^2). Everywhere else the bits are those of the plain form.
            with np.errstate(over="ignore"):
                den = Txy2 + num * num
            big = np.isinf(den)
            den += self.tiny
            out = num / np.sqrt(den)
            if big.any():
                q = np.sqrt(Txy2[big]) / num[big]
                out[big] = np.sign(num[big]) / np.sqrt(1 + q * q)
            return out
        sin_t = Tz * inv_T
        if not self.biased:
            return sin_t
        cos_t = np.sqrt(Txy2) * inv_T  # cos t = |T.xy| / |T| >= 0 (t in [-90, 90] deg)
        sin_tb = sin_t * self.cos_b
        sin_tb += cos_t * self.sin_b  # sin(t + b) = sin t cos b + cos t sin b
        return sin_tb

    def horizon(self, ux: np.ndarray, uy: np.ndarray):
        """``tangent="direction"``: ``(sin h0, defined)`` of one direction, step vector ``(ux, uy)`` px (y down).

        ``T = ux dPdu + (-uy) dPdv`` (dPdv points up), ``tan t = T.z / |T.xy|``, the
        horizon starting at ``t + bias`` by ``angle_bias_mode`` (``t + bias >= 90 deg``:
        ``sin h0 = 1``). Undefined where ``T = 0`` (no sample counts there).
        """
        up = -uy
        Tx = ux * self.tu[0]
        Tx += up * self.tv[0]
        Ty = ux * self.tu[1]
        Ty += up * self.tv[1]
        Tz = ux * self.tu[2]
        Tz += up * self.tv[2]
        Txy2 = Tx * Tx
        Txy2 += Ty * Ty
        T2 = Txy2 + Tz * Tz
        # 1 / |T| only where the bias mode reads it (the tangent form of the bias does not)
        inv_T = None if self.tangent_bias else 1 / np.sqrt(T2 + self.tiny)
        h0 = self._biased_sine(Tz, Txy2, inv_T)
        if not self.tangent_bias:
            h0 = np.where(Tz * inv_T >= self.cos_b, self.dtype(1), h0)
        return h0, T2 > 0

    def scratch(self, n: int):
        """Work arrays for :meth:`sample`, reused by every sample of the tile: ``(f, b, s)``, the
        first ``n`` elements of float rows (working dtype), bool rows and an index row.

        The sample's arithmetic writes into these (``out=``) instead of allocating about 40
        temporaries per sample; the same operations in the same order, so the same bits
        (docs/performance.md, "Why the march is written as it is").
        """
        if self._scratch is None:
            size = self.idx.size
            self._scratch = (np.empty((_NF, size), self.dtype), np.empty((_NB, size), bool),
                             np.empty(size, np.intp))
        f, b, s = self._scratch
        return f[:, :n], b[:, :n], s[:n]

    def sample(self, n: int, ox: np.ndarray, oy: np.ndarray, a_max: np.ndarray, wao: np.ndarray, *, record=None,
               active=None, horizon=None):
        """Evaluate one sample for the first ``n`` pixels at offset ``(ox, oy)`` pixels from their centres.

        Updates ``a_max`` and ``wao`` (length ``n`` views) in place. ``active``
        (optional mask) excludes pixels that do not take this sample.
        ``horizon``: with ``tangent="direction"``, the direction's ``(sin h0, defined)``
        from :meth:`horizon`; the update is then the SDK's (step 6). The state-free part
        is :meth:`terms`, the update :func:`rise`.
        """
        sin_phi, sin_tb, valid, r2 = self.terms(n, ox, oy, active=active, horizon=horizon)
        f, b, _ = self.scratch(n)
        t, delta, rises = f[2], f[11], b[1]
        np.subtract(sin_phi, sin_tb, out=delta)  # a
        rise(a_max, wao, delta, valid, np.subtract(1, r2, out=t) if self.quadratic else None, rises)
        if record is not None:
            record(n, rises, sin_phi, sin_tb)

    def terms(self, n: int, ox: np.ndarray, oy: np.ndarray, *, active=None, horizon=None):
        """The state-free part of :meth:`sample`: ``(sin_phi, sin_tb, valid, r2)`` of the first ``n`` pixels' sample.

        ``a(S) = sin_phi - sin_tb`` where ``valid`` (the sample counts), ``r2 = |D'|^2``; views of
        the work arrays (:meth:`scratch`), valid until the next call.
        """
        W, H = self.width, self.height
        f, b, s = self.scratch(n)
        colf, rowf, t, dcol, drow, g, Dz, Dx, Dy, r2, sin_phi, _ = f[:12]
        valid, bt = b
        col, row = self.col[:n], self.row[:n]
        # Snap to the texel containing (j + 0.5 + ox, i + 0.5 + oy): floor(j + 0.5 + ox) = j + floor(0.5 + ox)
        # exactly, and the right-hand side never rounds the absolute coordinate (float32: fewer texel flips).
        np.floor(np.add(ox, 0.5, out=colf), out=colf)
        colf += col
        np.floor(np.add(oy, 0.5, out=rowf), out=rowf)
        rowf += row
        ok = None
        if self.edge:
            # offscreen="edge_depth": the texel keeps its own (off-screen) centre, with the edge texel's depth.
            np.subtract(colf, col, out=dcol)
            np.subtract(rowf, row, out=drow)
            np.clip(colf, 0, W - 1, out=colf)
            np.clip(rowf, 0, H - 1, out=rowf)
        else:
            if not self.clamp:
                ok = (colf >= 0) & (colf < W) & (rowf >= 0) & (rowf < H)
            np.clip(colf, 0, W - 1, out=colf)  # clamped to the image (offscreen="clamp"; "skip" masks them)
            np.clip(rowf, 0, H - 1, out=rowf)
        if self.float_index:
            np.multiply(rowf, W, out=t)
            t += colf
            np.copyto(s, t, casting="unsafe")  # to np.take's native index type (truncation: t is whole)
        else:
            s = rowf.astype(np.intp)
            s *= W
            s += colf.astype(np.intp)
        if not self.edge:
            np.subtract(colf, col, out=dcol)
            np.subtract(rowf, row, out=drow)
        # The sample's d' (background: far, or sky_depth / R); s is in range, so "clip" only skips the check.
        np.take(self.depth_r, s, out=g, mode="clip")
        # D' = (S - P) / R from the texel offset and the depth difference:
        #   D'x = dcol (ax g + bx') - kx D'z,  D'y = -drow (ay g + by') + ky D'z,  D'z = d'_P - g
        np.subtract(self.dp[:n], g, out=Dz)
        if self.ortho:
            np.multiply(dcol, self.bx, out=Dx)
            np.multiply(drow, -self.by, out=Dy)
        else:
            np.multiply(dcol, np.multiply(g, self.ax, out=Dx), out=Dx)
            Dx -= np.multiply(self.kx[:n], Dz, out=t)
            np.multiply(drow, np.multiply(g, -self.ay, out=Dy), out=Dy)
            Dy += np.multiply(self.ky[:n], Dz, out=t)
        np.multiply(Dx, Dx, out=r2)
        r2 += np.multiply(Dy, Dy, out=t)
        r2 += np.multiply(Dz, Dz, out=t)
        # sin(phi) = D.z / |D|   (+ tiny: no division by zero; it changes no r2 above 1e-30)
        np.divide(Dz, np.sqrt(np.add(r2, self.tiny, out=sin_phi), out=sin_phi), out=sin_phi)
        if horizon is not None:
            # The SDK's rule: the horizon h starts at h0; a sample counts when tan S > tan h, i.e.
            # sin S - sin h0 > a_max (a_max = sin h - sin h0), and adds W(r)(sin S - sin h).
            sin_tb = horizon[0][:n]
            np.less(r2, 1, out=valid)
            valid &= np.greater(r2, 0, out=bt)
            valid &= horizon[1][:n]
        else:
            # The tangent in the sample's slice (the plane through P spanned by its view vector V and D):
            #   T = (n.V) D - (n.D) V,   sin t = T.z / |T|
            nD, Tx, Ty, Tz, Txy2, T2, inv_T, sin_tb = f[12:]
            np.multiply(self.nx[:n], Dx, out=nD)
            nD += np.multiply(self.ny[:n], Dy, out=t)
            nD += np.multiply(self.nz[:n], Dz, out=t)
            c = self.c[:n]
            np.multiply(c, Dx, out=Tx)
            Tx -= np.multiply(nD, self.vx[:n], out=t)
            np.multiply(c, Dy, out=Ty)
            Ty -= np.multiply(nD, self.vy[:n], out=t)
            np.multiply(c, Dz, out=Tz)
            Tz -= np.multiply(nD, self.vz[:n], out=t)
            np.multiply(Tx, Tx, out=Txy2)
            Txy2 += np.multiply(Ty, Ty, out=t)
            np.multiply(Tz, Tz, out=T2)
            T2 += Txy2
            np.divide(1, np.sqrt(np.add(T2, self.tiny, out=inv_T), out=inv_T), out=inv_T)
            # Counts only inside the radius (r < 1), with a defined tangent (|T| > 0), and
            # (bias, "angle") while t + bias < 90 deg: beyond, sin(t + bias) is clamped to 1 and a <= 0.
            np.less(r2, 1, out=valid)
            valid &= np.greater(T2, 0, out=bt)
            if self.tangent_bias:
                sin_tb = self._biased_sine(Tz, Txy2, inv_T)
            else:  # the default, written out (no call, sin t computed once: the hot path)
                sin_t = np.multiply(Tz, inv_T, out=Tz)  # Tz is not read again
                if self.biased:
                    valid &= np.less_equal(sin_t, self.cos_b, out=bt)
                    # cos t = |T.xy| / |T| >= 0 (t in [-90, 90] deg)
                    cos_t = np.multiply(np.sqrt(Txy2, out=Txy2), inv_T, out=Txy2)
                    np.multiply(sin_t, self.cos_b, out=sin_tb)
                    sin_tb += np.multiply(cos_t, self.sin_b, out=t)  # sin(t + b) = sin t cos b + cos t sin b
                else:
                    sin_tb = sin_t
        if ok is not None:
            valid &= ok
        if active is not None:
            valid &= active
        return sin_phi, sin_tb, valid, r2


def rise(a_max, wao, delta, valid, weight, rises):
    """The sample's update of the state (step 6): if ``a > a_max``: ``WAO += W(r) (a - a_max); a_max = a``.

    ``delta`` holds ``a = sin_phi - sin_tb`` on entry and is overwritten; ``valid`` from
    :meth:`TileConstants.terms`; ``weight`` is ``1 - r2`` (``falloff="quadratic"``) or None;
    ``rises`` (a bool array like ``valid``) receives which samples rose. ``a_max`` and ``wao``
    change in place. A sample that does not rise adds an exact zero to both.
    """
    delta -= a_max
    np.greater(delta, 0, out=rises)
    rises &= valid
    delta *= rises
    a_max += delta
    if weight is not None:
        delta *= weight
    wao += delta
