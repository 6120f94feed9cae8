"""The converged march with conservative skipping (docs/algorithm.md, "Skipping samples that cannot rise").

:func:`march_tile` returns, for one tile of pixels, the same sums ``sum_k WAO_k``
as the plain converged march (:func:`hbao_ref.converged.plain_march`), bit for
bit, evaluating the sample update only where a sample may raise the horizon.
A sample that does not rise changes neither ``a_max`` nor ``WAO`` (both gain an
exact zero), so leaving it out changes no bit. Per direction:

1. step 1 (:data:`FIRST` - 1 steps) runs plainly for every pixel;
2. the remaining steps are cut into blocks of 1, 2, 4, 8 steps
   (:data:`PER_OCTAVE` blocks per doubling of the step, at most :data:`LONGEST`);
   a block's nearest depth, read from window minima of the depth along the
   direction (:func:`_window_mins`, float32 rounded down), and its smallest
   ``|w|`` decide whether ``sin(phi) > T`` is possible for any of its samples
   (:class:`_BlockTest`), where ``T = a_max + floor`` and the floor bounds
   ``sin(t + bias)`` from below (:class:`_Bounds`): the larger of the slice
   tangent's elevation along the direction less how far the snapped texels
   turn the slice (a Lipschitz bound in the angle), and the smaller of its
   values at the ends of the arc of the offsets' angles (:meth:`_Bounds.arc_floor`);
   a pixel for which it is not skips the block;
3. in the blocks that remain, each sample's ``sin(phi)`` is computed with the
   sample's own arithmetic and compared with the block's own ``T``: for a pixel
   whose block lies in the image at the block's offsets themselves, for the
   others at the clamped texels, with the exact floor of each clamped texel's
   own slice;
4. the samples left (1 % of all on bunny_1600 at bias 30 deg) are evaluated
   in one :meth:`TileConstants.terms` call per direction on gathered copies of
   their pixels' constants (elementwise IEEE arithmetic does not depend on which
   other pixels share an array), and then take the sample's update
   (:func:`hbao_ref.march.rise`, the very code of :meth:`TileConstants.sample`)
   each pixel's in step order, in rounds on arrays of the candidates alone
   (:func:`_rounds`): round ``i`` updates every pixel's ``i``-th candidate.

A tile whose blocks mostly have to be marched (after two directions, more than
:data:`NEED_LIMIT` of the samples judged; at a small bias every plane sits at its
horizon) marches its other directions plainly, which is then cheaper.
The horizon used to judge is the one after step 1 (it only grows, so a later one
would skip more), less a margin (:data:`MARGIN64`) that covers the rounding of
the sample's values against the bounds' exact arithmetic. tests/test_converged_skip.py
holds the result equal to the plain march on the bundled scenes. Settings without
a bound here (``offscreen="edge_depth"``; ``angle_bias_mode="tangent"`` with the
slice tangent; a camera with both ``ax`` and ``bx``) run the plain march (:func:`supported`).
Conventions: docs/conventions.md.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .march import TileConstants, rise
from .params import HBAOParams

__all__ = ["march_tile", "supported"]

#: Blocks per doubling of the step (geometric blocks) and the longest block (8: 6 % less time than 16 on
#: bunny_1600 at bias 30 deg, one window doubling fewer and fewer samples to check; 4 and 32: 20 % more).
PER_OCTAVE = 2
LONGEST = 8
#: Steps below this run plainly (the snapped texels of the first step turn the slice most).
FIRST = 2
#: Bounds within this much of ``a_max`` (float64; float32: MARGIN32) are treated as reaching it: the
#: bound is exact arithmetic, the sample's value carries rounding.
MARGIN64 = 1e-9
MARGIN32 = 1e-3
#: Pixels whose tangent's angle may turn faster than this per radian of direction, or that face the
#: view more grazingly than MIN_FACING, are never skipped (their bounds would be loose or ill-conditioned).
MAX_TURN = 1e4
MIN_FACING = 1e-3
#: After two directions, a tile whose blocks had to be marched for more than this fraction of the
#: samples judged marches its other directions plainly. On bunny_1600 (one worker) 0.6 against 0.3:
#: rows 900-939 at bias 30 deg 4.8 s against 6.3-6.8 s; rows 590-599 at bias 10 deg 1.27 s against
#: 1.97 s CPU, at bias 0 2.2 s against 2.3 s (0.5 and 0.7 within 5 % of 0.6; never plain: 8.7 s).
NEED_LIMIT = 0.6
#: The scales (``d'_P``, ``|q_P.xy|``, ``|w|``) within which the block test's products can neither
#: overflow nor underflow where its answer matters (:class:`_BlockTest`); a tile or direction outside
#: them marches plainly.
TAME = (1e-100, 1e100)

_PER_PIXEL = ("idx", "col", "row", "dp", "kx", "ky", "nx", "ny", "nz", "vx", "vy", "vz", "c")


def supported(params: HBAOParams, camera) -> bool:
    """Whether :func:`march_tile` has a bound for these settings (else the plain march runs).

    Conventions: docs/conventions.md.
    """
    if params.offscreen == "edge_depth":
        return False
    if params.tangent != "direction" and params.angle_bias_mode == "tangent":
        return False
    ax, bx, ay, by = camera.unproject_coefficients()
    return (bx == 0 and by == 0) or (ax == 0 and ay == 0)


def _subset(tc: TileConstants, sub: np.ndarray) -> TileConstants:
    """A copy of ``tc`` holding only the pixels ``sub`` (in that order), with its own work arrays."""
    out = copy.copy(tc)
    for name in _PER_PIXEL:
        v = getattr(tc, name, None)
        if v is not None:
            setattr(out, name, v[sub])
    if tc.direction:
        out.tu = tuple(v[sub] for v in tc.tu)
        out.tv = tuple(v[sub] for v in tc.tv)
    out._scratch = None
    return out


class _Bounds:
    """Per-pixel constants of the bound (float64): lateral scale, slice-tangent terms."""

    def __init__(self, prep, tc: TileConstants, params: HBAOParams):
        cam = prep.camera
        ax, bx, ay, by = cam.unproject_coefficients()
        if cam.ortho:
            # D'xy = (dcol bx', -drow by') exactly (bx' = bx / R).
            ex, ey = bx / prep.radius, by / prep.radius
        else:
            # D' = g' q_S - d'_P q_P on the pixels' rays q = (ax (x - cx), -ay (y - cy), -1).
            ex, ey = ax, ay
        self.ex, self.ey, self.ortho = ex, ey, cam.ortho
        # |q_P.xy|, q_P = P' / d'_P the pixel's ray (perspective)
        self.kx, self.ky = tc.kx.astype(np.float64), tc.ky.astype(np.float64)
        self.direction = tc.direction
        if tc.direction:
            return
        n = [v.astype(np.float64) for v in (tc.nx, tc.ny, tc.nz)]
        V = [v.astype(np.float64) for v in (tc.vx, tc.vy, tc.vz)]
        c = tc.c.astype(np.float64)
        # The slice of a texel offset at angle psi (x right, y up) holds V and E = (ex cos psi, ey sin psi, 0);
        # its tangent is T(psi) = c E - (n.E) V = cos psi A + sin psi B.
        A = [c * ex * (k == 0) - n[0] * ex * V[k] for k in range(3)]
        B = [c * ey * (k == 1) - n[1] * ey * V[k] for k in range(3)]
        self.A, self.B = A, B
        aa = sum(a * a for a in A)
        bb = sum(b * b for b in B)
        ab = sum(a * b for a, b in zip(A, B))
        tr, det = aa + bb, aa * bb - ab * ab
        disc = np.sqrt(np.maximum(tr * tr - 4 * det, 0))
        lo = np.maximum((tr - disc) / 2, 0)
        hi = (tr + disc) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            turn = np.sqrt(hi / lo)  # |dT^/dpsi| <= sigma_max / sigma_min of [A B]
        self.turn = np.where((lo > 0) & (c >= MIN_FACING) & (turn <= MAX_TURN), turn, np.inf)
        self.b = math.radians(params.angle_bias_deg)
        # The lowest point of the great circle that T(psi) / |T| runs along (sin t is its elevation):
        # T(psi*) is along -(z - (z.N) N), N = A x B, i.e. G [alpha, beta] = [-A.z, -B.z] (G = [A B]'[A B]).
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = (B[2] * ab - A[2] * bb) / det
            beta = (A[2] * ab - B[2] * aa) / det
        self.psi_low = np.arctan2(beta, alpha)
        # slice_floor's terms, NaN where the tangent is ill-conditioned (its floor is then -1)
        bad = np.where(np.isfinite(self.turn), 0.0, np.nan)
        self.AB = [(a + bad, b + bad) for a, b in zip(A, B)]

    def slice_floor(self, pix, dcol, drow, fixed=None):
        """sin(t + bias) of the slices of texel offsets ``(dcol, drow)`` (y down) at pixels ``pix``,
        in exact arithmetic; -1 where the tangent is ill-conditioned (no bound). ``fixed``: the
        direction tangent's value (``tangent="direction"``), returned as is."""
        if fixed is not None:
            return fixed
        T = []
        for a, b in self.AB:
            t = dcol * a[pix]
            t -= drow * b[pix]
            T.append(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            Txy2 = T[0] * T[0]
            Txy2 += T[1] * T[1]
            inv = T[2] * T[2]
            inv += Txy2
            np.sqrt(inv, out=inv)
            np.divide(1, inv, out=inv)
            low = T[2] * math.cos(self.b)
            low += np.sqrt(Txy2, out=Txy2) * math.sin(self.b)
            low *= inv  # sin(t + b) = (T.z cos b + |T.xy| sin b) / |T|
            # sin t > cos b: t + bias >= 90 deg, where the sample does not count (1 is above any sin(phi))
            T[2] *= inv
            low[T[2] > math.cos(self.b)] = 1.0
        low[~np.isfinite(low)] = -1.0
        return low

    def arc_floor(self, lo: float, hi: float):
        """A floor of ``sin(t + bias)`` over the slices of every offset angle in ``[lo, hi]`` (x right, y up).

        As ``psi`` runs over ``[lo, hi]``, ``T(psi) / |T|`` runs monotonically along an arc of one great
        circle, on which ``sin t`` is a sinusoid: unless the arc holds its lowest point, ``t`` is
        smallest at an end, and ``sin(t + bias)`` (1 where ``t + bias >= 90 deg``) grows with ``t``.
        ``-inf`` (no floor) where the arc holds it or the tangent is ill-conditioned.
        """
        f = np.minimum(self.tangent_floor(math.cos(lo), -math.sin(lo)), self.tangent_floor(math.cos(hi), -math.sin(hi)))
        inside = np.mod(self.psi_low - lo, 2 * math.pi) <= hi - lo
        f[inside | ~np.isfinite(self.turn) | ~np.isfinite(self.psi_low)] = -np.inf
        return f

    def tangent_floor(self, c: float, s: float):
        """``sin(tau(theta))``, ``tau = t + bias`` of the slice along the direction ``(c, s)`` (y down); -1 where undefined.

        ``sin(t + b) = sin t cos b + cos t sin b`` with ``cos t = sqrt(1 - sin^2 t) >= 0`` (no arcsin, sin).
        """
        cth, sth = c, -s
        T = [cth * a + sth * b for a, b in zip(self.A, self.B)]
        with np.errstate(divide="ignore", invalid="ignore"):
            sin_t = np.clip(T[2] / np.sqrt(T[0] * T[0] + T[1] * T[1] + T[2] * T[2]), -1, 1)
        low = sin_t * math.cos(self.b)
        low += np.sqrt(1 - sin_t * sin_t) * math.sin(self.b)
        return np.where(np.isfinite(low), low, -1.0)


def _blocks(first, m_max):
    """The blocks ``(m0, m1, L)`` of steps ``first..m_max``: lengths ``L`` powers of two near m0 / PER_OCTAVE."""
    out = []
    m0 = first
    while m0 <= m_max:
        L = 1
        while 2 * L <= min(m0 / PER_OCTAVE, LONGEST):
            L *= 2
        out.append((m0, min(m0 + L, m_max + 1), L))
        m0 += L
    return out


def _window_mins(base, ocol, orow, longest):
    """``{L: M_L}`` over the padded box ``base`` (depths, clamped to the image) for one direction.

    ``M_L[q]`` is at most the depth of every texel ``q + o[m0 + j] - o[m0]``, ``j < L``, for every
    block start ``m0``: ``M_1`` is the depth itself and ``M_2L[q] = min(M_L[q], M_L[q + d])`` over
    every difference ``d = o[m + L] - o[m]`` of the direction's offsets (one or two values), so that
    ``M_L`` bounds a superset of each block's texels; one or two passes over the box per doubling.
    Entries within ``2 * longest`` of the box's edge are not bounds (never read: see ``pad``).
    """
    h, w = base.shape
    out = {1: base}
    M = base
    L = 1
    while L < longest:
        deltas = sorted(set(zip((orow[L:] - orow[:-L]).tolist(), (ocol[L:] - ocol[:-L]).tolist())))
        N2 = np.empty_like(M)
        for i, (dr, dc) in enumerate(deltas):
            ys, ye = max(0, -dr), min(h, h - dr)
            xs, xe = max(0, -dc), min(w, w - dc)
            if i == 0:
                # N2 = min(M, M shifted) where both exist, M itself on the strips around (no full copy)
                np.minimum(M[ys:ye, xs:xe], M[ys + dr:ye + dr, xs + dc:xe + dc], out=N2[ys:ye, xs:xe])
                N2[:ys] = M[:ys]
                N2[ye:] = M[ye:]
                N2[ys:ye, :xs] = M[ys:ye, :xs]
                N2[ys:ye, xe:] = M[ys:ye, xe:]
            else:
                np.minimum(N2[ys:ye, xs:xe], M[ys + dr:ye + dr, xs + dc:xe + dc], out=N2[ys:ye, xs:xe])
        L *= 2
        M = N2
        out[L] = M
    return out


def march_tile(prep, tc: TileConstants, r: np.ndarray, N: int, dt, params: HBAOParams, m_limit, *,
               stats=None) -> np.ndarray:
    """``sum_k WAO_k`` of the tile's pixels (sorted by radius, descending), as the plain march computes it.

    ``m_limit(c, s, unit)``: the plain march's last step of a direction. Conventions: docs/conventions.md.
    """
    cam = prep.camera
    H, W = cam.shape
    margin = MARGIN64 if np.dtype(dt) == np.float64 else MARGIN32
    bd = _Bounds(prep, tc, params)
    size = tc.idx.size
    row = tc.idx // W
    col = tc.idx % W
    dp = tc.dp.astype(np.float64)
    qxy = np.hypot(bd.kx, bd.ky)  # |q_P.xy| (see _BlockTest)
    # The block test's products stay finite and normal for these scales (see _BlockTest); otherwise plainly.
    tame = size > 0 and TAME[0] <= float(dp.min()) and float(dp.max()) <= TAME[1] and float(qxy.max()) <= TAME[1]
    # The tile's depths, padded by the reach of its longest march (clamped to the image), once for all directions.
    reach = int(math.floor(r[0])) + 2 if r.size else 2
    pad = 2 * LONGEST + 2
    ya, yb = int(row.min()) - reach - pad, int(row.max()) + reach + pad + 1
    xa, xb = int(col.min()) - reach - pad, int(col.max()) + reach + pad + 1
    depth2d = prep.depth_r.reshape(H, W)
    base = depth2d[np.clip(np.arange(ya, yb), 0, H - 1)[:, None], np.clip(np.arange(xa, xb), 0, W - 1)[None, :]]
    # In float32 rounded down (a lower bound of every depth; inf stays inf): the window minima move half
    # the bytes of float64.
    base32 = base.astype(np.float32)
    fix = base32 > base
    base32[fix] = np.nextafter(base32[fix], np.float32(-np.inf))
    base = base32
    # Per direction, the rows/columns of base around the tile swept by its offsets (see below).
    reach_y0, reach_y1 = int(row.min()) - ya - pad, int(row.max()) - ya + pad + 1
    reach_x0, reach_x1 = int(col.min()) - xa - pad, int(col.max()) - xa + pad + 1
    total = np.zeros(size, dt)
    judged = [0, 0]  # samples judged by the block bounds, and those in blocks that had to be marched
    for k in range(N):
        theta = 2 * math.pi * k / N
        c, s = math.cos(theta), -math.sin(theta)
        unit = 1.0 / max(abs(c), abs(s))
        m_max = m_limit(c, s, unit)
        counts = np.searchsorted(-r, -(np.arange(1, m_max + 1) * unit), side="right")
        horizon = None
        if tc.direction:
            horizon = tc.horizon(np.full(size, dt(c), dtype=dt), np.full(size, dt(s), dtype=dt))
            # The SDK's rule compares with sin h0 itself; undefined tangents never count (treated as 1).
            low0 = np.where(horizon[1], horizon[0].astype(np.float64), 1.0)
        else:
            low0 = bd.tangent_floor(c, s)
            turn = bd.turn
        a_max = np.zeros(size, dt)
        wao = np.zeros(size, dt)

        def plain(m0, m1, sub=None):
            """Steps m0..m1-1 with the plain sample update, for all pixels or the subset ``sub``."""
            if sub is None:
                t, am, wa, cnt = tc, a_max, wao, counts
            else:
                t = _subset(tc, sub)
                am, wa = a_max[sub], wao[sub]
                cnt = np.searchsorted(-r[sub], -(np.arange(1, m_max + 1) * unit), side="right")
            hz = None
            if horizon is not None:
                hz = horizon if sub is None else (horizon[0][sub], horizon[1][sub])
            for m in range(m0, m1):
                n = int(cnt[m - 1])
                if n == 0:
                    break
                d = dt(m * unit)
                t.sample(n, np.full(n, d * dt(c), dtype=dt), np.full(n, d * dt(s), dtype=dt), am[:n], wa[:n],
                         horizon=hz)
            if sub is not None:
                a_max[sub] = am
                wao[sub] = wa

        if not tame or judged[1] > NEED_LIMIT * judged[0] and k >= 2:
            # Most blocks had to be marched (a small bias: every plane is at its horizon): the plain
            # march is cheaper than judging them, and gives the same bits.
            plain(1, m_max + 1)
            total += wao
            continue
        first = min(FIRST, m_max + 1)
        plain(1, first)
        if first > m_max or counts[first - 1] == 0:
            total += wao
            continue
        # The texel offsets of every step (the same for every pixel): what sample() snaps to.
        ms = np.arange(1, m_max + 1)
        dist = (ms * unit).astype(dt)
        ocol = np.floor(dist * dt(c) + dt(0.5)).astype(np.int64)
        orow = np.floor(dist * dt(s) + dt(0.5)).astype(np.int64)
        ocol_t, orow_t, ooff = ocol.astype(dt), orow.astype(dt), orow * W + ocol
        wlen = np.hypot(bd.ex * ocol, bd.ey * orow)  # |w| of each step (see _BlockTest)
        if not TAME[0] <= float(wlen[first - 1:].min()) <= float(wlen.max()) <= TAME[1]:
            plain(first, m_max + 1)
            total += wao
            continue
        qpar = None if bd.ortho else _qpar(bd, qxy, ocol[first - 1:], orow[first - 1:])
        if not tc.direction:
            # How far each offset's angle (x right, y up) turns from the direction's, signed, and its size
            # (plus rounding room): what the slice tangent's floors allow for.
            sdev = np.angle(np.exp(1j * (np.arctan2(-orow, ocol) - theta)))
            dev = np.abs(sdev) + 1e-9
        # The last step at which a pixel's texels are still in the image (offsets are monotone per axis);
        # a block beyond it is marched plainly (clamped or skipped texels have no bound here).
        last = np.full(size, m_max)
        for o, pos, extent in ((ocol, col, W), (orow, row, H)):
            if o[-1] > 0:
                last = np.minimum(last, np.searchsorted(o, extent - 1 - pos, side="right"))
            elif o[-1] < 0:
                last = np.minimum(last, np.searchsorted(-o, pos, side="right"))
        blocks = _blocks(first, m_max)
        # The windows are needed at the block starts p + o[m0] only: the tile swept along the direction.
        longest = max(L for _, _, L in blocks)
        y0 = int(min(0, orow.min())) + reach_y0
        y1 = int(max(0, orow.max())) + reach_y1
        x0 = int(min(0, ocol.min())) + reach_x0
        x1 = int(max(0, ocol.max())) + reach_x1
        wins = _window_mins(np.ascontiguousarray(base[y0:y1, x0:x1]), ocol, orow, longest)
        dbw = x1 - x0
        # Each pixel's texel at the nearest offset of the direction (>= 0): a block's window is read through a
        # view starting at its own offset (np.take of a view: 25 % less time than indexing with a sum).
        omin = int((orow * dbw + ocol).min())
        dorigin = (row - ya - y0) * dbw + (col - xa - x0) + omin
        # Candidates: the samples that may rise, judged against the horizon after the first steps (it only
        # grows, so a later horizon would leave fewer). Each block is judged first by a bound from its
        # nearest depth, then the samples of the blocks that pass by their own sin(phi).
        floor_a = a_max.astype(np.float64) - margin
        lift = floor_a + low0
        # One T per pixel for the block test of every block (the smallest: at the largest turn of the
        # offsets; with the arc's floor where it is larger); the samples of a block that passes are
        # judged against the block's own T.
        T_dir = lift
        if not tc.direction:
            # The floor over the arc of every offset's angle (steps from `first` on), where it beats the
            # Lipschitz one: a pixel then judges a block against the larger of the two.
            arc = sdev[first - 1:]
            lift_arc = floor_a + bd.arc_floor(theta + float(arc.min()) - 1e-9, theta + float(arc.max()) + 1e-9)
            T_dir = np.maximum(lift - turn * float(dev[first - 1:].max()), lift_arc)
        test = _BlockTest(T_dir, dp, qpar, bd.ortho)
        cand_pix, cand_step = [], []
        for m0, m1, L in blocks:
            n = int(counts[m0 - 1])
            if n == 0:
                break
            j = slice(m0 - 1, m1 - 1)
            gflat = wins[L].reshape(-1)
            dz = dp[:n] - np.take(gflat[int(orow[m0 - 1]) * dbw + int(ocol[m0 - 1]) - omin:], dorigin[:n])
            with np.errstate(invalid="ignore", over="ignore"):  # see _BlockTest.need
                need = test.need(dz, float(wlen[j].min()))
            need |= last[:n] < m1 - 1
            sub = np.flatnonzero(need)
            judged[0] += n * (m1 - m0)
            judged[1] += sub.size * (m1 - m0)
            if stats is not None:
                stats[0] += n * (m1 - m0)
                stats[1] += sub.size * (m1 - m0)
            if sub.size == 0:
                continue
            # sin(t + bias) >= sin(tau) - turn * angle (sin is 1-Lipschitz; tau within turn * angle), so a
            # sample may rise only if sin(phi) > a_max + sin(tau) - turn * angle =: T (or the arc's floor).
            T = lift[sub]
            if not tc.direction:
                T -= turn[sub] * float(dev[j].max())
                np.maximum(T, lift_arc[sub], out=T)
            # The block's samples of these pixels, up to sin(phi), by the sample's own arithmetic: for the
            # pixels whose texels all lie in the image, at the block's offsets themselves (nothing to clamp:
            # 13 fewer passes over the samples); for the others at the clamped texels.
            inner = last[sub] >= m1 - 1
            steps = np.arange(m0, m1)[:, None]
            for grp, Tg, edge in ((sub[inner], T[inner], False), (sub[~inner], T[~inner], True)):
                if grp.size == 0:
                    continue
                if edge:
                    ls = last[grp][None, :]
                    cs, rws = col[grp][None, :], row[grp][None, :]
                    cc = np.clip(cs + ocol[j, None], 0, W - 1)
                    rr = np.clip(rws + orow[j, None], 0, H - 1)
                    g = prep.depth_r[rr * W + cc]
                    dcol = (cc - cs).astype(dt)
                    drow = (rr - rws).astype(dt)
                else:
                    g = prep.depth_r[tc.idx[grp][None, :] + ooff[j, None]]
                    dcol, drow = ocol_t[j, None], orow_t[j, None]
                Dz = tc.dp[grp][None, :] - g
                if cam.ortho:
                    Dx = np.broadcast_to(dcol * tc.bx, Dz.shape)
                    Dy = np.broadcast_to(drow * -tc.by, Dz.shape)
                else:
                    Dx = dcol * (g * tc.ax)
                    Dx -= tc.kx[grp][None, :] * Dz
                    Dy = drow * (g * -tc.ay)
                    Dy += tc.ky[grp][None, :] * Dz
                r2 = Dx * Dx
                r2 += Dy * Dy
                r2 += Dz * Dz
                # A sample may rise only where it counts (r2 < 1) and sin(phi) - low > a_max; outside the
                # image (clamped texels, where the tangent bound does not hold) every sample is a candidate.
                sin_phi = Dz / np.sqrt(r2 + tc.tiny)
                ok = sin_phi > Tg[None, :]  # the block's own T
                if edge:
                    # Clamped texels turn the slice arbitrarily: there, sin(t + bias) of the texel's own slice,
                    # computed for the whole block (on bunny_1600 92 % of these samples are clamped).
                    low_o = bd.slice_floor(grp[None, :], dcol.astype(np.float64), drow.astype(np.float64),
                                           low0[grp][None, :] if tc.direction else None)
                    ok = np.where(ls < steps, sin_phi - low_o > floor_a[grp][None, :], ok)
                ok &= r2 < 1
                if grp[-1] >= counts[m1 - 2]:  # some of these pixels' radii end inside the block
                    ok &= steps * unit <= r[grp][None, :]
                si, pi = np.divmod(np.flatnonzero(ok), grp.size)  # np.nonzero's, 4x faster on these arrays
                cand_pix.append(grp[pi])
                cand_step.append(si + m0)
        pix = np.concatenate(cand_pix) if cand_pix else np.zeros(0, np.int64)
        if pix.size:
            stp = np.concatenate(cand_step)
            if stats is not None:
                stats[2] += pix.size
            _rounds(tc, pix, stp, unit, dt(c), dt(s), a_max, wao, horizon)
        total += wao
    return total


def _rounds(tc: TileConstants, pix, stp, unit, c, s, a_max, wao, horizon):
    """The plain update of the candidates ``(pix, stp)`` (pixel, step) of one direction, each pixel's in step order.

    The state-free terms of every candidate come from one :meth:`TileConstants.terms` call on the
    candidates' gathered constants (elementwise IEEE arithmetic does not depend on which other
    pixels share an array); then round ``i`` applies :func:`hbao_ref.march.rise` to every pixel's
    ``i``-th candidate, on arrays of the candidates alone. A candidate that does not count
    (``valid`` false) or whose ``a <= 0`` cannot rise (``a_max >= 0``) and is left out.
    """
    dt = tc.dtype
    # The candidates come in step order per pixel (blocks in order, each step-major): a stable sort by pixel.
    # (As 16-bit keys where the tile allows: NumPy's stable sort is then a radix sort, 45 % faster here.)
    order = np.argsort(pix.astype(np.uint16) if tc.idx.size <= 1 << 16 else pix, kind="stable")
    pix, stp = pix[order], stp[order]
    t = _subset(tc, pix)
    d = (stp * unit).astype(dt)
    hz = None if horizon is None else (horizon[0][pix], horizon[1][pix])
    sin_phi, sin_tb, valid, r2 = t.terms(pix.size, d * c, d * s, horizon=hz)
    a = sin_phi - sin_tb
    keep = valid & (a > 0)
    pix, a = pix[keep], a[keep]
    if pix.size == 0:
        return
    w = np.subtract(1, r2[keep]) if tc.quadratic else None
    # Slots: the pixels with candidates, by their number of candidates (descending), so that the
    # pixels still taking a candidate in round i are a prefix of the slots.
    starts = np.flatnonzero(np.r_[True, pix[1:] != pix[:-1]])
    count = np.diff(np.r_[starts, pix.size])
    by_count = np.argsort(-count, kind="stable")
    upix = pix[starts[by_count]]
    slot = np.empty(count.size, np.int64)
    slot[by_count] = np.arange(count.size)
    rank = np.arange(pix.size) - np.repeat(starts, count)
    # Candidates in (round, slot) order: round i is the run over slots 0 .. n_i - 1 (no sort needed).
    n_round = np.bincount(rank, minlength=int(count.max()))
    dest = np.r_[0, np.cumsum(n_round)[:-1]][rank] + np.repeat(slot, count)
    a_r = np.empty_like(a)
    a_r[dest] = a
    a = a_r
    if w is not None:
        w_r = np.empty_like(w)
        w_r[dest] = w
        w = w_r
    am, wa = a_max[upix], wao[upix]
    rises = np.empty(upix.size, bool)
    lo = 0
    for n in n_round.tolist():
        hi = lo + n
        delta = a[lo:hi].copy()
        rise(am[:n], wa[:n], delta, True, None if w is None else w[lo:hi], rises[:n])
        lo = hi
    a_max[upix] = am
    wao[upix] = wa


def _qpar(bd: _Bounds, qxy, ocol, orow):
    """An upper bound of ``q_P . w / |w|`` over the offsets ``(ocol, orow)`` (none zero), per pixel.

    ``q_P = (kx, -ky)`` and ``w = (ex ocol, -ey orow)``, so ``q_P . w / |w| = kx ux + ky uy`` with
    ``(ux, uy) = (ex ocol, ey orow) / |w|``: each term at its extreme over the offsets, and at most
    ``|q_P|``.
    """
    wlen = np.hypot(bd.ex * ocol, bd.ey * orow)
    ux = bd.ex * ocol / wlen
    uy = bd.ey * orow / wlen
    q = np.maximum(bd.kx * ux.min(), bd.kx * ux.max())
    q += np.maximum(bd.ky * uy.min(), bd.ky * uy.max())
    return np.minimum(q, qxy, out=q)


class _BlockTest:
    """Whether a block may hold a valid sample (``|D'| < 1``) with ``sin(phi) > T``, from its largest ``D'z``.

    A sample at texel offset ``w = (ax dcol, -ay drow, 0)`` (perspective) lies on the ray
    ``q_S = q_P + w``, so ``D' = g' w - D'z q_P`` exactly (``g' = d'_P - D'z`` its depth) and
    ``|D'.xy| >= D'.xy . w / |w| = g' |w| - D'z q_P . w / |w|``. ``T > 0``: ``sin(phi) > T`` needs
    ``D'z > 0`` and ``D'z sqrt(1 - T^2) > T |D'.xy|``, hence ``D'z (sqrt(1 - T^2) + T qpar) > T g' |w|``
    with ``qpar >= q_P . w / |w|`` (:func:`_qpar`); over a block the left side is largest at the largest
    ``D'z`` and the right side smallest at the nearest depth (``d'_P - dz``) and smallest ``|w|``.
    Orthographic: ``D'.xy = w'`` exactly, so ``D'z sqrt(1 - T^2) > T |w'|``. ``T <= 0``: ``sin(phi) > T``
    with ``|D'| < 1`` needs ``D'z > T |D'| > T``.

    Written as ``dz (F + T+ |w|) > T+ d'_P |w| + T-`` (``T+ = max(T, 0)``, ``T- = min(T, 0)``, ``F =
    sqrt(1 - T^2) + T qpar`` where ``T > 0``, else 1), whose per-pixel terms are formed once per
    direction: a block costs one window read and six operations. Against the bound ``D'z / sqrt(D'z^2 +
    (g' |w| - |D'z| |q_P.xy|)^2)`` with one ``T`` per block this leaves fewer samples to check and
    takes less time (docs/performance.md, "Skipping samples that cannot rise").
    """

    def __init__(self, T, dp, qpar, ortho):
        with np.errstate(invalid="ignore", over="ignore"):
            pos = T > 0
            S = np.multiply(T, T)
            np.subtract(1, S, out=S)
            np.maximum(S, 0, out=S)
            np.sqrt(S, out=S)
            if qpar is not None:
                S += T * qpar
            self.F = np.where(pos, S, 1.0)
            self.Tp = np.where(pos, T, 0.0)
            self.Tdp = self.Tp if ortho else self.Tp * dp
            self.Tn = np.where(pos, 0.0, T)
            self.ortho = ortho

    def need(self, dz, wmin):
        """For the first ``dz.size`` pixels, whose blocks' largest ``D'z`` is ``dz`` and smallest ``|w|`` ``wmin``.

        NaN (a block of background, ``dz = -inf``, at ``F + T+ |w| = 0``) says no, rightly: no sample
        counts there. The caller ignores the invalid-value warning of that case.
        """
        n = dz.size
        x = np.multiply(self.Tp[:n], wmin)
        x += self.F[:n]
        x *= dz
        y = np.multiply(self.Tdp[:n], wmin)
        y += self.Tn[:n]
        return x > y
