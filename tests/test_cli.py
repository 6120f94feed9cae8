"""The hbao-ref command line on the bundled scenes, and every bad-input case (exit 2, no file left)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from hbao_ref.cli import main

DATA = Path(__file__).resolve().parent.parent / "data"


def read_y(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = f.parts[0].channels
        assert list(ch) == ["Y"]
        return np.asarray(ch["Y"].pixels)


def read_png(path):
    import imageio.v3 as iio

    return iio.imread(path, plugin="pillow")


@pytest.mark.parametrize("scene", ["bunny", "dragon", "armadillo"])
def test_ao_on_bundled_scene(tmp_path, scene):
    d = DATA / scene
    out, png = tmp_path / "ao.exr", tmp_path / "ao.png"
    rc = main(["ao", "--depth", str(d / "depth.exr"), "--normals", str(d / "normals.exr"), "--camera",
               str(d / "camera.json"), "--radius", "0.25", "-o", str(out), "--png", str(png), "--quiet"])
    assert rc == 0
    ao = read_y(out)
    assert ao.shape == (240, 320) and ao.dtype == np.float32
    assert np.all((ao >= 0) & (ao <= 1)) and ao.min() < 0.9  # the scene has contact occlusion
    p = read_png(png)
    assert p.shape == (240, 320) and p.dtype == np.uint8
    np.testing.assert_allclose(p / 255.0, ao, atol=0.5 / 255 + 1e-6)


def test_blender_multilayer_finds_its_own_normals(tmp_path):
    d = DATA / "blender"
    out = tmp_path / "ao.exr"
    rc = main(["ao", "--depth", str(d / "render.exr"), "--camera", str(d / "camera.json"), "--radius", "0.25",
               "-o", str(out), "--quiet", "--dump-stages", str(tmp_path / "st")])
    assert rc == 0
    ao = read_y(out)
    # Same as reading the normals explicitly as world-space normals.
    out2 = tmp_path / "ao2.exr"
    assert main(["ao", "--depth", str(d / "render.exr") + ":ViewLayer.Depth.Z", "--normals",
                 str(d / "render.exr") + ":ViewLayer.Normal", "--normal-encoding", "world", "--camera",
                 str(d / "camera.json"), "--radius", "0.25", "-o", str(out2), "--quiet"]) == 0
    np.testing.assert_array_equal(read_y(out2), ao)
    # And different from ignoring them (reconstructed normals).
    out3 = tmp_path / "ao3.exr"
    assert main(["ao", "--depth", str(d / "render.exr"), "--camera", str(d / "camera.json"), "--radius", "0.25",
                 "--no-normals", "-o", str(out3), "--quiet"]) == 0
    assert not np.array_equal(read_y(out3), ao)
    assert (tmp_path / "st").is_dir()


def test_demo_writes_exr_and_png(tmp_path):
    rc = main(["demo", "--scene", "bunny", "-o", str(tmp_path / "o"), "--quiet"])
    assert rc == 0
    assert read_y(tmp_path / "o" / "bunny_ao.exr").shape == (240, 320)
    assert read_png(tmp_path / "o" / "bunny_ao.png").shape == (240, 320)
    assert main(["demo", "--scene", "synthetic", "-o", str(tmp_path / "s"), "--quiet", "--resolution", "half"]) == 0
    assert read_y(tmp_path / "s" / "synthetic_ao.exr").shape == (480, 640)


def test_demo_png_shows_the_sdk_display_contrast(tmp_path, capsys):
    """The demo's PNG is clamp(1 - K (1 - A)) of its EXR, K = 1.4 / (1 - sin bias) (docs/io.md); the EXR is A."""
    import math

    from hbao_ref.cli import DEMO_SCENE, _demo_radius

    assert DEMO_SCENE == "bunny" and _demo_radius("bunny_1600") == 0.1 and _demo_radius("bunny") == 0.25
    assert main(["demo", "--scene", "bunny", "-o", str(tmp_path / "a"), "--resolution", "half", "--bias", "30"]) == 0
    assert "clamp(1 - 2.8 (1 - A), 0, 1)" in capsys.readouterr().out
    a, p = read_y(tmp_path / "a" / "bunny_ao.exr"), read_png(tmp_path / "a" / "bunny_ao.png")
    k = 1.4 / (1 - math.sin(math.radians(30)))
    # The PNG is made from the float64 AO, the EXR holds it as float32: rounding to 8 bits may land on
    # the other side of a half step at a few pixels, never by more than one step.
    off = np.abs(p - np.rint(255 * np.clip(1 - k * (1 - a.astype(np.float64)), 0, 1)))
    assert off.max() <= 1 and (off > 0).mean() < 1e-3, (off.max(), (off > 0).mean())
    assert (p < 128).mean() > 5 * (np.rint(255 * a) < 128).mean()  # darker than A itself
    assert main(["demo", "--scene", "bunny", "-o", str(tmp_path / "b"), "--resolution", "half", "--quiet",
                 "--bias", "0", "--png-contrast", "1"]) == 0
    a, p = read_y(tmp_path / "b" / "bunny_ao.exr"), read_png(tmp_path / "b" / "bunny_ao.png")
    np.testing.assert_allclose(p / 255.0, a, atol=0.5 / 255 + 1e-6)
    assert main(["demo", "--scene", "bunny", "-o", str(tmp_path / "c"), "--png-contrast", "0"]) == 2
    assert "--png-contrast" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_python_m_and_help_of_every_subcommand():
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "hbao_ref", "--help"], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and "ao" in r.stdout and "demo" in r.stdout and "compare" in r.stdout
    for sub, words in [("ao", ["--depth", "--camera", "--radius", "--bias", "--blur-radius", "--resolution",
                               "--png", "--dump-stages", "--quiet"]),
                       ("demo", ["--scene", "--outdir"]), ("compare", ["--tolerance"])]:
        r = subprocess.run([sys.executable, "-m", "hbao_ref", sub, "--help"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        for w in words:
            assert w in r.stdout, (sub, w)


def _bad(tmp_path, capsys, argv, expect):
    out = tmp_path / "out.exr"
    png = tmp_path / "out.png"
    rc = main(argv + ["-o", str(out), "--png", str(png), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    for e in expect:
        assert e in err, (e, err)
    assert not out.exists() and not png.exists()
    # nothing else was written: no output, no temporary file
    assert {p.name for p in tmp_path.iterdir()} <= BAD_INPUTS


BAD_INPUTS = {"trunc.exr", "empty.exr", "small.exr", "nocam.json", "noexr.exr", "nochan.exr"}


def test_bad_inputs_exit_2_and_leave_nothing(tmp_path, capsys):
    d = DATA / "bunny"
    cam = str(d / "camera.json")
    depth = str(d / "depth.exr")
    # missing file
    _bad(tmp_path, capsys, ["ao", "--depth", str(tmp_path / "missing.exr"), "--camera", cam], ["missing.exr"])
    # truncated EXR
    raw = (d / "depth.exr").read_bytes()
    (tmp_path / "trunc.exr").write_bytes(raw[: len(raw) // 2])
    _bad(tmp_path, capsys, ["ao", "--depth", str(tmp_path / "trunc.exr"), "--camera", cam], ["trunc.exr"])
    # empty file, non-EXR file
    (tmp_path / "empty.exr").write_bytes(b"")
    _bad(tmp_path, capsys, ["ao", "--depth", str(tmp_path / "empty.exr"), "--camera", cam], ["empty.exr"])
    (tmp_path / "noexr.exr").write_text("hello")
    _bad(tmp_path, capsys, ["ao", "--depth", str(tmp_path / "noexr.exr"), "--camera", cam], ["noexr.exr"])
    # missing channel
    _bad(tmp_path, capsys, ["ao", "--depth", depth + ":ViewLayer.Depth.Z", "--camera", cam], ["ViewLayer.Depth.Z"])
    # an EXR with no usable channel
    def hdr():  # OpenEXR.File fills in the header it is given: a new one per file
        return {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

    OpenEXR.File(hdr(), {"foo": np.ones((4, 4), np.float32)}).write(str(tmp_path / "nochan.exr"))
    _bad(tmp_path, capsys, ["ao", "--depth", str(tmp_path / "nochan.exr"), "--fovy", "50"], ["nochan.exr"])
    # depth and normals of different sizes
    OpenEXR.File(hdr(), {"N.X": np.zeros((10, 12), np.float32), "N.Y": np.zeros((10, 12), np.float32),
                       "N.Z": np.ones((10, 12), np.float32)}).write(str(tmp_path / "small.exr"))
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--normals", str(tmp_path / "small.exr"), "--camera", cam],
         ["small.exr"])
    # camera file missing a field
    (tmp_path / "nocam.json").write_text(json.dumps({"width": 320, "fovy_deg": 50}))
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", str(tmp_path / "nocam.json")], ["height"])
    # camera size differs from the image
    c = json.loads(Path(cam).read_text())
    c.update(width=300)
    c.pop("projection", None)
    (tmp_path / "nocam.json").write_text(json.dumps(c))
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", str(tmp_path / "nocam.json")], ["300"])
    # nonsense parameters
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", cam, "--radius", "-1"], ["radius"])
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", cam, "--bias", "95"], ["angle_bias_deg"])
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", cam, "--directions", "0"], ["directions"])
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--camera", cam, "--sigma-range", "0"], ["sigma_range"])
    _bad(tmp_path, capsys, ["ao", "--depth", depth, "--fovy", "0"], ["fovy"])


def test_output_directory_must_exist(tmp_path, capsys):
    d = DATA / "bunny"
    rc = main(["ao", "--depth", str(d / "depth.exr"), "--camera", str(d / "camera.json"), "-o",
               str(tmp_path / "no" / "such" / "dir.exr"), "--quiet"])
    assert rc == 2 and "directory" in capsys.readouterr().err


def test_world_space_normals_give_the_same_ao_as_eye_space(tmp_path):
    from hbao_ref.io import load_camera, read_normals, write_exr

    d = DATA / "bunny"
    cf = load_camera(d / "camera.json")
    assert cf.camera_to_world is not None
    depth_spec = str(d / "depth.exr")
    from hbao_ref.io import read_depth

    depth = read_depth(depth_spec, camera=cf.camera)
    n_eye = read_normals(d / "normals.exr", depth=depth, camera=cf.camera)
    R = np.asarray(cf.camera_to_world)[:3, :3]
    n_world = n_eye @ R.T  # world = R eye (column vectors)
    write_exr(tmp_path / "nw.exr", {"N.X": n_world[..., 0], "N.Y": n_world[..., 1], "N.Z": n_world[..., 2]})
    common = ["--depth", depth_spec, "--camera", str(d / "camera.json"), "--radius", "0.25", "--quiet"]
    assert main(["ao", *common, "--normals", str(d / "normals.exr"), "-o", str(tmp_path / "eye.exr")]) == 0
    assert main(["ao", *common, "--normals", str(tmp_path / "nw.exr"), "--normal-encoding", "world",
                 "-o", str(tmp_path / "world.exr")]) == 0
    a, b = read_y(tmp_path / "eye.exr"), read_y(tmp_path / "world.exr")
    # float32 storage of the rotated normals changes them by ~1e-7; AO moves by far less than 1e-4
    assert np.max(np.abs(a - b)) < 1e-4
    # and treating the world-space normals as eye-space ones is visibly wrong
    assert main(["ao", *common, "--normals", str(tmp_path / "nw.exr"), "-o", str(tmp_path / "wrong.exr")]) == 0
    assert np.max(np.abs(read_y(tmp_path / "wrong.exr") - a)) > 0.05


def test_summary_mean_is_over_the_foreground_of_background_depth(tmp_path, capsys):
    """The printed mean accessibility is over the pixels in front of --background-depth (the params'
    foreground rule), computed here from the depth file and the written EXR."""
    from hbao_ref.io import read_depth, load_camera

    d = DATA / "bunny"
    cam = load_camera(d / "camera.json").camera
    depth = read_depth(d / "depth.exr", camera=cam)
    bd = float(np.median(depth[np.isfinite(depth)]))
    out = tmp_path / "ao.exr"
    assert main(["ao", "--depth", str(d / "depth.exr"), "--camera", str(d / "camera.json"), "--radius", "0.25",
                 "--background-depth", str(bd), "-o", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    ao = read_y(out).astype(np.float64)
    fg = np.isfinite(depth) & (depth > 0) & (depth < bd)
    assert 0 < fg.sum() < np.isfinite(depth).sum()  # the threshold cuts real pixels
    assert f"mean accessibility {ao[fg].mean():.4f} over {int(fg.sum())} foreground px" in line, line


def test_cli_functions_moved_out_of_the_library_warn_where_they_went():
    import warnings

    import hbao_ref.batch
    import hbao_ref.cli
    import hbao_ref.comparison

    for mod, name in [(hbao_ref.comparison, "add_compare_arguments"), (hbao_ref.comparison, "run_compare"),
                      (hbao_ref.batch, "add_batch_arguments"), (hbao_ref.batch, "cmd_batch")]:
        with pytest.warns(DeprecationWarning, match=f"hbao_ref.cli.{name}"):
            fn = getattr(mod, name)
        assert fn is getattr(hbao_ref.cli, name)
        assert name not in mod.__all__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError):
            hbao_ref.batch.no_such_name  # noqa: B018


def test_no_library_module_imports_the_cli():
    """The command line is the top layer: no module of the library imports it, in any form (a
    function's own imports included), except the deprecation shims (hbao_ref._compat) and
    ``python -m hbao_ref`` (__main__)."""
    import ast

    src = Path(__file__).resolve().parent.parent / "src" / "hbao_ref"
    bad = []
    for f in sorted(src.rglob("*.py")):
        rel = f.relative_to(src).as_posix()
        if rel.startswith("cli/") or rel in ("_compat.py", "__main__.py"):
            continue
        pkg = ["hbao_ref", *rel[:-3].split("/")[:-1]]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = pkg[: len(pkg) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod] + [f"{mod}.{a.name}" for a in node.names]
            bad += [f"{rel}:{node.lineno} {n}" for n in names if n == "hbao_ref.cli" or n.startswith("hbao_ref.cli.")]
    assert not bad, bad
    # the check can fail: the old layout's import is seen
    tree = ast.parse("from .cli import cmd_ao\n")
    node = tree.body[0]
    assert ".".join(["hbao_ref"] + [node.module]) == "hbao_ref.cli"
