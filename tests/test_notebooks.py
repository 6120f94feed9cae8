"""The notebooks in ``notebooks/`` are tests: each runs from a clean kernel and must finish without an error.

They are committed as ``.ipynb`` with their outputs stripped (see docs/notebooks.md), which
``test_notebook_is_stripped`` checks without needing Jupyter. ``test_notebook_runs`` executes each notebook
with nbclient in a fresh kernel started from *this* interpreter (a kernel spec written to a temporary
directory, so a user's own ``python3`` kernel, which may belong to another environment, is never used),
with ``MPLBACKEND=Agg`` and the notebook's folder as the working directory. It needs the ``notebooks``
extra (``pip install -e '.[notebooks]'``) and skips, saying so, without it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
#: Seconds any one cell may take (the longest take a few seconds on 2 cores).
CELL_TIMEOUT = 300
KERNEL = "hbao-ref-test"


def test_notebooks_exist():
    names = [p.name for p in PATHS]
    assert len(names) >= 3, f"expected the tour, comparisons and accuracy notebooks in {NOTEBOOKS}, found {names}"


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_is_stripped(path):
    """Committed notebooks carry no outputs, execution counts or widget state (strip: notebooks/strip_outputs.py)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    assert nb.get("nbformat") == 4
    dirty = [i for i, c in enumerate(nb["cells"])
             if c["cell_type"] == "code" and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, (f"{path.name}: cells {dirty} have outputs; run "
                       f"`python notebooks/strip_outputs.py {path.relative_to(NOTEBOOKS.parent)}`")
    assert "widgets" not in nb.get("metadata", {}), f"{path.name}: saved widget state; strip it"


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """A kernel spec for this interpreter in a temporary JUPYTER_PATH, plus the kernel's environment."""
    for mod in ("nbclient", "nbformat", "ipykernel", "matplotlib"):
        pytest.importorskip(mod, reason=f"{mod} is not installed: the notebook tests need the notebooks extra, "
                                        "pip install -e '.[notebooks]'")
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": f"hbao-ref tests ({sys.executable})",
        "language": "python",
    }), encoding="utf-8")
    return {"JUPYTER_PATH": str(root), "MPLBACKEND": "Agg", "JUPYTER_PLATFORM_DIRS": "1",
            "PYDEVD_DISABLE_FILE_VALIDATION": "1"}


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_runs(path, kernel_env, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    for k, v in kernel_env.items():
        monkeypatch.setenv(k, v)
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, kernel_name=KERNEL, timeout=CELL_TIMEOUT, allow_errors=False,
                            resources={"metadata": {"path": str(NOTEBOOKS)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError (with the cell and traceback) on any error
    seconds = time.perf_counter() - t0
    exe = [o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("name") == "stdout"]
    assert any("hbao_ref from" in t for t in exe), "the notebook did not report which hbao_ref it imported"
    assert any(f"python {sys.executable}" in t for t in exe), \
        f"the kernel did not run {sys.executable}: {[t for t in exe if 'hbao_ref from' in t]}"
    print(f"{path.name}: {seconds:.1f} s")
