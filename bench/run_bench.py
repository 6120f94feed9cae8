#!/usr/bin/env python
"""Benchmark of hbao-ref: run time against error, for sampled HBAO and for a ray tracer.

One command (from the repository root, project venv with the ``truth`` and
``bench`` extras)::

    python bench/run_bench.py            # the full grid, all four scenes (~15-25 min on 2 cores)
    python bench/run_bench.py --quick    # one scene, a few configurations (~1 min)

For every bundled scene and configuration (directions x steps x resolution x
blur x dtype; the rest is ``HBAOParams``' defaults: angle bias 30 deg,
quadratic falloff, clamp, 4x4 noise texture) it measures

* run time: median over ``--repeats`` runs (default 5) after a warm-up run of
  the same scene, resolution and dtype, the runs going round-robin over the
  configurations (so a burst of load spreads over many of them); wall
  (``perf_counter``) and CPU seconds (``common.cpu_seconds``: all threads and
  hbao_ref's worker processes);
  the 1-minute load average around every run (its range per row);
* error against both truths of ``data/<scene>/`` (``scripts/make_truth.py``):
  converged HBAO at the same bias and falloff (``converged_b30``: the sampling
  error) and ray-traced uniform-weighted AO (``truth_uniform``: sampling +
  screen-space model error + the bias).  RMSE, mean absolute error, 99th
  percentile of the absolute error, fraction of pixels off by more than
  0.05, signed mean, and the RMSE in the depth-edge band, the image-border
  band and the interior (``bench/common.py``), all over foreground pixels;
  for the float32 rows also FLIP (NVIDIA's, LDR, 67 pixels per degree, AO
  as a grey display value: ``common.flip_metrics``).

The same at the seed's 1600 x 1200 scale, with the geometry-aware blurs and
the bias/noise split over noise seeds: ``bench/seed_scale.py``.

Beside them: the ray tracer (``hbao_ref.truth.raytraced_ao``, the same
definition, radius and falloff as the ray-traced truth, 2 replicas, seed 1 --
independent of the truth's seed 0) at increasing rays per pixel, timed the
same way (scene build included), and the model error of converged HBAO (bias
0 and 30) against the ray-traced truth.

A pipeline run is timed by stage, calling the same public functions in the
same order as :func:`hbao_ref.render` (estimator, then blur or upsampling);
one estimator run serves both the blur-off and the blur-on row, whose times
are the estimator's plus that of their own blur / upsampling step.  For the
cheap configurations (directions x steps <= 16) the outputs are checked to be
bit-identical with ``hbao_ref.render`` every run.

Before measuring, the cached converged truths are checked against the
current code (``converged_hbao`` at 300 random pixels per image must agree to
1e-5: float32 storage), so a stale cache cannot go unnoticed.  The blur's own
bias (the blurred converged image against the converged image) is reported
too: it is the floor that blurred configurations cannot go below.

Outputs (``bench/results/``, or ``bench/results/quick/`` with ``--quick``):
``bench.json`` (provenance, settings, every row, model-error breakdowns),
``bench.csv`` (every row), ``pareto.png`` (time against RMSE with the Pareto
front), ``model_error_<scene>.png`` (converged HBAO minus ray-traced truth) and
``summary.md`` (the tables of docs/benchmarks.md; ``--update-docs`` writes them
there between its GENERATED markers).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import RESULTS, ROOT, Stopwatch, error_metrics  # noqa: E402

IMPORTED_SOURCE = common.import_everything()  # the one version of the code this process runs

import hbao_ref  # noqa: E402
from hbao_ref import BlurParams, HBAOParams  # noqa: E402

FULL = {"scenes": list(common.SCENES), "directions": [2, 4, 6, 8, 16, 32], "steps": [2, 4, 6, 8, 16],
        "resolutions": ["full", "half"], "dtypes": ["float32", "float64"], "rt_spp": [4, 8, 16, 32, 64, 128, 256]}
QUICK = {"scenes": ["bunny"], "directions": [4, 6, 8], "steps": [4, 6, 8],
         "resolutions": ["full", "half"], "dtypes": ["float32", "float64"], "rt_spp": [16, 64]}
BLUR = BlurParams(radius_px=7, sigma_range=0.05, range_mode="relative", separable=True, normal_power=0.0,
                  range_reference="depth")  # the seed's 15x15, named: it stays the same if the defaults change
NO_BLUR_UPSAMPLE = BlurParams(radius_px=0)  # what render(..., blur=None, resolution="half") uses
RT_REPLICAS = 2
RT_SEED = 1
CHECK_RENDER_MAX_WORK = 16  # directions * steps at or below which outputs are checked against render()
DOC = ROOT / "docs" / "benchmarks.md"
BEGIN = "<!-- BEGIN GENERATED (bench/run_bench.py --update-docs{}) -->"
END = "<!-- END GENERATED{} -->"


# ---------------------------------------------------------------------------
# measurement
# ---------------------------------------------------------------------------


def pipeline(sc, p: HBAOParams, resolution: str, dtype):
    """One run of render()'s stages; returns ``(blur off, blur on, timings)``."""
    t = {}
    if resolution == "full":
        with Stopwatch() as s:
            raw = hbao_ref.hbao(sc.depth, sc.camera, p, normals=sc.normals, dtype=dtype)
        t["est"] = s
        off = raw
        with Stopwatch() as s:
            on = hbao_ref.cross_bilateral_blur(raw, sc.depth, params=BLUR, background_depth=p.background_depth,
                                               dtype=dtype)
        t["on"] = s
        t["off"] = None
    else:
        with Stopwatch() as s:
            dh, nh = hbao_ref.downsample_depth(sc.depth, normals=sc.normals, background_depth=p.background_depth)
            cam_h = hbao_ref.half_camera(sc.camera)
            raw = hbao_ref.hbao(dh, cam_h, p, normals=nh, dtype=dtype)
        t["est"] = s
        with Stopwatch() as s:
            off = hbao_ref.bilateral_upsample_blur(raw, dh, sc.depth, params=NO_BLUR_UPSAMPLE,
                                                   background_depth=p.background_depth, dtype=dtype)
        t["off"] = s
        with Stopwatch() as s:
            on = hbao_ref.bilateral_upsample_blur(raw, dh, sc.depth, params=BLUR,
                                                  background_depth=p.background_depth, dtype=dtype)
        t["on"] = s
    return np.asarray(off, dtype=dtype), np.asarray(on, dtype=dtype), t


