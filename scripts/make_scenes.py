#!/usr/bin/env python
"""Regenerate the bundled ray-cast scenes in ``data/`` (bunny, dragon, armadillo).

Run from the repository root with the project venv::

    .venv/bin/python scripts/make_scenes.py            # all scenes
    .venv/bin/python scripts/make_scenes.py bunny      # one scene
    .venv/bin/python scripts/make_scenes.py --seed-scale   # bunny_1600 (1600 x 1200)

Needs the Debian package ``libcgal-demo`` (``apt-get install libcgal-demo``),
whose ``/usr/share/doc/libcgal-dev/data.tar.gz`` holds the meshes, and the
``truth`` extra of the project (``trimesh``, ``embreex``) plus ``OpenEXR``.

For each scene ``data/<name>/`` gets (conventions: ``docs/conventions.md``):

* ``depth.exr``   one float32 channel ``Z``: linear eye depth ``d = -Z_eye`` of
  the first hit of the ray through each pixel centre; background (no hit) is
  ``+inf`` (OpenEXR round-trips it);
* ``normals.exr`` float32 channels ``N.X``, ``N.Y``, ``N.Z``: unit eye-space
  geometric (face) normal of the hit triangle, flipped to face the camera;
  background ``(0, 0, 0)``;
* ``camera.json`` width, height, fovy_deg, near, far, camera_to_world (4x4
  row-major; its columns are the camera's x, y, z axes and its position in
  world space, like Blender's ``matrix_world``) and projection (OpenGL 4x4
  row-major for near/far);
* ``scene.npz``   ``triangles`` (T, 3, 3) float32 in EYE space -- exactly the
  geometry that was ray cast -- plus ``labels`` (T,) uint8 (0 floor, 1 wall,
  2 object), ``label_names``, ``world_to_eye`` and ``camera_to_world``;
* ``preview.png`` the normals as 8-bit RGB (``n * 0.5 + 0.5``, background black); not for the
  seed-scale scenes (``SEED_SCALE_SCENES``), which keep only what the benchmark reads.

The world is Z-up (like Blender); eye space is OpenGL's (camera looks down -Z,
+Y up). Rays: pixel (i, j) has the un-normalised eye-space direction
``((j + 0.5 - cx) / fx, -(i + 0.5 - cy) / fy, -1)`` from the origin, so the ray
parameter ``t`` of a hit *is* its linear depth. Embree (single precision) finds
the hit triangle; the depth is then recomputed in float64 as the intersection
of the ray with that (float32) triangle's plane.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import tarfile
import time
from pathlib import Path

import numpy as np
from scene_camera import look_at  # noqa: E402  (scripts/ is on sys.path when run as a script)

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
CGAL_TARBALL = Path("/usr/share/doc/libcgal-dev/data.tar.gz")
CGAL_PACKAGE = "libcgal-demo"

WIDTH, HEIGHT = 320, 240
NEAR, FAR = 0.05, 100.0

LABEL_NAMES = ("floor", "wall", "object")


def fail(msg: str) -> None:
    print(f"make_scenes.py: error: {msg}", file=sys.stderr)
    sys.exit(1)


try:
    import OpenEXR
    import imageio.v3 as iio
    import trimesh
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh
except ImportError as e:  # pragma: no cover - environment problem
    fail(f"{e}. Use the project venv with the 'truth' extra: pip install -e '.[truth]'")


# --------------------------------------------------------------------------- scenes
# Each mesh is Y-up in its file; ``yaw_deg`` turns it about the world Z axis
# after it is stood up (file +Z goes to world -Y, toward the camera, at yaw 0).
# In the files the lion faces +Z, the armadillo -Z and the bunny -X. ``height`` is its size in
# world units after scaling, ``at`` the (x, y) of its footprint centre. The
# camera looks at ``cam_target`` from ``cam_orbit`` = (distance, azimuth_deg,
# elevation_deg): azimuth 0 is on the -Y side, positive toward +X; elevation
# > 0 puts the camera above the target, looking down.
SCENES = {
    "bunny": dict(
        mesh="data/meshes/bunny00.off",
        source="Stanford Bunny (Stanford 3D Scanning Repository), CGAL's bunny00.off",
        target_faces=30000,
        height=1.0,
        yaw_deg=60.0,
        at=(0.0, 0.0),
        # walls: back wall plane y = back, left wall plane x = left (None: no wall)
        back=0.55,
        left=-0.95,
        wall_height=1.2,
        cam_target=(0.0, 0.1, 0.42),
        cam_orbit=(1.8, 30.0, 20.0),
        fovy_deg=55.0,
        note="corner (back + left walls), walls low enough that sky shows above them",
    ),
    "dragon": dict(
        mesh="data/meshes/ChineseDragon-10kv.off",
        source="CGAL's ChineseDragon-10kv.off (a Chinese guardian-lion statue, 10k vertices)",
        target_faces=None,
        height=1.2,
        yaw_deg=20.0,
        at=(0.0, 0.0),
        back=0.75,
        left=None,
        wall_height=0.9,
        cam_target=(0.0, 0.1, 0.6),
        cam_orbit=(2.2, -20.0, 9.0),
        fovy_deg=55.0,
        note="one low back wall: the statue's head stands against the sky",
    ),
    "armadillo": dict(
        mesh="data/meshes/armadillo.off",
        source="Stanford Armadillo (Stanford 3D Scanning Repository), CGAL's armadillo.off",
        target_faces=30000,
        height=1.3,
        yaw_deg=180.0 + 25.0,
        at=(0.0, 0.0),
        back=0.6,
        left=-0.8,
        wall_height=2.6,
        cam_target=(0.0, 0.1, 0.62),
        cam_orbit=(2.05, 25.0, 17.0),
        fovy_deg=55.0,
        note="tall corner, camera looks into it: background only past the floor's right edge",
    ),
}


#: Seed-scale scenes: the same geometry and camera at the seed's 1600 x 1200, where a
#: 15 x 15 blur covers 1 % of the width as in the seed. Not in the default list: 25x the pixels.
SEED_SCALE_SCENES = {
    "bunny_1600": dict(SCENES["bunny"], image_size=(1600, 1200),
                       note="data/bunny/ at 1600 x 1200 (same mesh, walls and camera)"),
}


# --------------------------------------------------------------------------- meshes
def load_cgal_mesh(member: str) -> tuple[np.ndarray, np.ndarray]:
    """Read an OFF mesh straight out of CGAL's data tarball (Debian ``libcgal-demo``)."""
    if not CGAL_TARBALL.is_file():
        fail(
            f"{CGAL_TARBALL} not found. It is shipped by the Debian package '{CGAL_PACKAGE}': "
            f"run `apt-get update && apt-get install -y {CGAL_PACKAGE}` (as root) and retry."
        )
    with tarfile.open(CGAL_TARBALL, "r:gz") as tf:
        try:
            raw = tf.extractfile(member).read()
        except KeyError:
            fail(f"{member} is not in {CGAL_TARBALL} (package '{CGAL_PACKAGE}' has changed?)")
    m = trimesh.load(io.BytesIO(raw), file_type="off", process=False)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def decimate_cluster(v: np.ndarray, f: np.ndarray, target_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation with quadric-optimal cell representatives.

    (Lindstrom 2000.) The grid cell size is searched so that about
    ``target_faces`` faces survive; each cell's vertex minimises the summed
    area-weighted plane quadrics of the faces touching it (truncated SVD around
    the cell's mean, so flat cells keep the mean). Deterministic.
    """
    if len(f) <= target_faces:
        return v, f
    ext = v.max(0) - v.min(0)
    lo, hi = 1e-4 * ext.max(), 0.2 * ext.max()

    def cluster(cell):
        key = np.floor((v - v.min(0)) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.ravel()
        ff = inv[f]
        keep = (ff[:, 0] != ff[:, 1]) & (ff[:, 1] != ff[:, 2]) & (ff[:, 0] != ff[:, 2])
        ff = ff[keep]
        # drop duplicate faces (same vertex set)
        _, first = np.unique(np.sort(ff, axis=1), axis=0, return_index=True)
        return inv, ff[np.sort(first)]

    for _ in range(40):
        mid = math.sqrt(lo * hi)
        _, ff = cluster(mid)
        if len(ff) > target_faces:
            lo = mid
        else:
            hi = mid
    inv, ff = cluster(hi)
    k = inv.max() + 1
    # quadrics
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    nu = n / np.maximum(area2, 1e-300)[:, None]
    w = area2 * 0.5
    A_f = w[:, None, None] * nu[:, :, None] * nu[:, None, :]
    b_f = (w * np.einsum("ij,ij->i", nu, tri[:, 0]))[:, None] * nu
    A = np.zeros((k, 3, 3))
    b = np.zeros((k, 3))
    for c in range(3):
        np.add.at(A, inv[f[:, c]], A_f)
        np.add.at(b, inv[f[:, c]], b_f)
    cnt = np.bincount(inv, minlength=k).astype(np.float64)
    mean = np.zeros((k, 3))
    np.add.at(mean, inv, v)
    mean /= cnt[:, None]
    U, S, Vt = np.linalg.svd(A)
    r = b - np.einsum("kij,kj->ki", A, mean)
    smax = S[:, :1]
    Sinv = np.where(S > 1e-3 * np.maximum(smax, 1e-300), 1.0 / np.where(S > 0, S, 1.0), 0.0)
    utr = np.einsum("klj,kl->kj", U, r)
    x = mean + np.einsum("kji,kj->ki", Vt, Sinv * utr)
    # keep the representative inside (a slightly inflated) cell bounding box of its vertices
    vmin = np.full((k, 3), np.inf)
    vmax = np.full((k, 3), -np.inf)
    np.minimum.at(vmin, inv, v)
    np.maximum.at(vmax, inv, v)
    x = np.clip(x, vmin, vmax)
    used = np.unique(ff)
    remap = -np.ones(k, np.int64)
    remap[used] = np.arange(len(used))
    return x[used], remap[ff]


def box(lo, hi) -> np.ndarray:
    """12 triangles of an axis-aligned box, outward winding."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    c = np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = []
    for a, b_, c_, d in quads:
        tris += [(a, b_, c_), (a, c_, d)]
    return c[np.array(tris)]


def quad_floor(half: float) -> np.ndarray:
    c = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    return c[np.array([(0, 1, 2), (0, 2, 3)])]


def build_world(cfg) -> tuple[np.ndarray, np.ndarray, dict]:
    v, f = load_cgal_mesh(cfg["mesh"])
    n_orig = len(f)
    if cfg["target_faces"]:
        v, f = decimate_cluster(v, f, cfg["target_faces"])
    # stand up: file (x, y, z), Y up -> world (x, -z, y), Z up
    v = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)
    yaw = math.radians(cfg["yaw_deg"])
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    v = v @ Rz.T
    lo, hi = v.min(0), v.max(0)
    s = cfg["height"] / (hi[2] - lo[2])
    v = (v - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])) * s
    v[:, 0] += cfg["at"][0]
    v[:, 1] += cfg["at"][1]
    v[:, 2] -= 0.002 * cfg["height"]  # sink a hair into the floor: solid contact, no light gap
    obj = v[f]
    parts = [(quad_floor(4.0), 0)]
    t, hw = 0.1, cfg["wall_height"]
    if cfg["back"] is not None:
        x0 = cfg["left"] - t if cfg["left"] is not None else -4.0
        parts.append((box((x0, cfg["back"], 0.0), (4.0, cfg["back"] + t, hw)), 1))
    if cfg["left"] is not None:
        y1 = cfg["back"] + t if cfg["back"] is not None else 4.0
        parts.append((box((cfg["left"] - t, -4.0, 0.0), (cfg["left"], y1, hw)), 1))
    parts.append((obj, 2))
    tris = np.concatenate([p for p, _ in parts])
    labels = np.concatenate([np.full(len(p), l, np.uint8) for p, l in parts])
    info = {"object_faces_original": int(n_orig), "object_faces": int(len(f)), "object_scale": float(s)}
    return tris, labels, info


