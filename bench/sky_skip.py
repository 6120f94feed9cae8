"""Skipping the sky in the blur: a frame that is 70 % sky against a full frame, paired.

The pipeline is ``hbao_ref.render`` at 1600x1200, float32, 6x6 (``HBAOParams(radius=0.5)``,
bench/perf.py's settings) with the seed's 15x15 blur (``BlurParams(radius_px=7)``), on
``hbao_ref.synthetic.sphere_scene``: ``sky_fraction=0.7`` (the camera pitched up, 75 % of the
pixels background) against ``sky_fraction=0`` (no sky). Every ratio is the median over rounds of
two calls timed back to back, their order alternating from round to round so that drift cancels:

* ``pipeline sky / full``: the sky frame against the full frame (the target: <= 0.4);
* ``blur sky / full``: ``cross_bilateral_blur`` alone on the two frames' AO;
* ``blur skip / plain`` and ``pipeline skip / plain``: the sky frame with the background skipped
  against the plain computation over every pixel (``hbao_ref._blur_kernel.SKIP_BACKGROUND``
  off), whose output is checked to be the same bits;
* with ``--half``: the same at half resolution (``render(..., resolution="half")``, the joint
  bilateral upsampling).

Run from the repository root::

    python bench/sky_skip.py                  # 7 rounds: about 2 minutes on an idle 2-core machine
    python bench/sky_skip.py --update-docs    # also rewrites the table in docs/blur.md

The results (with commit, machine, versions, load) go to ``bench/results/sky_skip.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import common  # noqa: E402

from hbao_ref import BlurParams, HBAOParams, cross_bilateral_blur, hbao, render  # noqa: E402
from hbao_ref import _blur_kernel  # noqa: E402
from hbao_ref.synthetic import sphere_scene  # noqa: E402

BEGIN = "<!-- sky_skip.py begin -->"
END = "<!-- sky_skip.py end -->"


def plain(fn):
    """``fn`` run with the background skip off (the plain computation over every pixel)."""

    def run():
        _blur_kernel.SKIP_BACKGROUND = False
        try:
            return fn()
        finally:
            _blur_kernel.SKIP_BACKGROUND = True

    return run


def paired(name, rounds, num, den):
    """Median over ``rounds`` of ``t(num) / t(den)``, the two called back to back in alternating order."""
    num(), den()  # warm-up
    r, tn, td = [], [], []
    for i in range(rounds):
        t = {}
        for f in ((num, den) if i % 2 == 0 else (den, num)):
            t0 = time.perf_counter()
            f()
            t[f] = time.perf_counter() - t0
        r.append(t[num] / t[den])
        tn.append(t[num])
        td.append(t[den])
    out = {"name": name, "ratios": r, "median": float(np.median(r)), "num_s": tn, "den_s": td,
           "num_median_s": float(np.median(tn)), "den_median_s": float(np.median(td))}
    print(f"{name:<44s} {out['median']:.3f} ({min(r):.3f}-{max(r):.3f})   "
          f"{out['num_median_s']:.3f} s / {out['den_median_s']:.3f} s", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7, help="pairs per ratio (default 7)")
    ap.add_argument("--size", type=int, nargs=2, default=(1600, 1200), metavar=("W", "H"))
    ap.add_argument("--half", action="store_true", help="also the half-resolution pipeline")
    ap.add_argument("--update-docs", action="store_true", help="rewrite the table in docs/blur.md")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "sky_skip.json")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    W, H = args.size
    p = HBAOParams(radius=0.5)
    blur = BlurParams(radius_px=7)
    d, cam, n = sphere_scene(W, H)
    ds, cams, ns = sphere_scene(W, H, sky_fraction=0.7)
    sky = float(np.mean(~np.isfinite(ds)))
    prov = common.provenance()
    print(f"{W}x{H}, {p.directions}x{p.steps}, blur r={blur.radius_px}, float32; sky frame: {sky:.1%} background, "
          f"{np.mean(~np.isfinite(ds).any(axis=1)):.1%} of its rows all sky; load {os.getloadavg()}", flush=True)

    def pipe(depth, camera, normals, res="full"):
        return lambda: render(depth, camera, p, normals=normals, blur=blur, dtype=np.float32, resolution=res)

    ao_full = hbao(d, cam, p, normals=n, dtype=np.float32)
    ao_sky = hbao(ds, cams, p, normals=ns, dtype=np.float32)
    # the skip changes no bit: checked on the frames timed here
    for res in (("full", "half") if args.half else ("full",)):
        a, b = pipe(ds, cams, ns, res)(), plain(pipe(ds, cams, ns, res))()
        if a.tobytes() != b.tobytes():
            raise SystemExit(f"the {res}-resolution pipeline with the skip differs from the plain computation")
    rows = [
        paired("pipeline sky / full", args.rounds, pipe(ds, cams, ns), pipe(d, cam, n)),
        paired("blur sky / full", args.rounds, lambda: cross_bilateral_blur(ao_sky, ds, blur),
               lambda: cross_bilateral_blur(ao_full, d, blur)),
        paired("blur skip / plain (sky frame)", args.rounds, lambda: cross_bilateral_blur(ao_sky, ds, blur),
               plain(lambda: cross_bilateral_blur(ao_sky, ds, blur))),
        paired("pipeline skip / plain (sky frame)", args.rounds, pipe(ds, cams, ns), plain(pipe(ds, cams, ns))),
    ]
    if args.half:
        rows += [paired("half pipeline sky / full", args.rounds, pipe(ds, cams, ns, "half"), pipe(d, cam, n, "half")),
                 paired("half pipeline skip / plain (sky frame)", args.rounds, pipe(ds, cams, ns, "half"),
                        plain(pipe(ds, cams, ns, "half")))]
    took = time.perf_counter() - t_start
    prov["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res = {"provenance": prov, "size": [W, H], "directions": p.directions, "steps": p.steps,
           "blur_radius_px": blur.radius_px, "dtype": "float32", "sky_fraction_pixels": sky, "rounds": args.rounds,
           "seconds": took, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"{took:.0f} s; wrote {args.out}", flush=True)
    if args.update_docs:
        m = prov["machine"]
        md = [f"Measured by `python bench/sky_skip.py{' --half' if args.half else ''}` at "
              f"{(prov['git']['commit'] or '?')[:7]}{' (dirty)' if prov['git']['dirty'] else ''}, {prov['date_utc']} UTC; "
              f"{m['cpu']}, {m['affinity']} cores, Python {prov['versions']['python']}, NumPy "
              f"{prov['versions']['numpy']}; load {prov['loadavg_start'][0]:.2f} before, "
              f"{prov['loadavg_end'][0]:.2f} after. {W}x{H}, float32, {p.directions}x{p.steps}, 15x15 blur; "
              f"the sky frame is {sky:.0%} background. Median (range) of {args.rounds} alternating pairs:",
              "", "| ratio | median | range | seconds (num / den, medians) |", "|---|---|---|---|"]
        for r in rows:
            md.append(f"| {r['name']} | **{r['median']:.3f}** | {min(r['ratios']):.3f}-{max(r['ratios']):.3f} | "
                      f"{r['num_median_s']:.3f} / {r['den_median_s']:.3f} |")
        common.replace_generated(ROOT / "docs" / "blur.md", BEGIN, END, "\n".join(md))
        print("updated docs/blur.md")
    return res


if __name__ == "__main__":
    main()
