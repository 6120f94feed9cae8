"""The port-convention switches of HBAOParams (issue 13; docs/algorithm.md, "Port conventions").

Truths: the slow per-pixel loop tests/reference/estimator.py (written from the
algorithm text, every switch), closed forms (planes, the cliff, the step-count
formula worked by hand, the contrast map) and the SDK's own definitions.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from hbao_ref import Camera, HBAOParams, converged_hbao, hbao, noise_texture
from hbao_ref.params import PRESETS
from reference.estimator import hbao_loop
from scenes import plane_depth, random_normals, tilted_normal
from test_estimator import cliff_A_finite, cliff_scene

NOISE = noise_texture(size=4, seed=0)

#: Every switch alone, the combinations the presets are made of, and the presets themselves.
SWITCHES = {
    "bias_tangent": dict(angle_bias_mode="tangent"),
    "direction": dict(tangent="direction"),
    "direction_tangent_bias": dict(tangent="direction", angle_bias_mode="tangent"),
    "step": dict(snapping="step"),
    "direction_step": dict(tangent="direction", snapping="step"),
    "edge_depth": dict(offscreen="edge_depth"),
    "edge_depth_direction": dict(offscreen="edge_depth", tangent="direction"),
    "sdk_counts": dict(step_count="sdk"),
    "sdk_counts_cut": dict(step_count="sdk", max_radius_px=1.5),
    "sky": dict(sky_depth=3.8),
    "sky_direction_edge": dict(sky_depth=3.8, tangent="direction", offscreen="edge_depth"),
    "contrast": dict(contrast=2.5),
    "skip_direction_step": dict(offscreen="skip", tangent="direction", snapping="step", falloff="none"),
    "all_sdk": dict(angle_bias_mode="tangent", tangent="direction", snapping="step", offscreen="edge_depth",
                    step_count="sdk", max_radius_px=2.0, sky_depth=3.8, contrast=1.7),
}


def _scene(ortho: bool):
    """16x12 bumpy terrain with a background hole, a depth step and the image border close by."""
    rng = np.random.default_rng(3)
    H, W = 12, 16
    cam = Camera.orthographic(3.0, W, H) if ortho else Camera.perspective(62.0, W, H)
    i, j = np.mgrid[0:H, 0:W]
    d = 4.0 + 0.25 * np.sin(0.9 * j) * np.cos(0.6 * i) + 0.04 * rng.standard_normal((H, W)) + 0.05 * i
    d[:, 11:] -= 0.5  # a step toward the camera
    d[4:7, 5:8] = np.inf  # background, read at sky_depth when it is set
    return d, cam


def _params(name, ortho):
    radius = 1.1 if ortho else 1.3
    if name in PRESETS:
        return HBAOParams.preset(name, radius=radius, max_radius_px=2.0, sky_depth=3.8)
    return HBAOParams(radius=radius, **SWITCHES[name])


CASES = list(SWITCHES) + list(PRESETS)


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("given", [False, True], ids=["recon", "given"])
@pytest.mark.parametrize("name", CASES)
def test_fast_equals_slow_loop(name, given, ortho):
    d, cam = _scene(ortho)
    p = _params(name, ortho)
    normals = random_normals(np.random.default_rng(5), d.shape) if given else None
    fast = hbao(d, cam, p, normals=normals, workers=2)
    slow = hbao_loop(d, cam, p, normals=normals, noise=NOISE)
    assert np.max(np.abs(fast - slow)) < 1e-10
    # The switch is not a no-op on this scene: the test could tell a fast path that ignored it.
    default = hbao_loop(d, cam, HBAOParams(radius=p.radius, max_radius_px=p.max_radius_px if
                                           p.step_count == "floor" else None), normals=normals, noise=NOISE)
    assert np.max(np.abs(slow - default)) > 1e-3


@pytest.mark.parametrize("name", ["direction_step", "edge_depth", "sdk_counts_cut", "all_sdk"] + list(PRESETS))
def test_fast_equals_slow_loop_noise_none_and_one_tile_per_pixel(name, monkeypatch):
    """No noise (rotation 0: axis-aligned steps, exact .5 ties of round) and tiny tiles (tile edges everywhere)."""
    import hbao_ref.tiles as tiles

    monkeypatch.setattr(tiles, "TILE", 7)
    d, cam = _scene(False)
    p = _params(name, False).replace(noise="none")
    fast = hbao(d, cam, p)
    slow = hbao_loop(d, cam, p)
    assert np.max(np.abs(fast - slow)) < 1e-10


@pytest.mark.parametrize("name", ["all_sdk"] + list(PRESETS))
def test_uncompacted_march_is_the_same_bit_for_bit(name, monkeypatch):
    import hbao_ref.estimator as est

    d, cam = _scene(False)
    p = _params(name, False)
    a = hbao(d, cam, p)
    monkeypatch.setattr(est, "COMPACT", False)
    assert np.array_equal(hbao(d, cam, p), a)


@pytest.mark.parametrize("scene", ["bunny", "dragon", "armadillo"])
@pytest.mark.parametrize("name", ["direction_step", "edge_depth_direction", "bias_tangent"] + list(PRESETS))
def test_fast_equals_slow_loop_on_bundled_scenes(scene, name):
    """A crop of each bundled scene (depth edges, background, real normals), its own camera shifted to the crop."""
    from hbao_ref.io import load_camera, read_depth, read_normals

    root = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / scene
    cf = load_camera(root / "camera.json")
    depth = read_depth(root / "depth.exr", camera=cf.camera)
    normals = read_normals(root / "normals.exr", depth=depth, camera=cf.camera)
    # a 16x16 crop around the largest depth step inside the object (a crease or an overlap: occlusion)
    finite = np.where(np.isfinite(depth), depth, 0.0)
    step = np.abs(np.diff(finite, axis=1))
    step[~(np.isfinite(depth[:, 1:]) & np.isfinite(depth[:, :-1]))] = 0
    r0, c0 = np.array(np.unravel_index(np.argmax(step), step.shape)) - 8
    crop = (slice(r0, r0 + 16), slice(c0, c0 + 16))
    cam = cf.camera
    ccam = Camera(fx=cam.fx, fy=cam.fy, cx=cam.cx - c0, cy=cam.cy - r0, width=16, height=16, ortho=cam.ortho)
    d, n = depth[crop], normals[crop]
    base = dict(radius=0.25, sky_depth=float(np.nanmax(np.where(np.isfinite(d), d, np.nan))) + 0.05)
    p = (HBAOParams.preset(name, **base, max_radius_px=4.0) if name in PRESETS
         else HBAOParams(**base, **SWITCHES[name]))
    for normals_ in (n, None):
        fast = hbao(d, ccam, p, normals=normals_)
        slow = hbao_loop(d, ccam, p, normals=normals_, noise=NOISE)
        assert np.max(np.abs(fast - slow)) < 1e-10
        assert np.min(slow) < 1 - 1e-6  # something is occluded in the crop


@pytest.mark.parametrize("name", CASES)
def test_float32_agrees_with_float64(name):
    d, cam = _scene(False)
    p = _params(name, False)
    a64 = hbao(d, cam, p)
    a32 = hbao(d, cam, p, dtype=np.float32)
    assert a32.dtype == np.float32
    e = np.abs(a32.astype(np.float64) - a64)
    # float32 rounding moves values by ~1e-7; a sample within float32 rounding of a texel edge may
    # snap to the neighbouring texel (docs/tolerances.md), so allow a few such pixels.
    assert np.percentile(e, 99) < 1e-5  # measured: at most 6.3e-7 (sdk_normal)
    assert np.mean(e > 1e-4) <= 0.02


# ---------------------------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bias_mode", ["angle", "tangent"])
@pytest.mark.parametrize("tilt", [0.0, 35.0, 70.0])
def test_orthographic_plane_is_unoccluded_in_the_sdk_normal_mode(tilt, bias_mode):
    """On an orthographic plane positions are linear in the texel, so with no jitter D = m T exactly
    (T = sx dPdu + sy dPdv, sample m at m (sx, sy) texels) and tan S = tan t: A = 1. (A rounded jitter
    offset is not parallel to the rounded step, and off-screen samples are not on the line: 'skip'.)"""
    cam = Camera.orthographic(6.0, 40, 30)
    n = tilted_normal(tilt, 25.0)
    d = plane_depth(cam, n, [0, 0, -15.0])
    assert np.all(d > 0)  # no background: every pixel has both neighbours of each axis or one of them
    p = HBAOParams(radius=1.5, angle_bias_deg=0.0, angle_bias_mode=bias_mode, tangent="direction", snapping="step",
                   offscreen="skip", directions=8, steps=6)
    no_jitter = NOISE * np.array([1.0, 0.0])
    for normals in (None, np.broadcast_to(n, d.shape + (3,))):
        a = hbao(d, cam, p, normals=normals, noise=no_jitter)
        assert np.min(a) > 1 - 1e-12
    assert np.min(hbao(d, cam, p, noise=NOISE)) < 1 - 1e-3 or tilt == 0.0  # with jitter it is not


def test_fronto_parallel_plane_is_unoccluded_in_the_sdk_normal_mode():
    """A perspective plane facing the camera: D.z = 0 for every sample, and tan t = 0."""
    cam = Camera.perspective(60.0, 40, 30)
    d = np.full((30, 40), 5.0)
    p = HBAOParams(radius=1.5, angle_bias_deg=0.0, tangent="direction", snapping="step", offscreen="edge_depth",
                   step_count="sdk")
    assert np.min(hbao(d, cam, p)) == 1.0


def test_perspective_plane_in_the_sdk_normal_mode_matches_the_slow_loop_and_is_not_one():
    """Under perspective the SDK's per-direction tangent is not the snapped samples' slice: false occlusion."""
    cam = Camera.perspective(60.0, 24, 18)
    n = tilted_normal(60.0, 10.0)
    d = plane_depth(cam, n, [0, 0, -5.0])
    p = HBAOParams(radius=1.5, angle_bias_deg=0.0, tangent="direction", snapping="step")
    a = hbao(d, cam, p)
    assert np.max(np.abs(a - hbao_loop(d, cam, p, noise=NOISE))) < 1e-10
    assert np.min(a) < 1 - 1e-4
    # hbao-ref's own per-sample slice tangent has none (docs/algorithm.md, step 5)
    assert np.min(hbao(d, cam, p.replace(tangent="slice", snapping="sample"))) > 1 - 1e-6


@pytest.mark.parametrize("c", [0.0, 0.5, 1.7, 2.8])
def test_contrast_maps_the_accessibility(c):
    d, cam = _scene(False)
    p = HBAOParams(radius=1.3)
    A = hbao(d, cam, p)
    assert np.min(A) > 0  # no pixel was clamped at 0, so 1 - A is the raw mean WAO
    np.testing.assert_allclose(hbao(d, cam, p.replace(contrast=c)), np.clip(1 - c * (1 - A), 0, 1), atol=1e-15)


def test_tangent_bias_mode_at_zero_bias_is_the_angle_mode():
    d, cam = _scene(False)
    p = HBAOParams(radius=1.3, angle_bias_deg=0.0)
    np.testing.assert_allclose(hbao(d, cam, p.replace(angle_bias_mode="tangent")), hbao(d, cam, p), atol=1e-14)


def test_tangent_bias_is_tan_t_plus_tan_bias_on_a_plane():
    """Fronto-parallel plane, slice tangent t = 0: tan h0 = tan b, so sin h0 = sin b; a sample rising to the
    tangent-plane elevation 0 never exceeds it, and a wall of known elevation gives WAO = sin S - sin b."""
    cam = Camera.orthographic(20.0, 41, 41)  # 2.05 px per unit
    d = np.full((41, 41), 10.0)
    d[:, 25:] = 10.0 - 3.0  # a plateau 3 units high, 5 texels to the right of the centre column 20
    normals = np.zeros((41, 41, 3))
    normals[..., 2] = 1.0
    b = 20.0
    p = HBAOParams(radius=100.0, directions=1, steps=1, angle_bias_deg=b, angle_bias_mode="tangent",
                   falloff="none", noise="none", max_radius_px=12.0)  # one sample at 6 px, on the plateau
    _, st = hbao(d, cam, p, normals=normals, return_stages=True)
    x_off = 6 / cam.fx  # the sample is at column 26, 6 texels right: eye-space distance 6 / fx
    sin_S = 3.0 / math.hypot(3.0, x_off)
    assert st["sin_t"][20, 20, 0] == pytest.approx(math.sin(math.radians(b)), abs=1e-12)
    assert st["wao"][20, 20, 0] == pytest.approx(sin_S - math.sin(math.radians(b)), abs=1e-12)


@pytest.mark.parametrize("jitter_scale", [0.0, 1.0])
def test_sdk_step_count_is_the_sdks_compute_steps(jitter_scale):
    """The 'steps' stage against ComputeSteps worked by hand: R_px = 7.5 everywhere (orthographic)."""
    cam = Camera.orthographic(4.0, 12, 10)  # fy = 5 / 2 = 2.5 px per unit
    R = 3.0  # R_px = R fy = 7.5
    d = np.full((10, 12), 5.0)
    tex = noise_texture(size=4, seed=3) * np.array([1.0, jitter_scale])
    for M, expect in [(None, lambda s: 6), (20.0, lambda s: 6),
                      (3.0, lambda s: max(math.floor(3.0 / (7.5 / 7.0) + s), 1))]:
        p = HBAOParams(radius=R, steps=6, step_count="sdk", max_radius_px=M)
        _, st = hbao(d, cam, p, noise=tex, return_stages=True)
        assert np.all(st["radius_px"] == 7.5)  # "sdk" cuts the step count, never the radius
        want = np.vectorize(expect)(st["jitter"])
        assert np.array_equal(st["steps"], want)
    # the floor rule clamps the radius instead
    _, st = hbao(d, cam, HBAOParams(radius=R, steps=6, max_radius_px=3.0), noise=tex, return_stages=True)
    assert np.all(st["radius_px"] == 3.0) and np.all(st["steps"] == 3)


def test_sdk_step_count_radius_of_one_pixel_is_unoccluded():
    cam = Camera.orthographic(4.0, 12, 10)
    d = 5.0 + np.random.default_rng(0).random((10, 12))
    p = HBAOParams(radius=1.0 / cam.fy, step_count="sdk")  # R_px = 1 exactly
    ao, st = hbao(d, cam, p, return_stages=True)
    assert np.all(ao == 1.0) and np.all(st["steps"] == 0)
    _, st = hbao(d, cam, HBAOParams(radius=1.0 / cam.fy), return_stages=True)
    assert np.all(st["steps"] == 1)  # while the floor rule takes one sample


def test_sky_depth_turns_background_into_the_cliff():
    """The converged cliff (docs/algorithm.md, "Closed forms") with the plateau as background read at sky_depth."""
    H, R = 100.0, 300.0
    edge = 450
    ds = np.array([200, 230])
    depth, cam, normals = cliff_scene(801, 500, edge, H)
    plateau = depth < 1000.0
    depth[plateau] = np.inf
    pix = np.stack([np.full(ds.size, 400), edge - ds], axis=1)
    p = HBAOParams(radius=R, angle_bias_deg=0.0, falloff="none", sky_depth=1000.0 - H)
    A = converged_hbao(depth, cam, p, normals=normals, pixels=pix)
    expected = np.array([cliff_A_finite(H, d + 0.5, R) for d in ds])
    assert np.max(np.abs(A - expected)) < 2e-3
    assert np.all(converged_hbao(depth, cam, p.replace(sky_depth=None), normals=normals, pixels=pix) == 1.0)


def test_sky_depth_background_pixels_stay_one():
    d, cam = _scene(False)
    a = hbao(d, cam, HBAOParams(radius=1.3, sky_depth=3.8))
    assert np.all(a[~np.isfinite(d)] == 1.0)


def test_edge_depth_darkens_the_border_of_a_tilted_plane():
    """The SDK's clamp-to-edge fetch unprojects an off-screen uv with the edge depth: a point off the plane."""
    cam = Camera.perspective(60.0, 32, 24)
    n = tilted_normal(30.0, 0.0)  # receding to the right
    d = plane_depth(cam, n, [0, 0, -5.0])
    normals = np.broadcast_to(n, d.shape + (3,))
    p = HBAOParams(radius=2.0, angle_bias_deg=0.0)
    clamp = hbao(d, cam, p, normals=normals)
    edge = hbao(d, cam, p.replace(offscreen="edge_depth"), normals=normals)
    assert np.min(clamp) > 1 - 1e-6
    # the right border, where the plane recedes: off-screen samples read the edge texel's nearer depth
    assert np.min(edge[:, -3:]) < 0.99
    assert np.min(edge[:, :3]) > 1 - 1e-6  # the left border: the plane approaches, the edge-depth points lie behind it
    np.testing.assert_allclose(edge[:, 12:20], clamp[:, 12:20], atol=1e-12)  # the middle never leaves the image


