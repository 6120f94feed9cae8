#!/usr/bin/env python
"""Render the Blender/Cycles reference scene ``data/blender/`` (Suzanne in a corner).

Run from the repository root with a separate venv that has Blender as a module
(never the project venv; the tests do not need this script)::

    python3 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy OpenEXR numpy
    .venv-bpy/bin/python scripts/make_blender_scene.py
    # the seed-scale scene data/blender_1600/:
    .venv-bpy/bin/python scripts/make_blender_scene.py --width 1600 --height 1200 --samples 128 \
        --ao-distance 0.1 --out data/blender_1600 --lean

It builds the scene in bpy (Blender's own Suzanne, subdivided twice and flat
shaded, resting on a floor in the corner of two walls (back and right) that are low enough
for sky to show above them), renders it with Cycles on the CPU and writes

* ``render.exr``  the multilayer EXR exactly as Blender wrote it (Combined,
  Depth, Normal and Ambient Occlusion passes, float32, ZIP);
* ``camera.json`` width, height, fovy_deg, near, far, camera_to_world (the
  camera's ``matrix_world``, 4x4 row-major) and projection
  (``calc_matrix_camera``, 4x4 row-major, OpenGL convention);
* ``scene.json``  render metadata: Blender version, samples, AO distance,
  pixel filter, render time, the EXR channel names, and what the checks below
  measured;
* ``scene.npz``   ``triangles`` (T, 3, 3) float32 in EYE space of the evaluated
  (subdivided) scene, ``labels``/``label_names``, ``world_to_eye``,
  ``camera_to_world``;
* ``preview.png`` 8-bit picture: the Normal pass (turned to eye space) and the
  AO pass side by side (not with ``--lean``).

``--lean`` (the seed-scale ``data/blender_1600/``) drops the Combined
part from ``render.exr`` and stores the AO part (a cross-check only) as half;
Depth and Normal stay Blender's float32 pixels.

After rendering it reads ``render.exr`` back with ``OpenEXR.File`` (every
part), prints the channel names, and checks on a grid of pixels, by casting the
pixel-centre rays against ``scene.npz``'s triangles in NumPy, that the Depth
pass is planar eye depth and that the Normal pass is the world-space face
normal.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scene_camera import look_at  # noqa: E402  (scripts/ is on sys.path when run as a script)

try:
    import bpy
except ImportError:
    sys.exit(
        "make_blender_scene.py: error: bpy is not importable. Run it with Blender's Python module venv:\n"
        "  python3 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy OpenEXR numpy\n"
        "  .venv-bpy/bin/python scripts/make_blender_scene.py"
    )
import OpenEXR  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "data" / "blender"

WIDTH, HEIGHT = 320, 240
FOVY_DEG = 55.0
NEAR, FAR = 0.05, 100.0
SAMPLES = 512  # ~22 s on 2 idle CPU cores (max_bounces = 0); --samples N to change
AO_DISTANCE = 0.5  # world AO distance = eye-space AO radius (the camera has unit scale)
SEED = 0

SUZANNE_HEIGHT = 0.9
BACK_Y, RIGHT_X, WALL_T, WALL_H = 0.55, 0.95, 0.1, 1.1
CAM_TARGET = (0.0, 0.05, 0.42)
CAM_ORBIT = (1.75, -28.0, 18.0)  # distance, azimuth (0 = -Y side, + toward +X), elevation (deg)

LABEL_NAMES = ("floor", "wall", "object")


def add_box(name, lo, hi, label):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=tuple((lo + hi) / 2))
    ob = bpy.context.active_object
    ob.name = name
    ob.scale = tuple(hi - lo)
    ob["label"] = label
    return ob


def build_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    # floor: 8 x 8 plane at z = 0
    bpy.ops.mesh.primitive_plane_add(size=8.0, location=(0, 0, 0))
    floor = bpy.context.active_object
    floor.name = "Floor"
    floor["label"] = 0
    add_box("BackWall", (-4.0, BACK_Y, 0), (RIGHT_X + WALL_T, BACK_Y + WALL_T, WALL_H), 1)
    add_box("RightWall", (RIGHT_X, -4.0, 0), (RIGHT_X + WALL_T, BACK_Y + WALL_T, WALL_H), 1)

    # Suzanne: Blender's built-in monkey (faces -Y), subdivided, flat shaded
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 0))
    monkey = bpy.context.active_object
    monkey.name = "Suzanne"
    monkey["label"] = 2
    mod = monkey.modifiers.new("Subdivision", "SUBSURF")
    mod.levels = mod.render_levels = 2
    # turn her a little toward the camera and tilt the chin down onto the floor
    monkey.rotation_euler = (math.radians(-12.0), 0.0, math.radians(-20.0))
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    ev = monkey.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    co = co.reshape(-1, 3)
    R = np.array(monkey.matrix_world.to_3x3())
    w = co @ R.T
    s = SUZANNE_HEIGHT / (w[:, 2].max() - w[:, 2].min())
    monkey.scale = (s, s, s)
    monkey.location = (
        -s * (w[:, 0].max() + w[:, 0].min()) / 2,
        -s * (w[:, 1].max() + w[:, 1].min()) / 2,
        -s * w[:, 2].min() - 0.002 * SUZANNE_HEIGHT,  # a hair into the floor: solid contact
    )

    # camera
    dist, az, el = CAM_ORBIT
    az, el = math.radians(az), math.radians(el)
    tgt = np.asarray(CAM_TARGET, float)
    pos = tgt + dist * np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.sensor_fit = "VERTICAL"
    cam_data.angle = math.radians(FOVY_DEG)  # with VERTICAL fit this is the vertical field of view
    cam_data.clip_start, cam_data.clip_end = NEAR, FAR
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    from mathutils import Matrix

    cam.matrix_world = Matrix(look_at(pos, tgt).tolist())
    scene.camera = cam

    # world: uniform grey sky; its AO distance is the AO pass's radius
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:  # Blender < 5 makes worlds without nodes
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    world.light_settings.distance = AO_DISTANCE
    scene.world = world

    # render settings
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = WIDTH, HEIGHT, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.use_border = False
    r.film_transparent = False
    c = scene.cycles
    c.device = "CPU"
    c.samples = SAMPLES
    c.use_adaptive_sampling = False
    c.use_denoising = False
    # the AO pass is computed at the first hit on its own; bounces only feed Combined, so keep them
    # off to spend the time on AO samples (Combined is then direct world light only)
    c.max_bounces = 0
    c.seed = SEED
    c.pixel_filter_type = "BLACKMAN_HARRIS"
    c.filter_width = 0.01  # ~ a delta filter: Depth/Normal/AO are pixel-centre samples
    vl = scene.view_layers[0]
    vl.use_pass_combined = True
    vl.use_pass_z = True
    vl.use_pass_normal = True
    vl.use_pass_ambient_occlusion = True
    im = r.image_settings
    im.media_type = "MULTI_LAYER_IMAGE"
    im.file_format = "OPEN_EXR_MULTILAYER"
    im.color_depth = "32"
    im.exr_codec = "ZIP"
    r.use_compositing = False
    r.use_sequencer = False
    scene.view_settings.view_transform = "Standard"
    return scene, cam


def scene_triangles(scene, cam):
    """Eye-space triangles (float32) and labels of every evaluated mesh object."""
    dg = bpy.context.evaluated_depsgraph_get()
    w2e = np.linalg.inv(np.array(cam.matrix_world, dtype=np.float64))
    tris, labels = [], []
    for ob in scene.objects:
        if ob.type != "MESH":
            continue
        ev = ob.evaluated_get(dg)
        me = ev.to_mesh()
        me.calc_loop_triangles()
        co = np.empty(len(me.vertices) * 3)
        me.vertices.foreach_get("co", co)
        idx = np.empty(len(me.loop_triangles) * 3, np.int64)
        me.loop_triangles.foreach_get("vertices", idx)
        ev.to_mesh_clear()
        co = np.concatenate([co.reshape(-1, 3), np.ones((len(co) // 3, 1))], 1)
        m = w2e @ np.array(ob.matrix_world, dtype=np.float64)
        eye = (co @ m.T)[:, :3]
        tris.append(eye[idx.reshape(-1, 3)])
        labels.append(np.full(len(idx) // 3, int(ob["label"]), np.uint8))
    return np.concatenate(tris).astype(np.float32), np.concatenate(labels), w2e


def read_exr(path):
    f = OpenEXR.File(str(path), separate_channels=True)
    chans = {}
    parts = []
    for part in f.parts:
        parts.append({"name": part.name(), "channels": sorted(part.channels)})
        for k, ch in part.channels.items():
            chans[k] = ch.pixels
    return chans, parts


def lean_copy(src, dst):
    """``dst``: Blender's multilayer EXR ``src`` without its Combined part (``--lean``).

    The Depth and Normal parts keep Blender's float32 pixels bit for bit; the
    Ambient Occlusion part (a cross-check only) is stored as half. Part and
    channel names are Blender's; ZIP compression.
    """
    f = OpenEXR.File(str(src), separate_channels=True)
    parts = []
    for part in f.parts:
        if part.name().endswith(".Combined"):
            continue
        half = part.name().endswith(".Ambient Occlusion")
        chans = {k: (c.pixels.astype(np.float16) if half else c.pixels) for k, c in part.channels.items()}
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        parts.append(OpenEXR.Part(header, chans, part.name()))
    OpenEXR.File(parts).write(str(dst))


def cast(tri64, dirs):
    """Brute-force Moller-Trumbore from the origin: (t, triangle index) of the first hit per ray."""
    v0, e1, e2 = tri64[:, 0], tri64[:, 1] - tri64[:, 0], tri64[:, 2] - tri64[:, 0]
    s = -v0  # origin - v0
    q = np.cross(s, e1)
    qe2 = np.einsum("tk,tk->t", q, e2)
    best_t = np.full(len(dirs), np.inf)
    best_k = np.full(len(dirs), -1)
    for a in range(0, len(dirs), 16):
        d = dirs[a : a + 16, None, :]  # (r, 1, 3)
        p = np.cross(d, e2[None])
        det = np.einsum("rtk,tk->rt", p, e1)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = np.einsum("rtk,tk->rt", p, s) * inv
        v = np.einsum("tk,rk->rt", q, d[:, 0]) * inv
        t = qe2[None] * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        t = np.where(hit, t, np.inf)
        k = np.argmin(t, axis=1)
        best_t[a : a + 16] = t[np.arange(len(k)), k]
        best_k[a : a + 16] = np.where(np.isfinite(best_t[a : a + 16]), k, -1)
    return best_t, best_k


def verify(chans, tri32, c2w, proj):
    """Depth = planar eye depth? Normal = world-space face normal? On a pixel grid."""
    H, W = HEIGHT, WIDTH
    fx = W * proj[0, 0] / 2
    fy = H * proj[1, 1] / 2
    cx = W * (1 - proj[0, 2]) / 2
    cy = H * (1 + proj[1, 2]) / 2
    depth = chans["ViewLayer.Depth.Z"].astype(np.float64)
    nw = np.stack([chans[f"ViewLayer.Normal.{a}"] for a in "XYZ"], -1).astype(np.float64)
    step = max(8, 8 * W // 320)  # ~1200 grid pixels at any size (40 x 30)
    ii, jj = np.meshgrid(np.arange(3, H, step), np.arange(3, W, step), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    dirs = np.stack([(jj + 0.5 - cx) / fx, -(ii + 0.5 - cy) / fy, -np.ones(len(ii))], -1)
    tri64 = tri32.astype(np.float64)
    t, k = cast(tri64, dirs)
    hit = k >= 0
    fn = np.cross(tri64[:, 1] - tri64[:, 0], tri64[:, 2] - tri64[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    n_eye = fn[np.maximum(k, 0)]
    n_eye[np.einsum("ij,ij->i", n_eye, dirs) > 0] *= -1
    n_world = n_eye @ c2w[:3, :3].T
    d_b = depth[ii, jj]
    bg_vals = np.unique(d_b[~hit])
    rel = np.abs(d_b[hit] - t[hit]) / t[hit]
    # the ray distance would differ from planar depth by the factor |dir| (up to 1.2 at the corners)
    rel_if_distance = np.abs(d_b[hit] - t[hit] * np.linalg.norm(dirs[hit], axis=1)) / t[hit]
    nb = nw[ii, jj][hit]
    cos_world = np.einsum("ij,ij->i", nb, n_world[hit])
    cos_eye = np.einsum("ij,ij->i", nb, n_eye[hit])
    good = rel < 1e-3  # away from silhouettes, where a centre sample may still pick the other side
    res = {
        "grid_pixels": int(len(ii)),
        "hit_pixels": int(hit.sum()),
        "background_depth_values": [float(v) for v in bg_vals],
        "depth_rel_err_median": float(np.median(rel)),
        "depth_rel_err_p99": float(np.percentile(rel, 99)),
        "depth_frac_within_1e-4": float(np.mean(rel < 1e-4)),
        "ray_distance_hypothesis_rel_err_median": float(np.median(rel_if_distance)),
        "normal_cos_world_median": float(np.median(cos_world[good])),
        "normal_cos_world_min": float(cos_world[good].min()),
        "normal_cos_eye_median": float(np.median(cos_eye[good])),
        "normal_length_median": float(np.median(np.linalg.norm(nb, axis=1))),
    }
    return res


def preview(chans, c2w):
    nw = np.stack([chans[f"ViewLayer.Normal.{a}"] for a in "XYZ"], -1).astype(np.float64)
    depth = chans["ViewLayer.Depth.Z"]
    bg = depth >= 1e9
    ne = nw @ c2w[:3, :3]  # world -> eye: R^T n
    left = np.where(bg[..., None], 0.0, ne * 0.5 + 0.5)
    ao = chans["ViewLayer.Ambient Occlusion.R"].astype(np.float64)
    right = np.repeat(np.clip(ao, 0, 1)[..., None], 3, -1)
    img = np.concatenate([left, right], 1)
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)


def write_png(path, img):
    """8-bit RGB PNG with the standard library only (bpy's venv has no imageio)."""
    import struct
    import zlib

    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    Path(path).write_bytes(png)


def main(argv=None):
    import argparse

    global SAMPLES, WIDTH, HEIGHT, AO_DISTANCE, OUT
    ap = argparse.ArgumentParser(description="Render data/blender/ with Cycles (see the module docstring).")
    ap.add_argument("--samples", type=int, default=SAMPLES, help=f"Cycles samples per pixel (default {SAMPLES})")
    ap.add_argument("--width", type=int, default=WIDTH, help=f"image width in pixels (default {WIDTH})")
    ap.add_argument("--height", type=int, default=HEIGHT, help=f"image height in pixels (default {HEIGHT})")
    ap.add_argument("--ao-distance", type=float, default=AO_DISTANCE,
                    help=f"the world's AO distance = the AO pass's eye-space radius (default {AO_DISTANCE})")
    ap.add_argument("--out", type=Path, default=OUT, help="output directory (default: the repository's data/blender/)")
    ap.add_argument("--lean", action="store_true",
                    help="keep only the Depth and Normal (float32) and AO (half) parts in render.exr: no Combined")
    args = ap.parse_args(argv)
    for name in ("samples", "width", "height"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if not args.ao_distance > 0:
        ap.error(f"--ao-distance must be > 0, got {args.ao_distance}")
    SAMPLES, WIDTH, HEIGHT, AO_DISTANCE, OUT = args.samples, args.width, args.height, args.ao_distance, args.out
    OUT.mkdir(parents=True, exist_ok=True)
    scene, cam = build_scene()
    dg = bpy.context.evaluated_depsgraph_get()
    proj = np.array(cam.calc_matrix_camera(dg, x=WIDTH, y=HEIGHT, scale_x=1.0, scale_y=1.0), dtype=np.float64)
    c2w = np.array(cam.matrix_world, dtype=np.float64)
    tri32, labels, w2e = scene_triangles(scene, cam)

    exr = OUT / "render.exr"
    raw = OUT / "render_blender.exr" if args.lean else exr
    for p in {exr, raw}:
        if p.exists():
            p.unlink()
    scene.render.filepath = str(raw)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    render_s = time.perf_counter() - t0
    if not raw.exists():
        sys.exit(f"make_blender_scene.py: error: Blender did not write {raw}")
    if args.lean:
        lean_copy(raw, exr)
        raw.unlink()

    chans, parts = read_exr(exr)
    print("render.exr parts and channels:")
    for p in parts:
        print(f"  part {p['name']!r}: {', '.join(p['channels'])}")
    print("dtypes:", sorted({str(v.dtype) for v in chans.values()}), "shape:", next(iter(chans.values())).shape)

    np.savez_compressed(
        OUT / "scene.npz",
        triangles=tri32,
        labels=labels,
        label_names=np.array(LABEL_NAMES),
        world_to_eye=w2e,
        camera_to_world=c2w,
    )
    cam_json = {
        "width": WIDTH,
        "height": HEIGHT,
        "fovy_deg": FOVY_DEG,
        "near": NEAR,
        "far": FAR,
        "camera_to_world": c2w.tolist(),
        "projection": proj.tolist(),
    }
    (OUT / "camera.json").write_text(json.dumps(cam_json, indent=2) + "\n")

    checks = verify(chans, tri32, c2w, proj)
    print("checks:", json.dumps(checks, indent=2))
    meta = {
        "blender_version": bpy.app.version_string,
        "engine": "CYCLES",
        "device": "CPU",
        "samples": SAMPLES,
        "adaptive_sampling": False,
        "max_bounces": scene.cycles.max_bounces,
        "denoising": False,
        "seed": SEED,
        "pixel_filter_type": scene.cycles.pixel_filter_type,
        "filter_width": scene.cycles.filter_width,
        "blender_ao_distance": AO_DISTANCE,
        "world_color": [0.8, 0.8, 0.8],
        "shading": "flat (Normal pass = face normals of the subdivided mesh)",
        "objects": {
            "Suzanne": "bpy.ops.mesh.primitive_monkey_add, Subdivision Surface levels 2, height %.2f" % SUZANNE_HEIGHT,
            "Floor": "8 x 8 plane at z = 0",
            "BackWall": f"box y in [{BACK_Y}, {BACK_Y + WALL_T}], height {WALL_H}",
            "RightWall": f"box x in [{RIGHT_X}, {RIGHT_X + WALL_T}], height {WALL_H}",
        },
        "triangles": int(len(tri32)),
        "render_seconds": round(render_s, 2),
        "width": WIDTH,
        "height": HEIGHT,
        "render_exr": ("lean: Blender's Depth and Normal parts (float32, bit for bit) and its AO part as half; "
                       "Combined dropped" if args.lean else "exactly as Blender wrote it"),
        "cpu_count": os.cpu_count(),
        "exr_parts": parts,
        "checks": checks,
    }
    (OUT / "scene.json").write_text(json.dumps(meta, indent=2) + "\n")
    if not args.lean:  # --lean (the seed-scale scene) keeps only what the benchmark reads
        write_png(OUT / "preview.png", preview(chans, c2w))
    print(f"rendered in {render_s:.1f} s with Blender {bpy.app.version_string}; wrote {OUT}")
    for p in sorted(OUT.iterdir()):
        print(f"  {p.name}: {p.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
