"""The N.V estimator of the HBAO+ lineage (docs/algorithm.md, "The N.V estimator", N1-N6).

Truths: closed forms worked by hand from the shaders' formulas (one sample of a
step, the weights, the denominator, planes), and the slow per-pixel loop
hbao_ref/reference/ndotv.py written from the algorithm text, which the vectorised
code must match to 1e-10 in float64 for every field and combination, with and
without normals, perspective and orthographic. Each field is shown to change
the result on the test scene, so a fast path that ignored it would fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hbao_ref import Camera, HBAOParams, converged_hbao, hbao, noise_texture
from hbao_ref.params import NDOTV_FIELDS, PRESETS
from reference.estimator import hbao_loop  # the slow loop of both estimators
from hbao_ref.reference.ndotv import converged_pixel, ndotv_loop, ndotv_pixel
from scenes import plane_depth, random_normals, tilted_normal

NOISE = noise_texture(size=4, seed=0)
LINEAGE = ("gl_ssao", "gl_ssao_cacheaware", "hbao_plus")


def fast(depth, cam, params, **kw):
    return hbao(depth, cam, params, **kw)


def _scene(ortho: bool, H: int = 20, W: int = 24):
    """Bumpy terrain with a background hole, a depth step toward the camera and the border close by."""
    rng = np.random.default_rng(11)
    cam = Camera.orthographic(3.0, W, H) if ortho else Camera.perspective(62.0, W, H)
    i, j = np.mgrid[0:H, 0:W]
    d = 4.0 + 0.3 * np.sin(0.7 * j) * np.cos(0.5 * i) + 0.05 * rng.standard_normal((H, W)) + 0.04 * i
    d[:, 15:] -= 0.6
    d[5:8, 6:9] = np.inf
    return d, cam


def _radius(ortho):
    return 0.9 if ortho else 2.2


BASE = dict(estimator="ndotv", directions=5, steps=3)

#: name -> (the case's fields on top of BASE, the fields it is compared against to show it matters).
CASES = {
    "base": ({}, dict(estimator="horizon")),  # the estimator field itself
    "ndotv_bias": (dict(ndotv_bias=0.3), {}),
    "power": (dict(power=2.5), {}),
    "march_radius_scale": (dict(march_radius_scale=0.5), {}),
    "fixed": (dict(step_count="fixed", radius=0.35), dict(radius=0.35)),  # R_px of 1.5-2.5: floor takes 1-2
    "fixed_max_radius": (dict(step_count="fixed", max_radius_px=3.0), dict(step_count="fixed")),
    "floor_max_radius": (dict(max_radius_px=3.0), {}),
    "sdk": (dict(step_count="sdk", radius=0.35), dict(radius=0.35)),
    "sdk_cut": (dict(step_count="sdk", max_radius_px=3.0), dict(step_count="sdk")),
    "march_start": (dict(march_start="pixel"), {}),
    "deinterleave": (dict(deinterleave=4, step_count="fixed"), dict(step_count="fixed")),
    "deinterleave_floor": (dict(deinterleave=4, march_start="pixel"), dict(march_start="pixel")),
    "deinterleave_skip": (dict(deinterleave=4, step_count="fixed", offscreen="skip"),
                          dict(step_count="fixed", offscreen="skip")),
    "deinterleave_edge": (dict(deinterleave=4, step_count="fixed", offscreen="edge_depth"),
                          dict(step_count="fixed", offscreen="edge_depth")),
    "deinterleave_noise3": (dict(deinterleave=4, step_count="fixed", noise_size=3),
                            dict(step_count="fixed", noise_size=3)),
    "small_scale_ao": (dict(small_scale_ao=0.8), {}),  # 0.5 is the first weight 1 of None
    "large_scale_ao": (dict(small_scale_ao=1.0, large_scale_ao=1.6), dict(small_scale_ao=1.0)),
    "skip": (dict(offscreen="skip"), {}),
    "edge_depth": (dict(offscreen="edge_depth"), {}),
    "falloff_none": (dict(falloff="none"), {}),
    "sky_depth": (dict(sky_depth=3.9), {}),
    "contrast": (dict(contrast=1.7), {}),
    "jitter_direction": (dict(jitter="direction"), {}),
    "jitter_step": (dict(jitter="step", march_start="pixel"), dict(march_start="pixel")),
    "steps": (dict(steps=5), {}),
    "directions": (dict(directions=7), {}),
    "seed": (dict(seed=3), {}),
    "radius": (dict(radius=1.7), {}),
    "all_hbao_plus": (dict(step_count="fixed", march_start="pixel", deinterleave=4, offscreen="edge_depth",
                           small_scale_ao=1.0, large_scale_ao=0.7, ndotv_bias=0.2, power=2.0, sky_depth=3.9,
                           contrast=1.2, max_radius_px=20.0), dict(step_count="fixed")),
}


def _params(fields, ortho):
    return HBAOParams(**{**BASE, "radius": _radius(ortho), **fields})


def _noise(p):
    return None if p.noise == "none" else noise_texture(size=p.noise_size, seed=p.seed)


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("given_normals", [False, True], ids=["recon", "given"])
@pytest.mark.parametrize("name", list(CASES) + list(LINEAGE))
def test_fast_equals_slow_loop(name, given_normals, ortho):
    d, cam = _scene(ortho)
    if name in LINEAGE:
        p = HBAOParams.preset(name, radius=_radius(ortho), sky_depth=3.9)
    else:
        p = _params(CASES[name][0], ortho)
    normals = random_normals(np.random.default_rng(5), d.shape) if given_normals else None
    slow = ndotv_loop(d, cam, p, normals=normals, noise=_noise(p))
    assert np.max(np.abs(fast(d, cam, p, normals=normals, workers=2) - slow)) < 1e-10
    assert np.min(slow) < 0.9  # the scene is occluded somewhere: the comparison sees the estimator
    other = None if name in LINEAGE else CASES[name][1]
    if other is not None:
        # The field matters here: a fast path that ignored it would compute `reset`, which differs.
        q = _params(other, ortho)
        reset = hbao_loop(d, cam, q, normals=normals, noise=_noise(q))
        assert np.max(np.abs(slow - reset)) > 1e-3, name


@pytest.mark.parametrize("shape", [(18, 22), (17, 21), (13, 25)])
@pytest.mark.parametrize("offscreen", ["clamp", "skip", "edge_depth"])
def test_deinterleave_on_sides_that_are_not_multiples_of_4(shape, offscreen):
    """N5: layers of ceil((H - a) / 4) rows; samples clamped inside the layer (the residue's nearest texel)."""
    d, cam = _scene(False, *shape)
    p = HBAOParams.preset("hbao_plus", radius=2.2, offscreen=offscreen)
    slow = ndotv_loop(d, cam, p, noise=NOISE)
    assert np.max(np.abs(fast(d, cam, p) - slow)) < 1e-10


def test_noise_none_and_a_selection_of_pixels():
    d, cam = _scene(False)
    for name in LINEAGE:
        p = HBAOParams.preset(name, radius=2.2, noise="none")
        slow = ndotv_loop(d, cam, p)
        assert np.max(np.abs(fast(d, cam, p) - slow)) < 1e-10
        pix = np.array([[0, 0], [19, 23], [10, 12], [6, 7]])
        assert np.max(np.abs(fast(d, cam, p, pixels=pix) - slow[pix[:, 0], pix[:, 1]])) < 1e-10


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ortho=st.booleans(), given_normals=st.booleans(), step_count=st.sampled_from(["floor", "sdk", "fixed"]),
       march_start=st.sampled_from(["step", "pixel"]), deinterleave=st.sampled_from([1, 4]),
       offscreen=st.sampled_from(["clamp", "skip", "edge_depth"]), falloff=st.sampled_from(["quadratic", "none"]),
       small=st.one_of(st.none(), st.floats(0, 2)), large=st.floats(0, 2), bias=st.floats(0, 0.9),
       power=st.floats(0.25, 4), scale=st.floats(0.2, 1), jitter=st.sampled_from(["pixel", "direction", "step"]),
       sky=st.sampled_from([None, 3.9]), max_r=st.sampled_from([None, 2.5, 9.0]), steps=st.integers(1, 5),
       directions=st.integers(1, 6))