# --------------------------------------------------------------------------- camera


def intrinsics(fovy_deg: float, w: int, h: int):
    fy = (h / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return fy, fy, w / 2.0, h / 2.0  # fx, fy, cx, cy (square pixels)


def projection(fovy_deg, w, h, near, far) -> np.ndarray:
    fx, fy, cx, cy = intrinsics(fovy_deg, w, h)
    m = np.zeros((4, 4))
    m[0, 0] = 2 * fx / w
    m[1, 1] = 2 * fy / h
    m[0, 2] = 1 - 2 * cx / w
    m[1, 2] = 2 * cy / h - 1
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2 * far * near / (far - near)
    m[3, 2] = -1
    return m


def ray_dirs(fovy_deg, w, h) -> np.ndarray:
    fx, fy, cx, cy = intrinsics(fovy_deg, w, h)
    j, i = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    d = np.stack([(j + 0.5 - cx) / fx, -(i + 0.5 - cy) / fy, -np.ones_like(j)], axis=-1)
    return d  # (H, W, 3), z = -1


# --------------------------------------------------------------------------- ray cast
def face_normals(tri: np.ndarray) -> np.ndarray:
    t = tri.astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def raycast(tri_eye32: np.ndarray, dirs: np.ndarray):
    """First hit per pixel: (depth (H,W) float64, normal (H,W,3) float64, primID (H,W))."""
    h, w, _ = dirs.shape
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, tri_eye32)
    d = dirs.reshape(-1, 3)
    res = scene.run(np.zeros_like(d, dtype=np.float32), d.astype(np.float32), output=1)
    prim = res["primID"].astype(np.int64)
    hit = prim >= 0
    n = face_normals(tri_eye32)
    depth = np.full(len(d), np.inf)
    nrm = np.zeros((len(d), 3))
    nh = n[prim[hit]]
    dh = d[hit]
    # exact (float64) intersection with the hit triangle's plane: t = (n . v0) / (n . dir)
    v0 = tri_eye32[prim[hit], 0].astype(np.float64)
    t = np.einsum("ij,ij->i", nh, v0) / np.einsum("ij,ij->i", nh, dh)
    depth[hit] = t
    # face the camera: n . (-P) > 0  <=>  n . dir < 0
    flip = np.einsum("ij,ij->i", nh, dh) > 0
    nh[flip] *= -1
    nrm[hit] = nh
    return depth.reshape(h, w), nrm.reshape(h, w, 3), prim.reshape(h, w), res["tfar"].reshape(h, w)


