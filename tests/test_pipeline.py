"""The whole pipeline: half resolution, edge preservation end to end, colour, stages."""

from __future__ import annotations

import numpy as np
import pytest

import hbao_ref
from hbao_ref import BlurParams, Camera, HBAOParams, render
from hbao_ref.synthetic import sphere_scene


def test_half_resolution_odd_size_gives_full_size():
    depth, cam, normals = sphere_scene(317, 239)
    for blur in (BlurParams(), None):
        ao = render(depth, cam, HBAOParams(radius=0.5), normals=normals, resolution="half", blur=blur)
        assert ao.shape == (239, 317)
        assert np.all(np.isfinite(ao)) and ao.min() >= 0 and ao.max() <= 1
        assert ao.min() < 0.9  # the scene has occlusion
    assert hbao_ref.half_camera(cam).shape == (120, 159)
    assert hbao_ref.half_resolution_shape((239, 317)) == (120, 159)


def test_half_resolution_close_to_full_after_blur():
    # Measured on these two scenes (320x240, R = 0.5, 6x6, bias 30, 15x15 blur): RMSE 0.0096 and 0.018,
    # 99th percentile 0.032 and 0.073; the largest differences sit on silhouettes. Bound: 1.7x the worst.
    for seed in (0, 1):
        depth, cam, normals = sphere_scene(320, 240, seed=seed)
        p = HBAOParams(radius=0.5)
        full = render(depth, cam, p, normals=normals)
        half = render(depth, cam, p, normals=normals, resolution="half")
        e = (full - half)[np.isfinite(depth)]
        assert np.sqrt(np.mean(e ** 2)) < 0.03
        assert np.quantile(np.abs(e), 0.99) < 0.12
        assert np.sqrt(np.mean(e ** 2)) > 1e-4  # they are not the same computation


