"""The blurs of nvpro-samples/gl_ssao and of HBAO+ as BlurParams, against their shaders' formulas.

The truths below are the two shaders' blurs written out here from their source, per pixel, with
``2 ** x`` weights, in plain Python: gl_ssao's ``hbao_blur.frag.glsl`` (radius 3, sigma = radius / 2
inside exp2, the sharpness times the absolute depth difference, the centre weighing 1, X then Y,
clamp-to-edge) and HBAO+'s ``Blur_Common.hlsl`` without its depth slope (radius 2 or 4, sigma =
(radius + 1) / 2). ``gl_ssao_blur()`` / ``hbao_plus_blur()`` run through ``cross_bilateral_blur``
must give them to 1e-12 (float64). HBAO+'s sharpness profile (``GetSharpness``: the sharpness at the
centre's depth, ``lerp(Sharpness * ForegroundSharpnessScale, Sharpness, saturate((z - ForegroundViewDepth)
/ (BackgroundViewDepth - ForegroundViewDepth)))``) is written out here per pixel too, and
``BlurParams``' ``range_profile_*`` fields are held equal to it, to the slow twin (tests/reference/blur.py)
on every path, and to the independent GLSL port of tests/ports with ENABLE_SHARPNESS_PROFILE. HBAO+'s
depth slope (``ProcessRadius1``: each side's taps read their depth minus ``(z_1 - z_c) R``) is held the same
way through ``range_reference="slope"``; the port with only its bilinear tap switched off must then pass
the ports' rule away from silhouettes (docs/blur.md, "The depth slope").
"""

from __future__ import annotations

import numpy as np
import pytest

from hbao_ref import BlurParams, cross_bilateral_blur
from hbao_ref.blur_units import gl_ssao_blur, hbao_plus_blur


def _get_sharpness(centre_depth, sharpness, profile):
    """HBAO+'s GetSharpness with SetBlurConstants' constants (profile: scale, view depth 0, view depth 1)."""
    if profile is None:
        return sharpness
    s0, d0, d1 = sharpness * profile[0], profile[1], profile[2]
    f = min(max((centre_depth - d0) / (d1 - d0), 0.0), 1.0)
    return s0 + (sharpness - s0) * f  # lerp(s0, s1, f)


def _port_pass(ao, depth, axis, kernel_radius, blur_sigma, sharpness, profile=None, slope=False):
    """One pass of the shaders' loop: c_total = centre, w_total = 1, then r = 1..K on each side; with
    ``slope``, HBAO+'s ProcessRadius1: each side's depth slope is its first tap's depth minus the centre's,
    and tap r reads its depth minus slope * r."""
    h, w = ao.shape
    falloff = 1.0 / (2.0 * blur_sigma * blur_sigma)
    out = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            cd = float(depth[i, j])
            sharp = _get_sharpness(cd, sharpness, profile)
            c_total, w_total = float(ao[i, j]), 1.0
            for sign in (1, -1):
                s1 = 0.0
                for r in range(1, kernel_radius + 1):
                    ii, jj = (i, j + sign * r) if axis == 1 else (i + sign * r, j)
                    ii, jj = min(max(ii, 0), h - 1), min(max(jj, 0), w - 1)  # GL_CLAMP_TO_EDGE
                    if slope and r == 1:
                        s1 = float(depth[ii, jj]) - cd
                    ddiff = (float(depth[ii, jj]) - s1 * r - cd) * sharp
                    wt = 2.0 ** (-r * r * falloff - ddiff * ddiff)
                    w_total += wt
                    c_total += float(ao[ii, jj]) * wt
            out[i, j] = c_total / w_total
    return out


def _port_blur(ao, depth, kernel_radius, blur_sigma, sharpness, profile=None, slope=False):
    x = _port_pass(ao, depth, 1, kernel_radius, blur_sigma, sharpness, profile, slope)
    return _port_pass(x, depth, 0, kernel_radius, blur_sigma, sharpness, profile, slope)