def measure_group(sc, resolution, dtype_name, configs, repeats):
    """Time every (directions, steps) of one scene, resolution and dtype; rows for blur off and on.

    The runs go round-robin (repeat 1 of every configuration, then repeat 2,
    ...: ``common.round_robin``), so a burst of load from other processes
    spreads over many configurations instead of spoiling all runs of one.
    """
    dtype = np.dtype(dtype_name).type
    groups = [(D, S) for D, S in configs]
    st = {}
    for D, S in groups:
        st[D, S] = {"p": HBAOParams(radius=sc.radius, directions=D, steps=S, angle_bias_deg=CONV_REF["bias"]), "wall": {"off": [], "on": []},
                    "cpu": {"off": [], "on": []}, "est_wall": [], "est_cpu": []}

    def run(g):
        c = st[g]
        off, on, t = pipeline(sc, c["p"], resolution, dtype)
        c["est_wall"].append(t["est"].wall)
        c["est_cpu"].append(t["est"].cpu)
        for b in ("off", "on"):
            extra = t[b]
            c["wall"][b].append(t["est"].wall + (extra.wall if extra else 0.0))
            c["cpu"][b].append(t["est"].cpu + (extra.cpu if extra else 0.0))
        return off, on

    def check_render(g, first):
        D, S = g
        if D * S <= CHECK_RENDER_MAX_WORK:
            for b, img, blur in (("off", first[0], None), ("on", first[1], BLUR)):
                ref = hbao_ref.render(sc.depth, sc.camera, st[g]["p"], normals=sc.normals, blur=blur,
                                      resolution=resolution, dtype=dtype)
                if not np.array_equal(ref, img):
                    raise AssertionError(f"{sc.name} {D}x{S} {resolution} blur {b} {dtype_name}: "
                                         "stage-by-stage output differs from hbao_ref.render")

    _, first, loads = common.round_robin(
        groups, run, repeats, on_first=check_render,
        differ=lambda g: f"{sc.name} {g[0]}x{g[1]} {resolution} {dtype_name}: repeated runs differ")
    for g in groups:
        st[g].update(first=first[g], load=loads[g])
    rows = []
    for D, S in configs:
        c = st[D, S]
        for b, img in (("off", c["first"][0]), ("on", c["first"][1])):
            w, u = c["wall"][b], c["cpu"][b]
            row = {"scene": sc.name, "kind": "hbao", "directions": D, "steps": S, "resolution": resolution,
                   "blur": b == "on", "dtype": dtype_name, "rt_spp": None,
                   "wall_ms": 1e3 * float(np.median(w)), "cpu_ms": 1e3 * float(np.median(u)),
                   "wall_ms_min": 1e3 * float(np.min(w)), "wall_ms_max": 1e3 * float(np.max(w)),
                   "est_wall_ms": 1e3 * float(np.median(c["est_wall"])),
                   "est_cpu_ms": 1e3 * float(np.median(c["est_cpu"])),
                   "repeats": repeats, "load_min": min(c["load"]), "load_max": max(c["load"])}
            row.update(errors(sc, img, flip=dtype_name == "float32"))
            rows.append(row)
    return rows


CONV_REF = {"stem": "converged_b30"}  # the converged truth at the benchmark's angle bias (main() sets it)


def errors(sc, img, *, conv=True, flip=True):
    """Error metrics against the truths; with ``flip``, FLIP too (LDR, 67 ppd, mean over the foreground:
    ``common.flip_metrics``) -- for the float32 rows only, whose errors equal float64's to 1e-6."""
    A_rt, se_rt, _ = sc.truths["truth_uniform"]
    out = {}
    if conv:
        out.update(error_metrics(img, sc.truths[CONV_REF["stem"]][0], sc.regions, prefix="conv"))
        out.update(common.flip_metrics(img, sc.truths[CONV_REF["stem"]][0], sc.fg, prefix="conv") if flip else
                   {"conv_flip": None, "conv_flip_all": None, "conv_flip_p99": None})
    out.update(error_metrics(img, A_rt, sc.regions, prefix="rt", truth_se=se_rt))
    out.update(common.flip_metrics(img, A_rt, sc.fg, prefix="rt") if flip else
               {"rt_flip": None, "rt_flip_all": None, "rt_flip_p99": None})
    return out


