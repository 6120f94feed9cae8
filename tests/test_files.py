"""The file contract (issue 14, docs/stability.md "The file contract"): never destroy a user's file.

Every case runs the real command line (``python -m hbao_ref``) in a subprocess on real EXR files
written by the official OpenEXR bindings, and checks the exit status, the one-line message and the
bytes of every file afterwards. Each one failed on 591ea6f. Tests that need root (device nodes)
skip with the reason when not root; the rest use tricks that work for any user (a FIFO, a regular
file used as a directory, a user+mount namespace for a read-only bind mount).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

import hbao_ref.io as hio

ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0
H, W = 24, 32


def run(*argv, cwd=None, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "hbao_ref", *map(str, argv)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300, **kw)


def one_line_error(r, *needles):
    """Exit 2, exactly one line on stderr (no traceback, no library chatter) holding every needle."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])
    return lines[0]


TMP_PREFIX = ".hbao-ref-tmp-"  # the documented name of every temporary (docs/stability.md)


def temporaries(*dirs):
    return sorted(n for d in dirs for n in os.listdir(d) if n.startswith(TMP_PREFIX))


def snapshot(*paths):
    return {str(p): Path(p).read_bytes() for p in paths}


@pytest.fixture
def scene(tmp_path):
    """A depth EXR, a camera file, and an old output of each kind (bytes known)."""
    rng = np.random.default_rng(14)
    depth = tmp_path / "depth.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Z": rng.uniform(1.0, 3.0, (H, W)).astype(np.float32)}).write(str(depth))
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"width": W, "height": H, "fovy_deg": 60}))
    old_exr, old_png = tmp_path / "old.exr", tmp_path / "old.png"
    old_exr.write_bytes(b"old exr output")
    old_png.write_bytes(b"old png output")
    return tmp_path, depth, cam, old_exr, old_png


def ao(depth, cam, *more, **kw):
    return run("ao", "--depth", depth, "--camera", cam, "--quiet", *more, **kw)


def read_y(path):
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return np.asarray(f.parts[0].channels["Y"].pixels)


# ----------------------------------------------------------------------------- outputs equal to inputs

@pytest.mark.parametrize("case", ["o=depth", "o=camera", "png=depth", "png=o", "o=symlink-to-depth",
                                  "o=hardlink-to-depth", "dump=dir-of-depth", "o=params"])
def test_an_output_that_is_an_input_or_another_output_is_refused(scene, case):
    d, depth, cam, old_exr, old_png = scene
    params = d / "params.json"
    params.write_text('{"radius": 0.5}')
    (d / "link.exr").symlink_to(depth)
    os.link(depth, d / "hard.exr")
    args = {"o=depth": ["-o", depth], "o=camera": ["-o", cam], "png=depth": ["-o", old_exr, "--png", depth],
            "png=o": ["-o", old_exr, "--png", old_exr], "o=symlink-to-depth": ["-o", d / "link.exr"],
            "o=hardlink-to-depth": ["-o", d / "hard.exr"], "dump=dir-of-depth": ["-o", old_exr, "--dump-stages", d],
            "o=params": ["-o", params, "--params", params]}[case]
    before = snapshot(depth, cam, old_exr, old_png, params)
    r = ao(depth, cam, *args)
    one_line_error(r, "cannot write")
    assert snapshot(depth, cam, old_exr, old_png, params) == before
    assert (d / "link.exr").is_symlink()
    assert temporaries(d) == []


@pytest.mark.parametrize("opt", ["--heatmap", "--json"])
@pytest.mark.parametrize("target", ["candidate", "reference", "mask"])
def test_compare_reports_never_overwrite_an_input(scene, opt, target):
    d, depth, cam, old_exr, _ = scene
    cand, ref, mask = d / "cand.exr", d / "ref.exr", d / "mask.exr"
    for p, v in ((cand, 0.5), (ref, 0.5), (mask, 1.0)):
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.full((H, W), v, np.float32)}).write(str(p))
    before = snapshot(cand, ref, mask)
    r = run("compare", cand, ref, "--mask", mask, opt, {"candidate": cand, "reference": ref, "mask": mask}[target])
    one_line_error(r, "refusing to overwrite an input", opt)
    assert snapshot(cand, ref, mask) == before


