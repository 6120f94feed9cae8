"""Tests of hbao_ref.blur: the cross bilateral blur and the joint bilateral upsampling blur.

The slow per-pixel loop versions in ``tests/reference/blur.py`` follow the docstrings of
``hbao_ref.blur`` literally (one pixel, one tap at a time, Python floats and ``math.exp``); the
vectorised functions are held equal to them to 1e-12 in float64. Conventions: ``docs/conventions.md``; numbers: ``docs/blur.md``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from hbao_ref.blur import (
    bilateral_upsample_blur,
    cross_bilateral_blur,
    half_resolution_shape,
    sigma_range_from_sharpness,
    sigma_spatial_from_blur_falloff,
)
from hbao_ref.params import BlurParams
from reference.blur import footprint, half_centre, ref_blur, ref_upsample

EPS64 = np.finfo(np.float64).eps


# --------------------------------------------------------------------------------------------------
# Scenes


def _random_scene(shape, seed, *, bg_fraction=0.15, lo=1.0, hi=1.5):
    g = np.random.default_rng(seed)
    ao = g.random(shape)
    depth = lo + (hi - lo) * g.random(shape)
    bg = g.random(shape) < bg_fraction
    junk = g.choice(np.array([np.nan, np.inf, -np.inf, 0.0, -1.0]), size=shape)
    depth = np.where(bg, junk, depth)
    ao = np.where(bg & (g.random(shape) < 0.5), np.nan, ao)  # AO at background is never read
    return ao, depth


def _upsample_scene(shape_full, seed, *, bg_fraction=0.15):
    _, depth_f = _random_scene(shape_full, seed, bg_fraction=bg_fraction)
    ao_h, depth_h = _random_scene(half_resolution_shape(shape_full), seed + 1000, bg_fraction=bg_fraction)
    return ao_h, depth_h, depth_f


def _sigma1_sq(r, sigma):
    """Second moment sum_k k^2 s_k / sum_k s_k of the truncated 1-D spatial kernel."""
    k = np.arange(-r, r + 1)
    s = np.exp(-(k * k) / (2 * sigma * sigma))
    return float((k * k * s).sum() / s.sum())


# --------------------------------------------------------------------------------------------------
# Vectorised == slow reference (float64, 1e-12)

GRID = [
    dict(border=b, mode=m, separable=s, r=r)
    for b in ("nearest", "skip")
    for m in ("relative", "absolute")
    for s in (True, False)
    for r in (0, 2, 3)
]


def _ids(c):
    return f"{c['border']}-{c['mode']}-{'sep' if c['separable'] else 'exact'}-r{c['r']}"


@pytest.mark.parametrize("cfg", GRID, ids=_ids)
def test_blur_matches_reference(cfg):
    ao, depth = _random_scene((13, 11), seed=cfg["r"] + 7)
    sr = 0.08 if cfg["mode"] == "relative" else 0.1
    got = cross_bilateral_blur(ao, depth,
                               params=BlurParams(radius_px=cfg["r"], sigma_range=sr, range_mode=cfg["mode"],
                                                 separable=cfg["separable"], border=cfg["border"]))
    want = ref_blur(ao, depth, r=cfg["r"], sigma_range=sr, mode=cfg["mode"], separable=cfg["separable"],
                    border=cfg["border"])
    assert got.dtype == np.float64 and got.shape == (13, 11)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("border", ["nearest", "skip"])
def test_blur_matches_reference_wide_kernel_and_options(separable, border):
    # r = 7 (the seed's 15x15) on 13x11: the kernel is wider than the image; a custom sigma_spatial,
    # sigma_range = inf, and a finite background_depth.
    ao, depth = _random_scene((13, 11), seed=3)
    depth = np.where(np.isfinite(depth) & (depth > 1.45), 50.0, depth)  # some become background at bd=40
    for kw in (dict(sigma_range=0.05), dict(sigma_range=math.inf), dict(sigma_s=2.5, sigma_range=0.2)):
        got = cross_bilateral_blur(ao, depth,
                                   params=BlurParams(radius_px=7, sigma_spatial=kw.get("sigma_s"),
                                                     sigma_range=kw["sigma_range"], separable=separable, border=border),
                                   background_depth=40.0)
        want = ref_blur(ao, depth, r=7, sigma_s=kw.get("sigma_s"), sigma_range=kw["sigma_range"],
                        separable=separable, border=border, bd=40.0)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert np.all(got[depth >= 40.0] == 1.0)


@pytest.mark.parametrize("cfg", GRID, ids=_ids)
@pytest.mark.parametrize("shape", [(13, 11), (12, 10)], ids=["odd", "even"])
def test_upsample_matches_reference(cfg, shape):
    ao_h, depth_h, depth_f = _upsample_scene(shape, seed=cfg["r"] + 11)
    sr = 0.08 if cfg["mode"] == "relative" else 0.1
    got = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                  params=BlurParams(radius_px=cfg["r"], sigma_range=sr, range_mode=cfg["mode"],
                                                    separable=cfg["separable"], border=cfg["border"]))
    want = ref_upsample(ao_h, depth_h, depth_f, r=cfg["r"], sigma_range=sr, mode=cfg["mode"],
                        separable=cfg["separable"], border=cfg["border"])
    assert got.dtype == np.float64 and got.shape == shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("border", ["nearest", "skip"])
@pytest.mark.parametrize("shape", [(1, 1), (1, 4), (3, 1), (2, 3), (5, 7)])
def test_upsample_matches_reference_tiny_and_wide(separable, border, shape):
    for r, sr in ((1, 0.05), (7, 0.05), (4, math.inf)):
        ao_h, depth_h, depth_f = _upsample_scene(shape, seed=r + sum(shape), bg_fraction=0.25)
        got = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                      params=BlurParams(radius_px=r, sigma_range=sr, separable=separable,
                                                        border=border))
        want = ref_upsample(ao_h, depth_h, depth_f, r=r, sigma_range=sr, separable=separable, border=border)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_upsample_fallback_rule():
    # Full-res depth 1, half-res taps at depths 30, 20 and 40 with sigma_r = 0.01: every range weight
    # underflows to exactly 0 (exp(-(19)^2 / 2e-4)), so the fallback picks the tap nearest in depth
    # (20, AO 0.7); a pixel whose whole footprint is background at half resolution gets 1.
    depth_f = np.ones((4, 4))
    depth_h = np.array([[30.0, 20.0], [40.0, 30.0]])
    ao_h = np.array([[0.1, 0.7], [0.3, 0.9]])
    for sep in (True, False):
        out = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                      params=BlurParams(radius_px=2, sigma_range=0.01, separable=sep))
        np.testing.assert_array_equal(out, np.full((4, 4), 0.7))
        bg_h = np.full((2, 2), np.nan)
        out = bilateral_upsample_blur(ao_h, bg_h, depth_f, params=BlurParams(radius_px=2, separable=sep))
        np.testing.assert_array_equal(out, np.ones((4, 4)))
    # Ties in depth go to the nearer centre: taps 2 and 4 at |dz| = 1 from depth 3.
    depth_f = np.full((2, 4), 3.0)
    depth_h = np.array([[2.0, 4.0]])
    out = bilateral_upsample_blur(np.array([[0.2, 0.6]]), depth_h, depth_f,
                                  params=BlurParams(radius_px=1, sigma_range=1e-3, range_mode="absolute",
                                                    separable=False))
    np.testing.assert_array_equal(out, [[0.2, 0.2, 0.6, 0.6]] * 2)


# --------------------------------------------------------------------------------------------------
# Invariants


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("border", ["nearest", "skip"])
@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_constant_ao_stays_constant(separable, border, mode):
    # The weights of every valid pixel sum to 1, so a constant AO stays constant (background -> 1).
    c = 0.37
    _, depth = _random_scene((40, 33), seed=5, bg_fraction=0.2, lo=1.0, hi=4.0)
    ao = np.full(depth.shape, c)
    out = cross_bilateral_blur(ao, depth,
                               params=BlurParams(radius_px=5, sigma_range=0.05, range_mode=mode, separable=separable,
                                                 border=border))
    valid = np.isfinite(depth) & (depth > 0)
    np.testing.assert_allclose(out[valid], c, rtol=0, atol=4 * 121 * EPS64)
    assert np.all(out[~valid] == 1.0)
    # Upsampling: background half-res taps only at every third pixel, so each footprint (r >= 1)
    # keeps valid taps and the fallback-to-1 rule never fires.
    depth_f = np.abs(depth) + 1.0
    depth_f[~valid] = np.nan
    hh, wh = half_resolution_shape(depth.shape)
    depth_h = 1.0 + 3.0 * np.random.default_rng(6).random((hh, wh))
    depth_h[::3, ::3] = np.inf
    out = bilateral_upsample_blur(np.full((hh, wh), c), depth_h, depth_f,
                                  params=BlurParams(radius_px=3, range_mode=mode, separable=separable, border=border))
    np.testing.assert_allclose(out[valid], c, rtol=0, atol=4 * 121 * EPS64)
    assert np.all(out[~valid] == 1.0)


@pytest.mark.parametrize("separable", [True, False])
def test_radius_zero_is_identity(separable):
    ao, depth = _random_scene((9, 8), seed=1)
    out = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=0, separable=separable))
    valid = np.isfinite(depth) & (depth > 0)
    np.testing.assert_array_equal(out[valid], ao[valid])
    # r = 0 upsampling is nearest-neighbour: each full pixel takes its own block's AO.
    ao_h = np.random.default_rng(2).random((5, 4))
    depth_h = np.ones((5, 4))
    out = bilateral_upsample_blur(ao_h, depth_h, np.ones((9, 8)), params=BlurParams(radius_px=0, separable=separable))
    # (last odd row: its tap sits 1.5 px away, weight != 1, so normalising rounds by an ulp)
    np.testing.assert_allclose(out, np.repeat(np.repeat(ao_h, 2, 0), 2, 1)[:9, :8], rtol=0, atol=4e-16)


@pytest.mark.parametrize("separable", [True, False])
def test_relative_mode_is_scale_invariant(separable):
    ao, depth = _random_scene((17, 14), seed=8, lo=1.0, hi=3.0)
    base = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=3, separable=separable))
    # A power of two scales every intermediate exactly: bit-identical results.
    np.testing.assert_array_equal(cross_bilateral_blur(ao, depth * 8.0,
                                                       params=BlurParams(radius_px=3, separable=separable)), base)
    np.testing.assert_allclose(cross_bilateral_blur(ao, depth * 3.7,
                                                    params=BlurParams(radius_px=3, separable=separable)), base,
                               rtol=0, atol=1e-12)
    # Absolute mode is invariant when sigma_range scales with the depth.
    a1 = cross_bilateral_blur(ao, depth,
                              params=BlurParams(radius_px=3, sigma_range=0.1, range_mode="absolute",
                                                separable=separable))
    a2 = cross_bilateral_blur(ao, depth * 3.7,
                              params=BlurParams(radius_px=3, sigma_range=0.37, range_mode="absolute",
                                                separable=separable))
    np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-12)
    ao_h, depth_h, depth_f = _upsample_scene((15, 12), seed=9)
    u1 = bilateral_upsample_blur(ao_h, depth_h, depth_f, params=BlurParams(radius_px=3, separable=separable))
    u2 = bilateral_upsample_blur(ao_h, depth_h * 3.7, depth_f * 3.7,
                                 params=BlurParams(radius_px=3, separable=separable))
    np.testing.assert_allclose(u2, u1, rtol=0, atol=1e-12)


@pytest.mark.parametrize("separable", [True, False])
def test_plain_gaussian_matches_scipy_ndimage(separable):
    # sigma_range = inf and no background: a truncated normalised Gaussian. "nearest" is
    # scipy.ndimage's mode='nearest'; "skip" is normalised convolution (mode='constant', cval=0,
    # divided by the same filter of the indicator). An independent check of the border vocabulary.
    g = np.random.default_rng(4)
    ao = g.random((23, 19))
    depth = 1.0 + g.random((23, 19))
    r, sigma = 4, 1.7
    k = np.exp(-np.arange(-r, r + 1) ** 2 / (2 * sigma**2))
    k /= k.sum()

    def sep(x, mode):
        return ndimage.correlate1d(ndimage.correlate1d(x, k, axis=1, mode=mode), k, axis=0, mode=mode)

    out = cross_bilateral_blur(ao, depth,
                               params=BlurParams(radius_px=r, sigma_spatial=sigma, sigma_range=math.inf,
                                                 separable=separable))
    np.testing.assert_allclose(out, sep(ao, "nearest"), rtol=0, atol=1e-12)
    out = cross_bilateral_blur(ao, depth,
                               params=BlurParams(radius_px=r, sigma_spatial=sigma, sigma_range=math.inf,
                                                 separable=separable, border="skip"))
    want = sep(ao, "constant") / sep(np.ones_like(ao), "constant")
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("separable", [True, False])
def test_smooth_image_changes_less_than_taylor_bound(separable):
    # f = 0.5 + A sin(u x + v y) (period >> kernel) on a gently tilted plane z = 5 + 0.002 x + 0.001 y.
    # Derivation (interior pixels, at least r from every border, no background): the plane makes the
    # range weight of offset k equal to that of -k (z_q - z_p = b kx + c ky is odd in k, squared), so
    # blur(f)(p) - f(p) = sum_k w_k (f(p+k) - f(p)) / sum_k w_k
    #                   = (1/2) sum_k w_k [f(p+k) + f(p-k) - 2 f(p)] / sum_k w_k
    #                   = (1/2) sum_k w_k (k . grad)^2 f(xi_k) / sum_k w_k     (mean value theorem)
    # and |(k . grad)^2 f| = A |sin(.)| (u kx + v ky)^2 <= A (u kx + v ky)^2. With g_min <= w_k / s_k <= 1
    # (s_k the spatial weight) and the symmetric s killing the cross term,
    #     |blur(f) - f| <= (1/2) A (u^2 + v^2) sigma_1^2 / g_min,
    # sigma_1^2 = sum k^2 s_k / sum s_k of the truncated 1-D kernel. The separable form obeys the same
    # bound: the X pass is within (1/2) A u^2 sigma_1^2 / g_min of f, the Y pass is an average (no
    # larger than its largest input error) plus its own (1/2) A v^2 sigma_1^2 / g_min.
    h, w, r = 96, 128, 7
    sigma = (r + 1) / 2
    A, u, v = 0.3, 2 * np.pi / 120, 2 * np.pi / 160
    y, x = np.mgrid[0:h, 0:w] + 0.5
    f = 0.5 + A * np.sin(u * x + v * y)
    depth = 5.0 + 0.002 * x + 0.001 * y
    sr_min = 0.05 * depth.min()
    dz_max = (0.002 + 0.001) * r  # largest |z_q - z_p| within the kernel
    g_min = math.exp(-(dz_max**2) / (2 * sr_min**2))
    bound = 0.5 * A * (u * u + v * v) * _sigma1_sq(r, sigma) / g_min
    out = cross_bilateral_blur(f, depth, params=BlurParams(radius_px=r, separable=separable))
    err = np.abs(out - f)[r:-r, r:-r].max()
    assert err <= bound
    assert err >= 0.8 * bound  # and the bound is nearly tight (not vacuous)


# --------------------------------------------------------------------------------------------------
# Edge preservation


def _edge_bound(g, n_taps, s_min=1.0, n_sum_terms=225):
    # |out - c| <= 0.8 * (sum of other-side weights) / (sum of weights) <= 0.8 g n_taps / s_min, where
    # g bounds one other-side range weight, n_taps the number of taps and s_min a lower bound on the
    # weight of one same-side tap; plus rounding of two sums of n terms and one division.
    return 0.8 * g * n_taps / s_min + 4 * n_sum_terms * EPS64


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("z_right", [10.0, 1.25])
def test_edge_preserved_and_leaks_without_range(separable, z_right):
    # Depth 1 (AO 0.2) on the left, z_right (AO 1.0) on the right of column 24 (48 x 40 image).
    # Seen from a right centre (sigma_r = 0.05 z_right) a left tap has range weight
    #     g = exp(-(z_right - 1)^2 / (2 (0.05 z_right)^2))   (z_right = 10: e^-162; 1.25: e^-8 = 3.4e-4),
    # at most 1 spatially, and the centre tap has weight 1 (hbao_ref.blur Notes). So
    #     |out - 1| <= 0.8 g (number of taps) : 15 per X pass (the Y pass runs along the edge and
    # averages X-pass values that each obey it), 225 for the exact filter. Left centres see
    # exp(-(z_right - 1)^2 / (2 * 0.05^2)) <= e^-12.5. Measured (1 | 1.25): 2.2e-4 right, 2.4e-6 left,
    # against bounds 4.0e-3 (separable) and 6.0e-2 (exact); 1 | 10: 0 and 2.2e-16.
    h, w, r = 40, 48, 7
    depth = np.ones((h, w))
    depth[:, 24:] = z_right
    ao = np.where(depth > 1.0, 1.0, 0.2)
    n_taps = 2 * r + 1 if separable else (2 * r + 1) ** 2
    g_r = math.exp(-((z_right - 1) ** 2) / (2 * (0.05 * z_right) ** 2))
    g_l = math.exp(-((z_right - 1) ** 2) / (2 * 0.05**2))
    out = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=r, separable=separable))
    assert np.abs(out[:, 24:] - 1.0).max() <= _edge_bound(g_r, n_taps)
    assert np.abs(out[:, :24] - 0.2).max() <= _edge_bound(g_l, n_taps)
    leaky = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=r, sigma_range=math.inf, separable=separable))
    assert np.abs(leaky[:, 24:] - 1.0).max() > 0.1
    assert np.abs(leaky[:, :24] - 0.2).max() > 0.1


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("edge", [("col", 16), ("col", 15), ("row", 12), ("row", 11)])
@pytest.mark.parametrize("z_far", [10.0, 1.25])
def test_upsample_edge_preserved_and_leaks_without_range(separable, edge, z_far):
    # Full-res 31 x 37 (odd), depth 1 / AO 0.2 before the edge, z_far / AO 1.0 after it, at an even
    # index (the edge falls between 2x2 blocks) or an odd one (a block straddles it). The half-res
    # depth is the top-left pixel of each block and the half-res AO belongs to that depth (as if
    # computed from it), so a straddling block carries the near surface.
    # Bound: every full-res pixel has a same-side half-res tap within 1.5 px in x and in y (a
    # neighbouring block), of weight >= s_min = exp(-(1.5^2 + 1.5^2) / (2 sigma^2)) (its range weight is
    # exp(0) = 1; in the separable form the X pass gives that row D >= exp(-1.5^2 / 2 sigma^2) and
    # the Y pass weighs it by >= exp(-1 / 2 sigma^2)). Other-side taps have range weight <= g and
    # spatial weight <= 1; there are at most (r + 1)^2 (exact) or (r + 1)(2r + 1) (separable) of
    # them, so |out - own AO| <= 0.8 g n / s_min.
    h, w, r = 31, 37, 7
    sigma = (r + 1) / 2
    depth_f = np.ones((h, w))
    axis, c = edge
    if axis == "col":
        depth_f[:, c:] = z_far
    else:
        depth_f[c:, :] = z_far
    ao_f = np.where(depth_f > 1.0, 1.0, 0.2)
    depth_h, ao_h = depth_f[::2, ::2], ao_f[::2, ::2]
    n = (r + 1) ** 2 if not separable else (r + 1) * (2 * r + 1)
    s_min = math.exp(-(1.5**2 + 1.5**2) / (2 * sigma**2))
    g_far = math.exp(-((z_far - 1) ** 2) / (2 * (0.05 * z_far) ** 2))
    g_near = math.exp(-((z_far - 1) ** 2) / (2 * 0.05**2))
    out = bilateral_upsample_blur(ao_h, depth_h, depth_f, params=BlurParams(radius_px=r, separable=separable))
    far = depth_f > 1.0
    assert np.abs(out[far] - 1.0).max() <= _edge_bound(g_far, n, s_min)
    assert np.abs(out[~far] - 0.2).max() <= _edge_bound(g_near, n, s_min)
    leaky = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                    params=BlurParams(radius_px=r, sigma_range=math.inf, separable=separable))
    assert np.abs(leaky[far] - 1.0).max() > 0.1


# --------------------------------------------------------------------------------------------------
# Separable vs exact


def test_separable_equals_exact_for_plain_gaussian_without_background():
    # With sigma_range = inf and no background the 2-D weight s(dx) s(dy) and its normalisation
    # factorise (also for "skip": the valid taps form a rectangle), so the two forms are equal.
    ao, depth = _random_scene((21, 17), seed=12, bg_fraction=0.0)
    for border in ("nearest", "skip"):
        a = cross_bilateral_blur(ao, depth,
                                 params=BlurParams(radius_px=5, sigma_range=math.inf, border=border, separable=True))
        b = cross_bilateral_blur(ao, depth,
                                 params=BlurParams(radius_px=5, sigma_range=math.inf, border=border, separable=False))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def _plane_wave_scene(h, w, *, half=False):
    """f = 0.5 + A sin(u x + v y) on the plane z = 5 + 0.002 x + 0.001 y (the Taylor-test scene).

    ``half=True`` also returns both sampled at the half-resolution centres of hbao_ref.blur's
    convention (block centres; the last block of an odd size at n - 0.5), so the samples sit where
    the filter assumes they do.
    """
    A, u, v = 0.3, 2 * np.pi / 120, 2 * np.pi / 160

    def f(x, y):
        return 0.5 + A * np.sin(u * x + v * y)

    def z(x, y):
        return 5.0 + 0.002 * x + 0.001 * y

    y, x = np.mgrid[0:h, 0:w] + 0.5
    if not half:
        return f(x, y), z(x, y), (A, u, v)
    hh, wh = half_resolution_shape((h, w))
    yc = np.array([half_centre(a, h) for a in range(hh)])[:, None]
    xc = np.array([half_centre(b, w) for b in range(wh)])[None, :]
    return f(x, y), z(x, y), f(xc, yc), z(xc, yc), (A, u, v)


def _l_scene(h, w, *, noise=False, seed=0):
    # Near L (depth 2: the top half and the bottom-left quadrant) around a far quadrant (depth 6,
    # bottom right, AO 1). Near AO: 0.9 on the top half and 0.3 on the bottom-left quadrant (an AO
    # change along one surface, no depth step), or, with noise=True, per-pixel noise in [0.3, 0.9].
    depth = np.full((h, w), 2.0)
    depth[h // 2:, w // 2:] = 6.0
    if noise:
        ao = 0.3 + 0.6 * np.random.default_rng(seed).random((h, w))
    else:
        ao = np.full((h, w), 0.9)
        ao[h // 2:, : w // 2] = 0.3
    ao[h // 2:, w // 2:] = 1.0
    return ao, depth


def test_separable_vs_exact_full_res():
    # Smooth scene: both forms are within the Taylor bound B of f on the interior
    # (test_smooth_image_changes_less_than_taylor_bound), so |separable - exact| <= 2 B there.
    # Measured: 2.6e-6 interior, 7.7e-6 on the whole image, against 2 B = 1.5e-2.
    h, w, r = 96, 128, 7
    f, depth, (A, u, v) = _plane_wave_scene(h, w)
    g_min = math.exp(-(((0.002 + 0.001) * r) ** 2) / (2 * (0.05 * depth.min()) ** 2))
    bound = 0.5 * A * (u * u + v * v) * _sigma1_sq(r, (r + 1) / 2) / g_min
    a = cross_bilateral_blur(f, depth, params=BlurParams(radius_px=r, separable=True))
    b = cross_bilateral_blur(f, depth, params=BlurParams(radius_px=r, separable=False))
    assert np.abs(a - b)[r:-r, r:-r].max() <= 2 * bound
    assert np.abs(a - b).max() <= 1e-4  # regression guard on the whole image (measured 7.7e-6)
    # At the inner corner of the L the separable pass cannot reach the near pixels of the lower arm
    # from the upper arm (the column between them crosses the far quadrant): the exact filter mixes
    # in their AO 0.3, the separable one does not. Measured max 0.159 at (31, 32), RMS 6.9e-3.
    ao, depth = _l_scene(64, 64)
    a = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=r, separable=True))
    b = cross_bilateral_blur(ao, depth, params=BlurParams(radius_px=r, separable=False))
    d = np.abs(a - b)
    assert d.max() > 0.1
    assert d[:16, :].max() < 1e-12 and d[:, :16].max() < 1e-12  # far from the corner both factorise


def _upsample_moments(parity, r, sigma, kind):
    """Mean and second moment of the normalised 1-D upsampling weights over d = sample centre - c_p.

    ``kind="exact"``: the half-res taps of the footprint (weights s(d)); ``"sep_y"``: the separable
    Y pass, whose full-res row i + dy (weight s(dy)) carries half-res row (i + dy) // 2, centred at
    its block centre. Interior pixel i of the given parity.
    """
    i = 2 * (r + 4) + parity
    if kind == "exact":
        d = np.array([half_centre(q, 10**6) - (i + 0.5) for q in footprint(i, r)])
        wts = np.exp(-(d * d) / (2 * sigma * sigma))
    else:
        dy = np.arange(-r, r + 1)
        d = np.array([half_centre((i + k) // 2, 10**6) - (i + 0.5) for k in dy])
        wts = np.exp(-(dy * dy) / (2 * sigma * sigma))
    wts = wts / wts.sum()
    return float((wts * d).sum()), float((wts * d * d).sum())


def test_separable_vs_exact_upsample():
    # Both forms average the same half-res samples f(c_q) with product weights W_x(dx) W_y(dy)
    # (sigma_range = inf): exact uses s(d) over the block-overlap footprint in x and y; separable
    # uses it in x and, in y, s(dy) over full-res rows, each carrying its block's sample. By Taylor,
    # out - f(p) = grad f . m1 + (1/2) E[(d . grad)^2 f(xi)], so for the plane wave
    #     |out - f(p)| <= A |u m1x + v m1y| + (1/2) A (u^2 m2x + 2 u v m1x m1y + v^2 m2y)
    # with (m1, m2) the moments of each axis' normalised weights (they depend on the parities of
    # the pixel's row and column), and |separable - exact| is at most the sum of the two bounds.
    # The footprint of the exact form is asymmetric on the 2:1 grid (r = 7: centres at -7.5 .. 6.5
    # px for even rows), a mean shift m1 = -0.112 px (+0.112 for odd rows); the separable Y pass
    # shifts by only -0.009 px. That first-order term, A v (0.112 - 0.009) = 1.2e-3, is the measured
    # interior difference (1.18e-3 max, 8.4e-4 RMS; tol = 2.1e-2; 1.83e-3 on the whole image, with
    # or without the range term).
    h, w, r = 97, 129, 7
    sigma = (r + 1) / 2
    f, depth, f_h, depth_h, (A, u, v) = _plane_wave_scene(h, w, half=True)
    tol = 0.0
    for pi in (0, 1):
        for pj in (0, 1):
            mx1, mx2 = _upsample_moments(pj, r, sigma, "exact")
            total = 0.0
            for kind in ("exact", "sep_y"):
                my1, my2 = _upsample_moments(pi, r, sigma, kind)
                total += A * abs(u * mx1 + v * my1) + 0.5 * A * (u * u * mx2 + 2 * u * v * mx1 * my1 + v * v * my2)
            tol = max(tol, total)
    a = bilateral_upsample_blur(f_h, depth_h, depth, params=BlurParams(sigma_range=math.inf, separable=True))
    b = bilateral_upsample_blur(f_h, depth_h, depth, params=BlurParams(sigma_range=math.inf, separable=False))
    m = r + 2
    assert np.abs(a - b)[m:-m, m:-m].max() <= tol
    a = bilateral_upsample_blur(f_h, depth_h, depth, params=BlurParams(separable=True))
    b = bilateral_upsample_blur(f_h, depth_h, depth, params=BlurParams(separable=False))
    assert np.abs(a - b).max() <= 5e-3  # with the range term, whole image (measured 1.83e-3)
    # The L corner, as for the full-res blur: measured max 0.187, RMS 6.9e-3.
    ao, depth = _l_scene(65, 63)
    a = bilateral_upsample_blur(ao[::2, ::2], depth[::2, ::2], depth, params=BlurParams(separable=True))
    b = bilateral_upsample_blur(ao[::2, ::2], depth[::2, ::2], depth, params=BlurParams(separable=False))
    assert np.abs(a - b).max() > 0.1


# --------------------------------------------------------------------------------------------------
# Odd sizes, dtypes, params, helpers


@pytest.mark.parametrize("separable", [True, False])
def test_upsample_odd_size_317x239(separable):
    assert half_resolution_shape((317, 239)) == (159, 120)
    depth_f = 2.0 + np.random.default_rng(0).random((317, 239))
    depth_h = depth_f[::2, ::2]
    out = bilateral_upsample_blur(np.full((159, 120), 0.6), depth_h, depth_f, params=BlurParams(separable=separable))
    assert out.shape == (317, 239)
    np.testing.assert_allclose(out, 0.6, rtol=0, atol=1e-13)


def test_dtype_rules_and_float32_agreement():
    ao, depth = _random_scene((30, 26), seed=21, lo=1.0, hi=3.0)
    ref = cross_bilateral_blur(ao, depth)
    assert ref.dtype == np.float64
    out32 = cross_bilateral_blur(ao.astype(np.float32), depth)
    assert out32.dtype == np.float32
    np.testing.assert_allclose(out32, ref, rtol=0, atol=2e-5)
    assert cross_bilateral_blur(ao.astype(np.float16), depth).dtype == np.float32
    assert cross_bilateral_blur(ao, depth, dtype=np.float32).dtype == np.float32
    assert cross_bilateral_blur((np.nan_to_num(ao) > 0.5).astype(np.uint8), depth).dtype == np.float64
    ao_h, depth_h, depth_f = _upsample_scene((30, 26), seed=22)
    for sep in (True, False):
        ref = bilateral_upsample_blur(ao_h, depth_h, depth_f, params=BlurParams(separable=sep))
        out32 = bilateral_upsample_blur(ao_h.astype(np.float32), depth_h, depth_f, params=BlurParams(separable=sep))
        assert out32.dtype == np.float32
        np.testing.assert_allclose(out32, ref, rtol=0, atol=2e-5)


def test_float64_depth_beyond_float32_range_is_background_in_float32():
    ao = np.full((3, 3), 0.5)
    depth = np.full((3, 3), 2.0)
    depth[1, 1] = 1e300  # valid in float64, +inf (background) in float32; no cast warning
    assert cross_bilateral_blur(ao, depth)[1, 1] == 0.5
    assert cross_bilateral_blur(ao, depth, dtype=np.float32)[1, 1] == 1.0


def test_depth_just_beyond_float32_range_is_background_in_float32_beside_nan():
    # 3.4028235e38 * (1 + 1e-9) rounds to float32's max, not to inf: the range check, not the cast,
    # makes it background; a NaN elsewhere must not hide it (NaN compares False in a plain max).
    big = float(np.finfo(np.float32).max)
    for v in (big * (1 + 1e-9), -big * (1 + 1e-9)):
        ao = np.full((3, 4), 0.5)
        depth = np.full((3, 4), 2.0)
        depth[0, 3] = np.nan
        depth[1, 1] = v
        out = cross_bilateral_blur(ao, depth, dtype=np.float32)
        assert out[1, 1] == 1.0 and out[0, 3] == 1.0 and out[2, 2] == np.float32(0.5)
    depth[1, 1] = big  # float32's max itself is a valid depth
    assert cross_bilateral_blur(ao, depth, dtype=np.float32)[1, 1] == np.float32(0.5)


def test_deprecated_keyword_options_warn_and_equal_params():
    """The pre-0.2 keyword form still works for one release, with a DeprecationWarning (issue 17)."""
    ao, depth = _random_scene((15, 12), seed=30)
    bp = BlurParams(radius_px=3, sigma_range=0.1, border="skip", separable=False)
    want = cross_bilateral_blur(ao, depth, bp)
    with pytest.warns(DeprecationWarning, match="params=BlurParams"):
        old = cross_bilateral_blur(ao, depth, radius_px=3, sigma_range=0.1, border="skip", separable=False)
    np.testing.assert_array_equal(old, want)
    half = (ao[::2, ::2], depth[::2, ::2], depth)
    with pytest.warns(DeprecationWarning):
        old = bilateral_upsample_blur(*half, radius_px=3, sigma_range=0.1)
    np.testing.assert_array_equal(old, bilateral_upsample_blur(*half, BlurParams(radius_px=3, sigma_range=0.1)))
    # One way at a time: settings in params and as keywords is an error, not a precedence rule.
    with pytest.raises(ValueError, match="params"):
        cross_bilateral_blur(ao, depth, params=bp, radius_px=3)
    with pytest.raises(TypeError, match="radius"):
        cross_bilateral_blur(ao, depth, radius=3)
    with pytest.raises(ValueError, match="params"):
        cross_bilateral_blur(ao, depth, params={"radius_px": 3})


def test_sharpness_helpers_map_exactly():
    for s in (0.5, 2.0, 16.0):
        sig = sigma_range_from_sharpness(s)
        for dz in (0.01, 0.1, 0.7):
            assert math.isclose(2.0 ** (-((s * dz) ** 2)), math.exp(-(dz**2) / (2 * sig**2)), rel_tol=1e-14)
    assert sigma_range_from_sharpness(0) == math.inf
    for f in (0.02, 0.125):
        sig = sigma_spatial_from_blur_falloff(f)
        for r in (1.0, 3.0, 7.0):
            assert math.isclose(2.0 ** (-r * r * f), math.exp(-r * r / (2 * sig**2)), rel_tol=1e-14)
    with pytest.raises(ValueError, match="sharpness"):
        sigma_range_from_sharpness(-1.0)
    with pytest.raises(ValueError, match="blur_falloff"):
        sigma_spatial_from_blur_falloff(0.0)


def test_bad_input_raises_value_error_naming_the_parameter():
    ao = np.full((6, 5), 0.5)
    depth = np.ones((6, 5))
    cases = [
        (dict(ao=np.ones((6, 4))), "ao"),
        (dict(ao=np.ones((6, 5, 1))), "ao"),
        (dict(depth=np.ones(30)), "depth"),
        (dict(depth=np.ones((6, 5), bool)), "depth"),
        (dict(ao=np.ones((6, 5), complex)), "ao"),
        (dict(ao=np.full((6, 5), np.nan)), "ao"),
        (dict(radius_px=-1), "radius_px"),
        (dict(radius_px=2.5), "radius_px"),
        (dict(sigma_spatial=0.0), "sigma_spatial"),
        (dict(sigma_range=0.0), "sigma_range"),
        (dict(sigma_range=-0.1), "sigma_range"),
        (dict(sigma_range=float("nan")), "sigma_range"),
        (dict(border="wrap"), "border"),
        (dict(range_mode="log"), "range_mode"),
        (dict(background_depth=0.0), "background_depth"),
        (dict(dtype=np.int32), "dtype"),
        (dict(separable="yes"), "separable"),
    ]
    fields = {"radius_px", "sigma_spatial", "sigma_range", "border", "range_mode", "separable"}
    for kw, name in cases:
        args = dict(ao=ao, depth=depth)
        args.update(kw)
        a, d = args.pop("ao"), args.pop("depth")
        with pytest.raises(ValueError, match=name):
            if fields & set(args):
                cross_bilateral_blur(a, d, BlurParams(**args))
            else:
                cross_bilateral_blur(a, d, **args)
    half = np.full((3, 3), 0.5)
    with pytest.raises(ValueError, match="depth_half"):
        bilateral_upsample_blur(half, np.ones((3, 2)), depth)
    with pytest.raises(ValueError, match="ao_half"):
        bilateral_upsample_blur(np.ones((3, 2)), np.ones((3, 3)), depth)
    with pytest.raises(ValueError, match="radius_px"):
        bilateral_upsample_blur(half, np.ones((3, 3)), depth, params=BlurParams(radius_px=-2))
    with pytest.raises(ValueError, match="shape"):
        half_resolution_shape((0, 3))


# --------------------------------------------------------------------------------------------------
# Property test: any input, output in [0, 1], never NaN, background exactly 1

_DEPTHS = st.one_of(
    st.floats(0.5, 4.0),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 5e-324, 1e-300, 1e-40, 1e30, 1e300, 1.7e308]),
)
_OPTIONS = st.fixed_dictionaries(
    dict(
        radius_px=st.integers(0, 3),
        sigma_spatial=st.one_of(st.none(), st.sampled_from([0.05, 0.7, 50.0])),  # 0.05: MIN_SIGMA_SPATIAL
        sigma_range=st.sampled_from([1e-300, 1e-3, 0.05, 3.0, 1e300, math.inf]),
        range_mode=st.sampled_from(["relative", "absolute"]),
        separable=st.booleans(),
        border=st.sampled_from(["nearest", "skip"]),
        dtype=st.sampled_from([np.float32, np.float64]),
    )
)


def _image(shape):
    return st.lists(_DEPTHS, min_size=shape[0] * shape[1], max_size=shape[0] * shape[1]).map(
        lambda v: np.array(v, dtype=np.float64).reshape(shape))


def _check(out, shape, dtype, background):
    assert out.shape == shape and out.dtype == dtype
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
    assert np.all(out[background] == 1.0)


def _background(depth, dtype):
    # The rule in the working dtype: beyond float32's range is +-inf there, below it rounds to 0.
    z = np.where(np.abs(depth) > np.finfo(dtype).max, np.inf, depth).astype(dtype)
    return ~(np.isfinite(z) & (z > 0))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), shape=st.tuples(st.integers(1, 6), st.integers(1, 6)), opts=_OPTIONS)
def test_property_blur_output_in_unit_interval(data, shape, opts):
    depth = data.draw(_image(shape))
    ao = data.draw(st.lists(st.floats(0, 1), min_size=depth.size, max_size=depth.size)).copy()
    ao = np.array(ao).reshape(shape)
    dtype = opts.pop("dtype")
    out = cross_bilateral_blur(ao, depth, BlurParams(**opts), dtype=dtype)
    _check(out, shape, dtype, _background(depth, dtype))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), shape=st.tuples(st.integers(1, 7), st.integers(1, 7)), opts=_OPTIONS)
def test_property_upsample_output_in_unit_interval(data, shape, opts):
    depth_f = data.draw(_image(shape))
    hshape = half_resolution_shape(shape)
    depth_h = data.draw(_image(hshape))
    ao_h = np.array(data.draw(st.lists(st.floats(0, 1), min_size=depth_h.size, max_size=depth_h.size)))
    dtype = opts.pop("dtype")
    out = bilateral_upsample_blur(ao_h.reshape(hshape), depth_h, depth_f, BlurParams(**opts), dtype=dtype)
    _check(out, shape, dtype, _background(depth_f, dtype))


# --------------------------------------------------------------------------------------------------
# Kernels wider than the image (issue 14, "Resources"): the taps that can matter, summed exactly


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("border", ["nearest", "skip"])
@pytest.mark.parametrize("shape", [(1, 1), (1, 4), (3, 1), (2, 3), (5, 7)])
def test_kernel_wider_than_the_image_matches_reference(separable, border, shape):
    # r from just past the image to 4x it: the offsets beyond the image are merged into the edge
    # tap ("nearest") or dropped ("skip"); the slow loops visit every one of the 2 r + 1 offsets.
    for r, ss, sr in ((max(shape), None, 0.05), (9, None, math.inf), (23, 1.3, 0.2), (23, None, 0.05)):
        ao, depth = _random_scene(shape, seed=r + sum(shape))
        got = cross_bilateral_blur(ao, depth,
                                   params=BlurParams(radius_px=r, sigma_spatial=ss, sigma_range=sr,
                                                     separable=separable, border=border))
        want = ref_blur(ao, depth, r=r, sigma_s=ss, sigma_range=sr, separable=separable, border=border)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        ao_h, depth_h, depth_f = _upsample_scene(shape, seed=r + sum(shape), bg_fraction=0.25)
        got = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                      params=BlurParams(radius_px=r, sigma_spatial=ss, sigma_range=sr,
                                                        separable=separable, border=border))
        want = ref_upsample(ao_h, depth_h, depth_f, r=r, sigma_s=ss, sigma_range=sr, separable=separable,
                            border=border)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("separable", [True, False])
@pytest.mark.parametrize("border", ["nearest", "skip"])
def test_largest_radius_costs_no_more_taps_than_the_image(monkeypatch, separable, border):
    # radius_px = MAX_BLUR_RADIUS (65536) on a 6x8 image: every pass evaluates at most
    # 2 * (size - 1) + 1 offsets per axis (before: 131073 per axis, 1.7e10 for the exact filter).
    import hbao_ref._blur_full as full
    import hbao_ref._blur_kernel as kernel
    import hbao_ref.upsample as upsample
    from hbao_ref.params import MAX_BLUR_RADIUS

    seen = []
    real = kernel.accumulate

    def counting(taps, *args, **kwargs):
        taps = list(taps)
        seen.append(len(taps))
        return real(taps, *args, **kwargs)

    monkeypatch.setattr(kernel, "accumulate", counting)  # pass_1d's and exact_2d's
    monkeypatch.setattr(full, "accumulate", counting)  # the banded path's Y pass
    monkeypatch.setattr(upsample, "accumulate", counting)  # bilateral_upsample_blur's passes
    ao, depth = _random_scene((6, 8), seed=5)
    out = cross_bilateral_blur(ao, depth,
                               params=BlurParams(radius_px=MAX_BLUR_RADIUS, separable=separable, border=border))
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
    assert max(seen) <= (2 * 7 + 1) * (1 if separable else 2 * 5 + 1)
    seen.clear()
    ao_h, depth_h, depth_f = _upsample_scene((6, 8), seed=5)
    out = bilateral_upsample_blur(ao_h, depth_h, depth_f,
                                  params=BlurParams(radius_px=MAX_BLUR_RADIUS, separable=separable, border=border))
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
    assert max(seen) <= (2 * 7 + 1) * (1 if separable else 2 * 5 + 1)


def test_radius_and_sigma_bounds_are_rejected_naming_them():
    from hbao_ref.params import MAX_BLUR_RADIUS, MIN_SIGMA_SPATIAL

    ao, depth = _random_scene((4, 5), seed=1)
    for kw, name in [(dict(radius_px=MAX_BLUR_RADIUS + 1), "radius_px"), (dict(radius_px=10**20), "radius_px"),
                     (dict(radius_px=1e20), "radius_px"), (dict(sigma_spatial=1e-200), "sigma_spatial"),
                     (dict(sigma_spatial=5e-324), "sigma_spatial"),
                     (dict(sigma_spatial=MIN_SIGMA_SPATIAL * 0.99), "sigma_spatial")]:
        with pytest.raises(ValueError, match=name):
            BlurParams(**kw)
        with pytest.raises(ValueError, match=name), pytest.warns(DeprecationWarning):  # the 0.1 keyword form
            cross_bilateral_blur(ao, depth, **kw)
    # The bound itself is accepted and filters: the upsampling's nearest tap (0.5 px) still has
    # a weight in float32, so no pixel whose own block is valid falls back.
    ao_h, depth_h, depth_f = _upsample_scene((6, 8), seed=2, bg_fraction=0.0)
    sharp = BlurParams(sigma_spatial=MIN_SIGMA_SPATIAL, sigma_range=math.inf, radius_px=3)
    got = bilateral_upsample_blur(ao_h, depth_h, depth_f, sharp, dtype=np.float32)
    nearest = bilateral_upsample_blur(ao_h, depth_h, depth_f, BlurParams(radius_px=0, sigma_range=math.inf),
                                      dtype=np.float32)
    np.testing.assert_allclose(got, nearest, rtol=0, atol=1e-6)


@pytest.mark.parametrize("work", [np.float32, np.float64])
@pytest.mark.parametrize("sigma_range", [0.02, 0.5, 3.0, 1e30])
def test_relative_range_coefficients_in_bands_equal_the_formula(work, sigma_range, monkeypatch):
    # Range's k, computed in place in bands of rows in threads, against the formula in one
    # expression: k = 1 / (sqrt(2) clip(z sigma_r, tiny, max / 1000)) at foreground centres, 0 elsewhere.
    from hbao_ref import _blur_kernel as bk
    from hbao_ref._blur_inputs import depth_image
    from hbao_ref.synthetic import sphere_scene

    monkeypatch.setattr(bk, "_BLOCK", 1 << 10)  # many bands
    d, _, _ = sphere_scene(96, 64, sky_fraction=0.3)
    z, v = depth_image("depth", d, np.dtype(work), np.inf)
    k = bk.Range(z, v, sigma_range, "relative", np.dtype(work), float(z.max())).k
    fi = np.finfo(work)
    lo, hi = float(fi.tiny), float(fi.max) / 1e3
    z64 = z.astype(np.float64)
    if sigma_range > 1:
        z64 = np.minimum(z64, hi / sigma_range)
    with np.errstate(divide="ignore"):
        want = np.where(v, 1.0 / (math.sqrt(2.0) * np.clip(z64 * sigma_range, lo, hi)), 0.0).astype(work)
    assert k.dtype == work and np.any(k > 0) and np.any(~v)
    np.testing.assert_array_equal(k, want)