def measure_raytracer(sc, spp, repeats):
    from hbao_ref.truth import raytraced_ao

    P, N = sc.points(), sc.normals[sc.fg]
    t = _truth_settings(sc)

    def run(_):
        return raytraced_ao(sc.triangles, P, N, radius=sc.radius, falloff=t["falloff"], weighting=t["weighting"],
                            samples=spp, replicas=RT_REPLICAS, seed=RT_SEED).A

    times, first, loads = common.round_robin(
        [spp], run, repeats, differ=lambda _: f"{sc.name}: ray tracer at {spp} spp is not deterministic")
    wall, cpu, loads = [s.wall for s in times[spp]], [s.cpu for s in times[spp]], loads[spp]
    img = np.ones(sc.depth.shape)
    img[sc.fg] = first[spp]
    row = {"scene": sc.name, "kind": "raytraced", "directions": None, "steps": None, "resolution": "full",
           "blur": False, "dtype": "float32 rays", "rt_spp": spp,
           "wall_ms": 1e3 * float(np.median(wall)), "cpu_ms": 1e3 * float(np.median(cpu)),
           "wall_ms_min": 1e3 * float(np.min(wall)), "wall_ms_max": 1e3 * float(np.max(wall)),
           "est_wall_ms": None, "est_cpu_ms": None, "repeats": repeats, "load_min": min(loads),
           "load_max": max(loads)}
    row.update(errors(sc, img, conv=False))
    return row


def _truth_settings(sc):
    return sc.truths["truth_uniform"][2]


def model_rows(sc):
    """Converged HBAO (bias 0 and 30) against the ray-traced truth: the screen-space model error."""
    A_rt, se_rt, _ = sc.truths["truth_uniform"]
    rows = []
    for stem in ("converged_b0", "converged_b30"):
        A, _, meta = sc.truths[stem]
        row = {"scene": sc.name, "kind": f"model:{stem}", "directions": meta["directions"], "steps": None,
               "resolution": "full", "blur": False, "dtype": "float64", "rt_spp": None,
               "wall_ms": 1e3 * meta["seconds"], "cpu_ms": 1e3 * meta.get("cpu_seconds", float("nan")),
               "wall_ms_min": None, "wall_ms_max": None, "est_wall_ms": None, "est_cpu_ms": None,
               "repeats": 1, "load_min": meta["machine"].get("loadavg_before"), "load_max": None}
        row.update(error_metrics(A, A_rt, sc.regions, prefix="rt", truth_se=se_rt))
        rows.append(row)
    return rows


def check_cached_converged(sc, n=300) -> dict:
    """Recompute the cached converged truths at ``n`` random foreground pixels with the current code."""
    rng = np.random.default_rng(12345)
    idx = np.argwhere(sc.fg)
    pix = idx[np.sort(rng.choice(len(idx), min(n, len(idx)), replace=False))]
    out = {}
    for stem in ("converged_b30", "converged_b0"):
        A, _, meta = sc.truths[stem]
        now = hbao_ref.converged_hbao(sc.depth, sc.camera,
                                      hbao_ref.HBAOParams(radius=meta["radius"], angle_bias_deg=meta["angle_bias_deg"],
                                                          falloff=meta["falloff"]),
                                      directions=meta["directions"], normals=sc.normals, pixels=pix)
        d = float(np.abs(now - A[pix[:, 0], pix[:, 1]]).max())
        if d > 1e-5:
            raise SystemExit(f"{sc.name}: data/{sc.name}/{stem}.exr is stale (max difference {d:.2e} at {len(pix)} "
                             f"pixels): rerun  python scripts/make_truth.py {sc.name} --only converged")
        out[stem] = {"pixels": int(len(pix)), "max_abs_diff": d}
    return out


def blur_bias(sc) -> dict:
    """The blur applied to the converged image (bias 30) against that image, full resolution.

    For the seed's 15x15 (the benchmark's blur) and, for comparison, smaller kernels (other defaults kept).
    """
    A = sc.truths["converged_b30"][0]
    out = {}
    for r in (BLUR.radius_px, 4, 2):
        b = hbao_ref.cross_bilateral_blur(A, sc.depth, params=BLUR.replace(radius_px=r))
        e = (b - A)[sc.fg]
        out[f"radius_px={r}"] = {"rmse": float(np.sqrt(np.mean(e ** 2))), "p99": float(np.percentile(np.abs(e), 99)),
                                 "mean": float(e.mean())}
    return out