# --------------------------------------------------------------------------- output
def write_exr(path: Path, channels: dict) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    OpenEXR.File(header, chans).write(str(path))


def read_exr(path: Path) -> dict:
    f = OpenEXR.File(str(path), separate_channels=True)
    out = {}
    for part in f.parts:
        for k, c in part.channels.items():
            out[k] = c.pixels
    return out


def preview_png(nrm: np.ndarray, hit: np.ndarray) -> np.ndarray:
    img = np.where(hit[..., None], nrm * 0.5 + 0.5, 0.0)
    return np.clip(np.round(img * 255), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- checks
def verify(name: str, out: Path, tri_eye32: np.ndarray, fovy: float, rng: np.random.Generator,
           size: tuple[int, int] = (WIDTH, HEIGHT)) -> dict:
    """Read the files back and check them against the stored triangles."""
    width, height = size
    z = read_exr(out / "depth.exr")
    nn = read_exr(out / "normals.exr")
    assert set(z) == {"Z"}, z.keys()
    assert set(nn) == {"N.X", "N.Y", "N.Z"}, nn.keys()
    depth = z["Z"].astype(np.float64)
    nrm = np.stack([nn["N.X"], nn["N.Y"], nn["N.Z"]], -1).astype(np.float64)
    assert depth.dtype == np.float64 and depth.shape == (height, width)
    hit = np.isfinite(depth)
    assert np.all(depth[hit] > 0)
    assert np.all(np.isposinf(depth[~hit]))
    assert np.all(nrm[~hit] == 0)
    nl = np.linalg.norm(nrm[hit], axis=1)
    assert np.abs(nl - 1).max() < 1e-5, np.abs(nl - 1).max()
    # eye positions from the depth (docs/conventions.md unprojection)
    fx, fy, cx, cy = intrinsics(fovy, width, height)
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    P = np.stack([(j - cx) * depth / fx, -(i - cy) * depth / fy, -depth], -1)
    facing = np.einsum("...k,...k->...", nrm[hit], -P[hit])
    assert facing.min() > 0, facing.min()
    # a few random pixels: P must lie on (in the plane and inside) one of the triangles
    t64 = tri_eye32.astype(np.float64)
    e1, e2 = t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0]
    fn = face_normals(tri_eye32)
    idx = np.argwhere(hit)
    worst = 0.0
    for ii, jj in idx[rng.choice(len(idx), size=min(40, len(idx)), replace=False)]:
        p = P[ii, jj]
        dist = np.einsum("ij,ij->i", fn, p - t64[:, 0])
        q = p - dist[:, None] * fn - t64[:, 0]
        d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        d20, d21 = (q * e1).sum(1), (q * e2).sum(1)
        den = d00 * d11 - d01 * d01
        ok = den > 0
        bv = np.where(ok, (d11 * d20 - d01 * d21) / np.where(ok, den, 1), -1)
        bw = np.where(ok, (d00 * d21 - d01 * d20) / np.where(ok, den, 1), -1)
        tol = 1e-4
        inside = (bv >= -tol) & (bw >= -tol) & (bv + bw <= 1 + tol)
        best = np.abs(dist[inside]).min() / depth[ii, jj] if inside.any() else np.inf
        worst = max(worst, best)
        # and the normal is that triangle's (up to sign)
        k = np.flatnonzero(inside)[np.argmin(np.abs(dist[inside]))]
        assert abs(abs(fn[k] @ nrm[ii, jj]) - 1) < 1e-4
    assert worst < 1e-5, f"{name}: relative point-to-triangle distance {worst}"
    return {"max_rel_point_triangle_distance": worst, "min_n_dot_view": float(facing.min())}