def test_fast_equals_slow_loop_for_random_combinations(ortho, given_normals, step_count, march_start, deinterleave,
                                                      offscreen, falloff, small, large, bias, power, scale, jitter,
                                                      sky, max_r, steps, directions):
    d, cam = _scene(ortho, 12, 16)
    p = HBAOParams(estimator="ndotv", radius=_radius(ortho), step_count=step_count, march_start=march_start,
                   deinterleave=deinterleave, offscreen=offscreen, falloff=falloff, small_scale_ao=small,
                   large_scale_ao=large if small is not None else 1.0, ndotv_bias=bias, power=power,
                   march_radius_scale=scale, jitter=jitter, sky_depth=sky, max_radius_px=max_r, steps=steps,
                   directions=directions)
    normals = random_normals(np.random.default_rng(2), d.shape) if given_normals else None
    slow = ndotv_loop(d, cam, p, normals=normals, noise=NOISE)
    assert np.max(np.abs(fast(d, cam, p, normals=normals) - slow)) < 1e-10


# ---------------------------------------------------------------------------------------------
# Closed forms, worked by hand from the shaders' formulas (gl_ssao ComputeAO / ComputeCoarseAO,
# HBAO+ ComputeAO / ComputeCoarseAO): no code of hbao-ref involved in the expected values.
# ---------------------------------------------------------------------------------------------

