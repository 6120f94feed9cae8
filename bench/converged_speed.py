#!/usr/bin/env python
"""converged_hbao against the code of an earlier commit (default 22ac552): time and agreement, paired.

    python bench/converged_speed.py [--rounds 3] [--frame] [--update-docs] [--out bench/results/converged_speed.json]

Scene ``data/bunny_1600`` (1600x1200, its normals), 64 directions, R, bias, falloff and off-screen
rule as in its ``converged_b30.json``. The earlier commit's ``src/`` is exported with ``git archive``
into a temporary directory; each call runs in a fresh subprocess (the earlier code, then this
checkout's, alternately; both with their defaults: all cores), which writes its result for the
comparison and reports its wall and CPU seconds (its own and its worker processes'). Cases:

* ``bands``: three bands of 40 full rows (rows 300, 580 and 900 onward; what
  ``hbao_ref.batch.converged_bands`` computes), each its own ``pixels=`` call, ``--rounds`` rounds;
* ``--frame``: also the whole frame, once (the earlier code takes about 10 min on 2 cores).

Per case: the median ratio of the earlier code's time to this checkout's, and the largest absolute
difference of the results (float64) and whether they are identical bit for bit.
``--update-docs`` rewrites the table of docs/performance.md between its generated markers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from common import machine, write_results  # noqa: E402

BEGIN = "<!-- generated: python bench/converged_speed.py --update-docs -->"
END = "<!-- /generated -->"
BANDS = (300, 580, 900)
BAND_ROWS = 40

CHILD = r"""
import json, os, sys, time
import numpy as np
from hbao_ref import HBAOParams, converged_hbao
from hbao_ref.scenes import load_scene
meta = json.load(open(sys.argv[1]))
d, cam, nrm = load_scene("bunny_1600")
p = HBAOParams(radius=meta["radius"], angle_bias_deg=meta["angle_bias_deg"], falloff=meta["falloff"],
               offscreen=meta["offscreen"])
r0 = int(sys.argv[3])
H, W = cam.shape
pix = None if r0 < 0 else np.stack(np.mgrid[r0:r0 + int(sys.argv[4]), 0:W], -1).reshape(-1, 2)
t0, c0 = time.perf_counter(), os.times()
a = converged_hbao(d, cam, p, directions=64, normals=nrm, pixels=pix)
t1, c1 = time.perf_counter(), os.times()
np.save(sys.argv[2], a)
cpu = (c1.user + c1.system + c1.children_user + c1.children_system) - (c0.user + c0.system + c0.children_user
                                                                        + c0.children_system)
print(json.dumps({"wall": t1 - t0, "cpu": cpu}))
"""


def run_child(src: Path, out: Path, r0: int, rows: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), HBAO_REF_DATA=str(ROOT / "data"))
    cmd = [sys.executable, "-c", CHILD, str(ROOT / "data" / "bunny_1600" / "converged_b30.json"), str(out), str(r0),
           str(rows)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def table(res) -> str:
    m = res["machine"]
    out = [f"Commit {m['commit'][:12]} against {res['old_commit']}, {m['date']}; {m['cpu']}, {m['cores']} cores; "
           f"`data/bunny_1600`, 64 directions, R {res['params']['radius']}, bias {res['params']['angle_bias_deg']} deg; "
           "both with their defaults (all cores), each call a fresh process, alternately. Ratios: the earlier "
           "code's time over this one's, median (range) over the rounds.", "",
           "| case | pixels | earlier / now, wall | earlier / now, CPU | now, wall (s) | max abs difference | "
           "bit-identical |", "|---|---|---|---|---|---|---|"]
    for c in res["cases"]:
        rw = [o / n for o, n in zip(c["old_wall"], c["new_wall"])]
        rc = [o / n for o, n in zip(c["old_cpu"], c["new_cpu"])]
        out.append(f"| {c['name']} | {c['pixels']} | **{np.median(rw):.1f}x** ({min(rw):.1f}-{max(rw):.1f}) | "
                   f"{np.median(rc):.1f}x | {np.median(c['new_wall']):.1f} | {c['max_abs_diff']:.2g} | "
                   f"{'yes' if c['identical'] else 'no'} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", default="22ac552", help="the earlier commit (default 22ac552)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frame", action="store_true", help="also the whole frame, once (long)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "converged_speed.json"))
    ap.add_argument("--bands", default=",".join(map(str, BANDS)), help="first rows of the bands")
    ap.add_argument("--band-rows", type=int, default=BAND_ROWS, help="rows per band (a smoke test: fewer)")
    ap.add_argument("--update-docs", action="store_true")
    args = ap.parse_args(argv)
    meta = json.loads((ROOT / "data" / "bunny_1600" / "converged_b30.json").read_text())
    rows = args.band_rows
    cases = [(f"band of {rows} rows from row {r0}", r0) for r0 in (int(v) for v in args.bands.split(","))]
    if args.frame:
        cases.append(("whole frame", -1))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "old"
        old.mkdir()
        arch = subprocess.run(["git", "archive", args.old, "src"], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=arch, check=True)
        old_src, new_src = old / "src", ROOT / "src"
        for name, r0 in cases:
            rec = {"name": name, "row0": r0, "old_wall": [], "old_cpu": [], "new_wall": [], "new_cpu": []}
            for i in range(1 if r0 < 0 else args.rounds):
                order = (("old", old_src), ("new", new_src)) if i % 2 == 0 else (("new", new_src), ("old", old_src))
                for tag, src in order:
                    t = run_child(src, tmp / f"{tag}.npy", r0, rows)
                    rec[f"{tag}_wall"].append(t["wall"])
                    rec[f"{tag}_cpu"].append(t["cpu"])
                    print(f"{name}: {tag} {t['wall']:.2f} s wall, {t['cpu']:.2f} s CPU", flush=True)
            a, b = np.load(tmp / "old.npy"), np.load(tmp / "new.npy")
            rec.update(pixels=int(a.size), max_abs_diff=float(np.max(np.abs(a - b))), identical=bool(np.array_equal(a, b)))
            print(f"{name}: max |difference| {rec['max_abs_diff']:.3g}, identical {rec['identical']}", flush=True)
            results.append(rec)
    res = {"machine": machine(), "old_commit": args.old, "params": meta | {"directions": 64}, "cases": results,
           "load_after": os.getloadavg()[0]}
    write_results(res, args.out, table(res), BEGIN, END, update_docs=args.update_docs)


if __name__ == "__main__":
    main()
