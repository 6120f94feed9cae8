"""Statistical validation of the ray tracer (hbao_ref.truth) against Blender Cycles' AO pass.

``data/blender/render.exr`` holds Cycles' Ambient Occlusion pass of the bundled
Suzanne scene (512 samples per pixel, AO distance 0.5, no bounces, no
denoising; ``data/blender/scene.json``).  Cycles' AO is cosine-weighted and
binary within the AO distance, i.e. ``raytraced_ao(..., weighting="cosine",
falloff="none", radius=0.5)``.  We ray trace the very geometry Cycles rendered
(``scene.npz``, eye space) at the pixels' own points (Cycles' planar Depth
pass unprojected through the camera) with the pixels' own normals (Cycles'
world-space Normal pass turned into eye space) and test that the two estimates
agree within their Monte-Carlo noise:

* Per pixel ``i``: ``diff_i = C_i - E_i`` (Cycles minus Embree) with the
  variance ``v_i = C_i (1 - C_i) / n + se_i^2``: the first term is the variance
  of a mean of ``n = 512`` independent binary samples (Cycles), the second the
  ray tracer's reported standard error squared.  Cycles' sampler is
  stratified (Sobol'-type), so the first term is an *upper bound* on its
  variance and the z-scores ``diff_i / sqrt(v_i)`` should have variance at
  most 1 (measured: 0.42; see docs/benchmarks.md).
* Acceptance: ``|mean diff| < 4 SE`` both with the model SE ``sqrt(sum v_i) /
  N`` and with the distribution-free empirical SE ``std(diff) / sqrt(N)``;
  ``var(z) <= 1.25`` (no scatter beyond Monte-Carlo noise: a per-pixel
  systematic error would inflate it); at most 0.5 % of pixels with
  ``|z| > 4``.
* The test can fail: the same acceptance is applied to wrong models (uniform
  weighting, quadratic falloff, a 10 % smaller radius) and must reject each.

Pixels: 2000 drawn (fixed seed) from the interior pixels -- foreground, and
the Normal pass of unit length throughout the 5 x 5 neighbourhood.  Blender's
passes are pixel-filter averages over the pixel's samples, so on pixels that
straddle an edge (silhouette or crease) the normal is a blend of two faces
and the AO a blend of two points' AO; those are not point estimates and are
left out (data/README.md).  Everything is seeded: the test is deterministic.
"""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("embreex")
OpenEXR = pytest.importorskip("OpenEXR")
from scipy import ndimage  # noqa: E402

from hbao_ref.io import load_camera  # noqa: E402
from hbao_ref.truth import raytraced_ao  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "data" / "blender"
N_PIXELS = 2000
RT_SAMPLES = 256
RT_REPLICAS = 8


def _channels(path):
    f = OpenEXR.File(str(path), separate_channels=True)
    out = {}
    for part in f.parts:
        for name, ch in part.channels.items():
            out[name] = np.asarray(ch.pixels)
    return out


def load_cycles(pixel_seed=0):
    """Cycles' AO at ``N_PIXELS`` interior pixels, with their eye-space points and normals."""
    ch = _channels(DATA / "render.exr")
    meta = json.loads((DATA / "scene.json").read_text(encoding="utf-8"))
    cf = load_camera(DATA / "camera.json")
    z = ch["ViewLayer.Depth.Z"].astype(np.float64)
    n_world = np.stack([ch[f"ViewLayer.Normal.{c}"] for c in "XYZ"], axis=-1).astype(np.float64)
    ao = ch["ViewLayer.Ambient Occlusion.R"].astype(np.float64)
    fg = z < 1e9  # Blender writes 1e10 for the sky
    # world -> eye: n_eye = R_c2w^T n_world (row vectors: n_world @ R_c2w)
    n_eye = n_world @ np.asarray(cf.camera_to_world, dtype=np.float64)[:3, :3]
    unit = fg & (np.abs(np.linalg.norm(n_world, axis=-1) - 1.0) < 1e-4)
    interior = ndimage.binary_erosion(unit, structure=np.ones((5, 5), bool), border_value=0)
    rng = np.random.default_rng(pixel_seed)
    pick = np.sort(rng.choice(np.flatnonzero(interior), N_PIXELS, replace=False))
    depth = np.where(fg, z, np.inf)
    P = cf.camera.eye_positions(depth).reshape(-1, 3)[pick]
    N = n_eye.reshape(-1, 3)[pick]
    # the chosen normals face the camera (eye-space conversion is right)
    assert np.all(np.einsum("ij,ij->i", N, -P) > 0)
    tri = np.load(DATA / "scene.npz")["triangles"]
    return {"P": P, "N": N, "C": ao.reshape(-1)[pick], "tri": tri, "interior": int(interior.sum()),
            "R": float(meta["blender_ao_distance"]), "n": int(meta["samples"])}


