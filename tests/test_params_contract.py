"""The parameter contract of the library (issue 14; docs/stability.md, "The parameter contract").

* every field of HBAOParams and BlurParams, and every Camera builder, given extreme values
  (5e-324, 1e-200, 1e20, 1e300, inf, nan, huge integers, strings): either a ValueError naming the
  parameter or a value that computes a valid result without a warning;
* JSON parameters have their JSON types (``from_dict``);
* the library does not depend on the caller's NumPy error state: every public computing function
  gives the same bits under ``np.errstate(all="raise")`` as under the defaults;
* the work is capped at what can matter (the estimator's step loop).

Warnings are errors in this suite (pyproject: ``filterwarnings = error``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hbao_ref
from hbao_ref import BlurParams, Camera, HBAOParams
from hbao_ref import _validate as v
from hbao_ref.params import MAX_BLUR_RADIUS, MAX_COUNT, MAX_NOISE_SIZE, MIN_SIGMA_SPATIAL
from hbao_ref.scenes import load_scene

EXTREMES = [5e-324, 1e-310, 1e-200, 1e-20, 0.5, 1.0, 7, 1e20, 1e300, 1.7e308, math.inf, -math.inf, math.nan, -1, 0,
            -0.0, 10**30, 10**400, 2**12 + 1, 2**16 + 1, "0.5", "inf", None, True, [1]]


@pytest.fixture(scope="module")
def small():
    d, cam, n = load_scene("bunny")
    d = d[::10, ::10].copy()  # 24 x 32
    n = n[::10, ::10].copy()
    return d, Camera.perspective(55, d.shape[1], d.shape[0]), n


def _fields(cls):
    return [f.name for f in dataclasses.fields(cls)]


def _valid_ao(ao, shape):
    assert ao.shape == shape and np.all(np.isfinite(ao)) and np.all((ao >= 0) & (ao <= 1))


@pytest.mark.parametrize("field", _fields(HBAOParams))
def test_every_hbao_field_rejects_by_name_or_computes(small, field):
    d, cam, n = small
    for value in EXTREMES:
        try:
            p = HBAOParams(**{field: value})
        except ValueError as e:
            assert str(e).startswith(field), (field, value, e)
            continue
        assert not isinstance(value, (str, bool, list)) or field in ("falloff", "offscreen", "noise"), (field, value)
        for dt in (np.float32, np.float64):
            with np.errstate(all="raise"):
                _valid_ao(hbao_ref.render(d, cam, p, dtype=dt, resolution="half"), d.shape)
                _valid_ao(hbao_ref.hbao(d, cam, p, normals=n, dtype=dt), d.shape)


@pytest.mark.parametrize("field", [f for f in _fields(BlurParams)])
def test_every_blur_field_rejects_by_name_or_computes(small, field):
    d, cam, n = small
    raw = hbao_ref.hbao(d, cam, HBAOParams(radius=0.3))
    for value in EXTREMES:
        try:
            b = BlurParams(**{field: value})
        except ValueError as e:
            assert str(e).startswith(field), (field, value, e)
            continue
        geo = dict(normals=n, camera=cam) if b.uses_normals else {}  # the geometry terms' inputs (issue 15)
        for dt in (np.float32, np.float64):
            with np.errstate(all="raise"):
                _valid_ao(hbao_ref.cross_bilateral_blur(raw, d, params=b, dtype=dt, **geo), d.shape)
                _valid_ao(hbao_ref.render(d, cam, HBAOParams(radius=0.3), blur=b, dtype=dt, resolution="half"),
                          d.shape)


def test_bounds_are_the_documented_ones():
    assert HBAOParams(directions=MAX_COUNT, steps=MAX_COUNT).steps == 2**12
    for kw in (dict(directions=MAX_COUNT + 1), dict(steps=MAX_COUNT + 1), dict(noise_size=MAX_NOISE_SIZE + 1),
               dict(directions=1e20), dict(steps=1e300), dict(seed=2**63)):
        with pytest.raises(ValueError, match=next(iter(kw))):
            HBAOParams(**kw)
    assert HBAOParams(noise_size=MAX_NOISE_SIZE).noise_size == 4096
    with pytest.raises(ValueError, match="size"):
        hbao_ref.noise_texture(size=100_000)
    assert BlurParams(radius_px=MAX_BLUR_RADIUS, sigma_spatial=MIN_SIGMA_SPATIAL).radius_px == 2**16
    for kw in (dict(radius_px=MAX_BLUR_RADIUS + 1), dict(radius_px=10**20), dict(sigma_spatial=1e-200)):
        with pytest.raises(ValueError, match=next(iter(kw))):
            BlurParams(**kw)
    # workers: 1e20 was accepted (issue 14, "Resources"); the tile plan rounds its tile count up to a
    # multiple of the workers.
    from hbao_ref.parallel import MAX_WORKERS

    depth, cam = np.full((4, 4), 2.0), hbao_ref.Camera.perspective(60, 4, 4)
    assert hbao_ref.hbao(depth, cam, workers=MAX_WORKERS).shape == (4, 4)
    for w in (MAX_WORKERS + 1, 10**20, 0, 2.0):
        with pytest.raises(ValueError, match="workers"):
            hbao_ref.hbao(depth, cam, workers=w)
    # The port-convention switches' bounds keep their factors finite in float32 (hbao_ref.params).
    from hbao_ref.params import MAX_CONTRAST, MAX_SKY_DEPTH

    assert HBAOParams(contrast=MAX_CONTRAST, sky_depth=MAX_SKY_DEPTH).contrast == 1e6
    for kw in (dict(contrast=MAX_CONTRAST * 1.01), dict(contrast=1e300), dict(sky_depth=1e300)):
        with pytest.raises(ValueError, match=next(iter(kw))):
            HBAOParams(**kw)


def test_from_dict_takes_json_types_only():
    # 591ea6f accepted {"radius": "0.5"} (float("0.5")) and {"directions": 1e300}.
    for cls, d, name in [
        (HBAOParams, {"radius": "0.5"}, "radius"), (HBAOParams, {"directions": "6"}, "directions"),
        (HBAOParams, {"directions": 1e300}, "directions"), (HBAOParams, {"steps": 6.5}, "steps"),
        (HBAOParams, {"seed": False}, "seed"), (HBAOParams, {"falloff": 0}, "falloff"),
        (HBAOParams, {"radius": "inf"}, "radius"), (HBAOParams, {"background_depth": "-inf"}, "background_depth"),
        (HBAOParams, {"angle_bias_deg": [30]}, "angle_bias_deg"), (HBAOParams, {"noise_size": 10**5000}, "noise_size"),
        (HBAOParams, {"radius": 10**5000}, "radius"),
        (BlurParams, {"radius_px": "7"}, "radius_px"), (BlurParams, {"separable": 1}, "separable"),
        (BlurParams, {"separable": "true"}, "separable"), (BlurParams, {"sigma_range": "0.05"}, "sigma_range"),
        (BlurParams, {"border": None}, "border"),
    ]:
        with pytest.raises(ValueError, match=name) as e:
            cls.from_dict(d)
        assert len(str(e.value)) < 200  # a 5,000-digit integer is not printed whole
    # What JSON does hold: integral floats for integers, "inf" where inf is valid, null for the optional.
    p = HBAOParams.from_dict({"directions": 8.0, "steps": 1e3, "background_depth": "inf", "max_radius_px": None})
    assert (p.directions, p.steps, p.background_depth) == (8, 1000, math.inf)
    assert isinstance(p.directions, int) and isinstance(p.steps, int)
    b = BlurParams.from_dict({"sigma_range": "inf", "sigma_spatial": None, "radius_px": 3.0})
    assert (b.sigma_range, b.radius_px) == (math.inf, 3)
    for p in (HBAOParams(background_depth=50.0, max_radius_px=9.5), BlurParams(sigma_range=math.inf)):
        assert type(p).from_json(p.to_json()) == p


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400),
                       st.sampled_from([5e-324, 1e-308, 2.2250738585072014e-308, 1e-200, 1e300, 1.7976931348623157e308])),
       which=st.sampled_from(["fovy", "aspect", "ortho_h", "ortho_w", "fx", "fy", "cx", "proj00", "proj11", "proj02",
                              "oproj00", "oproj03", "near", "far"]),
       size=st.tuples(st.integers(1, 5000), st.integers(1, 5000)))
def test_camera_builders_raise_value_error_or_give_a_usable_camera(value, which, size):
    # 591ea6f: Camera.perspective(5e-324, ...) raised ZeroDivisionError; tiny or huge values made
    # fx, fy overflow to inf or 0 (then Camera named fx, not the argument) or 1/fx overflow.
    w, h = size
    persp = np.array([[1.2, 0, 0, 0], [0, 1.6, 0, 0], [0, 0, -1.01, -0.2], [0, 0, -1, 0]])
    ortho = np.array([[0.5, 0, 0, 0], [0, 0.6, 0, 0], [0, 0, -0.02, -1.0], [0, 0, 0, 1]])
    try:
        if which == "fovy":
            cam = Camera.perspective(value, w, h)
        elif which == "aspect":
            cam = Camera.perspective(60, w, h, aspect=value)
        elif which == "ortho_h":
            cam = Camera.orthographic(value, w, h)
        elif which == "ortho_w":
            cam = Camera.orthographic(2.0, w, h, view_width=value)
        elif which in ("fx", "fy", "cx"):
            kw = dict(fx=500.0, fy=500.0, cx=w / 2, cy=h / 2, width=w, height=h)
            kw[which] = value
            cam = Camera.from_intrinsics(**kw)
        elif which.startswith("proj") or which.startswith("oproj"):
            m = (persp if which.startswith("proj") else ortho).copy()
            i, j = int(which[-2]), int(which[-1])
            m[i, j] = value if not isinstance(value, int) or abs(value) < 1e300 else float("inf")
            cam = Camera.from_projection(m, w, h)
        else:
            cam = Camera.perspective(60, w, h)
            near, far = (value, 1e3) if which == "near" else (0.1, value)
            m = cam.projection_matrix(near=near, far=far)
            assert np.all(np.isfinite(m))
    except ValueError as e:
        assert str(e), which
        return
    for f in (cam.fx, cam.fy):
        assert math.isfinite(f) and f > 0 and math.isfinite(1.0 / f) and 1.0 / f > 0
    assert math.isfinite(cam.cx) and math.isfinite(cam.cy)
    assert all(math.isfinite(c) for c in cam.unproject_coefficients())


def test_camera_perspective_tiny_fovy_is_a_value_error_naming_it():
    for fovy in (5e-324, 1e-310):
        with pytest.raises(ValueError, match="fovy_deg"):
            Camera.perspective(fovy, 64, 48)
    with pytest.raises(ValueError, match="view_height"):
        Camera.orthographic(5e-324, 64, 48)
    with pytest.raises(ValueError, match="view_height"):
        Camera.orthographic(1e308, 64, 48)
    with pytest.raises(ValueError, match="fx"):
        Camera(64, 48, 5e-324, 1.0, 32, 24)
    with pytest.raises(ValueError, match="ortho"):
        Camera.from_dict({"width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 2, "cy": 2, "ortho": "false"})


def test_validate_module_messages_name_the_parameter():
    with pytest.raises(ValueError, match="^x must be a number"):
        v.number("x", "1.0")
    with pytest.raises(ValueError, match="^x must be an integer in \\[1, 3\\], got 4.0"):
        v.integer("x", 4.0, hi=3)
    assert v.integer("x", np.int16(3)) == 3 and v.integer("x", 1e6, hi=10**7) == 10**6
    assert v.number("x", 10**400, allow_inf=True) == math.inf
    with pytest.raises(ValueError, match="^x must be finite, got an integer of about 401 digits"):
        v.number("x", 10**400)
    with pytest.raises(ValueError, match="^dtype must be float32 or float64"):
        v.float_dtype("float16")
    with pytest.raises(ValueError, match="^img must be a 2-D"):
        v.real_image("img", np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="^img must be real"):
        v.real_image("img", np.zeros((2, 2), complex))
    # The old names stay importable from params for the modules that still use them.
    from hbao_ref.params import _choice, _integer, _number, is_real_dtype

    assert (_number, _integer, _choice, is_real_dtype) == (v.number, v.integer, v.choice, v.is_real_dtype)


# --------------------------------------------------------------------------------------------------
# The library's own error state


def _public_calls():
    """Every public computing function, called on bundled scenes (the issue's case: bunny, half)."""
    d, cam, n = load_scene("bunny")
    dh, nh = hbao_ref.downsample_depth(d, normals=n)
    ch = hbao_ref.half_camera(cam)
    p = HBAOParams(radius=0.5)
    raw = hbao_ref.hbao(dh, ch, p, normals=nh)
    tri = np.array([[[-1.0, -1.0, -3.0], [1.0, -1.0, -3.0], [0.0, 1.0, -2.0]]])
    calls = {
        "render half": lambda: hbao_ref.render(d, cam, p, resolution="half"),
        "render half float32": lambda: hbao_ref.render(d, cam, p, resolution="half", dtype=np.float32),
        "render full stages": lambda: hbao_ref.render(d, cam, p, normals=n, return_stages=True)[1]["raw_ao"],
        "hbao float32": lambda: hbao_ref.hbao(d, cam, p, dtype=np.float32),
        "converged_hbao": lambda: hbao_ref.converged_hbao(d, cam, HBAOParams(radius=0.5, angle_bias_deg=0.0),
                                                          directions=16,
                                                          pixels=np.argwhere(np.isfinite(d))[::97]),
        "cross_bilateral_blur": lambda: hbao_ref.cross_bilateral_blur(hbao_ref.hbao(d, cam, p), d),
        "cross_bilateral_blur exact float32": lambda: hbao_ref.cross_bilateral_blur(
            hbao_ref.hbao(d, cam, p), d, hbao_ref.BlurParams(separable=False), dtype=np.float32),
        "bilateral_upsample_blur": lambda: hbao_ref.bilateral_upsample_blur(raw, dh, d),
        "downsample_depth": lambda: hbao_ref.downsample_depth(d, normals=n)[1],
        "reconstruct_normals": lambda: hbao_ref.reconstruct_normals(d, cam),
        "noise_texture": lambda: hbao_ref.noise_texture(size=64, seed=3),
        "apply_ao": lambda: hbao_ref.apply_ao(np.stack([d] * 3, -1), raw.repeat(2, 0).repeat(2, 1)[:240, :320]),
        "camera eye_positions": lambda: cam.eye_positions(d),
        "camera project": lambda: np.stack(cam.project(*cam.unproject(1.5, 2.5, np.array([1e-300, 2.0, 1e300])))),
        "sigma helpers": lambda: np.array([hbao_ref.sigma_range_from_sharpness(1e-300),
                                           hbao_ref.blur.sigma_spatial_from_blur_falloff(1e300)]),
        "wall_accessibility": lambda: hbao_ref.truth.wall_accessibility(np.array([1e-300, 0.5, 1e300]),
                                                                        falloff="quadratic"),
        "sobol_2d": lambda: hbao_ref.truth.sobol_2d(64),
        "orthonormal_basis": lambda: np.stack(hbao_ref.truth.orthonormal_basis(
            np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1e-300, 1.0, 1e-300]]))),
        "raytraced_ao": lambda: hbao_ref.truth.raytraced_ao(tri, np.zeros((2, 3)) + [0, 0, -1], np.array(
            [[0.0, 0.0, -1.0], [0.0, 1e-300, -1.0]]), radius=5.0, samples=16, replicas=2),
        "sphere_scene": lambda: hbao_ref.synthetic.sphere_scene(40, 30)[0],
    }
    return calls