# ---------------------------------------------------------------------------------------------
# Presets
# ---------------------------------------------------------------------------------------------


def test_presets_set_what_docs_porting_md_says():
    n, q, x = (HBAOParams.preset(k) for k in ("sdk_normal", "sdk_quality", "dx11"))
    assert (n.tangent, n.snapping, n.angle_bias_mode, n.offscreen, n.step_count) == (
        "direction", "step", "angle", "edge_depth", "sdk")
    assert (q.tangent, q.snapping, q.angle_bias_mode) == ("slice", "sample", "tangent")
    assert (x.tangent, x.snapping, x.angle_bias_mode, x.directions, x.steps, x.contrast) == (
        "direction", "step", "tangent", 8, 6, 1.0)
    # the SDK host's contrast upload: Contrast / (1 - sin bias) with Contrast 1.4, bias 30 deg
    assert n.contrast == pytest.approx(2.8)
    assert HBAOParams.preset("dx11", radius=0.3, contrast=1.9) == x.replace(radius=0.3, contrast=1.9)


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(ValueError, match="preset.*sdk_normal.*got 'xegtao'"):
        HBAOParams.preset("xegtao")
    with pytest.raises(ValueError, match="tangent"):
        HBAOParams.preset("dx11", tangent="diagonal")


@pytest.mark.parametrize("field,value", [("angle_bias_mode", "radians"), ("tangent", "normal"), ("snapping", "round"),
                                         ("offscreen", "edge"), ("step_count", "ceil"), ("sky_depth", 0.0),
                                         ("sky_depth", math.inf), ("contrast", -0.1), ("contrast", math.nan)])