def _scene(shape=(15, 19), seed=0):
    g = np.random.default_rng(seed)
    h, w = shape
    y, x = np.mgrid[:h, :w]
    depth = 3.0 + 0.01 * x + 0.004 * y + 0.02 * g.random(shape)  # depth steps of 0.01-0.03
    depth[:, w // 2:] += 0.05  # an edge the sharpness 40 sees: 2 ** -(0.05 * 40) ** 2 = 0.0625
    ao = g.random(shape)
    return ao, depth


@pytest.mark.parametrize("sharpness, m2v", [(40.0, 1.0), (40.0, 2.0), (8.0, 1.0), (0.0, 1.0)])
def test_gl_ssao_blur_is_its_shaders_formula(sharpness, m2v):
    ao, depth = _scene()
    want = _port_blur(ao, depth, 3, 3 * 0.5, sharpness / m2v)
    got = cross_bilateral_blur(ao, depth, gl_ssao_blur(sharpness=sharpness, meters_to_view_space=m2v))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the mapping matters: the same sigma in a natural Gaussian, or a relative range term, is not it
    plain = BlurParams(radius_px=3, sigma_spatial=1.5, sigma_range=gl_ssao_blur(sharpness=40.0).sigma_range,
                       range_mode="absolute")
    assert np.abs(cross_bilateral_blur(ao, depth, plain) - want).max() > 1e-4


@pytest.mark.parametrize("radius", [2, 4])
@pytest.mark.parametrize("sharpness", [16.0, 100.0])
def test_hbao_plus_blur_is_its_shaders_formula_without_the_depth_slope(radius, sharpness):
    ao, depth = _scene(seed=radius)
    want = _port_blur(ao, depth, radius, (radius + 1) * 0.5, sharpness / 0.5)
    got = cross_bilateral_blur(ao, depth, hbao_plus_blur(sharpness=sharpness, radius=radius, meters_to_view_space=0.5))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_port_blurs_check_their_arguments():
    for bad in (dict(sharpness=-1.0), dict(sharpness=1.0, meters_to_view_space=0.0)):
        with pytest.raises(ValueError, match="sharpness|meters_to_view_space"):
            gl_ssao_blur(**bad)
    with pytest.raises(ValueError, match="radius"):
        hbao_plus_blur(sharpness=16.0, radius=3)
    with pytest.raises(ValueError, match="depth_slope"):
        hbao_plus_blur(sharpness=16.0, depth_slope="linear")
    assert hbao_plus_blur(sharpness=16.0, depth_slope="plane").range_reference == "plane"
    assert hbao_plus_blur(sharpness=16.0, depth_slope="slope").range_reference == "slope"


# --------------------------------------------------------------------------------------------------
# HBAO+'s sharpness profile

# the scene's depths span 3.0-3.1 left of the edge and 3.05-3.15 right of it: these ramps cut through them
PROFILES = [(4.0, 3.02, 3.1), (0.25, 3.0, 3.2), (0.0, 3.04, 3.06), (4.0, 0.0, 1.0)]


@pytest.mark.parametrize("radius", [2, 4])
@pytest.mark.parametrize("profile", PROFILES)
def test_hbao_plus_blur_with_its_sharpness_profile_is_its_shaders_formula(radius, profile):
    ao, depth = _scene(seed=7 + radius)
    want = _port_blur(ao, depth, radius, (radius + 1) * 0.5, 16.0 / 0.5, profile)
    bp = hbao_plus_blur(sharpness=16.0, radius=radius, meters_to_view_space=0.5, sharpness_profile=profile)
    assert (bp.range_profile_scale, bp.range_profile_near, bp.range_profile_far) == profile
    got = cross_bilateral_blur(ao, depth, bp)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the profile matters where it ramps through the scene's depths (not behind 1, HBAO+'s default ramp)
    off = cross_bilateral_blur(ao, depth, hbao_plus_blur(sharpness=16.0, radius=radius, meters_to_view_space=0.5))
    assert (np.abs(off - want).max() > 1e-4) == (profile[2] > 3.0)


