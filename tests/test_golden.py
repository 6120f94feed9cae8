"""The golden vectors (data/golden/): integrity, regeneration, and the stage-dump format they use.

Regenerating is compared with the committed files by *decoded content*
(``hbao_ref.stages_io.content_sha256``: EXR pixels, canonical JSON), never by
file bytes, which depend on the zlib/libdeflate build. When a checksum
differs the values are compared: inputs and JSON must be equal, float64
references equal to 1e-12 (room for a last-bit difference of a libm/SIMD
sin/cos on another CPU, nothing more). See docs/stages.md.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

import hbao_ref
from hbao_ref import BlurParams, Camera, HBAOParams, hbao, noise_texture, render
from hbao_ref.comparison import Recompute, compare
from hbao_ref.io import InputError, load_camera, read_depth, read_exr, read_normals
from hbao_ref.stages_io import (STAGE_DOCS, content_sha256, decode_channels, join_float64, read_stage, read_stages,
                                split_float64, write_stages)

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "data" / "golden"


def _load_script():
    spec = importlib.util.spec_from_file_location("make_golden", ROOT / "scripts" / "make_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def manifest():
    return json.loads((GOLDEN / "manifest.json").read_text())


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    out = tmp_path_factory.mktemp("golden") / "golden"
    m = _load_script().generate(out)
    return out, m


def case_dirs():
    return sorted(p for p in GOLDEN.iterdir() if p.is_dir())


# ---------------------------------------------------------------------------------------------
# Integrity of the committed files
# ---------------------------------------------------------------------------------------------


def test_manifest_lists_every_file_with_its_checksum(manifest):
    on_disk = {p.relative_to(GOLDEN).as_posix() for p in GOLDEN.rglob("*") if p.is_file()} - {"manifest.json"}
    assert set(manifest["files"]) == on_disk
    bad = [f for f, h in manifest["files"].items() if content_sha256(GOLDEN / f) != h]
    assert not bad, f"files whose content no longer matches manifest.json: {bad}"


def test_manifest_fields(manifest):
    assert manifest["format"] == "hbao-ref golden vectors" and manifest["version"] == 1
    assert manifest["package_version"] == hbao_ref.__version__
    assert isinstance(manifest["commit"], str) and manifest["commit"]  # its value is not checked
    assert manifest["command"] == "python scripts/make_golden.py"
    assert manifest["cases"] == [p.name for p in case_dirs()]
    assert 8 <= len(manifest["cases"]) <= 24


def test_golden_is_small():
    total = sum(p.stat().st_size for p in GOLDEN.rglob("*") if p.is_file())
    assert total < 1_000_000, f"data/golden is {total} bytes"


def test_cases_cover_the_parameter_space():
    seen = {k: set() for k in ("ortho", "falloff", "bias", "offscreen", "resolution", "blur", "normals")}
    for d in case_dirs():
        case = json.loads((d / "case.json").read_text())
        p = HBAOParams.from_json((d / "params.json").read_text())
        seen["ortho"].add(load_camera(d / "camera.json").camera.ortho)
        seen["falloff"].add(p.falloff)
        seen["bias"].add(p.angle_bias_deg)
        seen["offscreen"].add(p.offscreen)
        seen["resolution"].add(case["resolution"])
        seen["blur"].add((d / "blur.json").is_file())
        seen["normals"].add((d / "normals.exr").is_file())
        assert case["blur"] == (d / "blur.json").is_file()
        assert (case["normals"] == "given") == (d / "normals.exr").is_file()
    assert seen["ortho"] == {False, True}
    assert seen["falloff"] == {"none", "quadratic"}
    assert {0.0, 30.0} <= seen["bias"]
    assert {"clamp", "skip", "edge_depth"} <= seen["offscreen"]
    assert seen["resolution"] == {"full", "half"}
    assert seen["blur"] == {False, True}
    assert seen["normals"] == {False, True}



def test_there_is_a_case_per_preset():
    from hbao_ref.params import PRESETS

    for name in PRESETS:
        d = [c for c in case_dirs() if c.name.endswith(f"_preset_{name}")]
        assert len(d) == 1, name
        p = HBAOParams.from_json((d[0] / "params.json").read_text())
        assert all(getattr(p, k) == v for k, v in PRESETS[name]["params"].items() if k != "directions"), name


@pytest.mark.parametrize("case", [p.name for p in case_dirs()])
def test_case_files_and_stage_layout(case):
    d = GOLDEN / case
    p = HBAOParams.from_json((d / "params.json").read_text())
    noise = read_exr(d / "noise.exr")
    assert sorted(noise) == ["G", "R"]
    want = np.zeros((1, 1, 2)) if p.noise == "none" else noise_texture(size=p.noise_size, seed=p.seed)
    np.testing.assert_array_equal(np.stack([noise["R"], noise["G"]], -1), want)
    st = read_stages(d / "stages")
    for name in ("positions", "normals", "radius_px", "steps", "rotation", "jitter", "sin_h", "sin_t", "a_max",
                 "wao", "ao", "raw_ao", "blurred_ao"):
        assert st[name] is not None, name
    H, W = st["ao"].shape
    N = p.directions
    assert st["positions"].shape == st["normals"].shape == (H, W, 3)
    for k in ("sin_h", "sin_t", "a_max", "wao"):
        assert st[k].shape == (H, W, N) and st[k].dtype == np.float64
        assert sorted(read_exr(d / "stages" / f"{k}.exr"))[:N] == [f"k{i:02d}" for i in range(N)]
    assert st["steps"].dtype == np.int64
    np.testing.assert_array_equal(st["raw_ao"], st["ao"])
    total = np.zeros((H, W))
    for k in range(N):  # in direction order, as the estimator sums (np.sum would sum pairwise)
        total += st["wao"][..., k]
    if getattr(p, "estimator", "horizon") == "ndotv":  # N6 of the N.V estimator (docs/algorithm.md)
        n = st["steps"].astype(np.float64)
        fg = n > 0
        mean = np.where(fg, total / (N * np.where(fg, n, 1)) / (1 - p.ndotv_bias), 0.0)
        want = np.where(fg, np.clip(1 - 2 * p.contrast * mean, 0, 1) ** p.power, 1.0)
        np.testing.assert_allclose(st["ao"], want, rtol=1e-12, atol=1e-15)
    elif p.contrast == 1.0:
        np.testing.assert_array_equal(st["ao"], np.clip(1 - total / N, 0, 1))
    else:  # step 8 with the SDK's contrast (the preset cases)
        np.testing.assert_array_equal(st["ao"], np.clip(1 - p.contrast * (total / N), 0, 1))
    assert st["blurred_ao"].shape == load_camera(d / "camera.json").camera.shape
    idx = json.loads((d / "stages" / "stages.json").read_text())
    assert all(e is None or e["exact"] for e in idx["stages"].values())


# ---------------------------------------------------------------------------------------------
# Regeneration
# ---------------------------------------------------------------------------------------------


def _values(path: Path):
    if path.suffix == ".json":
        return json.loads(path.read_text())
    ch = read_exr(path)
    base = sorted(n for n in ch if not n.startswith(("lo1.", "lo2.")))
    return {n: decode_channels(ch, [n]) for n in base}


def test_regeneration_matches_the_committed_files(manifest, fresh):
    out, m = fresh
    assert m["cases"] == manifest["cases"]
    assert set(m["files"]) == set(manifest["files"]), "regeneration writes a different set of files"
    differ = []
    for f, h in manifest["files"].items():
        if m["files"][f] == h:
            continue
        a, b = _values(GOLDEN / f), _values(out / f)
        if f.endswith(".json"):
            if f.endswith("stages.json"):  # only max_error / exact could differ on another platform
                ok = json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
            else:
                ok = a == b
            if not ok:
                differ.append(f"{f}: JSON differs")
            continue
        if sorted(a) != sorted(b):
            differ.append(f"{f}: channels {sorted(a)} vs {sorted(b)}")
            continue
        for n in a:
            x, y = a[n], b[n]
            if x.shape != y.shape or not np.array_equal(np.isnan(x), np.isnan(y)) or not np.allclose(
                    np.nan_to_num(x, nan=0), np.nan_to_num(y, nan=0), rtol=1e-12, atol=1e-12, equal_nan=True):
                err = np.nanmax(np.abs(x - y)) if x.shape == y.shape else "shape"
                differ.append(f"{f}, channel {n}: max difference {err}")
    assert not differ, ("data/golden disagrees with a fresh regeneration; if the change is intended run "
                        "`python scripts/make_golden.py`:\n  " + "\n  ".join(differ[:20]))


def test_regeneration_does_not_depend_on_the_commit_field(fresh, manifest):
    out, m = fresh
    keys = set(m) - {"commit", "made_with", "files"}
    assert {k: m[k] for k in keys} == {k: manifest[k] for k in keys}


def test_golden_reference_is_what_the_library_computes_now():
    """Recomputing one case from its files (the route `hbao-ref compare --recompute` takes) gives its stages."""
    d = GOLDEN / "01_persp_quadratic_b30_clamp_full_blur_given"
    st = Recompute.from_case(d).stages(workers=2)
    ref = read_stages(d / "stages")
    for k, v in ref.items():
        if v is not None:
            np.testing.assert_allclose(st[k], v, rtol=1e-12, atol=1e-12, err_msg=k)


# ---------------------------------------------------------------------------------------------
# The documented float32 tolerances hold on the golden cases (docs/tolerances.md)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", [p.name for p in case_dirs()])
def test_float32_run_is_within_the_documented_tolerance(case):
    d = GOLDEN / case
    rc = Recompute.from_case(d)
    cam = load_camera(rc.camera).camera
    depth = read_depth(rc.depth, camera=cam)
    normals = None if rc.normals is None else read_normals(rc.normals, depth=depth, camera=cam)
    params = HBAOParams.from_json(Path(rc.params).read_text())
    blur = None if rc.blur is None else BlurParams.from_json(Path(rc.blur).read_text())
    ao32, st32 = render(depth, cam, params, normals=normals, blur=blur, resolution=rc.resolution,
                        dtype=np.float32, return_stages=True)
    ref = d / "stages"
    # docs/tolerances.md: raw AO 1e-3 except for snapping flips (at most 1 % of pixels, 0.2 over all);
    # final AO 1e-3 with the same allowance.
    raw = compare(st32["raw_ao"], ref / "raw_ao.exr", tolerance=1e-3, max_fraction=0.01)
    assert raw.passed and raw.max_abs < 0.2 and raw.rmse < 1e-2, raw.format()
    fin = compare(ao32, ref / "blurred_ao.exr", tolerance=1e-3, max_fraction=0.01)
    assert fin.passed and fin.max_abs < 0.2, fin.format()


# ---------------------------------------------------------------------------------------------
# Stage dumps (hbao_ref.stages_io)
# ---------------------------------------------------------------------------------------------


def test_split_float64_is_exact_in_its_range():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(20000) * 10.0 ** rng.integers(-28, 37, 20000)
    x = x[(np.abs(x) >= 2.0**-97) & (np.abs(x) < 3.4e38)]
    x = np.concatenate([x, [0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, 2.0**-97, -(2.0**-97), 3.3e38]])
    hi, lo1, lo2, exact, err = split_float64(x)
    assert exact and err == 0.0
    assert hi.dtype == lo1.dtype == lo2.dtype == np.float32
    np.testing.assert_array_equal(join_float64(hi, lo1, lo2).view(np.int64), x.view(np.int64))  # bit for bit
    # two terms would not be exact
    assert not np.array_equal(join_float64(hi, lo1), x, equal_nan=True)


def test_split_float64_reports_values_out_of_range():
    _, _, _, exact, err = split_float64(np.array([1.0, 1e-40 + 1e-55]))
    assert not exact and 0 < err < 1e-44
    _, _, _, exact, err = split_float64(np.array([1e39]))
    assert not exact and err == math.inf


def test_write_read_stages_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    depth = 3 + rng.random((9, 11))
    depth[0, :3] = np.inf
    cam = Camera.perspective(60, 11, 9)
    ao, st = hbao(depth, cam, HBAOParams(directions=3, steps=3, radius=0.8), return_stages=True)
    st["extra_none"] = None
    st["half_thing"] = np.arange(99, dtype=np.float32).reshape(9, 11)
    st["positions"][4, 5, 1] = -0.0
    write_stages(tmp_path / "dump", st, meta={"inf": math.inf, "note": "x"})
    back, meta = read_stages(tmp_path / "dump", with_meta=True)
    assert list(back) == list(st)
    assert back["extra_none"] is None and meta == {"inf": "inf", "note": "x"}
    for k, v in st.items():
        if v is None:
            continue
        assert back[k].dtype == v.dtype and back[k].shape == v.shape, k
        assert np.array_equal(back[k], v, equal_nan=True), k
    assert np.signbit(back["positions"][4, 5, 1])
    ch = read_exr(tmp_path / "dump" / "sin_h.exr")
    assert sorted(n for n in ch if "." not in n) == ["k00", "k01", "k02"]
    assert {"lo1.k00", "lo2.k02"} <= set(ch)
    assert sorted(read_exr(tmp_path / "dump" / "half_thing.exr")) == ["Y"]  # float32: no residuals
    assert sorted(n for n in read_exr(tmp_path / "dump" / "normals.exr") if "." not in n) == ["X", "Y", "Z"]
    np.testing.assert_array_equal(read_stage(tmp_path / "dump", "wao"), st["wao"])
    idx = json.loads((tmp_path / "dump" / "stages.json").read_text())
    assert idx["stages"]["wao"]["layout"] == "per_direction" and idx["stages"]["wao"]["step"] == STAGE_DOCS["wao"][2]
    assert idx["stages"]["normals"]["layout"] == "vector" and idx["stages"]["steps"]["dtype"] == "int64"


def test_per_direction_stage_with_three_directions_is_not_a_vector(tmp_path):
    a = np.random.default_rng(1).random((4, 5, 3))
    write_stages(tmp_path / "d", {"wao": a, "positions": a})
    assert sorted(n for n in read_exr(tmp_path / "d" / "wao.exr") if "." not in n) == ["k00", "k01", "k02"]
    assert sorted(n for n in read_exr(tmp_path / "d" / "positions.exr") if "." not in n) == ["X", "Y", "Z"]


def test_stage_dump_bad_input(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        write_stages(tmp_path / "no" / "such", {"ao": np.ones((2, 2))})
    with pytest.raises(InputError, match="must be"):
        write_stages(tmp_path / "d", {"ao": np.ones(3)})
    assert not (tmp_path / "d").exists()  # validated before anything is created
    with pytest.raises(InputError, match="non-empty"):
        write_stages(tmp_path / "d", {})
    with pytest.raises(InputError, match="no such directory"):
        read_stages(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="stages.json"):
        read_stages(tmp_path / "empty")
    write_stages(tmp_path / "ok", {"ao": np.ones((2, 2))})
    (tmp_path / "ok" / "ao.exr").unlink()
    with pytest.raises(InputError, match="no such file"):
        read_stages(tmp_path / "ok")
