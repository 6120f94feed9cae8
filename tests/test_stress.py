"""Numerical stability and bad input (issue 6): property tests and targeted cases.

Every bound used here is in ``bench/stress.py``'s ``BOUNDS`` and is derived or measured in
``docs/stability.md``; the stress report (``bench/stress.py``) runs the same scenarios at full size.
pytest runs with ``filterwarnings = error``, so any NumPy warning fails a test.
"""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hbao_ref.io as hio
from hbao_ref import BlurParams, Camera, HBAOParams, converged_hbao, cross_bilateral_blur, hbao, render
from hbao_ref.resolution import downsample_depth, half_camera
from scenes import random_normals, random_scene

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("hbao_stress", ROOT / "bench" / "stress.py")
stress = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stress)
BOUNDS = stress.BOUNDS

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def assert_valid(a, depth, background_depth=math.inf, dtype=np.float64):
    a = np.asarray(a)
    assert a.dtype == np.dtype(dtype)
    assert np.isfinite(a).all()
    assert a.min() >= 0 and a.max() <= 1
    assert np.all(a[stress.background(depth, background_depth)] == 1)


# ----------------------------------------------------------------------------- strategies

@st.composite
def depth_images(draw, max_side=12):
    """Small depth images mixing a random scale (1e-30 .. 1e30) with NaN, +/-inf, 0, negatives, subnormals."""
    H = draw(st.integers(1, max_side))
    W = draw(st.integers(1, max_side))
    scale = 10.0 ** draw(st.integers(-30, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    d = scale * (1 + rng.random((H, W)))
    kind = draw(st.sampled_from(["clean", "specials", "single", "patch"]))
    if kind == "specials":
        m = rng.random((H, W)) < draw(st.floats(0, 1))
        d[m] = rng.choice(stress.SPECIALS, int(m.sum()))
    elif kind == "single":
        d = np.full((H, W), draw(st.sampled_from(list(stress.SPECIALS))))
        d.flat[rng.integers(d.size)] = scale
    elif kind == "patch":
        i, j = rng.integers(0, H), rng.integers(0, W)
        d[i:i + rng.integers(1, H + 1), j:j + rng.integers(1, W + 1)] = draw(st.sampled_from([np.inf, np.nan, 0.0, -1.0]))
    return d, scale


@st.composite
def cases(draw):
    d, scale = draw(depth_images())
    H, W = d.shape
    if draw(st.booleans()):
        cam = Camera.orthographic(scale * 10.0 ** draw(st.integers(-2, 2)), W, H)
    else:
        cam = Camera.perspective(draw(st.floats(0.5, 179.5)), W, H)
    p = HBAOParams(
        radius=scale * 10.0 ** draw(st.integers(-6, 6)),
        directions=draw(st.integers(1, 4)),
        steps=draw(st.integers(1, 4)),
        angle_bias_deg=draw(st.one_of(st.just(0.0), st.floats(0, 89.999))),
        falloff=draw(st.sampled_from(["quadratic", "none"])),
        max_radius_px=draw(st.one_of(st.none(), st.floats(1, 20))),
        offscreen=draw(st.sampled_from(["clamp", "skip"])),
        noise=draw(st.sampled_from(["texture", "none"])),
        background_depth=draw(st.sampled_from([math.inf, 1.5 * scale])),
    )
    normals = None
    if draw(st.booleans()):
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        normals = rng.standard_normal((H, W, 3)) * 10.0 ** draw(st.integers(-10, 10))
        m = rng.random((H, W)) < 0.3
        normals[m] = rng.choice([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, 1e300], (int(m.sum()), 3))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    return d, cam, p, normals, dtype


# ----------------------------------------------------------------------------- any depth image

@FAST
@given(cases())
def test_any_depth_image_gives_finite_ao_in_unit_interval(case):
    d, cam, p, normals, dt = case
    assert_valid(hbao(d, cam, p, normals=normals, dtype=dt), d, p.background_depth, dt)


@settings(max_examples=25, deadline=None)
@given(cases(), st.sampled_from(["full", "half"]), st.integers(0, 3))
def test_any_depth_image_through_the_pipeline(case, resolution, blur_radius):
    d, cam, p, normals, dt = case
    a = render(d, cam, p, normals=normals, dtype=dt, resolution=resolution, blur=BlurParams(radius_px=blur_radius))
    assert_valid(a, d, p.background_depth, dt)


@settings(max_examples=20, deadline=None)
@given(cases())
def test_any_depth_image_converged(case):
    d, cam, p, normals, dt = case
    a = converged_hbao(d, cam, p.replace(max_radius_px=20.0), directions=8, normals=normals, dtype=dt)
    assert_valid(a, d, p.background_depth, dt)


@pytest.mark.parametrize("value", [1e-30, 1e30, 3.4e38, 1e300, 1.7e308, 5e-324, 1e-310])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("ortho", [False, True])
def test_extreme_uniform_scales(value, dtype, ortho):
    rng = np.random.default_rng(1)
    d = value * (1 + 0.05 * rng.random((7, 9))) if value < 1e300 else value * (0.9 + 0.05 * rng.random((7, 9)))
    cam = Camera.orthographic(1.0, 9, 7) if ortho else Camera.perspective(60, 9, 7)
    for radius in (1.0, value if value < 1e300 else 1e300):
        p = HBAOParams(radius=radius, angle_bias_deg=0.0)
        assert_valid(hbao(d, cam, p, dtype=dtype), d, dtype=dtype)
        assert_valid(render(d, cam, p, dtype=dtype), d, dtype=dtype)
        assert_valid(render(d, cam, p, dtype=dtype, resolution="half"), d, dtype=dtype)


def test_huge_depth_positions_are_finite():
    """Geometry rule (docs/stability.md): positions saturate at +/-DBL_MAX, normals never overflow."""
    from hbao_ref.geometry import background_mask, reconstruct_normals
    from hbao_ref.pixels import positions_at

    cam = Camera.perspective(170, 5, 4)  # fx < 1: X = (x - cx) d / fx overflows for d = 1.7e308
    d = np.full((4, 5), 1.7e308)
    bg = background_mask(d)
    rows, cols = np.divmod(np.arange(d.size), cam.width)
    P = np.stack(positions_at(d.reshape(-1), bg.reshape(-1), cam, rows, cols))  # the estimator's positions
    assert np.isfinite(P).all()
    assert np.abs(P[:2]).max() == np.finfo(np.float64).max  # saturated, not merely small
    n = reconstruct_normals(d, cam)
    assert np.isfinite(n).all()
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_radius_near_dbl_max(dtype):
    cam = Camera.perspective(60, 6, 5)
    d = 1e308 * (1 + 0.5 * np.random.default_rng(0).random((5, 6)))
    assert_valid(hbao(d, cam, HBAOParams(radius=1.7e308), dtype=dtype), d, dtype=dtype)


def test_converged_radius_beyond_image_is_cheap(monkeypatch):
    from hbao_ref.march import TileConstants

    calls = []
    orig = TileConstants.sample
    monkeypatch.setattr(TileConstants, "sample", lambda self, *a, **k: (calls.append(1), orig(self, *a, **k))[1])
    cam = Camera.perspective(60, 4, 4)
    d = 1 + 0.1 * np.random.default_rng(0).random((4, 4))
    a = converged_hbao(d, cam, HBAOParams(radius=2000.0 / cam.fy, angle_bias_deg=0.0), directions=4)  # R_px ~ 2000 at depth 1
    assert_valid(a, d)
    # Past the image every sample is the same clamped texel: about W + H samples per direction suffice.
    assert len(calls) <= 4 * 2 * (4 + 4), len(calls)


# ----------------------------------------------------------------------------- scale invariance

KS = [1e-6, 1e-2, 1e3, 1e7]


@pytest.fixture(scope="module")
def bunny():
    return stress.load_scene("bunny")


def test_scale_invariance_bundled_scene(bunny):
    """docs/stability.md, "Scale invariance": the bounds per precision and input rounding."""
    d, cam, _ = bunny
    fg = np.isfinite(d)
    p = HBAOParams(radius=0.5)
    for dt, bound in ((np.float64, BOUNDS["scale_f64_exact_input_max"]), (np.float32, BOUNDS["scale_f32_exact_input_max"])):
        a0 = hbao(d, cam, p, dtype=dt)
        for k in KS:
            e = np.abs(hbao(d * k, cam, p.replace(radius=0.5 * k), dtype=dt) - a0)[fg]
            assert e.max() <= bound, (dt, k, e.max())
    d32 = d.astype(np.float32)
    a0 = hbao(d32, cam, p, dtype=np.float32)
    for k in KS:
        e = np.abs(hbao(d32 * np.float32(k), cam, p.replace(radius=0.5 * k), dtype=np.float32) - a0)[fg]
        assert e.max() <= BOUNDS["scale_rounded_input_max"], (k, e.max())
        assert np.mean(e > BOUNDS["scale_rounded_input_tol"]) <= BOUNDS["scale_rounded_input_frac"], k


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(-6, 7), st.booleans(), st.booleans())
def test_scale_invariance_random_scenes(seed, log_k, ortho, with_normals):
    rng = np.random.default_rng(seed)
    d, cam = random_scene(rng, H=10, W=12, ortho=ortho)
    k = 10.0 ** log_k
    if ortho:  # an orthographic camera's pixels-per-unit scale with 1/k
        cam_k = Camera(cam.width, cam.height, cam.fx / k, cam.fy / k, cam.cx, cam.cy, ortho=True)
    else:
        cam_k = cam
    n = random_normals(rng, d.shape) if with_normals else None
    p = HBAOParams(radius=1.5, background_depth=40.0)
    a = hbao(d, cam, p, normals=n)
    ak = hbao(d * k, cam_k, p.replace(radius=1.5 * k, background_depth=40.0 * k), normals=n)
    np.testing.assert_allclose(ak, a, rtol=0, atol=BOUNDS["scale_f64_exact_input_max"])


# ----------------------------------------------------------------------------- grazing planes

@pytest.mark.parametrize("tilt", [85.0, 89.0, 89.5, 89.9])
@pytest.mark.parametrize("ortho", [False, True])
@pytest.mark.parametrize("given_normals", [False, True])
def test_grazing_planes_no_false_occlusion(tilt, ortho, given_normals):
    """docs/stability.md, "Grazing planes": bias 0, two-axis pixels; float32 and float64."""
    for az in (37.0, 143.0):
        depth, cam, n, R = stress.plane_case(tilt, az, ortho)
        ex = stress.one_axis_pixels(depth)
        nn = np.broadcast_to(n, depth.shape + (3,)) if given_normals else None
        for kw in stress.GRAZE_PARAMS:
            p = HBAOParams(radius=R, **kw)
            A = hbao(depth, cam, p, normals=nn)
            assert 1 - A[~ex].min() <= BOUNDS["graze_f64"], (az, 1 - A[~ex].min())
            assert_valid(A, depth)  # one-axis pixels: excluded from the bound, but valid
            b32 = BOUNDS["graze_f32_ortho" if ortho else "graze_f32_persp"]
            for din, dt in ((np.float64, np.float32), (np.float32, np.float32), (np.float32, np.float64)):
                A = hbao(depth.astype(din), cam, p, normals=nn, dtype=dt)
                assert 1 - A[~ex].min() <= b32, (az, din, dt, 1 - A[~ex].min())


# ----------------------------------------------------------------------------- degenerate normals

@pytest.fixture(scope="module")
def normal_scene():
    rng = np.random.default_rng(7)
    d, cam = random_scene(rng, H=12, W=12)
    return d, cam, random_normals(rng, d.shape), HBAOParams(radius=1.5, angle_bias_deg=10.0)


@pytest.mark.parametrize("scale", [1e-5, 3.0, 1e300, 1e-300, 1.7e308])
def test_unnormalised_normals_are_divided_by_their_length(normal_scene, scale):
    d, cam, n, p = normal_scene
    a = hbao(d, cam, p, normals=n * scale) if scale >= 1e-5 else None
    if a is not None:
        np.testing.assert_allclose(a, hbao(d, cam, p, normals=n), rtol=0, atol=1e-12)
    else:  # shorter than 1e-6: replaced by the reconstructed normal
        np.testing.assert_array_equal(hbao(d, cam, p, normals=n * scale), hbao(d, cam, p))


def test_normals_facing_away_are_flipped(normal_scene):
    d, cam, n, p = normal_scene
    np.testing.assert_array_equal(hbao(d, cam, p, normals=-n), hbao(d, cam, p, normals=n))


@pytest.mark.parametrize("bad", [0.0, -0.0, np.nan, np.inf, -np.inf, 1e-7])
def test_degenerate_normals_fall_back_to_reconstructed(normal_scene, bad):
    d, cam, n, p = normal_scene
    m = np.zeros(d.shape, bool)
    m[::3, 1::2] = True
    nb = n.copy()
    nb[m] = bad
    if bad == 0.0:
        nb[0, 1] = (np.nan, 0.0, 1.0)  # one NaN component is enough
    mixed = np.where(m[..., None], 0.0, n)  # zero vectors: the io convention for "missing"
    a = hbao(d, cam, p, normals=nb)
    assert_valid(a, d)
    np.testing.assert_array_equal(a, hbao(d, cam, p, normals=mixed))
    # all degenerate: exactly the reconstructed-normal result
    np.testing.assert_array_equal(hbao(d, cam, p, normals=np.full(d.shape + (3,), bad)), hbao(d, cam, p))


@FAST
@given(st.integers(0, 2**32 - 1), st.sampled_from([np.float16, np.float32, np.float64, np.int32]))
def test_random_degenerate_normals_never_give_nan(seed, ndtype):
    rng = np.random.default_rng(seed)
    d, cam = random_scene(rng, H=9, W=11, ortho=bool(seed % 2))
    n = rng.standard_normal(d.shape + (3,)) * 10.0 ** rng.integers(-8, 8, d.shape)[..., None]
    m = rng.random(d.shape) < 0.4
    n[m] = rng.choice([0.0, np.nan, np.inf, -np.inf, 1e-300, 1e300], (int(m.sum()), 3))
    with np.errstate(over="ignore", invalid="ignore"):
        n = n.astype(ndtype) if ndtype is not np.int32 else np.nan_to_num(np.clip(n, -100, 100)).astype(ndtype)
    for dt in (np.float32, np.float64):
        assert_valid(hbao(d, cam, HBAOParams(radius=1.2), normals=n, dtype=dt), d, dtype=dt)


# ----------------------------------------------------------------------------- degenerate sizes

SIZES = [(1, 1), (1, 7), (7, 1), (2, 2), (1, 2), (2, 1), (3, 1)]
SIZE_PARAMS = [HBAOParams(radius=1e-9), HBAOParams(radius=1e9), HBAOParams(directions=1, steps=1),
               HBAOParams(max_radius_px=1), HBAOParams(radius=1e9, max_radius_px=1.0, offscreen="skip")]


@pytest.mark.parametrize("shape", SIZES)
@pytest.mark.parametrize("ortho", [False, True])
def test_degenerate_sizes_and_params(shape, ortho):
    H, W = shape
    cam = Camera.orthographic(1.0, W, H) if ortho else Camera.perspective(60, W, H)
    d = 1 + np.random.default_rng(H * 10 + W).random(shape)
    for p in SIZE_PARAMS:
        for dt in (np.float32, np.float64):
            assert_valid(hbao(d, cam, p, dtype=dt), d, dtype=dt)
            for res in ("full", "half"):
                assert_valid(render(d, cam, p, dtype=dt, resolution=res), d, dtype=dt)
    assert_valid(converged_hbao(d, cam, HBAOParams(radius=1e-9)), d)
    assert_valid(converged_hbao(d, cam, HBAOParams(radius=3.0, max_radius_px=1.0), directions=7), d)


def test_radius_under_a_pixel_everywhere_is_unoccluded():
    d, cam = random_scene(np.random.default_rng(2), H=10, W=12)
    np.testing.assert_array_equal(hbao(d, cam, HBAOParams(radius=1e-6)), 1.0)
    np.testing.assert_array_equal(hbao(d, cam, HBAOParams(radius=10.0, max_radius_px=1.0 - 0.0)) <= 1, True)


def test_half_resolution_of_1x1():
    cam = Camera.perspective(60, 1, 1)
    dh, nh = downsample_depth(np.array([[2.0]]), normals=np.array([[[0.0, 0.0, 1.0]]]))
    assert dh.shape == (1, 1) and nh.shape == (1, 1, 3) and dh[0, 0] == 2.0
    assert half_camera(cam).shape == (1, 1)
    for d in (np.array([[2.0]]), np.array([[np.nan]])):
        a = render(d, cam, resolution="half")
        assert a.shape == (1, 1)
        assert_valid(a, d)


# ----------------------------------------------------------------------------- input types

@pytest.fixture(scope="module")
def typed_scene():
    d, cam = random_scene(np.random.default_rng(9), H=12, W=12, background=False)
    return d, cam, HBAOParams(radius=1.5)


def _layouts(d, tmp_path):
    ro = d.copy()
    ro.flags.writeable = False
    mm = np.memmap(tmp_path / "d.bin", dtype=np.float64, mode="w+", shape=d.shape)
    mm[:] = d
    mm.flush()
    return {
        "fortran": np.asfortranarray(d),
        "reversed view": d[:, ::-1].copy()[:, ::-1],
        "strided view": np.repeat(d, 2, axis=1)[:, ::2],
        "transposed view": np.ascontiguousarray(d.T).T,
        "read-only": ro,
        "memmap": mm,
        "read-only memmap": np.memmap(tmp_path / "d.bin", dtype=np.float64, mode="r", shape=d.shape),
        "list": d.tolist(),
    }


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_layouts_give_identical_results(typed_scene, tmp_path, dtype):
    d, cam, p = typed_scene
    ref = hbao(d, cam, p, dtype=dtype)
    for name, v in _layouts(d, tmp_path).items():
        before = np.array(v, copy=True)
        a = hbao(v, cam, p, dtype=dtype)
        assert a.dtype == np.dtype(dtype), name
        np.testing.assert_array_equal(a, ref, err_msg=name)
        np.testing.assert_array_equal(np.asarray(v), before, err_msg=name)  # input never modified
        np.testing.assert_array_equal(render(v, cam, p, dtype=dtype), render(d, cam, p, dtype=dtype), err_msg=name)


@pytest.mark.parametrize("in_dtype", [np.float16, np.float32, np.int16, np.int32, np.int64, np.uint8, np.uint16])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, None])
def test_output_dtype_rule(typed_scene, in_dtype, dtype):
    """Rule (docs/conventions.md, Dtypes): the output is ``dtype`` (default float64) whatever the input dtype;
    the input is converted as if by ``astype(float64)`` first."""
    d, cam, p = typed_scene
    if np.issubdtype(in_dtype, np.integer):
        v = np.round(d * 10).astype(in_dtype)
        p = p.replace(radius=15.0)
    else:
        v = d.astype(in_dtype)
    kw = {} if dtype is None else {"dtype": dtype}
    out_dt = np.float64 if dtype is None else dtype
    a = hbao(v, cam, p, **kw)
    assert a.dtype == np.dtype(out_dt)
    np.testing.assert_array_equal(a, hbao(v.astype(np.float64), cam, p, **kw))
    r = render(v, cam, p, **kw)
    assert r.dtype == np.dtype(out_dt)
    assert_valid(r, v, dtype=out_dt)