def model_breakdown(sc) -> dict:
    """Where the model error (converged_b0 - ray-traced) is: by label, by distance to a depth edge, by region."""
    A_rt, se_rt, _ = sc.truths["truth_uniform"]
    A = sc.truths["converged_b0"][0]
    e = A - A_rt
    fg = sc.fg
    out = {"regions": {}, "labels": {}, "edge_distance_px": {}}

    def stats(m):
        if not m.any():
            return None
        x = e[m]
        return {"pixels": int(m.sum()), "fraction": float(m.sum() / fg.sum()), "rmse": float(np.sqrt(np.mean(x ** 2))),
                "mean": float(x.mean()), "p99": float(np.percentile(np.abs(x), 99)),
                "bad": float(np.mean(np.abs(x) > common.BAD_PIXEL))}

    for r in ("fg", "edge", "border", "interior"):
        out["regions"][r] = stats(sc.regions[r])
    for lab, name in ((0, "floor"), (1, "wall"), (2, "object")):
        out["labels"][name] = stats(fg & (sc.labels == lab))
    bins = [0, 1, 2, 4, 8, 16, 32, np.inf]
    for lo, hi in zip(bins[:-1], bins[1:]):
        out["edge_distance_px"][f"[{lo},{hi})"] = stats(fg & (sc.edge_distance >= lo) & (sc.edge_distance < hi))
    H, W = fg.shape
    ii, jj = np.mgrid[0:H, 0:W]
    to_border = np.minimum.reduce([jj + 0.5, W - (jj + 0.5), ii + 0.5, H - (ii + 0.5)])
    not_edge = fg & ~sc.regions["edge"]
    out["border_distance_px"] = {}
    for lo, hi in zip([0, 2, 4, 8, 16, 32], [2, 4, 8, 16, 32, np.inf]):
        out["border_distance_px"][f"[{lo},{hi})"] = stats(not_edge & (to_border >= lo) & (to_border < hi))
    out["truth_rms_stderr"] = float(np.sqrt(np.mean(se_rt[fg] ** 2)))
    return out


# ---------------------------------------------------------------------------
# analysis
# ---------------------------------------------------------------------------


def config_key(r):
    return (r["directions"], r["steps"], r["resolution"], r["blur"], r["dtype"])


def config_name(k):
    D, S, res, blur, dt = k
    return f"{D} dir x {S} steps, {res}, {'blur' if blur else 'no blur'}, {dt}"


def pooled(rows, scenes):
    """Per HBAO configuration: the sum of median times over scenes and the worst error over scenes."""
    by = {}
    for r in rows:
        if r["kind"] == "hbao":
            by.setdefault(config_key(r), {})[r["scene"]] = r
    out = {}
    for k, d in by.items():
        if set(d) != set(scenes):
            continue
        out[k] = {"time_ms": sum(d[s]["wall_ms"] for s in scenes), "per_scene": d}
    return out


def worst(entry, metric):
    return max(r[metric] for r in entry["per_scene"].values())


pareto = common.pareto


def recommendations(rows, scenes, model):
    pool = pooled(rows, scenes)
    model_ref = {s: model[s][CONV_REF["stem"]] for s in scenes}
    crit = [
        ("cheapest within 0.02 RMSE of converged", lambda e: worst(e, "conv_rmse") <= 0.02),
        ("cheapest within 0.01 RMSE of converged", lambda e: worst(e, "conv_rmse") <= 0.01),
        ("cheapest within 0.005 RMSE of converged", lambda e: worst(e, "conv_rmse") <= 0.005),
        ("cheapest with <= 1 % of pixels off converged by > 0.05", lambda e: worst(e, "conv_bad") <= 0.01),
        ("cheapest with 99th-percentile error vs converged <= 0.05", lambda e: worst(e, "conv_p99") <= 0.05),
        ("cheapest within 0.005 of converged HBAO's own RMSE vs ray-traced",
         lambda e: all(r["rt_rmse"] <= model_ref[s] + 0.005 for s, r in e["per_scene"].items())),
    ]
    out = []
    metric_of = {0: "conv_rmse", 1: "conv_rmse", 2: "conv_rmse", 3: "conv_bad", 4: "conv_p99", 5: "rt_rmse"}
    for ci, (label, ok) in enumerate(crit):
        for restrict, sel in (("any", lambda k: True),
                              ("half resolution", lambda k: k[2] == "half"),
                              ("blur on", lambda k: k[3])):
            keys = [k for k in pool if sel(k)]
            cands = [(pool[k]["time_ms"], k) for k in keys if ok(pool[k])]
            if not cands:
                m = metric_of[ci]
                best = min(keys, key=lambda k: worst(pool[k], m)) if keys else None
                out.append({"criterion": label, "restrict": restrict, "config": None, "best_metric": m,
                            "best_config": best, "best_value": worst(pool[best], m) if best else None})
                continue
            t, k = min(cands)
            e = pool[k]
            out.append({"criterion": label, "restrict": restrict, "config": k, "time_ms": t,
                        "per_scene_ms": {s: e["per_scene"][s]["wall_ms"] for s in scenes},
                        "worst_conv_rmse": worst(e, "conv_rmse"), "worst_conv_p99": worst(e, "conv_p99"),
                        "worst_conv_bad": worst(e, "conv_bad"), "worst_rt_rmse": worst(e, "rt_rmse")})
    return out


