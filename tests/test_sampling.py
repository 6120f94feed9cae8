"""The sample-placement options of HBAOParams (issue 19; docs/algorithm.md, "Sample placement").

Truths: the slow per-pixel loop tests/reference/estimator.py (written from the
algorithm text; its footprint search is brute force), closed forms on an
orthographic cliff (where each sample lands is worked out by hand), planes
(a real surface point on a plane occludes nothing), and a brute-force window
minimum for :func:`hbao_ref.depth_mip.nearest_texels`.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hbao_ref import Camera, HBAOParams, converged_hbao, hbao, noise_texture
from hbao_ref.converged import CONVERGED_IGNORES
from hbao_ref.depth_mip import nearest_texels
from hbao_ref.params import PRESETS
from reference.estimator import hbao_loop
from scenes import plane_depth, random_normals, tilted_normal
from test_conventions import _scene

NOISE = noise_texture(size=4, seed=0)

#: Every option alone and together, with the switches they may meet. steps=3 and radius 4 make
#: footprints of half-width 1.25 px (MIP level 1) on the test scene; mip_footprint=4 reaches level 2.
OPTIONS = {
    "power2": dict(spacing_power=2.0),
    "power0.6": dict(spacing_power=0.6),
    "jitter_direction": dict(jitter="direction"),
    "jitter_step": dict(jitter="step"),
    "mip": dict(depth_mip="nearest"),
    "mip_wide": dict(depth_mip="nearest", mip_footprint=4.0),
    "mip_power_step": dict(depth_mip="nearest", spacing_power=1.5, jitter="step"),
    "mip_skip": dict(depth_mip="nearest", offscreen="skip", falloff="none"),
    "mip_sdk_direction": dict(depth_mip="nearest", tangent="direction", offscreen="edge_depth", sky_depth=3.8,
                              angle_bias_mode="tangent"),
    "power_sdk_counts": dict(spacing_power=2.0, step_count="sdk", max_radius_px=5.0, jitter="direction"),
}


def _p(name, ortho):
    return HBAOParams(radius=3.0 if ortho else 4.0, steps=3, **OPTIONS[name])


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("given", [False, True], ids=["recon", "given"])
@pytest.mark.parametrize("name", list(OPTIONS))
def test_fast_equals_slow_loop(name, given, ortho):
    d, cam = _scene(ortho)
    p = _p(name, ortho)
    normals = random_normals(np.random.default_rng(5), d.shape) if given else None
    fast = hbao(d, cam, p, normals=normals, workers=2)
    slow = hbao_loop(d, cam, p, normals=normals, noise=NOISE)
    assert np.max(np.abs(fast - slow)) < 1e-10
    # The option is not a no-op on this scene: the same settings without it differ.
    off = p.replace(spacing_power=1.0, jitter="pixel", depth_mip="none")
    assert np.max(np.abs(slow - hbao_loop(d, cam, off, normals=normals, noise=NOISE))) > 1e-3


@pytest.mark.parametrize("name", ["mip_power_step", "mip_sdk_direction"])
def test_fast_equals_slow_loop_tiny_tiles_and_uncompacted(name, monkeypatch):
    import hbao_ref.estimator as est
    import hbao_ref.tiles as tiles

    d, cam = _scene(False)
    p = _p(name, False)
    a = hbao(d, cam, p)
    monkeypatch.setattr(tiles, "TILE", 7)
    assert np.max(np.abs(hbao(d, cam, p) - hbao_loop(d, cam, p, noise=NOISE))) < 1e-10
    monkeypatch.setattr(est, "COMPACT", False)
    assert np.array_equal(hbao(d, cam, p), a)


@pytest.mark.parametrize("name", list(OPTIONS))
def test_float32_agrees_with_float64(name):
    d, cam = _scene(False)
    p = _p(name, False)
    e = np.abs(hbao(d, cam, p, dtype=np.float32).astype(np.float64) - hbao(d, cam, p))
    assert np.percentile(e, 99) < 1e-5
    assert np.mean(e > 1e-4) <= 0.02  # a sample within rounding of a texel edge may snap elsewhere


def test_the_placement_path_reproduces_the_seed_bit_for_bit():
    """jitter="direction" with one direction shifts by frac(0 phi) = 0, and a footprint below one
    texel is level 0 (the texel itself): both run the placement code and must give the seed's bits."""
    d, cam = _scene(False)
    p = HBAOParams(radius=4.0, steps=3, directions=1)
    assert np.array_equal(hbao(d, cam, p.replace(jitter="direction")), hbao(d, cam, p))
    q = HBAOParams(radius=4.0, steps=3)
    tiny = q.replace(depth_mip="nearest", mip_footprint=1e-3)
    assert np.array_equal(hbao(d, cam, tiny), hbao(d, cam, q))
    assert not np.array_equal(hbao(d, cam, tiny.replace(mip_footprint=1.0)), hbao(d, cam, q))


