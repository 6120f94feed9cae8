#!/usr/bin/env python
"""The benchmark at the seed's scale: 1600 x 1200 scenes, time against RMSE and FLIP, bias and noise.

One command (repository root, project venv with the ``truth`` and ``bench`` extras)::

    python bench/seed_scale.py                   # every 1600x1200 scene of data/ (~15-25 min on 2 busy cores)
    python bench/seed_scale.py --quick           # 6x6 only, a few blurs, 2 seeds (a few minutes)
    python bench/seed_scale.py --data /tmp/s --scenes bunny   # scenes (and truths) elsewhere
    python bench/seed_scale.py --update-docs     # also rewrites its block of docs/benchmarks.md

A *scene* is a directory of ``data/`` (or ``--data``) that ``hbao_ref.scenes.load_scene`` reads, holding the
truths of ``scripts/make_truth.py``: ``converged_b30.exr`` (converged HBAO at the benchmark's bias, the
reference of the sampling error) and ``truth_uniform.exr`` (ray-traced AO), each with its JSON.  Without
``--scenes``: the ``hbao_ref.scenes.SEED_SCALE_SCENES`` whose truths are there.

The grid, everything else ``HBAOParams``' defaults (bias 30, quadratic, clamp, 4x4 noise) at the truths'
radius, float32:

* directions x steps: 4x4, 6x6 (the seed's), 8x8 (``--ds`` for others, e.g. 4x8 8x4);
* resolution: full, half (AO of the half-resolution depth, upsampled with full-resolution depth);
* blur (``blurs()``): off (at half resolution the nearest-depth upsampling ``render(..., blur=None)``
  does), the seed's depth-only 15x15 (``radius_px = 7``, range sigma 0.05 relative), smaller depth-only
  kernels 5x5 / 9x9 (5x5 just covers the 4x4 noise tile), and, where ``BlurParams`` has them, the
  geometry-aware range terms (``GEO``): the normal term, the plane-distance term and both, at 5x5, and
  both at 15x15; where ``BlurParams`` has ``upsample``, NVIDIA's nearest-depth upsampling (``ND``, half
  resolution only) without a blur, then with the 5x5 depth-only and the 5x5 normal+plane blurs.  Every blur at 6x6 (``FOCUS_DS``); at the other (directions, steps) only off and the
  blur with the lowest FLIP at 6x6, full resolution -- FLIP costs about 12 CPU
  seconds per 1600x1200 image here, and the grid has to fit a 2-core machine shared with other work.

Measured per row: median wall time over ``--repeats`` round-robin runs (estimator and each blur timed as
stages, in ``render``'s order; a row's time is the median estimator time of its (directions, steps,
resolution) plus the median time of its blur at that resolution -- the blur's cost does not depend on the
AO values); against converged HBAO (``conv_*``) and the ray-traced truth (``rt_*``): RMSE, MAE, p99,
fraction off by > 0.05 over the foreground, and FLIP (``bench/common.py``: LDR, AO as a grey display
value replicated to RGB, 67 pixels per degree; the mean over the foreground is reported, the whole-image
mean is in the CSV; against the ray-traced truth only at 6x6, full resolution, for ``RT_FLIP_BLURS``).
Bias and noise (``common.bias_variance``) over ``--seeds`` noise-texture seeds (``HBAOParams.seed``
0..K-1, against converged) at ``BV_DS`` for off, the seed's blur and the lowest-FLIP blur, and the FLIP
of the mean image of "off" (``--flip-of-mean``: of every blur): how much of one image's FLIP is noise.

Outputs (``bench/results/seed_scale/``, ``--quick``: ``bench/results/seed_scale_quick/``): ``bench.json``
(provenance, settings, rows, Pareto fronts), ``bench.csv``, ``pareto_seed_scale.png`` (time against RMSE
and FLIP, with the fronts) and ``summary.md`` (the tables of docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import RESULTS, ROOT, Stopwatch, error_metrics  # noqa: E402

IMPORTED_SOURCE = common.import_everything()

import dataclasses  # noqa: E402

import hbao_ref  # noqa: E402
from hbao_ref import BlurParams, HBAOParams  # noqa: E402

DS_FULL = [(4, 4), (6, 6), (8, 8)]  # --ds adds 4x8, 8x4 ... where the time allows
DS_QUICK = [(6, 6)]
FOCUS_DS = (6, 6)  # the seed's: every blur
#: the blurs measured at the other (directions, steps) (FLIP costs ~12 CPU s per 1600x1200 image)
RT_FLIP_BLURS = ("off", "depth 15x15 (seed)", "depth 5x5", "normal+plane 5x5")  # FLIP vs ray-traced: 6x6, full
BV_DS = [(6, 6)]  # configurations with the bias/noise split over K seeds
DTYPE = np.float32
DOC = ROOT / "docs" / "benchmarks.md"
BEGIN = "<!-- BEGIN GENERATED (bench/seed_scale.py --update-docs) -->"
END = "<!-- END GENERATED seed_scale -->"
BLUR_FIELDS = {f.name for f in dataclasses.fields(BlurParams)}


def seed_blur() -> BlurParams:
    """The seed's 15x15 depth-only blur, every field named (BlurParams' defaults are not the seed's)."""
    return BlurParams(radius_px=7, **{k: v for k, v in SEED_FIELDS.items() if k in BLUR_FIELDS})


