#!/usr/bin/env python
"""Regenerate the golden vectors in data/golden/ (docs/stages.md, "Golden vectors").

    python scripts/make_golden.py                 # rewrite data/golden/
    python scripts/make_golden.py --out DIR       # write somewhere else (DIR must not exist or be empty)
    python scripts/make_golden.py --measure       # print the float32-vs-float64 tables of docs/tolerances.md

Each case directory holds the inputs (``depth.exr``, ``normals.exr`` when the
case gives normals, ``camera.json``), the parameters (``params.json``,
``blur.json`` when the case blurs, ``case.json``), the noise texture
(``noise.exr``) and the float64 reference outputs as a stage dump
(``stages/``: every stage of ``render(..., return_stages=True)``, raw AO
``raw_ao.exr`` and final AO ``blurred_ao.exr`` included). ``manifest.json``
lists the package version, the git commit, how the files were made and a
content checksum per file (:func:`hbao_ref.stages_io.content_sha256`).

The inputs are one small analytic scene (a floor, a back wall with sky above
it, a sphere and a box: creases, contact, depth edges, background), ray cast
here for a perspective and an orthographic camera. Depth and normals are
stored in float32 and the references are computed from the stored (float32)
values, so a port reading the EXR inputs sees exactly what the reference saw.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import hbao_ref  # noqa: E402
from hbao_ref import BlurParams, Camera, HBAOParams, noise_texture, render  # noqa: E402
from hbao_ref.io import read_depth, read_normals, save_camera, write_exr  # noqa: E402
from hbao_ref.stages_io import content_sha256, write_stages  # noqa: E402

GOLDEN = ROOT / "data" / "golden"
W, H = 32, 24
FORMAT = "hbao-ref golden vectors"
VERSION = 1

# =============================================================================================
# The scene
# =============================================================================================

#: World frame: y up, floor y = 0 (|x| <= 3, -2 <= z <= 3), back wall z = -2 up to y = 1.9,
#: a sphere on the floor and an axis-aligned box; the camera at (0, 1.4, 2.8) pitched down 16 deg.
_SPHERE = (np.array([-0.55, 0.5, -0.3]), 0.5)
_BOX = (np.array([0.25, 0.0, -0.9]), np.array([1.05, 0.75, -0.1]))
_CAM_POS = np.array([0.0, 1.4, 2.8])
_PITCH = math.radians(-16.0)


def _cam_rotation():
    c, s = math.cos(_PITCH), math.sin(_PITCH)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # eye -> world (rotation about X)


def cast(camera: Camera):
    """Linear depth (+inf: sky) and unit eye-space normals (0: sky) of the scene at every pixel centre."""
    x = np.arange(camera.width) + 0.5
    y = np.arange(camera.height) + 0.5
    X, Y = np.meshgrid((x - camera.cx) / camera.fx, -(y - camera.cy) / camera.fy)
    R = _cam_rotation()
    if camera.ortho:
        o_e = np.stack([X, Y, np.zeros_like(X)], -1)
        d_e = np.broadcast_to(np.array([0.0, 0.0, -1.0]), o_e.shape)
    else:
        o_e = np.zeros(X.shape + (3,))
        d_e = np.stack([X, Y, -np.ones_like(X)], -1)  # depth = t (d_e.z = -1)
    o = _CAM_POS + o_e @ R.T
    d = d_e @ R.T
    best = np.full(X.shape, np.inf)
    nrm = np.zeros(X.shape + (3,))

    def take(t, n):
        nonlocal best
        better = np.isfinite(t) & (t > 1e-9) & (t < best)
        best = np.where(better, t, best)
        nrm[better] = np.broadcast_to(n, nrm.shape)[better]

    with np.errstate(divide="ignore", invalid="ignore"):
        # floor
        t = -o[..., 1] / d[..., 1]
        p = o + t[..., None] * d
        t = np.where((np.abs(p[..., 0]) <= 3) & (p[..., 2] >= -2) & (p[..., 2] <= 3), t, np.inf)
        take(t, np.array([0.0, 1.0, 0.0]))
        # back wall
        t = (-2 - o[..., 2]) / d[..., 2]
        p = o + t[..., None] * d
        t = np.where((np.abs(p[..., 0]) <= 3) & (p[..., 1] >= 0) & (p[..., 1] <= 1.9), t, np.inf)
        take(t, np.array([0.0, 0.0, 1.0]))
        # sphere
        c, r = _SPHERE
        oc = o - c
        b = np.sum(oc * d, -1)
        a = np.sum(d * d, -1)
        disc = b * b - a * (np.sum(oc * oc, -1) - r * r)
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
        p = o + t[..., None] * d
        take(t, (p - c) / r)
        # box (slabs)
        lo, hi = _BOX
        t1 = (lo - o) / d
        t2 = (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), -1)
        tmax = np.nanmin(np.maximum(t1, t2), -1)
        t = np.where((tmax >= tmin) & (tmax > 0), tmin, np.inf)
        p = o + t[..., None] * d
        axis = np.argmin(np.stack([np.minimum(np.abs(p[..., k] - lo[k]), np.abs(p[..., k] - hi[k]))
                                   for k in range(3)], -1), -1)
        nb = np.zeros(p.shape)
        for k in range(3):
            sgn = np.where(np.abs(p[..., k] - hi[k]) < np.abs(p[..., k] - lo[k]), 1.0, -1.0)
            nb[..., k] = np.where(axis == k, sgn, 0.0)
        take(t, nb)
    n_eye = nrm @ R  # world -> eye: R^T n
    depth = best  # planar eye depth (perspective: d_e.z = -1; orthographic: the origin is on Z = 0)
    n_eye[~np.isfinite(depth)] = 0.0
    return depth, n_eye


def cameras():
    persp = Camera.perspective(60.0, W, H)
    ortho = Camera.orthographic(3.6, W, H)
    # non-square pixels and an off-centre principal point (fx != fy, cx, cy not the centre)
    skew = Camera(W, H, 1.2 * persp.fx, persp.fy, 0.45 * W, 0.55 * H, ortho=False)
    return {"perspective": persp, "orthographic": ortho, "perspective_nonsquare": skew}


# =============================================================================================
# The cases
# =============================================================================================

#: Case 09's blur, ``BlurParams()`` as it was when the case was made (the seed's depth-only 15x15), every
#: field named so that the cases do not follow later changes of the defaults and stay
#: bit-identical; the other cases' blurs are this one with some fields changed.
SEED_BLUR = BlurParams(radius_px=7, sigma_spatial=None, sigma_range=0.05, range_mode="relative", separable=True,
                       border="nearest", normal_power=0.0, range_reference="depth", upsample="joint")
BLUR = SEED_BLUR.replace(radius_px=3)


def _case(name, description, camera, params, *, blur, resolution="full", normals="given"):
    return dict(name=name, description=description, camera=camera, params=params, blur=blur,
                resolution=resolution, normals=normals)


def cases():
    """The golden cases: an L8 orthogonal array over the seven two-level factors, then special cases."""
    P = dict(directions=4, steps=4)
    r_p, r_o = 1.0, 0.8  # about 5 px at the scene's depths (perspective) / 6 px (orthographic)
    L8 = [
        # proj, falloff, bias, offscreen, resolution, blur, normals
        ("perspective", "quadratic", 30.0, "clamp", "full", True, "given"),
        ("perspective", "quadratic", 30.0, "skip", "half", False, "reconstructed"),
        ("perspective", "none", 0.0, "clamp", "full", False, "reconstructed"),
        ("perspective", "none", 0.0, "skip", "half", True, "given"),
        ("orthographic", "quadratic", 0.0, "clamp", "half", True, "reconstructed"),
        ("orthographic", "quadratic", 0.0, "skip", "full", False, "given"),
        ("orthographic", "none", 30.0, "clamp", "half", False, "given"),
        ("orthographic", "none", 30.0, "skip", "full", True, "reconstructed"),
    ]
    out = []
    for i, (proj, fall, bias, off, res, blur, nrm) in enumerate(L8, 1):
        short = "persp" if proj == "perspective" else "ortho"
        name = f"{i:02d}_{short}_{fall}_b{int(bias)}_{off}_{res}_{'blur' if blur else 'noblur'}_{nrm[:5]}"
        params = HBAOParams(radius=r_p if proj == "perspective" else r_o, angle_bias_deg=bias, falloff=fall,
                            offscreen=off, **P)
        out.append(_case(name, f"L8 row {i}: {proj}, falloff {fall}, bias {bias:g} deg, offscreen {off}, "
                         f"{res} resolution, blur {'on' if blur else 'off'}, {nrm} normals",
                         proj, params, blur=BLUR if blur else None, resolution=res, normals=nrm))
    out.append(_case("09_defaults", "HBAOParams() (6 directions, 6 steps, bias 30) and the seed's 15x15 blur "
                     "(BlurParams(radius_px=7); BlurParams() is 3x3), perspective, given "
                     "normals", "perspective", HBAOParams(), blur=SEED_BLUR))
    out.append(_case("10_nonoise_maxradius_dir8", "noise 'none', max_radius_px 4 (clamps), 8 directions x 5 steps, "
                     "exact 2-D blur with absolute range sigma and border 'skip', reconstructed normals",
                     "perspective", HBAOParams(radius=1.5, directions=8, steps=5, noise="none", max_radius_px=4.0),
                     blur=SEED_BLUR.replace(radius_px=2, separable=False, range_mode="absolute", sigma_range=0.2,
                                            border="skip"), normals="reconstructed"))
    out.append(_case("11_background_depth_noise8", "background_depth 4.6 (the upper back wall becomes "
                     "background), an 8x8 noise texture with seed 7, half resolution with blur",
                     "perspective", HBAOParams(radius=r_p, background_depth=4.6, noise_size=8, seed=7, **P),
                     blur=BLUR, resolution="half"))
    out.append(_case("12_nonsquare_pixels", "fx = 1.2 fy and an off-centre principal point (R_px uses fy); "
                     "quadratic falloff, bias 10 deg, no blur", "perspective_nonsquare",
                     HBAOParams(radius=r_p, angle_bias_deg=10.0, **P), blur=None))
    # One case per preset of HBAOParams.preset (docs/porting.md, "Presets"): the SDK's conventions on the
    # same scene. The sky above the back wall reads at sky_depth in two of them (a depth buffer cleared
    # to a far plane 6.5 units away).
    out.append(_case("13_preset_sdk_normal", "HBAOParams.preset('sdk_normal'): the DX10 SDK's normal mode (one "
                     "tangent per direction, SDK update rule, step snapping, edge_depth, SDK step counts, contrast "
                     "2.8), 8 directions, sky_depth 6.5, reconstructed normals, no blur", "perspective",
                     HBAOParams.preset("sdk_normal", radius=r_p, directions=8, sky_depth=6.5), blur=None,
                     normals="reconstructed"))
    out.append(_case("14_preset_sdk_quality", "HBAOParams.preset('sdk_quality'): the DX10 SDK's quality mode "
                     "(per-sample tangent, tangent bias, edge_depth, SDK step counts, contrast 2.8), 8 directions, "
                     "max_radius_px 3 (cuts the step count), given normals, blur", "perspective",
                     HBAOParams.preset("sdk_quality", radius=r_p, directions=8, max_radius_px=3.0), blur=BLUR))
    out.append(_case("15_preset_dx11", "HBAOParams.preset('dx11'): the DX11 HBAO sample (tangent bias, one "
                     "tangent per direction, step snapping, edge_depth, SDK step counts with MaxRadiusPixels 4), "
                     "sky_depth 6.5, orthographic, reconstructed normals, no blur", "orthographic",
                     HBAOParams.preset("dx11", radius=r_o, max_radius_px=4.0, sky_depth=6.5), blur=None,
                     normals="reconstructed"))
    out.append(_case("16_preset_low_bias", "HBAOParams.preset('low_bias'): the low-bias sample placement (power-law "
                     "spacing, spacing_power 1.75, 6 directions x 7 steps), given normals, no blur", "perspective",
                     HBAOParams.preset("low_bias", radius=r_p), blur=None))
    # One case per preset of the HBAO+ lineage (the N.V estimator, docs/algorithm.md N1-N6), the sky at
    # 6.5 as the hosts' far plane; radii that put 2-4 samples of a direction on distinct texels. (Written
    # where the library has those presets; tests/test_golden.py requires a case for every preset.)
    from hbao_ref.params import PRESETS

    if "hbao_plus" not in PRESETS:
        return out
    out.append(_case("17_preset_gl_ssao", "HBAOParams.preset('gl_ssao'): nvpro-samples/gl_ssao's classic HBAO "
                     "(the N.V sum, 8 directions x 4 fixed steps from 1 px, march radius R_px / 2, bias 0.1, "
                     "power 1.5, edge_depth), sky_depth 6.5, reconstructed normals, no blur", "perspective",
                     HBAOParams.preset("gl_ssao", radius=2.0, sky_depth=6.5), blur=None, normals="reconstructed"))
    out.append(_case("18_preset_gl_ssao_cacheaware", "HBAOParams.preset('gl_ssao_cacheaware'): gl_ssao's "
                     "cache-aware path (4x4 deinterleaved quarter-resolution layers, one jitter per layer), "
                     "sky_depth 6.5, orthographic, reconstructed normals, no blur", "orthographic",
                     HBAOParams.preset("gl_ssao_cacheaware", radius=2.0, sky_depth=6.5), blur=None,
                     normals="reconstructed"))
    out.append(_case("19_preset_hbao_plus", "HBAOParams.preset('hbao_plus'): HBAO+ 4.0's defaults (N.V sum, "
                     "8 x 4 fixed steps, deinterleaved, bias 0.1, power 2, the first sample doubled), sky_depth "
                     "6.5, given normals, no blur", "perspective",
                     HBAOParams.preset("hbao_plus", radius=1.5, sky_depth=6.5), blur=None))
    return out


# =============================================================================================
# Writing
# =============================================================================================


def _write_json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n", encoding="utf-8")


#: The port-convention switches, with their defaults. A case at these defaults writes its
#: params.json without them, so the files written before the switches existed stay byte for byte
#: (HBAOParams.from_json fills the defaults back in).
_SWITCH_DEFAULTS = dict(angle_bias_mode="angle", tangent="slice", snapping="sample", step_count="floor",
                        sky_depth=None, contrast=1.0, spacing_power=1.0, jitter="pixel", depth_mip="none",
                        mip_footprint=1.0, estimator="horizon", ndotv_bias=0.0, power=1.0,
                        march_radius_scale=1.0, march_start="step", deinterleave=1, small_scale_ao=None,
                        large_scale_ao=1.0)


def _params_dict(params: HBAOParams) -> dict:
    d = params.to_dict()
    for k, v in _SWITCH_DEFAULTS.items():
        if k in d and d[k] == v:
            del d[k]
    return d


def _noise_of(params: HBAOParams) -> np.ndarray:
    """The texture the estimator reads: noise_texture(size=size, seed=seed), or one zero texel for noise='none'."""
    return np.zeros((1, 1, 2)) if params.noise == "none" else noise_texture(size=params.noise_size, seed=params.seed)


def load_case_inputs(d: Path, case: dict, camera: Camera):
    """Depth and normals as the reference sees them: read back from the case's float32 files."""
    depth = read_depth(d / "depth.exr", camera=camera)
    normals = None
    if case["normals"] == "given":
        normals = read_normals(d / "normals.exr", depth=depth, camera=camera)
    return depth, normals


