"""Comparing a port's output with the reference: ``hbao_ref.comparison.compare`` and ``hbao-ref compare``.

* :func:`compare` takes two images (arrays or files) and returns a
  :class:`CompareReport`: max absolute error, mean absolute error, RMSE, PSNR
  (peak 1), the 99th and 99.9th percentiles of the error, the fraction of
  pixels beyond the tolerance and the worst pixels; it can write a
  difference heat-map PNG.
* :func:`compare_files` is the same for files, or against a reference
  recomputed from inputs and parameters (:class:`Recompute`, e.g. a golden
  case directory of ``data/golden/``).
* :func:`compare_stages` compares two stage-dump directories
  (``docs/stages.md``) stage by stage, in the order of the algorithm, and names
  the first stage where the candidate departs.
* :func:`add_compare_arguments` / :func:`run_compare` are the
  ``hbao-ref compare`` sub-command (exit status 0 within tolerance, 1 beyond,
  2 on bad input).

Pass rule: a comparison passes when the fraction of compared pixels whose
error exceeds ``tolerance`` is at most ``max_fraction`` (default 0: every
pixel within ``tolerance``). The error of a pixel is ``|candidate - reference|``
(the largest over channels for multi-channel images); two NaNs, or two equal
infinities, are equal (stage dumps hold NaN at background); a NaN or infinity
on one side only is an infinite error. Which tolerances suit a float32 port is
explained, with measurements, in ``docs/tolerances.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import InputError, output_transaction, parse_spec, read_exr, read_json, write_png
from .io.images import _as_float_array, load_image  # load_image lives in hbao_ref.io (issue 17); re-exported here
from .stages_io import INDEX_NAME, read_stages

__all__ = [
    "EXIT_PASS",
    "EXIT_FAIL",
    "EXIT_BAD_INPUT",
    "Worst",
    "CompareReport",
    "Recompute",
    "StagesReport",
    "load_image",
    "compare",
    "compare_files",
    "compare_stages",
    "heatmap_image",
    "add_compare_arguments",
    "run_compare",
]

EXIT_PASS, EXIT_FAIL, EXIT_BAD_INPUT = 0, 1, 2

#: Order of the stages in the algorithm (docs/stages.md): compare_stages reports the first that fails.
STAGE_ORDER = ("depth_half", "normals_half", "positions", "normals", "radius_px", "steps", "rotation", "jitter",
               "sin_t", "sin_h", "a_max", "wao", "ao", "raw_ao", "blurred_ao")


def _load_mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    if isinstance(mask, (str, os.PathLike, tuple)):
        m = load_image(mask, what="mask")
        m = np.isfinite(m) & (m != 0)
    else:
        m = np.asarray(mask)
        if m.dtype != bool:
            m = _as_float_array(m, "mask")
            m = np.isfinite(m) & (m != 0)
    if m.ndim == 3:
        m = np.any(m, axis=-1)
    if m.shape != tuple(shape[:2]):
        raise InputError(f"mask is {m.shape[1] if m.ndim == 2 else '?'}x{m.shape[0]} (W x H) but the images are "
                         f"{shape[1]}x{shape[0]}")
    return m


# =============================================================================================
# The report
# =============================================================================================


@dataclass(frozen=True)
class Worst:
    """One of the worst pixels. Unpacks as ``(row, col, cand, ref, diff)``; ``channel`` is the channel
    (index) with the largest error of a multi-channel image, else ``None``."""

    row: int
    col: int
    cand: float
    ref: float
    diff: float
    channel: int | None = None

    def __iter__(self):
        return iter((self.row, self.col, self.cand, self.ref, self.diff))

    def to_dict(self) -> dict:
        return {"row": self.row, "col": self.col, "channel": self.channel, "cand": _j(self.cand),
                "ref": _j(self.ref), "diff": _j(self.diff)}


def _j(v):
    """A float for JSON: non-finite values as strings."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))