def test_the_profile_at_scale_1_changes_no_bit_and_no_file():
    ao, depth = _scene(seed=3)
    depth[2, 3] = np.inf  # a background pixel
    for kw in (dict(), dict(range_mode="absolute", sigma_range=0.02), dict(separable=False, radius_px=3)):
        base = BlurParams(**kw)
        same = base.replace(range_profile_scale=1.0, range_profile_near=3.0, range_profile_far=3.1)
        assert cross_bilateral_blur(ao, depth, same).tobytes() == cross_bilateral_blur(ao, depth, base).tobytes()
    assert "range_profile" not in BlurParams().to_json()
    b = BlurParams(range_profile_scale=4.0, range_profile_near=0.5, range_profile_far=2.0)
    assert BlurParams.from_json(b.to_json()) == b and "range_profile_scale" in b.to_dict()


@pytest.mark.parametrize("bad, field", [(dict(range_profile_scale=-1.0), "range_profile_scale"),
                                        (dict(range_profile_scale=float("inf")), "range_profile_scale"),
                                        (dict(range_profile_near=-0.5), "range_profile_near"),
                                        (dict(range_profile_far=0.0), "range_profile_far"),
                                        (dict(range_profile_near=2.0, range_profile_far=2.0), "range_profile_near"),
                                        (dict(range_profile_scale=2e4), "range_profile_scale"),
                                        (dict(range_profile_scale="4"), "range_profile_scale")])
def test_the_profile_fields_are_checked(bad, field):
    with pytest.raises(ValueError, match=field):
        BlurParams(**bad)
    with pytest.raises(ValueError, match="sharpness_profile"):
        hbao_plus_blur(sharpness=16.0, sharpness_profile=(4.0, 1.0))


def _twin_scene(shape, seed):
    g = np.random.default_rng(seed)
    depth = 1.0 + 0.3 * g.random(shape)
    depth[g.random(shape) < 0.1] = np.inf
    n = g.normal(size=shape + (3,))
    n[..., 2] = np.abs(n[..., 2]) + 0.7
    return g.random(shape), depth, n / np.linalg.norm(n, axis=-1, keepdims=True)


TWIN_PROFILES = [(4.0, 1.05, 1.2), (0.0, 1.1, 1.15)]


@pytest.mark.parametrize("profile", TWIN_PROFILES)
@pytest.mark.parametrize("mode, sr", [("relative", 0.06), ("absolute", 0.02)])
@pytest.mark.parametrize("separable", [True, False], ids=["sep", "exact"])
@pytest.mark.parametrize("geo", [{}, dict(normal_power=5.0, range_reference="plane")], ids=["depth", "plane"])
def test_the_profile_matches_the_twin(profile, mode, sr, separable, geo):
    from hbao_ref import Camera
    from hbao_ref.blur import bilateral_upsample_blur, half_resolution_shape
    from reference.blur import ref_blur, ref_upsample

    pk = dict(range_profile_scale=profile[0], range_profile_near=profile[1], range_profile_far=profile[2])
    tw = dict(normal_power=geo.get("normal_power", 0.0), reference=geo.get("range_reference", "depth"))
    for shape, r, border in (((11, 9), 2, "nearest"), ((9, 8), 3, "skip"), ((5, 4), 7, "nearest")):
        ao, depth, n = _twin_scene(shape, seed=r + separable)
        cam = Camera.perspective(60.0, shape[1], shape[0])
        extra = dict(normals=n, camera=cam) if geo else {}
        p = BlurParams(radius_px=r, sigma_range=sr, range_mode=mode, separable=separable, border=border, **geo, **pk)
        got = cross_bilateral_blur(ao, depth, p, **extra)
        want = ref_blur(ao, depth, r=r, sigma_range=sr, mode=mode, separable=separable, border=border,
                        profile=profile, **extra, **tw)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"blur r={r}")
        plain = ref_blur(ao, depth, r=r, sigma_range=sr, mode=mode, separable=separable, border=border, **extra, **tw)
        assert np.abs(plain - want).max() > 1e-6  # the profile acts on this scene
        ao_h, depth_h, n_h = _twin_scene(half_resolution_shape(shape), seed=20 + r)
        ex_h = dict(normals_full=n, normals_half=n_h, camera=cam) if geo else {}
        for up in ("joint", "nearest_depth"):
            got = bilateral_upsample_blur(ao_h, depth_h, depth, p.replace(upsample=up), **ex_h)
            want = ref_upsample(ao_h, depth_h, depth, r=r, sigma_range=sr, mode=mode, separable=separable,
                                border=border, upsample=up, profile=profile, **ex_h, **tw)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"{up} r={r}")