FX = 10.0  # orthographic: pixels per eye-space unit


def _ortho_step_scene(h, W=9, H=5, col=None):
    """Flat ground at depth 5 seen orthographically, one column ``col`` raised by ``h`` (nearer)."""
    cam = Camera(fx=FX, fy=FX, cx=W / 2, cy=H / 2, width=W, height=H, ortho=True)
    d = np.full((H, W), 5.0)
    if col is not None:
        d[:, col] -= h
    n = np.zeros((H, W, 3))
    n[..., 2] = 1.0
    return d, cam, n


def _term_by_hand(lateral_px, h, R, bias):
    """One sample ``lateral_px`` pixels to the side and ``h`` nearer, normal +Z, orthographic FX px/unit."""
    vx = lateral_px / FX
    vv = vx * vx + h * h
    return min(max(h / math.sqrt(vv) - bias, 0.0), 1.0) * min(max(1 - vv / (R * R), 0.0), 1.0)


@pytest.mark.parametrize("deinterleave", [1, 4])
@pytest.mark.parametrize("bias, power, small", [(0.0, 1.0, None), (0.1, 2.0, None), (0.25, 1.5, 0.7)])
def test_one_sample_of_a_raised_column_by_hand(deinterleave, bias, power, small):
    """1 direction (+x), 1 step, "fixed", "pixel": the only sample is 1 grid texel right (4 px deinterleaved)."""
    G, R = deinterleave, 0.8
    h = 0.05 if G == 1 else 0.3
    d, cam, n = _ortho_step_scene(h, W=12, col=2 + G)
    p = HBAOParams(estimator="ndotv", radius=R, directions=1, steps=1, step_count="fixed", march_start="pixel",
                   noise="none", ndotv_bias=bias, power=power, deinterleave=G, small_scale_ao=small)
    w = 1.0 if small is None else 2 * small
    ao = w * _term_by_hand(G, h, R, bias) / (1 * 1) / (1 - bias)
    want = min(max(1 - 2 * ao, 0.0), 1.0) ** power
    assert 0.05 < want < 0.95
    assert ndotv_pixel(d, cam, p, 2, 2, normals=n) == pytest.approx(want, abs=1e-12)
    assert fast(d, cam, p, normals=n)[2, 2] == pytest.approx(want, abs=1e-12)


