#!/usr/bin/env python
"""Where the samples go along a direction, against converged HBAO and the ray-traced truth.

For every configuration (the seed's uniform spacing and each sampling option of
``HBAOParams``, at 6x6 and at neighbouring directions x steps for the time-error
Pareto front) and every scene (1600x1200), three measurements:

1. **Error**, at ``--pixels`` random foreground pixels (the same for every
   configuration; ``hbao(..., pixels=...)`` gives exactly the whole image's
   values there), for K noise seeds (``seed = 0 .. K-1``), against each truth:
   converged HBAO at bias 30 (``converged_b30.exr``, or ``converged_hbao`` at
   64 directions at those pixels when the scene has no such file) and the ray
   tracer (``truth_uniform.exr``, or ``raytraced_ao`` with 1024 rays at those
   pixels' points from ``scene.npz``):

   - ``bias``: RMS of (mean over the K seeds - truth), the error that
     averaging over noise cannot remove (the split of bench/seed_scale.py); ``bias_corr``:
     ``sqrt(max(bias^2 - var / K, 0))``, the same with the noise left in a
     mean of K images taken out;
   - ``std``: sqrt of the mean over pixels of the variance over seeds (ddof 1);
   - ``rmse``: root of the mean over seeds of the MSE of one image
     (``bench/common.py``'s ``bias_variance``, which computes all four).

2. **FLIP**, for the configurations of ``--flip`` (whole images, seed 0), when
   the scene has the truth images: NVIDIA FLIP's mean error over the whole
   image (``common.flip_metrics``' ``flip_all``: ``flip_evaluator.evaluate(
   reference, test, "LDR")`` on AO replicated to three channels, the
   evaluator's default viewing conditions, 67 pixels per degree; bench15's
   convention), with the whole image's RMSE.

3. **Time**: the CPU seconds (all threads, and ``hbao``'s worker processes) and wall seconds of one
   ``hbao`` call on the centre crop ``--crop`` of the image (its own camera),
   median of ``--repeats`` runs, the configurations interleaved within each
   repeat so that the load falls on all alike; reported as the ratio to
   uniform 6x6. On a shared, loaded machine the wall time of one call varies
   by half; its CPU time much less. ``--timing-only`` times again and replaces
   only the timing of an earlier run's ``results.json`` (its provenance kept
   as ``timing_provenance``).

Usage (from the repository root, with the project venv and ``flip-evaluator``)::

    .venv/bin/python bench/low_bias.py data/bunny1600 data/blender1600
    .venv/bin/python bench/low_bias.py /tmp/scenes/bunny --pixels 3000 --seeds 8 --repeats 0

Writes ``results.json`` (every number, with machine, versions, load and
commit), ``table.md`` and ``pareto.png`` to ``--out``
(default ``bench/results/low_bias/``). Conventions: docs/conventions.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

#: name -> (directions, steps, HBAOParams fields). The 6x6 options first, then the Pareto neighbours.
CONFIGS = {
    "uniform": (6, 6, {}),
    "power 1.5": (6, 6, dict(spacing_power=1.5)),
    "power 1.75": (6, 6, dict(spacing_power=1.75)),
    "power 2": (6, 6, dict(spacing_power=2.0)),
    "power 2.5": (6, 6, dict(spacing_power=2.5)),
    "jitter direction": (6, 6, dict(jitter="direction")),
    "jitter step": (6, 6, dict(jitter="step")),
    "mip": (6, 6, dict(depth_mip="nearest")),
    "mip 0.5": (6, 6, dict(depth_mip="nearest", mip_footprint=0.5)),
    "mip 0.5 + power 2": (6, 6, dict(depth_mip="nearest", mip_footprint=0.5, spacing_power=2.0)),
    "uniform 4x4": (4, 4, {}),
    "uniform 6x7": (6, 7, {}),
    "power 1.75 6x7": (6, 7, dict(spacing_power=1.75)),
    "power 2 6x7": (6, 7, dict(spacing_power=2.0)),
    "power 1.75 6x8": (6, 8, dict(spacing_power=1.75)),
    "uniform 6x8": (6, 8, {}),
    "uniform 8x8": (8, 8, {}),
    "power 2 4x4": (4, 4, dict(spacing_power=2.0)),
    "power 2 6x8": (6, 8, dict(spacing_power=2.0)),
    "power 2 8x8": (8, 8, dict(spacing_power=2.0)),
}
TRUTHS = ("converged_b30", "truth_uniform")


def _git(*args):
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def provenance() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    versions = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "OpenEXR", "flip-evaluator", "hbao-ref"):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    cpu = ""
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    dirty = _git("status", "--porcelain", "--", "src", "bench/low_bias.py")
    return {"date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "command": " ".join(sys.argv),
            "cpu": cpu, "cpu_count": os.cpu_count(), "platform": platform.platform(), "versions": versions,
            "commit": _git("rev-parse", "HEAD"), "dirty": bool(dirty), "loadavg_start": list(os.getloadavg())}


def load(scene_dir: Path):
    os.environ["HBAO_REF_DATA"] = str(scene_dir.parent)
    from hbao_ref.io import read_exr
    from hbao_ref.scenes import load_scene

    depth, cam, normals = load_scene(scene_dir.name)
    truths, radius = {}, 0.25
    for stem in TRUTHS:
        f = scene_dir / f"{stem}.exr"
        if f.is_file():
            truths[stem] = read_exr(f)["Y"].astype(np.float64)
            meta = scene_dir / f"{stem}.json"
            if meta.is_file():
                radius = float(json.loads(meta.read_text()).get("radius", radius))
    return depth, cam, normals, truths, radius


def metrics(runs, truth, fg) -> dict:
    """The bias/noise split of ``runs`` ((K, ...) images or pixel vectors, K >= 2) against ``truth`` over
    ``fg`` (both of the trailing shape): :func:`common.bias_variance` under this script's names, and the
    signed mean error of the mean image."""
    s = common.bias_variance(runs, truth, fg)
    signed = float(np.mean(np.asarray(runs, np.float64)[:, fg].mean(0) - np.asarray(truth, np.float64)[fg]))
    return {"bias": s["rmse_of_mean"], "bias_corr": s["bias"], "signed_mean": signed, "std": s["noise"],
            "rmse": s["rmse"]}


def _truths_at(scene_dir, depth, cam, normals, truths, pix, base, workers):
    """Each truth at the pixels ``pix``: read from its image, or computed there (and how)."""
    from hbao_ref import converged_hbao

    out, how = {}, {}
    for stem in TRUTHS:
        t0 = time.perf_counter()
        if stem in truths:
            out[stem], how[stem] = truths[stem][pix[:, 0], pix[:, 1]], f"{stem}.exr"
        elif stem == "converged_b30":
            out[stem] = converged_hbao(depth, cam, base, directions=64, normals=normals, pixels=pix, workers=workers)
            how[stem] = "converged_hbao, 64 directions, at the pixels"
        elif (scene_dir / "scene.npz").is_file():
            from hbao_ref.truth import raytraced_ao

            tri = np.load(scene_dir / "scene.npz")["triangles"]
            P = cam.eye_positions(depth)[pix[:, 0], pix[:, 1]]
            out[stem] = raytraced_ao(tri, P, normals[pix[:, 0], pix[:, 1]], radius=base.radius, falloff="quadratic",
                                     weighting="uniform", samples=1024, replicas=16, seed=0).A
            how[stem] = "raytraced_ao, 1024 rays in 16 replicas, at the pixels"
        else:
            continue
        how[stem] += f" ({time.perf_counter() - t0:.1f} s)"
        print(f"{scene_dir.name}: {stem} from {how[stem]}", flush=True)
    return out, how


def _crop(depth, cam, normals, size):
    from hbao_ref import Camera

    w, h = min(size[0], cam.width), min(size[1], cam.height)
    c0, r0 = (cam.width - w) // 2, (cam.height - h) // 2
    ccam = Camera(fx=cam.fx, fy=cam.fy, cx=cam.cx - c0, cy=cam.cy - r0, width=w, height=h, ortho=cam.ortho)
    sl = (slice(r0, r0 + h), slice(c0, c0 + w))
    return np.ascontiguousarray(depth[sl]), ccam, np.ascontiguousarray(normals[sl])


def time_configs(rows, names, depth, cam, normals, base, crop, repeats, workers, loads, label):
    """Time one ``hbao`` call per configuration on the centre crop, interleaved, ``repeats`` rounds; the
    medians and their ratios to uniform 6x6 go into ``rows``. CPU time counts the worker processes too."""
    from hbao_ref import hbao

    cd, ccam, cn = _crop(depth, cam, normals, crop)
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    hbao(cd, ccam, base, normals=cn, workers=workers)  # warm-up
    for _ in range(repeats):
        for n in names:
            N, S, kw = CONFIGS[n]
            p = base.replace(directions=N, steps=S, **kw)
            with common.Stopwatch() as s:
                hbao(cd, ccam, p, normals=cn, workers=workers)
            wall[n].append(s.wall)
            cpu[n].append(s.cpu)
            loads.append(os.getloadavg()[0])
        print(f"{label} timing repeat: uniform {cpu['uniform'][-1]:.2f} s CPU, {wall['uniform'][-1]:.2f} s wall "
              f"(load {loads[-1]:.1f})", flush=True)
    c_uni, w_uni = float(np.median(cpu["uniform"])), float(np.median(wall["uniform"]))
    for n in names:
        rows[n].update(cpu_s=float(np.median(cpu[n])), cpu_ratio=float(np.median(cpu[n]) / c_uni),
                       wall_s=float(np.median(wall[n])), wall_ratio=float(np.median(wall[n]) / w_uni),
                       cpus_s=cpu[n], walls_s=wall[n])


def retime(args, names, crop) -> int:
    """``--timing-only``: time the configurations again and replace the timing of ``--out/results.json``."""
    from hbao_ref import HBAOParams

    f = args.out / "results.json"
    if not f.is_file():
        print(f"low_bias: --timing-only needs an earlier run's {f}", file=sys.stderr)
        return 2
    results = json.loads(f.read_text())
    prov = provenance()
    for scene_dir in args.scenes:
        sr = results["scenes"].get(scene_dir.name)
        if sr is None or any(n not in sr["rows"] for n in names):
            print(f"low_bias: {f} has no rows of {scene_dir.name} for every --configs entry", file=sys.stderr)
            return 2
        depth, cam, normals, _, radius = load(scene_dir)
        loads = []
        time_configs(sr["rows"], names, depth, cam, normals, HBAOParams(radius=sr["radius"], angle_bias_deg=30.0),
                     crop, args.repeats, args.workers, loads, scene_dir.name)
        sr["timing_loadavg"] = [min(loads), float(np.median(loads)), max(loads)]
    prov["loadavg_end"] = list(os.getloadavg())
    results.update(timing_provenance=prov, crop=list(crop), repeats=args.repeats, workers=args.workers)
    write(results, args.out)
    return 0


def write(results, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(out / "results.json")
    (out / "table.md").write_text(table(results))
    pareto_plot(results, out / "pareto.png")
    print(table(results))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", type=Path, help="scene directories (depth.exr or render.exr, camera.json)")
    ap.add_argument("--seeds", type=int, default=4, help="noise seeds K of the error measurement (default 4)")
    ap.add_argument("--pixels", type=int, default=20000, help="random foreground pixels of the error (default 20000)")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated names of CONFIGS (default all)")
    ap.add_argument("--flip", default="uniform,power 2,mip 0.5 + power 2",
                    help="configurations whose whole images get FLIP (needs the truth images)")
    ap.add_argument("--crop", default="800x600", help="centre crop WxH of the timing (default 800x600)")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (default 3; 0: no timing)")
    ap.add_argument("--radius", type=float, default=None,
                    help="AO radius (default: the truths' JSON, else 0.25); computed truths use it too")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "low_bias")
    ap.add_argument("--timing-only", action="store_true",
                    help="only time the configurations again, replacing the timing of --out/results.json")
    args = ap.parse_args(argv)
    from hbao_ref import HBAOParams, hbao

    names = [c.strip() for c in args.configs.split(",") if c.strip()]
    flips = [c.strip() for c in args.flip.split(",") if c.strip()]
    unknown = [c for c in names + flips if c not in CONFIGS]
    try:
        crop = tuple(int(v) for v in args.crop.lower().split("x"))
        assert len(crop) == 2 and min(crop) > 0
    except (ValueError, AssertionError):
        print(f"low_bias: --crop must be WxH, got {args.crop!r}", file=sys.stderr)
        return 2
    if unknown or "uniform" not in names or args.seeds < 2 or args.pixels < 1:
        print(f"low_bias: --configs/--flip must name CONFIGS entries, --configs including 'uniform' "
              f"(unknown: {unknown}); --seeds >= 2, --pixels >= 1", file=sys.stderr)
        return 2
    if args.timing_only:
        return retime(args, names, crop)
    prov = provenance()
    results = {"provenance": prov, "seeds": args.seeds, "workers": args.workers, "crop": list(crop),
               "repeats": args.repeats, "scenes": {}}
    for scene_dir in args.scenes:
        depth, cam, normals, truths, radius = load(scene_dir)
        if args.radius is not None:
            if truths and radius != args.radius:
                print(f"low_bias: --radius {args.radius} differs from the truths' radius {radius} "
                      f"of {scene_dir}", file=sys.stderr)
                return 2
            radius = args.radius
        fg = np.isfinite(depth) & (depth > 0)
        base = HBAOParams(radius=radius, angle_bias_deg=30.0)
        rng = np.random.default_rng(0)
        pick = np.argwhere(fg)
        pix = pick[rng.choice(len(pick), min(args.pixels, len(pick)), replace=False)]
        at, how = _truths_at(scene_dir, depth, cam, normals, truths, pix, base, args.workers)
        loads = []
        rows = {}
        for n in names:
            N, S, kw = CONFIGS[n]
            R = np.asarray([hbao(depth, cam, base.replace(directions=N, steps=S, seed=seed, **kw), normals=normals,
                                 pixels=pix, workers=args.workers) for seed in range(args.seeds)])
            rows[n] = {"directions": N, "steps": S, "params": kw}
            for stem, t in at.items():
                rows[n][stem] = metrics(R, t, np.ones(t.shape, bool))
            loads.append(os.getloadavg()[0])
            print(f"{scene_dir.name} {n}: bias {rows[n]['converged_b30']['bias']:.5f} (load {loads[-1]:.1f})",
                  flush=True)
        for n in flips if all(stem in truths for stem in TRUTHS) else []:
            N, S, kw = CONFIGS[n]
            a = hbao(depth, cam, base.replace(directions=N, steps=S, seed=0, **kw), normals=normals,
                     workers=args.workers)
            for stem in TRUTHS:
                rows[n][stem]["flip"] = common.flip_metrics(a, truths[stem], fg, prefix="t")["t_flip_all"]
                rows[n][stem]["rmse_image"] = float(np.sqrt(np.mean((a[fg] - truths[stem][fg]) ** 2)))
            print(f"{scene_dir.name} {n}: FLIP {rows[n]['converged_b30']['flip']:.4f}", flush=True)
        if args.repeats:
            time_configs(rows, names, depth, cam, normals, base, crop, args.repeats, args.workers, loads,
                         scene_dir.name)
        results["scenes"][scene_dir.name] = {"shape": list(depth.shape), "radius": radius, "pixels": len(pix),
                                             "truths": how, "rows": rows,
                                             "loadavg": [min(loads), float(np.median(loads)), max(loads)]}
    prov["loadavg_end"] = list(os.getloadavg())
    write(results, args.out)
    return 0


def table(results) -> str:
    lines = []
    for scene, sr in results["scenes"].items():
        rows = sr["rows"]
        timed = "cpu_ratio" in rows["uniform"]
        front = common.pareto([(r.get("cpu_ratio", 0), r["converged_b30"]["bias"]) for r in rows.values()]) \
            if timed else set()
        for stem in TRUTHS:
            if stem not in rows["uniform"]:
                continue
            flip = any("flip" in r[stem] for r in rows.values())
            lines += [f"**{scene}** ({sr['shape'][1]}x{sr['shape'][0]}, R = {sr['radius']}) against `{stem}` "
                      f"({sr['truths'][stem]}), {sr['pixels']} random foreground pixels, K = {results['seeds']} "
                      f"seeds" + (f"; time on the {results['crop'][0]}x{results['crop'][1]} centre crop, median of "
                                  f"{results['repeats']}" if timed else "") + ":", "",
                      "| config | NxS | bias | bias (noise out) | std | RMSE |" + (" FLIP | RMSE image |" if flip else "")
                      + (" CPU s | CPU x uniform | wall x uniform | Pareto |" if timed else ""),
                      "|---|---|---|---|---|---|" + ("---|---|" if flip else "") + ("---|---|---|---|" if timed else "")]
            u = rows["uniform"][stem]["bias"]
            for i, (n, row) in enumerate(rows.items()):
                m = row[stem]
                line = (f"| {n} | {row['directions']}x{row['steps']} | {m['bias']:.5f} ({(m['bias'] / u - 1) * 100:+.0f} %)"
                        f" | {m['bias_corr']:.5f} | {m['std']:.5f} | {m['rmse']:.5f} |")
                if flip:
                    line += (f" {m['flip']:.4f} | {m['rmse_image']:.5f} |" if "flip" in m else " | |")
                if timed:
                    line += (f" {row['cpu_s']:.2f} | {row['cpu_ratio']:.2f} | {row['wall_ratio']:.2f} |"
                             f" {'yes' if i in front else ''} |")
                lines.append(line)
            lines.append("")
    return "\n".join(lines) + "\n"


def pareto_plot(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = [s for s, sr in results["scenes"].items() if "cpu_ratio" in sr["rows"]["uniform"]]
    if not scenes:
        return
    fig, axes = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        rows = results["scenes"][scene]["rows"]
        pts = [(r["cpu_ratio"], r["converged_b30"]["bias"], n) for n, r in rows.items()]
        front = common.pareto([(t, b) for t, b, _ in pts])
        for i, (t, b, n) in enumerate(pts):
            ax.scatter(t, b, c="C3" if i in front else "C0")
            ax.annotate(n, (t, b), fontsize=7)
        ax.set_xlabel("CPU time / uniform 6x6")
        ax.set_ylabel("bias against converged (bias 30)")
        ax.set_title(f"{scene}: red = Pareto front")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
