"""Independent ports of the HBAO+ lineage (tests/ports/) run on llvmpipe against the oracle.

The ports are written from the public sources of nvpro-samples/gl_ssao (classic and cache-aware
HBAO) and NVIDIAGameWorks/HBAOPlus 4.0 (``CoarseAO_PS.hlsl``), as a third-party porter would, in
their own frames, with their own noise layouts; ``tests/ports/lineage.py`` plays their hosts and
converts each shader's noise with ``hbao_ref.noise.noise_from_cos_sin``.

Pass rule (for every port and scene): over the foreground, RMSE <= 3e-4 and at most 0.1 % of the
pixels off by more than 1e-2. Negative controls: the same ports compiled with a deliberate bug
(no NDotVBias, the march radius doubled or halved, HBAO+'s first sample not doubled) must fail it.

Two references:

* ``HBAOParams.preset("gl_ssao" | "gl_ssao_cacheaware" | "hbao_plus", radius=..., sky_depth=...)``
  through ``hbao_ref.hbao`` in float64;
* ``tests/ports/ndotv_spec.py``, a plain NumPy transcription of the estimator's specification that
  shares nothing with hbao-ref's estimator (it also checks the runner's host code).

Measured on llvmpipe (LLVM 15) against the specification, with the hosts' noise formats: gl_ssao
classic 2.74e-4 RMSE (1.09e-4 when its RGBA16_SNORM noise texture is uploaded as float: the
rounded (cos, sin) of that texture are not unit length, which moves a few samples into the next
texel), cache-aware 5.7e-5, HBAO+ 2.2e-5; every broken copy >= 3.1e-2.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

from hbao_ref.ports.glsl import gl_available, gl_unavailable_reason

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ports"))
import lineage  # noqa: E402
import ndotv_spec  # noqa: E402

if not gl_available():
    if os.environ.get("HBAO_REQUIRE_GL"):
        raise RuntimeError(f"HBAO_REQUIRE_GL is set but the ports cannot run: {gl_unavailable_reason()}")
    pytest.skip(f"no OpenGL 4.3 EGL context: {gl_unavailable_reason()}", allow_module_level=True)

RMSE_MAX = 3e-4
FRACTION_MAX = 1e-3
OFF_BY = 1e-2
RADIUS = 0.25


@pytest.fixture(scope="module")
def scenes():
    return {"perspective": lineage.bunny_perspective(), "orthographic": lineage.bunny_orthographic()}


def _run(port, scene, bugs=()):
    depth, cam, near, far = scene
    if port == "hbao_plus":
        return lineage.run_hbao_plus(depth, cam, radius=RADIUS, far=far, bugs=bugs)
    return lineage.run_gl_ssao(depth, cam, radius=RADIUS, near=near, far=far,
                               deinterleaved=port == "gl_ssao_cacheaware", bugs=bugs)


def _passes(ao, ref, depth):
    rmse, frac, _ = lineage.compare(ao, ref, depth)
    return rmse <= RMSE_MAX and frac <= FRACTION_MAX, (rmse, frac)


def _preset_reference(port, scene, noise):
    from hbao_ref import HBAOParams, hbao

    depth, cam, _, far = scene
    params = HBAOParams.preset(port, radius=RADIUS, sky_depth=far)
    return hbao(depth, cam, params, noise=noise, dtype=np.float64)


CASES = [("gl_ssao", "perspective"), ("gl_ssao", "orthographic"), ("gl_ssao_cacheaware", "perspective"),
         ("gl_ssao_cacheaware", "orthographic"), ("hbao_plus", "perspective")]
BROKEN = [("gl_ssao", "BROKEN_NO_NDOTV_BIAS"), ("gl_ssao", "BROKEN_FULL_RADIUS"),
          ("gl_ssao_cacheaware", "BROKEN_NO_NDOTV_BIAS"), ("gl_ssao_cacheaware", "BROKEN_FULL_RADIUS"),
          ("hbao_plus", "BROKEN_NO_NDOTV_BIAS"), ("hbao_plus", "BROKEN_HALF_RADIUS"),
          ("hbao_plus", "BROKEN_NO_SMALL_SCALE_DOUBLE")]


@pytest.mark.parametrize("port,view", CASES)
def test_port_matches_the_specification(scenes, port, view):
    scene = scenes[view]
    ao, noise = _run(port, scene)
    ref = ndotv_spec.ndotv_ao(scene[0], scene[1], radius=RADIUS, sky_depth=scene[3], noise=noise, preset=port)
    ok, got = _passes(ao, ref, scene[0])
    assert ok, f"{port} {view}: RMSE {got[0]:.3g}, {100 * got[1]:.3g} % off by > {OFF_BY}"
    # the scene is not trivial: occlusion where the rule could fail
    assert np.nanmean(ref) < 0.99 and np.mean(np.isfinite(scene[0])) > 0.2


@pytest.mark.parametrize("port,view", CASES)
def test_port_matches_the_preset(scenes, port, view):
    scene = scenes[view]
    ao, noise = _run(port, scene)
    ref = _preset_reference(port, scene, noise)
    ok, got = _passes(ao, ref, scene[0])
    assert ok, f"{port} {view} against HBAOParams.preset: RMSE {got[0]:.3g}, {100 * got[1]:.3g} % off by > {OFF_BY}"


@pytest.mark.parametrize("port,bug", BROKEN)
def test_broken_copy_fails(scenes, port, bug):
    scene = scenes["perspective"]
    ao, noise = _run(port, scene, bugs=(bug,))
    ref = ndotv_spec.ndotv_ao(scene[0], scene[1], radius=RADIUS, sky_depth=scene[3], noise=noise, preset=port)
    ok, got = _passes(ao, ref, scene[0])
    assert not ok, f"{port} with {bug} passed: RMSE {got[0]:.3g}"
    ref = _preset_reference(port, scene, noise)
    assert not _passes(ao, ref, scene[0])[0], f"{port} with {bug} passed against the preset"


def test_noise_layouts_are_the_hosts():
    """gl_ssao's 16 jitters are a default-seeded std::mt19937's (its first output is 3499211612),
    rotations in [0, 2 pi / 8); the SNORM16 upload rounds them as ssao.cpp does."""
    assert int(lineage._mt19937(5489, 1)[0]) == 3499211612
    for jit in (lineage.gl_ssao_jitters(), lineage.hbao_plus_jitters()):
        ang = np.arctan2(jit[:, 1], jit[:, 0])
        assert np.all(ang >= 0) and np.all(ang < 2 * np.pi / 8 + 1e-6)
        assert np.all((jit[:, 2] >= 0) & (jit[:, 2] < 1))
    s, dec = lineage.snorm16(np.array([[1.0, -1.0, 0.5, 0.0]]))
    assert s.tolist() == [[32767, -32768, 16384, 0]] and dec[0, 2] == 16384 / 32767


def _gl_ssao_blur_params(sharpness=40.0, blur_sigma=1.5):
    from hbao_ref import BlurParams
    from hbao_ref.blur import sigma_range_from_sharpness, sigma_spatial_from_blur_falloff

    return BlurParams(radius_px=3, sigma_spatial=sigma_spatial_from_blur_falloff(1.0 / (2.0 * blur_sigma ** 2)),
                      sigma_range=sigma_range_from_sharpness(sharpness), range_mode="absolute", border="nearest",
                      separable=True)


@pytest.mark.parametrize("wrong", [None, dict(sharpness=20.0), dict(blur_sigma=1.5 * math.sqrt(math.log(2)))],
                         ids=["right", "sharpness_20", "natural_gaussian"])
def test_gl_ssao_blur_is_blurparams(scenes, wrong):
    """gl_ssao's blur (hbao_blur.frag.glsl: radius 3, exp2 Gaussians of sigma 1.5, absolute depth difference
    times a sharpness of 40, X then Y) run on llvmpipe over its own AO is hbao_ref.blur_units.gl_ssao_blur(),
    i.e. BlurParams(radius_px=3,
    sigma_spatial=sigma_spatial_from_blur_falloff(1 / (2 1.5^2)), sigma_range=sigma_range_from_sharpness(40),
    range_mode="absolute", border="nearest") (measured RMSE 3.5e-8); a mapping with another sharpness or the
    natural Gaussian of sigma 1.5 fails the same rule."""
    from hbao_ref.blur import cross_bilateral_blur

    depth, cam, near, far = scenes["perspective"]
    ao, _ = lineage.run_gl_ssao(depth, cam, radius=RADIUS, near=near, far=far)
    from hbao_ref.blur_units import gl_ssao_blur

    port = lineage.gl_ssao_blur(ao, depth, far=far)
    bp = gl_ssao_blur() if wrong is None else _gl_ssao_blur_params(**wrong)
    ref = cross_bilateral_blur(ao, depth, bp)
    ok, got = _passes(port, ref, depth)
    assert ok == (wrong is None), (wrong, got)
    assert lineage.compare(port, ao, depth)[0] > 10 * RMSE_MAX  # the blur moves the image


def test_hbao_plus_blur_without_its_slope_and_linear_tap_is_blurparams(scenes):
    """HBAO+'s blur (Blur_Common.hlsl, radius 4) with its depth-slope term and its bilinear tap switched off
    (VARIANT_NO_DEPTH_SLOPE, VARIANT_POINT_TAPS) is BlurParams(radius_px=4, sigma_spatial_from_blur_falloff(
    1 / (2 2.5^2)), sigma_range_from_sharpness(16), absolute, nearest) (measured 7.3e-8 RMSE); each of the two
    moves the image beyond the rule (measured 2.8e-3 and 2.2e-3): what BlurParams does not model
    (docs/porting.md, section 8)."""
    from hbao_ref import BlurParams
    from hbao_ref.blur import cross_bilateral_blur, sigma_range_from_sharpness, sigma_spatial_from_blur_falloff

    depth, cam, near, far = scenes["perspective"]
    ao, _ = lineage.run_hbao_plus(depth, cam, radius=RADIUS, far=far, power=1.0)
    bp = BlurParams(radius_px=4, sigma_spatial=sigma_spatial_from_blur_falloff(1.0 / (2.0 * 2.5 ** 2)),
                    sigma_range=sigma_range_from_sharpness(16.0), range_mode="absolute", border="nearest")
    plain = lineage.hbao_plus_blur(ao, depth, far=far, variants=("VARIANT_NO_DEPTH_SLOPE", "VARIANT_POINT_TAPS"))
    ok, got = _passes(plain, cross_bilateral_blur(ao, depth, bp), depth)
    assert ok, got
    from hbao_ref.blur_units import hbao_plus_blur

    ok, got = _passes(plain, cross_bilateral_blur(ao, depth, hbao_plus_blur(sharpness=16.0, radius=4)), depth)
    assert ok, got
    for one in ("VARIANT_NO_DEPTH_SLOPE", "VARIANT_POINT_TAPS"):
        assert not _passes(lineage.hbao_plus_blur(ao, depth, far=far, variants=(one,)), plain, depth)[0], one