def test_small_and_large_scale_weights_by_hand():
    """2 steps: the first sample weighs 2 small, the second large; the sum is still divided by N steps."""
    h1, h2, R, small, large = 0.04, 0.25, 1.2, 0.4, 1.0
    # R_px = R FX = 12, "fixed" with 2 steps: step = 4 px; "pixel": samples at 1 and 5 px.
    d, cam, n = _ortho_step_scene(0.0, W=12)
    d[:, 3] -= h1  # 1 px right of column 2
    d[:, 7] -= h2  # 5 px right of it
    p = HBAOParams(estimator="ndotv", radius=R, directions=1, steps=2, step_count="fixed", march_start="pixel",
                   noise="none", small_scale_ao=small, large_scale_ao=large)
    ao = (2 * small * _term_by_hand(1, h1, R, 0) + large * _term_by_hand(5, h2, R, 0)) / 2
    want = min(max(1 - 2 * ao, 0.0), 1.0)
    assert 0.05 < want < 0.95
    assert ndotv_pixel(d, cam, p, 2, 2, normals=n) == pytest.approx(want, abs=1e-12)
    assert fast(d, cam, p, normals=n)[2, 2] == pytest.approx(want, abs=1e-12)
    # HBAO+'s defaults (1, 1): the first sample counts twice
    p1 = p.replace(small_scale_ao=1.0, large_scale_ao=1.0)
    ao1 = (2 * _term_by_hand(1, h1, R, 0) + _term_by_hand(5, h2, R, 0)) / 2
    assert fast(d, cam, p1, normals=n)[2, 2] == pytest.approx(min(max(1 - 2 * ao1, 0.0), 1.0), abs=1e-12)


def test_off_screen_and_zero_samples_stay_in_the_denominator():
    """2 directions (+x off the image, -x onto a raised column), "skip": AO = term / (2 * 1)."""
    h, R = 0.05, 0.8
    W = 9
    d, cam, n = _ortho_step_scene(h, W=W, col=W - 2)
    p = HBAOParams(estimator="ndotv", radius=R, directions=2, steps=1, step_count="fixed", march_start="pixel",
                   noise="none", offscreen="skip")
    want = 1 - 2 * _term_by_hand(1, h, R, 0) / 2
    assert ndotv_pixel(d, cam, p, 2, W - 1, normals=n) == pytest.approx(want, abs=1e-12)
    assert fast(d, cam, p, normals=n)[2, W - 1] == pytest.approx(want, abs=1e-12)


def test_floor_denominator_is_the_samples_taken():
    """"floor" with R_px = 1.6 < steps: n = 1 sample per direction, AO = term / (N * 1), not / (N * steps)."""
    h = 0.01
    d, cam, n = _ortho_step_scene(h, W=9, col=3)
    R = 1.6 / FX  # R_px = 1.6: n = min(4, 1) = 1, step 0.8, the sample at 0.8 px -> texel +1
    p = HBAOParams(estimator="ndotv", radius=R, directions=1, steps=4, noise="none")
    want = min(max(1 - 2 * _term_by_hand(1, h, R, 0), 0.0), 1.0)
    assert ndotv_pixel(d, cam, p, 2, 2, normals=n) == pytest.approx(want, abs=1e-12)
    assert fast(d, cam, p, normals=n)[2, 2] == pytest.approx(want, abs=1e-12)
    # below one pixel there is nothing to march: A = 1 ("fixed" has no such cut, test below)
    assert fast(d, cam, p.replace(radius=0.9 / FX), normals=n)[2, 2] == 1.0