def blurs(quick=False) -> dict:
    """name -> BlurParams or None (off).  Geometry-aware terms (``GEO``) only where ``BlurParams`` has them."""
    seed = seed_blur()
    out = {"off": None, "depth 15x15 (seed)": seed}
    for r in ((2,) if quick else (2, 4)):
        out[f"depth {2 * r + 1}x{2 * r + 1}"] = seed.replace(radius_px=r)
    # (the seed's 15x15 stays first of the depth-only blurs in the dict, the smaller ones follow)
    geo = []
    if "normal_power" in BLUR_FIELDS:  # blur15's geometry terms (docs/blur.md)
        geo.append(("normal", {"normal_power": GEO["normal_power"]}))
    if "range_reference" in BLUR_FIELDS:
        geo.append(("plane", {"range_reference": "plane", "sigma_range": GEO["plane_sigma_range"]}))
    if len(geo) == 2:
        geo.append(("normal+plane", {**geo[0][1], **geo[1][1]}))
    for name, kw in geo:
        out[f"{name} 5x5"] = seed.replace(radius_px=2, **kw)
    if geo and not quick:
        name, kw = geo[-1]
        out[f"{name} 15x15"] = seed.replace(radius_px=7, **kw)
    if "upsample" in BLUR_FIELDS:  # blur15's nearest-depth upsampling: half resolution only (HALF_ONLY)
        nd = {"upsample": "nearest_depth"}
        out[f"off{ND}"] = seed.replace(radius_px=0, **nd)
        out[f"depth 5x5{ND}"] = seed.replace(radius_px=2, **nd)
        if geo:
            name, kw = geo[-1]
            out[f"{name} 5x5{ND}"] = seed.replace(radius_px=2, **kw, **nd)
    return out


def sigma_sweep() -> dict:
    """``--sigma-sweep``: the depth-only 5x5 (``BlurParams(radius_px=2)``) against its range and spatial sigmas, with
    no blur and the seed's 15x15 for reference (the kernel radius and sigmas are in the grid)."""
    seed = seed_blur()
    out = {"off": None, "depth 15x15 (seed)": seed, "depth 5x5": seed.replace(radius_px=2)}
    for sr in (0.02, 0.1, 0.2):
        out[f"depth 5x5, sigma_r {sr:g}"] = seed.replace(radius_px=2, sigma_range=sr)
    for ss in (1.0, 3.0):
        out[f"depth 5x5, sigma_s {ss:g}"] = seed.replace(radius_px=2, sigma_spatial=ss)
    out["depth 3x3"] = seed.replace(radius_px=1)
    return out


#: the suffix of the blurs that upsample by NVIDIA's nearest-depth rule (``BlurParams.upsample``): they differ
#: from the others only at half resolution, so they are measured there only
ND = ", nearest-depth up"


def half_only(name) -> bool:
    return name.endswith(ND)


def is_off(name) -> bool:
    """No blur ("off", or its nearest-depth upsampling at half resolution)."""
    return name == "off" or name == f"off{ND}"


def resolutions(name):
    return ("half",) if half_only(name) else ("full", "half")


#: The geometry terms' settings: the normal term's exponent p of max(0, n . n_q)^p (SVGF's sigma_n), and the
#: plane term's relative range sigma (a tap on the centre's plane has no range error, so it can be tighter
#: than the depth term's 0.05, which must also pass the depth slope of a slanted surface).
GEO = {"normal_power": 8.0, "plane_sigma_range": 0.01}


SEED_FIELDS = {"sigma_spatial": None, "sigma_range": 0.05, "range_mode": "relative", "separable": True,
               "border": "nearest", "normal_power": 0.0, "range_reference": "depth", "upsample": "joint"}


def blur_stage(raw, sc, bp, resolution, half):
    """The blur / upsampling stage exactly as ``hbao_ref.render`` calls it (geometry terms included)."""
    bgd = HBAOParams().background_depth
    d, cam, n = sc["depth"], sc["camera"], sc["normals"]
    if resolution == "full":
        if bp is None:
            return raw
        geo = {}
        if getattr(bp, "uses_normals", False):
            geo = dict(normals=hbao_ref.reconstruct_normals(d, cam, background_depth=bgd, normals=n), camera=cam)
        return hbao_ref.cross_bilateral_blur(raw, d, params=bp, background_depth=bgd, dtype=DTYPE, **geo)
    dh, nh = half
    up = bp if bp is not None else BlurParams(radius_px=0)
    geo = {}
    if getattr(up, "uses_normals", False):
        geo = dict(normals_full=hbao_ref.reconstruct_normals(d, cam, background_depth=bgd, normals=n),
                   normals_half=hbao_ref.reconstruct_normals(dh, hbao_ref.half_camera(cam), background_depth=bgd,
                                                             normals=nh), camera=cam)
    return hbao_ref.bilateral_upsample_blur(raw, dh, d, params=up, background_depth=bgd, dtype=DTYPE, **geo)