def write_case(root: Path, case: dict) -> Path:
    d = root / case["name"]
    d.mkdir()
    cam = cameras()[case["camera"]]
    depth, normals = cast(cam)
    write_exr(d / "depth.exr", {"Z": depth})
    if case["normals"] == "given":
        write_exr(d / "normals.exr", {"N.X": normals[..., 0], "N.Y": normals[..., 1], "N.Z": normals[..., 2]})
    save_camera(d / "camera.json", cam)
    params: HBAOParams = case["params"]
    _write_json(d / "params.json", _params_dict(params))
    if case["blur"] is not None:
        _write_json(d / "blur.json", case["blur"].to_dict())
    tex = _noise_of(params)
    write_exr(d / "noise.exr", {"R": tex[..., 0], "G": tex[..., 1]})
    _write_json(d / "case.json", {
        "name": case["name"], "description": case["description"], "camera": case["camera"],
        "resolution": case["resolution"], "normals": case["normals"], "blur": case["blur"] is not None,
        "dtype": "float64",
        "reference": "render(depth, camera, params, normals=normals, blur=blur, resolution=resolution, "
                     "dtype=float64, return_stages=True) on the float32 values stored in depth.exr/normals.exr",
    })
    depth, normals = load_case_inputs(d, case, cam)
    _ao, stages = render(depth, cam, params, normals=normals, blur=case["blur"], resolution=case["resolution"],
                         dtype=np.float64, workers=1, return_stages=True)
    write_stages(d / "stages", stages, meta={"case": case["name"]})
    return d


