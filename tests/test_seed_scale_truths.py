"""Spot-checks of the committed seed-scale truths (issue 15): ``data/<scene>/`` of
``hbao_ref.scenes.SEED_SCALE_SCENES``, 1600 x 1200, made by ``scripts/make_truth.py``.

The full images take minutes to hours; CI recomputes a few hundred random
foreground pixels of each at the settings its JSON records and compares:

* converged HBAO (``converged_b0``, ``converged_b30``): ``converged_hbao`` is
  deterministic, so the recomputed float64 value, rounded to the stored half
  float, must be the stored value; the tolerance is half a half-float spacing
  (the storage rounding) plus 1e-9;
* the ray-traced truth (``truth_uniform``): recomputed with another seed and
  fewer rays, the difference is judged against the two standard errors
  combined, ``|d| <= K sqrt(se_stored^2 + se_new^2) + q`` (``q``: the half-float
  rounding of the stored A), with K = 6 per pixel and a mean ``z^2`` below 1
  over the pixels (the replica spread overestimates the error: 0.21 is measured
  on blender_1600; the seeds are fixed, so the test is deterministic).

A truth made at another radius, bias or direction count fails the first check
(checked by hand on the 320 x 240 bunny's float32 truth: against a radius 10 %
larger the worst pixel is 1.4e6 tolerances off), and a truth made at another
radius or falloff the second (checked by hand on blender_1600: recomputed at a
radius 10 % larger, 3 of the 200 pixels are beyond 6 sigma and the mean z^2 is
1.50 instead of 0.21; 5 % larger still passes, 0.59).
"""

import numpy as np
import pytest

import hbao_ref
from hbao_ref.scenes import data_dir, load_scene, load_truth

PIXELS = 200
K_SIGMA = 6.0
MEAN_Z2 = 1.0

ROOT = data_dir()


def _have(scene, kind):
    return ROOT is not None and (ROOT / scene / f"{kind}.exr").is_file() and (ROOT / scene / f"{kind}.json").is_file()


#: The committed seed-scale truths (each of SEED_SCALE_SCENES x these kinds once all are made).
RAYTRACED = ("bunny_1600", "blender_1600")
CONVERGED = [("bunny_1600", "converged_b30"), ("blender_1600", "converged_b30"), ("bunny_1600", "converged_b0"),
             ("blender_1600", "converged_b0")]


@pytest.fixture(scope="module")
def scenes():
    cache = {}

    def get(name):
        if name not in cache:
            depth, cam, normals = load_scene(name)
            fg = np.isfinite(depth) & (depth > 0)
            cache[name] = depth, cam, normals, fg
        return cache[name]

    return get


def _pixels(fg, n=PIXELS, seed=15):
    """``n`` random foreground pixels, not the ones make_truth.py checked itself (those use seed 0)."""
    idx = np.argwhere(fg)
    rng = np.random.default_rng(seed)
    return idx[np.sort(rng.choice(len(idx), n, replace=False))]


def _half_tolerance(a):
    """Half the spacing of the half float nearest ``a`` (the storage rounding), plus 2^-24."""
    h = np.abs(np.asarray(a, np.float64).astype(np.float16))
    return 0.5 * np.spacing(h).astype(np.float64) + 2.0 ** -24


def _converged_error(scenes, scene, kind, *, radius=None):
    """(worst |stored - recomputed| / tolerance, meta) at the JSON's settings (``radius`` overrides)."""
    depth, cam, normals, fg = scenes(scene)
    stored, _, meta = load_truth(scene, kind=kind)
    assert meta["kind"] == "converged" and meta["scene"] == scene
    assert stored.shape == depth.shape == (1200, 1600)
    params = hbao_ref.HBAOParams(radius=meta["radius"] if radius is None else radius,
                                 angle_bias_deg=meta["angle_bias_deg"], falloff=meta["falloff"],
                                 offscreen=meta["offscreen"])
    pix = _pixels(fg)
    a = hbao_ref.converged_hbao(depth, cam, params, directions=meta["directions"], normals=normals, pixels=pix,
                                workers=1)
    s = stored[pix[:, 0], pix[:, 1]]
    tol = _half_tolerance(a) if "half" in meta["dtype"] else np.full(a.shape, 2.0 ** -25 + 1e-9)
    return float(np.max(np.abs(s - a) / tol)), meta


@pytest.mark.parametrize("scene,kind", CONVERGED)
def test_converged_spot_check(scenes, scene, kind):
    if not _have(scene, kind):
        pytest.fail(f"data/{scene}/{kind}.exr/.json missing (scripts/make_truth.py --seed-scale makes them)")
    worst, meta = _converged_error(scenes, scene, kind)
    assert worst <= 1.0, f"{scene}/{kind}: recomputed pixels differ by {worst:.3g} x the storage tolerance"
    # the JSON holds its provenance and the convergence checks the docs quote
    assert meta["convergence_check"]["rmse"] <= 1e-3
    assert meta["direction_check"]["reference_directions"] >= 4 * meta["directions"]
    rows = {r["directions"]: r["rmse"] for r in meta["direction_check"]["rows"]}
    assert rows[meta["directions"]] <= 1e-3
    assert 10 <= meta["radius_px_foreground"]["median"] <= 100


@pytest.mark.parametrize("scene", RAYTRACED)
def test_raytraced_spot_check(scenes, scene):
    pytest.importorskip("embreex")
    from hbao_ref.truth import raytraced_ao

    if not _have(scene, "truth_uniform"):
        pytest.fail(f"data/{scene}/truth_uniform.exr/.json missing (scripts/make_truth.py --seed-scale)")
    depth, cam, normals, fg = scenes(scene)
    A, se, meta = load_truth(scene, kind="truth_uniform")
    assert meta["kind"] == "raytraced" and se is not None
    pix = _pixels(fg, seed=16)
    P = cam.eye_positions(depth)[pix[:, 0], pix[:, 1]]
    tri = np.load(ROOT / scene / "scene.npz")["triangles"]
    a, s = raytraced_ao(tri, P, normals[pix[:, 0], pix[:, 1]], radius=meta["radius"], falloff=meta["falloff"],
                        weighting=meta["weighting"], samples=256, replicas=16, seed=1515)
    stored, stored_se = A[pix[:, 0], pix[:, 1]], se[pix[:, 0], pix[:, 1]].astype(np.float64)
    q = _half_tolerance(stored) if "half" in meta.get("dtype", "") else 0.0
    sigma = np.sqrt(stored_se ** 2 + s ** 2)
    d = np.abs(stored - a)
    assert np.all(d <= K_SIGMA * sigma + q), f"worst {np.max(d - K_SIGMA * sigma - q):.3g} beyond {K_SIGMA} sigma"
    z2 = np.mean(np.where(sigma > 0, (d / np.where(sigma > 0, sigma, 1)) ** 2, 0.0))
    assert z2 < MEAN_Z2, z2
    # a truth the check can see: enough occluded pixels among those checked
    assert np.mean(stored < 0.99) > 0.1
