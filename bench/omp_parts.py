#!/usr/bin/env python
"""The OpenMP comparison part by part: downsampling, AO and blur of hbao_ref against the C loop's.

    python bench/omp_parts.py [--rounds 5] [--update-docs] [--out bench/results/omp_parts.json]

The four cases of bench/perf.py's OpenMP comparison (1600x1200 float32 sphere scene, 6x6, the
seed's 15x15 blur; the seed's and the default formulation, full and half resolution). The C loop
(bench/c_baseline/hbao_c32.c built with -fopenmp, every core) runs its parts one by one
(``c32_pipeline``'s ``run.parts``), each timed; then ``hbao_ref.render`` runs with its defaults, its
parts timed where the pipeline calls them (``hbao_unchecked``, ``downsample_depth_unchecked``,
``cross_bilateral_blur``, ``bilateral_upsample_blur``); the rest of ``render`` (its entry checks)
is reported as "the rest". Alternately, ``--rounds`` pairs after a warm-up pair. Wall seconds and
CPU seconds (the process's threads and its children, i.e. hbao_ref's worker processes), medians;
the ratio per part is the median over the pairs. ``--update-docs`` rewrites the table of
docs/performance.md between its generated markers. About 1 minute.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import c_baseline as cb  # noqa: E402
from common import RADIUS, cpu_seconds, machine, write_results  # noqa: E402

BEGIN = "<!-- generated: python bench/omp_parts.py --update-docs -->"
END = "<!-- /generated -->"
CASES = (("seed", "full"), ("seed", "half"), ("default", "full"), ("default", "half"))
#: hbao_ref.pipeline's callees timed as parts, by the C loop's name of the part.
HBAO_PARTS = {"hbao_unchecked": "AO", "downsample_depth_unchecked": "downsampling", "cross_bilateral_blur": "blur",
              "bilateral_upsample_blur": "blur"}


def timed(f, *args, **kw):
    """``(result, wall, cpu)`` of one call (CPU with the worker processes': common.cpu_seconds)."""
    t0, c0 = time.perf_counter(), cpu_seconds()
    out = f(*args, **kw)
    return out, time.perf_counter() - t0, cpu_seconds() - c0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "omp_parts.json"))
    args = ap.parse_args(argv)

    import hbao_ref.pipeline as pl
    from hbao_ref import BlurParams, HBAOParams, render
    from hbao_ref.synthetic import sphere_scene

    record: dict = {}
    for name, part in HBAO_PARTS.items():
        def wrap(fn, part=part):
            def f(*a, **k):
                out, wall, cpu = timed(fn, *a, **k)
                record.setdefault(part, [0.0, 0.0])
                record[part][0] += wall
                record[part][1] += cpu
                return out
            return f
        setattr(pl, name, wrap(getattr(pl, name)))

    d, cam, n = sphere_scene(1600, 1200)
    blur = BlurParams(radius_px=7)
    res = {"machine": machine(), "rounds": args.rounds, "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        lib, command, compiler = cb.build32(Path(tmp), openmp=True)
        res["c"] = {"command": command, "compiler": compiler}
        for form, reso in CASES:
            q = HBAOParams(radius=RADIUS).replace(**cb.FORMULATIONS[form][0])
            run, _, _ = cb.c32_pipeline(lib, d, cam, n, q, blur, form, reso)
            pairs = []
            for i in range(args.rounds + 1):
                c = {name: timed(f)[1:] for name, f in run.parts}
                record.clear()
                _, wall, cpu = timed(render, d, cam, q, normals=n, blur=blur, resolution=reso, dtype=np.float32)
                h = {k: tuple(v) for k, v in record.items()}
                h["the rest"] = (wall - sum(v[0] for v in record.values()), cpu - sum(v[1] for v in record.values()))
                if i:  # the first pair warms up
                    pairs.append((c, h))
            case = {}
            for part in [name for name, _ in run.parts] + ["the rest"]:
                cw = [p[0][part][0] if part in p[0] else 0.0 for p in pairs]
                cc = [p[0][part][1] if part in p[0] else 0.0 for p in pairs]
                hw = [p[1][part][0] for p in pairs]
                hc = [p[1][part][1] for p in pairs]
                ratio = statistics.median([a / b for a, b in zip(hw, cw)]) if all(cw) else None
                case[part] = {"c_wall": statistics.median(cw), "c_cpu": statistics.median(cc),
                              "hbao_wall": statistics.median(hw), "hbao_cpu": statistics.median(hc), "ratio": ratio}
            res["cases"][f"{form} {reso}"] = case
            print(form, reso, {k: round(v["hbao_wall"], 3) for k, v in case.items()}, flush=True)
    write_results(res, args.out, table(res), BEGIN, END, update_docs=args.update_docs)


def table(res) -> str:
    m = res["machine"]
    lines = [f"Commit {m['commit'][:12]}, {m['date']}; {m['cpu']}, {m['cores']} cores; 1600x1200 float32, 6x6, the "
             f"seed's 15x15 blur; hbao_ref with its defaults, the C loop on every core (`{res['c']['command']}`); "
             f"{res['rounds']} alternated pairs after a warm-up pair, medians. Cores busy: CPU / wall.", "",
             "| case | part | C wall (s) | hbao_ref wall (s) | hbao_ref / C, wall | C cores busy | "
             "hbao_ref cores busy |", "|---|---|---|---|---|---|---|"]
    for key, case in res["cases"].items():
        for part, v in case.items():
            ratio = "" if v["ratio"] is None else f"**{v['ratio']:.2f}**"
            cb_ = f"{v['c_cpu'] / v['c_wall']:.2f}" if v["c_wall"] > 0.005 else ""
            hb = f"{v['hbao_cpu'] / v['hbao_wall']:.2f}" if v["hbao_wall"] > 0.005 else ""
            cw = f"{v['c_wall']:.3f}" if part != "the rest" else ""
            lines.append(f"| {key} | {part} | {cw} | {v['hbao_wall']:.3f} | {ratio} | {cb_} | {hb} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
