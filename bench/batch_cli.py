#!/usr/bin/env python
"""Frames per second of ``hbao-ref batch`` (1 and 2 workers) against a loop of ``hbao-ref ao``, paired.

    python bench/batch_cli.py [--repeats 3] [--update-docs] [--out bench/results/batch_cli.json]

The sequence ``data/blender_seq/`` (8 frames, 320x240 Blender multilayer EXRs with their cameras),
the defaults of the command line and ``--radius 0.5`` (as docs/batch.md). Each repeat runs, in a
rotating order, three commands as a user types them, each a fresh process writing into a fresh
directory (so no frame is skipped):

* the yardstick: ``hbao-ref ao`` once per frame, one after another (8 processes);
* ``hbao-ref batch --workers 1`` and ``hbao-ref batch --workers 2`` (a local Dask cluster).

frames/s = 8 / wall time of the whole command (process start, imports and the cluster's start
included: what a user waits for). Each batch run's ratio to the loop of its own repeat is kept and
the medians reported; the outputs of every run are checked equal to the loop's, pixel for pixel.
``--update-docs`` rewrites the table of docs/performance.md between its generated markers.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "src"))

from common import machine, write_results  # noqa: E402

BEGIN = "<!-- generated: python bench/batch_cli.py --update-docs -->"
END = "<!-- /generated -->"
SEQ = ROOT / "data" / "blender_seq"
FRAMES = 8
RADIUS = "0.5"


def _cli():
    return [sys.executable, "-m", "hbao_ref"]


#: The children import this checkout's hbao_ref.
ENV = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))


def loop(out: Path) -> None:
    for i in range(1, FRAMES + 1):
        subprocess.run(_cli() + ["ao", "--depth", str(SEQ / f"render.{i:04d}.exr"), "--camera",
                                 str(SEQ / f"camera.{i:04d}.json"), "--radius", RADIUS, "-o",
                                 str(out / f"ao.{i:04d}.exr")], check=True, capture_output=True, env=ENV)


def batch(out: Path, workers: int) -> None:
    subprocess.run(_cli() + ["batch", "--depth", str(SEQ / "render.####.exr"), "--camera", str(SEQ / "camera.####.json"),
                             "--radius", RADIUS, "-o", str(out / "ao.####.exr"), "--workers", str(workers), "--quiet",
                             "--manifest", str(out / "manifest.jsonl")], check=True, capture_output=True, env=ENV)


def frames_equal(a: Path, b: Path) -> bool:
    from hbao_ref.io.exr import read_exr

    for i in range(1, FRAMES + 1):
        x, y = read_exr(a / f"ao.{i:04d}.exr"), read_exr(b / f"ao.{i:04d}.exr")
        if x.keys() != y.keys() or not all(np.array_equal(x[k], y[k]) for k in x):
            return False
    return True


def table(res) -> str:
    m = res["machine"]
    out = [f"Commit {m['commit'][:12]}, {m['date']}; {m['cpu']}, {m['cores']} cores; `data/blender_seq` (8 frames, "
           f"320x240), `--radius 0.5`, the command line's defaults; {res['repeats']} repeats, each command a fresh "
           "process; frames/s = 8 / the command's wall time (start-up included); ratio to the loop of the same "
           "repeat, median (range).", "",
           "| command | frames/s | ratio to the loop | wall, 8 frames (s) | output equals the loop's |",
           "|---|---|---|---|---|"]
    for name in res["commands"]:
        w = res["wall"][name]
        rs = [8 / x / (8 / y) for x, y in zip(w, res["wall"]["loop"])]
        out.append(f"| {res['commands'][name]} | {8 / np.median(w):.2f} | "
                   + ("1 (the yardstick)" if name == "loop" else f"**{np.median(rs):.2f}** ({min(rs):.2f}-{max(rs):.2f})")
                   + f" | {np.median(w):.1f} | {'yes' if res['equal'][name] else 'NO'} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "batch_cli.json"))
    ap.add_argument("--update-docs", action="store_true")
    args = ap.parse_args(argv)
    cmds = {"loop": "a loop of `hbao-ref ao` (one process per frame)", "batch1": "`hbao-ref batch --workers 1`",
            "batch2": "`hbao-ref batch --workers 2`"}
    runs = {"loop": loop, "batch1": lambda o: batch(o, 1), "batch2": lambda o: batch(o, 2)}
    wall = {k: [] for k in cmds}
    equal = {k: True for k in cmds}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        names = list(cmds)
        for r in range(args.repeats):
            order = names[r % 3:] + names[:r % 3]
            for name in order:
                out = tmp / f"{name}_{r}"
                out.mkdir()
                t0 = time.perf_counter()
                runs[name](out)
                wall[name].append(time.perf_counter() - t0)
                print(f"repeat {r}: {name} {wall[name][-1]:.2f} s ({8 / wall[name][-1]:.2f} frames/s)", flush=True)
            for name in names[1:]:
                equal[name] &= frames_equal(tmp / f"loop_{r}", tmp / f"{name}_{r}")
    res = {"machine": machine(), "repeats": args.repeats, "commands": cmds, "wall": wall, "equal": equal,
           "load_after": os.getloadavg()[0]}
    write_results(res, args.out, table(res), BEGIN, END, update_docs=args.update_docs)


if __name__ == "__main__":
    main()