def test_zero_length_offset_counts_zero_without_nan():
    """A sample that snaps onto P's own texel (V = 0) adds 0: the shaders' 0 * rsqrt(0) would be NaN."""
    d, cam = _scene(False)
    p = HBAOParams(estimator="ndotv", radius=1e-3, step_count="fixed", steps=3, directions=4)
    a = fast(d, cam, p)
    assert np.all(np.isfinite(a)) and np.all(a == 1.0)
    assert np.all(ndotv_loop(d, cam, p, noise=NOISE) == 1.0)


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("name", LINEAGE)
@pytest.mark.parametrize("tilt", [0.0, 40.0, 75.0])
def test_plane_is_unoccluded(name, tilt, ortho):
    """On a plane every sample lies in the tangent plane: n.V = 0 and A = 1 (given exact normals), with the
    off-screen samples clamped to plane points ("clamp")."""
    H, W = 24, 32
    cam = Camera.orthographic(4.0, W, H) if ortho else Camera.perspective(60.0, W, H)
    nv = tilted_normal(tilt, 30.0)
    d = plane_depth(cam, nv, (0.0, 0.0, -5.0))
    nrm = np.broadcast_to(nv, (H, W, 3))
    p = HBAOParams.preset(name, radius=1.5, offscreen="clamp", ndotv_bias=0.0)
    a = fast(d, cam, p, normals=nrm)
    assert np.min(a) > 1 - 1e-9
    assert np.min(ndotv_loop(d, cam, p, normals=nrm, noise=NOISE)) > 1 - 1e-9


def test_edge_depth_darkens_the_border_of_a_receding_plane():
    """HBAO+'s header: clamp-to-edge "may cause false occlusion near screen borders"; "clamp" does not."""
    H, W = 24, 32
    cam = Camera.perspective(60.0, W, H)
    nv = tilted_normal(40.0, 90.0)  # receding toward the top border
    d = plane_depth(cam, nv, (0.0, 0.0, -5.0))
    nrm = np.broadcast_to(nv, (H, W, 3))
    p = HBAOParams.preset("hbao_plus", radius=1.5, ndotv_bias=0.0)
    assert np.min(fast(d, cam, p, normals=nrm)) < 0.99
    assert np.min(fast(d, cam, p.replace(offscreen="clamp"), normals=nrm)) > 1 - 1e-9


# ---------------------------------------------------------------------------------------------
# Layers, noise and stages
# ---------------------------------------------------------------------------------------------


def test_deinterleaved_layer_shares_one_noise_texel():
    """N5: with a 3x3 tile, pixel (i, j) reads texel ((i mod 4) mod 3, (j mod 4) mod 3) under deinterleave=4."""
    d, cam = _scene(False)
    p = HBAOParams.preset("hbao_plus", radius=2.2, noise_size=3)
    _, st = fast(d, cam, p, return_stages=True)
    tile = noise_texture(size=3, seed=0)
    i, j = np.mgrid[0:20, 0:24]
    want = tile[(i % 4) % 3, (j % 4) % 3, 1]
    fg = np.isfinite(d)
    assert np.array_equal(st["jitter"][fg], want[fg])
    # the default 4x4 tile: the same texel as without layers
    _, st4 = fast(d, cam, p.replace(noise_size=4), return_stages=True)
    _, st1 = fast(d, cam, p.replace(noise_size=4, deinterleave=1), return_stages=True)
    assert np.array_equal(st4["jitter"], st1["jitter"]) and np.array_equal(st4["rotation"], st1["rotation"])


@pytest.mark.parametrize("name", LINEAGE)
def test_stages_reproduce_the_result_and_the_slow_loop(name):
    d, cam = _scene(False)
    p = HBAOParams.preset(name, radius=2.2, sky_depth=3.9)
    ao, st = fast(d, cam, p, return_stages=True)
    from hbao_ref.stages import STAGES

    assert set(st) == set(STAGES)
    fg = np.isfinite(d)
    N = p.directions
    mean = st["wao"].sum(-1) / (N * np.maximum(st["steps"], 1)) / (1 - p.ndotv_bias)
    A = np.clip(1 - 2 * p.contrast * mean, 0, 1) ** p.power
    assert np.max(np.abs(np.where(fg, A, 1.0) - ao)) < 1e-12
    assert np.all(np.isnan(st["sin_h"])) and np.all(st["a_max"] == 0)
    for i, j in [(3, 4), (10, 17), (0, 23), (19, 0)]:
        rec = {}
        ndotv_pixel(d, cam, p, i, j, noise=NOISE, record=rec)
        assert st["radius_px"][i, j] == pytest.approx(rec["radius_px"], rel=1e-12)
        assert st["steps"][i, j] == rec["steps"]
        assert np.max(np.abs(st["wao"][i, j] - rec["wao"])) < 1e-12


