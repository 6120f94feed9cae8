"""Performance benchmark of the estimator and the pipeline (results in docs/performance.md).

Run:  python bench/perf.py [--quick] [--out bench/results/perf.json]

Scene: hbao_ref.synthetic.sphere_scene (floor, wall, spheres, boxes: geometry
over the whole frame), perspective, 6 directions x 6 steps, the seed-default
15x15 cross bilateral blur. Every timing is the median of 5 runs after a
warm-up (3 with --quick), wall clock and process CPU time; the machine, the
versions, the commit and the load average are recorded with the numbers.
Peak memory is measured in a fresh subprocess (ru_maxrss).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))

import hbao_ref  # noqa: E402
from common import RADIUS, cpu_seconds, machine  # noqa: E402,F401  (bench/common.py)
from hbao_ref import BlurParams, HBAOParams, render  # noqa: E402
from hbao_ref.estimator import prepare  # noqa: E402
from hbao_ref.synthetic import sphere_scene  # noqa: E402

# RADIUS and machine() live in bench/common.py (c_baseline imports them too: no c_baseline <-> perf circle).


def timed(fn, runs):
    fn()  # warm-up
    wall, cpu = [], []
    load0 = os.getloadavg()[0]
    for _ in range(runs):
        t, c = time.perf_counter(), cpu_seconds()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(cpu_seconds() - c)
    return {"wall_s": float(np.median(wall)), "cpu_s": float(np.median(cpu)), "wall_all": wall,
            "load_before": load0, "load_after": os.getloadavg()[0]}


def scaling_sweep(sizes, rounds, p, blur, target_px=4e6):
    """Per-pixel time of the float32 pipeline over image sizes, interleaved and paired.

    On a shared machine the speed drifts by tens of per cent over minutes, more than the effect
    measured here. So every round times every size (each as the mean of enough calls to cover
    ``target_px`` pixels), the order alternating between rounds, and each size's time per pixel
    is divided by that of the smallest size of its aspect ratio *in the same round*: drifts slower
    than a round cancel. Reported: the median over rounds (after a warm-up round) of the times and
    of these ratios, with their range.
    """
    scenes = {s: sphere_scene(*s) for s in sizes}
    fams = {}
    for s in sizes:
        fams.setdefault(round(s[0] / s[1], 3), []).append(s)
    reps = {s: max(1, round(target_px / (s[0] * s[1]))) for s in sizes}

    def run(s):
        d, c, n = scenes[s]
        return render(d, c, p, normals=n, blur=blur, dtype=np.float32)

    wall = {s: [] for s in sizes}
    cpu = {s: [] for s in sizes}
    for r in range(rounds + 1):
        for s in (sizes if r % 2 == 0 else sizes[::-1]):
            t, c = time.perf_counter(), cpu_seconds()
            for _ in range(reps[s]):
                run(s)
            if r:  # round 0 is the warm-up
                wall[s].append((time.perf_counter() - t) / reps[s])
                cpu[s].append((cpu_seconds() - c) / reps[s])
    out = []
    for s in sizes:
        d, c, _ = scenes[s]
        rpx = prepare(d, c, radius=p.radius).radius_px
        steps = np.minimum(p.steps, np.floor(rpx))
        base = next(f for f in fams.values() if s in f)[0]
        px, bpx = s[0] * s[1], base[0] * base[1]
        ratio = [(w / px) / (b / bpx) for w, b in zip(wall[s], wall[base])]
        cratio = [(w / px) / (b / bpx) for w, b in zip(cpu[s], cpu[base])]
        out.append({"name": f"{s[0]}x{s[1]} full AO + blur, float32", "stage": "scaling", "size": list(s),
                    "dtype": "float32", "wall_s": float(np.median(wall[s])), "cpu_s": float(np.median(cpu[s])),
                    "wall_all": wall[s], "cpu_all": cpu[s], "calls_per_round": reps[s], "base": list(base),
                    "ratio_wall": ratio, "ratio_cpu": cratio, "samples_per_pixel": float(p.directions * steps.mean()),
                    "load_before": os.getloadavg()[0]})
        r = out[-1]
        print(f"{r['name']:<58s} wall {r['wall_s']:7.3f} s  per pixel / {base[0]}x{base[1]}: wall "
              f"{np.median(ratio):.3f} ({min(ratio):.3f}-{max(ratio):.3f}), cpu {np.median(cratio):.3f}", flush=True)
    return out


def paired(name, rounds, num, den):
    """The ratio ``num() / den()`` of two timings, alternated call by call so that drift cancels."""
    num(), den()  # warm-up
    r = []
    for i in range(rounds):
        order = (num, den) if i % 2 == 0 else (den, num)
        t = {}
        for f in order:
            t0 = time.perf_counter()
            f()
            t[f] = time.perf_counter() - t0
        r.append(t[num] / t[den])
    out = {"name": name, "stage": "paired", "ratios": r, "median": float(np.median(r))}
    print(f"{name:<58s} {out['median']:.3f} ({min(r):.3f}-{max(r):.3f})", flush=True)
    return out


def paired_c(name, rounds, c_fn, np_fn, **info):
    """``np_fn() / c_fn()`` over ``rounds`` pairs, called C, NumPy, C, NumPy, ...: wall and CPU."""
    c_fn(), np_fn()  # warm-up
    rw, tc, tn, cc, cn = [], [], [], [], []
    load0 = os.getloadavg()[0]
    for _ in range(rounds):
        t = {}
        for f in (c_fn, np_fn):
            t0, c0 = time.perf_counter(), cpu_seconds()
            f()
            t[f] = (time.perf_counter() - t0, cpu_seconds() - c0)  # CPU: this process and its forked workers
        tc.append(t[c_fn][0]), tn.append(t[np_fn][0]), cc.append(t[c_fn][1]), cn.append(t[np_fn][1])
        rw.append(tn[-1] / tc[-1])
    out = {"name": name, "stage": "c32", "ratios": rw, "median": float(np.median(rw)), "c_wall": tc,
           "numpy_wall": tn, "c_cpu": cc, "numpy_cpu": cn, "load_before": load0, "load_after": os.getloadavg()[0],
           **info}
    print(f"{name:<64s} {out['median']:.3f} ({min(rw):.3f}-{max(rw):.3f})  C {np.median(tc):.3f} s, "
          f"NumPy {np.median(tn):.3f} s  (load {load0:.2f}-{out['load_after']:.2f})", flush=True)
    return out


def c_loop_ratios(d, cam, n, p, blur, rounds):
    """The one-thread yardstick: hbao_ref's float32 pipeline / the float32 C loop of the same formulation.

    The C loop (bench/c_baseline/hbao_c32.c, gcc -O3 -march=native, one thread) and hbao_ref
    (its defaults: ``workers=None``) are called alternately, one pair after another; each ratio is
    the median over ``rounds`` pairs. Also AO alone (no blur) and the cost per sample of both.
    """
    import tempfile

    sys.path.insert(0, str(ROOT / "bench"))
    import c_baseline as cb

    rows = []
    H, W = d.shape
    samples = None
    with tempfile.TemporaryDirectory() as tmp:
        lib, cmd, cc = cb.build32(Path(tmp))
        for form, res in (("seed", "full"), ("default", "full"), ("default", "half"), ("seed", "half")):
            q = p.replace(**cb.FORMULATIONS[form][0])
            run, _, _ = cb.c32_pipeline(lib, d, cam, n, q, blur, formulation=form, resolution=res)
            rows.append(paired_c(f"{W}x{H} {res} pipeline, float32, {form} formulation: hbao_ref / C", rounds,
                                 run, lambda q=q, res=res: render(d, cam, q, normals=n, blur=blur, resolution=res,
                                                                  dtype=np.float32),
                                 formulation=form, resolution=res, compiler=cc, command=cmd, size=[W, H]))
        # AO alone (the march): the C loop's AO call, timed by running the full-resolution C loop
        # without its blur, against hbao; the cost per sample of each.
        for form in ("default", "seed"):
            q = p.replace(**cb.FORMULATIONS[form][0])
            rot, jit = cb._noise32(q, H, W)
            tu = tv = None
            if form == "seed":
                tu, tv = cb._tangents32(d, cam, n, q)
            d32, n32 = cb._f32(d), cb._f32(np.nan_to_num(n))
            ao = np.empty((H, W), np.float32)
            code = cb.FORMULATIONS[form][1]

            def c_ao(q=q, rot=rot, jit=jit, tu=tu, tv=tv, code=code):
                lib.hbao_c32(H, W, cb.fptr(d32), cb.fptr(n32), cb.fptr(tu), cb.fptr(tv), cb.fptr(rot), cb.fptr(jit),
                             cam.fx, cam.fy, cam.cx, cam.cy, q.radius, q.directions, q.steps, q.angle_bias_deg, code,
                             cb.fptr(ao))

            if samples is None:
                rpx = prepare(d, cam, radius=p.radius).radius_px
                samples = float(p.directions * np.minimum(p.steps, np.floor(rpx)).sum())
            r = paired_c(f"{W}x{H} AO only, float32, {form} formulation: hbao_ref / C", rounds, c_ao,
                         lambda q=q: hbao_ref.hbao(d, cam, q, normals=n, dtype=np.float32), formulation=form,
                         stage_detail="ao", samples=samples, compiler=cc, command=cmd, size=[W, H])
            r["c_ns_per_sample"] = float(np.median(r["c_wall"]) / samples * 1e9)
            r["numpy_ns_per_sample"] = float(np.median(r["numpy_wall"]) / samples * 1e9)
            r["numpy_cpu_ns_per_sample"] = float(np.median(r["numpy_cpu"]) / samples * 1e9)
            print(f"  per sample: C {r['c_ns_per_sample']:.2f} ns, hbao_ref {r['numpy_ns_per_sample']:.2f} ns wall "
                  f"({r['numpy_cpu_ns_per_sample']:.2f} ns CPU), {samples:.3g} samples", flush=True)
            rows.append(r)
    return rows


#: The markers of docs/performance.md's table that ``--update-docs`` rewrites (the OpenMP yardstick).
OMP_BEGIN, OMP_END = "<!-- generated: python bench/perf.py --only omp,memory --update-docs -->", "<!-- /generated -->"
#: Image sizes of the OpenMP comparison.
OMP_SIZES = ((1600, 1200), (3840, 2160))


def omp_ratios(p, blur, rounds, sizes=OMP_SIZES):
    """hbao_ref's float32 pipeline / the OpenMP C loop, on every core, alternately, in one run.

    The C loop (bench/c_baseline/hbao_c32.c, gcc -O3 -march=native -fopenmp: the row loops of the AO,
    both blur passes and the half-resolution steps across ``os.cpu_count()`` threads) and hbao_ref
    (its defaults: ``workers=None``) are called C, hbao_ref, C, hbao_ref, ... after a warm-up pair;
    wall and CPU (all threads and worker processes) of each; the seed's and the default formulation,
    full and half resolution, at each size. Each OpenMP result is checked against the serial build's.
    """
    import tempfile

    sys.path.insert(0, str(ROOT / "bench"))
    import c_baseline as cb

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        lib, cmd, cc = cb.build32(Path(tmp), openmp=True)
        serial, _, _ = cb.build32(Path(tmp))
        for W, H in sizes:
            d, cam, n = sphere_scene(W, H)
            for form, res in (("seed", "full"), ("seed", "half"), ("default", "full"), ("default", "half")):
                q = p.replace(**cb.FORMULATIONS[form][0])
                run, _, out = cb.c32_pipeline(lib, d, cam, n, q, blur, formulation=form, resolution=res)
                run1, _, out1 = cb.c32_pipeline(serial, d, cam, n, q, blur, formulation=form, resolution=res)
                run(), run1()
                same = bool(np.array_equal(out, out1))
                del run1, out1
                rows.append(paired_c(f"{W}x{H} {res} pipeline, float32, {form} formulation: hbao_ref / OpenMP C",
                                     rounds, run, lambda q=q, res=res: render(d, cam, q, normals=n, blur=blur,
                                                                              resolution=res, dtype=np.float32),
                                     stage_detail="omp", formulation=form, resolution=res, compiler=cc,
                                     command=cmd, size=[W, H], threads=os.cpu_count(), omp_equals_serial=same))
                rows[-1]["stage"] = "omp"
    return rows


def omp_table(res) -> str:
    """The Markdown table of the OpenMP comparison (and the 4K memory) of a perf.json."""
    m = res["machine"]
    rows = [r for r in res["rows"] if r.get("stage") == "omp"]
    out = [f"Commit {m['commit'][:12]}, {m['date']}; {m['cpu']}, {m['cores']} cores; hbao_ref with its defaults "
           f"(worker processes), the C loop on {rows[0]['threads'] if rows else '?'} OpenMP threads "
           f"(`{rows[0]['command'] if rows else ''}`). Each ratio over {len(rows[0]['ratios']) if rows else 0} "
           "alternated pairs after a warm-up pair: median (range); times are medians.", "",
           "| size | formulation | resolution | hbao_ref / C, wall | C / hbao_ref, wall (s) | "
           "C / hbao_ref, CPU (s) | CPU ratio | load |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cw, nw = np.median(r["c_wall"]), np.median(r["numpy_wall"])
        cc_, nc = np.median(r["c_cpu"]), np.median(r["numpy_cpu"])
        eq = "" if r.get("omp_equals_serial", True) else " (OpenMP result differs from serial!)"
        out.append(f"| {r['size'][0]}x{r['size'][1]} | {r['formulation']} | {r['resolution']} | "
                   f"**{r['median']:.2f}** ({min(r['ratios']):.2f}-{max(r['ratios']):.2f}){eq} | {cw:.3f} / {nw:.3f} | "
                   f"{cc_:.2f} / {nc:.2f} | {nc / cc_:.2f} | {r['load_before']:.2f}-{r['load_after']:.2f} |")
    for mm in res.get("memory", []):
        out += ["", f"{mm['width']}x{mm['height']} full pipeline, float32, in a fresh process: peak of the process "
                f"tree's summed Pss (the process and its forked workers, sampled every 50 ms) "
                f"**{mm['peak_tree_pss_mib']:.0f} MiB**; peak resident set of the parent {mm['peak_rss_mib']:.0f} MiB."]
    return "\n".join(out)


def past_the_gil(d, cam, n, p, blur, rounds):
    """Threads against forked worker processes (hbao_ref.parallel) for one image, paired.

    AO alone and the full pipeline at 1600x1200, float32: 1 worker, 2 threads, 2 processes, each
    ratio over ``rounds`` alternated pairs. From the 1-worker / 2-process speed-up S2 the serial
    fraction f = 2 / S2 - 1 (Amdahl) and what 16 or 64 cores would give, 1 / (f + (1 - f) / N).
    """
    from hbao_ref import parallel

    H, W = d.shape

    def with_mode(mode, fn):
        def run():
            old = parallel.PROCESSES
            parallel.PROCESSES = mode
            try:
                fn()
            finally:
                parallel.PROCESSES = old
        return run

    rows = []
    for what, fn in (("AO only", lambda w: hbao_ref.hbao(d, cam, p, normals=n, dtype=np.float32, workers=w)),
                     ("full pipeline", lambda w: render(d, cam, p, normals=n, blur=blur, dtype=np.float32,
                                                        workers=w))):
        one = with_mode("threads", lambda: fn(1))
        thr = with_mode("threads", lambda: fn(2))
        prc = with_mode("processes", lambda: fn(2))
        for name, a, b in (("2 processes / 2 threads", prc, thr), ("2 threads / 1 worker", thr, one),
                           ("2 processes / 1 worker", prc, one)):
            rows.append(paired_c(f"{W}x{H} {what}, float32, {name}", rounds, b, a, stage_detail="gil", what=what))
            rows[-1]["stage"] = "gil"
        s2 = 1.0 / rows[-1]["median"]
        f = max(0.0, 2.0 / s2 - 1.0)
        amdahl = {str(c): 1.0 / (f + (1.0 - f) / c) for c in (2, 16, 64)}
        rows[-1].update(speedup_2=s2, serial_fraction=f, amdahl=amdahl)
        print(f"  {what}: 2-process speed-up {s2:.2f}x, serial fraction {f:.3f}; Amdahl: 16 cores "
              f"{amdahl['16']:.1f}x, 64 cores {amdahl['64']:.1f}x", flush=True)
    return rows


class _Counted(np.ndarray):
    """An ndarray view that counts the NumPy calls it takes part in (ufuncs and functions such as take)."""

    calls = 0

    @staticmethod
    def _plain(x):
        if isinstance(x, np.ndarray):
            return x.view(np.ndarray)
        if isinstance(x, tuple):
            return tuple(_Counted._plain(v) for v in x)
        return x

    def __array_ufunc__(self, ufunc, method, *inputs, **kw):
        _Counted.calls += 1
        out = kw.get("out")
        kw = {k: self._plain(v) for k, v in kw.items()}
        res = getattr(ufunc, method)(*self._plain(inputs), **kw)
        if out is not None:
            return out[0] if len(out) == 1 else out
        return res.view(_Counted) if isinstance(res, np.ndarray) else res

    def __array_function__(self, func, types, args, kwargs):
        _Counted.calls += 1
        res = func(*self._plain(args), **{k: self._plain(v) for k, v in kwargs.items()})
        out = kwargs.get("out")
        if out is not None:
            return out
        return res.view(_Counted) if isinstance(res, np.ndarray) else res


def _calls_per_sample(p):
    """NumPy calls (ufuncs, take, copyto, clip: each one pass over the tile) per call of ``TileConstants.sample``.

    Counted by running the march of a small scene with every array the sample reads or writes seen
    through :class:`_Counted`.
    """
    from hbao_ref import march

    d, cam, n = sphere_scene(64, 48)
    counts = []
    real = march.TileConstants.sample

    def wrap(x):
        if isinstance(x, np.ndarray) and x.dtype != object:
            return x.view(_Counted)
        if isinstance(x, tuple):
            return tuple(wrap(v) for v in x)
        return x

    def counting(self, n_, *a, **k):
        self.scratch(n_)  # allocated now, so that it is counted too
        saved = dict(self.__dict__)
        for key, v in saved.items():
            self.__dict__[key] = wrap(v)
        _Counted.calls = 0
        try:
            return real(self, n_, *wrap(a), **{key: wrap(v) for key, v in k.items()})
        finally:
            counts.append(_Counted.calls)
            self.__dict__.update(saved)

    march.TileConstants.sample = counting
    try:
        hbao_ref.hbao(d, cam, p, normals=n, dtype=np.float32, workers=1)
    finally:
        march.TileConstants.sample = real
    return int(np.median(counts))


def numpy_floor(d, cam, n, p, runs):
    """Cost per sample of both formulations (a linear fit over steps, one worker, CPU time) and NumPy's floor.

    The floor: NumPy calls per sample (each a pass over the tile's pixels; counted with
    sys.setprofile) times the cost per element of one plain float32 operation on a tile-sized
    array (``np.multiply(a, b, out=c)``, 32768 elements, the worker processes' tile).
    """
    sys.path.insert(0, str(ROOT / "bench"))
    import c_baseline as cb
    from hbao_ref import parallel

    rows = []
    m = 32768
    a, b, c = (np.random.default_rng(0).random(m, dtype=np.float32) + 0.5 for _ in range(3))
    ts = []
    for _ in range(7):
        t0 = time.process_time()  # CPU time, as the fit's
        for _ in range(2000):
            np.multiply(a, b, out=c)
        ts.append((time.process_time() - t0) / 2000 / m * 1e9)
    op_ns = float(np.median(ts))
    H, W = d.shape
    rpx = prepare(d, cam, radius=p.radius).radius_px
    steps_sweep = (2, 4, 6, 8)
    old = parallel.PROCESSES
    for form in ("default", "seed"):
        q0 = p.replace(**cb.FORMULATIONS[form][0])
        calls = _calls_per_sample(q0)
        cpu = {s_: [] for s_ in steps_sweep}
        samples = {s_: float(q0.directions * np.minimum(s_, np.floor(rpx)).sum()) for s_ in steps_sweep}
        for r in range(runs + 1):
            for s_ in (steps_sweep if r % 2 == 0 else steps_sweep[::-1]):
                q = q0.replace(steps=s_)
                c0 = time.process_time()
                hbao_ref.hbao(d, cam, q, normals=n, dtype=np.float32, workers=1)
                if r:
                    cpu[s_].append(time.process_time() - c0)
        x = np.array([samples[s_] for s_ in steps_sweep])
        y = np.array([np.median(cpu[s_]) for s_ in steps_sweep])
        slope, icpt = np.polyfit(x, y, 1)
        row = {"name": f"{W}x{H} AO only, float32, {form} formulation, cost per sample (1 worker, CPU)",
               "stage": "floor", "formulation": form, "steps": list(steps_sweep), "samples": x.tolist(),
               "cpu_s": y.tolist(), "cpu_all": {str(k): v for k, v in cpu.items()}, "ns_per_sample": slope * 1e9,
               "fixed_s": icpt, "residual": float(np.max(np.abs(np.polyval([slope, icpt], x) - y) / y)),
               "numpy_calls_per_sample": calls, "op_ns_per_element": op_ns, "floor_ns_per_sample": calls * op_ns,
               "load_before": os.getloadavg()[0]}
        rows.append(row)
        print(f"{row['name']}: {row['ns_per_sample']:.2f} ns per sample, {icpt:.3f} s fixed (residual "
              f"{row['residual'] * 100:.1f} %); {calls} NumPy calls per sample x {op_ns:.3f} ns = floor "
              f"{row['floor_ns_per_sample']:.2f} ns", flush=True)
    parallel.PROCESSES = old
    return rows


def case(name, rows, runs, fn, **info):
    r = timed(fn, runs)
    r.update(name=name, **info)
    rows.append(r)
    print(f"{name:<58s} wall {r['wall_s']:7.3f} s  cpu {r['cpu_s']:7.3f} s  (load {r['load_before']:.2f})", flush=True)
    return r


PEAK_SCRIPT = """
import sys, numpy as np
def hwm():  # peak resident set of this process image, MiB (VmHWM is reset by exec, unlike ru_maxrss)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
sys.path.insert(0, {src!r})
from hbao_ref import HBAOParams, render
d = np.load({depth!r}, mmap_mode="r")
n = np.load({normals!r}, mmap_mode="r")
from hbao_ref import Camera
cam = Camera.perspective(60.0, d.shape[1], d.shape[0])
base = hwm()
render(d, cam, HBAOParams(radius={radius}), normals=n, dtype=np.float32)
import resource
print(base, hwm(), resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)
"""


def _tree_pss_mib(pid) -> float:
    """Summed proportional set size (Pss: shared pages divided among their sharers) of ``pid`` and its children."""
    total, todo = 0.0, [pid]
    while todo:
        q = todo.pop()
        try:
            for line in open(f"/proc/{q}/smaps_rollup"):
                if line.startswith("Pss:"):
                    total += int(line.split()[1]) / 1024
                    break
            for task in os.listdir(f"/proc/{q}/task"):
                todo.extend(int(c) for c in open(f"/proc/{q}/task/{task}/children").read().split())
        except (OSError, ValueError):
            pass
    return total


def peak_memory(width, height, tmp: Path):
    d, cam, n = sphere_scene(width, height)
    np.save(tmp / "d.npy", d)
    np.save(tmp / "n.npy", n.astype(np.float32))
    del d, n
    code = PEAK_SCRIPT.format(src=str(ROOT / "src"), depth=str(tmp / "d.npy"), normals=str(tmp / "n.npy"),
                              radius=RADIUS)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    tree_pss = 0.0
    while proc.poll() is None:  # the process and its forked workers: the peak of their summed Pss
        tree_pss = max(tree_pss, _tree_pss_mib(proc.pid))
        time.sleep(0.05)
    base, peak, child = (float(v) for v in proc.stdout.read().split())
    return {"width": width, "height": height, "peak_rss_mib": peak, "rss_before_render_mib": base,
            "largest_worker_process_peak_rss_mib": child, "peak_tree_pss_mib": tree_pss,
            "note": "VmHWM of a fresh process; depth float64 and normals float32 memory-mapped from .npy; its "
                    "forked workers' peak (ru_maxrss of the largest) counts the pages they share with it again"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes and runs (about a minute)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "perf.json"))
    ap.add_argument("--report", metavar="JSON", help="only print the Markdown summary of an earlier run")
    ap.add_argument("--only", help="run only these parts, comma-separated: omp (against the OpenMP C loop, "
                    "1600x1200 and 3840x2160), c32, gil, floor, cases (the single timings, sweeps and sky), paired, "
                    "scaling, converged, memory")
    ap.add_argument("--omp-sizes", default="1600x1200,3840x2160", help="image sizes of the omp part")
    ap.add_argument("--update-docs", action="store_true", help="rewrite docs/performance.md's OpenMP table "
                    "(between its generated markers) from this run")
    ap.add_argument("--rounds", type=int, default=7, help="pairs per paired ratio (c32, gil; default 7)")
    ap.add_argument("--size", default="1600x1200", help="image size of the c32 and gil parts (a smoke test)")
    args = ap.parse_args(argv)
    parts = {"omp", "c32", "gil", "floor", "cases", "paired", "scaling", "converged", "memory"}
    only = parts if args.only is None else set(args.only.split(","))
    if only - parts:
        ap.error(f"--only: unknown part(s) {', '.join(sorted(only - parts))}; choose from {', '.join(sorted(parts))}")
    if args.report:
        print(report(args.report))
        return
    runs = 3 if args.quick else 5
    rows = []
    p = HBAOParams(radius=RADIUS)
    blur = BlurParams(radius_px=7)  # the seed's 15x15, as the targets name it (BlurParams() is 3x3)
    info = machine()
    print(json.dumps(info))

    W, H = (int(v) for v in args.size.split("x"))
    if "omp" in only:
        rows.extend(omp_ratios(p, blur, args.rounds, [tuple(int(v) for v in z.split("x"))
                                                      for z in args.omp_sizes.split(",")]))
    d, cam, n = sphere_scene(W, H)
    if "c32" in only:
        rows.extend(c_loop_ratios(d, cam, n, p, blur, args.rounds))
    if "gil" in only:
        rows.extend(past_the_gil(d, cam, n, p, blur, args.rounds))
    if "floor" in only:
        rows.extend(numpy_floor(d, cam, n, p, max(3, args.rounds // 2)))
    if (W, H) != (1600, 1200):
        d, cam, n = sphere_scene(1600, 1200)
    for dt in ((np.float32, np.float64) if "cases" in only else ()):
        tag = np.dtype(dt).name
        case(f"1600x1200 full AO + blur, {tag}", rows, runs,
             lambda dt=dt: render(d, cam, p, normals=n, blur=blur, dtype=dt), dtype=tag, size=[1600, 1200],
             resolution="full", blur=True)
        case(f"1600x1200 half AO + full-res blur, {tag}", rows, runs,
             lambda dt=dt: render(d, cam, p, normals=n, blur=blur, resolution="half", dtype=dt), dtype=tag,
             size=[1600, 1200], resolution="half", blur=True)
        case(f"1600x1200 AO only (no blur), {tag}", rows, runs,
             lambda dt=dt: hbao_ref.hbao(d, cam, p, normals=n, dtype=dt), dtype=tag, size=[1600, 1200],
             resolution="full", blur=False)
        ao = hbao_ref.hbao(d, cam, p, normals=n, dtype=dt)
        case(f"1600x1200 blur only, 15x15 separable, {tag}", rows, runs,
             lambda dt=dt, ao=ao: hbao_ref.cross_bilateral_blur(ao, d, params=blur, dtype=dt), dtype=tag,
             size=[1600, 1200], stage="blur")
    for w in ((1, 2) if "cases" in only else ()):
        case(f"1600x1200 AO only, float32, workers={w}", rows, runs,
             lambda w=w: hbao_ref.hbao(d, cam, p, normals=n, dtype=np.float32, workers=w), dtype="float32",
             workers=w, size=[1600, 1200], stage="ao")
    # Cost per sample: time grows linearly with directions x steps.
    sweep = [(2, 2), (4, 4), (6, 6), (8, 8)] if args.quick else [(2, 2), (4, 4), (6, 6), (8, 8), (16, 8), (16, 16)]
    for nd, ns in (sweep if "cases" in only else []):
        q = p.replace(directions=nd, steps=ns)
        case(f"1600x1200 AO only, float32, {nd} dirs x {ns} steps", rows, runs,
             lambda q=q: hbao_ref.hbao(d, cam, q, normals=n, dtype=np.float32), dtype="float32", size=[1600, 1200],
             directions=nd, steps=ns, stage="ao")
    # Sky: a frame that is 70% background.
    ds, cams, ns_ = sphere_scene(1600, 1200, sky_fraction=0.7)
    "cases" not in only or case("1600x1200 full AO + blur, float32, 70% sky", rows, runs,
         lambda: render(ds, cams, p, normals=ns_, blur=blur, dtype=np.float32), dtype="float32", size=[1600, 1200],
         sky=float(np.mean(~np.isfinite(ds))))
    # The ratios the targets are stated in, each timed alternately (paired).
    if "paired" in only:
        for res_ in ("full", "half"):
            rows.append(paired(f"1600x1200 {res_} pipeline, float64 / float32", max(runs, 7),
                               lambda r=res_: render(d, cam, p, normals=n, blur=blur, resolution=r),
                               lambda r=res_: render(d, cam, p, normals=n, blur=blur, resolution=r, dtype=np.float32)))
        rows.append(paired("1600x1200 full pipeline, float32, 70% sky / no sky", max(runs, 7),
                           lambda: render(ds, cams, p, normals=ns_, blur=blur, dtype=np.float32),
                           lambda: render(d, cam, p, normals=n, blur=blur, dtype=np.float32)))
    # Linearity in pixel count: an interleaved sweep (see scaling_sweep).
    sizes = [(640, 480), (1600, 1200)] if args.quick else [(640, 480), (1280, 960), (1600, 1200), (2560, 1920),
                                                            (640, 360), (1280, 720), (1920, 1080), (3840, 2160)]
    if "scaling" in only:
        rows.extend(scaling_sweep(sizes, runs, p, blur))
    # converged_hbao of a 640x480 scene with 256 directions
    if not args.quick and "converged" in only:
        dd, cc, nn = sphere_scene(640, 480)
        case("640x480 converged_hbao, 256 directions, float64", rows, 1,
             lambda: hbao_ref.converged_hbao(dd, cc, hbao_ref.HBAOParams(radius=RADIUS, angle_bias_deg=0.0),
                                                     normals=nn), stage="converged")
    mem = []
    if not args.quick and "memory" in only:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            mem.append(peak_memory(3840, 2160, Path(tmp)))
        print(f"3840x2160 full pipeline peak RSS {mem[-1]['peak_rss_mib']:.0f} MiB")
    out = {"machine": info, "radius": RADIUS, "params": p.to_dict(), "blur": blur.to_dict(), "rows": rows,
           "memory": mem, "maxrss_this_process_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    print(report(args.out))
    if args.update_docs:
        from common import replace_generated

        replace_generated(ROOT / "docs" / "performance.md", OMP_BEGIN, OMP_END, omp_table(out))
        print("updated docs/performance.md")


def report(path) -> str:
    """Markdown summary of a perf.json (pasted into docs/performance.md)."""
    res = json.loads(Path(path).read_text())
    rows = {r["name"]: r for r in res["rows"] if r.get("stage") != "scaling"}  # the sweep repeats a name
    m = res["machine"]
    out = [f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, NumPy {m['numpy']}, SciPy {m['scipy']}; "
           f"commit {m['commit']}; {m['date']}. Medians of 5 runs after a warm-up (wall clock; CPU time of the "
           "process beside it); load average before each measurement in the last column.", "",
           "| measurement | wall (s) | CPU (s) | load |", "|---|---|---|---|"]
    for r in res["rows"]:
        if "wall_s" in r:
            out.append(f"| {r['name']} | {r['wall_s']:.3f} | {r['cpu_s']:.3f} | {r['load_before']:.2f} |")
    out.append("")
    g = lambda n: rows[n]["wall_s"]  # noqa: E731

    def part(fn):
        try:
            out.extend(fn())
        except (KeyError, ValueError, IndexError, TypeError):  # a partial run (--quick, --only) lacks rows
            pass

    def ratios():
        f32, f64 = g("1600x1200 full AO + blur, float32"), g("1600x1200 full AO + blur, float64")
        h32, h64 = g("1600x1200 half AO + full-res blur, float32"), g("1600x1200 half AO + full-res blur, float64")
        return [f"- float64 / float32 from the medians above (not paired), full pipeline: {f64 / f32:.2f}x; half: {h64 / h32:.2f}x",
                f"- 70% sky / full frame from the medians above (not paired, float32 pipeline): {g('1600x1200 full AO + blur, float32, 70% sky') / f32:.2f}"]

    def per_sample():
        sweep = [r for r in res["rows"] if "dirs x" in r["name"]]
        x = np.array([1600 * 1200 * r["directions"] * r["steps"] for r in sweep], dtype=float)
        y = np.array([r["wall_s"] for r in sweep])
        slope, icpt = np.polyfit(x, y, 1)
        return [f"- cost per sample (linear fit over {len(sweep)} directions x steps, float32, 1600x1200): "
                f"{slope * 1e9:.2f} ns wall per sample, {icpt:.3f} s fixed; fit residuals "
                f"{np.max(np.abs(np.polyval([slope, icpt], x) - y) / y) * 100:.1f} % at most"]

    def blur():
        return [f"- blur, 15x15 separable: {g('1600x1200 blur only, 15x15 separable, float32') / 1.92e6 * 1e9:.1f} ns "
                f"per pixel (float32), {g('1600x1200 blur only, 15x15 separable, float64') / 1.92e6 * 1e9:.1f} ns "
                "(float64)"]

    def threads():
        w1, w2 = g("1600x1200 AO only, float32, workers=1"), g("1600x1200 AO only, float32, workers=2")
        return [f"- workers (parallel.PROCESSES=\"auto\"): 1 worker {w1:.3f} s, 2 workers {w2:.3f} s ({w1 / w2:.2f}x)"]

    def scaling():
        scal = [r for r in res["rows"] if r.get("stage") == "scaling"]
        lines = []
        for base in sorted({tuple(r["base"]) for r in scal}):
            fam = [r for r in scal if tuple(r["base"]) == base]
            lines.append(f"- time per pixel relative to {base[0]}x{base[1]} (same scene, aspect {base[0] / base[1]:.3f}; "
                         f"median over {len(fam[0]['ratio_wall'])} interleaved rounds of the ratio within a round, "
                         "range in brackets), wall / CPU: " + ", ".join(
                             f"{r['size'][0]}x{r['size'][1]} {np.median(r['ratio_wall']):.2f} "
                             f"({min(r['ratio_wall']):.2f}-{max(r['ratio_wall']):.2f}) / {np.median(r['ratio_cpu']):.2f}"
                             for r in fam))
            lines.append("  samples per pixel (directions x mean steps): " + ", ".join(
                f"{r['size'][0]}x{r['size'][1]} {r['samples_per_pixel']:.2f}" for r in fam))
        return lines

    def paired_part():
        pr = [r for r in res["rows"] if r.get("stage") == "paired"]
        when = res.get("paired_machine", m)
        return [f"- paired (each ratio over {len(r['ratios'])} alternated pairs of calls; commit {when['commit'][:7]}, "
                f"{when['date']}): {r['name']} {r['median']:.2f} ({min(r['ratios']):.2f}-{max(r['ratios']):.2f})"
                for r in pr]

    def c_loop():
        lines = []
        for r in res["rows"]:
            if r.get("stage") not in ("c32", "gil"):
                continue
            lines.append(f"- paired, {len(r['ratios'])} pairs: {r['name']} **{r['median']:.2f}** "
                         f"({min(r['ratios']):.2f}-{max(r['ratios']):.2f}); medians {np.median(r['c_wall']):.3f} s / "
                         f"{np.median(r['numpy_wall']):.3f} s wall, {np.median(r['c_cpu']):.3f} s / "
                         f"{np.median(r['numpy_cpu']):.3f} s CPU; load {r['load_before']:.2f}-{r['load_after']:.2f}")
            if "c_ns_per_sample" in r:
                lines.append(f"  per sample ({r['samples']:.4g} samples): C {r['c_ns_per_sample']:.2f} ns, hbao_ref "
                             f"{r['numpy_ns_per_sample']:.2f} ns wall, {r['numpy_cpu_ns_per_sample']:.2f} ns CPU")
            if "amdahl" in r:
                a = r["amdahl"]
                lines.append(f"  2-process speed-up {r['speedup_2']:.2f}x: serial fraction {r['serial_fraction']:.3f}; "
                             f"Amdahl: 16 cores {a['16']:.1f}x, 64 cores {a['64']:.1f}x")
        return lines

    def floor():
        return [f"- {r['name']}: **{r['ns_per_sample']:.2f} ns** per sample, {r['fixed_s']:.3f} s fixed (fit over "
                f"steps {r['steps']}, residual {r['residual'] * 100:.1f} %); NumPy's floor: {r['numpy_calls_per_sample']} "
                f"calls per sample x {r['op_ns_per_element']:.3f} ns per element of np.multiply = "
                f"{r['floor_ns_per_sample']:.2f} ns; load {r['load_before']:.2f}"
                for r in res["rows"] if r.get("stage") == "floor"]

    for fn in (c_loop, floor, ratios, paired_part, per_sample, blur, threads, scaling):
        part(fn)
    if any(r.get("stage") == "omp" for r in res["rows"]):
        out += ["", omp_table(res), ""]
    for mm in res.get("memory", []):
        out.append(f"- {mm['width']}x{mm['height']} full pipeline, float32: peak resident memory "
                   f"{mm['peak_rss_mib']:.0f} MiB, largest worker process "
                   f"{mm.get('largest_worker_process_peak_rss_mib', 0):.0f} MiB; peak of the process tree's summed "
                   f"Pss (sampled every 50 ms) {mm.get('peak_tree_pss_mib', 0):.0f} MiB ({mm['note']})")
    return "\n".join(out)


if __name__ == "__main__":
    main()
