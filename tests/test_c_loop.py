"""hbao_ref against an independent C implementation of the same pipeline (bench/c_baseline/hbao_c.c).

The C loop is written from docs/algorithm.md in plain double-precision scalar code (it is also
the yardstick of docs/performance.md). Agreement to rounding on a real scene checks the
vectorised estimator and the separable blur end to end, from outside the package's own code.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from hbao_ref import BlurParams, HBAOParams, hbao, render
from hbao_ref.synthetic import sphere_scene

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc to build bench/c_baseline/hbao_c.c")


@pytest.fixture(scope="module")
def c_loops(tmp_path_factory):
    """bench/c_baseline.py and its two loops, built once: ``(module, double lib, float32 lib)``."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import c_baseline
    finally:
        sys.path.remove(str(ROOT / "bench"))
    tmp = tmp_path_factory.mktemp("c_loop")
    return c_baseline, c_baseline.build(tmp)[0], c_baseline.build32(tmp)[0]


@pytest.fixture(scope="module")
def omp_loop(c_loops, tmp_path_factory):
    """The float32 loop built with -fopenmp (its row loops across threads)."""
    cb = c_loops[0]
    return cb.build32(tmp_path_factory.mktemp("c_loop_omp"), openmp=True)[0]


@pytest.mark.parametrize("bias", [0.0, 30.0])
def test_c_loop_equals_hbao_ref(c_loops, bias):
    cb, lib, _ = c_loops
    d, cam, n = sphere_scene(128, 96, sky_fraction=0.3)
    p = HBAOParams(radius=0.5, angle_bias_deg=bias)
    blur = BlurParams()
    run_ao, run_blur, ao_c, out_c = cb.c_pipeline(lib, d, cam, n, p, blur)
    run_ao()
    run_blur()
    ao = hbao(d, cam, p, normals=n)
    # The scene is occluded and has sky: the comparison is not of ones.
    assert np.mean(ao < 0.99) > 0.05 and np.min(ao) < 0.7 and np.mean(~np.isfinite(d)) > 0.2
    np.testing.assert_allclose(ao_c, ao, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out_c, render(d, cam, p, normals=n, blur=blur), rtol=0, atol=1e-12)


def _close32(c, ref, what):
    """Float32 tolerance: 2e-6 (about 30 ulps of 1; here the largest difference is 4e-7), except at
    most 0.1 % of pixels, where a texel may snap the other way after a cosine 1 ulp apart (another
    compiler or libm), within 0.05."""
    diff = np.abs(c.astype(np.float64) - ref.astype(np.float64))
    assert np.mean(diff <= 2e-6) >= 0.999, (what, np.mean(diff <= 2e-6), diff.max())
    assert diff.max() <= 0.05, (what, diff.max())


@pytest.mark.parametrize("formulation", ["default", "seed"])
@pytest.mark.parametrize("resolution", ["full", "half"])
def test_float32_c_loop_equals_hbao_ref(c_loops, formulation, resolution):
    """bench/c_baseline/hbao_c32.c (gcc -O3 -march=native, float) against hbao_ref's float32 pipeline."""
    cb, _, lib = c_loops
    d, cam, n = sphere_scene(128, 96, sky_fraction=0.3)
    p = HBAOParams(radius=0.5).replace(**cb.FORMULATIONS[formulation][0])
    blur = BlurParams()
    run, ao_c, out_c = cb.c32_pipeline(lib, d, cam, n, p, blur, formulation=formulation, resolution=resolution)
    run()
    ao, stages = render(d, cam, p, normals=n, blur=blur, resolution=resolution, dtype=np.float32,
                        return_stages=True)
    raw = stages["raw_ao"]
    assert np.mean(raw < 0.99) > 0.05 and np.min(raw) < 0.8  # occluded: the comparison is not of ones
    _close32(ao_c, raw, "ao")
    _close32(out_c, ao, "blurred")


@pytest.mark.parametrize("formulation", ["default", "seed"])
@pytest.mark.parametrize("resolution", ["full", "half"])
def test_openmp_build_equals_serial_build(c_loops, omp_loop, formulation, resolution):
    """The OpenMP build (rows across 3 threads, an odd split of the rows) gives the serial build's bits."""
    cb, _, lib = c_loops
    omp_loop.omp_set_num_threads(3)
    d, cam, n = sphere_scene(130, 97, sky_fraction=0.3)
    p = HBAOParams(radius=0.5).replace(**cb.FORMULATIONS[formulation][0])
    blur = BlurParams(radius_px=7)
    run1, ao1, out1 = cb.c32_pipeline(lib, d, cam, n, p, blur, formulation=formulation, resolution=resolution)
    run2, ao2, out2 = cb.c32_pipeline(omp_loop, d, cam, n, p, blur, formulation=formulation, resolution=resolution)
    run1()
    run2()
    assert np.mean(ao1 < 0.99) > 0.05  # occluded: not a comparison of ones
    assert np.array_equal(ao1, ao2) and np.array_equal(out1, out2)


def test_openmp_build_uses_threads(omp_loop):
    """The OpenMP build really runs its loops across threads (else the comparison above is empty)."""
    omp_loop.omp_set_num_threads(3)
    assert omp_loop.omp_get_max_threads() == 3
    with open("/proc/self/maps") as f:
        assert "libgomp" in f.read()
