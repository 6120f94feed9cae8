#!/usr/bin/env python
"""Which estimator is closer to the ray-traced truth, at what cost: horizon (seed, SDK presets) against N.V (HBAO+ lineage).

One command (repository root, project venv with the ``truth`` and ``bench`` extras)::

    python bench/estimators.py                 # both seed-scale scenes, 3 timed repeats
    python bench/estimators.py --quick         # a 400x300 centre crop, 1 repeat, no FLIP (a sanity run)
    python bench/estimators.py --update-docs   # also rewrites its block of docs/benchmarks.md

Scenes: ``hbao_ref.scenes.SEED_SCALE_SCENES`` (``data/bunny_1600``, ``data/blender_1600``, 1600 x 1200),
each with its ray-traced truth ``truth_uniform.exr`` (uniform-solid-angle AO, the same quantity as the
horizon integral; ``scripts/make_truth.py``) at the truths' radius ``R``. Every configuration runs at that
``R`` with the scene's normals, float32, no blur (the raw AO), ``sky_depth=None`` (the ray tracer has no
sky):

* horizon: ``HBAOParams()`` (the seed's 6 x 6, bias 30) and the presets ``sdk_normal``, ``sdk_quality``,
  ``dx11``;
* N.V: the presets ``gl_ssao``, ``gl_ssao_cacheaware``, ``hbao_plus`` (skipped, with a note, where
  ``HBAOParams`` has no such preset).

Measured per configuration and scene, over the foreground:

* ``RMSE`` and ``FLIP`` (``bench/common.py``: LDR, 67 ppd, foreground mean) against the ray-traced AO, as
  shipped (each preset's own contrast and power);
* ``RMSE fit``, ``FLIP fit``: with ``A ** p`` for the exponent ``p`` in [0.25, 8] that minimises the RMSE
  against the truth (golden-section search on the log of ``p``), the same for every estimator: the
  distance that remains once a tone curve is allowed, which is what an artist tuning "intensity" can reach;
  ``p`` is reported;
* time: median wall and CPU seconds of ``hbao()`` over ``--repeats`` round-robin runs
  (``common.round_robin``), and the ratio of the median wall time to the seed's ``HBAOParams()`` timed in
  the same rounds (the yardstick).

Outputs: ``bench/results/estimators/`` (``--quick``: ``estimators_quick/``): ``bench.json`` (provenance,
settings, rows) and ``summary.md`` (the table of docs/benchmarks.md). Run time on the 2-core machine,
estimated from ``--quick`` (a 1/16 crop: 26 s wall on a busy machine): about 3 minutes of ``hbao()``
per round over both scenes, so 9-10 minutes with 3 repeats, plus 28 FLIP evaluations at about 12 CPU
seconds each: 12-15 minutes in all (``--repeats 1``: about 8).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import RESULTS, ROOT  # noqa: E402

IMPORTED_SOURCE = common.import_everything()

import hbao_ref  # noqa: E402
from hbao_ref import HBAOParams  # noqa: E402
from hbao_ref.params import PRESETS  # noqa: E402

DTYPE = np.float32
DOC = ROOT / "docs" / "benchmarks.md"
BEGIN = "<!-- BEGIN GENERATED (bench/estimators.py --update-docs) -->"
END = "<!-- END GENERATED estimators -->"
YARDSTICK = "seed 6x6"
#: (label, estimator family, preset name or None for HBAOParams())
CONFIGS = [
    (YARDSTICK, "horizon", None),
    ("sdk_normal", "horizon", "sdk_normal"),
    ("sdk_quality", "horizon", "sdk_quality"),
    ("dx11", "horizon", "dx11"),
    ("gl_ssao", "ndotv", "gl_ssao"),
    ("gl_ssao_cacheaware", "ndotv", "gl_ssao_cacheaware"),
    ("hbao_plus", "ndotv", "hbao_plus"),
]
P_RANGE = (0.25, 8.0)


def params_for(preset, radius):
    if preset is None:
        return HBAOParams(radius=radius)
    return HBAOParams.preset(preset, radius=radius)


def load_scene(name, quick):
    """Depth, camera, normals and the ray-traced truth of a seed-scale scene (``--quick``: a centre crop)."""
    import os

    os.environ["HBAO_REF_DATA"] = str(common.DATA)
    from hbao_ref.scenes import load_scene as load

    depth, cam, normals = load(name)
    truth, _se, meta = common.read_truth(common.DATA / name / "truth_uniform.exr")
    radius = float(meta["radius"])
    if quick:
        H, W = depth.shape
        h, w = 300, 400
        i0, j0 = (H - h) // 2, (W - w) // 2
        sl = (slice(i0, i0 + h), slice(j0, j0 + w))
        depth, truth = depth[sl], truth[sl]
        normals = None if normals is None else normals[sl]
        cam = hbao_ref.Camera.from_intrinsics(cam.fx, cam.fy, cam.cx - j0, cam.cy - i0, w, h) if not cam.ortho else \
            hbao_ref.Camera(w, h, cam.fx, cam.fy, cam.cx - j0, cam.cy - i0, ortho=True)
    fg = np.isfinite(depth) & (depth > 0)
    return dict(name=name, depth=depth, camera=cam, normals=normals, truth=np.asarray(truth, np.float64), fg=fg,
                radius=radius)


def rmse(a, t, fg):
    d = np.asarray(a, np.float64)[fg] - t[fg]
    return float(np.sqrt(np.mean(d * d)))


def fit_power(a, t, fg):
    """The exponent ``p`` in :data:`P_RANGE` minimising the RMSE of ``a ** p`` against ``t`` (golden section in log p)."""
    x = np.clip(np.asarray(a, np.float64)[fg], 0.0, 1.0)
    y = t[fg]

    def f(lp):
        return float(np.mean((x ** math.exp(lp) - y) ** 2))

    lo, hi = math.log(P_RANGE[0]), math.log(P_RANGE[1])
    g = (math.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = f(c), f(d)
    for _ in range(60):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = f(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = f(d)
    return math.exp((lo + hi) / 2)


def measure(scenes, repeats, flip, log):
    rows, notes = [], []
    configs = []
    for label, family, preset in CONFIGS:
        if preset is not None and preset not in PRESETS:
            notes.append(f"{label}: HBAOParams has no preset {preset!r}; not measured")
            continue
        configs.append((label, family, preset))
    for sc in scenes:
        runs = {label: params_for(preset, sc["radius"]) for label, _f, preset in configs}

        def run(label, sc=sc, runs=runs):
            return hbao_ref.hbao(sc["depth"], sc["camera"], runs[label], normals=sc["normals"], dtype=DTYPE)

        labels = [c[0] for c in configs]
        times, first, loads = common.round_robin(labels, run, repeats, differ=lambda g: f"{sc['name']} {g}: runs differ")
        wall0 = float(np.median([s.wall for s in times[YARDSTICK]])) if YARDSTICK in times else float("nan")
        for label, family, preset in configs:
            a = np.asarray(first[label], np.float64)
            t, fg = sc["truth"], sc["fg"]
            p = fit_power(a, t, fg)
            af = np.clip(a, 0, 1) ** p
            wall = float(np.median([s.wall for s in times[label]]))
            row = dict(scene=sc["name"], config=label, estimator=family, preset=preset,
                       params=json.loads(runs[label].to_json()), rmse=rmse(a, t, fg), mean=float(a[fg].mean()),
                       truth_mean=float(t[fg].mean()), p_fit=p, rmse_fit=rmse(af, t, fg),
                       wall_s=wall, cpu_s=float(np.median([s.cpu for s in times[label]])),
                       wall_ratio=wall / wall0, load1=loads[label])
            if flip:
                row["flip"] = common.flip_metrics(a, t, fg, prefix="rt")["rt_flip"]
                row["flip_fit"] = common.flip_metrics(af, t, fg, prefix="rt")["rt_flip"]
            rows.append(row)
            log(f"{sc['name']:>13} {label:>18}: RMSE {row['rmse']:.4f} (fit p={p:.2f}: {row['rmse_fit']:.4f})"
                + (f", FLIP {row['flip']:.4f} ({row['flip_fit']:.4f})" if flip else "")
                + f", {wall:.2f} s wall ({row['wall_ratio']:.2f}x)")
    return rows, notes


def summary(res) -> str:
    rows, flip, prov = res["rows"], res["settings"]["flip"], res["provenance"]
    lines = [f"Raw AO (no blur), float32, at the truths' radius, the scenes' normals, `sky_depth=None`; against the "
             f"ray-traced uniform AO over the foreground. Commit {str(prov['git']['commit'])[:10]}"
             f"{' (dirty)' if prov['git']['dirty'] else ''}, {prov['machine']['cpu']} "
             f"({prov['machine']['affinity']} cores), load {prov['loadavg_start'][0]}; "
             f"{res['settings']['repeats']} round-robin repeats, "
             f"time = median wall seconds of `hbao()` and its ratio to the seed's 6x6 in the same rounds.", ""]
    head = "| scene | configuration | estimator | RMSE | fitted p | RMSE at p |"
    sep = "|---|---|---|---|---|---|"
    if flip:
        head += " FLIP | FLIP at p |"
        sep += "---|---|"
    head += " wall s | x seed |"
    sep += "---|---|"
    lines += [head, sep]
    for r in rows:
        s = (f"| {r['scene']} | {r['config']} | {r['estimator']} | {r['rmse']:.4f} | {r['p_fit']:.2f} | "
             f"{r['rmse_fit']:.4f} |")
        if flip:
            s += f" {r['flip']:.4f} | {r['flip_fit']:.4f} |"
        s += f" {r['wall_s']:.2f} | {r['wall_ratio']:.2f} |"
        lines.append(s)
    for n in res.get("notes", []):
        lines.append("")
        lines.append(f"*{n}*")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(hbao_ref.scenes.SEED_SCALE_SCENES))
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (median; default 3)")
    ap.add_argument("--quick", action="store_true", help="a 400x300 centre crop, 1 repeat, no FLIP")
    ap.add_argument("--no-flip", action="store_true")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--update-docs", action="store_true")
    a = ap.parse_args(argv)
    if a.quick and a.update_docs:
        ap.error("--update-docs takes the full run, not --quick")
    repeats = 1 if a.quick else a.repeats
    flip = not (a.quick or a.no_flip)
    out = a.out or RESULTS / ("estimators_quick" if a.quick else "estimators")
    scenes = [load_scene(n, a.quick) for n in a.scenes]
    rows, notes = measure(scenes, repeats, flip, print)
    res = {"provenance": common.provenance(IMPORTED_SOURCE),
           "settings": {"repeats": repeats, "flip": flip, "quick": a.quick, "dtype": "float32",
                        "p_range": P_RANGE, "scenes": a.scenes},
           "rows": rows, "notes": notes}
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    md = summary(res)
    (out / "summary.md").write_text(md + "\n", encoding="utf-8")
    print(md)
    if a.update_docs:
        common.replace_generated(DOC, BEGIN, END, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
