"""Helpers of the benchmark (``bench/run_bench.py``): provenance, scenes, truths, pixel regions, metrics, timing.

Nothing here is part of the hbao_ref package; it only calls its public API.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
RESULTS = ROOT / "bench" / "results"
SCENES = ("bunny", "dragon", "armadillo", "blender")

#: A pixel is on a depth edge when a 4-neighbour is background or its depth differs by more than this fraction.
EDGE_REL_DEPTH = 0.1
#: Pixels within this many pixels (Euclidean) of a depth edge form the edge band.
EDGE_BAND_PX = 4.0
#: Error threshold of the "fraction of pixels off by more than" metric.
BAD_PIXEL = 0.05
#: The AO radius of bench/perf.py's and bench/c_baseline.py's scene (hbao_ref.synthetic.sphere_scene).
RADIUS = 0.5


# ---------------------------------------------------------------------------
# provenance
# ---------------------------------------------------------------------------


def _git(*args) -> str | None:
    try:
        # rstrip only: `git status --porcelain` lines start with a space that is part of the format
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.rstrip()
    except (OSError, subprocess.CalledProcessError):
        return None


def source_files() -> list[Path]:
    """The files a benchmark result depends on: the package and the benchmark itself."""
    return (sorted((ROOT / "src" / "hbao_ref").rglob("*.py"))
            + [ROOT / "bench" / "run_bench.py", ROOT / "bench" / "common.py", ROOT / "bench" / "seed_scale.py"])


def source_digest() -> str:
    """SHA-256 over :func:`source_files` (names and bytes), to match a result to a commit later::

        python -c "import sys; sys.path.insert(0, 'bench'); import common; print(common.source_digest())"
    """
    h = hashlib.sha256()
    for f in source_files():
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def import_everything() -> str:
    """Import every module of hbao_ref now and return the source digest of what was imported.

    A running Python process keeps the code it imported, whatever happens to
    the files later; importing everything up front (instead of lazily, minutes
    into the run) makes the whole run use one version of the code, the one
    the digest names.  The digest is taken before and after the imports; if
    the files changed in between, the imports are repeated until they agree.
    """
    import importlib
    import pkgutil

    for _ in range(5):
        before = source_digest()
        import hbao_ref

        for m in pkgutil.walk_packages(hbao_ref.__path__, "hbao_ref."):
            if m.name.rsplit(".", 1)[-1] == "__main__":  # runs the CLI when imported
                continue
            try:
                importlib.import_module(m.name)
            except ImportError:  # optional extras (moderngl for the GLSL port)
                pass
        if source_digest() == before:
            return before
        for name in [n for n in sys.modules if n == "hbao_ref" or n.startswith("hbao_ref.")]:
            del sys.modules[name]
    raise SystemExit("the source files keep changing: cannot pin the code of this run")


def provenance(imported_digest: str | None = None) -> dict:
    """Machine, versions, commit (with a dirty flag) and time of a run."""
    from importlib.metadata import PackageNotFoundError, version

    versions = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "embreex", "OpenEXR", "matplotlib", "hbao-ref"):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    cpu = platform.processor() or ""
    mem = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = round(int(line.split()[1]) / 2**20, 1)
                break
    except OSError:
        pass
    status = _git("status", "--porcelain", "--untracked-files=all", "--", "src", "bench/run_bench.py",
                  "bench/common.py", "bench/seed_scale.py", "scripts/make_truth.py", "data")
    dirty = [ln[3:] for ln in (status or "").splitlines() if ln.strip()]
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        affinity = None
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {"cpu": cpu, "cpu_count": os.cpu_count(), "affinity": affinity, "memory_gib": mem,
                    "platform": platform.platform(), "node": platform.node()},
        "versions": versions,
        "git": {"commit": _git("rev-parse", "HEAD"), "dirty": bool(dirty), "dirty_files": dirty[:40],
                "source_sha256": imported_digest or source_digest(),
                "source_files": "src/hbao_ref/**/*.py, bench/run_bench.py, bench/common.py, bench/seed_scale.py"},
        "threads_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
        "loadavg_start": [round(x, 2) for x in os.getloadavg()],
    }


# ---------------------------------------------------------------------------
# scenes and truths
# ---------------------------------------------------------------------------


@dataclass
class Scene:
    name: str
    depth: np.ndarray
    camera: object
    normals: np.ndarray
    fg: np.ndarray
    triangles: np.ndarray
    truths: dict  # stem -> (A, stderr or None, meta)
    regions: dict  # name -> bool mask (subsets of fg)
    labels: np.ndarray  # per pixel: 0 floor, 1 wall, 2 object, 255 background
    edge_distance: np.ndarray  # px to the nearest depth-edge pixel

    @property
    def radius(self) -> float:
        return float(self.truths["truth_uniform"][2]["radius"])

    def points(self) -> np.ndarray:
        return self.camera.eye_positions(self.depth)[self.fg]


def read_truth(path: Path):
    """``(A, stderr or None, meta)`` of a truth EXR and its JSON."""
    import OpenEXR

    meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
    f = OpenEXR.File(str(path), separate_channels=True)
    ch = f.parts[0].channels
    A = np.asarray(ch["Y"].pixels, dtype=np.float64)
    se = np.asarray(ch["stderr"].pixels, dtype=np.float64) if "stderr" in ch else None
    return A, se, meta


TRUTH_STEMS = ("truth_uniform", "converged_b30", "converged_b0")


def load_scene(name: str) -> Scene:
    os.environ.setdefault("HBAO_REF_DATA", str(DATA))
    try:
        from hbao_ref.scenes import load_scene as _load
    except ImportError:  # older trees: the CLI held it
        from hbao_ref.cli import load_scene as _load

    depth, cam, normals = _load(name)
    fg = np.isfinite(depth) & (depth > 0)
    tri = np.load(DATA / name / "scene.npz")
    triangles, tri_labels = tri["triangles"], tri["labels"]
    truths = {}
    for stem in TRUTH_STEMS:
        p = DATA / name / f"{stem}.exr"
        if not p.exists():
            raise SystemExit(f"{p.relative_to(ROOT)} is missing: run  python scripts/make_truth.py {name}")
        truths[stem] = read_truth(p)
    radii = {stem: t[2]["radius"] for stem, t in truths.items()}
    if len(set(radii.values())) != 1:
        raise SystemExit(f"{name}: the truths have different radii {radii}: rerun scripts/make_truth.py")
    labels = pixel_labels(triangles, tri_labels, cam, fg)
    edge_d = edge_distance(depth, fg)
    regions = pixel_regions(depth, cam, fg, edge_d, radius=float(next(iter(radii.values()))))
    return Scene(name, depth, cam, normals, fg, triangles, truths, regions, labels, edge_d)


def pixel_labels(triangles, tri_labels, cam, fg) -> np.ndarray:
    """Label (0 floor, 1 wall, 2 object) of the triangle seen through each pixel centre (primary ray cast)."""
    from embreex import mesh_construction, rtcore_scene

    H, W = cam.shape
    ii, jj = np.nonzero(fg)
    dirs = np.stack([(jj + 0.5 - cam.cx) / cam.fx, -(ii + 0.5 - cam.cy) / cam.fy, -np.ones(ii.size)], axis=-1)
    sc = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(sc, np.ascontiguousarray(triangles, dtype=np.float32))
    prim = sc.run(np.zeros_like(dirs, dtype=np.float32), dirs.astype(np.float32), query="INTERSECT")
    out = np.full((H, W), 255, np.uint8)
    out[ii, jj] = np.where(prim >= 0, tri_labels[np.maximum(prim, 0)], 255)
    return out


def edge_distance(depth, fg) -> np.ndarray:
    """Euclidean distance (px) of each pixel to the nearest depth-edge pixel.

    A foreground pixel is on a depth edge when one of its 4-neighbours is
    background or differs in depth by more than ``EDGE_REL_DEPTH`` of the
    nearer depth (silhouettes, object-over-wall, self-occlusion; creases,
    where depth is continuous, are not edges).
    """
    from scipy import ndimage

    d = np.where(fg, depth, np.inf)
    edge = np.zeros(fg.shape, bool)
    for axis in (0, 1):
        a = np.take(d, range(d.shape[axis] - 1), axis=axis)
        b = np.take(d, range(1, d.shape[axis]), axis=axis)
        with np.errstate(invalid="ignore"):
            jump = ~(np.abs(a - b) <= EDGE_REL_DEPTH * np.minimum(a, b))  # inf vs finite -> jump
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis] = slice(0, -1)
        sl_b[axis] = slice(1, None)
        edge[tuple(sl_a)] |= jump
        edge[tuple(sl_b)] |= jump
    edge &= fg
    if not edge.any():
        return np.full(fg.shape, np.inf)
    return ndimage.distance_transform_edt(~edge)


def pixel_regions(depth, cam, fg, edge_d, *, radius) -> dict:
    """Foreground, and its split into edge band, border band and interior.

    * ``edge``: within ``EDGE_BAND_PX`` of a depth edge;
    * ``border``: not ``edge``, and the pixel's sampling disc (radius
      ``R_px = R fy / d``) crosses the image border, so off-screen geometry
      matters;
    * ``interior``: the rest.
    """
    H, W = fg.shape
    ii, jj = np.mgrid[0:H, 0:W]
    to_border = np.minimum.reduce([jj + 0.5, W - (jj + 0.5), ii + 0.5, H - (ii + 0.5)])
    with np.errstate(divide="ignore", invalid="ignore"):
        rpx = np.where(fg, radius * cam.fy / depth, 0.0)
    edge = fg & (edge_d <= EDGE_BAND_PX)
    border = fg & ~edge & (to_border < rpx)
    interior = fg & ~edge & ~border
    return {"fg": fg, "edge": edge, "border": border, "interior": interior}


# ---------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------


def error_metrics(a, truth, regions, *, prefix, truth_se=None) -> dict:
    """Errors of ``a`` against ``truth`` over the foreground, plus RMSE per region.

    ``mean`` is the signed mean error (estimate - truth; negative = too dark).
    With ``truth_se`` (the truth's Monte-Carlo standard error) ``rmse_corr``
    removes the truth's own noise: ``sqrt(max(0, MSE - mean(se^2)))``.
    """
    e = np.asarray(a, np.float64) - truth
    fg = regions["fg"]
    ef = e[fg]
    ab = np.abs(ef)
    out = {
        f"{prefix}_rmse": float(np.sqrt(np.mean(ef ** 2))),
        f"{prefix}_mae": float(ab.mean()),
        f"{prefix}_p99": float(np.percentile(ab, 99)),
        f"{prefix}_bad": float(np.mean(ab > BAD_PIXEL)),
        f"{prefix}_mean": float(ef.mean()),
    }
    if truth_se is not None:
        out[f"{prefix}_rmse_corr"] = float(np.sqrt(max(0.0, np.mean(ef ** 2) - np.mean(truth_se[fg] ** 2))))
    for r in ("edge", "border", "interior"):
        m = regions[r]
        out[f"{prefix}_rmse_{r}"] = float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else float("nan")
    return out


# ---------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------


def replace_generated(doc: Path, begin: str, end: str, md: str) -> None:
    """Replace the text between the markers ``begin`` and ``end`` of ``doc`` by ``md`` (the ``--update-docs``
    of run_bench.py and seed_scale.py)."""
    text = doc.read_text(encoding="utf-8")
    if begin not in text or end not in text:
        raise SystemExit(f"{doc.relative_to(ROOT)} has no {begin} ... {end} block")
    a, rest = text.split(begin, 1)
    _, b = rest.split(end, 1)
    doc.write_text(a + begin + "\n\n" + md + "\n" + end + b, encoding="utf-8")


def write_results(res: dict, out, md: str, begin: str, end: str, *, update_docs: bool,
                  doc: Path = ROOT / "docs" / "performance.md") -> None:
    """A benchmark's ending: ``res`` as JSON to ``out``, its Markdown ``md`` printed and, with
    ``update_docs``, written into ``doc`` between the markers ``begin`` and ``end``."""
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(res, indent=1, default=str) + "\n")
    print(md)
    if update_docs:
        replace_generated(doc, begin, end, md)
        print(f"updated {doc.relative_to(ROOT)}")


def machine() -> dict:
    """The CPU, core count, versions, commit and date that benchmark results are recorded with."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                    capture_output=True, text=True).stdout.strip())
    except OSError:
        commit, dirty = "unknown", False
    import scipy

    import hbao_ref

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "hbao_ref": hbao_ref.__version__, "commit": commit + ("+dirty" if dirty else ""),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def cpu_seconds() -> float:
    """CPU seconds of this process (all threads) and of its children that have ended: hbao_ref's forked
    worker processes (``hbao_ref.parallel``), reaped when ``run_processes`` waits for them. ``time.process_time``
    alone misses the workers."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class Stopwatch:
    """Wall (perf_counter) and CPU (:func:`cpu_seconds`: all threads, and the worker processes) seconds of a block."""

    def __enter__(self):
        self.w0, self.c0 = time.perf_counter(), cpu_seconds()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.w0
        self.cpu = cpu_seconds() - self.c0
        return False


def load1() -> float:
    return round(os.getloadavg()[0], 2)


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b)


def round_robin(groups, run, repeats, *, differ, on_first=None, after_repeat=None):
    """Time ``run(g)`` for every group ``g``, ``repeats`` times, round-robin (repeat 1 of every group, then
    repeat 2, ...), so that a burst of load from other processes spreads over many groups instead of
    spoiling all runs of one.

    Returns ``(times, first, loads)``, each a dict by group: the :class:`Stopwatch` of each run of ``g``;
    what its first run returned (an array or a tuple of arrays; every later run must return the same, bit
    for bit, else ``AssertionError(differ(g))``); the 1-minute load average before and after each run.
    ``on_first(g, result)`` is called after a group's first run, ``after_repeat(k)`` after repeat ``k``
    (from 0).
    """
    times = {g: [] for g in groups}
    first, loads = {}, {g: [] for g in groups}
    for k in range(repeats):
        for g in groups:
            loads[g].append(load1())
            with Stopwatch() as s:
                out = run(g)
            loads[g].append(load1())
            times[g].append(s)
            if g not in first:
                first[g] = out
                if on_first is not None:
                    on_first(g, out)
            elif not _same(first[g], out):
                raise AssertionError(differ(g))
        if after_repeat is not None:
            after_repeat(k)
    return times, first, loads


# ---------------------------------------------------------------------------
# FLIP (NVIDIA's perceptual image difference, ``flip-evaluator``), LDR
# ---------------------------------------------------------------------------

#: Viewing condition of every FLIP number: ``flip_evaluator``'s default, 67 pixels per degree of visual angle
#: (a 0.7 m wide monitor of 3840 pixels seen from 0.7 m, FLIP's paper, section 5).  At 67 ppd a 1600 px wide
#: image spans 24 degrees; FLIP's contrast-sensitivity filters are sized in degrees, so the same image seen
#: from nearer (fewer ppd) makes its noise pattern larger and more visible.
FLIP_PPD = 67.0


def ao_to_flip_ldr(a) -> np.ndarray:
    """AO (linear accessibility, 1 = unoccluded) as FLIP's LDR input: a grey display value, replicated to RGB.

    The AO value *is* the display value (what ``hbao-ref ao`` writes to an 8-bit PNG, no extra transfer
    curve); FLIP reads LDR inputs as sRGB-encoded in [0, 1] (``inputsRGB=True``, its default), so 0.5 is
    shown as sRGB grey 0.5.  Values outside [0, 1] are clipped (AO stays inside).  Shape ``(H, W, 3)``,
    float32, C-contiguous.
    """
    g = np.clip(np.asarray(a, dtype=np.float32), 0.0, 1.0)
    return np.ascontiguousarray(np.repeat(g[..., None], 3, axis=-1))


def flip_error_map(test, ref) -> np.ndarray:
    """FLIP's per-pixel error map ``(H, W)`` of ``test`` against ``ref`` (both AO images, LDR, 67 ppd).

    ``flip_evaluator.evaluate(reference, test, "LDR")`` with its defaults (67 ppd, sRGB inputs) on
    :func:`ao_to_flip_ldr` of both, and ``applyMagma=False`` (the scalar map, not its colour-mapped
    picture; the mean is the same).  0 = indistinguishable, 1 = maximal perceived difference.
    """
    import flip_evaluator

    err, _mean, _params = flip_evaluator.evaluate(ao_to_flip_ldr(ref), ao_to_flip_ldr(test), "LDR",
                                                  applyMagma=False)
    err = np.asarray(err, dtype=np.float64)
    return err.reshape(err.shape[:2])


def flip_metrics(test, ref, fg, *, prefix) -> dict:
    """Mean FLIP over the foreground (``{prefix}_flip``, the reported number) and over the whole image
    (``{prefix}_flip_all``: background pixels, 1 in both images, add zeros, so it depends on how much
    background the view holds), plus the 99th percentile over the foreground."""
    m = flip_error_map(test, ref)
    return {f"{prefix}_flip": float(m[fg].mean()), f"{prefix}_flip_all": float(m.mean()),
            f"{prefix}_flip_p99": float(np.percentile(m[fg], 99))}


# ---------------------------------------------------------------------------
# bias / variance over noise seeds
# ---------------------------------------------------------------------------


def bias_variance(images, truth, mask) -> dict:
    """Split the mean squared error of K images (K noise seeds) against ``truth`` into bias and noise.

    Per pixel ``p`` over the mask, with ``M = mean_k X_k`` and the unbiased sample variance
    ``s^2 = sum_k (X_k - M)^2 / (K - 1)``:

    * ``mse``   = ``mean_k mean_p (X_k - T)^2`` (the mean over seeds of the MSE of one image);
    * ``var``   = ``mean_p s^2`` (unbiased estimate of the per-pixel noise variance, averaged);
    * ``bias2`` = ``mean_p (M - T)^2 - var / K``: ``E[(M - T)^2] = b^2 + sigma^2 / K``, so the squared error
      of the mean image over-estimates the squared bias by the noise left in a K-sample mean; this removes it.

    Then ``mse = bias2 + var`` exactly (the finite-K correction is what makes the two add up).  Also
    returned: ``rmse_of_mean`` (``sqrt mean_p (M - T)^2``, uncorrected), ``bias = sqrt(max(0, bias2))``,
    ``noise = sqrt(var)``, ``rmse = sqrt(mse)`` and ``k``.  Needs K >= 2.
    """
    X = np.stack([np.asarray(x, np.float64)[mask] for x in images])
    K = X.shape[0]
    if K < 2:
        raise ValueError(f"bias_variance needs at least 2 images, got {K}")
    T = np.asarray(truth, np.float64)[mask]
    M = X.mean(axis=0)
    mse = float(np.mean((X - T) ** 2))
    var = float(np.mean(np.sum((X - M) ** 2, axis=0) / (K - 1)))
    mse_mean = float(np.mean((M - T) ** 2))
    bias2 = mse_mean - var / K
    return {"k": K, "mse": mse, "rmse": math.sqrt(mse), "var": var, "noise": math.sqrt(var), "bias2": bias2,
            "bias": math.sqrt(max(0.0, bias2)), "rmse_of_mean": math.sqrt(mse_mean)}


def pareto(points) -> list[int]:
    """Indices of the points ``(time, error)`` that no other point dominates (the lower-left front).

    A point is dominated when another is no slower and strictly better, or strictly faster and no worse;
    of equal points the first is kept.  Returned in order of increasing time.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front
