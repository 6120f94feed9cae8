"""``hbao-ref compare`` of stage dumps: one-line errors, and no pass without the AO (docs/stability.md).

Real ``python -m hbao_ref`` subprocesses on real stage dumps (``ao --dump-stages`` and
``hbao_ref.stages_io.write_stages``).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hbao_ref.io import write_exr
from hbao_ref.stages_io import write_stages


def run(*argv, timeout=120):
    return subprocess.run([sys.executable, "-m", "hbao_ref", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout)


def one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]




@pytest.fixture(scope="module")
def dumps(tmp_path_factory):
    d = tmp_path_factory.mktemp("dumps")
    rng = np.random.default_rng(3)
    write_exr(d / "depth.exr", {"Z": (2 + 0.5 * rng.random((24, 32))).astype(np.float32)})
    for res in ("full", "half"):
        r = run("ao", "--depth", d / "depth.exr", "--fovy", "60", "--directions", "3", "--steps", "3",
                "--resolution", res, "-o", d / f"{res}.exr", "--dump-stages", d / res, "--quiet")
        assert r.returncode == 0, r.stderr
    return d


def test_half_against_full_resolution_dumps_is_one_line(dumps):
    for a, b in (("half", "full"), ("full", "half")):
        line = one_line_error(run("compare", dumps / a, dumps / b), "resolution")
        assert "broadcast" not in line


def test_dumps_without_any_ao_stage_do_not_pass(tmp_path):
    p = np.ones((4, 5, 3))
    write_stages(tmp_path / "a", {"positions": p, "normals": p / np.sqrt(3)})
    write_stages(tmp_path / "b", {"positions": p, "normals": p / np.sqrt(3)})
    one_line_error(run("compare", tmp_path / "a", tmp_path / "b"), "nothing that determines the AO was compared")
    # With the AO in both, the same dumps pass.
    write_stages(tmp_path / "c", {"positions": p, "ao": np.full((4, 5), 0.5)})
    write_stages(tmp_path / "d", {"positions": p, "ao": np.full((4, 5), 0.5)})
    r = run("compare", tmp_path / "c", tmp_path / "d")
    assert r.returncode == 0, r.stderr
