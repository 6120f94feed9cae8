#!/usr/bin/env python
"""Render the bundled Blender scene (``data/blender/``) as a short camera move: ``data/blender_seq/``.

Run from the repository root with Blender's Python module venv (never the
project venv; the tests do not need this script)::

    python3 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy OpenEXR numpy
    .venv-bpy/bin/python scripts/make_blender_sequence.py

It builds exactly the scene of ``scripts/make_blender_scene.py`` (its
``build_scene``: Suzanne in the corner of two walls, same camera lens, near
and far), then moves the camera along an orbit around the same target, its
azimuth going from ``AZ_FIRST`` to ``AZ_LAST`` degrees over ``FRAMES`` frames
(the still's camera is at -28 degrees, inside the move), and renders each
frame with Cycles on the CPU. Only the Depth and Normal passes are needed by
``hbao-ref batch``, and both are first-hit quantities with a ~delta pixel
filter, so one sample per pixel gives them exactly; the AO pass is switched
off (the still has it) and Combined, which Blender always writes, is a
noisy 1-sample picture. Per frame ``NNNN`` it writes

* ``render.NNNN.exr`` the multilayer EXR as Blender wrote it (half-float,
  ZIP; Blender keeps the Depth pass in float32 even in a half-float file);
* ``camera.NNNN.json`` the camera file (schema docs/io.md): width, height,
  fovy_deg, near, far, camera_to_world (``matrix_world``, row-major) and
  projection (``calc_matrix_camera``);

and ``sequence.json`` (Blender version, samples, the orbit, render times, the
EXR channels). After rendering it reads each EXR back with ``OpenEXR.File``
and checks that the Depth pass is float32 and the channels are the ones
``hbao-ref`` looks for (``ViewLayer.Depth.Z``, ``ViewLayer.Normal.X/Y/Z``).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scene_camera import look_at  # noqa: E402

try:
    import bpy
except ImportError:
    sys.exit(
        "make_blender_sequence.py: error: bpy is not importable. Run it with Blender's Python module venv:\n"
        "  python3 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy OpenEXR numpy\n"
        "  .venv-bpy/bin/python scripts/make_blender_sequence.py"
    )
import OpenEXR  # noqa: E402

import make_blender_scene as still  # noqa: E402  (its build_scene: the same scene, camera and render settings)

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "data" / "blender_seq"

FRAMES = 8
FIRST = 1
AZ_FIRST, AZ_LAST = -44.0, -16.0  # degrees; the still is at still.CAM_ORBIT[1] = -28
SAMPLES = 1  # Depth and Normal are first-hit passes; with the ~delta filter one sample is exact


def camera_at(frame: int):
    """camera_to_world of a frame: the still's orbit (distance, elevation, target), azimuth interpolated."""
    dist, _, el = still.CAM_ORBIT
    t = (frame - FIRST) / (FRAMES - 1)
    az = math.radians(AZ_FIRST + t * (AZ_LAST - AZ_FIRST))
    el = math.radians(el)
    tgt = np.asarray(still.CAM_TARGET, float)
    pos = tgt + dist * np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    return look_at(pos, tgt), math.degrees(az)


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="Render data/blender_seq/ with Cycles (see the module docstring).")
    ap.add_argument("--samples", type=int, default=SAMPLES, help=f"Cycles samples per pixel (default {SAMPLES})")
    ap.add_argument("--out", type=Path, default=OUT, help=f"output directory (default {OUT})")
    args = ap.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)

    scene, cam = still.build_scene()
    scene.cycles.samples = args.samples
    vl = scene.view_layers[0]
    vl.use_pass_ambient_occlusion = False  # not needed here; the still has the AO pass
    scene.render.image_settings.color_depth = "16"  # half-float; Blender writes Depth as float32 regardless
    from mathutils import Matrix

    W, H = still.WIDTH, still.HEIGHT
    frames = []
    for f in range(FIRST, FIRST + FRAMES):
        c2w, az = camera_at(f)
        cam.matrix_world = Matrix(c2w.tolist())
        bpy.context.view_layer.update()
        dg = bpy.context.evaluated_depsgraph_get()
        proj = np.array(cam.calc_matrix_camera(dg, x=W, y=H, scale_x=1.0, scale_y=1.0), dtype=np.float64)
        c2w = np.array(cam.matrix_world, dtype=np.float64)
        exr = out / f"render.{f:04d}.exr"
        if exr.exists():
            exr.unlink()
        scene.render.filepath = str(exr)
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        secs = time.perf_counter() - t0
        if not exr.exists():
            sys.exit(f"make_blender_sequence.py: error: Blender did not write {exr}")
        cam_json = {"width": W, "height": H, "fovy_deg": still.FOVY_DEG, "near": still.NEAR, "far": still.FAR,
                    "camera_to_world": c2w.tolist(), "projection": proj.tolist()}
        (out / f"camera.{f:04d}.json").write_text(json.dumps(cam_json, indent=2) + "\n")
        chans, parts = still.read_exr(exr)
        dz = chans["ViewLayer.Depth.Z"]
        if dz.dtype != np.float32:
            sys.exit(f"make_blender_sequence.py: error: {exr}: Depth is {dz.dtype}, expected float32")
        for a in "XYZ":
            if f"ViewLayer.Normal.{a}" not in chans:
                sys.exit(f"make_blender_sequence.py: error: {exr}: no ViewLayer.Normal.{a}")
        frames.append({"frame": f, "azimuth_deg": round(az, 4), "render_seconds": round(secs, 2),
                       "bytes": exr.stat().st_size, "background_fraction": float(np.mean(dz >= 1e9))})
        print(f"frame {f}: azimuth {az:.1f} deg, {secs:.1f} s, {exr.stat().st_size / 1e3:.0f} kB")
    meta = {
        "blender_version": bpy.app.version_string,
        "engine": "CYCLES",
        "device": "CPU",
        "samples": args.samples,
        "scene": "scripts/make_blender_scene.py build_scene (data/blender/)",
        "orbit": {"distance": still.CAM_ORBIT[0], "elevation_deg": still.CAM_ORBIT[2], "target": still.CAM_TARGET,
                  "azimuth_first_deg": AZ_FIRST, "azimuth_last_deg": AZ_LAST},
        "width": W, "height": H, "fovy_deg": still.FOVY_DEG,
        "exr": "multilayer, half-float (Depth float32), ZIP",
        "exr_parts": parts,
        "cpu_count": os.cpu_count(),
        "frames": frames,
    }
    (out / "sequence.json").write_text(json.dumps(meta, indent=2) + "\n")
    total = sum(p.stat().st_size for p in out.iterdir())
    print(f"wrote {FRAMES} frames to {out} ({total / 1e6:.2f} MB) with Blender {bpy.app.version_string}")


if __name__ == "__main__":
    main()
