"""The set-up's fast paths against their twins, and the AO against an earlier commit: paired timings.

    python bench/setup_parts.py [--rounds 7] [--old 45b9115] [--update-docs]

On bench/perf.py's scene (``hbao_ref.synthetic.sphere_scene`` at 1600x1200, its normals, float32,
the seed's formulation where a part has one), each fast path and its twin are called one after
the other, the order alternating from round to round; the ratio is the median over the rounds of
twin / fast (range in brackets), and the two results are checked to be equal:

* the 2x2 nearest-depth downsampling with normals (``resolution.downsample_depth_unchecked``
  against ``resolution.downsample_blocks``);
* the seed's ``dPdu``, ``dPdv`` of a tile of 65536 pixels (``pixels.FAST_TANGENTS`` on and off);
* the noise lookup of that tile (``noise.tile_noise`` against the texel read by a row and a
  column array, the definition);
* the blur's relative range coefficients (``_blur_kernel.Range``, in bands of rows in threads,
  against the one-expression formula);
* ``hbao`` with one worker (CPU seconds), this checkout against ``--old`` (exported with
  ``git archive``), each call in a fresh process, for both formulations at full and half resolution.

``--update-docs`` rewrites the table of docs/performance.md between its generated markers. About
2 minutes on an idle 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from common import RADIUS, machine, write_results  # noqa: E402

BEGIN = "<!-- generated: python bench/setup_parts.py --update-docs -->"
END = "<!-- /generated -->"

AO_CHILD = r"""
import sys, time, json
sys.path.insert(0, sys.argv[1])
import numpy as np
import hbao_ref
assert hbao_ref.__file__.startswith(sys.argv[1]), hbao_ref.__file__
from hbao_ref import HBAOParams, hbao, downsample_depth, half_camera
from hbao_ref.synthetic import sphere_scene
d, cam, n = sphere_scene(1600, 1200)
kw = json.loads(sys.argv[2])
if sys.argv[3] == "half":
    d, n = downsample_depth(d, normals=n); cam = half_camera(cam)
p = HBAOParams(radius=float(sys.argv[4]), **kw)
hbao(d, cam, p, normals=n, dtype=np.float32, workers=1)
cpu = []
for _ in range(3):
    t = time.process_time(); a = hbao(d, cam, p, normals=n, dtype=np.float32, workers=1); cpu.append(time.process_time() - t)