def test_compare_heatmap_and_json_may_not_be_the_same_file_and_are_all_or_nothing(scene):
    d, *_ = scene
    cand, ref = d / "cand.exr", d / "ref.exr"
    for p, v in ((cand, 0.5), (ref, 0.6)):
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.full((H, W), v, np.float32)}).write(str(p))
    one_line_error(run("compare", cand, ref, "--heatmap", d / "r.png", "--json", d / "r.png"), "same file")
    assert not (d / "r.png").exists()
    # The JSON report cannot be written (its directory is a regular file): no heat map either.
    (d / "afile").write_text("x")
    one_line_error(run("compare", cand, ref, "--heatmap", d / "h.png", "--json", d / "afile" / "r.json"), "--json")
    assert not (d / "h.png").exists()
    # Both fine: both written, exit 1 (beyond tolerance) all the same.
    r = run("compare", cand, ref, "--heatmap", d / "h.png", "--json", d / "r.json")
    assert r.returncode == 1, r.stderr
    assert (d / "h.png").stat().st_size > 0 and json.loads((d / "r.json").read_text())["passed"] is False
    assert temporaries(d) == []


# ----------------------------------------------------------------------------- non-regular files, links, modes

def test_a_fifo_or_a_directory_is_never_replaced(scene):
    d, depth, cam, *_ = scene
    fifo = d / "fifo.exr"
    os.mkfifo(fifo)
    one_line_error(ao(depth, cam, "-o", fifo), "FIFO")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    (d / "adir.exr").mkdir()
    one_line_error(ao(depth, cam, "-o", d / "adir.exr"), "directory")
    assert (d / "adir.exr").is_dir()
    one_line_error(ao(depth, cam, "-o", d / "x.exr", "--png", fifo), "FIFO")
    assert not (d / "x.exr").exists() and temporaries(d) == []


@pytest.mark.skipif(not ROOT_USER, reason="needs root: a device node made by os.mknod")
def test_device_nodes_are_never_replaced_as_root(scene):
    """As root, ``-o /dev/null`` replaced the device with a regular file. The test uses a private
    node (the same device, 1:3) made by os.mknod: never the system's /dev/null, which a broken
    build would destroy for every process on the machine."""
    d, depth, cam, *_ = scene
    node = d / "null"
    os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    one_line_error(ao(depth, cam, "-o", node), "character device")
    one_line_error(ao(depth, cam, "-o", d / "x.exr", "--png", node), "character device")
    assert stat.S_ISCHR(os.lstat(node).st_mode) and not (d / "x.exr").exists()


def test_a_symlinked_output_is_written_through_and_stays_a_link(scene):
    d, depth, cam, old_exr, _ = scene
    (d / "sub").mkdir()
    link = d / "sub" / "link.exr"
    link.symlink_to(old_exr)
    r = ao(depth, cam, "-o", link)
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and os.readlink(link) == str(old_exr)
    a = read_y(old_exr)  # the target now holds the AO
    assert a.shape == (H, W) and np.all((a >= 0) & (a <= 1))
    assert temporaries(d, d / "sub") == []