# ---------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------


def write_csv(rows, path):
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def plot_pareto(rows, scenes, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    fig, axes = plt.subplots(2, len(scenes), figsize=(3.6 * len(scenes) + 0.5, 6.6), squeeze=False)
    styles = {("full", False): ("tab:blue", "full, no blur"), ("full", True): ("tab:green", "full, blur"),
              ("half", False): ("tab:orange", "half, no blur"), ("half", True): ("tab:red", "half, blur")}
    for j, s in enumerate(scenes):
        hb = [r for r in rows if r["scene"] == s and r["kind"] == "hbao"]
        rt = sorted((r for r in rows if r["scene"] == s and r["kind"] == "raytraced"), key=lambda r: r["rt_spp"])
        mod = {r["kind"]: r for r in rows if r["scene"] == s and r["kind"].startswith("model:")}
        for i, (metric, title) in enumerate((("conv_rmse", f"vs converged HBAO ({CONV_REF['stem']})"),
                                             ("rt_rmse", "vs ray-traced truth"))):
            ax = axes[i][j]
            for (res_, blur), (col, lab) in styles.items():
                for dt, mk in (("float32", "o"), ("float64", "x")):
                    sel = [r for r in hb if r["resolution"] == res_ and r["blur"] == blur and r["dtype"] == dt]
                    if sel:
                        ax.scatter([r["wall_ms"] for r in sel], [max(r[metric], 1e-4) for r in sel], s=12, c=col,
                                   marker=mk, alpha=0.7, label=f"{lab}, {dt}" if (i, j) == (0, 0) else None)
            pts = [(r["wall_ms"], r[metric]) for r in hb]
            if pts:
                fr = sorted((pts[k] for k in pareto(pts)))
                ax.step([p[0] for p in fr], [max(p[1], 1e-4) for p in fr], where="post", c="k", lw=1.2,
                        label="Pareto front (HBAO)" if (i, j) == (0, 0) else None)
            if metric == "rt_rmse" and rt:
                ax.plot([r["wall_ms"] for r in rt], [r["rt_rmse"] for r in rt], "-s", c="purple", ms=4,
                        label="ray tracer (spp)" if j == 0 else None)
                for r in rt:
                    ax.annotate(str(r["rt_spp"]), (r["wall_ms"], r["rt_rmse"]), fontsize=6,
                                textcoords="offset points", xytext=(3, 3))
                if "model:converged_b30" in mod:
                    ax.axhline(mod["model:converged_b30"]["rt_rmse"], c="grey", ls="--", lw=0.8,
                               label="converged HBAO (bias 30)" if j == 0 else None)
                if "model:converged_b0" in mod:
                    ax.axhline(mod["model:converged_b0"]["rt_rmse"], c="grey", ls=":", lw=0.8,
                               label="converged HBAO (bias 0)" if j == 0 else None)
            if metric == "conv_rmse":
                ax.axhline(0.02, c="grey", ls="--", lw=0.6)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{s}: {title}", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("median wall time (ms)", fontsize=7)
            if j == 0:
                ax.set_ylabel("RMSE over foreground", fontsize=7)
            ax.grid(True, which="both", lw=0.3, alpha=0.5)
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.yaxis.set_minor_formatter(FormatStrFormatter("%.2g"))
    fig.legend(loc="lower center", ncol=6, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=72)
    plt.close(fig)


def plot_model_error(sc, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    A_rt = sc.truths["truth_uniform"][0]
    A = sc.truths["converged_b0"][0]
    e = np.where(sc.fg, A - A_rt, np.nan)
    fig, axes = plt.subplots(1, 3, figsize=(11, 2.9))
    for ax, img, title in ((axes[0], A, "converged HBAO, bias 0"), (axes[1], A_rt, "ray-traced (uniform)")):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(title, fontsize=8)
    im = axes[2].imshow(e, cmap="RdBu", vmin=-0.2, vmax=0.2, interpolation="nearest")
    axes[2].contour(sc.regions["edge"], levels=[0.5], colors="k", linewidths=0.3)
    axes[2].set_title("difference (HBAO - ray-traced; blue = HBAO too bright)\nblack: depth-edge band",
                      fontsize=8)
    fig.colorbar(im, ax=axes[2], fraction=0.035)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{sc.name}: screen-space model error at R = {sc.radius}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def fmt(x, nd=4):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}"


def summary_markdown(res) -> str:
    prov, rows, scenes = res["provenance"], res["rows"], res["settings"]["scenes"]
    L = []
    m = prov["machine"]
    g = prov["git"]
    L.append(f"Run: {prov['date_utc']} UTC, `{prov['command']}`, on {m['cpu']} ({m['cpu_count']} CPUs, "
             f"{m['memory_gib']} GiB), Python {prov['versions']['python']}, NumPy {prov['versions']['numpy']}, "
             f"SciPy {prov['versions']['scipy']}, embreex {prov['versions']['embreex']}; commit "
             f"`{(g['commit'] or '?')[:12]}`{' + uncommitted changes' if g['dirty'] else ''} "
             f"(source SHA-256 `{g['source_sha256'][:12]}`"
             f"{' -- all of it imported at the start; the files changed on disk during the run' if g.get('files_changed_during_run') else ''}). Load average (1 min) during the measurements: "
             f"{res['load_range'][0]:.2f}-{res['load_range'][1]:.2f} (other processes shared the machine). "
             f"Total run time {res['seconds'] / 60:.1f} min. R = {res['settings']['radius']}, "
             f"median of {res['settings']['repeats']} runs after a warm-up.")
    L.append("")
    L.append("### Recommended configurations")
    L.append("")
    L.append("Cheapest configuration (sum over the scenes of the median wall time) meeting each criterion on "
             "*every* scene; errors are the worst over the scenes.")
    L.append("")
    L.append("| criterion | among | configuration | total ms | per-scene ms | RMSE vs conv | p99 vs conv | >0.05 vs conv | RMSE vs ray-traced |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for r in res["recommendations"]:
        if r["config"] is None:
            if r["best_config"] is None:
                L.append(f"| {r['criterion']} | {r['restrict']} | none | | | | | | |")
            else:
                L.append(f"| {r['criterion']} | {r['restrict']} | none (best: {config_name(tuple(r['best_config']))}, "
                         f"worst {r['best_metric']} {r['best_value']:.4f}) | | | | | | |")
            continue
        ps = " / ".join(f"{r['per_scene_ms'][s]:.0f}" for s in scenes)
        L.append(f"| {r['criterion']} | {r['restrict']} | {config_name(tuple(r['config']))} | {r['time_ms']:.0f} | "
                 f"{ps} | {fmt(r['worst_conv_rmse'])} | {fmt(r['worst_conv_p99'])} | "
                 f"{100 * r['worst_conv_bad']:.2f} % | {fmt(r['worst_rt_rmse'])} |")
    L.append("")
    L.append(f"Per-scene times are in the order {' / '.join(scenes)}.")
    L.append("")
    # default config
    L.append("### The default configuration (6 directions x 6 steps)")
    L.append("")
    L.append("| scene | resolution | blur | dtype | ms (CPU ms) | RMSE conv | FLIP conv | MAE conv | p99 conv | >0.05 conv | RMSE ray-traced | FLIP ray-traced | mean ray-traced |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["kind"] == "hbao" and r["directions"] == 6 and r["steps"] == 6 and r["dtype"] == res["settings"]["dtypes"][0]:
            L.append(f"| {r['scene']} | {r['resolution']} | {'on' if r['blur'] else 'off'} | {r['dtype']} | "
                     f"{r['wall_ms']:.0f} ({r['cpu_ms']:.0f}) | {fmt(r['conv_rmse'])} | {fmt(r.get('conv_flip'))} | "
                     f"{fmt(r['conv_mae'])} | {fmt(r['conv_p99'])} | {100 * r['conv_bad']:.2f} % | {fmt(r['rt_rmse'])} | "
                     f"{fmt(r.get('rt_flip'))} | {fmt(r['rt_mean'])} |")
    L.append("")
    # pooled Pareto front
    pool = pooled(rows, scenes)
    keys = list(pool)
    if keys:
        pts = [(pool[k]["time_ms"], worst(pool[k], "conv_rmse")) for k in keys]
        L.append("### Pareto front over all scenes (total time against the worst RMSE vs converged)")
        L.append("")
        L.append("| configuration | total ms | worst RMSE vs conv | worst FLIP vs conv | worst p99 vs conv | worst RMSE vs ray-traced |")
        L.append("|---|---|---|---|---|---|")
        for i in sorted(pareto(pts), key=lambda i: pts[i][0]):
            k = keys[i]
            flips = [r.get("conv_flip") for r in pool[k]["per_scene"].values()]
            L.append(f"| {config_name(k)} | {pts[i][0]:.0f} | {fmt(pts[i][1])} | "
                     f"{fmt(max(flips)) if None not in flips else '-'} | {fmt(worst(pool[k], 'conv_p99'))} | "
                     f"{fmt(worst(pool[k], 'rt_rmse'))} |")
        L.append("")
    # float32 vs float64
    f32 = {config_key(r)[:4] + (r["scene"],): r for r in rows if r["kind"] == "hbao" and r["dtype"] == "float32"}
    f64 = {config_key(r)[:4] + (r["scene"],): r for r in rows if r["kind"] == "hbao" and r["dtype"] == "float64"}
    both = sorted(set(f32) & set(f64), key=str)
    if both:
        dr = [abs(f32[k]["conv_rmse"] - f64[k]["conv_rmse"]) for k in both]
        tr = [f32[k]["wall_ms"] / f64[k]["wall_ms"] for k in both]
        L.append(f"float32 against float64 over {len(both)} paired rows: |RMSE difference| at most {max(dr):.1e} "
                 f"(median {np.median(dr):.1e}); time ratio float32/float64 median {np.median(tr):.2f} "
                 f"(range {min(tr):.2f}-{max(tr):.2f}).")
        L.append("")
    # ray tracer
    L.append("### The ray tracer at increasing rays per pixel (uniform, quadratic, scene build included)")
    L.append("")
    L.append("| scene | spp | ms (CPU ms) | RMSE vs ray-traced truth | same, truth noise removed | FLIP | p99 | >0.05 |")
    L.append("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["kind"] == "raytraced":
            L.append(f"| {r['scene']} | {r['rt_spp']} | {r['wall_ms']:.0f} ({r['cpu_ms']:.0f}) | {fmt(r['rt_rmse'])} | "
                     f"{fmt(r['rt_rmse_corr'])} | {fmt(r.get('rt_flip'))} | {fmt(r['rt_p99'])} | {100 * r['rt_bad']:.2f} % |")
    L.append("")
    # model error
    k = f"radius_px={BLUR.radius_px}"
    L.append("The blur's own bias -- the seed's 15x15 cross bilateral blur applied to the *converged* image "
             "(bias 30), against that image, full resolution -- a floor for every blurred configuration: "
             + ", ".join(f"{s} RMSE {res['model_error'][s]['blur_bias_full_res'][k]['rmse']:.4f} "
                         f"(p99 {res['model_error'][s]['blur_bias_full_res'][k]['p99']:.3f})" for s in scenes)
             + f" (`{k}`). Smaller kernels, for comparison (RMSE): "
             + "; ".join(f"{s} " + ", ".join(f"{kk} {v['rmse']:.4f}" for kk, v in
                                           res['model_error'][s]['blur_bias_full_res'].items() if kk != k)
                         for s in scenes) + ".")
    L.append("")
    L.append("### Screen-space model error: converged HBAO against the ray-traced truth")
    L.append("")
    L.append("| scene | bias | RMSE | mean (signed) | MAE | p99 | >0.05 | RMSE edge band | RMSE border band | RMSE interior |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["kind"].startswith("model:"):
            b = "0" if r["kind"].endswith("b0") else "30"
            L.append(f"| {r['scene']} | {b} | {fmt(r['rt_rmse'])} | {fmt(r['rt_mean'])} | {fmt(r['rt_mae'])} | "
                     f"{fmt(r['rt_p99'])} | {100 * r['rt_bad']:.1f} % | {fmt(r['rt_rmse_edge'])} | "
                     f"{fmt(r['rt_rmse_border'])} | {fmt(r['rt_rmse_interior'])} |")
    L.append("")
    L.append("Bias 0, by region (share of foreground pixels, RMSE, signed mean) and by surface:")
    L.append("")
    L.append("| scene | edge band | border band | interior | floor | wall | object |")
    L.append("|---|---|---|---|---|---|---|")
    for s in scenes:
        mb = res["model_error"][s]
        cells = []
        for grp, key in (("regions", "edge"), ("regions", "border"), ("regions", "interior"),
                         ("labels", "floor"), ("labels", "wall"), ("labels", "object")):
            st = mb[grp][key]
            cells.append("-" if st is None else f"{100 * st['fraction']:.0f} %: {st['rmse']:.3f} ({st['mean']:+.3f})")
        L.append(f"| {s} | " + " | ".join(cells) + " |")
    L.append("")
    L.append("Bias 0, RMSE (signed mean) by distance to the nearest depth edge, in pixels:")
    L.append("")
    bins = list(res["model_error"][scenes[0]]["edge_distance_px"])
    L.append("| scene | " + " | ".join(bins) + " |")
    L.append("|---|" + "---|" * len(bins))
    for s in scenes:
        mb = res["model_error"][s]["edge_distance_px"]
        L.append(f"| {s} | " + " | ".join("-" if mb[b] is None else f"{mb[b]['rmse']:.3f} ({mb[b]['mean']:+.3f})"
                                          for b in bins) + " |")
    L.append("")
    bins = list(res["model_error"][scenes[0]]["border_distance_px"])
    L.append("Bias 0, outside the edge band, RMSE (signed mean) by distance to the image border, in pixels:")
    L.append("")
    L.append("| scene | " + " | ".join(bins) + " |")
    L.append("|---|" + "---|" * len(bins))
    for s in scenes:
        mb = res["model_error"][s]["border_distance_px"]
        L.append(f"| {s} | " + " | ".join("-" if mb[b] is None else f"{mb[b]['rmse']:.3f} ({mb[b]['mean']:+.3f})"
                                          for b in bins) + " |")
    L.append("")
    return "\n".join(L)


def update_docs(md: str, tag: str = ""):
    """Replace the block between the GENERATED markers (``tag`` e.g. " --bias 0") of docs/benchmarks.md."""
    common.replace_generated(DOC, BEGIN.format(tag), END.format(tag), md)


# ---------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one scene, a few configurations (about a minute)")
    ap.add_argument("--scenes", nargs="+", choices=common.SCENES)
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per configuration (median; default 5)")
    ap.add_argument("--out", type=Path, help="output folder (default bench/results, or bench/results/quick)")
    ap.add_argument("--bias", type=float, choices=(30.0, 0.0), default=30.0,
                    help="angle bias of every configuration (default 30, HBAOParams' default); errors are against "
                         "the converged truth at the same bias")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--update-docs", action="store_true", help="write the tables into docs/benchmarks.md")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    CONV_REF.update(stem=f"converged_b{args.bias:.0f}", bias=args.bias)
    grid = dict(QUICK if args.quick else FULL)
    if args.scenes:
        grid["scenes"] = args.scenes
    out = args.out or (RESULTS / "quick" if args.quick else RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    prov = common.provenance(IMPORTED_SOURCE)
    rows, model, breakdown = [], {}, {}
    radius = None
    for name in grid["scenes"]:
        sc = common.load_scene(name)
        if radius is None:
            radius = sc.radius
        elif sc.radius != radius:
            raise SystemExit(f"scene {name}: truth radius {sc.radius} differs from {radius}")
        print(f"[{time.perf_counter() - t_start:6.0f} s] {name}: R = {sc.radius}, {int(sc.fg.sum())} foreground px",
              flush=True)
        mr = model_rows(sc)
        rows += mr
        model[name] = {r["kind"].split(":", 1)[1]: r["rt_rmse"] for r in mr}
        breakdown[name] = model_breakdown(sc)
        breakdown[name]["cache_check"] = check_cached_converged(sc)
        breakdown[name]["blur_bias_full_res"] = blur_bias(sc)
        if not args.no_plots:
            plot_model_error(sc, out / f"model_error_{name}.png")
        for res in grid["resolutions"]:
            for dt in grid["dtypes"]:
                pipeline(sc, HBAOParams(radius=sc.radius, directions=2, steps=2), res, np.dtype(dt).type)  # warm-up
                configs = [(D, S) for D in grid["directions"] for S in grid["steps"]]
                rs = measure_group(sc, res, dt, configs, args.repeats)
                rows += rs
                for a, b in zip(rs[0::2], rs[1::2]):
                    print(f"[{time.perf_counter() - t_start:6.0f} s] {name} {res} {dt} {a['directions']:2d}x"
                          f"{a['steps']:2d}: {a['wall_ms']:7.1f} / {b['wall_ms']:7.1f} ms, RMSE conv "
                          f"{a['conv_rmse']:.4f} / {b['conv_rmse']:.4f} (no blur / blur), "
                          f"load {a['load_min']}-{a['load_max']}", flush=True)
        measure_raytracer(sc, min(grid["rt_spp"]), 1)  # warm-up
        for spp in grid["rt_spp"]:
            r = measure_raytracer(sc, spp, args.repeats)
            rows.append(r)
            print(f"[{time.perf_counter() - t_start:6.0f} s] {name} ray tracer {spp:4d} spp: {r['wall_ms']:7.1f} ms, "
                  f"RMSE vs ray-traced {r['rt_rmse']:.4f}", flush=True)
    loads = [x for r in rows if not r["kind"].startswith("model:")
             for x in (r["load_min"], r["load_max"]) if x is not None]
    res = {
        "provenance": prov,
        "settings": {**grid, "radius": radius, "repeats": args.repeats, "quick": args.quick,
                     "converged_reference": CONV_REF["stem"],
                     "hbao_params": {k: v for k, v in HBAOParams(radius=radius, angle_bias_deg=args.bias).to_dict().items()
                                     if k not in ("directions", "steps")},
                     "blur": BLUR.to_dict(), "rt_replicas": RT_REPLICAS, "rt_seed": RT_SEED,
                     "edge_rel_depth": common.EDGE_REL_DEPTH, "edge_band_px": common.EDGE_BAND_PX,
                     "bad_pixel": common.BAD_PIXEL,
                     "truths": {s: {stem: common.read_truth(common.DATA / s / f"{stem}.exr")[2]
                                    for stem in common.TRUTH_STEMS} for s in grid["scenes"]}},
        "load_range": [min(loads), max(loads)] if loads else [float("nan")] * 2,
        "rows": f"{len(rows)} rows in bench.csv (columns: see docs/benchmarks.md)",
        "model_error": breakdown,
        "recommendations": recommendations(rows, grid["scenes"], model),
    }
    res["seconds"] = time.perf_counter() - t_start
    res["provenance"]["loadavg_end"] = [round(x, 2) for x in __import__("os").getloadavg()]
    res["provenance"]["git"]["source_sha256_on_disk_at_end"] = common.source_digest()
    res["provenance"]["git"]["files_changed_during_run"] = (
        res["provenance"]["git"]["source_sha256_on_disk_at_end"] != IMPORTED_SOURCE)
    if res["provenance"]["git"]["files_changed_during_run"]:
        print("note: the source files changed on disk during the run; this process ran the code it imported at "
              f"the start (source SHA-256 {IMPORTED_SOURCE[:12]})", file=sys.stderr)
    md = summary_markdown({**res, "rows": rows})
    (out / "bench.json").write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    write_csv(rows, out / "bench.csv")
    if not args.no_plots:
        plot_pareto(rows, grid["scenes"], out / "pareto.png")
    (out / "summary.md").write_text(md + "\n", encoding="utf-8")
    if args.update_docs:
        if args.quick:
            raise SystemExit("--update-docs takes the full run's numbers: drop --quick")
        update_docs(md, "" if args.bias == 30.0 else f" --bias {args.bias:.0f}")
    print(md)
    print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}/ in {res['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