def estimator(sc, p, resolution, half):
    if resolution == "full":
        return hbao_ref.hbao(sc["depth"], sc["camera"], p, normals=sc["normals"], dtype=DTYPE)
    dh, nh = half
    return hbao_ref.hbao(dh, hbao_ref.half_camera(sc["camera"]), p, normals=nh, dtype=DTYPE)


def load(root: Path, name: str, *, radius=None) -> dict:
    """A scene's depth, camera, normals; its truths too unless ``radius`` is given (then :func:`load_truths`
    reads them later, waiting for them if they are being made: the timing needs no truth)."""
    os.environ["HBAO_REF_DATA"] = str(root)
    from hbao_ref.scenes import load_scene

    depth, cam, normals = load_scene(name)
    fg = np.isfinite(depth) & (depth > 0)
    sc = {"name": name, "root": root, "depth": depth, "camera": cam, "normals": normals, "fg": fg,
          "radius": radius, "truths": None,
          "half": hbao_ref.downsample_depth(depth, normals=normals, background_depth=HBAOParams().background_depth)}
    if radius is None:
        load_truths(sc)
    return sc


def load_truths(sc, *, wait_s=0.0, log=print):
    """Read ``converged_b30`` and ``truth_uniform`` (EXR and JSON; the JSON is written last), with their
    SHA-256; wait up to ``wait_s`` seconds for them to appear."""
    import hashlib

    root, name = sc["root"], sc["name"]
    t_end = time.time() + wait_s
    stems = ("converged_b30", "truth_uniform")
    while not (root / name / "converged_b30.json").is_file():
        if time.time() > t_end:
            raise SystemExit(f"{root / name}: converged_b30 / truth_uniform missing: run  "
                             f"python scripts/make_truth.py {name}")
        time.sleep(30)
    if wait_s:
        time.sleep(5)
        log(f"{name}: truths found")
    truths, sha = {}, {}
    for stem in stems:
        p = root / name / f"{stem}.exr"
        if stem == "truth_uniform" and not p.with_suffix(".json").is_file():
            log(f"{name}: no ray-traced truth (yet): the rows carry no rt_* metrics")
            continue
        truths[stem] = common.read_truth(p)
        sha[stem] = hashlib.sha256(p.read_bytes()).hexdigest()
    radius = float(truths["converged_b30"][2]["radius"])
    if "truth_uniform" in truths and float(truths["truth_uniform"][2]["radius"]) != radius:
        raise SystemExit(f"{name}: the truths have different radii")
    if sc["radius"] is not None and sc["radius"] != radius:
        raise SystemExit(f"{name}: --radius {sc['radius']} but the truths are at {radius}")
    if float(truths["converged_b30"][2].get("angle_bias_deg", 30.0)) != 30.0:
        raise SystemExit(f"{name}: converged_b30 is not at angle bias 30")
    edge_d = common.edge_distance(sc["depth"], sc["fg"])
    sc.update(truths=truths, truth_sha256=sha, radius=radius,
              regions=common.pixel_regions(sc["depth"], sc["camera"], sc["fg"], edge_d, radius=radius))


def metrics(sc, img, *, rt_flip) -> dict:
    conv = sc["truths"]["converged_b30"][0]
    out = error_metrics(img, conv, sc["regions"], prefix="conv")
    out.update(common.flip_metrics(img, conv, sc["fg"], prefix="conv"))
    if "truth_uniform" not in sc["truths"]:
        out.update({k: None for k in ("rt_rmse", "rt_mae", "rt_p99", "rt_bad", "rt_mean", "rt_rmse_corr",
                                      "rt_flip", "rt_flip_all", "rt_flip_p99")})
        return out
    rt, se, _ = sc["truths"]["truth_uniform"]
    out.update(error_metrics(img, rt, sc["regions"], prefix="rt", truth_se=se))
    if rt_flip:
        out.update(common.flip_metrics(img, rt, sc["fg"], prefix="rt"))
    else:
        out.update({"rt_flip": None, "rt_flip_all": None, "rt_flip_p99": None})
    return out


def check_render(sc, p, resolution, name, bp, img):
    ref = hbao_ref.render(sc["depth"], sc["camera"], p, normals=sc["normals"], blur=bp, resolution=resolution,
                          dtype=DTYPE)
    if not np.array_equal(ref, img):
        raise AssertionError(f"{sc['name']} {resolution} {name}: stage-by-stage output differs from render()")