@pytest.mark.parametrize("bad", [np.ones((4, 4), bool), np.ones((4, 4), complex), np.array([["a"] * 4] * 4),
                                 np.ones((4, 4, 1)), np.ones(4), np.ones((0, 4))])
def test_bad_depth_arrays_are_rejected_naming_depth(bad):
    cam = Camera.perspective(60, 4, 4)
    with pytest.raises(ValueError, match="depth"):
        hbao(bad, cam)
    with pytest.raises(ValueError, match="depth"):
        render(bad, cam)


def test_bool_depth_rejected_everywhere():
    b = np.ones((4, 4), bool)
    with pytest.raises(ValueError, match="depth"):
        converged_hbao(b, Camera.perspective(60, 4, 4), HBAOParams(radius=1.0))
    with pytest.raises(ValueError, match="depth"):
        downsample_depth(b)
    with pytest.raises(ValueError, match="depth"):
        cross_bilateral_blur(np.ones((4, 4)), b)


# ----------------------------------------------------------------------------- float32 vs float64

@pytest.mark.parametrize("name", ["bunny", "blender"])
def test_float32_against_float64_on_bundled_scenes(name):
    """docs/stability.md, "float32 against float64": measured max and RMS, bounded here."""
    d, cam, n = stress.load_scene(name)
    fg = np.isfinite(d)
    for bias in (0.0, 30.0):
        p = HBAOParams(radius=0.5, angle_bias_deg=bias)
        e = np.abs(hbao(d, cam, p, dtype=np.float32).astype(np.float64) - hbao(d, cam, p))[fg]
        assert e.max() <= BOUNDS["f32_f64_hbao_max"], (bias, e.max())
        assert np.sqrt(np.mean(e * e)) <= BOUNDS["f32_f64_hbao_rms"], bias
    p = HBAOParams(radius=0.5)
    e = np.abs(render(d, cam, p, normals=n, dtype=np.float32).astype(np.float64) - render(d, cam, p, normals=n))[fg]
    assert e.max() <= BOUNDS["f32_f64_render_max"], e.max()
    assert np.sqrt(np.mean(e * e)) <= BOUNDS["f32_f64_render_rms"]