@pytest.fixture(scope="module")
def cycles():
    if not (DATA / "render.exr").exists():
        pytest.skip("data/blender/render.exr is missing")
    return load_cycles()


def agreement(C, n, A, se):
    """Statistics of Cycles' ``C`` (n samples each) against the ray tracer's ``(A, se)``."""
    diff = C - A
    v = C * (1.0 - C) / n + se ** 2
    # a pixel where both estimators saw no variation (all open or all blocked)
    # gets the variance of one sample in n (a floor, so z stays finite)
    v = np.maximum(v, 1.0 / n ** 2)
    N = diff.size
    z = diff / np.sqrt(v)
    stats = {
        "mean_diff": float(diff.mean()),
        "se_model": float(np.sqrt(v.sum()) / N),
        "se_empirical": float(diff.std(ddof=1) / np.sqrt(N)),
        "var_z": float(z.var(ddof=1)),
        "frac_abs_z_gt_4": float(np.mean(np.abs(z) > 4)),
        "rms_diff": float(np.sqrt(np.mean(diff ** 2))),
        "rms_predicted": float(np.sqrt(v.mean())),
        # Cycles' variance over the i.i.d. p(1-p)/n formula, inferred from the scatter
        "cycles_variance_ratio": float((diff.var(ddof=1) - np.mean(se ** 2)) / np.mean(C * (1 - C) / n)),
    }
    stats["t_model"] = stats["mean_diff"] / stats["se_model"]
    stats["t_empirical"] = stats["mean_diff"] / stats["se_empirical"]
    return stats


def accepted(s) -> bool:
    return (abs(s["t_model"]) < 4 and abs(s["t_empirical"]) < 4 and s["var_z"] <= 1.25
            and s["frac_abs_z_gt_4"] <= 0.005)


def trace(cycles, *, weighting, falloff, radius, seed=0):
    return raytraced_ao(cycles["tri"], cycles["P"], cycles["N"], radius=radius, falloff=falloff,
                        weighting=weighting, samples=RT_SAMPLES, replicas=RT_REPLICAS, seed=seed)


def test_enough_interior_pixels(cycles):
    assert cycles["interior"] > 10 * N_PIXELS
    assert cycles["R"] == 0.5 and cycles["n"] == 512


def test_cycles_ao_is_cosine_weighted_binary_ao_within_noise(cycles):
    A, se = trace(cycles, weighting="cosine", falloff="none", radius=cycles["R"])
    s = agreement(cycles["C"], cycles["n"], A, se)
    assert accepted(s), s
    # and the noise model is not absurdly loose: the scatter is a sizeable
    # fraction of the i.i.d. bound (Cycles' stratification gains about 2x)
    assert s["var_z"] > 0.2, s


@pytest.mark.parametrize("weighting, falloff, radius_factor", [
    ("uniform", "none", 1.0),       # HBAO's weighting: not what Cycles computes
    ("cosine", "quadratic", 1.0),   # HBAO's falloff
    ("cosine", "none", 0.9),        # a 10 % smaller AO distance
])
def test_wrong_models_are_rejected(cycles, weighting, falloff, radius_factor):
    A, se = trace(cycles, weighting=weighting, falloff=falloff, radius=radius_factor * cycles["R"])
    s = agreement(cycles["C"], cycles["n"], A, se)
    assert not accepted(s), s
    assert abs(s["t_model"]) > 8, s  # rejected by a wide margin, not by luck