@dataclass(frozen=True)
class CompareReport:
    """What :func:`compare` found. ``passed`` iff ``frac_beyond <= max_fraction``."""

    shape: tuple
    tolerance: float
    max_fraction: float
    n_pixels: int  # pixels compared (mask applied)
    n_beyond: int  # pixels whose error exceeds tolerance (NaN mismatches included)
    n_nan_mismatch: int  # pixels with a NaN/inf on one side only (or unequal infinities)
    max_abs: float  # inf when there is a NaN/inf mismatch
    mean_abs: float  # over finite errors
    rmse: float  # over finite errors, every channel value
    psnr: float  # 10 log10(1 / mse), peak 1; inf when identical
    p99: float
    p999: float
    frac_beyond: float
    worst: list = field(default_factory=list)
    candidate: str = "candidate"
    reference: str = "reference"
    heatmap: str | None = None

    @property
    def passed(self) -> bool:
        return self.frac_beyond <= self.max_fraction

    @property
    def exit_code(self) -> int:
        return EXIT_PASS if self.passed else EXIT_FAIL

    def to_dict(self) -> dict:
        return {
            "candidate": self.candidate, "reference": self.reference, "shape": list(self.shape),
            "tolerance": self.tolerance, "max_fraction": self.max_fraction, "n_pixels": self.n_pixels,
            "n_beyond": self.n_beyond, "n_nan_mismatch": self.n_nan_mismatch, "max_abs": _j(self.max_abs),
            "mean_abs": _j(self.mean_abs), "rmse": _j(self.rmse), "psnr": _j(self.psnr), "p99": _j(self.p99),
            "p999": _j(self.p999), "frac_beyond": self.frac_beyond, "passed": self.passed,
            "exit_code": self.exit_code, "worst": [w.to_dict() for w in self.worst], "heatmap": self.heatmap,
        }

    def format(self) -> str:
        """The text ``hbao-ref compare`` prints."""
        H, W = self.shape[:2]
        chans = f" x {self.shape[2]} channels" if len(self.shape) == 3 else ""
        verdict = "PASS" if self.passed else "FAIL"
        allow = f" (allowed {self.max_fraction:.3g})" if self.max_fraction > 0 else ""
        lines = [
            f"candidate: {self.candidate}",
            f"reference: {self.reference}",
            f"size:      {W}x{H} (W x H){chans}, {self.n_pixels} pixels compared",
            f"max abs:   {self.max_abs:.6g}",
            f"mean abs:  {self.mean_abs:.6g}",
            f"rmse:      {self.rmse:.6g}",
            f"psnr:      {self.psnr:.2f} dB (peak 1)",
            f"p99/p99.9: {self.p99:.6g} / {self.p999:.6g}",
            f"beyond {self.tolerance:.3g}: {self.n_beyond} pixels, fraction {self.frac_beyond:.6g}{allow}",
        ]
        if self.n_nan_mismatch:
            lines.append(f"NaN/inf on one side only: {self.n_nan_mismatch} pixels")
        if self.worst:
            lines.append("worst pixels (row, col): candidate, reference, |diff|")
            for w in self.worst:
                ch = "" if w.channel is None else f" ch {w.channel}"
                lines.append(f"  ({w.row:4d}, {w.col:4d}){ch}: {w.cand:.9g}, {w.ref:.9g}, {w.diff:.3g}")
        if self.heatmap:
            lines.append(f"heat map:  {self.heatmap}")
        lines.append(f"result:    {verdict}")
        return "\n".join(lines)


def _check_tolerance(tolerance, max_fraction):
    for name, v in (("tolerance", tolerance), ("max_fraction", max_fraction)):
        if isinstance(v, bool):
            raise InputError(f"{name} must be a number, got {v!r}")
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise InputError(f"{name} must be a number, got {v!r}") from None
        if not math.isfinite(fv) or fv < 0:
            raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    if float(max_fraction) > 1:
        raise InputError(f"max_fraction must lie in [0, 1], got {max_fraction!r}")
    return float(tolerance), float(max_fraction)


