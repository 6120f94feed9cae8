"""The bundled scenes of ``data/`` (and the generated one), loaded in the core's conventions.

``load_scene(name)`` returns ``(depth, camera, normals)``: linear eye depth
(``+inf`` for the sky), the :class:`hbao_ref.Camera`, unit eye-space normals
facing the camera (``docs/conventions.md``). ``data/README.md`` says where
every scene came from and how it is regenerated.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SCENES", "SEED_SCALE_SCENES", "data_dir", "load_scene", "load_truth"]

#: The 320 x 240 bundled scenes and the generated one (what the CLI demo, the benchmark and the
#: tests loop over).
SCENES = ("bunny", "dragon", "armadillo", "blender", "synthetic")

#: The seed-scale scenes: 1600 x 1200, 25x the pixels of SCENES, so kept out of that list.
#: ``bunny_1600`` is ``bunny`` at the seed's size; ``blender_1600`` a Cycles render of ``blender``'s scene.
SEED_SCALE_SCENES = ("bunny_1600", "blender_1600")


def data_dir() -> Path | None:
    """The bundled scenes: ``$HBAO_REF_DATA``, else the repository's ``data/`` beside ``src/``."""
    env = os.environ.get("HBAO_REF_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for cand in (here.parent.parent / "data", here / "data"):
        if (cand / "bunny").is_dir():
            return cand
    return None


def load_scene(name: str):
    """``(depth, camera, normals)`` of a bundled scene (``data/<name>/``) or the generated ``synthetic`` one.

    ``name`` is one of :data:`SCENES` or :data:`SEED_SCALE_SCENES`. A scene
    with a ``render.exr`` is a Blender render (its Depth and world-space Normal
    passes); the others have ``depth.exr`` and ``normals.exr``.
    """
    from .io import load_camera, read_depth, read_normals

    if name == "synthetic":
        from .synthetic import sphere_scene

        return sphere_scene(640, 480)
    root = data_dir()
    if root is None:
        raise ValueError(f"bundled scene {name!r} not found: set HBAO_REF_DATA to the repository's data/ directory, "
                       "or use --scene synthetic")
    d = root / name
    cf = load_camera(d / "camera.json")
    if (d / "render.exr").is_file():
        f = d / "render.exr"
        depth = read_depth(str(f) + ":ViewLayer.Depth.Z", camera=cf.camera)
        normals = read_normals(str(f) + ":ViewLayer.Normal", depth=depth, camera=cf.camera, encoding="world",
                               camera_to_world=cf.camera_to_world)
    else:
        depth = read_depth(d / "depth.exr", camera=cf.camera)
        normals = read_normals(d / "normals.exr", depth=depth, camera=cf.camera)
    return depth, cf.camera, normals


def load_truth(name: str, *, kind: str = "truth_uniform"):
    """A committed truth image of a bundled scene: ``(A, stderr or None, metadata dict)``.

    ``kind`` names the files ``data/<name>/<kind>.exr`` and ``.json`` (e.g.
    ``"truth_uniform"``, ``"converged_b0"``); the JSON records how it was made.
    """
    import json

    from .io import read_exr

    root = data_dir()
    if root is None:
        raise ValueError("the bundled data/ directory was not found: set HBAO_REF_DATA")
    exr, meta = root / name / f"{kind}.exr", root / name / f"{kind}.json"
    if not exr.is_file():
        raise ValueError(f"no {kind} image for scene {name!r}: {exr} does not exist")
    ch = read_exr(exr)
    a = ch.get("Y", next(iter(ch.values())))
    return a.astype("float64"), ch.get("stderr"), (json.loads(meta.read_text()) if meta.is_file() else {})