def test_a_replaced_file_keeps_its_permission_bits_and_a_new_one_follows_the_umask(scene):
    d, depth, cam, old_exr, old_png = scene
    os.chmod(old_exr, 0o640)
    os.chmod(old_png, 0o604)
    r = ao(depth, cam, "-o", old_exr, "--png", old_png)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(os.stat(old_exr).st_mode) == 0o640
    assert stat.S_IMODE(os.stat(old_png).st_mode) == 0o604
    r = subprocess.run(["sh", "-c", f'umask 027 && exec "{sys.executable}" -m hbao_ref ao --depth "{depth}" '
                        f'--camera "{cam}" -o "{d / "new.exr"}" --quiet'], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(os.stat(d / "new.exr").st_mode) == 0o640


@pytest.mark.parametrize("length", [250, 255])
def test_long_output_names_work(scene, length):
    d, depth, cam, *_ = scene
    exr, png = "e" * (length - 4) + ".exr", "p" * (length - 4) + ".png"
    r = ao(depth, cam, "-o", d / exr, "--png", d / png)
    assert r.returncode == 0, r.stderr
    assert read_y(d / exr).shape == (H, W) and (d / png).stat().st_size > 0
    assert temporaries(d) == []
    assert all(len(os.fsencode(hio._outputs._tmp_name(n))) <= hio.NAME_MAX for n in (exr, png, "x" * 255))


# ----------------------------------------------------------------------------- all or nothing

def test_a_failing_later_output_leaves_the_earlier_ones_intact(scene):
    d, depth, cam, old_exr, old_png = scene
    before = snapshot(old_exr, old_png)
    (d / "afile").write_text("not a directory")
    # --dump-stages is a regular file: refused before anything is written.
    one_line_error(ao(depth, cam, "-o", old_exr, "--png", old_png, "--dump-stages", d / "afile"), "--dump-stages")
    # --png into a "directory" that is a regular file (works for root too).
    one_line_error(ao(depth, cam, "-o", old_exr, "--png", d / "afile" / "x.png"), "--png")
    # --dump-stages into a directory holding a file of the user's that is not a stage dump.
    (d / "mine").mkdir()
    (d / "mine" / "ao.exr").write_bytes(b"the user's own ao.exr")
    one_line_error(ao(depth, cam, "-o", old_exr, "--dump-stages", d / "mine"), "not part of a stage dump")
    assert (d / "mine" / "ao.exr").read_bytes() == b"the user's own ao.exr"
    assert snapshot(old_exr, old_png) == before
    assert temporaries(d) == [] and sorted(os.listdir(d / "mine")) == ["ao.exr"]


def test_an_existing_stage_dump_is_replaced_as_a_whole(scene):
    d, depth, cam, old_exr, _ = scene
    dump = d / "dump"
    assert ao(depth, cam, "-o", old_exr, "--dump-stages", dump).returncode == 0
    assert (dump / "blurred_ao.exr").is_file()
    os.chmod(dump, 0o750)
    r = ao(depth, cam, "-o", old_exr, "--dump-stages", dump, "--no-blur")
    assert r.returncode == 0, r.stderr
    index = json.loads((dump / "stages.json").read_text())
    files = {e["file"] for e in index["stages"].values() if e}
    assert sorted(os.listdir(dump)) == sorted(files | {"stages.json"})  # no stale blurred_ao.exr left
    assert stat.S_IMODE(os.stat(dump).st_mode) == 0o750
    assert temporaries(d) == []


def test_writers_inside_one_transaction_are_all_or_nothing(tmp_path):
    """API level: a later writer that fails (here: a NaN image) leaves an earlier output untouched."""
    a, b = tmp_path / "a.exr", tmp_path / "b.png"
    a.write_bytes(b"old")
    with pytest.raises(hio.InputError, match="non-finite"):
        with hio.output_transaction():
            hio.write_ao_exr(a, np.full((4, 4), 0.5))
            hio.write_png(b, np.full((4, 4), np.nan))
    assert a.read_bytes() == b"old" and not b.exists() and temporaries(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        with hio.output_transaction():
            hio.write_ao_exr(a, np.full((4, 4), 0.5))
            raise KeyboardInterrupt
    assert a.read_bytes() == b"old" and temporaries(tmp_path) == []
    with hio.output_transaction():
        hio.write_ao_exr(a, np.full((4, 4), 0.5))
        hio.write_png(b, np.full((4, 4), 0.5))
        assert a.read_bytes() == b"old"  # nothing is in place before the commit
    np.testing.assert_array_equal(read_y(a), np.full((4, 4), 0.5, np.float32))


def _big_run(tmp_path, old_exr, old_png):
    rng = np.random.default_rng(3)
    big = tmp_path / "big.exr"
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Z": rng.uniform(1, 3, (480, 640)).astype(np.float32)}).write(str(big))
    return subprocess.Popen([sys.executable, "-m", "hbao_ref", "ao", "--depth", str(big), "--fovy", "60", "-o",
                             str(old_exr), "--png", str(old_png), "--dump-stages", str(tmp_path / "dump"),
                             "--directions", "64", "--steps", "32", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_temporaries(p, d, n=3, timeout=60):
    t0 = time.monotonic()
    while len(temporaries(d)) < n:
        assert p.poll() is None, ("the run ended before it was interrupted", p.communicate())
        assert time.monotonic() - t0 < timeout, "no temporaries appeared"
        time.sleep(0.05)


def test_sigterm_mid_run_removes_the_temporaries_and_keeps_the_old_outputs(scene):
    d, _, _, old_exr, old_png = scene
    before = snapshot(old_exr, old_png)
    p = _big_run(d, old_exr, old_png)
    try:
        _wait_for_temporaries(p, d)
        time.sleep(0.5)
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == -signal.SIGTERM  # it still ends by SIGTERM, after cleaning up
    assert temporaries(d) == [] and not (d / "dump").exists()
    assert snapshot(old_exr, old_png) == before


def test_sigkill_leaves_temporaries_that_the_next_run_sweeps(scene):
    d, depth, cam, old_exr, old_png = scene
    before = snapshot(old_exr, old_png)
    p = _big_run(d, old_exr, old_png)
    try:
        _wait_for_temporaries(p, d)
    finally:
        p.kill()
        p.communicate(timeout=120)
    left = temporaries(d)
    assert len(left) == 3 and snapshot(old_exr, old_png) == before
    # A temporary of a live process is left alone.
    live = subprocess.Popen(["sleep", "60"])
    try:
        mine = d / f"{TMP_PREFIX}{live.pid}-0123abcd-other.exr"
        mine.write_bytes(b"in use")
        assert ao(depth, cam, "-o", d / "new.exr").returncode == 0
        assert temporaries(d) == [mine.name]
    finally:
        live.kill()
        live.wait()


# ----------------------------------------------------------------------------- reading files

def test_a_truncated_exr_gives_one_line_and_no_library_chatter(scene):
    d, depth, cam, *_ = scene
    rng = np.random.default_rng(5)
    full = d / "full.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Z": rng.uniform(1, 3, (96, 128)).astype(np.float32)}).write(str(full))
    data = full.read_bytes()
    for cut in (len(data) // 2, 2 * len(data) // 3, len(data) - 10):
        t = d / f"trunc{cut}.exr"
        t.write_bytes(data[:cut])
        line = one_line_error(run("ao", "--depth", t, "--fovy", "60", "-o", d / "o.exr"), str(t), "truncated")
        assert "EXR_ERR" not in line or "[OpenEXR:" in line
        one_line_error(run("compare", t, full), str(t))
    assert not (d / "o.exr").exists()


def _nested(p):
    p.write_text("[" * 100000 + "]" * 100000)


def _long_int(p, key="radius"):
    p.write_text('{"%s": %s}' % (key, "9" * 5000))


@pytest.mark.parametrize("where, make", [(w, m) for w in ("--params", "--blur-params", "--camera")
                                         for m in (_nested, _long_int)]
                         + [("compare --params", _nested), ("compare --blur", _nested)])
def test_unusable_json_files_name_the_file(scene, make, where):
    d, depth, cam, *_ = scene
    bad = d / "bad.json"
    make(bad)
    if where == "--camera":
        r = run("ao", "--depth", depth, "--camera", bad, "-o", d / "o.exr")
    elif where.startswith("compare"):
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.full((H, W), 0.5, np.float32)}).write(str(d / "c.exr"))
        r = run("compare", d / "c.exr", "--depth", depth, "--camera", cam, where.split()[1], bad)
    else:
        r = ao(depth, cam, "-o", d / "o.exr", where, bad)
    one_line_error(r, str(bad))
    assert not (d / "o.exr").exists()


def test_ambiguous_normals_are_loud_with_or_without_normals(scene):
    d, _, cam, *_ = scene
    z, one = np.zeros((H, W), np.float32), np.ones((H, W), np.float32)
    f = d / "amb.exr"
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Z": np.full((H, W), 2, np.float32), "N.X": z, "N.Y": z, "N.Z": one,
                                                   "Normal.X": z, "Normal.Y": z, "Normal.Z": one}).write(str(f))
    a = one_line_error(run("ao", "--depth", f, "--camera", cam, "-o", d / "o.exr"), "ambiguous", f"--normals {f}:")
    b = one_line_error(run("ao", "--depth", f, "--camera", cam, "--normals", f, "-o", d / "o.exr"), "ambiguous")
    assert a == b
    assert not (d / "o.exr").exists()
    for choice in ("--normals", f"{f}:N"), ("--no-normals",):
        assert run("ao", "--depth", f, "--camera", cam, *choice, "-o", d / "o.exr", "--quiet").returncode == 0


