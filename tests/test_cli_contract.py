"""The command line's exit contract (issue 14, "One exit contract"; docs/stability.md).

Bad input exits 2 with one line on standard error naming the option, parameter or file, and no
traceback; exit 1 is compare's "beyond tolerance" only, so a crash exits 3, never 1. The listed
cases of the issue run as real subprocesses (``python -m hbao_ref``); the sweep over every numeric
option runs ``main()`` in-process (warnings are errors in this suite, so a NumPy warning there
would surface as exit 3 and fail) to keep the run short.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from hbao_ref import cli
from hbao_ref.cli import main

DATA = Path(__file__).resolve().parent.parent / "data"


@pytest.fixture(scope="module")
def small_depth(tmp_path_factory):
    """A 64x48 depth EXR: the bundled bunny's depth, every 5th pixel (foreground and background)."""
    with OpenEXR.File(str(DATA / "bunny" / "depth.exr"), separate_channels=True) as f:
        chans = f.parts[0].channels
        name = next(n for n in chans if n in ("Z", "Y", "depth.Z", "R", "depth"))
        d = np.asarray(chans[name].pixels)[::5, ::5][:48, :64].astype(np.float32)
    path = tmp_path_factory.mktemp("depth") / "d.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Z": d}).write(str(path))
    return path