# --------------------------------------------------------------------------- main
def make_scene(name: str, cfg: dict, root: Path = DATA) -> None:
    t0 = time.perf_counter()
    width, height = cfg.get("image_size", (WIDTH, HEIGHT))  # (cfg["height"] is the object's)
    out = root / name
    out.mkdir(parents=True, exist_ok=True)
    tris_world, labels, info = build_world(cfg)
    dist, az, el = cfg["cam_orbit"]
    az, el = math.radians(az), math.radians(el)
    tgt = np.asarray(cfg["cam_target"], float)
    pos = tgt + dist * np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    c2w = look_at(pos, tgt)
    w2e = np.linalg.inv(c2w)
    tw = np.concatenate([tris_world, np.ones(tris_world.shape[:2] + (1,))], -1)
    tri_eye32 = np.einsum("ij,tvj->tvi", w2e, tw)[..., :3].astype(np.float32)
    dirs = ray_dirs(cfg["fovy_deg"], width, height)
    depth, nrm, prim, tfar = raycast(tri_eye32, dirs)
    hit = prim >= 0
    # the embree ray parameter (single precision) agrees with the float64 planar depth
    rel = np.abs(tfar[hit] - depth[hit]) / depth[hit]
    assert rel.max() < 1e-4, rel.max()

    write_exr(out / "depth.exr", {"Z": depth})
    write_exr(out / "normals.exr", {"N.X": nrm[..., 0], "N.Y": nrm[..., 1], "N.Z": nrm[..., 2]})
    cam = {
        "width": width,
        "height": height,
        "fovy_deg": cfg["fovy_deg"],
        "near": NEAR,
        "far": FAR,
        "camera_to_world": c2w.tolist(),
        "projection": projection(cfg["fovy_deg"], width, height, NEAR, FAR).tolist(),
    }
    (out / "camera.json").write_text(json.dumps(cam, indent=2) + "\n")
    np.savez_compressed(
        out / "scene.npz",
        triangles=tri_eye32,
        labels=labels,
        label_names=np.array(LABEL_NAMES),
        world_to_eye=w2e,
        camera_to_world=c2w,
    )
    if "image_size" not in cfg:  # the seed-scale scenes keep only what the benchmark reads
        iio.imwrite(out / "preview.png", preview_png(nrm, hit))
    stats = verify(name, out, tri_eye32, cfg["fovy_deg"], np.random.default_rng(0), (width, height))
    lab = np.where(hit, labels[np.maximum(prim, 0)], 255)
    cover = {n: float(np.mean(lab == k)) for k, n in enumerate(LABEL_NAMES)}
    cover["background"] = float(np.mean(~hit))
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir())}
    print(
        f"{name}: {len(tri_eye32)} triangles (object {info['object_faces']} of {info['object_faces_original']}), "
        f"depth {depth[hit].min():.3f}..{depth[hit].max():.3f}, coverage "
        + ", ".join(f"{k} {v:.1%}" for k, v in cover.items())
        + f"; check {stats}; {time.perf_counter() - t0:.1f} s"
    )
    print("   " + ", ".join(f"{k} {v / 1e3:.0f} kB" for k, v in sizes.items()))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    known = {**SCENES, **SEED_SCALE_SCENES}
    ap.add_argument("scenes", nargs="*",
                    help=f"scenes to make: {', '.join(known)} (default: the 320 x 240 ones, {', '.join(SCENES)})")
    ap.add_argument("--seed-scale", action="store_true",
                    help=f"make the seed-scale scenes ({', '.join(SEED_SCALE_SCENES)}) instead of the default list")
    ap.add_argument("--out", type=Path, default=DATA, help="output root (default: the repository's data/)")
    args = ap.parse_args(argv)
    unknown = [s for s in args.scenes if s not in known]
    if unknown:
        ap.error(f"unknown scene(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    for name in args.scenes or (SEED_SCALE_SCENES if args.seed_scale else SCENES):
        make_scene(name, known[name], args.out)


if __name__ == "__main__":
    main()