# ----------------------------------------------------------------------------- invalid parameters

@pytest.mark.parametrize("kwargs,name", stress.INVALID)
def test_invalid_hbao_params_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        HBAOParams(**kwargs)
    with pytest.raises(ValueError, match=name):
        HBAOParams.from_dict(dict(kwargs))
    with pytest.raises(ValueError, match=name):
        HBAOParams().replace(**kwargs)
    if {"radius", "angle_bias_deg", "falloff"} & set(kwargs):  # converged_hbao's deprecated keyword API
        with pytest.raises(ValueError, match=name), pytest.warns(DeprecationWarning):
            converged_hbao(np.ones((3, 3)), Camera.perspective(60, 3, 3), **{"radius": 1.0, **kwargs})


@pytest.mark.parametrize("kwargs,name", stress.INVALID_BLUR)
def test_invalid_blur_params_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BlurParams(**kwargs)
    with pytest.raises(ValueError, match=name), pytest.warns(DeprecationWarning):  # the 0.1 keyword form
        cross_bilateral_blur(np.ones((4, 4)), np.ones((4, 4)), **kwargs)


@pytest.mark.parametrize("fovy", stress.INVALID_FOVY)
def test_invalid_fovy_names_the_parameter(fovy):
    with pytest.raises(ValueError, match="fovy_deg"):
        Camera.perspective(fovy, 4, 4)