def _errors(c: np.ndarray, r: np.ndarray):
    """Per-value errors: 0 where equal (NaN == NaN), inf where only one side is finite."""
    with np.errstate(invalid="ignore", over="ignore"):
        same = (c == r) | (np.isnan(c) & np.isnan(r))
        e = np.abs(c - r)
    e = np.where(same, 0.0, e)
    mismatch = ~same & ~np.isfinite(e)
    e[mismatch] = np.inf
    return e, mismatch


def heatmap_image(err: np.ndarray, tolerance: float, mask: np.ndarray | None = None) -> np.ndarray:
    """The heat map of per-pixel errors, ``(H, W, 3)`` uint8.

    Black: equal. Within tolerance: a log ramp from dark blue (``1e-4 *
    tolerance`` and below) through cyan and green to yellow (``tolerance``);
    beyond tolerance: red; NaN/inf on one side only: magenta; masked out: grey.
    With ``tolerance == 0`` every nonzero error is red.
    """
    H, W = err.shape
    out = np.zeros((H, W, 3))
    nz = err > 0
    fin = np.isfinite(err)
    if tolerance > 0:
        with np.errstate(divide="ignore"):
            t = np.clip((np.log10(np.where(nz & fin, err, tolerance)) - math.log10(tolerance) + 4) / 4, 0, 1)
        # dark blue (0, 0, .35) -> cyan (0, .8, .8) -> green (0, .8, 0) -> yellow (1, 1, 0)
        keys = np.array([[0.0, 0.0, 0.35], [0.0, 0.8, 0.8], [0.0, 0.8, 0.0], [1.0, 1.0, 0.0]])
        pos = t * 3
        i = np.minimum(pos.astype(int), 2)
        f = (pos - i)[..., None]
        ramp = keys[i] * (1 - f) + keys[i + 1] * f
        inside = nz & fin & (err <= tolerance)
        out[inside] = ramp[inside]
    out[nz & fin & (err > tolerance)] = (1.0, 0.0, 0.0)
    out[~fin] = (1.0, 0.0, 1.0)
    if mask is not None:
        out[~mask] = (0.5, 0.5, 0.5)
    return np.rint(out * 255).astype(np.uint8)


def _name(src, default):
    if isinstance(src, (str, os.PathLike)):
        return os.fspath(src)
    if isinstance(src, tuple):
        return f"{os.fspath(src[0])}:{src[1]}"
    return default