np.save(sys.argv[5], a)
print(json.dumps(min(cpu)))
"""


def paired(fast, slow, rounds):
    """Median and range of slow/fast over ``rounds`` alternating pairs (after one warm-up each)."""
    fast(), slow()
    ratios, tf, ts = [], [], []
    for i in range(rounds):
        for fn, acc in ((fast, tf), (slow, ts)) if i % 2 == 0 else ((slow, ts), (fast, tf)):
            t = time.perf_counter()
            fn()
            acc.append(time.perf_counter() - t)
        ratios.append(ts[-1] / tf[-1])
    return {"ratio": float(np.median(ratios)), "lo": float(min(ratios)), "hi": float(max(ratios)),
            "fast_ms": 1e3 * float(np.median(tf)), "twin_ms": 1e3 * float(np.median(ts))}


def micro(rounds):
    import c_baseline as cb
    from hbao_ref import HBAOParams, pixels
    from hbao_ref import _blur_kernel as bk
    from hbao_ref._blur_inputs import depth_image
    from hbao_ref.noise import noise_texture, tile_noise
    from hbao_ref.prepare import prepare_params
    from hbao_ref.resolution import downsample_blocks, downsample_depth_unchecked
    from hbao_ref.synthetic import sphere_scene

    d, cam, n = sphere_scene(1600, 1200)
    d = np.ascontiguousarray(d, dtype=np.float64)
    rows = []

    a = downsample_depth_unchecked(d, normals=n, background_depth=math.inf)
    b = downsample_blocks(d, normals=n, background_depth=math.inf)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    rows.append(("2x2 nearest-depth downsampling with normals, 1600x1200",
                 paired(lambda: downsample_depth_unchecked(d, normals=n, background_depth=math.inf),
                        lambda: downsample_blocks(d, normals=n, background_depth=math.inf), rounds)))

    q = HBAOParams(radius=RADIUS).replace(**cb.FORMULATIONS["seed"][0])
    prep = prepare_params(d, cam, q, n, np.float32)
    idx = np.arange(600 * 1600, 600 * 1600 + 65536)
    P, _, nrm = prep.geometry_at(idx)

    def tangents(flag):
        def run():
            old = pixels.FAST_TANGENTS
            pixels.FAST_TANGENTS = flag
            try:
                return prep.tangents_at(idx, nrm, P)
            finally:
                pixels.FAST_TANGENTS = old
        return run

    assert all(np.array_equal(x, y) for u, v in zip(tangents(True)(), tangents(False)()) for x, y in zip(u, v))
    rows.append(("seed's dPdu, dPdv of a tile of 65536 pixels (given normals)",
                 paired(tangents(True), tangents(False), rounds)))

    tex = noise_texture(4, 0)
    r, c = idx // 1600, idx % 1600
    th, tw = tex.shape[:2]
    assert np.array_equal(tile_noise(tex, r, c)[1], tex[r % th, c % tw][..., 1])
    rows.append(("noise lookup of that tile (4x4 texture)",
                 paired(lambda: tile_noise(tex, r, c), lambda: tex[r % th, c % tw], rounds)))

    z, v = depth_image("depth", d, np.dtype(np.float32), math.inf)
    fi = np.finfo(np.float32)
    lo, hi = float(fi.tiny), float(fi.max) / 1e3

    def formula():
        return np.where(v, 1.0 / (math.sqrt(2.0) * np.clip(z.astype(np.float64) * 0.02, lo, hi)), 0.0).astype(np.float32)

    def banded():
        return bk.Range(z, v, 0.02, "relative", np.dtype(np.float32), float(z.max())).k

    assert np.array_equal(banded(), formula())
    rows.append(("blur's relative range coefficients, 1600x1200 float32", paired(banded, formula, rounds)))
    return rows


def ao_against(old: str, rounds: int):
    import c_baseline as cb

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        arch = subprocess.run(["git", "archive", old, "src"], cwd=ROOT, capture_output=True, check=True).stdout
        (tmp / "old").mkdir()
        subprocess.run(["tar", "-x", "-C", str(tmp / "old")], input=arch, check=True)
        trees = {"old": str(tmp / "old" / "src"), "new": str(ROOT / "src")}
        for form in ("seed", "default"):
            kw = json.dumps(cb.FORMULATIONS[form][0])
            for res in ("full", "half"):
                cpu = {"old": [], "new": []}
                for i in range(rounds):
                    for tag in ("old", "new") if i % 2 == 0 else ("new", "old"):
                        p = subprocess.run([sys.executable, "-c", AO_CHILD, trees[tag], kw, res, str(RADIUS),
                                            str(tmp / f"{tag}.npy")], capture_output=True, text=True, check=True)
                        cpu[tag].append(json.loads(p.stdout.strip().splitlines()[-1]))
                same = bool(np.array_equal(np.load(tmp / "old.npy"), np.load(tmp / "new.npy")))
                ratios = [o / n for o, n in zip(cpu["old"], cpu["new"])]
                out.append({"formulation": form, "resolution": res, "old_cpu": float(np.median(cpu["old"])),
                            "new_cpu": float(np.median(cpu["new"])), "ratio": float(np.median(ratios)),
                            "lo": float(min(ratios)), "hi": float(max(ratios)), "identical": same})
                print(json.dumps(out[-1]), flush=True)
    return out


def table(res) -> str:
    m = res["machine"]
    out = [f"Commit {m['commit'][:12]}, {m['date']}; {m['cpu']}, {m['cores']} cores; load {res['load']:.2f}. "
           f"Each ratio: twin (or earlier) / fast, median (range) over {res['rounds']} alternating pairs.", "",
           "| part | fast (ms) | twin (ms) | twin / fast |", "|---|---|---|---|"]
    for name, r in res["micro"]:
        out.append(f"| {name} | {r['fast_ms']:.1f} | {r['twin_ms']:.1f} | **{r['ratio']:.1f}x** "
                   f"({r['lo']:.1f}-{r['hi']:.1f}) |")
    out += ["", f"`hbao`, one worker, CPU seconds, this commit against {res['old']} (each call a fresh process; "
            f"{res['ao_rounds']} alternating pairs):", "",
            "| formulation | resolution | earlier (s) | now (s) | earlier / now | same result |", "|---|---|---|---|---|---|"]
    for r in res["ao"]:
        out.append(f"| {r['formulation']} | {r['resolution']} | {r['old_cpu']:.3f} | {r['new_cpu']:.3f} | "
                   f"**{r['ratio']:.2f}** ({r['lo']:.2f}-{r['hi']:.2f}) | {'bit for bit' if r['identical'] else 'no'} |")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--ao-rounds", type=int, default=3)
    ap.add_argument("--old", default="45b9115", help="the earlier commit of the AO comparison")
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "setup_parts.json"))
    args = ap.parse_args(argv)
    res = {"machine": machine(), "rounds": args.rounds, "ao_rounds": args.ao_rounds, "old": args.old}
    res["micro"] = micro(args.rounds)
    for name, r in res["micro"]:
        print(name, json.dumps(r), flush=True)
    res["ao"] = ao_against(args.old, args.ao_rounds)
    res["load"] = os.getloadavg()[0]
    write_results(res, args.out, table(res), BEGIN, END, update_docs=args.update_docs)


if __name__ == "__main__":
    main()