def _run(args, cwd):
    return subprocess.run([sys.executable, "-m", "hbao_ref", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def _assert_bad(r, *names, out=None):
    err = r.stderr
    assert r.returncode == 2, (r.returncode, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in names:
        assert n in lines[0], (n, err)
    assert r.stdout == ""
    if out is not None:
        assert not Path(out).exists()


# The cases listed in issue 14, each as it was reported (591ea6f: exit 1 with a traceback, an
# 18-line usage block, or exit 0 with a wrong answer or a run past 60 s).
ISSUE_CASES = [
    (["--fovy", "5e-324"], ["fovy_deg"]),  # ZeroDivisionError in Camera.perspective
    (["--ortho-height", "5e-324"], ["view_height"]),
    (["--fovy", "50", "--blur-radius", "1e20"], ["radius_px"]),
    (["--fovy", "50", "--blur-radius", "100000000000000000000"], ["radius_px"]),  # TypeError in np.pad
    (["--fovy", "50", "--blur-radius", "1000000"], ["radius_px"]),  # ran past 60 s
    (["--fovy", "50", "--sigma-spatial", "1e-200", "--exact-blur"], ["sigma_spatial"]),  # ZeroDivisionError
    (["--fovy", "50", "--sigma-spatial", "1e-200"], ["sigma_spatial"]),  # warnings, AO 1.0 everywhere
    (["--fovy", "50", "--steps", "1e20"], ["steps"]),
    (["--fovy", "50", "--steps", "1000000"], ["steps"]),
    (["--fovy", "50", "--directions", "1e20"], ["directions"]),
    (["--fovy", "50", "--noise-size", "100000"], ["noise_size"]),  # "not enough memory", unnamed
    (["--fovy", "50", "--bogus"], ["unrecognized", "--bogus"]),  # an 18-line usage block
    (["--fovy", "50", "--steps", "2.5"], ["--steps"]),
    (["--fovy", "50", "--falloff", "cubic"], ["--falloff"]),
]


@pytest.mark.parametrize("args,names", ISSUE_CASES, ids=[" ".join(a) for a, _ in ISSUE_CASES])
def test_issue_cases_exit_2_with_one_line(tmp_path, small_depth, args, names):
    out = tmp_path / "o.exr"
    r = _run(["ao", "--depth", str(small_depth), "-o", str(out), "--quiet", *args], tmp_path)
    _assert_bad(r, *names, out=out)


JSON_CASES = [
    ("--params", {"radius": "0.5"}, ["radius", "p.json"]),  # a string was accepted
    ("--params", {"directions": 1e300}, ["directions"]),  # accepted, ran on
    ("--params", {"steps": 6.5}, ["steps"]),
    ("--params", {"seed": True}, ["seed"]),
    ("--params", {"falloff": 1}, ["falloff"]),
    ("--params", {"background_depth": "1e300"}, ["background_depth"]),
    ("--params", {"noise_size": 10**400}, ["p.json", "401 digits"]),  # refused by the JSON reader, naming the file
    ("--blur-params", {"radius_px": "3"}, ["radius_px", "p.json"]),
    ("--blur-params", {"separable": "false"}, ["separable"]),
    ("--blur-params", {"sigma_spatial": 1e-200}, ["sigma_spatial"]),
]


@pytest.mark.parametrize("opt,obj,names", JSON_CASES, ids=[json.dumps(o) for _, o, _ in JSON_CASES])
def test_json_parameters_must_have_their_json_types(tmp_path, small_depth, opt, obj, names):
    (tmp_path / "p.json").write_text(json.dumps(obj))
    out = tmp_path / "o.exr"
    r = _run(["ao", "--depth", str(small_depth), "--fovy", "50", "-o", str(out), "--quiet", opt, "p.json"], tmp_path)
    _assert_bad(r, *names, out=out)


def test_json_inf_is_read_back_where_inf_is_valid(tmp_path, small_depth):
    # to_json writes infinity as "inf" (JSON has none): that string, and only there, is a number.
    (tmp_path / "p.json").write_text(json.dumps({"background_depth": "inf", "radius": 0.3}))
    (tmp_path / "b.json").write_text(json.dumps({"sigma_range": "inf"}))
    r = _run(["ao", "--depth", str(small_depth), "--fovy", "50", "-o", "o.exr", "--quiet", "--params", "p.json",
              "--blur-params", "b.json"], tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_argparse_errors_are_one_line_and_exit_2(tmp_path):
    for args in (["ao"], ["nosuchcommand"], [], ["demo", "--scene", "teapot"], ["ao", "--depth"],
                 ["compare"], ["demo", "--steps", "x"]):
        r = _run(args, tmp_path)
        _assert_bad(r)
        assert r.stderr.startswith("hbao-ref"), r.stderr


def test_help_and_version_still_exit_0(tmp_path):
    for args in (["--help"], ["ao", "--help"], ["--version"]):
        r = _run(args, tmp_path)
        assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "3 internal error" in _run(["--help"], tmp_path).stdout


def test_an_internal_error_exits_3_never_1(tmp_path, monkeypatch, capsys):
    # A real crash of the code under it (not bad input): deeply nested JSON makes Python's decoder
    # raise RecursionError (591ea6f: exit 1 and a traceback). Whoever catches it as bad input later
    # makes it 2; it must never be 1.
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    r = _run(["demo", "-o", str(tmp_path / "o"), "--quiet", "--params", "deep.json"], tmp_path)
    assert r.returncode in (2, 3), r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    # Any exception that escapes a command: exit 3, one line naming it.
    def boom(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(cli, "cmd_demo", boom)
    assert main(["demo", "-o", str(tmp_path / "o2"), "--quiet"]) == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "ZeroDivisionError" in err and "internal error" in err


# Every numeric option of `ao`, with the values a hostile user tries first.
NUMERIC = {
    "--radius": "radius", "--directions": "directions", "--steps": "steps", "--bias": "angle_bias_deg",
    "--max-radius-px": "max_radius_px", "--noise-size": "noise_size", "--seed": "seed",
    "--background-depth": "background_depth", "--blur-radius": "radius_px", "--sigma-spatial": "sigma_spatial",
    "--sigma-range": "sigma_range", "--fovy": "fovy_deg", "--ortho-height": "view_height", "--workers": "workers",
    "--normal-power": "normal_power",
}
EXTREMES = ["5e-324", "1e-200", "0.5", "1e20", "1e300", "inf", "-inf", "nan", "-1", "0", str(10**30), "4097"]


@pytest.mark.parametrize("opt", list(NUMERIC))
def test_every_numeric_option_gives_a_result_or_exit_2_naming_it(tmp_path, small_depth, capsys, opt):
    name = NUMERIC[opt]
    for value in EXTREMES:
        out = tmp_path / "o.exr"
        cam = [] if opt in ("--fovy", "--ortho-height") else ["--fovy", "50"]
        extra = ["--float32"] if value == "1e300" else []  # also the cast of every value to float32
        with np.errstate(all="raise"):  # the library must not depend on the caller's error state
            rc = main(["ao", "--depth", str(small_depth), *cam, "-o", str(out), "--quiet", f"{opt}={value}",
                       *extra])
        err = capsys.readouterr().err
        assert rc in (0, 2), (opt, value, rc, err)
        if rc == 2:
            assert len(err.strip().splitlines()) == 1, (opt, value, err)
            assert name in err or opt in err, (opt, value, err)
            assert not out.exists()
        else:
            assert err == "", (opt, value, err)
            with OpenEXR.File(str(out), separate_channels=True) as f:
                ao = np.asarray(f.parts[0].channels["Y"].pixels)
            assert ao.shape == (48, 64) and np.all((ao >= 0) & (ao <= 1)), (opt, value)
            out.unlink()


def test_float32_background_depth_beyond_float32_range_is_silent_and_means_no_threshold(tmp_path, small_depth):
    # 591ea6f: "RuntimeWarning: overflow encountered in cast". 1e300 is beyond float32, so no finite
    # float32 depth reaches it: the same AO as the default (inf), bit for bit.
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    r = _run(["ao", "--depth", str(small_depth), "--fovy", "50", "--float32", "--background-depth", "1e300",
              "-o", str(a), "--quiet"], tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert _run(["ao", "--depth", str(small_depth), "--fovy", "50", "--float32", "-o", str(b), "--quiet"],
                tmp_path).returncode == 0
    assert a.read_bytes() == b.read_bytes()


def test_steps_beyond_the_radius_give_the_small_run_bit_for_bit(tmp_path, small_depth):
    # --max-radius-px 6: no pixel takes more than 6 samples, so any steps >= 6 is the same run
    # (591ea6f: the same output, 100x the time for 1e6; the cap is tested in test_params_contract).
    outs = []
    for steps in ("6", "4096"):
        o = tmp_path / f"s{steps}.exr"
        r = _run(["ao", "--depth", str(small_depth), "--fovy", "50", "--max-radius-px", "6", "--steps", steps,
                  "-o", str(o), "--quiet"], tmp_path)
        assert r.returncode == 0, r.stderr
        outs.append(o.read_bytes())
    assert outs[0] == outs[1]


# Issue 19's sample placement and the "low_bias" preset on the command line (ao, demo and batch share them).
PLACEMENT_BAD = [
    (["--spacing-power", "5"], ["--spacing-power", "spacing_power"]),  # beyond [0.25, 4]
    (["--spacing-power", "nan"], ["--spacing-power", "spacing_power"]),
    (["--mip-footprint", "0"], ["--mip-footprint", "mip_footprint"]),  # (0, 4]
    (["--depth-mip", "nearest", "--mip-footprint", "4.5"], ["--mip-footprint", "mip_footprint"]),
    (["--jitter", "sobol"], ["--jitter"]),
    (["--depth-mip", "max"], ["--depth-mip"]),
    (["--spacing-power", "x"], ["--spacing-power"]),
    (["--snapping", "step", "--spacing-power", "2"], ["--spacing-power", "snapping"]),  # needs snapping=sample
    (["--preset", "dx11", "--jitter", "direction"], ["--jitter", "snapping"]),  # the SDK snaps the step
    (["--preset", "low_bias", "--spacing-power", "0.1"], ["--spacing-power"]),
    (["--preset", "low-bias"], ["--preset", "low_bias"]),  # the choices are listed
    # the blur's options name their flag the same way (cli._flag_error)
    (["--blur-radius", "-1"], ["--blur-radius", "radius_px"]),
    (["--sigma-range", "0"], ["--sigma-range", "sigma_range"]),
    (["--sigma-spatial", "0.01"], ["--sigma-spatial", "sigma_spatial"]),
    (["--normal-power", "-1"], ["--normal-power", "normal_power"]),
]


@pytest.mark.parametrize("args,names", PLACEMENT_BAD, ids=[" ".join(a) for a, _ in PLACEMENT_BAD])
def test_placement_flags_exit_2_naming_the_flag(tmp_path, small_depth, capsys, args, names):
    out = tmp_path / "o.exr"
    rc = main(["ao", "--depth", str(small_depth), "--fovy", "50", "-o", str(out), "--quiet", *args])
    err = capsys.readouterr().err
    assert rc == 2, (rc, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in err, (n, err)
    assert not out.exists()


def test_placement_flags_and_the_low_bias_preset_give_the_api_result(tmp_path, small_depth):
    """Each flag reaches HBAOParams: the AO file equals ``render`` with those fields set (float32 as written),
    and differs from the default's (so a flag that were dropped would fail)."""
    from hbao_ref import Camera, HBAOParams, render
    from hbao_ref.io import read_depth

    cam = Camera.perspective(50.0, 64, 48)
    depth = read_depth(str(small_depth), camera=cam, encoding="linear")

    def cli_ao(*args):
        out = tmp_path / "o.exr"
        assert main(["ao", "--depth", str(small_depth), "--fovy", "50", "-o", str(out), "--quiet", "--no-blur",
                     "--radius", "2", *args]) == 0
        with OpenEXR.File(str(out), separate_channels=True) as f:
            ao = np.asarray(f.parts[0].channels["Y"].pixels)
        out.unlink()
        return ao

    default = cli_ao()
    assert np.array_equal(default, render(depth, cam, HBAOParams(radius=2.0), blur=None).astype(np.float32))
    cases = [
        (["--spacing-power", "1.75"], HBAOParams(radius=2.0, spacing_power=1.75)),
        (["--jitter", "step"], HBAOParams(radius=2.0, jitter="step")),
        (["--depth-mip", "nearest", "--mip-footprint", "0.5"],
         HBAOParams(radius=2.0, depth_mip="nearest", mip_footprint=0.5)),
        (["--preset", "low_bias"], HBAOParams.preset("low_bias", radius=2.0)),
        (["--preset", "low_bias", "--spacing-power", "2", "--jitter", "direction"],
         HBAOParams.preset("low_bias", radius=2.0, spacing_power=2.0, jitter="direction")),
    ]
    for args, p in cases:
        ao = cli_ao(*args)
        assert np.array_equal(ao, render(depth, cam, p, blur=None).astype(np.float32)), args
        assert not np.array_equal(ao, default), args
    # --mip-footprint alone changes nothing (it scales --depth-mip's footprint only)
    assert np.array_equal(cli_ao("--mip-footprint", "0.5"), default)
