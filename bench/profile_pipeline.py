"""Where the pipeline's time goes: a sampling profile of ``render``, as shares per part.

    python bench/profile_pipeline.py [--renders 10] [--rate 200] [--update-docs]

For each of the four cases of bench/perf.py's OpenMP comparison (1600x1200 float32 sphere scene,
6x6, the seed's 15x15 blur; the seed's and the default formulation, full and half resolution),
``py-spy record --subprocesses`` samples a child process that renders ``--renders`` times with
hbao_ref's defaults (worker processes for the AO, threads for the blur). Every sample of every
process and thread inside ``render`` is put in the first part (from the innermost frame out) whose
function it is in:

* the sample update (``TileConstants.sample`` and what it calls), the per-tile set-up
  (``TileConstants.__init__``: positions, normals, view vectors, the seed's ``dPdu``, ``dPdv``), the
  per-direction tangent (``TileConstants.horizon``), the noise lookup (``tile_noise``), the rest of
  the tile loop (directions, offsets, step counts, compaction);
* the blur's passes (``accumulate``: threads) and its set-up (depth, AO, range terms: serial);
* the half-resolution downsampling, the entry checks and the preparation (``check_depth``,
  ``prepare_unchecked``), and the rest (process start, shared memory, the pool).

"CPU" is the share of all samples (all processes, threads that were running); "serial" is the share
of the main thread's own samples outside the worker processes and threads, i.e. the work no
other core helps with. Shares, not times: they hold on a shared machine too. ``--update-docs``
rewrites the table of docs/performance.md between its generated markers. Needs py-spy
(``pip install py-spy``; in the bench extra). About 1 minute.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from common import machine, write_results  # noqa: E402

BEGIN = "<!-- generated: python bench/profile_pipeline.py --update-docs -->"
END = "<!-- /generated -->"
CASES = (("seed", "full"), ("seed", "half"), ("default", "full"), ("default", "half"))

CHILD = r"""
import sys
sys.path.insert(0, sys.argv[1] + "/bench"); sys.path.insert(0, sys.argv[1] + "/src")
import numpy as np
from common import RADIUS
import c_baseline as cb
from hbao_ref import BlurParams, HBAOParams, render
from hbao_ref.synthetic import sphere_scene
d, cam, n = sphere_scene(1600, 1200)
q = HBAOParams(radius=RADIUS).replace(**cb.FORMULATIONS[sys.argv[2]][0])
for _ in range(int(sys.argv[4])):
    render(d, cam, q, normals=n, blur=BlurParams(radius_px=7), resolution=sys.argv[3], dtype=np.float32)
"""

#: (part, the function names that put a sample in it), searched from the innermost frame out.
PARTS = (
    ("sample update", ("TileConstants.sample", "TileConstants.terms", "TileConstants.rise")),
    ("per-tile set-up", ("TileConstants.__init__",)),
    ("per-direction tangent", ("TileConstants.horizon",)),
    ("noise lookup", ("tile_noise",)),
    ("tile loop (directions, offsets, counts, compaction)", ("_hbao_prepared.<locals>.tile",)),
    ("blur passes (threads)", ("accumulate", "_accumulate_geometry", "_blocks.<locals>.block")),
    ("blur set-up (depth, AO, range terms)", ("cross_bilateral_blur", "bilateral_upsample_blur", "Range.__init__")),
    ("downsampling", ("downsample_depth_unchecked",)),
    ("checks and preparation", ("check_depth", "prepare_unchecked", "check_normals")),
)
REST = "the rest (process start, shared memory, pool)"


def part_of(names) -> str:
    for name in reversed(names):
        for part, fns in PARTS:
            if name in fns:
                return part
    return REST


def profile(form, res, renders, rate, spy) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.txt"
        child = Path(tmp) / "child.py"  # a file, not -c: py-spy's frames name the command line, ';' and all
        child.write_text(CHILD)
        cmd = [spy, "record", "--subprocesses", "--threads", "-r", str(rate), "-f", "raw", "-o", str(raw), "--",
               sys.executable, str(child), str(ROOT), form, res, str(renders)]
        subprocess.run(cmd, check=True, capture_output=True)
        cpu, serial = collections.Counter(), collections.Counter()
        lines = raw.read_text().splitlines()
        root = lines[0].split(";", 1)[0] if lines else ""  # "process PID:..." of the child itself
        pid = root.split(":", 1)[0].split()[-1] if root else ""
        for line in lines:
            stack, count = line.rsplit(" ", 1)
            frames = stack.split(";")
            procs = [f for f in frames if f.startswith("process ")]
            thread = next((f for f in frames if f.startswith("thread (")), "")
            names = [f.split(" (")[0] for f in frames if not f.startswith(("process ", "thread ("))]
            in_child = len(procs) == 1 and procs[0] == root
            main_thread = in_child and thread.startswith(f"thread ({pid})")
            if "render" in names:
                part = part_of(names[names.index("render") + 1:])
            elif in_child and not main_thread:  # the blur's thread pools (their stacks start at the thread)
                part = part_of(names)
            else:
                continue
            cpu[part] += int(count)
            if main_thread and not any(n in ("run_processes", "run_parallel") for n in names):
                serial[part] += int(count)
    total = sum(cpu.values()) or 1
    return {"cpu": {k: v / total for k, v in cpu.items()}, "serial": {k: v / total for k, v in serial.items()},
            "samples": total}


def table(res) -> str:
    info = res["machine"]
    head = (f"Commit {info.get('commit', '?')[:12]}, {info.get('date', '')}; {info.get('cpu', '')}, "
            f"{info.get('cores', '')} cores; {res['renders']} renders per case at {res['rate']} Hz; "
            "shares of the samples inside `render` (CPU: every process and thread; serial: the main "
            "thread's own work, which no other core shares).")
    cols = [f"{f} {r}" for f, r in CASES]
    lines = [head, "", "| part | " + " | ".join(f"{c}: CPU / serial" for c in cols) + " |",
             "|---|" + "---|" * len(cols)]
    for part in [p for p, _ in PARTS] + [REST]:
        cells = []
        for c in cols:
            r = res["cases"][c]
            cells.append(f"{100 * r['cpu'].get(part, 0):.0f} % / {100 * r['serial'].get(part, 0):.0f} %")
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--renders", type=int, default=10)
    ap.add_argument("--rate", type=int, default=200)
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "profile_pipeline.json"))
    args = ap.parse_args(argv)
    spy = shutil.which("py-spy") or str(Path(sys.executable).parent / "py-spy")
    if not os.path.exists(spy):
        raise SystemExit("py-spy not found: pip install py-spy")
    res = {"machine": machine(), "renders": args.renders, "rate": args.rate, "cases": {}}
    for form, r in CASES:
        res["cases"][f"{form} {r}"] = profile(form, r, args.renders, args.rate, spy)
        print(form, r, res["cases"][f"{form} {r}"]["samples"], "samples", flush=True)
    write_results(res, args.out, table(res), BEGIN, END, update_docs=args.update_docs)


if __name__ == "__main__":
    main()