def _git_commit() -> str:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10)
        if r.returncode == 0 and r.stdout.strip():
            commit = r.stdout.strip()
            dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=ROOT, capture_output=True,
                                   text=True, timeout=10)
            return commit + ("+dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def generate(out: Path) -> dict:
    """Write every case and the manifest into ``out`` (created; must be missing or empty). Returns the manifest."""
    import OpenEXR

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"make_golden: {out} is not empty")
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for case in cases():
        write_case(out, case)
        names.append(case["name"])
    files = {}
    for p in sorted(out.rglob("*")):
        if p.is_file() and p.name != "manifest.json":
            files[p.relative_to(out).as_posix()] = content_sha256(p)
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "package_version": hbao_ref.__version__,
        "commit": _git_commit(),
        "generator": "scripts/make_golden.py",
        "command": "python scripts/make_golden.py",
        "checksum": "sha256 of the decoded content (hbao_ref.stages_io.content_sha256): EXR pixels per channel, "
                    "canonical JSON; not of the file bytes, which depend on the zlib build",
        "made_with": {"python": platform.python_version(), "numpy": np.__version__,
                      "OpenEXR": getattr(OpenEXR, "__version__", "?")},
        "image_size": [W, H],
        "cases": names,
        "files": files,
    }
    _write_json(out / "manifest.json", manifest)
    return manifest


