"""Stress report for hbao-ref: every robustness scenario, its worst case, pass/fail.

    .venv/bin/python bench/stress.py            # full report (80 s on 2 cores)
    .venv/bin/python bench/stress.py --quick    # fewer fuzz cases and scales

Prints a Markdown table: scenario, worst error or invariant violation found, the bound, pass/fail.
The bounds (``BOUNDS``) are the ones ``tests/test_stress.py`` enforces; each is derived or measured
in ``docs/stability.md``, which also carries the latest output of this script. Every scenario runs
with NumPy warnings turned into errors, so a warning counts as a violation.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from hbao_ref import BlurParams, Camera, HBAOParams, converged_hbao, hbao, render  # noqa: E402
from hbao_ref import io as hio  # noqa: E402

#: Bounds used by tests/test_stress.py and this report; derivations and measurements: docs/stability.md.
BOUNDS = {
    # scale invariance, depth and radius times k, k = 1e-6 .. 1e7
    "scale_f64_exact_input_max": 1e-12,  # float64 depth * k in float64; measured 2.6e-14
    "scale_f32_exact_input_max": 1e-6,  # float32 working dtype, float64 input; measured 0
    "scale_rounded_input_max": 1e-2,  # depth rounded to float32 after * k; measured 2.1e-3
    "scale_rounded_input_tol": 1e-4,  # ... and |dA| > this on at most the fraction below
    "scale_rounded_input_frac": 1e-4,  # measured 1.5e-6 (>= 99.9998 % of pixels within 1e-4)
    # grazing planes, bias 0, tilt <= 89.9 deg, pixels with two usable axes
    "graze_f64": 1e-10,  # measured 1.0e-12
    "graze_f32_persp": 2e-5,  # measured 3.8e-6; scale fy * eps32 = 2.5e-6
    "graze_f32_ortho": 2e-4,  # measured 4.4e-5; scale |P|/R * R_px * eps32 = 7.2e-5
    # float32 against float64 on the bundled scenes (radius 0.5, bias 0 and 30)
    "f32_f64_hbao_max": 5e-2,  # measured 2.0e-2 (one bias-0 pixel of bunny; 1.6e-7 with bias 30)
    "f32_f64_hbao_rms": 3e-4,  # measured 7.5e-5
    "f32_f64_render_max": 1e-3,  # measured 2.3e-4
    "f32_f64_render_rms": 3e-5,  # measured 6.4e-6
}

SCENES = ("bunny", "dragon", "armadillo", "blender")
SPECIALS = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, -1e30, 5e-324, 1e-310, 1e-45, 1e-38, 1e-30,
                     1e30, 3.4e38, 3.5e38, 1e300])


def load_scene(name):
    """``(depth, camera, normals)`` of a bundled scene, read through hbao_ref.io."""
    data = ROOT / "data" / name
    if name == "blender":
        cf = hio.load_camera(data / "camera.json")
        d = hio.read_depth(data / "render.exr", camera=cf.camera)
        n = hio.read_normals(data / "render.exr", depth=d, camera=cf.camera, encoding="world",
                             camera_to_world=cf.camera_to_world)
        return d, cf.camera, n
    cam = hio.load_camera(data / "camera.json").camera
    d = hio.read_depth(data / "depth.exr", camera=cam)
    return d, cam, hio.read_normals(data / "normals.exr", depth=d, camera=cam)


def one_axis_pixels(depth):
    """Valid pixels with no usable neighbour along one image axis (normal from the one-axis fallback)."""
    v = np.isfinite(depth) & (depth > 0)
    p = np.pad(v, 1, constant_values=False)
    horiz = p[1:-1, :-2] | p[1:-1, 2:]
    vert = p[:-2, 1:-1] | p[2:, 1:-1]
    return v & ~(horiz & vert)


def background(depth, background_depth=math.inf):
    d = np.asarray(depth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(d) | ~(d > 0) | (d >= background_depth)


def check_output(a, depth, background_depth, dtype):
    """Number of invariant violations of one output: non-finite, outside [0, 1], background != 1, dtype."""
    a = np.asarray(a)
    bad = int(np.sum(~np.isfinite(a))) + int(np.sum(a < 0)) + int(np.sum(a > 1))
    bad += int(np.sum(a[background(depth, background_depth)] != 1))
    return bad + int(a.dtype != np.dtype(dtype))


# ------------------------------------------------------------------------------------------ scenarios

def random_case(rng):
    """A random small depth image with special values, camera, params and normals (the fuzz of row 1)."""
    H, W = (int(x) for x in rng.integers(1, 13, 2))
    scale = 10.0 ** rng.uniform(-30, 30)
    d = scale * (1 + rng.random((H, W)))
    mode = int(rng.integers(0, 4))
    if mode >= 1:
        m = rng.random((H, W)) < rng.random()
        d[m] = rng.choice(SPECIALS, int(m.sum()))
    if mode == 3:  # a single valid pixel
        d = np.full((H, W), rng.choice(SPECIALS))
        d.flat[rng.integers(d.size)] = scale
    if rng.random() < 0.3:
        cam = Camera.orthographic(scale * 10 ** rng.uniform(-2, 2), W, H)
    else:
        cam = Camera.perspective(float(rng.uniform(0.5, 179.5)), W, H)
    p = HBAOParams(radius=scale * 10 ** rng.uniform(-6, 6), directions=int(rng.integers(1, 5)),
                   steps=int(rng.integers(1, 5)), angle_bias_deg=float(rng.choice([0.0, rng.uniform(0, 89.99)])),
                   falloff=str(rng.choice(["quadratic", "none"])),
                   max_radius_px=None if rng.random() < 0.5 else float(rng.uniform(1, 20)),
                   offscreen=str(rng.choice(["clamp", "skip"])), noise=str(rng.choice(["texture", "none"])),
                   background_depth=float(rng.choice([np.inf, scale * 1.5])))
    normals = None
    if rng.random() < 0.4:
        normals = rng.standard_normal((H, W, 3)) * 10 ** rng.uniform(-10, 10)
        m = rng.random((H, W)) < 0.3
        normals[m] = rng.choice([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, 1e300], (int(m.sum()), 3))
    return d, cam, p, normals


def scenario_bad_depth(n_cases, seed=0):
    rng = np.random.default_rng(seed)
    bad = 0
    for _ in range(n_cases):
        d, cam, p, normals = random_case(rng)
        dt = rng.choice([np.float32, np.float64])
        which = int(rng.integers(0, 4))
        try:
            if which == 0:
                a = hbao(d, cam, p, normals=normals, dtype=dt)
            elif which == 1:
                a = render(d, cam, p, normals=normals, dtype=dt, blur=BlurParams(radius_px=int(rng.integers(0, 4))))
            elif which == 2:
                a = render(d, cam, p, normals=normals, dtype=dt, resolution="half")
            else:
                a = converged_hbao(d, cam, p.replace(max_radius_px=30.0), directions=8, normals=normals, dtype=dt)
            bad += check_output(a, d, p.background_depth, dt) > 0
        except Exception:  # a warning (turned into an error) or any exception is a violation
            bad += 1
    return bad


def scale_errors(names, ks, dtypes=(np.float64, np.float32), rounded=False):
    """Worst |A(d k, R k) - A(d, R)| and the fraction of valid pixels above BOUNDS['scale_rounded_input_tol']."""
    out = {}
    tol = BOUNDS["scale_rounded_input_tol"]
    for name in names:
        d, cam, n = load_scene(name)
        fg = np.isfinite(d)
        base_d = d.astype(np.float32) if rounded else d
        for dt in dtypes:
            for nn in (None, n):
                p = HBAOParams(radius=0.5)
                a0 = hbao(base_d, cam, p, normals=nn, dtype=dt).astype(np.float64)
                for k in ks:
                    dk = base_d * np.float32(k) if rounded else d * k
                    e = np.abs(hbao(dk, cam, p.replace(radius=0.5 * k), normals=nn, dtype=dt) - a0)[fg]
                    r = out.setdefault(np.dtype(dt).name, [0.0, 0, 0])
                    r[0] = max(r[0], float(e.max()))
                    r[1] += int(np.sum(e > tol))
                    r[2] += e.size
    return {k: (v[0], v[1] / v[2]) for k, v in out.items()}


def plane_case(tilt, az, ortho):
    from scenes import plane_depth, tilted_normal

    W, H = 64, 48
    n = tilted_normal(tilt, az)
    if ortho:
        cam = Camera.orthographic(4.0, W, H)
        depth = plane_depth(cam, n, [0, 0, -100.0])
        R = 0.5
    else:
        cam = Camera.perspective(60.0, W, H)
        depth = plane_depth(cam, n, [0, 0, -5.0])
        R = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        depth[~(depth > 0)] = np.inf  # where a grazing plane is behind the camera the pixel sees sky
    return depth, cam, n, R


GRAZE_PARAMS = (dict(angle_bias_deg=0.0, directions=8, steps=8),
                dict(angle_bias_deg=0.0, directions=5, steps=12, falloff="none", offscreen="skip", seed=3))


def graze_errors(tilts, azimuths):
    """Worst false occlusion 1 - A over two-axis pixels of tilted planes, per (projection, working dtype)."""
    out = {}
    one_axis_worst = 0.0
    for tilt in tilts:
        for az in azimuths:
            for ortho in (False, True):
                depth, cam, n, R = plane_case(tilt, az, ortho)
                ex = one_axis_pixels(depth)
                for given in (False, True):
                    nn = np.broadcast_to(n, depth.shape + (3,)) if given else None
                    for dt in (np.float64, np.float32):
                        for kw in GRAZE_PARAMS:
                            for din in (np.float64, np.float32):
                                A = hbao(depth.astype(din), cam, HBAOParams(radius=R, **kw), normals=nn, dtype=dt)
                                key = ("ortho" if ortho else "persp",
                                       "float32" if (dt is np.float32 or din is np.float32) else "float64")
                                out[key] = max(out.get(key, 0.0), float(1 - A[~ex].min()))
                                if ex.any():
                                    one_axis_worst = max(one_axis_worst, float(1 - A[ex].min()))
    return out, one_axis_worst


def degenerate_normals_error():
    """Max |A - A_rule| where normals are zero, NaN, inf, scaled or flipped (the documented rule)."""
    from scenes import random_normals, random_scene

    rng = np.random.default_rng(7)
    worst = 0.0
    for ortho in (False, True):
        d, cam = random_scene(rng, H=12, W=12, ortho=ortho)
        n = random_normals(rng, d.shape)
        p = HBAOParams(radius=1.5, angle_bias_deg=10.0)
        ref_given = hbao(d, cam, p, normals=n)
        ref_recon = hbao(d, cam, p)
        for scale in (1e-5, 3.0, 1e300, 1.7e308):  # unnormalised but long enough: divided by the length
            worst = max(worst, float(np.abs(hbao(d, cam, p, normals=n * scale) - ref_given).max()))
        worst = max(worst, float(np.abs(hbao(d, cam, p, normals=n * 1e-300) - ref_recon).max()))  # too short
        worst = max(worst, float(np.abs(hbao(d, cam, p, normals=-n) - ref_given).max()))  # facing away: flipped
        for bad in (0.0, np.nan, np.inf, 1e-7):  # not finite or shorter than 1e-6: reconstructed
            worst = max(worst, float(np.abs(hbao(d, cam, p, normals=np.full(d.shape + (3,), bad)) - ref_recon).max()))
    return worst


def degenerate_sizes_violations():
    bad = 0
    rng = np.random.default_rng(3)
    params = [HBAOParams(radius=1e-9), HBAOParams(radius=1e9), HBAOParams(directions=1, steps=1),
              HBAOParams(max_radius_px=1), HBAOParams(radius=1e9, max_radius_px=1)]
    for H, W in [(1, 1), (1, 7), (7, 1), (2, 2), (1, 2), (3, 1)]:
        for cam in (Camera.perspective(60, W, H), Camera.orthographic(1.0, W, H)):
            d = 1 + rng.random((H, W))
            for p in params:
                for res in ("full", "half"):
                    for dt in (np.float32, np.float64):
                        try:
                            bad += check_output(render(d, cam, p, resolution=res, dtype=dt), d, np.inf, dt) > 0
                            bad += check_output(hbao(d, cam, p, dtype=dt), d, np.inf, dt) > 0
                        except Exception:
                            bad += 1
            try:
                bad += check_output(converged_hbao(d, cam, HBAOParams(radius=1e6, max_radius_px=50.0), directions=16), d, np.inf,
                                    np.float64) > 0
            except Exception:
                bad += 1
    return bad


def input_type_violations():
    """Inputs of every accepted kind give the float64-C-contiguous result bit for bit; bool is rejected."""
    from scenes import random_scene

    rng = np.random.default_rng(9)
    d, cam = random_scene(rng, H=12, W=12, background=False)
    p = HBAOParams(radius=1.5)
    bad = 0
    for dt in (np.float32, np.float64):
        ref = hbao(d, cam, p, dtype=dt)
        variants = [np.asfortranarray(d), d[:, ::-1].copy()[:, ::-1], np.repeat(d, 2, axis=1)[:, ::2]]
        ro = d.copy()
        ro.flags.writeable = False
        variants.append(ro)
        with tempfile.TemporaryDirectory() as tmp:
            mm = np.memmap(os.path.join(tmp, "d.bin"), dtype=np.float64, mode="w+", shape=d.shape)
            mm[:] = d
            mm.flush()
            ro_mm = np.memmap(os.path.join(tmp, "d.bin"), dtype=np.float64, mode="r", shape=d.shape)
            variants += [mm, ro_mm]
            for v in variants:
                a = hbao(v, cam, p, dtype=dt)
                bad += (a.dtype != np.dtype(dt)) + (not np.array_equal(a, ref))
            del mm, ro_mm
        # float16 and integer depth: the same as their values converted to float64 first
        for conv in (d.astype(np.float16), np.round(d * 10).astype(np.int32), np.round(d * 10).astype(np.uint8)):
            cp = p if conv.dtype.kind == "f" else p.replace(radius=15.0)
            a = hbao(conv, cam, cp, dtype=dt)
            bad += (a.dtype != np.dtype(dt)) + (not np.array_equal(a, hbao(conv.astype(np.float64), cam, cp, dtype=dt)))
        try:
            hbao(d > 2, cam, p, dtype=dt)
            bad += 1
        except ValueError as e:
            bad += "depth" not in str(e)
    return bad


def radius_near_dbl_max_violations():
    """hbao with R = 1.7e308 (R * fy overflows in estimator.prepare): violations, warnings included."""
    bad = 0
    cam = Camera.perspective(60, 6, 5)
    d = 1e308 * (1 + 0.5 * np.random.default_rng(0).random((5, 6)))
    for dt in (np.float32, np.float64):
        try:
            bad += check_output(hbao(d, cam, HBAOParams(radius=1.7e308), dtype=dt), d, np.inf, dt) > 0
        except Exception:
            bad += 1
    return bad


def converged_beyond_image_samples():
    """Samples per direction converged_hbao takes on a 4x4 image with R_px ~ 2000 (W + H + 2 = 10 suffice)."""
    from hbao_ref.march import TileConstants

    calls = [0]
    orig = TileConstants.sample

    def counting(self, *a, **k):
        calls[0] += 1
        return orig(self, *a, **k)

    TileConstants.sample = counting
    try:
        cam = Camera.perspective(60, 4, 4)
        converged_hbao(1 + 0.1 * np.random.default_rng(0).random((4, 4)), cam, HBAOParams(radius=2000.0 / cam.fy, angle_bias_deg=0.0), directions=4)
    finally:
        TileConstants.sample = orig
    return calls[0] / 4


def f32_f64_errors(names):
    out = {"hbao": [0.0, 0.0], "render": [0.0, 0.0]}
    for name in names:
        d, cam, n = load_scene(name)
        fg = np.isfinite(d)
        for nn in (None, n):
            for bias in (0.0, 30.0):
                p = HBAOParams(radius=0.5, angle_bias_deg=bias)
                for what, f in (("hbao", lambda dt: hbao(d, cam, p, normals=nn, dtype=dt)),
                                ("render", lambda dt: render(d, cam, p, normals=nn, dtype=dt)),
                                ("render", lambda dt: render(d, cam, p, normals=nn, dtype=dt, resolution="half"))):
                    e = np.abs(f(np.float32).astype(np.float64) - f(np.float64))[fg]
                    out[what][0] = max(out[what][0], float(e.max()))
                    out[what][1] = max(out[what][1], float(np.sqrt(np.mean(e * e))))
    return out


INVALID = [
    (dict(radius=-1.0), "radius"), (dict(radius=float("nan")), "radius"), (dict(radius=0.0), "radius"),
    (dict(radius=float("inf")), "radius"), (dict(angle_bias_deg=-0.1), "angle_bias_deg"),
    (dict(angle_bias_deg=90.0), "angle_bias_deg"), (dict(angle_bias_deg=float("nan")), "angle_bias_deg"),
    (dict(falloff="cubic"), "falloff"), (dict(directions=0), "directions"), (dict(steps=0), "steps"),
    (dict(max_radius_px=0.5), "max_radius_px"), (dict(offscreen="wrap"), "offscreen"),
    (dict(background_depth=0.0), "background_depth"),
]
INVALID_BLUR = [(dict(radius_px=-1), "radius_px"), (dict(sigma_range=0.0), "sigma_range"),
                (dict(sigma_range=float("nan")), "sigma_range"), (dict(sigma_spatial=-1.0), "sigma_spatial"),
                (dict(range_mode="log"), "range_mode"), (dict(border="wrap"), "border")]
INVALID_FOVY = [0.0, 180.0, -10.0, 200.0, float("nan"), float("inf")]


def invalid_param_violations():
    """Cases that do not raise ValueError naming the parameter (construction and API)."""
    bad = 0
    d = np.ones((4, 4))
    cam = Camera.perspective(60, 4, 4)

    def expect(fn, name):
        try:
            fn()
        except ValueError as e:
            return int(name not in str(e))
        return 1

    for kw, name in INVALID:
        bad += expect(lambda: HBAOParams(**kw), name)
        bad += expect(lambda: HBAOParams.from_dict(dict(kw)), name)
        bad += expect(lambda: HBAOParams().replace(**kw), name)
        if {"radius", "angle_bias_deg", "falloff"} & set(kw):  # converged_hbao's keyword API
            bad += expect(lambda: converged_hbao(d, cam, HBAOParams(**{"radius": 1.0, **kw})), name)
    for kw, name in INVALID_BLUR:
        bad += expect(lambda: BlurParams(**kw), name)  # the blur takes its settings only as a BlurParams
    for f in INVALID_FOVY:
        bad += expect(lambda: Camera.perspective(f, 4, 4), "fovy_deg")
    return bad


def file_violations():
    """File cases that do not raise InputError naming the file, or that leave a file behind."""
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        good = tmp / "good.exr"
        hio.write_exr(good, {"Z": np.full((8, 8), 2.0, np.float32)})
        raw = good.read_bytes()
        cases = {
            "empty.exr": b"",
            "text.exr": b"this is not an image\n",
            "magic_only.exr": raw[:4],
            "header_cut.exr": raw[:40],
            "truncated.exr": raw[: len(raw) - 30],
            "half.exr": raw[: len(raw) // 2],
            "fake.png": b"\x89PNG\r\n\x1a\n" + b"\0" * 20,
        }
        for name, data in cases.items():
            (tmp / name).write_bytes(data)
        nochan = tmp / "nochan.exr"
        hio.write_exr(nochan, {"foo": np.ones((4, 4), np.float32)})
        paths = [tmp / n for n in cases] + [nochan, tmp / "missing.exr", tmp]
        for pth in paths:
            for fn in (lambda q: hio.read_depth(q), lambda q: hio.read_normals(q, depth=np.ones((8, 8)),
                                                                                 camera=Camera.perspective(60, 8, 8))):
                try:
                    fn(pth)
                    bad += 1
                except hio.InputError as e:
                    bad += str(pth) not in str(e)
                except Exception:
                    bad += 1
        before = sorted(os.listdir(tmp))
        for ao in (np.full((4, 4), np.nan), np.full((4, 4), 2.0), np.ones((0, 4))):
            try:
                hio.write_ao_exr(tmp / "out.exr", ao)
                bad += 1
            except hio.InputError:
                pass
        bad += sorted(os.listdir(tmp)) != before  # nothing half-written, no temporary left
        old = hio.MAX_PIXELS
        try:
            hio.MAX_PIXELS = 63
            try:
                hio.read_depth(good)
                bad += 1
            except hio.InputError as e:
                bad += "too large" not in str(e) or str(good) not in str(e)
        finally:
            hio.MAX_PIXELS = old
    return bad


# ------------------------------------------------------------------------------------------ report

def run(quick=False):
    warnings.simplefilter("error")
    ks = [1e-6, 1e-3, 1e3, 1e7] if quick else [10.0 ** e for e in range(-6, 8)]
    names = SCENES[:1] if quick else SCENES
    rows = []

    def row(scenario, worst, bound, fmt="{:.3g}"):
        ok = worst <= bound
        rows.append((scenario, fmt.format(worst), fmt.format(bound), "pass" if ok else "FAIL"))

    t0 = time.time()
    n_fuzz = 150 if quick else 1500
    row(f"bad depth/params/normals fuzz ({n_fuzz} cases): violations", scenario_bad_depth(n_fuzz), 0, "{:d}")
    s = scale_errors(names, ks)
    row("scale k=1e-6..1e7, float64 input, float64: max |dA|", s["float64"][0], BOUNDS["scale_f64_exact_input_max"])
    row("scale k=1e-6..1e7, float64 input, float32: max |dA|", s["float32"][0], BOUNDS["scale_f32_exact_input_max"])
    s = scale_errors(names, ks, rounded=True)
    for dt in ("float64", "float32"):
        row(f"scale, depth rounded to float32, {dt}: max |dA|", s[dt][0], BOUNDS["scale_rounded_input_max"])
        row(f"scale, depth rounded to float32, {dt}: fraction |dA| > 1e-4", s[dt][1],
            BOUNDS["scale_rounded_input_frac"])
    tilts = [0, 45, 85, 89.5, 89.9] if quick else [0, 30, 60, 80, 85, 88, 89, 89.5, 89.8, 89.9]
    g, one_axis = graze_errors(tilts, [37, 143] if quick else [0, 37, 90, 143, 210, 300])
    row("grazing planes <= 89.9 deg, float64: max 1 - A", max(g[("persp", "float64")], g[("ortho", "float64")]),
        BOUNDS["graze_f64"])
    row("grazing planes, float32, perspective: max 1 - A", g[("persp", "float32")], BOUNDS["graze_f32_persp"])
    row("grazing planes, float32, orthographic: max 1 - A", g[("ortho", "float32")], BOUNDS["graze_f32_ortho"])
    rows.append(("grazing planes, one-axis pixels (excluded, documented fallback): max 1 - A",
                 f"{one_axis:.3g}", "-", "info"))
    row("degenerate normals vs documented rule: max |dA|", degenerate_normals_error(), 1e-12)
    row("degenerate sizes/params (1x1, 1xN, Nx1, 2x2, ...): violations", degenerate_sizes_violations(), 0, "{:d}")
    row("radius 1.7e308 (R * fy overflows): violations", radius_near_dbl_max_violations(),
        0, "{:d}")
    row("converged_hbao, R_px 2000 on 4x4: samples/direction",
        converged_beyond_image_samples(), 10, "{:.0f}")
    row("input types/layouts (f16, int, F-order, views, read-only, memmap, bool): violations",
        input_type_violations(), 0, "{:d}")
    e = f32_f64_errors(names)
    row("float32 vs float64, hbao: max |dA|", e["hbao"][0], BOUNDS["f32_f64_hbao_max"])
    row("float32 vs float64, hbao: RMS", e["hbao"][1], BOUNDS["f32_f64_hbao_rms"])
    row("float32 vs float64, render (full, half): max |dA|", e["render"][0], BOUNDS["f32_f64_render_max"])
    row("float32 vs float64, render (full, half): RMS", e["render"][1], BOUNDS["f32_f64_render_rms"])
    row("invalid parameters not raising ValueError naming them", invalid_param_violations(), 0, "{:d}")
    row("bad files not raising InputError naming them / half-written", file_violations(), 0, "{:d}")
    w = max(len(r[0]) for r in rows)
    print(f"| {'scenario':<{w}} | worst found | bound | result |")
    print(f"|{'-' * (w + 2)}|-------------|-------|--------|")
    for r in rows:
        print(f"| {r[0]:<{w}} | {r[1]} | {r[2]} | {r[3]} |")
    print(f"\n{'quick' if quick else 'full'} run, scenes: {', '.join(names)}; {time.time() - t0:.0f} s")
    return all(r[3] != "FAIL" for r in rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    sys.exit(0 if run(ap.parse_args().quick) else 1)