def test_bad_switch_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        HBAOParams(**{field: value})


def test_switches_round_trip_through_json():
    p = HBAOParams.preset("sdk_normal", sky_depth=100.0, max_radius_px=40.0)
    assert HBAOParams.from_json(p.to_json()) == p


# ---------------------------------------------------------------------------------------------
# converged_hbao
# ---------------------------------------------------------------------------------------------


def test_converged_ignores_the_settings_without_a_converged_meaning():
    d, cam = _scene(False)
    p = HBAOParams(radius=1.3, tangent="direction", offscreen="edge_depth")
    a = converged_hbao(d, cam, p, directions=16)
    b = converged_hbao(d, cam, p.replace(snapping="step", step_count="sdk", steps=2, directions=3, noise="none",
                                         seed=4), directions=16)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("change", [dict(tangent="direction"), dict(angle_bias_mode="tangent"),
                                    dict(offscreen="edge_depth"), dict(sky_depth=3.8), dict(contrast=2.0)])
def test_converged_honours_the_switches_with_a_converged_meaning(change):
    d, cam = _scene(False)
    p = HBAOParams(radius=1.3)
    a = converged_hbao(d, cam, p, directions=16)
    b = converged_hbao(d, cam, p.replace(**change), directions=16)
    assert np.max(np.abs(a - b)) > 1e-3