def measure_scene(sc, ds_list, bl, repeats, seeds, log, out_rows, out_bv, save, *, flip_of_mean=False,  # noqa: C901
                  wait_s=0.0):
    R = sc["radius"]
    # 1. timing: estimator per (D, S, res), round-robin (common.round_robin); the seed-0 outputs are kept
    groups = [(D, S, res) for res in ("full", "half") for (D, S) in ds_list]
    for res in ("full", "half"):  # warm-up
        estimator(sc, HBAOParams(radius=R, directions=2, steps=2), res, sc["half"])
    ps = {g: HBAOParams(radius=R, directions=g[0], steps=g[1]) for g in groups}
    times, raw0, by_group = common.round_robin(
        groups, lambda g: estimator(sc, ps[g], g[2], sc["half"]), repeats,
        differ=lambda g: f"{sc['name']} {g}: repeated estimator runs differ",
        after_repeat=lambda k: log(f"{sc['name']}: estimator repeat {k + 1}/{repeats} done"))
    est_t = {g: [(s.wall, s.cpu) for s in ts] for g, ts in times.items()}
    loads = [x for g in groups for x in by_group[g]]
    # 2. timing: each blur at each resolution, round-robin, on the 6x6 (or first) output
    ref_ds = (6, 6) if (6, 6) in ds_list else ds_list[0]
    blur_t = {}
    for k in range(repeats):
        for res in ("full", "half"):
            for name, bp in bl.items():
                if res not in resolutions(name):
                    continue
                if res == "full" and bp is None:
                    blur_t.setdefault((res, name), []).append((0.0, 0.0))
                    continue
                with Stopwatch() as s:
                    blur_stage(raw0[ref_ds + (res,)], sc, bp, res, sc["half"])
                blur_t.setdefault((res, name), []).append((s.wall, s.cpu))
    log(f"{sc['name']}: blur timings done")
    if sc["truths"] is None:
        load_truths(sc, wait_s=wait_s, log=log)
    # 3. errors at seed 0, in the order of what matters most (the outputs are rewritten after every row, so
    #    a run cut short keeps what it measured): every blur at FOCUS_DS; the bias/noise split there; then
    #    the other (directions, steps) with "off" and the blur of the lowest FLIP at FOCUS_DS, full resolution
    rows, bv = out_rows, out_bv
    here = [r for r in rows if r["scene"] == sc["name"]]

    def error_row(g, name):
        D, S, res = g
        bp = bl[name]
        p = HBAOParams(radius=R, directions=D, steps=S)
        ew = float(np.median([w for w, _ in est_t[g]]))
        ec = float(np.median([c for _, c in est_t[g]]))
        img = np.asarray(blur_stage(raw0[g], sc, bp, res, sc["half"]), dtype=DTYPE)
        if ((D, S) == min(ds_list) and name == "off") or ((D, S) == FOCUS_DS and name == list(bl)[-1]):
            check_render(sc, p, res, name, bp, img)
        bw = float(np.median([w for w, _ in blur_t[res, name]]))
        bc = float(np.median([c for _, c in blur_t[res, name]]))
        row = {"scene": sc["name"], "directions": D, "steps": S, "resolution": res, "blur": name,
               "wall_ms": 1e3 * (ew + bw), "cpu_ms": 1e3 * (ec + bc), "est_wall_ms": 1e3 * ew,
               "blur_wall_ms": 1e3 * bw, "repeats": repeats,
               "est_wall_ms_min": 1e3 * min(w for w, _ in est_t[g]),
               "est_wall_ms_max": 1e3 * max(w for w, _ in est_t[g])}
        rt_flip = (D, S) == FOCUS_DS and res == "full" and name in RT_FLIP_BLURS
        with Stopwatch() as fs:
            row.update(metrics(sc, img, rt_flip=rt_flip))
        row["metrics_wall_s"] = fs.wall
        rows.append(row)
        here.append(row)
        log(f"{sc['name']} {D}x{S} {res:4s} {name:22s}: {row['wall_ms']:7.0f} ms  RMSE {row['conv_rmse']:.4f}"
            f"  FLIP {row['conv_flip']:.4f}  (metrics {fs.wall:.0f} s)")
        save()

    first = ("off", "depth 15x15 (seed)", "depth 5x5", "normal+plane 5x5")
    for name in [n for n in first if n in bl] + [n for n in bl if n not in first]:
        for res in resolutions(name):
            error_row(FOCUS_DS + (res,), name)
    cand = [r for r in here if (r["directions"], r["steps"]) == FOCUS_DS and r["resolution"] == "full"
            and r["blur"] != "off"]
    best = min(cand, key=lambda r: r["conv_flip"])["blur"]
    log(f"{sc['name']}: lowest FLIP at {FOCUS_DS[0]}x{FOCUS_DS[1]} full: {best}")
    # 4. bias / noise over K seeds, at BV_DS: off, the seed's blur, the lowest-FLIP blur
    conv = sc["truths"]["converged_b30"][0]
    for (D, S) in [x for x in BV_DS if x in ds_list]:
        for res in ("full", "half"):
            raws = [raw0[(D, S, res)]] + [estimator(sc, HBAOParams(radius=R, directions=D, steps=S, seed=k), res,
                                                    sc["half"]) for k in range(1, seeds)]
            for name in dict.fromkeys(("off", "depth 15x15 (seed)", best)):
                bp = bl[name]
                imgs = [np.asarray(blur_stage(a, sc, bp, res, sc["half"]), dtype=DTYPE) for a in raws]
                s = common.bias_variance(imgs, conv, sc["fg"])
                s.update({"scene": sc["name"], "directions": D, "steps": S, "resolution": res, "blur": name,
                          "flip_seed0": next(r["conv_flip"] for r in here if (r["directions"], r["steps"],
                                             r["resolution"], r["blur"]) == (D, S, res, name))})
                if flip_of_mean or name == "off":  # how much of one image's FLIP is its noise
                    mean_img = np.mean(np.stack(imgs).astype(np.float64), axis=0)
                    s["flip_of_mean"] = common.flip_metrics(mean_img, conv, sc["fg"], prefix="m")["m_flip"]
                bv.append(s)
                log(f"{sc['name']} {D}x{S} {res:4s} {name:22s}: bias {s['bias']:.4f} noise {s['noise']:.4f} "
                    f"(K={s['k']})")
                save()
    for g in sorted(g for g in groups if g[:2] != FOCUS_DS):
        for name in dict.fromkeys(("off", best)):
            error_row(g, name)
    return loads


