"""Reliability of the estimator on repeated depths and extreme biases (docs/stability.md, "Exact ties").

* Exact ties in ``min_diff``. When both neighbours of a pixel along an axis have the same depth (a
  terrace, or two background texels read at ``sky_depth``), the two one-sided differences have
  exactly the same length in an orthographic view, and on the principal point's column or row in a
  perspective one. The documented rule (docs/conventions.md) gives the tie to the second difference,
  ``V2 = P - P[-1]``. These tests hold the reconstructed normal to that rule in closed form, and the
  fast path to the slow twin on random scenes built from a few depth levels.
* The tangent-mode horizon (``angle_bias_mode="tangent"``) near a 90 degree bias on a scene with
  sky: no NumPy warning on standard error (a real ``hbao-ref ao`` process).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hbao_ref import Camera, HBAOParams, hbao, reconstruct_normals

from hbao_ref.reference.estimator import hbao_loop, reconstructed_normal  # the slow twin


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


# ----------------------------------------------------------------------------- ties, in closed form

def _alternating(levels, n, other, axis):
    """A terrace: depth levels[k % 2] along ``axis`` (0: rows, 1: columns), ``other`` long the other way."""
    line = np.array([levels[k % 2] for k in range(n)], dtype=np.float64)
    return np.tile(line, (other, 1)) if axis == 1 else np.tile(line[:, None], (1, other))


@pytest.mark.parametrize("fx", [2.0, 3.0, 7.0 / 3.0, 10.0])
@pytest.mark.parametrize("levels", [(2.0, 3.0), (3.0, 2.0), (1.0, 1.1), (5.0, 0.3)])
def test_orthographic_ridge_normal_follows_the_tie_rule(fx, levels):
    """Columns alternate between two depths: every interior pixel's left and right neighbours tie.

    By the rule, dP/dx is ``V2 = P - P_left = (1/fx, 0, g - d)`` (``Z = -depth``), and dP/dy is
    ``P - P_down = (0, 1/fy, 0)``, so the normal is ``unit((d - g) fx, 0, 1)``: it leans the same way
    on every column of one level, whatever the column's coordinate rounds to.
    """
    W, H = 9, 5
    depth = _alternating(levels, W, H, axis=1)
    cam = Camera.orthographic(H / fx, W, H)  # view height H / fx: fy = fx
    assert cam.fy == pytest.approx(fx) and cam.fx == pytest.approx(fx)
    n = reconstruct_normals(depth, cam)
    for i in range(1, H - 1):
        for j in range(1, W - 1):
            d, g = depth[i, j], depth[i, j - 1]
            want = unit(((d - g) * cam.fx, 0.0, 1.0))
            np.testing.assert_allclose(n[i, j], want, rtol=0, atol=1e-12, err_msg=f"pixel {(i, j)}")
            np.testing.assert_allclose(reconstructed_normal(depth, cam, i, j), want, rtol=0, atol=1e-12,
                                       err_msg=f"twin, pixel {(i, j)}")


@pytest.mark.parametrize("fy", [2.0, 3.0, 7.0 / 3.0, 10.0])
@pytest.mark.parametrize("levels", [(2.0, 3.0), (3.0, 2.0), (1.0, 1.1)])
def test_orthographic_row_terrace_normal_follows_the_tie_rule(fy, levels):
    """Rows alternate: the up and down neighbours tie; dP/dy is ``V2 = P - P_down = (0, 1/fy, g - d)``.

    dP/dx is ``(1/fx, 0, 0)``, so the normal is ``unit(0, (d - g) fy, 1)``.
    """
    W, H = 5, 9
    depth = _alternating(levels, H, W, axis=0)
    cam = Camera.orthographic(H / fy, W, H)
    n = reconstruct_normals(depth, cam)
    for i in range(1, H - 1):
        for j in range(1, W - 1):
            d, g = depth[i, j], depth[i + 1, j]
            want = unit((0.0, (d - g) * cam.fy, 1.0))
            np.testing.assert_allclose(n[i, j], want, rtol=0, atol=1e-12, err_msg=f"pixel {(i, j)}")
            np.testing.assert_allclose(reconstructed_normal(depth, cam, i, j), want, rtol=0, atol=1e-12,
                                       err_msg=f"twin, pixel {(i, j)}")


@pytest.mark.parametrize("fovy", [40.0, 60.0, 90.0])
def test_perspective_centre_column_tie_follows_the_rule(fovy):
    """Odd width, principal point at the centre: the centre column's neighbours at depth g tie exactly.

    ``P = (0, Y, -d)``, ``P_left = (-g/fx, Y g/d, -g)``; by the rule dP/dx is ``P - P_left``.
    The rows are flat (one depth per column), so dP/dy is ``(0, d/fy, 0)``.
    """
    W, H = 7, 5
    depth = np.tile(np.array([2.0, 3.0, 2.0, 3.0, 2.0, 3.0, 2.0])[:W], (H, 1))
    cam = Camera.perspective(fovy, W, H)
    j = W // 2
    assert cam.cx == j + 0.5  # the centre column's x - cx is exactly 0
    n = reconstruct_normals(depth, cam)
    for i in range(1, H - 1):
        d, g = depth[i, j], depth[i, j - 1]
        y = -(i + 0.5 - cam.cy) / cam.fy
        P, Pl = np.array([0.0, y * d, -d]), np.array([-g / cam.fx, y * g, -g])
        tu = P - Pl
        tv = np.array([0.0, d / cam.fy, 0.0])
        want = unit(np.cross(tu, tv))
        if want @ unit(-P) < 0:
            want = -want
        np.testing.assert_allclose(n[i, j], want, rtol=0, atol=1e-12, err_msg=f"row {i}")
        np.testing.assert_allclose(reconstructed_normal(depth, cam, i, j), want, rtol=0, atol=1e-12,
                                   err_msg=f"twin, row {i}")


# ----------------------------------------------------------------------------- fast path = twin, repeated depths

@st.composite
def terrace_scenes(draw):
    """A small scene of a few repeated depth levels (terraces), with background read at sky_depth or not."""
    ortho = draw(st.booleans())
    H = draw(st.integers(3, 7))
    W = draw(st.integers(3, 7))
    if not ortho:  # odd sizes put the principal point on a texel centre: ties on its column and row
        H, W = H | 1, W | 1
    nlev = draw(st.integers(1, 3))
    levels = draw(st.lists(st.sampled_from([1.5, 2.0, 2.5, 3.0, 3.75, 5.0]), min_size=nlev, max_size=nlev))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["cells", "columns", "rows", "checker"]))
    if kind == "cells":
        d = np.asarray(levels)[rng.integers(0, nlev, (H, W))]
    elif kind == "columns":
        d = np.tile(np.asarray(levels)[rng.integers(0, nlev, W)], (H, 1))
    elif kind == "rows":
        d = np.tile(np.asarray(levels)[rng.integers(0, nlev, H)][:, None], (1, W))
    else:
        i, j = np.mgrid[0:H, 0:W]
        d = np.where((i + j) % 2 == 0, levels[0], levels[-1] + 0.5)
    d = np.array(d, dtype=np.float64)
    sky_frac = draw(st.sampled_from([0.0, 0.2, 0.5]))
    d[rng.random((H, W)) < sky_frac] = np.inf
    if ortho:
        cam = Camera.orthographic(draw(st.sampled_from([3.0, 4.0, 5.5, 7.0])), W, H)
    else:
        cam = Camera.perspective(draw(st.sampled_from([40.0, 60.0, 75.0, 90.0])), W, H)
    params = HBAOParams(
        # Not a round number: |S - P| = R exactly would be a tie of the r < 1 test (falloff "none"),
        # another decision than min_diff's, which the two also take by rounding.
        radius=draw(st.sampled_from([1.0, 2.0, 3.0])) * (1.0137 if not ortho else 1.5137),
        directions=draw(st.integers(1, 4)), steps=draw(st.integers(1, 3)),
        angle_bias_deg=draw(st.sampled_from([0.0, 10.0, 30.0])),
        falloff=draw(st.sampled_from(["quadratic", "none"])),
        offscreen=draw(st.sampled_from(["clamp", "skip", "edge_depth"])),
        tangent=draw(st.sampled_from(["slice", "direction"])),
        sky_depth=draw(st.sampled_from([None, 4.0, 6.0])),
        noise=draw(st.sampled_from(["none", "texture"])), seed=draw(st.integers(0, 5)), noise_size=3,
    )
    return d, cam, params


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(terrace_scenes())
def test_fast_path_equals_twin_on_repeated_depths(scene):
    from hbao_ref import noise_texture

    depth, cam, params = scene
    noise = None if params.noise == "none" else noise_texture(size=params.noise_size, seed=params.seed)
    fast = hbao(depth, cam, params)
    slow = hbao_loop(depth, cam, params, noise=noise)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-10)


@pytest.mark.parametrize("view_height", [3.0, 5.5, 7.0 / 3.0])
@pytest.mark.parametrize("sky", [1.1, 1.3, 2.2])
@pytest.mark.parametrize("axis", [0, 1])
def test_orthographic_sky_tie_normal_follows_the_rule(view_height, sky, axis):
    """Every other column (row) is sky, read at ``sky_depth`` s: a pixel of depth d between two sky
    texels has a tie, which the rule gives to ``P - P_left`` (``P - P_down``). The normal used (the
    ``normals`` stage of ``hbao``) is then ``unit((d - s) fx, 0, 1)`` (``unit(0, (d - s) fy, 1)``)."""
    H, W = 7, 9
    d = np.full((H, W), 1.0)
    if axis == 1:
        d[:, 1::2] = np.inf
    else:
        d[1::2, :] = np.inf
    cam = Camera.orthographic(view_height, W, H)
    p = HBAOParams(radius=2.0, sky_depth=sky, noise="none", directions=4, steps=3)
    _, stages = hbao(d, cam, p, return_stages=True)
    want = unit(((1.0 - sky) * cam.fx, 0.0, 1.0) if axis == 1 else (0.0, (1.0 - sky) * cam.fy, 1.0))
    for i in range(1, H - 1):
        for j in range(1, W - 1):
            if np.isfinite(d[i, j]):
                np.testing.assert_allclose(stages["normals"][i, j], want, rtol=0, atol=1e-12,
                                           err_msg=f"pixel {(i, j)}")


# ----------------------------------------------------------------------------- no overflow warning

def test_tangent_bias_near_90_degrees_on_sky_prints_no_warning(tmp_path):
    """``ao --float32 --preset sdk_quality --bias 89.5`` on a scene with sky: exit 0, nothing on stderr."""
    from hbao_ref.io import write_exr

    rng = np.random.default_rng(2)
    d = (2 + 0.5 * rng.random((24, 32))).astype(np.float32)
    d[:6] = np.inf  # sky
    write_exr(tmp_path / "sky.exr", {"Z": d})
    env = dict(os.environ, PYTHONWARNINGS="default")
    for extra in (["--preset", "sdk_quality"], ["--preset", "dx11"]):
        r = subprocess.run([sys.executable, "-m", "hbao_ref", "ao", "--depth", str(tmp_path / "sky.exr"), "--fovy",
                            "60", "--float32", *extra, "--bias", "89.5", "-o", str(tmp_path / "ao.exr"), "--quiet"],
                           capture_output=True, text=True, timeout=120, env=env)
        assert r.returncode == 0, r.stderr
        assert r.stderr == "", r.stderr


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("tangent", ["slice", "direction"])
def test_tangent_bias_near_90_degrees_is_warning_free_and_valid(dtype, tangent):
    """The same through the API under ``errstate(all="raise")``: no overflow, AO finite in [0, 1]."""
    rng = np.random.default_rng(4)
    d = 2 + 0.5 * rng.random((16, 20))
    d[:4] = np.inf
    cam = Camera.perspective(60, 20, 16)
    for bias in (80.0, 89.5, 89.99):
        p = HBAOParams.preset("sdk_quality", angle_bias_deg=bias, tangent=tangent)
        with np.errstate(all="raise"):
            a = hbao(d, cam, p, dtype=dtype)
        assert np.isfinite(a).all() and a.min() >= 0 and a.max() <= 1
        assert math.isfinite(float(a.mean()))


# ----------------------------------------------------------------------------- the GLSL port decides ties alike

@pytest.mark.parametrize("sky", [None, 1.3])
@pytest.mark.parametrize("axis", [0, 1])
def test_glsl_port_follows_the_tie_rule(sky, axis):
    """The port's normals stage on the orthographic terraces and sky ties above: the rule's normal."""
    glsl = pytest.importorskip("hbao_ref.ports.glsl")
    if not glsl.gl_available():
        pytest.skip(f"no OpenGL 4.3 EGL context: {glsl.gl_unavailable_reason()}")
    H, W = 7, 9
    d = np.full((H, W), 1.0)
    other = np.inf if sky is not None else 1.25
    if axis == 1:
        d[:, 1::2] = other
    else:
        d[1::2, :] = other
    g = sky if sky is not None else other
    cam = Camera.orthographic(7.0 / 3.0, W, H)
    p = HBAOParams(radius=2.0, sky_depth=sky, noise="none", directions=4, steps=3)
    _, stages = glsl.run_glsl_hbao(d.astype(np.float32), cam, p, stages=True)
    n = np.asarray(stages["normals"], np.float64)
    want = unit(((1.0 - g) * cam.fx, 0.0, 1.0) if axis == 1 else (0.0, (1.0 - g) * cam.fy, 1.0))
    for i in range(1, H - 1):
        for j in range(1, W - 1):
            if d[i, j] == 1.0:
                np.testing.assert_allclose(n[i, j], want, rtol=0, atol=1e-6, err_msg=f"pixel {(i, j)}")