def test_float32_agrees_with_float64():
    d, cam = _scene(False)
    for name in LINEAGE:
        p = HBAOParams.preset(name, radius=2.2, sky_depth=3.9)
        a64, a32 = fast(d, cam, p), fast(d, cam, p, dtype=np.float32)
        assert a32.dtype == np.float32 and np.max(np.abs(a64 - a32)) < 1e-4


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------


def test_defaults_are_the_horizon_estimator():
    p = HBAOParams()
    assert p.estimator == "horizon" and all(getattr(p, k) == v for k, v in NDOTV_FIELDS.items())
    assert p.step_count == "floor"


@pytest.mark.parametrize("field, value", [("estimator", "gtao"), ("ndotv_bias", 1.0), ("ndotv_bias", -0.1),
                                          ("power", 0.0), ("power", 17.0), ("march_radius_scale", 0.0),
                                          ("march_radius_scale", 1.5), ("march_start", "texel"),
                                          ("deinterleave", 2), ("deinterleave", 8), ("deinterleave", 4.5),
                                          ("small_scale_ao", 2.5), ("small_scale_ao", -1.0),
                                          ("large_scale_ao", 3.0), ("step_count", "adaptive")])
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"^{field}"):
        HBAOParams(**{"estimator": "ndotv", field: value} if field != "estimator" else {field: value})


@pytest.mark.parametrize("field, value", [("ndotv_bias", 0.1), ("power", 2.0), ("march_radius_scale", 0.5),
                                          ("step_count", "fixed"), ("march_start", "pixel"), ("deinterleave", 4),
                                          ("small_scale_ao", 1.0)])
def test_lineage_fields_need_the_ndotv_estimator(field, value):
    with pytest.raises(ValueError, match=f"^{field}=.*needs estimator='ndotv'"):
        HBAOParams(**{field: value})
    HBAOParams(estimator="ndotv", **{field: value})


def test_large_scale_ao_needs_small_scale_ao():
    with pytest.raises(ValueError, match="^large_scale_ao=.*needs small_scale_ao"):
        HBAOParams(estimator="ndotv", large_scale_ao=0.5)
    HBAOParams(estimator="ndotv", small_scale_ao=1.0, large_scale_ao=0.5)


@pytest.mark.parametrize("field, value", [("angle_bias_mode", "tangent"), ("tangent", "direction"),
                                          ("snapping", "step"), ("spacing_power", 2.0), ("depth_mip", "nearest")])
def test_horizon_switches_are_refused_with_ndotv(field, value):
    with pytest.raises(ValueError, match=f"^{field}=.*needs estimator='horizon'"):
        HBAOParams(estimator="ndotv", **{field: value})


def test_angle_bias_is_not_read_by_ndotv():
    d, cam = _scene(False)
    p = HBAOParams.preset("gl_ssao", radius=2.2)
    assert np.array_equal(fast(d, cam, p), fast(d, cam, p.replace(angle_bias_deg=0.0)))


@pytest.mark.parametrize("name", LINEAGE)
def test_presets_round_trip_and_cite_their_sources(name):
    p = HBAOParams.preset(name, radius=0.7, sky_depth=50.0)
    assert HBAOParams.from_json(p.to_json()) == p
    src = PRESETS[name]["source"]
    assert ("hbao.frag.glsl" in src) if name.startswith("gl_ssao") else ("CoarseAO_PS.hlsl" in src)
    assert p.estimator == "ndotv" and (p.directions, p.steps) == (8, 4) and p.ndotv_bias == 0.1
    assert p.step_count == "fixed" and p.march_start == "pixel" and p.offscreen == "edge_depth"


