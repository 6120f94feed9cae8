"""Comparing two images: :func:`compare`, its report and heat maps; the part of
:mod:`hbao_ref.comparison` that :mod:`hbao_ref.comparison_stages` builds on (both are re-exported by
:mod:`hbao_ref.comparison`; import them from there). The pass rule and the error of a pixel:
:mod:`hbao_ref.comparison`'s docstring. Conventions: docs/conventions.md.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from . import _validate
from ._compat import keyword_only_options
from .io import InputError, write_png
from .io._files import input_error
from .io.images import as_float_array, load_image


EXIT_PASS, EXIT_FAIL, EXIT_BAD_INPUT = 0, 1, 2

def _load_mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    if isinstance(mask, (str, os.PathLike, tuple)):
        m = load_image(mask, what="mask")
        m = np.isfinite(m) & (m != 0)
    else:
        m = np.asarray(mask)
        if m.dtype != bool:
            m = as_float_array(m, "mask")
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
    _: KW_ONLY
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
    _: KW_ONLY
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


def check_tolerance(tolerance, max_fraction):
    with input_error():
        return (_validate.number("tolerance", tolerance, lo=0),
                _validate.number("max_fraction", max_fraction, lo=0, hi=1))


def pixel_errors(c: np.ndarray, r: np.ndarray):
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


@keyword_only_options
def heatmap_image(diff: np.ndarray, tolerance: float, *, mask: np.ndarray | None = None) -> np.ndarray:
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


@keyword_only_options
def heatmap_with_legend(diff: np.ndarray, tolerance: float, *, mask: np.ndarray | None = None) -> np.ndarray:
    """:func:`heatmap_image` with a legend strip below it, ``(H + LEGEND_ROWS, max(W, 360), 3)`` uint8.

    The map sits at the top left, pixel for pixel (row ``i``, column ``j`` of the image is pixel ``(i, j)``);
    the strip holds the colour bar from ``-100 T`` (port darker) to ``+100 T`` (port brighter) with its
    scale, and says which colour means "port darker".
    """
    from PIL import Image, ImageDraw

    hm = heatmap_image(diff, tolerance, mask=mask)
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

    Examples
    --------
    >>> import numpy as np
    >>> from hbao_ref import compare
    >>> ref = np.full((4, 4), 0.5)
    >>> cand = ref.copy()
    >>> cand[1, 2] = 0.52                      # one pixel 0.02 brighter
    >>> rep = compare(cand, ref, tolerance=1e-3)
    >>> rep.passed, rep.n_beyond, round(rep.max_abs, 6)
    (False, 1, 0.02)
    >>> tuple(rep.worst[0])[:2]                # (row, col) of the worst pixel
    (1, 2)
    >>> compare(cand, ref, tolerance=0.05).passed
    True
    """
    tol, frac_allowed = check_tolerance(tolerance, max_fraction)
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
    e, mism = pixel_errors(c, r)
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
                worst_list.append(Worst(i, j, float(c[i, j, ch]), float(r[i, j, ch]), float(e[i, j, ch]), channel=ch))
            else:
                worst_list.append(Worst(i, j, float(c[i, j]), float(r[i, j]), float(e[i, j])))
    hm = None
    if heatmap is not None:
        write_png(heatmap, heatmap_with_legend(signed, tol, mask=sel))
        hm = os.fspath(heatmap)
    return CompareReport(
        shape=tuple(c.shape), tolerance=tol, max_fraction=frac_allowed, n_pixels=n, n_beyond=beyond,
        n_nan_mismatch=int(np.count_nonzero(pix_mism & sel)), max_abs=met["max_abs"], mean_abs=met["mean_abs"],
        rmse=met["rmse"], psnr=met["psnr"], p99=met["p99"], p999=met["p999"], frac_beyond=met["frac_beyond"],
        worst=worst_list, candidate=candidate_name or _name(candidate, "candidate (array)"),
        reference=reference_name or _name(reference, "reference (array)"), heatmap=hm,
        region=region_name, all_pixels=all_met,
    )