def compare(candidate, reference, *, tolerance: float = 1e-3, max_fraction: float = 0.0, mask=None,
            heatmap=None, worst: int = 10, candidate_name: str | None = None,
            reference_name: str | None = None) -> CompareReport:
    """Compare a candidate image with a reference (accessibility images: docs/conventions.md).

    Tolerances, and what differs legitimately between a float32 port and the
    float64 reference: docs/tolerances.md; procedure: docs/porting.md.

    Parameters
    ----------
    candidate, reference : array_like or file spec
        ``(H, W)`` or ``(H, W, C)`` arrays, or files read by :func:`load_image`
        (EXR, PNG, TIFF; ``FILE:CHANNEL``). Same shape required.
    tolerance : float
        Largest acceptable absolute error of a pixel (default ``1e-3``).
    max_fraction : float
        Largest acceptable fraction of pixels beyond ``tolerance`` (default 0).
    mask : (H, W) array_like or file spec, optional
        Nonzero / True where pixels are compared.
    heatmap : str or os.PathLike, optional
        Write the difference heat map (:func:`heatmap_image`) as an RGB PNG,
        atomically (:func:`hbao_ref.io.write_png`).
    worst : int
        How many of the worst pixels to list (those with a nonzero error,
        largest first, ties in row-major order).

    Returns
    -------
    CompareReport

    Raises
    ------
    InputError
        Missing or unreadable files, shape mismatch, bad parameters.
    """
    tol, frac_allowed = _check_tolerance(tolerance, max_fraction)
    if isinstance(worst, bool) or not isinstance(worst, (int, np.integer)) or worst < 0:
        raise InputError(f"worst must be an integer >= 0, got {worst!r}")
    c = load_image(candidate, what="candidate")
    r = load_image(reference, what="reference")
    if c.ndim == 3 and c.shape[2] == 1:
        c = c[..., 0]
    if r.ndim == 3 and r.shape[2] == 1:
        r = r[..., 0]
    if c.shape != r.shape:
        raise InputError(f"candidate and reference differ in shape: {c.shape} vs {r.shape} (rows, cols[, channels])")
    m = _load_mask(mask, c.shape)
    e, mism = _errors(c, r)
    pix = e if e.ndim == 2 else np.max(e, axis=-1)
    pix_mism = mism if mism.ndim == 2 else np.any(mism, axis=-1)
    sel = np.ones(pix.shape, bool) if m is None else m
    n = int(np.count_nonzero(sel))
    vals = pix[sel]
    allv = e[sel].ravel()
    finite = allv[np.isfinite(allv)]
    if n:
        max_abs = float(np.max(vals))
        fin_pix = vals[np.isfinite(vals)]
        mean_abs = float(np.mean(finite)) if finite.size else math.nan
        mse = float(np.mean(finite * finite)) if finite.size else math.nan
        p99 = float(np.percentile(fin_pix, 99)) if fin_pix.size else math.nan
        p999 = float(np.percentile(fin_pix, 99.9)) if fin_pix.size else math.nan
        beyond = int(np.count_nonzero(vals > tol))
    else:
        max_abs = mean_abs = mse = p99 = p999 = 0.0
        beyond = 0
    rmse = math.sqrt(mse) if math.isfinite(mse) else math.nan
    psnr = math.inf if mse == 0 else (10 * math.log10(1 / mse) if math.isfinite(mse) else math.nan)
    worst_list = []
    if worst:
        flat = np.where(sel, pix, -1.0).ravel()
        order = np.argsort(-flat, kind="stable")[:worst]
        for f in order:
            if not flat[f] > 0:
                break
            i, j = divmod(int(f), pix.shape[1])
            if e.ndim == 3:
                ch = int(np.argmax(e[i, j]))
                worst_list.append(Worst(i, j, float(c[i, j, ch]), float(r[i, j, ch]), float(e[i, j, ch]), ch))
            else:
                worst_list.append(Worst(i, j, float(c[i, j]), float(r[i, j]), float(e[i, j])))
    hm = None
    if heatmap is not None:
        write_png(heatmap, heatmap_image(pix, tol, m))
        hm = os.fspath(heatmap)
    return CompareReport(
        shape=tuple(c.shape), tolerance=tol, max_fraction=frac_allowed, n_pixels=n, n_beyond=beyond,
        n_nan_mismatch=int(np.count_nonzero(pix_mism & sel)), max_abs=max_abs, mean_abs=mean_abs, rmse=rmse,
        psnr=psnr, p99=p99, p999=p999, frac_beyond=(beyond / n if n else 0.0), worst=worst_list,
        candidate=candidate_name or _name(candidate, "candidate (array)"),
        reference=reference_name or _name(reference, "reference (array)"), heatmap=hm,
    )


# =============================================================================================
# Recomputing the reference
# =============================================================================================


def _load_params(src, cls, what):
    if src is None or isinstance(src, cls):
        return src
    if isinstance(src, Mapping):
        try:
            return cls.from_dict(dict(src))
        except ValueError as e:
            raise InputError(f"{what}: {e}") from None
    p = Path(os.fspath(src))
    d = read_json(p, what=what)  # any failure of the file itself: InputError naming it
    try:
        return cls.from_dict(d) if isinstance(d, dict) else cls.from_json(json.dumps(d))
    except (ValueError, TypeError) as e:
        raise InputError(f"{what} '{p}': {e}") from None