def test_hbao_plus_port_with_its_sharpness_profile_is_blurparams():
    """The independent GLSL port of HBAO+'s blur (tests/ports/hbao_plus_blur.frag, radius 4), compiled with
    ENABLE_SHARPNESS_PROFILE and with its two other departures switched off (VARIANT_NO_DEPTH_SLOPE,
    VARIANT_POINT_TAPS), run on llvmpipe over the bunny's HBAO+ AO, is ``hbao_plus_blur(sharpness=16,
    radius=4, sharpness_profile=...)`` within the ports' rule (RMSE <= 3e-4, <= 0.1 % of the foreground
    off by > 1e-2); the same blur without the profile is not."""
    import os
    import sys

    from hbao_ref.ports.glsl import gl_available, gl_unavailable_reason

    if not gl_available():
        pytest.skip(f"no OpenGL 4.3 EGL context: {gl_unavailable_reason()}")
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ports"))
    import lineage

    depth, cam, near, far = lineage.bunny_perspective()  # foreground depths 1.21-2.71
    ao, _ = lineage.run_hbao_plus(depth, cam, radius=0.25, far=far, power=1.0)
    variants = ("VARIANT_NO_DEPTH_SLOPE", "VARIANT_POINT_TAPS")
    for profile in ((4.0, 1.4, 2.0), (0.25, 1.2, 2.7)):
        port = lineage.hbao_plus_blur(ao, depth, far=far, variants=variants, profile=profile)
        ref = cross_bilateral_blur(ao, depth, hbao_plus_blur(sharpness=16.0, radius=4, sharpness_profile=profile))
        rmse, frac, _ = lineage.compare(port, ref, depth)
        assert rmse <= 3e-4 and frac <= 1e-3, (profile, rmse, frac)
        off = cross_bilateral_blur(ao, depth, hbao_plus_blur(sharpness=16.0, radius=4))
        rmse, frac, _ = lineage.compare(port, off, depth)
        assert rmse > 3e-4 or frac > 1e-3, (profile, rmse, frac)


# --------------------------------------------------------------------------------------------------
# HBAO+'s depth slope


@pytest.mark.parametrize("radius", [2, 4])
@pytest.mark.parametrize("profile", [None, PROFILES[0]])
def test_hbao_plus_blur_with_its_depth_slope_is_its_shaders_formula(radius, profile):
    ao, depth = _scene(seed=11 + radius)
    want = _port_blur(ao, depth, radius, (radius + 1) * 0.5, 16.0 / 0.5, profile, slope=True)
    bp = hbao_plus_blur(sharpness=16.0, radius=radius, meters_to_view_space=0.5, sharpness_profile=profile,
                        depth_slope="slope")
    np.testing.assert_allclose(cross_bilateral_blur(ao, depth, bp), want, rtol=0, atol=1e-12)
    flat = cross_bilateral_blur(ao, depth, bp.replace(range_reference="depth"))
    assert np.abs(flat - want).max() > 1e-4  # the slope matters


@pytest.mark.parametrize("mode, sr", [("relative", 0.06), ("absolute", 0.02)])
@pytest.mark.parametrize("border", ["nearest", "skip"])
@pytest.mark.parametrize("extra", [{}, dict(normal_power=5.0), dict(range_profile_scale=4.0, range_profile_near=1.05,
                                                                     range_profile_far=1.2)],
                         ids=["slope", "slope+normals", "slope+profile"])
