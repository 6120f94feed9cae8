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

Seed-scale scenes (``SEED_SCALE``: ``bunny_1600``, ``blender_1600``, 1600 x 1200) are not in
the default list: ``--seed-scale`` (or their names) makes them, each at its own radius (``R = 0.1``:
R_px 43-95 px, median 67 px on ``bunny_1600``) and direction count (64), stored as half floats::

    .venv/bin/python scripts/make_truth.py bunny_1600 --check-directions   # first: direction_check.json
    nice -n 5 .venv/bin/python scripts/make_truth.py bunny_1600 --only converged --jobs 2
    nice -n 5 .venv/bin/python scripts/make_truth.py bunny_1600 --only raytraced

``--check-directions`` measures ``converged_hbao`` at 32, 64, 128 and 256 directions against 1024 at
1000 random foreground pixels and writes ``direction_check.json``; the converged JSONs copy their
bias's rows. Their JSONs also record the peak memory (``peak_rss_mb``: every job runs in a fresh
process), the CPU time and the R_px distribution (``radius_px_foreground``). Time and memory of
the committed ones: docs/truth.md.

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
import resource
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

#: Seed-scale scenes (1600 x 1200), not in the default list: each has its own radius,
#: chosen so that R_px = R fy / d is like the seed's (tens to a hundred pixels, median ~60 px), and
#: its own direction count, the smallest of DIRECTION_CHECK whose RMSE against CHECK_DIRECTIONS
#: directions at CHECK_PIXELS random pixels is <= 1e-3 (``--check-directions`` prints the table;
#: every converged JSON records it). Their truths are stored as half floats (A in [0, 1]: rounding
#: error <= 2.4e-4) to keep the repository small.
SEED_SCALE = {
    "bunny_1600": {"radius": 0.1, "directions": 64, "half": True},
    "blender_1600": {"radius": 0.1, "directions": 32, "half": True},
}
DIRECTION_CHECK = (32, 64, 128, 256)
DIRECTION_CHECK_FILE = "direction_check.json"


def settings(name: str, radius: float | None = None, directions: int | None = None) -> dict:
    """Radius, direction count and storage of a scene's truths (the 320 x 240 ones or SEED_SCALE)."""
    s = dict(SEED_SCALE.get(name, {"radius": DEFAULT_RADIUS, "directions": CONVERGED_DIRECTIONS, "half": False}))
    if radius is not None:
        s["radius"] = radius
    if directions is not None:
        s["directions"] = directions
    return s