@dataclass(frozen=True)
class Recompute:
    """Inputs and parameters from which the reference is recomputed (float64, ``render``).

    Attributes
    ----------
    depth : str or os.PathLike
        Depth spec ``FILE[:CHANNEL]`` (:func:`hbao_ref.io.read_depth`).
    camera : str or os.PathLike
        Camera JSON (``docs/io.md``).
    params : str, os.PathLike, mapping, HBAOParams or None
        HBAOParams JSON file (or object); ``None``: ``HBAOParams()``.
    normals : str or os.PathLike, optional
        Normals spec; ``None``: reconstructed from depth.
    blur : str, os.PathLike, mapping, BlurParams or None
        BlurParams JSON file (or object); ``None``: no blur.
    resolution : {"full", "half"}
    depth_encoding, normal_encoding : str
        As for :func:`hbao_ref.io.read_depth` / :func:`hbao_ref.io.read_normals`.
    noise : str or os.PathLike, optional
        A noise EXR (channels ``R`` rotation, ``G`` jitter), checked to equal
        the texture the parameters give (``render`` takes no other noise).
    """

    depth: object
    camera: object
    params: object = None
    normals: object = None
    blur: object = None
    resolution: str = "full"
    depth_encoding: str = "linear"
    normal_encoding: str = "eye_gl"
    noise: object = None

    @classmethod
    def from_case(cls, directory) -> "Recompute":
        """A golden case directory (``data/golden/<case>/``, ``docs/stages.md``): ``depth.exr``,
        ``camera.json``, ``params.json``, optional ``normals.exr``, ``blur.json``, ``noise.exr`` and
        ``case.json`` (``resolution``)."""
        d = Path(os.fspath(directory))
        if not d.is_dir():
            raise InputError(f"case directory '{d}': no such directory")
        for f in ("depth.exr", "camera.json", "params.json"):
            if not (d / f).is_file():
                raise InputError(f"case directory '{d}': missing {f}")
        resolution = "full"
        if (d / "case.json").is_file():
            case = read_json(d / "case.json", what=f"case directory '{d}':")
            resolution = case.get("resolution", "full") if isinstance(case, dict) else "full"
        opt = lambda f: d / f if (d / f).is_file() else None  # noqa: E731
        return cls(depth=d / "depth.exr", camera=d / "camera.json", params=d / "params.json",
                   normals=opt("normals.exr"), blur=opt("blur.json"), resolution=resolution,
                   noise=opt("noise.exr"))

    def describe(self) -> str:
        parts = [f"depth {os.fspath(self.depth)}", f"camera {os.fspath(self.camera)}"]
        if self.params is not None:
            parts.append(f"params {self.params if not isinstance(self.params, (str, os.PathLike)) else os.fspath(self.params)}")
        parts.append("normals " + (os.fspath(self.normals) if self.normals is not None else "reconstructed"))
        parts.append("blur " + (os.fspath(self.blur) if isinstance(self.blur, (str, os.PathLike)) else
                                ("none" if self.blur is None else "given")))
        parts.append(f"{self.resolution} resolution")
        return "recomputed (" + ", ".join(parts) + ")"

    def stages(self, *, workers: int | None = None) -> dict:
        """``render(..., return_stages=True)`` of these inputs in float64: every stage, ``docs/stages.md``."""
        from .io import load_camera, read_depth, read_normals
        from .noise import noise_texture
        from .params import BlurParams, HBAOParams
        from .pipeline import RESOLUTIONS, render

        if self.resolution not in RESOLUTIONS:
            raise InputError(f"resolution must be one of {', '.join(RESOLUTIONS)}, got {self.resolution!r}")
        cf = load_camera(self.camera)
        cam = cf.camera
        params = _load_params(self.params, HBAOParams, "params") or HBAOParams()
        blur = _load_params(self.blur, BlurParams, "blur")
        depth = read_depth(self.depth, camera=cam, encoding=self.depth_encoding, **(
            cf.depth_kwargs() if self.depth_encoding not in ("linear", "ray") else {}))
        normals = None
        if self.normals is not None:
            normals = read_normals(self.normals, depth=depth, camera=cam, encoding=self.normal_encoding,
                                   camera_to_world=cf.camera_to_world)
        if self.noise is not None:
            chans = read_exr(self.noise)
            if "R" not in chans or "G" not in chans:
                raise InputError(f"noise '{os.fspath(self.noise)}': expected channels R (rotation) and G (jitter)")
            given = np.stack([chans["R"], chans["G"]], axis=-1).astype(np.float64)
            want = np.zeros((1, 1, 2)) if params.noise == "none" else noise_texture(size=params.noise_size, seed=params.seed)
            if given.shape != want.shape or not np.array_equal(given, want):
                raise InputError(f"noise '{os.fspath(self.noise)}' is not the texture of the parameters "
                                 f"(noise={params.noise!r}, noise_size={params.noise_size}, seed={params.seed})")
        try:
            _ao, st = render(depth, cam, params, normals=normals, blur=blur, resolution=self.resolution,
                             dtype=np.float64, workers=workers, return_stages=True)
        except InputError:
            raise
        except ValueError as e:
            raise InputError(f"cannot recompute the reference: {e}") from None
        return st


