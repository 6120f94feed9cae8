"""The issue-7 yardstick: a straightforward single-threaded C (-O3) loop of the same pipeline.

Run:  python bench/c_baseline.py [--runs 5] [--out bench/results/c_baseline.json]

Builds bench/c_baseline/hbao_c.c with the system C compiler (gcc -O3, no -ffast-math, no
threads), checks on the benchmark scene that it computes what hbao_ref computes (AO and the
blurred result against hbao_ref in float64), then times it beside hbao_ref's float32 pipeline on
the same machine, alternating, median of ``--runs`` after a warm-up. Issue 7's targets were set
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
from hbao_ref.estimator import _resolve_noise  # noqa: E402
from hbao_ref.noise import tile_noise  # noqa: E402
from hbao_ref.synthetic import sphere_scene  # noqa: E402
from perf import RADIUS, machine  # noqa: E402

D = ctypes.POINTER(ctypes.c_double)


def build(tmp: Path):
    so = tmp / "hbao_c.so"
    cmd = ["gcc", "-O3", "-shared", "-fPIC", "-o", str(so), str(ROOT / "bench" / "c_baseline" / "hbao_c.c"), "-lm"]
    subprocess.run(cmd, check=True)
    lib = ctypes.CDLL(str(so))
    lib.hbao_c.argtypes = [ctypes.c_int, ctypes.c_int, D, D, D, D] + [ctypes.c_double] * 5 + [ctypes.c_int] * 2 + [
        ctypes.c_double, D]
    lib.blur_c.argtypes = [ctypes.c_int, ctypes.c_int, D, D, ctypes.c_int, ctypes.c_double, D]
    version = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return lib, " ".join(cmd[:3]) + " ...", version


def ptr(a):
    return a.ctypes.data_as(D)


def c_pipeline(lib, depth, camera, normals, p: HBAOParams, blur: BlurParams):
    """The C loop's two stages on one scene: ``(run_ao, run_blur, ao, blurred)``.

    ``run_ao()`` fills ``ao`` and ``run_blur()`` fills ``blurred`` from it (float64 (H, W) arrays),
    with hbao_ref's per-pixel noise, so the timing loop and the test call the same thing.
    """
    H, W = depth.shape
    rows, cols = np.divmod(np.arange(H * W), W)
    rot, jit = (np.ascontiguousarray(a, dtype=np.float64) for a in tile_noise(_resolve_noise(p, None), rows, cols))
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
    blur = BlurParams()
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