def test_converged_contrast_is_the_map_of_step_8():
    d, cam = _scene(False)
    p = HBAOParams(radius=1.3)
    A = converged_hbao(d, cam, p, directions=16)
    np.testing.assert_allclose(converged_hbao(d, cam, p.replace(contrast=1.5), directions=16),
                               np.clip(1 - 1.5 * (1 - A), 0, 1), atol=1e-15)


def test_converged_deprecated_keywords_warn_and_mean_the_old_defaults():
    d, cam = _scene(False)
    with pytest.warns(DeprecationWarning, match="converged_hbao.*radius="):
        old = converged_hbao(d, cam, radius=1.3, falloff="none", directions=8)
    new = converged_hbao(d, cam, HBAOParams(radius=1.3, angle_bias_deg=0.0, falloff="none"), directions=8)
    assert np.array_equal(old, new)
    with pytest.raises(ValueError, match="not also as keywords"):
        converged_hbao(d, cam, HBAOParams(radius=1.3), radius=1.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ValueError, match="radius is required"):
            converged_hbao(d, cam, falloff="none")


def test_converged_edge_depth_refuses_an_unbounded_march():
    d, cam = _scene(False)
    with pytest.raises(ValueError, match="max_radius_px"):
        converged_hbao(d, cam, HBAOParams(radius=1e9, offscreen="edge_depth"), directions=4)


