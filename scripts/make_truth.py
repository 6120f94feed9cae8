#!/usr/bin/env python
"""Ray-traced ground-truth AO images for the bundled scenes in ``data/<name>/``.

Run from the repository root with the project venv::

    .venv/bin/python scripts/make_truth.py                      # every scene with depth.exr
    .venv/bin/python scripts/make_truth.py bunny --radius 0.3   # one scene, another radius

For each scene it reads ``scene.npz`` (eye-space ``triangles``, exactly the
geometry that was ray cast), ``camera.json`` (``width``, ``height``,
``fovy_deg``), ``depth.exr`` (linear eye depth, background ``+inf``) and
``normals.exr`` (unit eye-space face normals), takes the shading points from
``Camera.eye_positions(depth)`` and the normals from ``normals.exr``, and
writes

* ``truth_<weighting>.exr``: float32 channels ``Y`` (accessibility ``A``,
  ``docs/conventions.md``: 1 = unoccluded; background exactly 1) and
  ``stderr`` (its per-pixel Monte-Carlo standard error, background 0), from
  :func:`hbao_ref.truth.raytraced_ao`;
* ``truth_<weighting>.json``: the settings (radius, falloff, weighting,
  samples, replicas, seed, offset rule), the command line, versions and the
  run time, so the file can be remade exactly (the estimate is
  deterministic for given settings).

Definitions, sampling and error estimate: ``hbao_ref.truth``'s docstring.
The default radius and falloff are :class:`hbao_ref.HBAOParams`' defaults.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"


def camera_of(path: Path):
    from hbao_ref import Camera

    j = json.loads(path.read_text(encoding="utf-8"))
    return Camera.perspective(float(j["fovy_deg"]), int(j["width"]), int(j["height"]))


def make_truth(name: str, *, radius: float, falloff: str, weighting: str, samples: int,
               replicas: int, seed: int) -> dict:
    from hbao_ref import io
    from hbao_ref.truth import raytraced_ao

    folder = DATA / name
    cam = camera_of(folder / "camera.json")
    depth = io.read_depth(folder / "depth.exr", camera=cam)
    normals = io.read_normals(folder / "normals.exr", depth=depth, camera=cam)
    tri = np.load(folder / "scene.npz")["triangles"]
    fg = np.isfinite(depth)
    bad = fg & (np.linalg.norm(normals, axis=-1) < 0.5)
    if np.any(bad):
        raise SystemExit(f"{name}: {int(bad.sum())} foreground pixel(s) without a normal in normals.exr")
    P = cam.eye_positions(depth)
    t0 = time.perf_counter()
    A_fg, se_fg = raytraced_ao(tri, P[fg], normals[fg], radius=radius, falloff=falloff,
                               weighting=weighting, samples=samples, replicas=replicas, seed=seed)
    seconds = time.perf_counter() - t0
    A = np.ones(depth.shape)
    se = np.zeros(depth.shape)
    A[fg], se[fg] = A_fg, se_fg
    out = folder / f"truth_{weighting}.exr"
    io.write_exr(out, {"Y": A, "stderr": se})
    meta = {
        "file": out.name,
        "channels": {"Y": "accessibility A (1 = unoccluded), background 1",
                     "stderr": "Monte-Carlo standard error of A (replica spread), background 0"},
        "radius": radius, "falloff": falloff, "weighting": weighting, "samples": samples,
        "replicas": replicas, "seed": seed, "offset": "default: max(1e-4 R, 1e-5 L)",
        "triangles": int(len(tri)), "foreground_pixels": int(fg.sum()), "seconds": round(seconds, 2),
        "mean_A_foreground": float(A_fg.mean()), "mean_stderr_foreground": float(se_fg.mean()),
        "max_stderr": float(se_fg.max()) if se_fg.size else 0.0,
        "command": " ".join(["scripts/make_truth.py", *sys.argv[1:]]),
        "python": platform.python_version(), "numpy": np.__version__,
    }
    try:
        from importlib.metadata import version
        meta["embreex"] = version("embreex")
    except Exception:  # pragma: no cover
        pass
    (folder / f"truth_{weighting}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def main(argv=None) -> int:
    from hbao_ref import HBAOParams

    defaults = HBAOParams()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenes under data/ (default: every one with depth.exr)")
    ap.add_argument("--radius", type=float, default=defaults.radius)
    ap.add_argument("--falloff", choices=("quadratic", "none"), default=defaults.falloff)
    ap.add_argument("--weighting", choices=("uniform", "cosine"), default="uniform")
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--replicas", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    names = args.names or sorted(p.parent.name for p in DATA.glob("*/depth.exr")
                                 if (p.parent / "scene.npz").exists() and (p.parent / "normals.exr").exists())
    if not names:
        print("no scenes with depth.exr, normals.exr and scene.npz under data/", file=sys.stderr)
        return 1
    for name in names:
        meta = make_truth(name, radius=args.radius, falloff=args.falloff, weighting=args.weighting,
                          samples=args.samples, replicas=args.replicas, seed=args.seed)
        print(f"{name}: {meta['foreground_pixels']} px, {meta['seconds']} s, mean A {meta['mean_A_foreground']:.4f}, "
              f"mean stderr {meta['mean_stderr_foreground']:.5f}, max stderr {meta['max_stderr']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
