#!/usr/bin/env python
"""The two truths of the bundled scenes (``data/<name>/``): ray-traced AO and converged HBAO.

Run from the repository root with the project venv (needs the ``truth`` extra)::

    .venv/bin/python scripts/make_truth.py            # remakes exactly the committed files
    .venv/bin/python scripts/make_truth.py bunny      # one scene
    .venv/bin/python scripts/make_truth.py --radius 0.5 --out /tmp/truths   # another radius, elsewhere

Every scene is read with ``hbao_ref.scenes.load_scene`` -- the very depth, camera
and normals the estimator is given (for ``blender/`` that is Cycles' Depth pass
and its world-space Normal pass turned into eye space) -- and the shading
points are ``Camera.eye_positions(depth)`` of the foreground pixels.  For each
scene it writes, with a ``.json`` beside each ``.exr`` holding every setting,
the command, versions, the machine and the run time:

``truth_uniform.exr``  (ray-traced truth; :func:`hbao_ref.truth.raytraced_ao`)
    Channels ``Y`` (accessibility ``A``, 1 = unoccluded, background exactly 1)
    and ``stderr`` (per-pixel Monte-Carlo standard error, background 0).
    Uniform (solid-angle) weighting -- HBAO's own definition -- with HBAO's
    default quadratic falloff ``W(r) = 1 - r^2``, radius ``R`` (default
    0.25), 1024 rays per pixel in 16 replicas, seed 0.  No angle bias: the ray
    tracer has none.

``converged_b30.exr``, ``converged_b0.exr``  (converged HBAO; :func:`hbao_ref.converged_hbao`)
    Channel ``Y``: the limit of the sampled estimator (256 directions, a
    sample at every texel) at the same radius and falloff, with angle bias 30
    degrees (``HBAOParams``' default: the reference for the sampling error of
    default-bias configurations) and 0 degrees (the reference for the
    screen-space model error against the ray-traced truth, which has no bias).
    The JSON records a convergence check: the same pixels (1000, random) at
    1024 directions.

The radius is the one the benchmark uses (``bench/run_bench.py`` reads it
back from these JSON files).  ``R = 0.25`` eye units projects to 15-49 px
(median 27-34 px) on these 320 x 240 scenes, 1.2-4 units deep.

All estimates are deterministic for given settings (the ray tracer's
randomisation is seeded; ``converged_hbao`` has no randomness), so the no-argument
command remakes the committed files exactly (up to the timing fields).
Definitions, sampling and error estimate of the ray tracer: ``hbao_ref.truth``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
SCENES = ("armadillo", "blender", "bunny", "dragon")

#: The AO radius of the bundled scenes' truths and of the benchmark (eye units).
DEFAULT_RADIUS = 0.25

#: Ray-traced truth settings (uniform weighting = HBAO's definition).
RAYTRACED = {"file": "truth_uniform", "weighting": "uniform", "falloff": "quadratic",
             "samples": 1024, "replicas": 16, "seed": 0}

#: Converged-HBAO truths: (file stem, angle bias in degrees, falloff).
CONVERGED = [("converged_b30", 30.0, "quadratic"), ("converged_b0", 0.0, "quadratic")]
CONVERGED_DIRECTIONS = 256
CHECK_DIRECTIONS = 1024
CHECK_PIXELS = 1000


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "embreex", "OpenEXR", "hbao-ref"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover
            out[pkg] = None
    return out


def _machine() -> dict:
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:  # pragma: no cover
        pass
    return {"cpu": model, "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "loadavg": [round(x, 2) for x in os.getloadavg()]}


def _command(argv) -> str:
    return " ".join(["python scripts/make_truth.py", *argv])


def load(name: str):
    """``(depth, camera, normals, foreground mask, eye positions)`` of a bundled scene."""
    os.environ.setdefault("HBAO_REF_DATA", str(DATA))
    try:
        from hbao_ref.scenes import load_scene
    except ImportError:  # older trees: the CLI held it
        from hbao_ref.cli import load_scene

    depth, cam, normals = load_scene(name)
    fg = np.isfinite(depth) & (depth > 0)
    bad = fg & (np.linalg.norm(normals, axis=-1) < 0.5)
    if np.any(bad):
        raise SystemExit(f"{name}: {int(bad.sum())} foreground pixel(s) without a normal")
    return depth, cam, normals, fg, cam.eye_positions(depth)


def make_raytraced(name: str, out: Path, *, radius: float, argv) -> dict:
    from hbao_ref import io
    from hbao_ref.truth import raytraced_ao

    depth, cam, normals, fg, P = load(name)
    tri = np.load(DATA / name / "scene.npz")["triangles"]
    s = RAYTRACED
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    A_fg, se_fg = raytraced_ao(tri, P[fg], normals[fg], radius=radius, falloff=s["falloff"],
                               weighting=s["weighting"], samples=s["samples"], replicas=s["replicas"],
                               seed=s["seed"])
    seconds = time.perf_counter() - t0
    A = np.ones(depth.shape)
    se = np.zeros(depth.shape)
    A[fg], se[fg] = A_fg, se_fg
    path = out / f"{s['file']}.exr"
    io.write_exr(path, {"Y": A, "stderr": se})
    meta = {
        "file": path.name, "kind": "raytraced", "scene": name,
        "channels": {"Y": "accessibility A (1 = unoccluded), background 1",
                     "stderr": "Monte-Carlo standard error of A (replica spread), background 0"},
        "radius": radius, "falloff": s["falloff"], "weighting": s["weighting"], "angle_bias_deg": None,
        "samples": s["samples"], "replicas": s["replicas"], "seed": s["seed"],
        "offset": "default: max(1e-4 R, 1e-5 L)",
        "inputs": "hbao_ref.scenes.load_scene: points Camera.eye_positions(depth), the scene's normals"
                  + (" (Cycles Normal pass, world -> eye)" if name == "blender" else " (normals.exr)"),
        "triangles": int(len(tri)), "foreground_pixels": int(fg.sum()), "seconds": round(seconds, 2),
        "mean_A_foreground": float(A_fg.mean()), "mean_stderr_foreground": float(se_fg.mean()),
        "rms_stderr_foreground": float(np.sqrt(np.mean(se_fg ** 2))),
        "max_stderr": float(se_fg.max()) if se_fg.size else 0.0,
        "command": _command(argv), "versions": _versions(),
        "machine": {**_machine(), "loadavg_before": round(load0, 2)},
    }
    (out / f"{s['file']}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def _converged_job(name: str, out: str, stem: str, bias: float, falloff: str, radius: float, argv) -> dict:
    import hbao_ref
    from hbao_ref import io

    depth, cam, normals, fg, _ = load(name)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0 = time.process_time()
    params = hbao_ref.HBAOParams(radius=radius, angle_bias_deg=bias, falloff=falloff)
    A = hbao_ref.converged_hbao(depth, cam, params, directions=CONVERGED_DIRECTIONS, normals=normals)
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    # convergence check: random foreground pixels at 4x the directions
    rng = np.random.default_rng(0)
    idx = np.argwhere(fg)
    pix = idx[np.sort(rng.choice(len(idx), min(CHECK_PIXELS, len(idx)), replace=False))]
    ref = hbao_ref.converged_hbao(depth, cam, params, directions=CHECK_DIRECTIONS, normals=normals, pixels=pix)
    diff = A[pix[:, 0], pix[:, 1]] - ref
    path = Path(out) / f"{stem}.exr"
    io.write_exr(path, {"Y": A})
    meta = {
        "file": path.name, "kind": "converged", "scene": name,
        "channels": {"Y": "accessibility A (1 = unoccluded), background 1"},
        "radius": radius, "falloff": falloff, "angle_bias_deg": bias, "directions": CONVERGED_DIRECTIONS,
        "offscreen": "clamp", "dtype": "float64 (stored float32)",
        "inputs": "hbao_ref.scenes.load_scene (depth, camera, normals)",
        "foreground_pixels": int(fg.sum()), "seconds": round(seconds, 2), "cpu_seconds": round(cpu, 2),
        "mean_A_foreground": float(A[fg].mean()),
        "convergence_check": {
            "pixels": int(len(pix)), "directions": CHECK_DIRECTIONS,
            "rmse": float(np.sqrt(np.mean(diff ** 2))), "max_abs": float(np.abs(diff).max()),
            "mean": float(diff.mean()),
        },
        "command": _command(argv), "versions": _versions(),
        "machine": {**_machine(), "loadavg_before": round(load0, 2)},
    }
    (Path(out) / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"scenes (default: {', '.join(SCENES)})")
    ap.add_argument("--radius", type=float, default=DEFAULT_RADIUS, help=f"AO radius (default {DEFAULT_RADIUS})")
    ap.add_argument("--only", choices=("raytraced", "converged"), help="make only one kind of truth")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes for converged_hbao (default: min(2, CPUs))")
    ap.add_argument("--out", type=Path, help="write to OUT/<scene>/ instead of data/<scene>/")
    args = ap.parse_args(argv)
    names = args.names or list(SCENES)
    for n in names:
        if not (DATA / n / "scene.npz").exists():
            print(f"unknown scene {n!r} (no data/{n}/scene.npz)", file=sys.stderr)
            return 1
    outs = {}
    for n in names:
        outs[n] = (args.out / n) if args.out else (DATA / n)
        outs[n].mkdir(parents=True, exist_ok=True)
    if args.only in (None, "raytraced"):
        for n in names:
            m = make_raytraced(n, outs[n], radius=args.radius, argv=argv)
            print(f"{n}: ray-traced {m['foreground_pixels']} px in {m['seconds']} s, mean A "
                  f"{m['mean_A_foreground']:.4f}, rms stderr {m['rms_stderr_foreground']:.5f}", flush=True)
    if args.only in (None, "converged"):
        jobs = [(n, str(outs[n]), stem, bias, fo, args.radius, argv) for n in names for stem, bias, fo in CONVERGED]
        with ProcessPoolExecutor(max(1, args.jobs)) as pool:
            for m in pool.map(_converged_job, *zip(*jobs)):
                c = m["convergence_check"]
                print(f"{m['scene']}: {m['file']} in {m['seconds']} s, mean A {m['mean_A_foreground']:.4f}, "
                      f"vs {c['directions']} directions: rmse {c['rmse']:.2e}, max {c['max_abs']:.2e}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