# ---------------------------------------------------------------------------------------------
# Stage dumps under the SDK update rule
# ---------------------------------------------------------------------------------------------


def test_stages_under_the_sdk_rule():
    d, cam = _scene(False)
    p = HBAOParams.preset("dx11", radius=1.3)
    ao, st = hbao(d, cam, p, return_stages=True)
    rose = np.isfinite(st["sin_h"])
    assert rose.any() and not rose.all()
    # sin_t is the direction's starting horizon sin h0, sin_h the last sample that raised it (h = S)
    assert np.all(np.isfinite(st["sin_t"][rose]))
    assert np.all(st["sin_h"][rose] > st["sin_t"][rose])
    np.testing.assert_allclose(st["a_max"][rose], (st["sin_h"] - st["sin_t"])[rose], atol=1e-14)
    assert np.all(st["a_max"][~rose] == 0) and np.all(st["wao"][~rose] == 0)
    # with W(r) <= 1 the telescoped sum is at most the total rise
    assert np.all(st["wao"] <= st["a_max"] + 1e-15)
    np.testing.assert_allclose(ao, np.clip(1 - p.contrast * st["wao"].mean(axis=-1), 0, 1), atol=1e-15)
    np.testing.assert_array_equal(ao, hbao(d, cam, p))


# ---------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------