def add_missing(dest: Path = GOLDEN) -> dict:
    """Add the cases that ``dest`` lacks, leaving every existing file byte for byte as it is.

    A full regeneration rewrites every file, and files whose values agree to 1e-12 (the test's rule) may
    still differ in their last bits across library versions; adding a case must not touch the others.
    The new cases are generated with the rest (in a temporary directory) and moved in; the manifest keeps
    its entries and gains the new cases and their files."""
    dest = Path(dest)
    old = json.loads((dest / "manifest.json").read_text(encoding="utf-8"))
    tmp = Path(tempfile.mkdtemp(prefix=".golden.", dir=dest.parent))
    try:
        fresh = generate(tmp / "golden")
        new = [c for c in fresh["cases"] if c not in old["cases"]]
        for c in new:
            shutil.move(str(tmp / "golden" / c), str(dest / c))
        files = dict(old["files"])
        files.update({f: h for f, h in fresh["files"].items() if f.split("/", 1)[0] in new})
        manifest = dict(old, cases=fresh["cases"], files=dict(sorted(files.items())))
        _write_json(dest / "manifest.json", manifest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest


def regenerate(dest: Path = GOLDEN) -> dict:
    """Regenerate ``dest`` completely: build in a sibling temporary directory, then swap it in."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".golden.", dir=dest.parent))
    try:
        manifest = generate(tmp / "golden")
        old = None
        if dest.exists():
            old = dest.parent / f"{tmp.name}.old"
            os.replace(dest, old)
        os.replace(tmp / "golden", dest)
        if old is not None:
            shutil.rmtree(old)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest


# =============================================================================================
# The measurements of docs/tolerances.md
# =============================================================================================


def _stats(a32, a64, fg):
    e = np.abs(a32.astype(np.float64) - a64)[fg]
    return dict(max=float(e.max()), rmse=float(np.sqrt(np.mean(e * e))), p999=float(np.percentile(e, 99.9)),
                frac_1e4=float(np.mean(e > 1e-4)), frac_1e3=float(np.mean(e > 1e-3)), n=int(e.size))


def _snapped_texels(depth, cam, params, normals, dtype):
    """Every sample's snapped texel (flat index), keyed by (first pixel of tile, call), for one dtype.

    Wraps ``march.TileConstants.sample`` (which receives the continuous sample position ``(x, y)``
    and snaps it to ``floor`` of the position clamped to the image).
    """
    from hbao_ref import march, tiles

    got = {}
    orig = march.TileConstants.sample
    calls = {}

    def update(self, n, ox, oy, *args, **kwargs):
        # The texel the estimator snaps to: (i, j) + floor(0.5 + offset), clamped (docs/algorithm.md).
        W, H = self.width, self.height
        col = np.clip(self.col[:n] + np.floor(ox + 0.5), 0, W - 1).astype(np.int64)
        row = np.clip(self.row[:n] + np.floor(oy + 0.5), 0, H - 1).astype(np.int64)
        key = int(self.idx[0])
        c = calls.get(key, 0)
        calls[key] = c + 1
        got[(key, c)] = (self.idx[:n].copy(), row * W + col)
        return orig(self, n, ox, oy, *args, **kwargs)

    march.TileConstants.sample = update
    tile = tiles.TILE
    tiles.TILE = 16384  # the same tiles in both precisions, so calls pair up
    try:
        hbao_ref.hbao(depth, cam, params, normals=normals, dtype=dtype, workers=1)
    finally:
        march.TileConstants.sample = orig
        tiles.TILE = tile
    return got


def measure(scenes=("bunny", "dragon", "armadillo", "blender")) -> None:
    """Print float32-vs-float64 differences (raw and blurred AO) and snapping flips."""
    from hbao_ref.io import load_camera

    rows = []
    with tempfile.TemporaryDirectory() as t:
        for case in cases():
            d = write_case(Path(t), case)
            cam = cameras()[case["camera"]]
            depth, normals = load_case_inputs(d, case, cam)
            rows.append((f"golden {case['name']}", depth, cam, normals, case["params"], case["blur"],
                         case["resolution"]))
    for s in scenes:
        sd = ROOT / "data" / s
        if not (sd / "camera.json").is_file():
            continue
        cf = load_camera(sd / "camera.json")
        if (sd / "depth.exr").is_file():
            depth = read_depth(sd / "depth.exr", camera=cf.camera)
            normals = read_normals(sd / "normals.exr", depth=depth, camera=cf.camera)
        else:
            depth = read_depth(sd / "render.exr", camera=cf.camera)
            normals = read_normals(sd / "render.exr", depth=depth, camera=cf.camera, encoding="world",
                                   camera_to_world=cf.camera_to_world)
        p = HBAOParams(radius=0.25)  # the CLI demo's radius for the bundled scenes (about 2 units deep)
        rows.append((f"scene {s} (defaults, R 0.25)", depth, cf.camera, normals, p, SEED_BLUR, "full"))
        rows.append((f"scene {s} (8 dir x 8 steps, R 0.5)", depth, cf.camera, normals,
                     HBAOParams(radius=0.5, directions=8, steps=8), SEED_BLUR, "full"))
    print("| case | px | raw max | raw RMSE | raw p99.9 | raw frac>1e-4 | raw frac>1e-3 | blurred max | "
          "blurred RMSE | blurred frac>1e-4 | samples | flips | flips/sample |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, depth, cam, normals, params, blur, res in rows:
        out = {}
        for dt in (np.float32, np.float64):
            _, st = render(depth, cam, params, normals=normals, blur=blur, resolution=res, dtype=dt,
                           return_stages=True)
            out[dt] = st
        fg_raw = np.isfinite(out[np.float64]["radius_px"]) & (out[np.float64]["radius_px"] > 0)
        fg = np.isfinite(depth) & (depth > 0) & (depth < params.background_depth)
        r = _stats(out[np.float32]["raw_ao"], out[np.float64]["raw_ao"], fg_raw)
        b = _stats(out[np.float32]["blurred_ao"], out[np.float64]["blurred_ao"], fg)
        flips = samples = 0
        if res == "full":
            s32 = _snapped_texels(depth, cam, params, normals, np.float32)
            s64 = _snapped_texels(depth, cam, params, normals, np.float64)
            for key, (i64, t64) in s64.items():
                i32, t32 = s32[key]
                assert np.array_equal(i32, i64)
                samples += t64.size
                flips += int(np.count_nonzero(t32 != t64))
        fl = f"{samples} | {flips} | {flips / samples:.2e}" if samples else "- | - | -"
        print(f"| {name} | {r['n']} | {r['max']:.2e} | {r['rmse']:.2e} | {r['p999']:.2e} | {r['frac_1e4']:.2e} | "
              f"{r['frac_1e3']:.2e} | {b['max']:.2e} | {b['rmse']:.2e} | {b['frac_1e4']:.2e} | {fl} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help=f"output directory (default: replace {GOLDEN.relative_to(ROOT)})")
    ap.add_argument("--measure", action="store_true", help="print the float32-vs-float64 tables of docs/tolerances.md")
    ap.add_argument("--add-missing", action="store_true",
                    help=f"only add the cases {GOLDEN.relative_to(ROOT)} lacks (every existing file kept byte for byte)")
    args = ap.parse_args(argv)
    if args.measure:
        measure()
        return 0
    if args.add_missing:
        m = add_missing(GOLDEN)
        where = GOLDEN
    elif args.out is None:
        m = regenerate(GOLDEN)
        where = GOLDEN
    else:
        m = generate(args.out)
        where = args.out
    total = sum(p.stat().st_size for p in Path(where).rglob("*") if p.is_file())
    print(f"make_golden: {len(m['cases'])} cases, {len(m['files'])} files, {total / 1024:.0f} KiB in {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
