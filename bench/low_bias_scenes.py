#!/usr/bin/env python
"""The 1600x1200 scenes bench/low_bias.py measured before the seed-scale scenes existed.

``scripts/make_scenes.py``'s ray cast of the bundled bunny and armadillo (same meshes, cameras and fields of
view), at 1600 x 1200 instead of its 320 x 240, written to ``OUT/<name>/`` (depth.exr, normals.exr,
camera.json, scene.npz)::

    .venv/bin/python bench/low_bias_scenes.py /tmp/scenes bunny armadillo
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import make_scenes  # noqa: E402

if __name__ == "__main__":
    if len(sys.argv) < 3:
        print("usage: low_bias_scenes.py OUT NAME [NAME ...]", file=sys.stderr)
        sys.exit(2)
    make_scenes.WIDTH, make_scenes.HEIGHT = 1600, 1200
    for name in sys.argv[2:]:
        make_scenes.make_scene(name, make_scenes.SCENES[name], root=Path(sys.argv[1]))