def test_reading_one_channel_decodes_only_that_channel(tmp_path):
    """60 extra channels: the peak memory of read_depth is a few times one channel, not 61 channels."""
    n = 256
    rng = np.random.default_rng(7)
    z = rng.uniform(1, 3, (n, n)).astype(np.float32)
    ch = {"Z": z}
    ch.update({f"extra{i:02d}": np.zeros((n, n), np.float32) for i in range(60)})
    p = tmp_path / "many.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, ch).write(str(p))
    one_channel = n * n * 4
    tracemalloc.start()
    try:
        d = hio.read_depth(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(d, z.astype(np.float64))
    assert peak < 8 * one_channel, f"peak {peak / one_channel:.1f} channels"


def test_demo_outdir_that_cannot_be_made_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("x")
    one_line_error(run("demo", "--scene", "synthetic", "--outdir", tmp_path / "afile" / "out"), "--outdir")
    one_line_error(run("demo", "--scene", "synthetic", "--outdir", tmp_path / "afile"), "--outdir")
    assert (tmp_path / "afile").read_text() == "x"


def test_demo_outdir_on_a_read_only_filesystem_is_one_line(tmp_path):
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode != 0:
        pytest.skip("needs unshare -rm (user and mount namespaces) for a read-only bind mount")
    ro = tmp_path / "ro"
    ro.mkdir()
    script = (f'mount --bind "{ro}" "{ro}" && mount -o remount,bind,ro "{ro}" && '
              f'exec "{sys.executable}" -m hbao_ref demo --scene synthetic --quiet --outdir "$0"')
    for outdir in (ro / "out", ro):
        r = subprocess.run(["unshare", "-rm", "sh", "-c", script, str(outdir)], capture_output=True, text=True,
                           timeout=300)
        one_line_error(r, "Read-only file system")
    assert os.listdir(ro) == []