# ---------------------------------------------------------------------------------------------
# Closed forms: an orthographic cliff, one direction (+x), no noise, no falloff, no bias
# ---------------------------------------------------------------------------------------------


def _cliff(edge, H=10.0):
    """9 x 64 orthographic height field, 1 px = 1 unit: ground at depth 100, a plateau H nearer from column
    ``edge``; normals up (0, 0, 1), so the tangent is flat and a(S) = sin(phi) = H / |D| on the plateau."""
    cam = Camera.orthographic(9, 64, 9)
    depth = np.full((9, 64), 100.0)
    depth[:, edge:] -= H
    normals = np.zeros((9, 64, 3))
    normals[..., 2] = 1.0
    return depth, cam, normals


CLIFF = dict(radius=40.0, steps=4, directions=1, noise="none", falloff="none", angle_bias_deg=0.0, offscreen="skip")


@pytest.mark.parametrize("power,texel", [(1.0, 16), (2.0, 14), (0.5, 18)])
def test_power_spacing_lands_where_the_formula_says(power, texel):
    """P at column 5, the plateau from column 18 (13 px on). R_px = 40, n = 4: sample j at
    5 * 8 * ((j + 1) / 5)^p px: p = 1: 8, 16, 24, 32; p = 2: 1.6, 6.4, 14.4, 25.6; p = 0.5: 17.9, 25.3,
    31.0, 35.8 px. The first on the plateau (offset >= 13) sets A = 1 - H / sqrt(t^2 + H^2)."""
    depth, cam, normals = _cliff(5 + 13)
    p = HBAOParams(**CLIFF, spacing_power=power)
    A = hbao(depth, cam, p, normals=normals, pixels=np.array([[4, 5]]))[0]
    assert A == pytest.approx(1 - 10.0 / math.hypot(texel, 10.0), abs=1e-12)


def test_the_nearest_surface_mip_finds_the_cliff_between_two_samples():
    """Uniform spacing 8 px: the samples at 8 and 16 px miss the plateau's edge at 13 px, the one at 16 px
    sees it 16 px away. With depth_mip="nearest" the footprint of half-width 2^2 - 1 = 3 (half the spacing
    is 4: L = floor(log2 5) = 2) around 16 px spans 13..19 px and rows 1..7: the least (depth, index) is the
    plateau texel at row 1, column 5 + 13, so D = (13, 3, H) units."""
    depth, cam, normals = _cliff(5 + 13)
    p = HBAOParams(**CLIFF)
    pix = np.array([[4, 5]])
    assert hbao(depth, cam, p, normals=normals, pixels=pix)[0] == pytest.approx(1 - 10 / math.hypot(16, 10), abs=1e-12)
    A = hbao(depth, cam, p.replace(depth_mip="nearest"), normals=normals, pixels=pix)[0]
    assert A == pytest.approx(1 - 10 / math.sqrt(13**2 + 3**2 + 10**2), abs=1e-12)
    # half the footprint (4 * 0.5 = 2: L = floor(log2 3) = 1, half-width 1): 20..22 px, rows 3..5: (15, 1, H)
    A = hbao(depth, cam, p.replace(depth_mip="nearest", mip_footprint=0.5), normals=normals, pixels=pix)[0]
    assert A == pytest.approx(1 - 10 / math.sqrt(15**2 + 1 + 10**2), abs=1e-12)


