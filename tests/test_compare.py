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
    img = read_png(heat).astype(int)
    # the map pixel for pixel at the top left, a legend strip below (and to the right of a narrow image)
    assert img.shape[0] > ref.shape[0] + 20 and img.shape[1] >= ref.shape[1] and img.shape[2] == 3
    r_, g_, b_ = img[7, 19]
    assert r_ > b_ + 100 and g_ < 80  # brighter than the reference, beyond tolerance: saturated red
    r_, g_, b_ = img[3, 4]
    assert b_ > r_ + 20 and min(img[3, 4]) > 40  # darker, within tolerance: a lighter blue
    assert np.ptp(img[0, 0]) < 5 and img[0, 0].min() > 230  # equal: near white
    legend = img[ref.shape[0]:]
    assert (legend < 60).all(axis=-1).sum() > 100  # it holds text
    bar_row = legend[legend.shape[0] // 2 - 10:legend.shape[0] // 2 + 5]
    assert any(((row[:, 2] - row[:, 0]) > 100).any() and ((row[:, 0] - row[:, 2]) > 100).any() for row in bar_row)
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


def test_positional_reference_path_is_deprecated(ref, tmp_path):
    # issue 17: compare_files's reference_path is keyword-only; the 0.1 positional form warns, same report.
    write_exr(tmp_path / "r.exr", {"Y": ref})
    write_exr(tmp_path / "c.exr", {"Y": ref + 0.01})
    new = compare_files(tmp_path / "c.exr", reference_path=tmp_path / "r.exr", tolerance=1e-3)
    with pytest.warns(DeprecationWarning, match="reference_path"):
        old = compare_files(tmp_path / "c.exr", tmp_path / "r.exr", tolerance=1e-3)
    assert not new.passed and new.to_dict() == old.to_dict()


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
    # hbao_ref._validate's checks, wrapped into InputError (issue 17): bools, strings and infinities refused
    for kw, words in (({"tolerance": True}, "^tolerance must be a number"),
                      ({"tolerance": "0.1"}, "^tolerance must be a number"),
                      ({"tolerance": math.inf}, "^tolerance must be finite"),
                      ({"max_fraction": -0.5}, "^max_fraction must be >= 0"),
                      ({"max_fraction": 1.5}, "^max_fraction must be <= 1")):
        with pytest.raises(InputError, match=words):
            compare(ref, ref, **kw)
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
    assert "higher" in rep.format() and "brighter" not in rep.format()  # wao is not an image of light
    del bad["sin_h"]
    write_stages(tmp_path / "missing", bad)
    rep = compare_stages(tmp_path / "missing", CASE / "stages")
    assert rep.missing == ["sin_h"] and not rep.passed and rep.first_failure == "wao"
    # a port need not dump every stage: the stages it has are compared, the others listed
    partial = {k: st[k] for k in ("positions", "steps", "wao", "ao")}
    write_stages(tmp_path / "partial", partial)
    rep = compare_stages(tmp_path / "partial", CASE / "stages", tolerance=0)
    assert rep.passed and "sin_h" in rep.missing and set(rep.reports) == set(partial)
    assert "not in the candidate" in rep.format()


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
    cand[10, 11] = 0.0 if cand[10, 11] > 0.5 else 1.0  # a foreground pixel (the floor)
    write_ao_exr(tmp_path / "c.exr", cand)
    r = subprocess.run([sys.executable, "-m", "hbao_ref", "compare", str(tmp_path / "c.exr"),
                        str(CASE / "stages" / "blurred_ao.exr")], capture_output=True, text=True)
    assert r.returncode == 1 and "(  10,   11)" in r.stdout and "darker" in r.stdout
    # a background pixel (sky: no geometry, positions NaN in the dump) does not count by default, but the
    # all-pixel metrics show it, and --all-pixels judges it
    cand = ref.copy()
    cand[1, 2] = 0.0
    write_ao_exr(tmp_path / "bg.exr", cand)
    args = [sys.executable, "-m", "hbao_ref", "compare", str(tmp_path / "bg.exr"), str(CASE / "stages" / "blurred_ao.exr")]
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0 and "588 pixels compared (foreground)" in r.stdout
    assert "all pixels (768, background included): max abs 1," in r.stdout and "beyond 0.001: 1 " in r.stdout
    r = subprocess.run(args + ["--all-pixels"], capture_output=True, text=True)
    assert r.returncode == 1 and "(   1,    2)" in r.stdout and "768 pixels compared (all)" in r.stdout
    r = subprocess.run([sys.executable, "-m", "hbao_ref", "compare", str(tmp_path / "none.exr"),
                        str(CASE / "stages" / "blurred_ao.exr")], capture_output=True, text=True)
    assert r.returncode == 2 and "no such file" in r.stderr


# ---------------------------------------------------------------------------------------------
# Foreground metrics, signed heat map, nothing to compare (issue 13)
# ---------------------------------------------------------------------------------------------


def _case_foreground(case):
    cam = load_camera(case / "camera.json").camera
    d = read_depth(case / "depth.exr", camera=cam)
    return np.isfinite(d)


def test_recompute_judges_the_foreground_and_reports_all_pixels(ref, tmp_path):
    fg = _case_foreground(CASE)  # from the depth file, independently of the stage dump
    assert 0 < fg.sum() < fg.size
    cand = ref - 2e-3 * fg  # every foreground pixel off by 2e-3, background equal
    write_ao_exr(tmp_path / "c.exr", cand)
    r = compare_files(tmp_path / "c.exr", recompute=CASE, tolerance=1e-3)
    assert r.region == "foreground" and r.n_pixels == fg.sum() and r.n_beyond == fg.sum()
    assert r.rmse == pytest.approx(2e-3, rel=1e-4)  # float32 storage of the candidate
    a = r.all_pixels
    assert a["n_pixels"] == fg.size and a["rmse"] == pytest.approx(2e-3 * math.sqrt(fg.mean()), rel=1e-4)
    assert a["frac_beyond"] == pytest.approx(fg.mean())
    assert r.to_dict()["all_pixels"]["n_pixels"] == fg.size
    # a difference at background only: passes (foreground), fails when every pixel is judged
    bg = ref.copy()
    bg[~fg] = 0.0
    write_ao_exr(tmp_path / "bg.exr", bg)
    assert compare_files(tmp_path / "bg.exr", recompute=CASE, tolerance=1e-6).passed
    assert not compare_files(tmp_path / "bg.exr", recompute=CASE, tolerance=1e-6, region="all").passed
    # half resolution: raw_ao at half resolution takes the half-resolution foreground
    st = read_stages(HALF / "stages")
    write_ao_exr(tmp_path / "raw.exr", st["raw_ao"])
    r = compare_files(tmp_path / "raw.exr", recompute=HALF, output="raw_ao", tolerance=1e-6)
    assert r.region == "foreground" and r.n_pixels == np.isfinite(st["depth_half"]).sum() < st["raw_ao"].size


def test_signed_heatmap_says_darker_or_brighter(ref, tmp_path):
    from hbao_ref.comparison import heatmap_image

    fg = _case_foreground(CASE)
    cand = ref.copy()
    left = fg & (np.arange(ref.shape[1]) < 16)
    right = fg & (np.arange(ref.shape[1]) >= 16) & (ref < 0.999)
    assert left.sum() > 100 and right.sum() > 100
    cand[left] -= 5e-3  # left half of the foreground darker, beyond tolerance
    cand[right] += 5e-4  # right half brighter, within tolerance
    write_ao_exr(tmp_path / "c.exr", cand)
    heat = tmp_path / "h.png"
    main(["compare", str(tmp_path / "c.exr"), "--recompute", str(CASE), "--heatmap", str(heat), "--quiet"])
    img = read_png(heat).astype(int)[:ref.shape[0], :ref.shape[1]]
    assert np.all(img[left][:, 2] - img[left][:, 0] > 100)  # blue: darker
    assert np.all(img[right][:, 0] - img[right][:, 2] > 30)  # red: brighter
    assert np.all(img[~fg] == 128)  # background: not compared, grey
    # the darker side beyond tolerance is a deeper colour than the brighter side within it
    assert img[left].sum(axis=-1).mean() < img[right].sum(axis=-1).mean()
    # NaN on one side only is black; zero tolerance makes any difference the deepest colour
    d = np.array([[np.nan, 0.0, -1e-9, 1e-9]])
    h = heatmap_image(d, 0.0)
    assert tuple(h[0, 0]) == (0, 0, 0) and h[0, 1].min() > 230
    assert h[0, 2, 2] > h[0, 2, 0] and h[0, 3, 0] > h[0, 3, 2]


def test_nothing_to_compare_is_bad_input(ref, tmp_path, capsys):
    write_ao_exr(tmp_path / "good.exr", ref)
    write_exr(tmp_path / "zero.exr", {"Y": np.zeros(ref.shape)})
    write_exr(tmp_path / "nan.exr", {"Y": np.full(ref.shape, np.nan)})
    reference = str(CASE / "stages" / "blurred_ao.exr")
    for m in ("zero.exr", "nan.exr"):
        assert main(["compare", str(tmp_path / "good.exr"), reference, "--mask", str(tmp_path / m)]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "nothing to compare" in err
    # a mask that selects only background: no foreground pixel
    fg = _case_foreground(CASE)
    write_exr(tmp_path / "bgmask.exr", {"Y": (~fg).astype(float)})
    assert main(["compare", str(tmp_path / "good.exr"), "--recompute", str(CASE), "--mask",
                 str(tmp_path / "bgmask.exr")]) == EXIT_BAD_INPUT
    assert "no foreground pixel" in capsys.readouterr().err
    # stage dumps: an empty index, and dumps that share no stage
    (tmp_path / "empty").mkdir()  # an index that lists no stage (write_stages refuses to write one)
    (tmp_path / "empty" / "stages.json").write_text(json.dumps(
        {"format": "hbao-ref stage dump", "version": 1, "stages": {"normals_half": None}}))
    write_stages(tmp_path / "only_ao", {"ao": ref})
    write_stages(tmp_path / "only_wao", {"wao": read_stages(CASE / "stages")["wao"]})
    for c, r in (("only_ao", "empty"), ("only_ao", "only_wao")):
        assert main(["compare", str(tmp_path / c), str(tmp_path / r)]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "nothing to compare" in err
    with pytest.raises(InputError, match="nothing to compare"):
        compare(ref, ref, mask=np.zeros(ref.shape, bool))


def test_stage_tolerance_table_in_the_docs_is_the_code_s():
    from hbao_ref.comparison import STAGE_ORDER, STAGE_RULES, stage_rules_markdown

    doc = (ROOT / "docs" / "tolerances.md").read_text(encoding="utf-8")
    begin, end = "<!-- stage-rules:begin (generated by stage_rules_markdown) -->", "<!-- stage-rules:end -->"
    assert begin in doc and end in doc
    table = doc.split(begin)[1].split(end)[0].strip()
    assert table == stage_rules_markdown()
    assert set(STAGE_RULES) == set(STAGE_ORDER)
    # the doc's table is parsed back to the same numbers (what a reader takes from it)
    rows = [line.split("|")[1:-1] for line in table.splitlines()[2:]]
    parsed = {r[0].strip().strip("`"): (float(r[1].strip().strip("`")), float(r[2].strip().strip("`"))) for r in rows}
    assert parsed == {k: (v.tolerance, v.max_fraction) for k, v in STAGE_RULES.items()}


def test_stage_dump_uses_the_per_stage_tolerances(tmp_path):
    st = read_stages(CASE / "stages")
    bad = dict(st)
    marched = st["steps"] > 0
    bad["jitter"] = st["jitter"] + 1e-7 * marched  # the noise is exact: tolerance 0
    write_stages(tmp_path / "bad", bad)
    rep = compare_stages(tmp_path / "bad", CASE / "stages")  # per-stage rules (jitter: 0, ao: 1e-3)
    assert rep.reports["jitter"].tolerance == 0 and not rep.reports["jitter"].passed
    assert rep.reports["ao"].tolerance == 1e-3
    assert compare_stages(tmp_path / "bad", CASE / "stages", tolerance=1e-6).reports["jitter"].passed
    # positions are judged relative to depth: 5e-7 relative passes, 2e-6 relative fails
    for rel, ok in ((5e-7, True), (2e-6, False)):
        b = dict(st)
        b["positions"] = st["positions"] * (1 + rel)
        write_stages(tmp_path / f"p{rel}", b)
        assert compare_stages(tmp_path / f"p{rel}", CASE / "stages").reports["positions"].passed is ok


def test_a_stage_without_effect_on_ao_is_not_named_first(tmp_path):
    """Normals at pixels that are not marched, or that the AO does not depend on, and sin_h where no
    sample rose, are not "the first stage that departs"; a real departure still is."""
    st = read_stages(CASE / "stages")
    marched = st["steps"] > 0
    fg = np.isfinite(st["positions"][..., 2])
    assert (fg & ~marched).any() or (~fg).any()
    # 1. normals garbage at background (a shader writes something there) and at pixels never marched;
    #    sin_h filled in where no sample rose (NaN in the reference)
    c = dict(st)
    n = st["normals"].copy()
    n[~marched] = (0.0, 0.0, 1.0)
    c["normals"] = n
    sh = st["sin_h"].copy()
    sh[~np.isfinite(sh)] = 0.5
    c["sin_h"] = sh
    write_stages(tmp_path / "c1", c)
    rep = compare_stages(tmp_path / "c1", CASE / "stages")
    assert rep.passed and rep.first_failure is None, rep.format()
    # 2. normals that depart at marched pixels while the AO is the reference's (a port whose tangent does
    #    not use the normals, e.g. the SDK's tangent="direction"): listed, not named, and no FAIL
    n = st["normals"].copy()
    n[marched] = -n[marched]
    c["normals"] = n
    write_stages(tmp_path / "c2", c)
    rep = compare_stages(tmp_path / "c2", CASE / "stages")
    assert rep.first_failure is None and rep.no_effect == ["normals"] and rep.passed
    assert "differs, no AO effect" in rep.format()
    # 3. normals that really change the AO: render with perturbed given normals
    cam = load_camera(CASE / "camera.json").camera
    depth = read_depth(CASE / "depth.exr", camera=cam)
    normals = read_normals(CASE / "normals.exr", depth=depth, camera=cam)
    p = HBAOParams.from_json((CASE / "params.json").read_text())
    b = BlurParams.from_json((CASE / "blur.json").read_text())
    tilted = normals.copy()
    tilted[..., 0] += 0.3
    _, st3 = render(depth, cam, p, normals=tilted, blur=b, return_stages=True)
    write_stages(tmp_path / "c3", st3)
    rep = compare_stages(tmp_path / "c3", CASE / "stages")
    assert rep.first_failure == "normals" and not rep.passed and rep.exit_code == EXIT_FAIL
    assert "first stage that departs: normals" in rep.format()


# ---------------------------------------------------------------------------------------------
# docs/porting.md: recovering the noise from a port's baked (cos a, sin a, jitter) texture
# ---------------------------------------------------------------------------------------------


def test_noise_baked_as_cos_sin_jitter_round_trips():
    from hbao_ref import hbao
    from hbao_ref.noise import noise_from_cos_sin, noise_texture

    cam = load_camera(CASE / "camera.json").camera
    depth = read_depth(CASE / "depth.exr", camera=cam)
    for N, size, seed in ((4, 4, 0), (8, 4, 3), (6, 64, 1)):
        tex = noise_texture(size=size, seed=seed)
        # what an SDK-style host does: a = 2 pi rand / N, stored as float32 (cos a, sin a, jitter, 0)
        a = (2 * np.pi * tex[..., 0] / N).astype(np.float32)
        baked = np.stack([np.cos(a), np.sin(a), tex[..., 1].astype(np.float32), np.zeros_like(a)], -1)
        back = noise_from_cos_sin(baked, N, quantize=True)
        np.testing.assert_array_equal(back, tex)  # exact: the texture's values lie on the 2^-16 grid
        loose = noise_from_cos_sin(baked, N)
        assert np.max(np.abs(loose - tex)) < 1e-6
        # the estimator given the recovered noise is the estimator with the texture of the parameters
        p = HBAOParams(radius=0.3, directions=N, steps=4, noise_size=size, seed=seed)
        np.testing.assert_array_equal(hbao(depth, cam, p, noise=back), hbao(depth, cam, p))
    # a host that spans the whole circle (a = 2 pi rand): the same direction set, the same AO up to the order
    # in which the directions are summed
    tex = noise_texture(size=4, seed=2)
    N = 4
    a = 2 * np.pi * (tex[..., 0] + 2) / N  # two whole direction steps further round
    back = noise_from_cos_sin(np.stack([np.cos(a), np.sin(a), tex[..., 1]], -1), N, quantize=True)
    np.testing.assert_array_equal(back, tex)
    with pytest.raises(ValueError, match="baked"):
        noise_from_cos_sin(np.zeros((4, 4, 2)), 4)


def test_normals_do_not_count_when_the_reference_says_its_tangent_ignores_them(tmp_path):
    """tangent="direction" with reconstructed normals (the SDK's normal mode): the AO does not depend on the
    normals, so a dump whose normals and AO depart at the same pixels names the AO, not the normals."""
    st = read_stages(CASE / "stages")
    marched = st["steps"] > 0
    c = dict(st)
    c["normals"] = np.where(marched[..., None], -st["normals"], st["normals"])
    c["ao"] = np.where(marched, st["ao"] - 0.01, st["ao"])
    write_stages(tmp_path / "cand", c)
    write_stages(tmp_path / "ref_slice", st, meta={"params": {"tangent": "slice"}, "normals": "reconstructed"})
    write_stages(tmp_path / "ref_dir", st, meta={"params": {"tangent": "direction"}, "normals": "reconstructed"})
    write_stages(tmp_path / "ref_given", st, meta={"params": {"tangent": "direction"}, "normals": "given"})
    assert compare_stages(tmp_path / "cand", tmp_path / "ref_slice").first_failure == "normals"
    assert compare_stages(tmp_path / "cand", tmp_path / "ref_given").first_failure == "normals"
    rep = compare_stages(tmp_path / "cand", tmp_path / "ref_dir")
    assert rep.first_failure == "ao" and "normals" in rep.skipped and not rep.passed


def test_cli_stage_dump_records_the_switches(tmp_path):
    cam_args = ["--depth", str(CASE / "depth.exr"), "--camera", str(CASE / "camera.json")]
    assert main(["ao", *cam_args, "-o", str(tmp_path / "ao.exr"), "--dump-stages", str(tmp_path / "d"), "--quiet",
                 "--no-blur"]) == 0
    meta = json.loads((tmp_path / "d" / "stages.json").read_text())["meta"]
    assert meta["normals"] == "reconstructed" and HBAOParams.from_dict(meta["params"]) == HBAOParams()
