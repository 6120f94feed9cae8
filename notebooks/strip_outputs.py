#!/usr/bin/env python
"""Strip outputs from notebooks before committing them (docs/notebooks.md explains why).

    python notebooks/strip_outputs.py                    # every notebooks/*.ipynb, in place
    python notebooks/strip_outputs.py a.ipynb b.ipynb    # just these
    python notebooks/strip_outputs.py --check            # exit 1, naming them, if any has outputs

Clears each code cell's outputs and execution count, the per-cell execution timing some front ends add, the
saved widget state and the interpreter version in ``language_info``. Nothing else changes. The file is written the way Jupyter writes it (nbformat's one-space
JSON indent, sorted keys), so a notebook that is already stripped stays byte-identical. Needs only the standard
library. ``tests/test_notebooks.py`` fails on a notebook that has outputs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def stripped(nb: dict) -> dict:
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        meta = cell.get("metadata", {})
        for key in ("execution", "collapsed", "scrolled"):
            meta.pop(key, None)
    meta = nb.setdefault("metadata", {})
    meta.pop("widgets", None)
    if "language_info" in meta:  # front ends fill in versions and lexers: keep the name only
        meta["language_info"] = {"name": meta["language_info"].get("name", "python")}
    return nb


def dumps(nb: dict) -> str:
    return json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [Path(a) for a in argv if a != "--check"]
    if not paths:
        paths = sorted(Path(__file__).resolve().parent.glob("*.ipynb"))
    dirty = []
    for p in paths:
        text = p.read_text(encoding="utf-8")
        new = dumps(stripped(json.loads(text)))
        if new != text:
            dirty.append(p)
            if not check:
                p.write_text(new, encoding="utf-8")
    for p in dirty:
        print(f"{'has outputs' if check else 'stripped'}: {p}")
    return 1 if check and dirty else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