def _as_recompute(recompute) -> Recompute:
    if isinstance(recompute, Recompute):
        return recompute
    if isinstance(recompute, Mapping):
        try:
            return Recompute(**recompute)
        except TypeError as e:
            raise InputError(f"recompute: {e}") from None
    if isinstance(recompute, (str, os.PathLike)):
        return Recompute.from_case(recompute)
    raise InputError(f"recompute must be a case directory, a Recompute or a mapping, got {type(recompute).__name__}")


def compare_files(candidate_path, reference_path=None, *, recompute=None, output: str = "blurred_ao",
                  workers: int | None = None, **kwargs) -> CompareReport:
    """Compare a candidate file with a reference file, or with a reference recomputed from inputs.

    Parameters
    ----------
    candidate_path : file spec
        The port's output (:func:`load_image`).
    reference_path : file spec, optional
        The reference image (e.g. ``data/golden/<case>/stages/blurred_ao.exr``,
        read exactly in float64).
    recompute : case directory, Recompute or mapping, optional
        Instead of ``reference_path``: the inputs and parameters
        (:class:`Recompute`, or a golden case directory for
        :meth:`Recompute.from_case`). The reference is the stage ``output`` of
        ``render(..., return_stages=True)`` in float64.
    output : str
        Which stage to compare with when recomputing (``docs/stages.md``):
        ``"blurred_ao"`` (default: the final image), ``"raw_ao"``, or any
        other stage (``"wao"`` against a ``k00..`` EXR, ...).
    **kwargs
        ``tolerance``, ``max_fraction``, ``mask``, ``heatmap``, ``worst`` of :func:`compare`.
    """
    if (reference_path is None) == (recompute is None):
        raise InputError("give either a reference file or recompute inputs, not both or neither")
    if reference_path is not None:
        return compare(candidate_path, reference_path, **kwargs)
    rc = _as_recompute(recompute)
    st = rc.stages(workers=workers)
    if output not in st or st[output] is None:
        have = ", ".join(k for k, v in st.items() if v is not None)
        raise InputError(f"no stage {output!r} to compare with (have {have})")
    return compare(candidate_path, st[output], reference_name=f"{rc.describe()}, stage {output}", **kwargs)


# =============================================================================================
# Stage dumps
# =============================================================================================