# ---------------------------------------------------------------------------
# analysis and output
# ---------------------------------------------------------------------------


def key(r):
    return (r["directions"], r["steps"], r["resolution"], r["blur"])


def name_of(k):
    D, S, res, b = k
    return f"{D}x{S}, {res}, {b}"


def pooled(rows, scenes):
    by = {}
    for r in rows:
        by.setdefault(key(r), {})[r["scene"]] = r
    return {k: {"time_ms": sum(d[s]["wall_ms"] for s in scenes), "per_scene": d}
            for k, d in by.items() if set(d) == set(scenes)}


def worst(e, m):
    return max(r[m] for r in e["per_scene"].values())


pareto = common.pareto


def fronts(rows, scenes) -> dict:
    pool = pooled(rows, scenes)
    out = {}
    for m in ("conv_rmse", "conv_flip", "rt_rmse", "rt_flip"):
        keys = [k for k in pool if all(r[m] is not None for r in pool[k]["per_scene"].values())]
        pts = [(pool[k]["time_ms"], worst(pool[k], m)) for k in keys]
        out[m] = [{"config": list(keys[i]), "time_ms": pts[i][0], "worst": pts[i][1],
                   "worst_conv_rmse": worst(pool[keys[i]], "conv_rmse"),
                   "worst_conv_flip": worst(pool[keys[i]], "conv_flip")}
                  for i in sorted(pareto(pts), key=lambda i: pts[i][0])]
    return out


def targets(rows, scenes) -> dict:
    """The targets, from the rows: which blur at 6x6 beats "off" in RMSE *and* FLIP on every scene
    (at each resolution), the one of them with the lowest worst-scene FLIP (the candidate default), and
    whether a blurred and a half-resolution configuration lie on the time-FLIP front."""
    pool = pooled(rows, scenes)
    out = {"by_resolution": {}}
    for res in ("full", "half"):
        base = pool.get(FOCUS_DS + (res, "off"))
        if base is None:
            continue
        cmp_ = []
        for k, e in pool.items():
            if k[:3] != FOCUS_DS + (res,) or k[3] == "off":  # (off's nearest-depth upsampling is compared)
                continue
            d = {s: {"d_rmse": e["per_scene"][s]["conv_rmse"] - base["per_scene"][s]["conv_rmse"],
                     "d_flip": e["per_scene"][s]["conv_flip"] - base["per_scene"][s]["conv_flip"]} for s in scenes}
            cmp_.append({"blur": k[3], "time_ms": e["time_ms"], "worst_flip": worst(e, "conv_flip"),
                         "worst_rmse": worst(e, "conv_rmse"), "per_scene": d,
                         "wins_both": all(v["d_rmse"] < 0 and v["d_flip"] < 0 for v in d.values())})
        winners = sorted((c for c in cmp_ if c["wins_both"] and not is_off(c["blur"])), key=lambda c: c["worst_flip"])
        out["by_resolution"][res] = {"compared": sorted(cmp_, key=lambda c: c["worst_flip"]),
                                     "best_winner": winners[0]["blur"] if winners else None}
    front = fronts(rows, scenes)["conv_flip"]
    out["flip_front_blurred"] = [f["config"] for f in front if not is_off(f["config"][3])]
    out["flip_front_half"] = [f["config"] for f in front if f["config"][2] == "half"]
    return out


def plot(rows, scenes, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics_ = (("conv_rmse", "RMSE vs converged (bias 30)"), ("conv_flip", "FLIP vs converged (bias 30)"),
                ("rt_rmse", "RMSE vs ray-traced"), ("rt_flip", "FLIP vs ray-traced"))
    fig, axes = plt.subplots(len(scenes), 4, figsize=(16, 3.6 * len(scenes)), squeeze=False)
    names = sorted({r["blur"] for r in rows}, key=lambda b: (b != "off", b))
    cmap = plt.get_cmap("tab20")
    for i, s in enumerate(scenes):
        sr = [r for r in rows if r["scene"] == s]
        for j, (m, title) in enumerate(metrics_):
            ax = axes[i][j]
            for bi, b in enumerate(names):
                for res, mk in (("full", "o"), ("half", "^")):
                    sel = [r for r in sr if r["blur"] == b and r["resolution"] == res and r[m] is not None]
                    ax.scatter([r["wall_ms"] for r in sel], [r[m] for r in sel], s=16, marker=mk, color=cmap(bi),
                               label=f"{b}" if (i, j, res) == (0, 0, "full") else None)
            pts = [(r["wall_ms"], r[m]) for r in sr if r[m] is not None]
            fr = sorted(pts[k] for k in pareto(pts))
            ax.step([p[0] for p in fr], [p[1] for p in fr], where="post", c="k", lw=1)
            ax.set_xscale("log")
            ax.set_title(f"{s}: {title}", fontsize=8)
            ax.set_xlabel("median wall ms (o full, ^ half)", fontsize=7)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3, alpha=0.5)
    fig.legend(loc="lower center", ncol=6, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=70)
    plt.close(fig)


