"""hbao_ref.demo: the demo's outputs are the estimator's own, the sheet's panels and RMSEs are what they say."""

from __future__ import annotations

import math

import imageio.v3 as iio
import numpy as np
import pytest

from hbao_ref import BlurParams, HBAOParams, render
from hbao_ref.demo import DEMO_PARAMS, DEMO_SCENE, display_contrast, run_demo
from hbao_ref.io import InputError, read_exr
from hbao_ref.scenes import load_scene, load_truth


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    return out, run_demo(out)


def test_demo_writes_the_estimators_output(demo):
    out, r = demo
    assert [p.name for p in r.outputs] == ["bunny_ao.exr", "bunny_ao.png", "bunny_sheet.png"]
    assert all(p.is_file() for p in r.outputs)
    depth, cam, normals = load_scene(DEMO_SCENE)
    ref = render(depth, cam, DEMO_PARAMS, normals=normals, blur=BlurParams())
    exr = read_exr(out / "bunny_ao.exr")["Y"]
    np.testing.assert_array_equal(exr, ref.astype(np.float32))  # no contrast in the EXR
    # the PNG: the SDK's display mapping, K = 1.4 / (1 - sin 0) = 1.4 at the demo's bias
    assert DEMO_PARAMS.angle_bias_deg == 0.0 and display_contrast(DEMO_PARAMS) == pytest.approx(1.4)
    png = iio.imread(out / "bunny_ao.png")
    expect = np.rint(np.clip(1.0 - 1.4 * (1.0 - ref), 0.0, 1.0) * 255.0)
    assert np.abs(png.astype(np.float64) - expect).max() <= 1.0


def test_demo_shows_occlusion(demo):
    _, r = demo
    depth, _, _ = load_scene(DEMO_SCENE)
    fg = np.isfinite(depth)
    assert r.foreground_pixels == int(fg.sum())
    assert r.mean_accessibility == pytest.approx(float(r.ao[fg].mean()))
    assert r.mean_accessibility <= 0.97


def test_sheet_panels_and_their_rmse(demo):
    out, r = demo
    titles = [p.title for p in r.panels]
    assert titles == ["6x6 raw", "6x6 + 3x3 blur", "half res. + 3x3 blur", "converged, 256 dirs",
                      "ray-traced, 1024 rays"]
    conv, _, _ = load_truth(DEMO_SCENE, kind="converged_b0")
    ray, _, _ = load_truth(DEMO_SCENE, kind="truth_uniform")
    depth, _, _ = load_scene(DEMO_SCENE)
    fg = np.isfinite(depth)
    np.testing.assert_array_equal(r.panels[3].image, conv)
    assert r.panels[3].rmse == 0.0
    assert r.panels[4].rmse == pytest.approx(math.sqrt(np.mean((ray[fg] - conv[fg]) ** 2)), rel=1e-12)
    assert r.panels[0].rmse > r.panels[4].rmse / 10  # the raw estimate is not the truth
    # every panel is shown with the same mapping, in its place on the sheet
    sheet = iio.imread(out / "bunny_sheet.png").astype(np.float64)
    h, w = depth.shape
    for k, p in enumerate(r.panels):
        x = 4 + k * (w + 4)
        shown = np.rint(np.clip(1.0 - 1.4 * (1.0 - p.image), 0.0, 1.0) * 255.0)
        assert np.abs(sheet[4:4 + h, x:x + w] - shown).max() <= 1.0, p.title


def test_demo_without_truths_has_no_rmse(tmp_path):
    r = run_demo(tmp_path, scene="synthetic", params=HBAOParams(radius=0.5))
    assert [p.rmse for p in r.panels] == [None, None, None]
    assert (tmp_path / "synthetic_sheet.png").is_file()


def test_bad_contrast_names_the_parameter(tmp_path):
    with pytest.raises(ValueError, match="png_contrast"):
        run_demo(tmp_path / "o", png_contrast=0.0)
    assert not (tmp_path / "o").exists()


def test_outdir_that_is_a_file_is_refused_and_left_alone(tmp_path):
    f = tmp_path / "file"
    f.write_bytes(b"keep")
    with pytest.raises(InputError):
        run_demo(f)
    assert f.read_bytes() == b"keep"