def test_preset_values():
    g, c, h = (HBAOParams.preset(n) for n in LINEAGE)
    assert (g.power, g.march_radius_scale, g.deinterleave, g.small_scale_ao) == (1.5, 0.5, 1, None)
    assert c == g.replace(deinterleave=4)
    assert (h.power, h.march_radius_scale, h.deinterleave, h.small_scale_ao, h.large_scale_ao) == (2.0, 1.0, 4, 1.0,
                                                                                                     1.0)
    # inside HBAO+'s host clamps (ConstantBuffers.cpp 93-98), which the preset does not enforce
    assert 0 <= h.ndotv_bias <= 0.5 and 1 <= h.power <= 4
    assert HBAOParams.preset("hbao_plus", power=6.0).power == 6.0


# ---------------------------------------------------------------------------------------------
# The converged limit
# ---------------------------------------------------------------------------------------------


def conv(depth, cam, params, **kw):
    return converged_hbao(depth, cam, params, **kw)


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("name, extra", [("gl_ssao", {}), ("hbao_plus", {}), ("hbao_plus", dict(offscreen="skip")),
                                         ("gl_ssao", dict(offscreen="clamp", falloff="none", max_radius_px=3.0)),
                                         ("hbao_plus", dict(large_scale_ao=0.6, contrast=1.3, ndotv_bias=0.3))])
def test_converged_equals_its_slow_loop(name, extra, ortho):
    d, cam = _scene(ortho)
    p = HBAOParams.preset(name, radius=_radius(ortho), sky_depth=3.9, **extra)
    normals = random_normals(np.random.default_rng(5), d.shape)
    pix = np.array([[3, 4], [10, 17], [0, 23], [19, 0], [12, 14], [7, 9]])
    for nrm in (None, normals):
        c = conv(d, cam, p, directions=24, normals=nrm, pixels=pix)
        slow = [converged_pixel(d, cam, p, i, j, normals=nrm, directions=24) for i, j in pix]
        assert np.max(np.abs(c - slow)) < 1e-10
        assert min(slow) < 0.95


def test_converged_is_the_limit_of_many_samples():
    """64 directions x 48 steps of the sampled estimator (no layers, no noise) lie near the converged mean."""
    d, cam = _scene(False)
    for name in ("gl_ssao", "hbao_plus"):
        q = HBAOParams.preset(name, radius=2.2, sky_depth=3.9, directions=64, steps=48, deinterleave=1,
                              march_start="step", noise="none", small_scale_ao=None, large_scale_ao=1.0)
        diff = np.abs(fast(d, cam, q) - conv(d, cam, q, directions=64))
        assert np.mean(diff) < 1e-2 and np.max(diff) < 0.05
        # and the 8 x 4 preset itself is further off than that
        p = HBAOParams.preset(name, radius=2.2, sky_depth=3.9)
        assert np.mean(np.abs(fast(d, cam, p) - conv(d, cam, p, directions=64))) > np.mean(diff)


@pytest.mark.parametrize("name", LINEAGE)
def test_converged_plane_is_unoccluded(name):
    H, W = 24, 32
    cam = Camera.perspective(60.0, W, H)
    nv = tilted_normal(50.0, 200.0)
    d = plane_depth(cam, nv, (0.0, 0.0, -5.0))
    p = HBAOParams.preset(name, radius=1.5, offscreen="clamp", ndotv_bias=0.0)
    assert np.min(conv(d, cam, p, directions=16, normals=np.broadcast_to(nv, (H, W, 3)))) > 1 - 1e-9


def test_converged_radius_limit_names_max_radius_px():
    d, cam = _scene(False)
    with pytest.raises(ValueError, match="^max_radius_px"):
        conv(d, cam, HBAOParams.preset("hbao_plus", radius=1e6), directions=4)