def write_direction_check(out: Path, checks: list, argv) -> None:
    """``out/direction_check.json``: the direction checks of a scene, with command, versions and machine."""
    meta = {"what": f"converged_hbao at each direction count against {CHECK_DIRECTIONS} directions, at "
                    f"{CHECK_PIXELS} random foreground pixels (seed 0); the chosen count is the smallest whose "
                    "RMSE is <= 1e-3 at every bias", "checks": checks,
            "command": _command(argv), "versions": _versions(), "machine": _machine()}
    (out / DIRECTION_CHECK_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")


def _direction_check_of(out: Path, bias: float, radius: float) -> dict | None:
    """This bias's and radius's entry of ``out/direction_check.json`` (``--check-directions``), if there."""
    f = out / DIRECTION_CHECK_FILE
    if not f.is_file():
        return None
    checks = json.loads(f.read_text(encoding="utf-8"))["checks"]
    return next(({"file": DIRECTION_CHECK_FILE, **c} for c in checks if c["bias"] == bias and c["radius"] == radius),
                None)


def attach_direction_checks(out: Path) -> list:
    """Copy ``direction_check.json``'s entries into the converged JSONs of ``out`` that lack them.

    For a check that finished after the converged images (both may run at once); nothing else changes.
    """
    done = []
    for stem, bias, _ in CONVERGED:
        f = out / f"{stem}.json"
        if not f.is_file():
            continue
        meta = json.loads(f.read_text(encoding="utf-8"))
        if meta.get("direction_check") is None:
            meta["direction_check"] = _direction_check_of(out, bias, meta["radius"])
            if meta["direction_check"] is not None:
                f.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
                done.append(f.name)
    return done


def _peak_rss_mb() -> float:
    """Peak resident memory of this process (MB; ru_maxrss, Linux reports KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def radius_px_stats(depth, cam, fg, radius: float) -> dict:
    """Min/median/max (and 5/95 %) over the foreground of the projected radius R_px = R fy / d (px)."""
    rpx = radius * float(cam.fy) / depth[fg]
    q = np.percentile(rpx, [0, 5, 50, 95, 100])
    return {"min": round(float(q[0]), 2), "p5": round(float(q[1]), 2), "median": round(float(q[2]), 2),
            "p95": round(float(q[3]), 2), "max": round(float(q[4]), 2)}


def check_pixels(fg, n: int = CHECK_PIXELS) -> np.ndarray:
    """``n`` random foreground pixels (seed 0), sorted: the convergence checks' pixels."""
    rng = np.random.default_rng(0)
    idx = np.argwhere(fg)
    return idx[np.sort(rng.choice(len(idx), min(n, len(idx)), replace=False))]


def direction_check(depth, cam, normals, params, pix, counts=DIRECTION_CHECK, high=CHECK_DIRECTIONS) -> dict:
    """RMSE / max / mean of ``converged_hbao`` at each of ``counts`` directions against ``high``, at ``pix``."""
    import hbao_ref

    t0 = time.perf_counter()
    ref = hbao_ref.converged_hbao(depth, cam, params, directions=high, normals=normals, pixels=pix, workers=1)
    rows = []
    for d in counts:
        diff = hbao_ref.converged_hbao(depth, cam, params, directions=d, normals=normals, pixels=pix,
                                       workers=1) - ref
        rows.append({"directions": d, "rmse": float(np.sqrt(np.mean(diff ** 2))),
                     "max_abs": float(np.abs(diff).max()), "mean": float(diff.mean())})
    return {"pixels": int(len(pix)), "reference_directions": high, "rows": rows,
            "seconds": round(time.perf_counter() - t0, 2)}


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


def make_raytraced(name: str, out: Path, *, radius: float, argv, half: bool = False, samples: int | None = None) -> dict:
    from hbao_ref import io
    from hbao_ref.truth import raytraced_ao

    depth, cam, normals, fg, P = load(name)
    tri = np.load(DATA / name / "scene.npz")["triangles"]
    s = RAYTRACED if samples is None else {**RAYTRACED, "samples": samples}
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0 = time.process_time()
    A_fg, se_fg = raytraced_ao(tri, P[fg], normals[fg], radius=radius, falloff=s["falloff"],
                               weighting=s["weighting"], samples=s["samples"], replicas=s["replicas"],
                               seed=s["seed"])
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    A = np.ones(depth.shape)
    se = np.zeros(depth.shape)
    A[fg], se[fg] = A_fg, se_fg
    path = out / f"{s['file']}.exr"
    io.write_exr(path, {"Y": A, "stderr": se}, half=half)
    meta = {
        "file": path.name, "kind": "raytraced", "scene": name,
        "channels": {"Y": "accessibility A (1 = unoccluded), background 1",
                     "stderr": "Monte-Carlo standard error of A (replica spread), background 0"},
        "radius": radius, "falloff": s["falloff"], "weighting": s["weighting"], "angle_bias_deg": None,
        "samples": s["samples"], "replicas": s["replicas"], "seed": s["seed"],
        "offset": "default: max(1e-4 R, 1e-5 L)",
        "inputs": "hbao_ref.scenes.load_scene: points Camera.eye_positions(depth), the scene's normals"
                  + (" (Cycles Normal pass, world -> eye)" if name.startswith("blender") else " (normals.exr)"),
        "triangles": int(len(tri)), "foreground_pixels": int(fg.sum()), "seconds": round(seconds, 2),
        "mean_A_foreground": float(A_fg.mean()), "mean_stderr_foreground": float(se_fg.mean()),
        "rms_stderr_foreground": float(np.sqrt(np.mean(se_fg ** 2))),
        "max_stderr": float(se_fg.max()) if se_fg.size else 0.0,
        "command": _command(argv), "versions": _versions(),
        "machine": {**_machine(), "loadavg_before": round(load0, 2)},
    }
    if half or name in SEED_SCALE:  # the seed-scale truths record more; older JSONs stay as they are
        meta.update({"dtype": "float64 (stored half)" if half else "float64 (stored float32)",
                     "cpu_seconds": round(cpu, 2), "peak_rss_mb": _peak_rss_mb(),
                     "radius_px_foreground": radius_px_stats(depth, cam, fg, radius),
                     "image_size": [int(depth.shape[1]), int(depth.shape[0])]})
    (out / f"{s['file']}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def _raytraced_job(name: str, out: str, radius: float, argv, half: bool, samples: int | None = None) -> dict:
    return make_raytraced(name, Path(out), radius=radius, argv=argv, half=half, samples=samples)


def _converged_job(name: str, out: str, stem: str, bias: float, falloff: str, radius: float, argv,
                   directions: int = CONVERGED_DIRECTIONS, half: bool = False) -> dict:
    import hbao_ref
    from hbao_ref import io

    seed_scale = half or name in SEED_SCALE
    depth, cam, normals, fg, _ = load(name)
    load0 = os.getloadavg()[0]
    params = hbao_ref.HBAOParams(radius=radius, angle_bias_deg=bias, falloff=falloff)
    pix = check_pixels(fg)
    t0 = time.perf_counter()
    c0 = time.process_time()
    A = hbao_ref.converged_hbao(depth, cam, params, directions=directions, normals=normals,
                                **({"workers": 1} if seed_scale else {}))
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    # convergence check: random foreground pixels at 4x the directions
    check_dirs = 4 * directions
    ref = hbao_ref.converged_hbao(depth, cam, params, directions=check_dirs, normals=normals, pixels=pix)
    diff = A[pix[:, 0], pix[:, 1]] - ref
    path = Path(out) / f"{stem}.exr"
    io.write_exr(path, {"Y": A}, half=half)
    meta = {
        "file": path.name, "kind": "converged", "scene": name,
        "channels": {"Y": "accessibility A (1 = unoccluded), background 1"},
        "radius": radius, "falloff": falloff, "angle_bias_deg": bias, "directions": directions,
        "offscreen": "clamp", "dtype": "float64 (stored half)" if half else "float64 (stored float32)",
        "inputs": "hbao_ref.scenes.load_scene (depth, camera, normals)",
        "foreground_pixels": int(fg.sum()), "seconds": round(seconds, 2), "cpu_seconds": round(cpu, 2),
        "mean_A_foreground": float(A[fg].mean()),
        "convergence_check": {
            "pixels": int(len(pix)), "directions": check_dirs,
            "rmse": float(np.sqrt(np.mean(diff ** 2))), "max_abs": float(np.abs(diff).max()),
            "mean": float(diff.mean()),
        },
        "command": _command(argv), "versions": _versions(),
        "machine": {**_machine(), "loadavg_before": round(load0, 2)},
    }
    if seed_scale:
        meta.update({"peak_rss_mb": _peak_rss_mb(), "workers": 1,
                     "direction_check": _direction_check_of(Path(out), bias, radius),
                     "radius_px_foreground": radius_px_stats(depth, cam, fg, radius),
                     "image_size": [int(depth.shape[1]), int(depth.shape[0])]})
    (Path(out) / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"scenes (default: {', '.join(SCENES)}; seed scale: "
                                             f"{', '.join(SEED_SCALE)})")
    ap.add_argument("--seed-scale", action="store_true", help=f"the seed-scale scenes ({', '.join(SEED_SCALE)}) "
                                                              "instead of the default list")
    ap.add_argument("--radius", type=float, default=None,
                    help=f"AO radius (default {DEFAULT_RADIUS}; seed-scale scenes: their own, SEED_SCALE)")
    ap.add_argument("--directions", type=int, default=None,
                    help=f"converged directions (default {CONVERGED_DIRECTIONS}; seed-scale scenes: their own)")
    ap.add_argument("--rays", type=int, default=None,
                    help=f"rays per pixel of the ray-traced truth (default {RAYTRACED['samples']}, "
                         f"a multiple of its {RAYTRACED['replicas']} replicas)")
    ap.add_argument("--only", choices=("raytraced", "converged"), help="make only one kind of truth")
    ap.add_argument("--bias", type=float, choices=[b for _, b, _ in CONVERGED],
                    help="make only the converged truth of this angle bias")
    ap.add_argument("--check-directions", action="store_true",
                    help=f"only print the direction check ({', '.join(map(str, DIRECTION_CHECK))} against "
                         f"{CHECK_DIRECTIONS} directions at {CHECK_PIXELS} random pixels) of each scene and bias")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes for converged_hbao (default: min(2, CPUs))")
    ap.add_argument("--out", type=Path, help="write to OUT/<scene>/ instead of data/<scene>/")
    args = ap.parse_args(argv)
    names = args.names or list(SEED_SCALE if args.seed_scale else SCENES)
    for n in names:
        if not (DATA / n / "scene.npz").exists():
            print(f"unknown scene {n!r} (no data/{n}/scene.npz)", file=sys.stderr)
            return 1
    conf = {n: settings(n, args.radius, args.directions) for n in names}
    if args.check_directions:
        import hbao_ref

        for n in names:
            depth, cam, normals, fg, _ = load(n)
            checks = []
            for _, bias, fo in CONVERGED:
                if args.bias is not None and bias != args.bias:
                    continue
                params = hbao_ref.HBAOParams(radius=conf[n]["radius"], angle_bias_deg=bias, falloff=fo)
                c = direction_check(depth, cam, normals, params, check_pixels(fg))
                checks.append({"scene": n, "bias": bias, "radius": conf[n]["radius"],
                               "radius_px_foreground": radius_px_stats(depth, cam, fg, conf[n]["radius"]), **c})
                print(json.dumps(checks[-1]), flush=True)
            out = (args.out / n) if args.out else (DATA / n)
            out.mkdir(parents=True, exist_ok=True)
            write_direction_check(out, checks, argv)
            attached = attach_direction_checks(out)
            if attached:
                print(f"{n}: direction check added to {', '.join(attached)}", flush=True)
        return 0
    outs = {}
    for n in names:
        outs[n] = (args.out / n) if args.out else (DATA / n)
        outs[n].mkdir(parents=True, exist_ok=True)
    # every job in a fresh process, so that its peak memory (ru_maxrss) is its own
    if args.only in (None, "raytraced"):
        with ProcessPoolExecutor(1, max_tasks_per_child=1) as pool:
            jobs = [(n, str(outs[n]), conf[n]["radius"], argv, conf[n]["half"], args.rays) for n in names]
            for m in pool.map(_raytraced_job, *zip(*jobs)):
                print(f"{m['scene']}: ray-traced {m['foreground_pixels']} px in {m['seconds']} s, mean A "
                      f"{m['mean_A_foreground']:.4f}, rms stderr {m['rms_stderr_foreground']:.5f}", flush=True)
    if args.only in (None, "converged"):
        jobs = [(n, str(outs[n]), stem, bias, fo, conf[n]["radius"], argv, conf[n]["directions"], conf[n]["half"])
                for n in names for stem, bias, fo in CONVERGED if args.bias is None or bias == args.bias]
        with ProcessPoolExecutor(max(1, args.jobs), max_tasks_per_child=1) as pool:
            for m in pool.map(_converged_job, *zip(*jobs)):
                c = m["convergence_check"]
                print(f"{m['scene']}: {m['file']} in {m['seconds']} s, mean A {m['mean_A_foreground']:.4f}, "
                      f"vs {c['directions']} directions: rmse {c['rmse']:.2e}, max {c['max_abs']:.2e}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