@pytest.mark.parametrize("kwargs,name", [(dict(fx=0.0), "fx"), (dict(fy=float("nan")), "fy"), (dict(cx=float("inf")), "cx"),
                                         (dict(width=0), "width"), (dict(height=1.5), "height")])
def test_invalid_camera_fields_name_the_field(kwargs, name):
    base = dict(width=4, height=4, fx=10.0, fy=10.0, cx=2.0, cy=2.0)
    with pytest.raises(ValueError, match=name):
        Camera(**{**base, **kwargs})


def test_invalid_api_arguments_name_the_parameter():
    d = np.ones((4, 4))
    cam = Camera.perspective(60, 4, 4)
    with pytest.raises(ValueError, match="dtype"):
        hbao(d, cam, dtype=np.float16)
    with pytest.raises(ValueError, match="params"):
        hbao(d, cam, {"radius": 1.0})
    with pytest.raises(ValueError, match="camera"):
        hbao(d, "camera")
    with pytest.raises(ValueError, match="normals"):
        hbao(d, cam, normals=np.ones((4, 4, 2)))


# ----------------------------------------------------------------------------- files

@pytest.fixture()
def good_exr(tmp_path):
    p = tmp_path / "good.exr"
    hio.write_exr(p, {"Z": np.full((8, 8), 2.0, np.float32)})
    return p


