"""hbao_ref.comparison: the metrics, the pass rule, the heat map, recomputing, stage dumps, and `hbao-ref compare`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hbao_ref import BlurParams, HBAOParams, render
from hbao_ref.cli import main
from hbao_ref.comparison import (EXIT_BAD_INPUT, EXIT_FAIL, EXIT_PASS, Recompute, compare, compare_files,
                              compare_stages, load_image)
from hbao_ref.io import InputError, load_camera, read_depth, read_normals, write_ao_exr, write_exr, write_png
from hbao_ref.stages_io import read_stages, write_stages

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "data" / "golden" / "01_persp_quadratic_b30_clamp_full_blur_given"
HALF = ROOT / "data" / "golden" / "04_persp_none_b0_skip_half_blur_given"


def read_png(path):
    import imageio.v3 as iio

    return iio.imread(path, plugin="pillow")


@pytest.fixture
def ref():
    return read_stages(CASE / "stages")["blurred_ao"]


# ---------------------------------------------------------------------------------------------
# Metrics and the pass rule
# ---------------------------------------------------------------------------------------------


def test_identical_images_pass(ref):
    r = compare(ref.copy(), CASE / "stages" / "blurred_ao.exr")
    assert r.passed and r.exit_code == EXIT_PASS
    assert r.max_abs == 0 and r.rmse == 0 and r.psnr == math.inf and r.frac_beyond == 0 and r.worst == []
    assert r.n_pixels == ref.size and r.shape == ref.shape


def test_one_perturbed_pixel_fails_and_is_named_worst(ref, tmp_path):
    cand = ref.copy()
    cand[7, 19] += 2e-3
    cand[3, 4] -= 4e-4  # within tolerance: listed second, not counted beyond
    heat = tmp_path / "heat.png"
    r = compare(cand, CASE / "stages" / "blurred_ao.exr", tolerance=1e-3, heatmap=heat)
    assert not r.passed and r.exit_code == EXIT_FAIL
    row, col, c, rf, d = r.worst[0]
    assert (row, col) == (7, 19) and c == cand[7, 19] and rf == ref[7, 19]
    assert d == pytest.approx(2e-3, rel=1e-9) and r.max_abs == pytest.approx(2e-3, rel=1e-9)
    assert (r.worst[1].row, r.worst[1].col) == (3, 4) and len(r.worst) == 2
    assert r.n_beyond == 1 and r.frac_beyond == pytest.approx(1 / ref.size)
    assert r.rmse == pytest.approx(math.sqrt((2e-3**2 + 4e-4**2) / ref.size), rel=1e-6)
    assert r.psnr == pytest.approx(-20 * math.log10(r.rmse), rel=1e-9)
    text = r.format()
    assert "(   7,   19)" in text and "FAIL" in text and str(heat) in text
    img = read_png(heat)
    assert img.shape == ref.shape + (3,) and img.dtype == np.uint8
    assert tuple(img[7, 19]) == (255, 0, 0)  # beyond tolerance: red
    assert tuple(img[0, 0]) == (0, 0, 0)  # equal: black
    assert img[3, 4].any() and tuple(img[3, 4]) != (255, 0, 0)  # within tolerance: on the ramp
    # allowing one pixel in the fraction passes; a larger tolerance passes
    assert compare(cand, ref, max_fraction=1 / ref.size).passed
    assert compare(cand, ref, tolerance=2.5e-3).passed


def test_within_tolerance_passes(ref):
    cand = ref + np.random.default_rng(0).uniform(-9e-4, 9e-4, ref.shape)
    r = compare(cand, ref)
    assert r.passed and 0 < r.max_abs < 9e-4 and r.n_beyond == 0


def test_nan_handling_and_mask(ref):
    cand = ref.copy()
    cand[2, 3] = np.nan
    r = compare(cand, ref)
    assert not r.passed and r.n_nan_mismatch == 1 and r.max_abs == math.inf and (r.worst[0].row, r.worst[0].col) == (2, 3)
    assert math.isfinite(r.rmse)
    mask = np.ones(ref.shape, bool)
    mask[2, 3] = False
    r = compare(cand, ref, mask=mask)
    assert r.passed and r.n_pixels == ref.size - 1
    both = ref.copy()
    both[0, 0] = np.nan
    assert compare(both, both.copy()).passed  # NaN on both sides (stage dumps at background) is equal


def test_multichannel_stage(tmp_path):
    st = read_stages(CASE / "stages")
    wao = st["wao"].copy()
    wao[5, 6, 2] += 0.01
    r = compare(wao, CASE / "stages" / "wao.exr")
    assert not r.passed and r.shape == wao.shape
    assert (r.worst[0].row, r.worst[0].col, r.worst[0].channel) == (5, 6, 2)
    assert compare(st["positions"], CASE / "stages" / "positions.exr", tolerance=0).passed


def test_bad_input_raises_input_error(ref, tmp_path):
    with pytest.raises(InputError, match="no such file"):
        compare(tmp_path / "missing.exr", ref)
    with pytest.raises(InputError, match="differ in shape"):
        compare(ref[:-1], ref)
    with pytest.raises(InputError, match="tolerance"):
        compare(ref, ref, tolerance=-1)
    with pytest.raises(InputError, match="tolerance"):
        compare(ref, ref, tolerance=float("nan"))
    with pytest.raises(InputError, match="max_fraction"):
        compare(ref, ref, max_fraction=2)
    with pytest.raises(InputError, match="dtype"):
        compare(np.array([["a"]]), ref)
    with pytest.raises(InputError, match="mask"):
        compare(ref, ref, mask=np.ones((2, 2), bool))
    (tmp_path / "junk.exr").write_text("not an image")
    with pytest.raises(InputError, match="not an OpenEXR"):
        compare(tmp_path / "junk.exr", ref)
    write_exr(tmp_path / "two.exr", {"A": ref, "B": ref})
    with pytest.raises(InputError, match="FILE:CHANNEL"):
        compare(tmp_path / "two.exr", ref)
    assert compare(f"{tmp_path / 'two.exr'}:B", ref, tolerance=1e-7).passed  # float32 storage
    with pytest.raises(InputError, match="either"):
        compare_files(tmp_path / "two.exr")


def test_reads_port_outputs_exr_png_and_rgb(ref, tmp_path):
    write_ao_exr(tmp_path / "ao.exr", ref)
    r = compare(tmp_path / "ao.exr", CASE / "stages" / "blurred_ao.exr", tolerance=1e-7)
    assert r.passed and 0 < r.max_abs <= 2.0**-25  # float32 rounding of the float64 reference
    write_png(tmp_path / "ao.png", ref)
    r = compare(tmp_path / "ao.png", ref, tolerance=0.5 / 255 + 1e-9)
    assert r.passed and r.max_abs > 0
    write_exr(tmp_path / "rgb.exr", {"R": ref, "G": ref, "B": ref})
    assert compare(tmp_path / "rgb.exr", ref, tolerance=1e-7).passed
    assert load_image(CASE / "stages" / "blurred_ao.exr").dtype == np.float64
    np.testing.assert_array_equal(load_image(CASE / "stages" / "blurred_ao.exr"), ref)  # exact float64


# ---------------------------------------------------------------------------------------------
# Recomputing
# ---------------------------------------------------------------------------------------------


def test_recompute_from_a_case_directory(ref, tmp_path):
    write_ao_exr(tmp_path / "ao.exr", ref)
    r = compare_files(tmp_path / "ao.exr", recompute=CASE, tolerance=1e-6)
    assert r.passed and r.max_abs <= 2.0**-25 and "recomputed" in r.reference
    raw = read_stages(CASE / "stages")["raw_ao"]
    assert not compare_files(tmp_path / "ao.exr", recompute=CASE, output="raw_ao", tolerance=1e-6).passed
    write_ao_exr(tmp_path / "raw.exr", raw)
    assert compare_files(tmp_path / "raw.exr", recompute=CASE, output="raw_ao", tolerance=1e-6).passed
    with pytest.raises(InputError, match="no stage"):
        compare_files(tmp_path / "raw.exr", recompute=CASE, output="nope")
    with pytest.raises(InputError, match="no such directory"):
        compare_files(tmp_path / "raw.exr", recompute=tmp_path / "nope")


def test_recompute_half_resolution_case_and_explicit_inputs(tmp_path):
    st = read_stages(HALF / "stages")
    write_ao_exr(tmp_path / "ao.exr", st["blurred_ao"])
    assert compare_files(tmp_path / "ao.exr", recompute=HALF, tolerance=1e-6).passed
    rc = Recompute(depth=HALF / "depth.exr", camera=HALF / "camera.json", params=HALF / "params.json",
                   normals=HALF / "normals.exr", blur=HALF / "blur.json", resolution="half")
    assert compare_files(tmp_path / "ao.exr", recompute=rc, tolerance=1e-6).passed
    # the wrong resolution does not match
    rc_full = Recompute(**{**rc.__dict__, "resolution": "full"})
    assert not compare_files(tmp_path / "ao.exr", recompute=rc_full, tolerance=1e-6).passed


def test_recompute_checks_the_noise_texture(tmp_path):
    import shutil

    d = tmp_path / "case"
    shutil.copytree(CASE, d)
    write_exr(d / "noise.exr", {"R": np.zeros((4, 4)), "G": np.zeros((4, 4))})
    with pytest.raises(InputError, match="not the texture"):
        compare_files(CASE / "stages" / "blurred_ao.exr", recompute=d)


# ---------------------------------------------------------------------------------------------
# Stage dumps: the first stage where a port departs
# ---------------------------------------------------------------------------------------------


def test_compare_stages_names_the_first_departing_stage(tmp_path):
    st = read_stages(CASE / "stages")
    write_stages(tmp_path / "same", st)
    rep = compare_stages(tmp_path / "same", CASE / "stages", tolerance=0)
    assert rep.passed and rep.first_failure is None
    bad = dict(st)
    bad["wao"] = st["wao"] + 0.01 * (st["wao"] > 0)
    bad["ao"] = st["ao"] - 0.01
    write_stages(tmp_path / "bad", bad)
    rep = compare_stages(tmp_path / "bad", CASE / "stages")
    assert not rep.passed and rep.first_failure == "wao" and rep.exit_code == EXIT_FAIL
    assert "first stage that departs: wao" in rep.format()
    del bad["sin_h"]
    write_stages(tmp_path / "missing", bad)
    rep = compare_stages(tmp_path / "missing", CASE / "stages")
    assert rep.missing == ["sin_h"] and not rep.passed


def test_float32_stage_dump_departs_only_within_tolerance(tmp_path):
    cam = load_camera(CASE / "camera.json").camera
    depth = read_depth(CASE / "depth.exr", camera=cam)
    normals = read_normals(CASE / "normals.exr", depth=depth, camera=cam)
    p = HBAOParams.from_json((CASE / "params.json").read_text())
    b = BlurParams.from_json((CASE / "blur.json").read_text())
    _, st = render(depth, cam, p, normals=normals, blur=b, dtype=np.float32, return_stages=True)
    write_stages(tmp_path / "f32", st)
    rep = compare_stages(tmp_path / "f32", CASE / "stages", tolerance=1e-3, max_fraction=0.01)
    assert rep.passed, rep.format()


# ---------------------------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------------------------


def test_cli_exit_codes(ref, tmp_path, capsys):
    good = tmp_path / "good.exr"
    write_ao_exr(good, ref)
    reference = str(CASE / "stages" / "blurred_ao.exr")
    assert main(["compare", str(good), reference]) == EXIT_PASS
    out = capsys.readouterr().out
    assert "max abs" in out and "PASS" in out
    cand = ref.copy()
    cand[10, 11] = min(1.0, cand[10, 11] + 0.05) if cand[10, 11] < 0.9 else cand[10, 11] - 0.05
    bad = tmp_path / "bad.exr"
    write_ao_exr(bad, cand)
    heat = tmp_path / "h.png"
    rep = tmp_path / "r.json"
    assert main(["compare", str(bad), reference, "--heatmap", str(heat), "--json", str(rep)]) == EXIT_FAIL
    out = capsys.readouterr().out
    assert "(  10,   11)" in out and "FAIL" in out and heat.is_file()
    j = json.loads(rep.read_text())
    assert j["exit_code"] == 1 and j["worst"][0]["row"] == 10 and j["worst"][0]["col"] == 11
    assert main(["compare", str(bad), reference, "--tolerance", "0.1", "--quiet"]) == EXIT_PASS
    assert main(["compare", str(bad), reference, "--max-fraction", "0.01", "--quiet"]) == EXIT_PASS
    assert capsys.readouterr().out == ""
    # recompute
    assert main(["compare", str(good), "--recompute", str(CASE), "--tolerance", "1e-6"]) == EXIT_PASS
    assert main(["compare", str(good), "--depth", str(CASE / "depth.exr"), "--camera", str(CASE / "camera.json"),
                 "--normals", str(CASE / "normals.exr"), "--params", str(CASE / "params.json"),
                 "--blur", str(CASE / "blur.json"), "--tolerance", "1e-6", "--quiet"]) == EXIT_PASS
    # stage dumps
    write_stages(tmp_path / "dump", read_stages(CASE / "stages"))
    assert main(["compare", str(tmp_path / "dump"), str(CASE / "stages"), "--tolerance", "0"]) == EXIT_PASS


@pytest.mark.parametrize("argv, message", [
    (["MISSING.exr", "REF"], "no such file"),
    (["GOOD", "SMALL"], "differ in shape"),
    (["GOOD"], "give a REFERENCE"),
    (["GOOD", "REF", "--recompute", "CASE"], "not both"),
    (["GOOD", "--recompute", "CASE", "--depth", "CASE/depth.exr"], "cannot be combined"),
    (["GOOD", "--depth", "CASE/depth.exr"], "--camera"),
    (["GOOD", "--recompute", "CASE", "--stage", "bogus"], "no stage"),
    (["GOOD", "REF", "--tolerance", "-1"], "tolerance"),
    (["GOOD", "--depth", "CASE/depth.exr", "--camera", "CASE/camera.json", "--params", "BADJSON"], "params"),
    (["DUMP", "REF"], "stage-dump directory"),
])
def test_cli_bad_input_exits_2(ref, tmp_path, capsys, argv, message):
    write_ao_exr(tmp_path / "good.exr", ref)
    write_ao_exr(tmp_path / "small.exr", ref[:-2])
    (tmp_path / "bad.json").write_text('{"radius": -1}')
    write_stages(tmp_path / "dump", {"ao": ref})
    subst = {"GOOD": str(tmp_path / "good.exr"), "SMALL": str(tmp_path / "small.exr"),
             "REF": str(CASE / "stages" / "blurred_ao.exr"), "MISSING.exr": str(tmp_path / "missing.exr"),
             "BADJSON": str(tmp_path / "bad.json"), "DUMP": str(tmp_path / "dump")}
    args = [subst.get(a, a.replace("CASE", str(CASE))) for a in argv]
    assert main(["compare", *args]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "hbao-ref compare: error:" in err and message in err


def test_cli_subprocess_exit_code(ref, tmp_path):
    cand = ref.copy()
    cand[1, 2] = 0.0 if cand[1, 2] > 0.5 else 1.0
    write_ao_exr(tmp_path / "c.exr", cand)
    r = subprocess.run([sys.executable, "-m", "hbao_ref", "compare", str(tmp_path / "c.exr"),
                        str(CASE / "stages" / "blurred_ao.exr")], capture_output=True, text=True)
    assert r.returncode == 1 and "(   1,    2)" in r.stdout
    r = subprocess.run([sys.executable, "-m", "hbao_ref", "compare", str(tmp_path / "none.exr"),
                        str(CASE / "stages" / "blurred_ao.exr")], capture_output=True, text=True)
    assert r.returncode == 2 and "no such file" in r.stderr