@dataclass(frozen=True)
class StagesReport:
    """Stage-by-stage comparison of two dumps; ``first_failure`` is the first stage (in the
    algorithm's order) beyond tolerance, ``missing`` the reference stages the candidate lacks."""

    reports: dict
    first_failure: str | None
    missing: list

    @property
    def passed(self) -> bool:
        return self.first_failure is None and not self.missing

    @property
    def exit_code(self) -> int:
        return EXIT_PASS if self.passed else EXIT_FAIL

    def format(self) -> str:
        lines = [f"{'stage':<13} {'max abs':>12} {'rmse':>12} {'frac beyond':>12}  result"]
        for name, r in self.reports.items():
            lines.append(f"{name:<13} {r.max_abs:12.4g} {r.rmse:12.4g} {r.frac_beyond:12.4g}  "
                         f"{'PASS' if r.passed else 'FAIL'}")
        for name in self.missing:
            lines.append(f"{name:<13} {'(missing in the candidate)':>38}  FAIL")
        if self.first_failure:
            lines.append(f"first stage that departs: {self.first_failure}")
            r = self.reports[self.first_failure]
            lines += ["  " + s for s in r.format().splitlines() if s.startswith(("  (", "worst"))]
        lines.append(f"result: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)


def compare_stages(candidate_dir, reference_dir, *, tolerance: float = 1e-3, max_fraction: float = 0.0,
                   tolerances: Mapping[str, float] | None = None, worst: int = 5) -> StagesReport:
    """Compare two stage dumps (``write_stages`` directories) stage by stage.

    Stages are visited in the order of the algorithm (:data:`STAGE_ORDER`,
    then any others); stages only the candidate has are ignored.
    ``tolerances`` overrides ``tolerance`` per stage (``steps`` compares
    exactly by default; ``radius_px`` is in pixels).
    """
    ref = read_stages(reference_dir)
    cand = read_stages(candidate_dir)
    per = {"steps": 0.0}
    per.update(tolerances or {})
    names = [n for n in STAGE_ORDER if n in ref] + [n for n in ref if n not in STAGE_ORDER]
    reports, missing, first = {}, [], None
    for n in names:
        if ref[n] is None:
            continue
        if cand.get(n) is None:
            missing.append(n)
            continue
        rep = compare(cand[n], ref[n], tolerance=per.get(n, tolerance), max_fraction=max_fraction, worst=worst,
                      candidate_name=f"{os.fspath(candidate_dir)}/{n}", reference_name=f"{os.fspath(reference_dir)}/{n}")
        reports[n] = rep
        if first is None and not rep.passed:
            first = n
    return StagesReport(reports, first, missing)


# =============================================================================================
# Command line
# =============================================================================================


def add_compare_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``hbao-ref compare`` to ``parser`` (a sub-command parser)."""
    parser.add_argument("candidate", metavar="CANDIDATE",
                        help="the port's output: EXR (FILE:CHANNEL allowed), PNG or TIFF; or a stage-dump directory")
    parser.add_argument("reference", metavar="REFERENCE", nargs="?",
                        help="the reference image (or stage-dump directory); omit with --recompute/--depth")
    g = parser.add_argument_group("pass rule")
    g.add_argument("--tolerance", type=float, default=1e-3, metavar="T",
                   help="largest acceptable absolute error per pixel (default 1e-3; docs/tolerances.md)")
    g.add_argument("--max-fraction", type=float, default=0.0, metavar="F",
                   help="fraction of pixels allowed beyond the tolerance (default 0)")
    g.add_argument("--mask", metavar="MASK", help="image, nonzero where pixels are compared")
    o = parser.add_argument_group("report")
    o.add_argument("--heatmap", metavar="OUT.png", help="write a difference heat map (PNG)")
    o.add_argument("--worst", type=int, default=10, metavar="K", help="list the K worst pixels (default 10)")
    o.add_argument("--json", metavar="OUT.json", dest="json_out", help="also write the report as JSON")
    o.add_argument("--quiet", action="store_true", help="print nothing; the exit status says it")
    r = parser.add_argument_group("recompute the reference instead of reading it")
    r.add_argument("--recompute", metavar="CASE_DIR",
                   help="a golden case directory (data/golden/<case>) holding inputs and parameters")
    r.add_argument("--depth", metavar="FILE[:CH]", help="linear depth (with --camera)")
    r.add_argument("--camera", metavar="CAMERA.json")
    r.add_argument("--normals", metavar="FILE[:CH]", help="eye-space normals (default: reconstructed)")
    r.add_argument("--params", metavar="PARAMS.json", help="HBAOParams JSON (default: defaults)")
    r.add_argument("--blur", metavar="BLUR.json", help="BlurParams JSON (default: no blur)")
    r.add_argument("--resolution", choices=("full", "half"), default=None, help="default full (a case: its own)")
    r.add_argument("--stage", default="blurred_ao", metavar="NAME",
                   help="stage compared with (docs/stages.md; default blurred_ao, the final image; raw_ao: before blur)")


def _recompute_from_args(args):
    direct = [a for a in ("depth", "camera", "normals", "params", "blur") if getattr(args, a, None)]
    if args.recompute and direct:
        raise InputError(f"--recompute CASE_DIR cannot be combined with --{', --'.join(direct)}")
    if args.recompute:
        rc = Recompute.from_case(args.recompute)
        if args.resolution:
            rc = Recompute(**{**rc.__dict__, "resolution": args.resolution})
        return rc
    if direct:
        if not args.depth or not args.camera:
            raise InputError("recomputing needs at least --depth and --camera")
        return Recompute(depth=args.depth, camera=args.camera, params=args.params, normals=args.normals,
                         blur=args.blur, resolution=args.resolution or "full")
    return None


def _compare_inputs(args, rc) -> list[tuple[str, object]]:
    """``(option, path)`` of everything ``compare`` reads: no report may overwrite one of them."""
    out = [("CANDIDATE", args.candidate), ("REFERENCE", args.reference), ("--mask", args.mask),
           ("--recompute", args.recompute)]
    if rc is not None:
        out += [(f"--{k}", getattr(rc, k)) for k in ("depth", "camera", "normals", "params", "blur", "noise")]
    return [(opt, parse_spec(v)[0] if isinstance(v, str) else v) for opt, v in out
            if isinstance(v, (str, os.PathLike))]


def run_compare(args) -> int:
    """Run ``hbao-ref compare`` for parsed ``args``; returns the exit status (0 pass, 1 fail, 2 bad input).

    The reports (``--heatmap``, ``--json``) are the outputs of one transaction
    (:func:`hbao_ref.io.output_transaction`): validated first (neither may be an input or the
    other), written together, all or nothing.
    """
    try:
        with output_transaction() as tx:
            rep = _run_compare(args, tx)
    except (InputError, ValueError, OSError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"hbao-ref compare: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.quiet:
        print(rep.format())
    return rep.exit_code


def _run_compare(args, tx):
    rc = _recompute_from_args(args)
    for opt, path in _compare_inputs(args, rc):
        tx.add_input(path, what=opt)
    if args.heatmap:
        tx.output(args.heatmap, what="--heatmap")
    if args.json_out:
        tx.output(args.json_out, what="--json")
    if rc is not None and args.reference:
        raise InputError("give either REFERENCE or --recompute/--depth, not both")
    if rc is None and not args.reference:
        raise InputError("give a REFERENCE file, or --recompute CASE_DIR, or --depth/--camera/--params")
    cand_dir = Path(args.candidate).is_dir()
    if cand_dir:
        if rc is not None or not args.reference or not Path(args.reference).is_dir():
            raise InputError("a stage-dump directory is compared with another stage-dump directory")
        if not (Path(args.candidate) / INDEX_NAME).is_file():
            raise InputError(f"'{args.candidate}': not a stage dump (no {INDEX_NAME})")
        rep = compare_stages(args.candidate, args.reference, tolerance=args.tolerance,
                             max_fraction=args.max_fraction, worst=args.worst)
        if args.json_out:
            _write_json(args.json_out, {"stages": {k: v.to_dict() for k, v in rep.reports.items()},
                                        "missing": rep.missing, "first_failure": rep.first_failure,
                                        "passed": rep.passed, "exit_code": rep.exit_code})
    else:
        kw = dict(tolerance=args.tolerance, max_fraction=args.max_fraction, mask=args.mask,
                  heatmap=args.heatmap, worst=args.worst)
        if rc is not None:
            rep = compare_files(args.candidate, recompute=rc, output=args.stage, **kw)
        else:
            rep = compare_files(args.candidate, args.reference, **kw)
        if args.json_out:
            _write_json(args.json_out, rep.to_dict())
    return rep


def _write_json(path, obj):
    from .io import _atomic_write

    text = json.dumps(obj, indent=2) + "\n"

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    _atomic_write(path, write, "JSON report")