@pytest.mark.parametrize("resolution", ["full", "half"])
def test_render_runs_the_ndotv_estimator(resolution):
    """render() hands the preset to hbao(): at full resolution without a blur it is hbao() itself."""
    from hbao_ref import BlurParams, render

    d, cam = _scene(False)
    p = HBAOParams.preset("hbao_plus", radius=2.2, sky_depth=3.9)
    a = render(d, cam, p, blur=None, resolution=resolution)
    if resolution == "full":
        assert np.array_equal(a, fast(d, cam, p))
    b = render(d, cam, p, blur=BlurParams(), resolution=resolution)
    assert a.shape == b.shape == d.shape and np.all(np.isfinite(b)) and np.min(b) < 0.9


@pytest.mark.parametrize("offscreen", ["clamp", "skip", "edge_depth"])
@pytest.mark.parametrize("name", LINEAGE)
def test_extreme_radii_compute_without_a_warning(name, offscreen):
    """The parameter contract (docs/stability.md) under "ndotv": radii from 5e-324 to 1.7e308, both dtypes."""
    from hbao_ref.scenes import load_scene

    d, _, n = load_scene("bunny")
    d, n = d[::10, ::10].copy(), n[::10, ::10].copy()
    cam = Camera.perspective(55, d.shape[1], d.shape[0])
    for R in (5e-324, 1e-200, 0.5, 1e20, 1e300, 1.7e308):
        for sky in (None, 1e30):
            p = HBAOParams.preset(name, radius=R, offscreen=offscreen, sky_depth=sky)
            for dt in (np.float32, np.float64):
                with np.errstate(all="raise"):
                    a = fast(d, cam, p, normals=n, dtype=dt)
                assert np.all(np.isfinite(a)) and np.all((a >= 0) & (a <= 1)), (R, sky, dt)


@pytest.mark.parametrize("W", [12, 10])
def test_layer_edge_by_hand(W):
    """deinterleave=4, +x from the last column of its layer: "clamp" fetches the pixel itself (V = 0, term 0);
    "edge_depth" the off-screen texel 4 px right at the layer edge's depth: n.V/|V| = sin(a) for a normal
    tilted by a toward +x, falloff 1 - (4 / FX)^2 / R^2; "skip" 0."""
    a, R = math.radians(20.0), 0.8
    d, cam, _ = _ortho_step_scene(0.0, W=W)
    n = np.zeros((5, W, 3))
    n[..., 0], n[..., 2] = math.sin(a), math.cos(a)
    j = W - 1 if W % 4 == 0 else W - 3  # W = 10: column 7 is the last of residue 3 (3, 7), 11 is off the image
    base = dict(estimator="ndotv", radius=R, directions=1, steps=1, step_count="fixed", march_start="pixel",
                noise="none", deinterleave=4)
    term = (math.sin(a)) * (1 - (4 / FX) ** 2 / R**2)
    want = {"clamp": 1.0, "skip": 1.0, "edge_depth": 1 - 2 * term}
    for off, A in want.items():
        p = HBAOParams(**base, offscreen=off)
        assert ndotv_pixel(d, cam, p, 2, j, normals=n) == pytest.approx(A, abs=1e-12), off
        assert fast(d, cam, p, normals=n)[2, j] == pytest.approx(A, abs=1e-12), off
    # one column further in, the sample 4 px right is inside the image and on the plane: n.V = sin(a) too
    p = HBAOParams(**base, offscreen="clamp")
    assert fast(d, cam, p, normals=n)[2, j - 4] == pytest.approx(1 - 2 * term, abs=1e-12)


@pytest.mark.parametrize("name", LINEAGE)
def test_scale_invariance(name):
    """Depth, radius and sky depth scaled by k: the same accessibility (every term is a ratio), k = 1e-3 ... 1e6."""
    d, cam = _scene(False)
    p = HBAOParams.preset(name, radius=2.2, sky_depth=3.9)
    a = fast(d, cam, p)
    for k in (1e-3, 7.0, 1e6):
        b = fast(d * k, cam, p.replace(radius=2.2 * k, sky_depth=3.9 * k))
        assert np.max(np.abs(a - b)) < 1e-9, k