def test_every_public_function_ignores_the_callers_error_state():
    # 591ea6f: under np.errstate(all="raise") an underflow (a weight exp(-800) that is 0 by design)
    # raised FloatingPointError in the bunny at half resolution.
    import hbao_ref.synthetic  # noqa: F401
    import hbao_ref.truth  # noqa: F401

    for name, call in _public_calls().items():
        want = call()
        for state in ("raise", "ignore", "warn"):
            with np.errstate(all=state):
                got = call()
            got, want_a = (np.asarray(x[0] if isinstance(x, tuple) else x) for x in (got, want))
            np.testing.assert_array_equal(got, want_a, err_msg=f"{name} under errstate(all={state!r})")
    assert np.geterr()["under"] == "ignore"  # the caller's state is restored


# --------------------------------------------------------------------------------------------------
# Work capped at what can matter


def test_estimator_step_loop_stops_at_the_tiles_largest_step_count(small, monkeypatch):
    # max_radius_px = 6: no pixel takes more than 6 samples per direction, so steps = 4096 must
    # give the bits of steps = 6 and do the work of 6: the per-step counts of a tile are formed
    # for at most 6 steps (591ea6f formed 4096 of them per tile, and 1e6 for steps=1e6).
    import hbao_ref.estimator as est

    d, cam, _ = small
    small_run = hbao_ref.hbao(d, cam, HBAOParams(radius=2.0, max_radius_px=6, steps=6))
    calls = []

    class CountingNumpy:
        def __getattr__(self, name):
            return getattr(np, name)

        @staticmethod
        def count_nonzero(*a, **k):
            calls.append(1)
            return np.count_nonzero(*a, **k)

    monkeypatch.setattr(est, "np", CountingNumpy())
    big = hbao_ref.hbao(d, cam, HBAOParams(radius=2.0, max_radius_px=6, steps=MAX_COUNT), workers=1)
    tiles = len(hbao_ref.tiles.tile_plan(d.shape, None, hbao_ref.tiles.tile_pixels(np.float64), workers=1))
    assert 0 < len(calls) <= 6 * tiles
    monkeypatch.undo()
    np.testing.assert_array_equal(big, small_run)
    assert not np.all(small_run == 1.0)  # the scene has occlusion: the test compares something