def test_the_depth_slope_matches_the_twin(mode, sr, border, extra):
    from hbao_ref.blur import bilateral_upsample_blur, half_resolution_shape
    from reference.blur import ref_blur, ref_upsample

    prof = None if not extra.get("range_profile_scale") else (4.0, 1.05, 1.2)
    tw = dict(normal_power=extra.get("normal_power", 0.0), profile=prof)
    for shape, r in (((11, 9), 2), ((9, 8), 4), ((5, 4), 7)):  # 7: the kernel is wider than the image
        ao, depth, n = _twin_scene(shape, seed=30 + r)
        kw = dict(normals=n) if "normal_power" in extra else {}
        p = BlurParams(radius_px=r, sigma_range=sr, range_mode=mode, border=border, range_reference="slope", **extra)
        want = ref_blur(ao, depth, r=r, sigma_range=sr, mode=mode, border=border, reference="slope", **kw, **tw)
        np.testing.assert_allclose(cross_bilateral_blur(ao, depth, p, **kw), want, rtol=0, atol=1e-12,
                                   err_msg=f"r={r}")
        flat = ref_blur(ao, depth, r=r, sigma_range=sr, mode=mode, border=border, **kw, **tw)
        assert np.abs(flat - want).max() > 1e-6
        ao_h, depth_h, n_h = _twin_scene(half_resolution_shape(shape), seed=40 + r)
        kh = dict(normals_full=n, normals_half=n_h) if kw else {}
        got = bilateral_upsample_blur(ao_h, depth_h, depth, p.replace(upsample="nearest_depth"), **kh)
        want = ref_upsample(ao_h, depth_h, depth, r=r, sigma_range=sr, mode=mode, border=border, reference="slope",
                            upsample="nearest_depth", **kh, **tw)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"nearest_depth r={r}")


def test_the_depth_slope_needs_separable_full_resolution_passes():
    from hbao_ref.blur import bilateral_upsample_blur

    ao, depth = _scene(seed=1)
    with pytest.raises(ValueError, match="range_reference='slope'.*separable"):
        cross_bilateral_blur(ao, depth, BlurParams(range_reference="slope", separable=False))
    with pytest.raises(ValueError, match="range_reference='slope'.*nearest_depth"):
        bilateral_upsample_blur(ao[::2, ::2], depth[::2, ::2], depth, BlurParams(range_reference="slope"))


def test_hbao_plus_port_with_its_depth_slope_is_blurparams():
    """The GLSL port of HBAO+'s blur with its depth slope on (as in HBAO+) and only its bilinear tap
    switched off (VARIANT_POINT_TAPS), with and without the sharpness profile, is ``hbao_plus_blur(...,
    depth_slope="slope")`` within the ports' rule away from the silhouettes (the foreground pixels 4 px or
    more from any background: measured 9.6e-8 RMSE); the same without the slope is not. At a silhouette
    HBAO+'s first tap on the background side always passes its range test (its residual is 0 by the
    slope's construction) and brings the background's AO in; hbao-ref's background has no AO and drops
    that side (docs/blur.md, "The depth slope"; measured over the whole foreground: 5.5e-4 RMSE)."""
    import os
    import sys

    from scipy.ndimage import binary_erosion

    from hbao_ref.ports.glsl import gl_available, gl_unavailable_reason

    if not gl_available():
        pytest.skip(f"no OpenGL 4.3 EGL context: {gl_unavailable_reason()}")
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ports"))
    import lineage

    depth, cam, near, far = lineage.bunny_perspective()
    ao, _ = lineage.run_hbao_plus(depth, cam, radius=0.25, far=far, power=1.0)
    inner = binary_erosion(np.isfinite(depth) & (depth > 0), np.ones((9, 9), bool))
    inner_depth = np.where(inner, depth, np.inf)
    for profile in (None, (4.0, 1.4, 2.0)):
        port = lineage.hbao_plus_blur(ao, depth, far=far, variants=("VARIANT_POINT_TAPS",), profile=profile)
        bp = hbao_plus_blur(sharpness=16.0, radius=4, sharpness_profile=profile, depth_slope="slope")
        rmse, frac, _ = lineage.compare(port, cross_bilateral_blur(ao, depth, bp), inner_depth)
        assert rmse <= 3e-4 and frac <= 1e-3, (profile, rmse, frac)
        flat = cross_bilateral_blur(ao, depth, bp.replace(range_reference="depth"))
        rmse, frac, _ = lineage.compare(port, flat, inner_depth)
        assert rmse > 3e-4 or frac > 1e-3, (profile, rmse, frac)