@pytest.mark.parametrize("ortho", [False, True])
@pytest.mark.parametrize("tilt", [20.0, 40.0])
def test_planes_stay_unoccluded(tilt, ortho):
    """Every option keeps real surface points: on a plane the per-sample slice tangent contains D, so
    a(S) = 0 (bias 0) and A = 1 up to rounding. (A nearer depth read at the sample's own texel, the plain
    min-MIP value, would put the point in front of the plane and occlude it.)"""
    cam = Camera.orthographic(8.0, 40, 30) if ortho else Camera.perspective(60.0, 40, 30)
    n = tilted_normal(tilt, 20.0)
    d = plane_depth(cam, n, [0, 0, -10.0])
    assert np.all(d > 0)
    for kw in OPTIONS.values():
        if "sky_depth" in kw or "tangent" in kw:
            continue
        p = HBAOParams(radius=2.5, angle_bias_deg=0.0, steps=4, **kw)
        a = hbao(d, cam, p)
        assert np.min(a) > 1 - 1e-9, kw


# ---------------------------------------------------------------------------------------------
# The pyramid, the converged limit, the parameters, the preset
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(1, 9), (7, 5), (12, 17)])
def test_nearest_texels_is_the_window_minimum(shape):
    rng = np.random.default_rng(sum(shape))
    d = rng.integers(0, 4, shape).astype(float)  # many ties: the least flat index must win
    got = nearest_texels(d, levels=3)
    H, W = shape
    for L in range(4):
        h = 2**L - 1
        for r in range(H):
            for c in range(W):
                win = [(d[i, j], i * W + j) for i in range(max(0, r - h), min(H, r + h + 1))
                       for j in range(max(0, c - h), min(W, c + h + 1))]
                assert got[L, r * W + c] == min(win)[1]


def test_nearest_texels_rejects_bad_input():
    with pytest.raises(ValueError, match="levels"):
        nearest_texels(np.zeros((2, 2)), levels=7)
    with pytest.raises(ValueError, match="depth"):
        nearest_texels(np.zeros(4), levels=1)


def test_converged_ignores_the_placement():
    assert {"spacing_power", "jitter", "depth_mip", "mip_footprint"} <= set(CONVERGED_IGNORES)
    d, cam = _scene(False)
    p = HBAOParams(radius=4.0)
    c = converged_hbao(d, cam, p, directions=16)
    for kw in OPTIONS.values():
        assert np.array_equal(converged_hbao(d, cam, p.replace(**kw), directions=16),
                              converged_hbao(d, cam, p.replace(**{k: v for k, v in kw.items()
                                                                  if k not in CONVERGED_IGNORES}), directions=16))
    assert np.array_equal(converged_hbao(d, cam, p.replace(depth_mip="nearest", spacing_power=2.0), directions=16), c)


def test_parameters_validate_and_round_trip():
    p = HBAOParams(spacing_power=1.5, jitter="step", depth_mip="nearest", mip_footprint=0.5)
    assert HBAOParams.from_json(p.to_json()) == p
    assert json.loads(HBAOParams().to_json())["spacing_power"] == 1.0
    for kw, field in [(dict(spacing_power=0.2), "spacing_power"), (dict(spacing_power=4.5), "spacing_power"),
                      (dict(spacing_power="2"), "spacing_power"), (dict(jitter="row"), "jitter"),
                      (dict(depth_mip="min"), "depth_mip"), (dict(mip_footprint=0.0), "mip_footprint"),
                      (dict(mip_footprint=5.0), "mip_footprint"),
                      (dict(spacing_power=2.0, snapping="step"), "spacing_power"),
                      (dict(jitter="direction", snapping="step"), "jitter"),
                      (dict(depth_mip="nearest", snapping="step"), "depth_mip")]:
        with pytest.raises(ValueError, match=field):
            HBAOParams(**kw)
    with pytest.raises(TypeError):
        HBAOParams(1.0, 6)  # keyword-only


def test_low_bias_preset():
    assert "low_bias" in PRESETS and PRESETS["low_bias"]["source"]
    p = HBAOParams.preset("low_bias", radius=0.25)
    assert p.radius == 0.25
    assert all(getattr(p, k) == v for k, v in PRESETS["low_bias"]["params"].items())
    assert HBAOParams.preset("low_bias", steps=8).steps == 8
