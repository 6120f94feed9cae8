"""The blurs of nvpro-samples/gl_ssao and of HBAO+ as BlurParams, against their shaders' formulas.

The truths below are the two shaders' blurs written out here from their source, per pixel, with
``2 ** x`` weights, in plain Python: gl_ssao's ``hbao_blur.frag.glsl`` (radius 3, sigma = radius / 2
inside exp2, the sharpness times the absolute depth difference, the centre weighing 1, X then Y,
clamp-to-edge) and HBAO+'s ``Blur_Common.hlsl`` without its depth slope (radius 2 or 4, sigma =
(radius + 1) / 2). ``gl_ssao_blur()`` / ``hbao_plus_blur()`` run through ``cross_bilateral_blur``
must give them to 1e-12 (float64).
"""

from __future__ import annotations

import numpy as np
import pytest

from hbao_ref import BlurParams, cross_bilateral_blur
from hbao_ref.blur_units import gl_ssao_blur, hbao_plus_blur


def _port_pass(ao, depth, axis, kernel_radius, blur_sigma, sharpness):
    """One pass of the shaders' loop: c_total = centre, w_total = 1, then r = 1..K on each side."""
    h, w = ao.shape
    falloff = 1.0 / (2.0 * blur_sigma * blur_sigma)
    out = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            cd = float(depth[i, j])
            c_total, w_total = float(ao[i, j]), 1.0
            for sign in (1, -1):
                for r in range(1, kernel_radius + 1):
                    ii, jj = (i, j + sign * r) if axis == 1 else (i + sign * r, j)
                    ii, jj = min(max(ii, 0), h - 1), min(max(jj, 0), w - 1)  # GL_CLAMP_TO_EDGE
                    ddiff = (float(depth[ii, jj]) - cd) * sharpness
                    wt = 2.0 ** (-r * r * falloff - ddiff * ddiff)
                    w_total += wt
                    c_total += float(ao[ii, jj]) * wt
            out[i, j] = c_total / w_total
    return out


def _port_blur(ao, depth, kernel_radius, blur_sigma, sharpness):
    x = _port_pass(ao, depth, 1, kernel_radius, blur_sigma, sharpness)
    return _port_pass(x, depth, 0, kernel_radius, blur_sigma, sharpness)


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