def step_scene(W=96, H=64):
    """Left: a corrugated surface at depth ~1 (occluded); right: a flat wall at depth 10 (A = 1 exactly)."""
    cam = Camera.perspective(50.0, W, H)
    j = np.arange(W)[None, :].repeat(H, 0)
    depth = np.where(j < W // 2, 1.0 + 0.08 * np.abs(np.sin(j * 0.4)), 10.0)
    return depth, cam


@pytest.mark.parametrize("resolution", ["full", "half"])
def test_no_leak_across_depth_edge_end_to_end(resolution):
    depth, cam = step_scene()
    p = HBAOParams(radius=0.1, angle_bias_deg=0.0)
    raw = render(depth, cam, p, blur=None, resolution="full")
    assert raw[:, : depth.shape[1] // 2 - 2].min() < 0.9  # the near side is occluded
    right = np.s_[:, depth.shape[1] // 2:]
    # The far wall is a plane: its raw AO is 1 (the near side is 9 units away, beyond R).
    np.testing.assert_array_equal(raw[right], 1.0)
    ao = render(depth, cam, p, resolution=resolution)
    # Range weight of a near tap seen from the wall: exp(-(9 / (0.05 * 10))^2 / 2) < 1e-70.
    assert np.abs(ao[right] - 1).max() < 1e-9
    leaky = render(depth, cam, p, resolution=resolution, blur=BlurParams(radius_px=7, sigma_range=np.inf))
    assert (1 - leaky[right]).max() > 0.05


def test_colour_adjustment_multiplies_linear_colour():
    depth, cam, normals = sphere_scene(64, 48)
    rng = np.random.default_rng(0)
    color = rng.uniform(0, 1, (48, 64, 3))
    ao = render(depth, cam, HBAOParams(radius=0.5), normals=normals)
    np.testing.assert_array_equal(hbao_ref.apply_ao(color, ao), color * ao[..., None])
    grey = rng.uniform(0, 1, (48, 64))
    np.testing.assert_array_equal(hbao_ref.apply_ao(grey, ao), grey * ao)
    with pytest.raises(ValueError, match="color"):
        hbao_ref.apply_ao(np.ones((10, 10, 3)), ao)


def test_render_returns_one_shape_and_deprecated_color_still_works():
    """render returns the AO array, or (ao, stages); color= is deprecated for one release (issue 17)."""
    depth, cam, normals = sphere_scene(40, 30)
    p = HBAOParams(radius=0.5)
    ao = render(depth, cam, p, normals=normals)
    assert isinstance(ao, np.ndarray) and ao.shape == depth.shape
    ao2, stages = render(depth, cam, p, normals=normals, return_stages=True)
    assert isinstance(stages, dict)
    np.testing.assert_array_equal(ao2, ao)
    color = np.random.default_rng(1).uniform(0, 1, depth.shape + (3,))
    with pytest.warns(DeprecationWarning, match="apply_ao"):
        ao3, out = render(depth, cam, p, normals=normals, color=color)
    np.testing.assert_array_equal(ao3, ao)
    np.testing.assert_array_equal(out, color * ao[..., None])


def test_render_stages_and_equivalence_with_stage_functions():
    depth, cam, normals = sphere_scene(80, 60)
    p = HBAOParams(radius=0.5)
    b = BlurParams(radius_px=4)
    ao, st = render(depth, cam, p, normals=normals, blur=b, return_stages=True)
    raw = hbao_ref.hbao(depth, cam, p, normals=normals)
    np.testing.assert_array_equal(st["raw_ao"], raw)
    np.testing.assert_array_equal(ao, hbao_ref.cross_bilateral_blur(raw, depth, params=b))
    ao_h, st_h = render(depth, cam, p, normals=normals, blur=b, resolution="half", return_stages=True)
    dh, nh = hbao_ref.downsample_depth(depth, normals=normals)
    np.testing.assert_array_equal(st_h["depth_half"], dh)
    raw_h = hbao_ref.hbao(dh, hbao_ref.half_camera(cam), p, normals=nh)
    np.testing.assert_array_equal(st_h["raw_ao"], raw_h)
    np.testing.assert_array_equal(ao_h, hbao_ref.bilateral_upsample_blur(raw_h, dh, depth, params=b))


def test_downsample_takes_the_nearest_valid_pixel_of_each_block():
    depth = np.array([[5.0, 2.0, 7.0], [3.0, np.inf, 1.0], [np.nan, np.inf, 4.0]])
    n = np.arange(27, dtype=float).reshape(3, 3, 3)
    dh, nh = hbao_ref.downsample_depth(depth, normals=n)
    np.testing.assert_array_equal(dh, [[2.0, 1.0], [np.inf, 4.0]])
    np.testing.assert_array_equal(nh[0, 0], n[0, 1])
    np.testing.assert_array_equal(nh[0, 1], n[1, 2])
    np.testing.assert_array_equal(nh[1, 1], n[2, 2])


def test_half_camera_centres():
    cam = Camera.perspective(60.0, 7, 5)
    h = hbao_ref.half_camera(cam)
    # half pixel (a, b) centred at full-resolution (2b + 1, 2a + 1): same ray
    X, Y, _ = h.unproject(np.array([1.5]), np.array([0.5]), np.array([2.0]))
    Xf, Yf, _ = cam.unproject(np.array([2 * 1 + 1.0]), np.array([2 * 0 + 1.0]), np.array([2.0]))
    np.testing.assert_allclose([X[0], Y[0]], [Xf[0], Yf[0]])


def test_render_bad_input():
    depth, cam, _ = sphere_scene(16, 12)
    with pytest.raises(ValueError, match="resolution"):
        render(depth, cam, resolution="quarter")
    with pytest.raises(ValueError, match="blur"):
        render(depth, cam, blur={"radius_px": 3})
    with pytest.raises(ValueError, match="depth"):
        render(depth[:5], cam)


def test_blur_params_json_round_trip_and_defaults():
    b = BlurParams()
    # 3x3 (docs/benchmarks.md, "The defaults"; issue 15), every other field the seed's blur
    assert (b.radius_px, b.sigma_spatial, b.sigma_range, b.range_mode, b.separable, b.border) == \
        (1, None, 0.05, "relative", True, "nearest")
    assert b.effective_sigma_spatial == 1.0
    assert not b.uses_normals and b.upsample == "joint"
    assert BlurParams.from_json(b.to_json()) == b
    b2 = BlurParams(radius_px=3, sigma_spatial=1.5, sigma_range=0.2, range_mode="absolute", separable=False,
                    border="skip")
    assert BlurParams.from_json(b2.to_json()) == b2
    assert BlurParams.from_json(BlurParams(sigma_range=np.inf).to_json()).sigma_range == np.inf
    for bad, name in [(dict(radius_px=-1), "radius_px"), (dict(sigma_spatial=0.0), "sigma_spatial"),
                      (dict(sigma_range=float("nan")), "sigma_range"), (dict(border="wrap"), "border"),
                      (dict(range_mode="rel"), "range_mode"), (dict(separable="yes"), "separable")]:
        with pytest.raises(ValueError, match=name):
            BlurParams(**bad)


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (5, 7), (6, 9), (31, 40), (33, 1)])
def test_downsample_comparisons_equal_their_argmin_twin(shape):
    # Ties (few distinct depths), background of every kind, odd sizes, a finite background depth and
    # float32 normals: the strided comparisons pick the argmin twin's texel, bit for bit.
    from hbao_ref.resolution import downsample_blocks, downsample_depth_unchecked

    rng = np.random.default_rng(sum(shape))
    d = rng.choice([1.0, 2.0, 2.0, 3.5, np.inf, np.nan, -1.0, 0.0, 9.0], size=shape)
    n = rng.normal(size=shape + (3,)).astype(np.float32)
    for bd in (np.inf, 3.0):
        fast = downsample_depth_unchecked(d, normals=n, background_depth=bd)
        slow = downsample_blocks(d, normals=n, background_depth=bd)
        np.testing.assert_array_equal(fast[0], slow[0])
        np.testing.assert_array_equal(fast[1], slow[1])
        assert fast[1].dtype == np.float64
        assert downsample_depth_unchecked(d, normals=None, background_depth=bd)[1] is None
    # not vacuous: some block picks a texel other than its first
    assert d.size < 100 or np.any(fast[0] != np.where(np.isfinite(d) & (d > 0) & (d < 3.0), d, np.inf)[0::2, 0::2])