BAD_FILES = {
    "empty.exr": lambda raw: b"",
    "text.exr": lambda raw: b"this is not an image\n",
    "magic_only.exr": lambda raw: raw[:4],
    "header_cut.exr": lambda raw: raw[:40],
    "truncated.exr": lambda raw: raw[: len(raw) - 30],
    "half_file.exr": lambda raw: raw[: len(raw) // 2],
    "fake.png": lambda raw: b"\x89PNG\r\n\x1a\n" + b"\0" * 20,
    "depth.txt": lambda raw: b"1 2 3\n",
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_files_raise_input_error_naming_the_file(tmp_path, good_exr, name):
    p = tmp_path / name
    p.write_bytes(BAD_FILES[name](good_exr.read_bytes()))
    with pytest.raises(hio.InputError, match=str(p)):
        hio.read_depth(p)
    with pytest.raises(hio.InputError, match=str(p)):
        hio.read_normals(p, depth=np.ones((8, 8)), camera=Camera.perspective(60, 8, 8))


def test_exr_without_usable_channel(tmp_path):
    p = tmp_path / "nochan.exr"
    hio.write_exr(p, {"foo": np.ones((4, 4), np.float32), "bar": np.ones((4, 4), np.float32)})
    with pytest.raises(hio.InputError, match=str(p)):
        hio.read_depth(p)
    with pytest.raises(hio.InputError, match=str(p)):
        hio.read_normals(p, depth=np.ones((4, 4)), camera=Camera.perspective(60, 4, 4))
    with pytest.raises(hio.InputError, match=str(p)):
        hio.read_depth(f"{p}:Z")


def test_missing_file_and_directory(tmp_path):
    for p in (tmp_path / "missing.exr", tmp_path):
        with pytest.raises(hio.InputError, match=str(p)):
            hio.read_depth(p)


@pytest.mark.parametrize("fmt", ["exr", "png"])
def test_image_too_large_is_rejected_before_reading(tmp_path, monkeypatch, fmt):
    p = tmp_path / f"big.{fmt}"
    if fmt == "exr":
        hio.write_exr(p, {"Z": np.full((8, 8), 2.0, np.float32)})
    else:
        hio.write_png(p, np.full((8, 8), 0.5))
    monkeypatch.setattr(hio._files, "MAX_PIXELS", 63)  # where check_image_size looks it up
    with pytest.raises(hio.InputError, match="too large") as e:
        hio.read_depth(p, encoding="gl_window", near=0.1, far=10.0, camera=Camera.perspective(60, 8, 8))
    assert str(p) in str(e.value)
    monkeypatch.setattr(hio._files, "MAX_PIXELS", 2**31 - 1)
    monkeypatch.setattr(hio._files, "physical_memory", lambda: 64 * hio.BYTES_PER_PIXEL - 1)
    with pytest.raises(hio.InputError, match="in memory") as e:
        hio.read_depth(p, encoding="gl_window", near=0.1, far=10.0, camera=Camera.perspective(60, 8, 8))
    assert str(p) in str(e.value)


def test_memory_error_while_reading_becomes_input_error(good_exr, monkeypatch):
    def exhausted(path, names, *, header=None):
        raise MemoryError

    monkeypatch.setattr(hio.images, "read_channels", exhausted)  # where read_image decodes the pixels
    with pytest.raises(hio.InputError, match="too large") as e:
        hio.read_depth(good_exr)
    assert str(good_exr) in str(e.value)


@pytest.mark.parametrize("ao", [np.full((4, 4), np.nan), np.full((4, 4), 2.0), np.ones((0, 4)), np.ones((4, 4), complex)])
def test_bad_output_writes_nothing(tmp_path, ao):
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(hio.InputError):
        hio.write_ao_exr(tmp_path / "out.exr", ao)
    with pytest.raises(hio.InputError):
        hio.write_png(tmp_path / "out.png", ao)
    assert sorted(os.listdir(tmp_path)) == before


def test_stress_report_quick_bounds_are_consistent():
    """The bounds the report prints are the ones tested, each one positive and written in the docs."""
    text = (ROOT / "docs" / "stability.md").read_text()
    for key, value in BOUNDS.items():
        assert value > 0
        assert key in text, key