def f4(x):
    return "-" if x is None else f"{x:.4f}"


def summary(res) -> str:  # noqa: C901
    prov, rows, bv, scenes = res["provenance"], res["rows"], res["bias_variance"], res["settings"]["scenes"]
    m, g, v = prov["machine"], prov["git"], prov["versions"]
    L = [f"Run: {prov['date_utc']} UTC, `{prov['command']}`, on {m['cpu']} ({m['cpu_count']} CPUs, "
         f"{m['memory_gib']} GiB), Python {v['python']}, NumPy {v['numpy']}, SciPy {v['scipy']}, "
         f"flip-evaluator {v.get('flip-evaluator')}; commit `{(g['commit'] or '?')[:12]}`"
         f"{' + uncommitted changes' if g['dirty'] else ''} (source SHA-256 `{g['source_sha256'][:12]}`). "
         f"Load average (1 min) during the measurements: {res['load_range'][0]:.2f}-{res['load_range'][1]:.2f}. "
         f"Total run time {res['seconds'] / 60:.1f} min. Scenes {', '.join(scenes)} "
         f"({', '.join(res['settings']['sizes'][s] for s in scenes)}), R = "
         f"{', '.join(str(res['settings']['radius'][s]) for s in scenes)}; float32; median of "
         f"{res['settings']['repeats']} runs; FLIP: LDR, 67 ppd, mean over the foreground."]
    if res.get("partial"):
        L.append(f"**Partial**: this run was stopped after {len(rows)} rows and {len(bv)} bias/noise entries "
                 f"(scenes finished: {', '.join(res.get('scenes_done') or []) or 'none'}); the tables hold what it "
                 "measured, in the order the grid runs them (every blur at 6x6 first).")
    for e in res.get("earlier_runs", []):
        pe, ge = e["provenance"], e["provenance"]["git"]
        L.append(f"Scenes {', '.join(e['scenes'])} from the earlier run of {pe['date_utc']} UTC, `{pe['command']}`, "
                 f"commit `{(ge['commit'] or '?')[:12]}`{' + uncommitted changes' if ge['dirty'] else ''} "
                 f"(source SHA-256 `{ge['source_sha256'][:12]}`), load {e['load_range'][0]:.2f}-"
                 f"{e['load_range'][1]:.2f}, {e['seconds'] / 60:.1f} min.")
    L.append("")
    L += ["The blurs (`BlurParams` fields that differ from the seed's 15x15, depth-only, range sigma 0.05 "
          "relative, spatial sigma (radius + 1) / 2, separable):", ""]
    for name, d in res["settings"]["blurs"].items():
        if d is None:
            L.append(f"* {name}: no blur (half resolution: nearest-depth upsampling, `radius_px = 0`)")
            continue
        diff = {k: v for k, v in d.items() if k != "radius_px" and SEED_FIELDS.get(k, v) != v}
        L.append(f"* {name}: `radius_px = {d['radius_px']}`" + "".join(f", `{k} = {v}`" for k, v in diff.items()))
    L += ["", "### Seed scale: every configuration", "",
          "Time is the sum over the scenes of the median wall time; errors are per scene "
          f"({' / '.join(scenes)}).", "",
          "| configuration | total ms | RMSE vs conv | FLIP vs conv | RMSE vs ray-traced | FLIP vs ray-traced |",
          "|---|---|---|---|---|---|"]
    pool = pooled(rows, scenes)
    for k in sorted(pool, key=lambda k: pool[k]["time_ms"]):
        e = pool[k]["per_scene"]

        def cell(mm, e=e):
            return " / ".join(f4(e[s][mm]) for s in scenes)
        L.append(f"| {name_of(k)} | {pool[k]['time_ms']:.0f} | {cell('conv_rmse')} | {cell('conv_flip')} | "
                 f"{cell('rt_rmse')} | {cell('rt_flip')} |")
    L.append("")
    t = res["targets"]
    L += [f"### The blurs at {FOCUS_DS[0]}x{FOCUS_DS[1]} against no blur (the same samples)", "",
          "Change of RMSE and FLIP against converged when the blur is added (negative = closer to converged), "
          f"per scene ({' / '.join(scenes)}); sorted by the worst scene's FLIP.", "",
          "| resolution | blur | total ms | d RMSE | d FLIP | better in both on every scene |", "|---|---|---|---|---|---|"]
    for r_, d in t["by_resolution"].items():
        for c in d["compared"]:
            L.append(f"| {r_} | {c['blur']} | {c['time_ms']:.0f} | "
                     + " / ".join(f"{c['per_scene'][s]['d_rmse']:+.4f}" for s in scenes) + " | "
                     + " / ".join(f"{c['per_scene'][s]['d_flip']:+.4f}" for s in scenes) + " | "
                     + ("yes" if c["wins_both"] else "no") + " |")
    L.append("")
    for r_, d in t["by_resolution"].items():
        L.append(f"* {r_} resolution: blur with the lowest worst-scene FLIP among those better than no blur in both "
                 f"RMSE and FLIP on every scene: **{d['best_winner'] or 'none'}**.")
    L.append(f"* On the time-FLIP front (vs converged): blurred configurations: "
             f"{'; '.join(name_of(tuple(k)) for k in t['flip_front_blurred']) or 'none'}. Half resolution: "
             f"{'; '.join(name_of(tuple(k)) for k in t['flip_front_half']) or 'none'}.")
    L.append("")
    for mk, title in (("conv_rmse", "time against the worst RMSE vs converged"),
                      ("conv_flip", "time against the worst FLIP vs converged"),
                      ("rt_flip", "time against the worst FLIP vs ray-traced")):
        L += [f"### Pareto front: {title}", "",
              "| configuration | total ms | worst RMSE vs conv | worst FLIP vs conv |", "|---|---|---|---|"]
        for f in res["fronts"][mk]:
            L.append(f"| {name_of(tuple(f['config']))} | {f['time_ms']:.0f} | {f['worst_conv_rmse']:.4f} | "
                     f"{f['worst_conv_flip']:.4f} |")
        L.append("")
    if bv:
        K = bv[0]["k"]
        L += [f"### Bias and noise over {K} noise seeds (against converged, bias 30)", "",
              "`RMSE` is the root of the mean over seeds of one image's MSE; `bias` and `noise` split it "
              "(`RMSE^2 = bias^2 + noise^2`, bias corrected for the noise left in a "
              f"{K}-image mean); `RMSE of mean` is the mean image's error, uncorrected; `FLIP` is seed 0's, "
              "`FLIP of mean` the mean image's.", "",
              "| scene | configuration | RMSE | bias | noise | RMSE of mean | FLIP | FLIP of mean |",
              "|---|---|---|---|---|---|---|---|"]
        for s in bv:
            L.append(f"| {s['scene']} | {s['directions']}x{s['steps']}, {s['resolution']}, {s['blur']} | "
                     f"{s['rmse']:.4f} | {s['bias']:.4f} | {s['noise']:.4f} | {s['rmse_of_mean']:.4f} | "
                     f"{s['flip_seed0']:.4f} | {f4(s.get('flip_of_mean'))} |")
        L.append("")
    return "\n".join(L)


