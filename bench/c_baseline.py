"""The issue-7 yardstick: a straightforward single-threaded C (-O3) loop of the same pipeline.

Run:  python bench/c_baseline.py [--runs 5] [--out bench/results/c_baseline.json]

Builds bench/c_baseline/hbao_c.c with the system C compiler (gcc -O3, no -ffast-math, no
threads), checks on the benchmark scene that it computes what hbao_ref computes (AO and the
blurred result against hbao_ref in float64), then times it beside hbao_ref's float32 pipeline on
the same machine, alternating, median of ``--runs`` after a warm-up. The targets were set
against such a loop ("about 1.3-1.5 s" full resolution on its machine class); this measures the
loop on whatever machine runs the benchmark. Results in docs/performance.md.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

import hbao_ref  # noqa: E402
from hbao_ref import BlurParams, HBAOParams, render  # noqa: E402
from hbao_ref.noise import resolve_noise  # noqa: E402
from hbao_ref.noise import tile_noise  # noqa: E402
from hbao_ref.synthetic import sphere_scene  # noqa: E402
from common import RADIUS, machine  # noqa: E402

D = ctypes.POINTER(ctypes.c_double)
F = ctypes.POINTER(ctypes.c_float)
#: The float32 loop's compiler command: -march=native, no -ffast-math.
CFLAGS32 = ["-O3", "-march=native"]
#: The same source with its row loops split across threads (``#pragma omp parallel for``).
OPENMP = ["-fopenmp"]
#: The two formulations of the float32 loop (bench/c_baseline/hbao_c32.c): name -> (HBAOParams overrides, code).
FORMULATIONS = {"default": ({}, 0), "seed": ({"angle_bias_mode": "tangent", "tangent": "direction"}, 1)}


#: The double loop's compiler flags: -O3 only.
CFLAGS = ["-O3"]


def _build(tmp: Path, name: str, flags, argtypes: dict):
    """Compile bench/c_baseline/<name>.c into ``tmp`` (gcc ``flags`` -shared -fPIC), load it and set the
    ``argtypes`` of its functions: ``(lib, command, compiler version)``, the command as its first three
    words and "..."."""
    so = tmp / f"{name}{'_omp' if '-fopenmp' in flags else ''}.so"
    cmd = ["gcc", *flags, "-shared", "-fPIC", "-o", str(so), str(ROOT / "bench" / "c_baseline" / f"{name}.c"), "-lm"]
    subprocess.run(cmd, check=True)
    lib = ctypes.CDLL(str(so))
    for fn, types in argtypes.items():
        getattr(lib, fn).argtypes = types
    version = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return lib, " ".join(cmd[:1 + len(flags)]) + " ...", version


def build(tmp: Path):
    """Build bench/c_baseline/hbao_c.c (gcc -O3, double): ``(lib, command, compiler version)``."""
    i, d = ctypes.c_int, ctypes.c_double
    return _build(tmp, "hbao_c", CFLAGS, {"hbao_c": [i, i, D, D, D, D] + [d] * 5 + [i] * 2 + [d, D],
                                          "blur_c": [i, i, D, D, i, d, D]})


def build32(tmp: Path, *, openmp: bool = False):
    """Build bench/c_baseline/hbao_c32.c (gcc -O3 -march=native, and -fopenmp with ``openmp``):
    ``(lib, command, compiler version)``. The OpenMP build uses ``OMP_NUM_THREADS`` threads (default:
    every core)."""
    i, f = ctypes.c_int, ctypes.c_float
    return _build(tmp, "hbao_c32", CFLAGS32 + (OPENMP if openmp else []), {"hbao_c32": [i, i, F, F, F, F, F, F] + [f] * 5 + [i, i, f, i, F],
                                              "blur_c32": [i, i, F, F, i, f, F],
                                              "downsample_c32": [i, i, F, F, F, F],
                                              "upsample_c32": [i, i, F, F, F, i, f, F]})


def ptr(a):
    return a.ctypes.data_as(D)


def fptr(a):
    return None if a is None else a.ctypes.data_as(F)


def _f32(a):
    return np.ascontiguousarray(a, dtype=np.float32)


def _noise32(p: HBAOParams, H, W):
    rows, cols = np.divmod(np.arange(H * W), W)
    return tuple(_f32(a) for a in tile_noise(resolve_noise(p, None), rows, cols))


def _tangents32(depth, camera, normals, p: HBAOParams):
    """The per-pixel dPdu, dPdv of ``tangent="direction"`` from hbao_ref (inputs of the seed formulation)."""
    from hbao_ref.prepare import prepare_params

    prep = prepare_params(depth, camera, p, normals, np.float32)
    H, W = camera.shape
    tu, tv = np.zeros((H * W, 3), np.float32), np.zeros((H * W, 3), np.float32)
    idx = np.flatnonzero(~prep.background)
    with np.errstate(all="ignore"):
        P, _, nrm = prep.geometry_at(idx)
        a, b = prep.tangents_at(idx, nrm, P)
    tu[idx], tv[idx] = np.stack(a, axis=-1), np.stack(b, axis=-1)
    return tu, tv


def c32_pipeline(lib, depth, camera, normals, p: HBAOParams, blur: BlurParams, formulation="default",
                 resolution="full"):
    """The float32 C loop's pipeline on one scene: ``(run, ao, out)``.

    ``run()`` computes the AO (``ao``, at its own resolution) and the blurred or upsampled result
    (``out``, float32 (H, W)); at half resolution it includes the 2x2 downsampling. What is not
    timed, done here once: the noise per pixel and, for the seed's formulation, the tangent basis
    (from hbao_ref, like the normals an input of the loop). ``p`` must be the formulation's
    parameters (``p.replace(**FORMULATIONS[formulation][0])``).
    """
    from hbao_ref import downsample_depth, half_camera

    code = FORMULATIONS[formulation][1]
    H, W = depth.shape
    d32 = _f32(np.where(np.isfinite(depth), depth, np.inf))
    n32 = _f32(np.nan_to_num(normals))
    out = np.empty((H, W), np.float32)
    if resolution == "full":
        cam, dd, nn = camera, d32, n32
    else:
        cam = half_camera(camera)
        dh, nh = downsample_depth(depth, normals=normals)
        dd, nn = np.empty(cam.shape, np.float32), np.empty(cam.shape + (3,), np.float32)
    h, w = cam.shape
    rot, jit = _noise32(p, h, w)
    tu = tv = None
    if code == 1:
        tu, tv = _tangents32(depth if resolution == "full" else dh, cam,
                             normals if resolution == "full" else nh, p)
    ao = np.empty((h, w), np.float32)

    def downsample():
        lib.downsample_c32(H, W, fptr(d32), fptr(n32), fptr(dd), fptr(nn))

    def estimate():
        lib.hbao_c32(h, w, fptr(dd), fptr(nn), fptr(tu), fptr(tv), fptr(rot), fptr(jit), cam.fx, cam.fy, cam.cx,
                     cam.cy, p.radius, p.directions, p.steps, p.angle_bias_deg, code, fptr(ao))

    def filt():
        if resolution == "full":
            lib.blur_c32(H, W, fptr(ao), fptr(d32), blur.radius_px, blur.sigma_range, fptr(out))
        else:
            lib.upsample_c32(H, W, fptr(ao), fptr(dd), fptr(d32), blur.radius_px, blur.sigma_range, fptr(out))

    parts = ([("downsampling", downsample)] if resolution != "full" else []) + [("AO", estimate), ("blur", filt)]

    def run():
        for _, f in parts:
            f()

    run.parts = parts  # (name, call) in order: what bench/omp_parts.py times one by one
    return run, ao, out


def c_pipeline(lib, depth, camera, normals, p: HBAOParams, blur: BlurParams):
    """The C loop's two stages on one scene: ``(run_ao, run_blur, ao, blurred)``.

    ``run_ao()`` fills ``ao`` and ``run_blur()`` fills ``blurred`` from it (float64 (H, W) arrays),
    with hbao_ref's per-pixel noise, so the timing loop and the test call the same thing.
    """
    H, W = depth.shape
    rows, cols = np.divmod(np.arange(H * W), W)
    rot, jit = (np.ascontiguousarray(a, dtype=np.float64) for a in tile_noise(resolve_noise(p, None), rows, cols))
    dd = np.ascontiguousarray(depth, dtype=np.float64)
    nrm = np.ascontiguousarray(np.nan_to_num(normals), dtype=np.float64)
    ao, blurred = np.empty((H, W)), np.empty((H, W))

    def run_ao():
        lib.hbao_c(H, W, ptr(dd), ptr(nrm), ptr(rot), ptr(jit), camera.fx, camera.fy, camera.cx, camera.cy, p.radius,
                   p.directions, p.steps, p.angle_bias_deg, ptr(ao))

    def run_blur():
        lib.blur_c(H, W, ptr(ao), ptr(dd), blur.radius_px, blur.sigma_range, ptr(blurred))

    return run_ao, run_blur, ao, blurred


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--size", default="1600x1200")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "c_baseline.json"))
    args = ap.parse_args(argv)
    W, H = (int(v) for v in args.size.split("x"))
    d, cam, n = sphere_scene(W, H)
    p = HBAOParams(radius=RADIUS)
    blur = BlurParams(radius_px=7)  # the seed's 15x15 (BlurParams() is 3x3)
    with tempfile.TemporaryDirectory() as tmp:
        lib, cmd, cc = build(Path(tmp))
        c_ao, c_blur, ao_c, out_c = c_pipeline(lib, d, cam, n, p, blur)
        c_ao()
        c_blur()
        ref_ao = hbao_ref.hbao(d, cam, p, normals=n)
        ref = render(d, cam, p, normals=n, blur=blur)
        check = {"ao_max_abs_diff": float(np.max(np.abs(ao_c - ref_ao))),
                 "ao_frac_within_1e-6": float(np.mean(np.abs(ao_c - ref_ao) <= 1e-6)),
                 "blurred_max_abs_diff": float(np.max(np.abs(out_c - ref)))}
        print(json.dumps(check))
        fns = {"C AO (1 thread)": c_ao, "C blur (1 thread)": c_blur,
               "hbao_ref full AO + blur, float32": lambda: render(d, cam, p, normals=n, blur=blur, dtype=np.float32)}
        times = {k: [] for k in fns}
        for r in range(args.runs + 1):
            for k, f in fns.items():
                t = time.perf_counter()
                f()
                if r:
                    times[k].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    med["C full AO + blur (1 thread)"] = med["C AO (1 thread)"] + med["C blur (1 thread)"]
    for k, v in med.items():
        print(f"{k:<40s} {v:7.3f} s")
    out = {"machine": machine(), "compiler": cc, "command": cmd, "size": [W, H], "params": p.to_dict(),
           "blur": blur.to_dict(), "check": check, "median_s": med, "all_s": times}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