def test_cli_switch_flags_and_preset(tmp_path):
    from pathlib import Path

    import OpenEXR

    from hbao_ref import render
    from hbao_ref.cli import main
    from hbao_ref.io import load_camera, read_depth, read_normals

    d = Path(__file__).resolve().parents[1] / "data" / "bunny"
    out = tmp_path / "ao.exr"
    rc = main(["ao", "--depth", str(d / "depth.exr"), "--normals", str(d / "normals.exr"), "--camera",
               str(d / "camera.json"), "--radius", "0.25", "--preset", "sdk_normal", "--angle-bias-mode", "tangent",
               "--sky-depth", "2.5", "--contrast", "1.5", "--max-radius-px", "12", "--offscreen", "edge_depth",
               "--no-blur", "-o", str(out), "--quiet"])
    assert rc == 0
    with OpenEXR.File(str(out), separate_channels=True) as f:
        got = np.asarray(f.parts[0].channels["Y"].pixels)
    cam = load_camera(d / "camera.json").camera
    depth = read_depth(d / "depth.exr", camera=cam)
    normals = read_normals(d / "normals.exr", depth=depth, camera=cam)
    p = HBAOParams.preset("sdk_normal", radius=0.25, angle_bias_mode="tangent", sky_depth=2.5, contrast=1.5,
                          max_radius_px=12.0)
    want = render(depth, cam, p, normals=normals, blur=None)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.max(np.abs(want - render(depth, cam, HBAOParams(radius=0.25), normals=normals, blur=None))) > 0.05
    # each flag alone reaches its field
    for flags, field, value in [(["--tangent", "direction"], "tangent", "direction"),
                                (["--snapping", "step"], "snapping", "step"),
                                (["--step-count", "sdk"], "step_count", "sdk")]:
        from hbao_ref.cli import _params_from_args, build_parser

        args = build_parser().parse_args(["ao", "--depth", "x.exr", "--fovy", "60", "-o", "y.exr"] + flags)
        assert getattr(_params_from_args(args), field) == value


@pytest.mark.parametrize("flags,words", [(["--contrast", "-1"], ["contrast"]), (["--sky-depth", "0"], ["sky_depth"]),
                                         (["--tangent", "diagonal"], ["--tangent"]),
                                         (["--preset", "xegtao"], ["--preset"]),
                                         (["--preset", "dx11", "--params", "p.json"], ["--preset", "--params"])])
def test_cli_bad_switch_values_exit_2(tmp_path, capsys, flags, words):
    from pathlib import Path

    from hbao_ref.cli import main

    d = Path(__file__).resolve().parents[1] / "data" / "bunny"
    (tmp_path / "p.json").write_text("{}")
    out = tmp_path / "ao.exr"
    try:
        rc = main(["ao", "--depth", str(d / "depth.exr"), "--camera", str(d / "camera.json"), "-o", str(out)]
                  + [str(tmp_path / f) if f.endswith(".json") else f for f in flags])
    except SystemExit as e:  # argparse's own choice errors
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not out.exists()