def update_docs(md):
    common.replace_generated(DOC, BEGIN, END, md)


def default_scenes(root: Path) -> list[str]:
    """``hbao_ref.scenes.SEED_SCALE_SCENES`` that have their truths under ``root``."""
    from hbao_ref.scenes import SEED_SCALE_SCENES

    return [s for s in SEED_SCALE_SCENES if (root / s / "converged_b30.exr").is_file()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=common.DATA, help="data root (default: data/)")
    ap.add_argument("--scenes", nargs="+", help="scene directories under the data root (default: SEED_SCALE_SCENES)")
    ap.add_argument("--quick", action="store_true", help="6x6 only, fewer blurs, 2 seeds")
    ap.add_argument("--ds", nargs="+", metavar="DxS", help="directions x steps (default: 4x4 6x6 8x8)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per stage (median; default 3)")
    ap.add_argument("--seeds", type=int, default=6, help="noise seeds K for the bias/noise split (default 6)")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--radius", type=float, help="start timing before the truths exist, at this AO radius (it must "
                    "match the truths'); then wait up to --wait-min minutes for them")
    ap.add_argument("--wait-min", type=float, default=0.0, help="with --radius: minutes to wait for the truths")
    ap.add_argument("--summarize", type=Path, metavar="DIR",
                    help="only rewrite the tables (and with --update-docs the docs) from DIR/bench.json")
    ap.add_argument("--add-run", type=Path, nargs="+", metavar="DIR",
                    help="add the scenes of earlier runs (their bench.json; same grid) to the tables")
    ap.add_argument("--flip-of-mean", action="store_true",
                    help="FLIP of the K-seed mean images of every blur, not only of 'off' (costly)")
    ap.add_argument("--sigma-sweep", action="store_true",
                    help="only the depth-only 5x5 against its range and spatial sigmas (and 3x3), at 6x6")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--update-docs", action="store_true")
    args = ap.parse_args(argv)
    if args.summarize:
        return summarize(args.summarize, update=args.update_docs, plots=not args.no_plots)
    if args.repeats < 1 or args.seeds < 2:
        ap.error("--repeats must be >= 1 and --seeds >= 2")
    scenes = args.scenes or default_scenes(args.data)
    if not scenes:
        ap.error(f"no seed-scale scene with truths in {args.data}: run scripts/make_truth.py first")
    if args.quick:
        args.seeds = min(args.seeds, 2)
    ds_list = DS_QUICK if (args.quick or args.sigma_sweep) else DS_FULL
    if args.ds:
        try:
            ds_list = [tuple(int(x) for x in v.lower().split("x")) for v in args.ds]
        except ValueError:
            ap.error(f"--ds takes DxS values like 6x6, got {' '.join(args.ds)}")
        if FOCUS_DS not in ds_list:
            ap.error("--ds must include 6x6 (the seed's, with every blur)")
    bl = sigma_sweep() if args.sigma_sweep else blurs(args.quick)
    if args.sigma_sweep and args.update_docs:
        ap.error("--sigma-sweep writes its own tables only (bench/results/seed_scale_sigma), not the docs' block")
    out = args.out or (RESULTS / ("seed_scale_sigma" if args.sigma_sweep else
                                  "seed_scale_quick" if args.quick else "seed_scale"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    prov = common.provenance(IMPORTED_SOURCE)
    from importlib.metadata import version
    prov["versions"]["flip-evaluator"] = version("flip-evaluator")
    rows, bv, loads, sizes, radii, truth_sha = [], [], [], {}, {}, {}
    earlier = []
    for d in args.add_run or []:  # scenes measured by an earlier run (another scene's truths came later)
        prev = json.loads((d / "bench.json").read_text(encoding="utf-8"))
        new = [s_ for s_ in prev["settings"]["scenes"] if s_ not in scenes]
        if prev["settings"]["blurs"] != {k: (v.to_dict() if v is not None else None) for k, v in bl.items()} or \
                prev["settings"]["directions_steps"] != [list(x) for x in ds_list]:
            raise SystemExit(f"--add-run {d}: its grid differs from this run's")
        earlier.append((prev, new))
        earlier_info = {"dir": str(d), "scenes": new, "provenance": prev["provenance"],
                        "load_range": prev["load_range"], "seconds": prev["seconds"], "partial": prev.get("partial")}
        earlier[-1] = (prev, new, earlier_info)
    done = []

    def save(final=False):
        all_rows = rows + [r for prev, new, _ in earlier for r in prev["rows"] if r["scene"] in new]
        all_bv = bv + [b_ for prev, new, _ in earlier for b_ in prev["bias_variance"] if b_["scene"] in new]
        sc_names = [n for n in scenes if any(r["scene"] == n for r in rows)] + \
            [n for _, new, _ in earlier for n in new]
        sz, rd = dict(sizes), dict(radii)
        for prev, new, _ in earlier:
            sz.update({n: prev["settings"]["sizes"][n] for n in new})
            rd.update({n: prev["settings"]["radius"][n] for n in new})
        res = {"provenance": prov, "partial": not final, "scenes_done": list(done),
               "settings": {"scenes": sc_names, "sizes": sz, "radius": rd, "directions_steps": ds_list,
                            "blurs": {k: (v.to_dict() if v is not None else None) for k, v in bl.items()},
                            "repeats": args.repeats, "seeds": args.seeds, "bias_variance_configs": BV_DS,
                            "dtype": "float32", "flip": {"dynamic_range": "LDR", "ppd": common.FLIP_PPD,
                                                         "input": "AO replicated to RGB, sRGB display value",
                                                         "reported": "mean over foreground"},
                            "hbao_params": HBAOParams().to_dict(), "data": str(args.data),
                            "truth_sha256": truth_sha},
               "load_range": [min(loads), max(loads)] if loads else [float("nan")] * 2,
               "bias_variance": all_bv, "earlier_runs": [e for _, _, e in earlier],
               "seconds": time.perf_counter() - t0, "rows": all_rows}
        res["provenance"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
        return write_outputs(res, out, plots=final and not args.no_plots,
                             update=final and args.update_docs and not args.quick)

    for name in scenes:
        sc = load(args.data, name, radius=args.radius)
        sizes[name] = f"{sc['depth'].shape[1]}x{sc['depth'].shape[0]}"
        radii[name] = sc["radius"]
        log(f"{name}: {sizes[name]}, R = {sc['radius']}, {int(sc['fg'].sum())} foreground px")

        def save_scene(sc=sc, name=name):
            radii[name] = sc["radius"]
            truth_sha[name] = sc.get("truth_sha256")
            save()

        loads += measure_scene(sc, ds_list, bl, args.repeats, args.seeds, log, rows, bv, save_scene,
                               flip_of_mean=args.flip_of_mean, wait_s=60.0 * args.wait_min)
        done.append(name)
    md = save(final=True)
    print(md)
    log(f"wrote {out}")
    return 0


def write_outputs(res, out, *, plots, update):
    """bench.json, bench.csv, summary.md (and the plot, and docs/benchmarks.md's block) from ``res``."""
    rows, scenes = res["rows"], res["settings"]["scenes"]
    res["fronts"], res["targets"] = fronts(rows, scenes), targets(rows, scenes)
    md = summary(res)
    (out / "bench.json").write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    import run_bench  # noqa: E402  (its CSV writer)

    run_bench.write_csv(rows, out / "bench.csv")
    if plots:
        plot(rows, scenes, out / "pareto_seed_scale.png")
    (out / "summary.md").write_text(md + "\n", encoding="utf-8")
    if update:
        update_docs(md)
    return md


def summarize(d: Path, *, update: bool, plots: bool = True) -> int:
    """Rewrite the outputs of an earlier run from its bench.json (e.g. one cut short: ``partial``)."""
    res = json.loads((d / "bench.json").read_text(encoding="utf-8"))
    print(write_outputs(res, d, plots=plots, update=update))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
