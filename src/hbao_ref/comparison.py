"""Comparing a port's output with the reference: ``hbao_ref.comparison.compare`` and ``hbao-ref compare``.

* :func:`compare` takes two images (arrays or files) and returns a
  :class:`CompareReport`: max absolute error, mean absolute error, RMSE, PSNR
  (peak 1), the 99th and 99.9th percentiles of the error, the fraction of
  pixels beyond the tolerance and the worst pixels (darker or brighter), over
  the foreground when it is known and over all pixels; it can write a signed
  heat-map PNG with a legend (blue: port darker, red: port brighter).
* :func:`compare_files` is the same for files, or against a reference
  recomputed from inputs and parameters (:class:`Recompute`, e.g. a golden
  case directory of ``data/golden/``); it decides the foreground from the
  depth, or from the stage dump a reference file lies in.
* :func:`compare_stages` compares two stage-dump directories
  (``docs/stages.md``) stage by stage, in the order of the algorithm, each by
  its rule of :data:`STAGE_RULES` (the table of ``docs/tolerances.md``), and
  names the first stage where the candidate departs at values that change
  the AO.
* :func:`add_compare_arguments` / :func:`run_compare` are the
  ``hbao-ref compare`` sub-command (exit status 0 within tolerance, 1 beyond,
  2 on bad input).

Pass rule: a comparison passes when the fraction of judged pixels whose
error exceeds ``tolerance`` is at most ``max_fraction`` (default 0: every
pixel within ``tolerance``). The error of a pixel is ``|candidate - reference|``
(the largest over channels for multi-channel images); two NaNs, or two equal
infinities, are equal (stage dumps hold NaN at background); a NaN or infinity
on one side only is an infinite error. Which tolerances suit a float32 port is
explained, with measurements, in ``docs/tolerances.md``. Nothing to compare
(an empty mask or foreground, an empty stage dump, no stage in common) is bad
input (:class:`hbao_ref.io.InputError`; exit 2).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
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
    "StageRule",
    "STAGE_RULES",
    "stage_rules_markdown",
    "load_image",
    "compare",
    "compare_files",
    "compare_stages",
    "heatmap_image",
    "heatmap_with_legend",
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
    if m.ndim == 3 and tuple(m.shape) == tuple(shape):
        return m  # per value (e.g. one flag per direction of a per-direction stage)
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
    #: which pixels the metrics above (and the pass rule) cover: "foreground" (the reference's geometry, see
    #: :func:`compare`), "all" (asked for), or "all (foreground unknown)" (no depth or stage dump to tell it)
    region: str = "all"
    #: the same metrics over every compared pixel (the mask alone, background included); None when the
    #: region is already all pixels
    all_pixels: Mapping | None = None
    #: how a signed difference reads: "ao" (an accessibility image: lower is darker) or "value" (any other
    #: stage: lower / higher)
    sense: str = "ao"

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
            "region": self.region,
            "all_pixels": None if self.all_pixels is None else {k: _j(v) if isinstance(v, float) else v
                                                                for k, v in self.all_pixels.items()},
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
            f"size:      {W}x{H} (W x H){chans}, {self.n_pixels} pixels compared ({self.region})",
            f"max abs:   {self.max_abs:.6g}",
            f"mean abs:  {self.mean_abs:.6g}",
            f"rmse:      {self.rmse:.6g}",
            f"psnr:      {self.psnr:.2f} dB (peak 1)",
            f"p99/p99.9: {self.p99:.6g} / {self.p999:.6g}",
            f"beyond {self.tolerance:.3g}: {self.n_beyond} pixels, fraction {self.frac_beyond:.6g}{allow}",
        ]
        if self.n_nan_mismatch:
            lines.append(f"NaN/inf on one side only: {self.n_nan_mismatch} pixels")
        if self.all_pixels is not None:
            a = self.all_pixels
            lines.append(f"all pixels ({a['n_pixels']}, background included): max abs {a['max_abs']:.6g}, "
                         f"rmse {a['rmse']:.6g}, beyond {self.tolerance:.3g}: {a['n_beyond']} "
                         f"(fraction {a['frac_beyond']:.6g})")
        lo, hi = ("darker", "brighter") if self.sense == "ao" else ("lower", "higher")
        if self.worst:
            n_dark = sum(1 for w in self.worst if w.cand < w.ref)
            why = " (less accessible)" if self.sense == "ao" else ""
            lines.append(f"worst pixels: {n_dark} of {len(self.worst)} {lo} in the candidate{why}")
        if self.worst:
            lines.append("worst pixels (row, col): candidate, reference, |diff|")
            for w in self.worst:
                ch = "" if w.channel is None else f" ch {w.channel}"
                side = "" if not (math.isfinite(w.cand) and math.isfinite(w.ref)) else (
                    f" {lo}" if w.cand < w.ref else f" {hi}")
                lines.append(f"  ({w.row:4d}, {w.col:4d}){ch}: {w.cand:.9g}, {w.ref:.9g}, {w.diff:.3g}{side}")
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


#: The signed heat map's colours (a diverging blue-red map after ColorBrewer's RdBu): blue where the port is
#: darker (candidate < reference: less accessible), red where it is brighter.
HEAT_EQUAL = (247, 247, 247)
HEAT_DARKER = ((209, 229, 240), (67, 147, 195), (33, 102, 172), (5, 48, 97))  # light, at T, just beyond, 100 T
HEAT_BRIGHTER = ((253, 219, 199), (214, 96, 77), (178, 24, 43), (103, 0, 31))
HEAT_NAN = (0, 0, 0)  # NaN/inf on one side only
HEAT_EXCLUDED = (128, 128, 128)  # not compared (mask, or background when comparing the foreground)
LEGEND_ROWS = 56


def _heat_colour(d: np.ndarray, tolerance: float) -> np.ndarray:
    """Colours (float RGB 0-255) of finite signed differences ``d = candidate - reference``.

    ``0 < |d| <= T``: log ramp from light (``1e-4 T`` and below) to mid colour (``T``); ``|d| > T``: a
    darker ramp from ``T`` to ``100 T`` and beyond. With ``T == 0`` every nonzero difference is darkest.
    """
    ad = np.abs(d)
    out = np.empty(d.shape + (3,))
    out[...] = HEAT_EQUAL
    for sign, keys in ((-1, HEAT_DARKER), (1, HEAT_BRIGHTER)):
        k = np.asarray(keys, float)
        side = (np.sign(d) == sign) & (ad > 0)
        if tolerance > 0:
            with np.errstate(divide="ignore"):
                lg = np.log10(np.where(side, ad, tolerance) / tolerance)
            t_in = np.clip((lg + 4) / 4, 0, 1)[..., None]
            t_out = np.clip(lg / 2, 0, 1)[..., None]
            inside = side & (ad <= tolerance)
            beyond = side & (ad > tolerance)
            out[inside] = (k[0] * (1 - t_in) + k[1] * t_in)[inside]
            out[beyond] = (k[2] * (1 - t_out) + k[3] * t_out)[beyond]
        else:
            out[side] = k[3]
    return out


def heatmap_image(diff: np.ndarray, tolerance: float, mask: np.ndarray | None = None) -> np.ndarray:
    """The signed heat map of per-pixel differences ``candidate - reference``, ``(H, W, 3)`` uint8.

    A diverging map (:data:`HEAT_DARKER`, :data:`HEAT_BRIGHTER`): near-white where equal; **blue where the
    port is darker** (candidate < reference, less accessible), **red where it is brighter**. Within
    tolerance ``T`` the colour runs on a log scale from light (``1e-4 T``) to mid (``T``); beyond ``T`` it
    darkens further up to ``100 T``. Black: NaN/inf on one side only; grey: not compared (``mask`` False).
    Without a legend; :func:`heatmap_with_legend` adds one.
    """
    d = np.asarray(diff, float)
    fin = np.isfinite(d)
    out = _heat_colour(np.where(fin, d, 0.0), tolerance)
    out[~fin] = HEAT_NAN
    if mask is not None:
        out[~mask] = HEAT_EXCLUDED
    return np.rint(out).astype(np.uint8)


def _legend_bar(width: int, tolerance: float) -> np.ndarray:
    """Signed differences along a colour bar: ``-100 T`` at the left, ``0`` centred, ``+100 T`` at the right;
    the inner two thirds of each half run over ``1e-4 T .. T`` (log), the outer third over ``T .. 100 T``."""
    u = (np.arange(width) + 0.5) / width * 2 - 1  # -1 .. 1
    au = np.abs(u)
    T = tolerance if tolerance > 0 else 1.0
    lg = np.where(au <= 2 / 3, au / (2 / 3) * 4 - 4, (au - 2 / 3) / (1 / 3) * 2)  # log10(|d| / T)
    d = np.sign(u) * T * 10.0 ** lg
    d[np.abs(u) < 1.0 / width] = 0.0
    return d


def heatmap_with_legend(diff: np.ndarray, tolerance: float, mask: np.ndarray | None = None) -> np.ndarray:
    """:func:`heatmap_image` with a legend strip below it, ``(H + LEGEND_ROWS, max(W, 360), 3)`` uint8.

    The map sits at the top left, pixel for pixel (row ``i``, column ``j`` of the image is pixel ``(i, j)``);
    the strip holds the colour bar from ``-100 T`` (port darker) to ``+100 T`` (port brighter) with its
    scale, and says which colour means "port darker".
    """
    from PIL import Image, ImageDraw

    hm = heatmap_image(diff, tolerance, mask)
    H, W = hm.shape[:2]
    CW = max(W, 360)
    canvas = np.full((H + LEGEND_ROWS, CW, 3), 255, np.uint8)
    canvas[:H, :W] = hm
    bar_w = CW - 20
    bar = heatmap_image(_legend_bar(bar_w, tolerance), tolerance)
    y0 = H + 16
    canvas[y0:y0 + 10, 10:10 + bar_w] = bar[None, :, :]
    img = Image.fromarray(canvas)
    draw = ImageDraw.Draw(img)
    T = f"{tolerance:.3g}"
    draw.text((10, H + 3), "blue: port DARKER (cand < ref)   red: port BRIGHTER", fill=(0, 0, 0))
    for frac, label in ((0.0, f"-{tolerance * 100:.3g}"), (1 / 6, f"-{T}"), (0.5, "0"), (5 / 6, f"+{T}"),
                        (1.0, f"+{tolerance * 100:.3g}")):
        x = 10 + int(frac * (bar_w - 1))
        canvas_x = min(max(x - 3 * len(label), 0), CW - 6 * len(label))
        draw.line([(x, y0 + 10), (x, y0 + 13)], fill=(0, 0, 0))
        draw.text((canvas_x, y0 + 14), label, fill=(0, 0, 0))
    draw.text((10, y0 + 27), f"|diff| log scale; tolerance T={T}; grey: not compared; black: NaN one side",
              fill=(0, 0, 0))
    return np.asarray(img)


def _name(src, default):
    if isinstance(src, (str, os.PathLike)):
        return os.fspath(src)
    if isinstance(src, tuple):
        return f"{os.fspath(src[0])}:{src[1]}"
    return default


def _metrics(e: np.ndarray, pix: np.ndarray, sel: np.ndarray, tol: float) -> dict:
    """The metrics of the per-value errors ``e`` over the selected pixels (``sel``, (H, W) or per value)."""
    psel = sel if sel.ndim == 2 else np.any(sel, axis=-1)
    n = int(np.count_nonzero(psel))
    vals = pix[psel]
    allv = (e[sel] if sel.shape == e.shape else e[psel]).ravel()
    finite = allv[np.isfinite(allv)]
    fin_pix = vals[np.isfinite(vals)]
    if not n:
        return dict(n_pixels=0, n_beyond=0, max_abs=0.0, mean_abs=0.0, rmse=0.0, psnr=math.inf, p99=0.0, p999=0.0,
                    frac_beyond=0.0)
    mse = float(np.mean(finite * finite)) if finite.size else math.nan
    beyond = int(np.count_nonzero(vals > tol))
    return dict(
        n_pixels=n, n_beyond=beyond, max_abs=float(np.max(vals)),
        mean_abs=float(np.mean(finite)) if finite.size else math.nan,
        rmse=math.sqrt(mse) if math.isfinite(mse) else math.nan,
        psnr=math.inf if mse == 0 else (10 * math.log10(1 / mse) if math.isfinite(mse) else math.nan),
        p99=float(np.percentile(fin_pix, 99)) if fin_pix.size else math.nan,
        p999=float(np.percentile(fin_pix, 99.9)) if fin_pix.size else math.nan,
        frac_beyond=beyond / n,
    )


def compare(candidate, reference, *, tolerance: float = 1e-3, max_fraction: float = 0.0, mask=None,
            foreground=None, region: str = "foreground", heatmap=None, worst: int = 10,
            candidate_name: str | None = None, reference_name: str | None = None) -> CompareReport:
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
    mask : (H, W) or (H, W, C) array_like or file spec, optional
        Nonzero / True where pixels (or, ``(H, W, C)``, single values) are
        compared at all.
    foreground : (H, W) array_like of bool, optional
        True where the reference has geometry (the background never occludes
        and holds exactly 1 on both sides, so it would only dilute the
        metrics). :func:`compare_files` and :func:`compare_stages` pass it from
        the depth or the stage dump. ``None``: unknown, every pixel counts.
    region : {"foreground", "all"}
        Which pixels the metrics and the pass rule cover: ``"foreground"``
        (default: ``mask & foreground``; all pixels when ``foreground`` is
        None) or ``"all"`` (the mask alone). The report gives the metrics over
        all pixels too (:attr:`CompareReport.all_pixels`).
    heatmap : str or os.PathLike, optional
        Write the signed difference heat map with its legend
        (:func:`heatmap_with_legend`) as an RGB PNG, atomically
        (:func:`hbao_ref.io.write_png`). Pixels outside the region are grey.
    worst : int
        How many of the worst pixels to list (those with a nonzero error,
        largest first, ties in row-major order).

    Returns
    -------
    CompareReport

    Raises
    ------
    InputError
        Missing or unreadable files, shape mismatch, bad parameters, or
        nothing to compare (the mask, or the foreground, selects no pixel).
    """
    tol, frac_allowed = _check_tolerance(tolerance, max_fraction)
    if isinstance(worst, bool) or not isinstance(worst, (int, np.integer)) or worst < 0:
        raise InputError(f"worst must be an integer >= 0, got {worst!r}")
    if region not in ("foreground", "all"):
        raise InputError(f"region must be 'foreground' or 'all', got {region!r}")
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
    if m is not None and m.ndim == 3:
        e = np.where(m, e, 0.0)  # values not compared count as equal
        mism = mism & m
        m = np.any(m, axis=-1)
    pix = e if e.ndim == 2 else np.max(e, axis=-1)
    pix_mism = mism if mism.ndim == 2 else np.any(mism, axis=-1)
    all_sel = np.ones(pix.shape, bool) if m is None else m
    if not all_sel.any():
        raise InputError("nothing to compare: the mask selects no pixel")
    fg = None
    if foreground is not None:
        fg = np.asarray(foreground, bool)
        if fg.shape != pix.shape:
            raise InputError(f"foreground is {fg.shape} but the images are {pix.shape} (rows, cols)")
    if region == "foreground" and fg is not None:
        sel = all_sel & fg
        if not sel.any():
            raise InputError("nothing to compare: no foreground pixel (the reference is all background "
                             "where the mask selects); compare all pixels with region='all' / --all-pixels")
        region_name = "foreground"
    else:
        sel = all_sel
        region_name = "all" if region == "all" else "all (foreground unknown)"
    met = _metrics(e, pix, sel, tol)
    all_met = None
    if region_name == "foreground":
        all_met = _metrics(e, pix, all_sel, tol)
        all_met["n_nan_mismatch"] = int(np.count_nonzero(pix_mism & all_sel))
    n, beyond = met["n_pixels"], met["n_beyond"]
    # the signed difference at each pixel's worst channel
    if e.ndim == 3:
        ch_idx = np.argmax(e, axis=-1)[..., None]
        with np.errstate(invalid="ignore"):
            signed = np.take_along_axis(c, ch_idx, -1)[..., 0] - np.take_along_axis(r, ch_idx, -1)[..., 0]
    else:
        with np.errstate(invalid="ignore"):
            signed = c - r
    signed = np.where(pix == 0, 0.0, np.where(np.isfinite(pix), signed, np.nan))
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
        write_png(heatmap, heatmap_with_legend(signed, tol, sel))
        hm = os.fspath(heatmap)
    return CompareReport(
        shape=tuple(c.shape), tolerance=tol, max_fraction=frac_allowed, n_pixels=n, n_beyond=beyond,
        n_nan_mismatch=int(np.count_nonzero(pix_mism & sel)), max_abs=met["max_abs"], mean_abs=met["mean_abs"],
        rmse=met["rmse"], psnr=met["psnr"], p99=met["p99"], p999=met["p999"], frac_beyond=met["frac_beyond"],
        worst=worst_list, candidate=candidate_name or _name(candidate, "candidate (array)"),
        reference=reference_name or _name(reference, "reference (array)"), heatmap=hm,
        region=region_name, all_pixels=all_met,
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

    def stages(self, *, workers: int | None = None, with_foreground: bool = False):
        """``render(..., return_stages=True)`` of these inputs in float64: every stage, ``docs/stages.md``.

        With ``with_foreground``: ``(stages, foreground)``, the full-resolution foreground (depth finite,
        ``> 0`` and ``< background_depth``: docs/conventions.md)."""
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
        if with_foreground:
            d = np.asarray(depth, np.float64)
            with np.errstate(invalid="ignore"):
                fg_full = np.isfinite(d) & (d > 0) & (d < params.background_depth)
            return st, fg_full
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
        if kwargs.get("foreground") is None:
            kwargs["foreground"] = _dump_foreground(reference_path)
        return compare(candidate_path, reference_path, **kwargs)
    rc = _as_recompute(recompute)
    st, fg_full = rc.stages(workers=workers, with_foreground=True)
    if output not in st or st[output] is None:
        have = ", ".join(k for k, v in st.items() if v is not None)
        raise InputError(f"no stage {output!r} to compare with (have {have})")
    if kwargs.get("foreground") is None:
        kwargs["foreground"] = _foreground_for(st[output].shape, st, fg_full)
    return compare(candidate_path, st[output], reference_name=f"{rc.describe()}, stage {output}", **kwargs)


def _foreground_for(shape, stages: Mapping, full=None) -> np.ndarray | None:
    """The foreground at an image of ``shape``: the estimator's (``positions`` finite) when the shapes
    match, else the full-resolution one (``full``, from the depth) when that matches; else None."""
    pos = stages.get("positions")
    if pos is not None and pos.shape[:2] == tuple(shape[:2]):
        return np.isfinite(pos[..., 2])
    if full is not None and full.shape == tuple(shape[:2]):
        return full
    return None


def _dump_foreground(reference_path) -> np.ndarray | None:
    """The foreground of a reference file that lies in a stage dump (``docs/stages.md``): from the dump's
    ``positions`` when its size matches; None otherwise (a lone image does not say where the geometry is)."""
    if not isinstance(reference_path, (str, os.PathLike, tuple)):
        return None
    path, _choice = parse_spec(reference_path)
    d = path.parent
    if not (d / INDEX_NAME).is_file():
        return None
    try:
        from .stages_io import read_stage

        pos = read_stage(d, "positions")
    except InputError:
        return None
    if pos is None:
        return None
    try:
        shape = load_image(reference_path, what="reference").shape
    except InputError:
        return None
    return np.isfinite(pos[..., 2]) if pos.shape[:2] == shape[:2] else None


# =============================================================================================
# Stage dumps
# =============================================================================================


@dataclass(frozen=True)
class StageRule:
    """The pass rule of one stage in :func:`compare_stages` (one row of docs/tolerances.md's stage table).

    ``relative``: ``None`` (absolute errors), ``"depth"`` (errors divided by the reference's depth ``|Z|``,
    or by the value itself for a depth stage) or ``"self"`` (divided by ``|reference|``). ``counts``: which
    values can change the AO, and so count for the verdict: ``"foreground"`` (pixels with geometry),
    ``"marched"`` (pixels with ``steps > 0``), ``"rise"`` (directions of marched pixels where a sample
    raised the horizon: ``sin_h`` finite in the reference).
    """

    tolerance: float
    max_fraction: float
    relative: str | None
    counts: str
    why: str


#: Per-stage pass rules: the single source of the table in docs/tolerances.md (tests/test_compare.py checks
#: that the document shows exactly this table). Measured sizes of each effect: docs/tolerances.md.
STAGE_RULES: dict[str, StageRule] = {
    "depth_half": StageRule(1e-6, 0.0, "self", "foreground", "float32 rounding of the depth"),
    "normals_half": StageRule(1e-6, 0.0, None, "marched", "rounding of the given normals"),
    "positions": StageRule(1e-6, 0.0, "depth", "foreground", "float32 rounding of P: ~6e-8 relative"),
    "normals": StageRule(1e-4, 1e-3, None, "marched",
                         "cancellation in reconstructed normals, about 2^-24 fy; min_diff ties"),
    "radius_px": StageRule(1e-6, 0.0, "self", "foreground", "rounding"),
    "steps": StageRule(0.0, 1e-4, None, "foreground", "floor(R_px) flips near integers"),
    "rotation": StageRule(0.0, 0.0, None, "marched", "the noise texture is exact in float32"),
    "jitter": StageRule(0.0, 0.0, None, "marched", "the noise texture is exact in float32"),
    "sin_t": StageRule(1e-4, 1e-3, None, "rise", "rounding; snapping flips and ties"),
    "sin_h": StageRule(1e-4, 1e-3, None, "rise", "rounding; snapping flips and ties"),
    "a_max": StageRule(1e-4, 1e-3, None, "marched", "rounding; snapping flips"),
    "wao": StageRule(1e-4, 1e-3, None, "marched", "rounding; snapping flips"),
    "ao": StageRule(1e-3, 1e-3, None, "foreground", "a flip moves a pixel by up to 1/N"),
    "raw_ao": StageRule(1e-3, 1e-3, None, "foreground", "as ao"),
    "blurred_ao": StageRule(1e-3, 1e-3, None, "foreground", "the blur spreads flips: below ~1e-4"),
}

#: Stages whose value at a pixel feeds only that pixel's AO: their departure is named only where the AO
#: departs at the same pixel. (positions, depth_half and normals_half also feed the neighbours' samples.)
_PER_PIXEL = ("normals", "radius_px", "steps", "rotation", "jitter", "sin_t", "sin_h", "a_max", "wao", "ao",
              "raw_ao")


def stage_rules_markdown() -> str:
    """The stage table of docs/tolerances.md, generated from :data:`STAGE_RULES`."""
    rel = {None: "absolute", "depth": "relative to depth", "self": "relative"}
    cnt = {"foreground": "foreground pixels", "marched": "marched pixels (`steps > 0`)",
           "rise": "directions with a rise (`sin_h` finite)"}
    lines = ["| stage | tolerance | max fraction | errors | counts for the verdict | why |",
             "|---|---|---|---|---|---|"]
    for name, r in STAGE_RULES.items():
        lines.append(f"| `{name}` | `{r.tolerance:g}` | `{r.max_fraction:g}` | {rel[r.relative]} | "
                     f"{cnt[r.counts]} | {r.why} |")
    return "\n".join(lines)


@dataclass(frozen=True)
class StagesReport:
    """Stage-by-stage comparison of two dumps.

    ``first_failure`` is the first stage (in the algorithm's order) that departs where the AO depends on it
    (see :func:`compare_stages`); ``no_effect`` the stages beyond tolerance only where the AO does not
    change; ``missing`` the reference stages the candidate lacks (not compared, listed: a port need not
    dump every stage); ``skipped`` stages with no value that could change the AO (e.g. ``sin_h`` where no
    sample rose anywhere). Passes iff no stage departs where the AO depends on it."""

    reports: dict
    first_failure: str | None
    missing: list
    no_effect: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    all_values: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.first_failure is None

    @property
    def exit_code(self) -> int:
        return EXIT_PASS if self.passed else EXIT_FAIL

    def format(self) -> str:
        lines = [f"{'stage':<13} {'tol':>8} {'max abs':>12} {'rmse':>12} {'frac beyond':>12}  result"]
        for name, r in self.reports.items():
            res = "PASS" if r.passed else ("FAIL" if name not in self.no_effect else "differs, no AO effect")
            lines.append(f"{name:<13} {r.tolerance:8.2g} {r.max_abs:12.4g} {r.rmse:12.4g} {r.frac_beyond:12.4g}  "
                         f"{res}")
        for name in self.skipped:
            lines.append(f"{name:<13} {'(no value that changes the AO: not compared)':>48}")
        for name in self.missing:
            lines.append(f"{name:<13} {'(not in the candidate: not compared)':>48}")
        if self.first_failure:
            r = self.reports[self.first_failure]
            lines.append(f"first stage that departs: {self.first_failure} ({r.n_beyond} of {r.n_pixels} pixels "
                         f"beyond {r.tolerance:.3g})")
            lines += ["  " + s for s in r.format().splitlines() if s.startswith(("  (", "worst"))]
        lines.append(f"result: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"stages": {k: v.to_dict() for k, v in self.reports.items()}, "missing": self.missing,
                "no_effect": self.no_effect, "skipped": self.skipped, "first_failure": self.first_failure,
                "passed": self.passed, "exit_code": self.exit_code}


def _normals_unused(meta: Mapping) -> bool:
    """True when the reference dump's index says the normals cannot change the AO: ``tangent="direction"``
    with reconstructed normals (the SDK's normal mode takes its tangents from dPdu/dPdv, not the normal)."""
    params = meta.get("params") if isinstance(meta, Mapping) else None
    return (isinstance(params, Mapping) and params.get("tangent") == "direction"
            and meta.get("normals") == "reconstructed")


def _counts_mask(rule: StageRule, ref: Mapping, shape) -> np.ndarray | None:
    """Which values of a stage of ``shape`` can change the AO, from the reference dump; None: all."""
    H, W = shape[:2]
    pos, steps, sin_h = ref.get("positions"), ref.get("steps"), ref.get("sin_h")
    fg = np.isfinite(pos[..., 2]) if pos is not None and pos.shape[:2] == (H, W) else None
    marched = steps > 0 if steps is not None and steps.shape[:2] == (H, W) else fg
    m = {"foreground": fg, "marched": marched}.get(rule.counts)
    if rule.counts == "rise":
        m = marched
        if sin_h is not None and tuple(sin_h.shape) == tuple(shape):
            rise = np.isfinite(sin_h)
            return rise if m is None else rise & m[..., None]
    if m is None:
        return None
    if len(shape) == 3:
        m = np.broadcast_to(m[..., None], tuple(shape)).copy()
    return m


def _scaled(rule: StageRule, cand: np.ndarray, ref: np.ndarray):
    """Candidate and reference divided by the scale of a relative rule (:attr:`StageRule.relative`)."""
    if rule.relative is None:
        return cand, ref
    if rule.relative == "depth" and ref.ndim == 3 and ref.shape[2] == 3:
        scale = np.abs(ref[..., 2:3])
    else:
        scale = np.abs(ref)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        return cand / scale, ref / scale


def compare_stages(candidate_dir, reference_dir, *, tolerance: float | None = None,
                   max_fraction: float | None = None, tolerances: Mapping[str, float] | None = None,
                   worst: int = 5) -> StagesReport:
    """Compare two stage dumps (``write_stages`` directories) stage by stage.

    Stages are visited in the order of the algorithm (:data:`STAGE_ORDER`,
    then any others); stages only the candidate has are ignored. Each stage
    has its own pass rule (:data:`STAGE_RULES`, the table of
    docs/tolerances.md); ``tolerance`` / ``max_fraction`` replace the
    tolerance / fraction of every stage, ``tolerances`` single stages'.

    Only values that can change the AO count (:attr:`StageRule.counts`, from
    the reference dump: foreground, marched pixels, directions with a rise).
    A stage at the estimator's resolution that feeds only its own pixel
    (normals, ``radius_px``, ..., ``wao``) is named as the first that departs
    only if the AO (``ao``, else ``raw_ao``) also departs at one of the
    pixels where it does; otherwise it is listed in ``no_effect`` and does
    not fail the comparison. When the reference dump's index records
    ``tangent="direction"`` with reconstructed normals (``hbao-ref ao
    --dump-stages`` writes the parameters into ``meta``), the ``normals``
    stage cannot change the AO and is not compared.

    Raises
    ------
    InputError
        Unreadable dumps, or nothing to compare: no stage in the reference,
        or none that the candidate also has.
    """
    ref, ref_meta = read_stages(reference_dir, with_meta=True)
    cand = read_stages(candidate_dir)
    present = [n for n, v in ref.items() if v is not None]
    if not present:
        raise InputError(f"nothing to compare: the reference dump '{os.fspath(reference_dir)}' holds no stage")
    common = [n for n in present if cand.get(n) is not None]
    if not common:
        raise InputError(f"nothing to compare: the dumps share no stage (reference has {', '.join(present)}; "
                         f"candidate has {', '.join(n for n, v in cand.items() if v is not None) or 'none'})")
    tol_all = None if tolerance is None else _check_tolerance(tolerance, 0)[0]
    frac_all = None if max_fraction is None else _check_tolerance(0, max_fraction)[1]
    names = [n for n in STAGE_ORDER if n in ref] + [n for n in ref if n not in STAGE_ORDER]
    reports, missing, skipped, departing = {}, [], [], {}
    default_rule = StageRule(1e-3, 0.0, None, "foreground", "")
    for n in names:
        if ref[n] is None:
            continue
        if cand.get(n) is None:
            missing.append(n)
            continue
        rule = STAGE_RULES.get(n, default_rule)
        tol = (tolerances or {}).get(n, rule.tolerance if tol_all is None else tol_all)
        frac = rule.max_fraction if frac_all is None else frac_all
        c, r = _scaled(rule, np.asarray(cand[n], np.float64), np.asarray(ref[n], np.float64))
        if c.shape != r.shape:
            raise InputError(f"stage {n!r}: candidate and reference differ in shape: {c.shape} vs {r.shape}")
        counts = _counts_mask(rule, ref, r.shape)
        if n == "normals" and _normals_unused(ref_meta):
            counts = np.zeros(r.shape, bool)
        if counts is not None and not counts.any():
            skipped.append(n)
            continue
        try:
            rep = compare(c, r, tolerance=tol, max_fraction=frac, mask=counts, region="all", worst=worst,
                          candidate_name=f"{os.fspath(candidate_dir)}/{n}",
                          reference_name=f"{os.fspath(reference_dir)}/{n}")
        except InputError as e:
            raise InputError(f"stage {n!r}: {e}") from None
        if n not in ("ao", "raw_ao", "blurred_ao"):
            rep = replace(rep, sense="value")
        reports[n] = rep
        if not rep.passed:
            e, _ = _errors(c, r)
            if counts is not None:
                e = np.where(counts, e, 0.0)
            departing[n] = (e if e.ndim == 2 else np.max(e, axis=-1)) > tol
    ao_name = next((a for a in ("ao", "raw_ao") if a in reports), None)
    ao_bad = departing.get(ao_name) if ao_name else None
    first, no_effect = None, []
    for n in reports:
        if n not in departing:
            continue
        affects = True
        if ao_name is not None and n in _PER_PIXEL and n != ao_name:
            px = departing[n]
            affects = ao_bad is not None and px.shape == ao_bad.shape and bool(np.any(px & ao_bad))
        if affects and first is None:
            first = n
        elif not affects:
            no_effect.append(n)
    return StagesReport(reports, first, missing, no_effect, skipped)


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
    g.add_argument("--tolerance", type=float, default=None, metavar="T",
                   help="largest acceptable absolute error per pixel (default 1e-3; stage dumps: each stage's "
                        "own, docs/tolerances.md)")
    g.add_argument("--max-fraction", type=float, default=None, metavar="F",
                   help="fraction of pixels allowed beyond the tolerance (default 0; stage dumps: each stage's own)")
    g.add_argument("--mask", metavar="MASK", help="image, nonzero where pixels are compared")
    g.add_argument("--all-pixels", action="store_true",
                   help="judge every pixel, background included (default: the foreground, where the depth or "
                        "the reference's stage dump tells it; the report gives both)")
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
            _write_json(args.json_out, rep.to_dict())
    else:
        kw = dict(tolerance=1e-3 if args.tolerance is None else args.tolerance,
                  max_fraction=0.0 if args.max_fraction is None else args.max_fraction, mask=args.mask,
                  region="all" if args.all_pixels else "foreground", heatmap=args.heatmap, worst=args.worst)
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
