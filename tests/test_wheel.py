"""The package as a user installs it: a wheel, in a fresh virtual environment outside the checkout.

The wheel is built from a copy of the sources (``pip wheel --no-deps --no-build-isolation``, so no
index is needed and the checkout gets no ``build/``), installed with ``--no-deps`` into a venv whose
dependencies are this environment's (a ``.pth`` line: the venv's own site-packages, holding the
wheel, comes first), and ``hbao-ref demo`` runs there with the working directory outside the
checkout and neither ``HBAO_REF_DATA`` nor ``PYTHONPATH`` set.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGED = ROOT / "src" / "hbao_ref" / "data" / "bunny"


def _setuptools_ok() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(venv python, venv bin dir, wheel path)`` of the wheel installed in a fresh venv."""
    if not _setuptools_ok():
        pytest.skip("building the wheel offline needs setuptools>=77 in this environment (the test extra)")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src-copy"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    dist = tmp / "dist"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "HBAO_REF_DATA")}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(dist), str(src)], check=True, env=env, cwd=tmp, timeout=300)
    (wheel,) = dist.glob("hbao_ref-*.whl")
    target = tmp / "venv"
    venv.create(target, with_pip=False)
    py = target / ("Scripts" if os.name == "nt" else "bin") / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True, env=env).stdout.strip()
    # this environment's dependencies (numpy, scipy, imageio, OpenEXR, tqdm), after the venv's own
    # site-packages; a .pth line adds the directory only, so this environment's editable install is not seen
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(purelib, "zz_test_deps.pth").write_text("".join(d + "\n" for d in sorted(deps)))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                    "--no-index", str(wheel)], check=True, env=env, cwd=tmp, timeout=300)
    return py, py.parent, wheel, env


def test_wheel_holds_the_demo_scene_and_py_typed(installed):
    _, _, wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "hbao_ref/py.typed" in names
    assert "hbao_ref/ports/hbao.comp" in names
    for f in sorted(PACKAGED.iterdir()):
        assert f"hbao_ref/data/bunny/{f.name}" in names


def test_packaged_scene_is_the_repository_scene():
    """The package's copy of data/bunny is byte for byte the repository's."""
    files = sorted(PACKAGED.iterdir())
    assert {f.name for f in files} >= {"camera.json", "depth.exr", "normals.exr", "converged_b0.exr",
                                       "converged_b0.json", "truth_uniform.exr", "truth_uniform.json"}
    for f in files:
        assert f.read_bytes() == (ROOT / "data" / "bunny" / f.name).read_bytes(), f.name


def test_demo_runs_from_the_wheel(installed, tmp_path):
    py, bindir, _, env = installed
    where = subprocess.run([str(py), "-c", "import hbao_ref; print(hbao_ref.__file__)"], check=True,
                           capture_output=True, text=True, env=env, cwd=tmp_path).stdout.strip()
    assert Path(where).resolve().is_relative_to(py.parent.parent.resolve()), where
    exe = bindir / ("hbao-ref.exe" if os.name == "nt" else "hbao-ref")
    r = subprocess.run([str(exe), "demo"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    for name in ("bunny_ao.exr", "bunny_ao.png", "bunny_sheet.png"):
        assert (tmp_path / "out" / name).is_file(), name
    m = re.search(r"mean accessibility (\d\.\d+)", r.stdout)
    assert m, r.stdout
    assert float(m.group(1)) <= 0.97
