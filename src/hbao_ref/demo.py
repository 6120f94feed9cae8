"""The demo: the whole pipeline on a bundled scene, and a contact sheet that shows what each stage does.

:func:`run_demo` (what ``hbao-ref demo`` runs) computes the AO of a scene with
:data:`DEMO_PARAMS` and the default blur, and writes into an output directory

* ``<scene>_ao.exr``: the accessibility ``A`` (float32, channel ``Y``; 1 = unoccluded);
* ``<scene>_ao.png``: ``A`` shown with the DX10 SDK's display contrast,
  ``clamp(1 - K (1 - A), 0, 1)``, ``K = 1.4 / (1 - sin(angle bias))`` (:func:`display_contrast`);
* ``<scene>_sheet.png``: the contact sheet (:func:`contact_sheet`): the raw
  estimator, the default blur, half resolution, converged HBAO and the
  ray-traced truth side by side, each labelled with its RMSE against converged
  HBAO over the foreground and its time.

The default scene, ``bunny`` (the Stanford bunny in a corner, 320 x 240), ships
inside the package (``hbao_ref/data/bunny``: its depth, normals, camera, and
the converged and ray-traced truths at the demo's settings), so the demo runs
from an installed wheel. Every panel is the estimator's own output under one
display mapping, the same for all panels. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

import numpy as np

from .params import BlurParams, HBAOParams

__all__ = ["DEMO_SCENE", "DEMO_PARAMS", "SDK_HOST_CONTRAST", "DemoResult", "Panel", "contact_sheet",
           "demo_params", "display_contrast", "run_demo", "sheet_panels"]

#: The scene of the demo: the bunny at 320 x 240, shipped in the package.
DEMO_SCENE = "bunny"

#: The demo's estimator settings: the seed's 6 directions x 6 steps, radius 0.25 eye units (a projected
#: radius of 37-80 px on the bunny) and angle bias 0, the settings of the scene's committed truths
#: (``converged_b0``, ``truth_uniform``). At the SDK's bias of 30 degrees the same picture has a
#: mean accessibility of 0.986 over the foreground, and the bunny's body hardly shows; at 0 it is 0.959.
DEMO_PARAMS = HBAOParams(radius=0.25, angle_bias_deg=0.0)

#: The DX10 SDK's host contrast (``m_Contrast = 1.4`` in HorizonBasedAOEngine.cpp), which its
#: ``UpdateContrast`` uploads as ``m_Contrast / (1 - sin(m_AngleBias))``: how the SDK displays AO.
SDK_HOST_CONTRAST = 1.4

#: Largest image (pixels) for which the sheet computes converged HBAO itself when the scene has no
#: committed one at the given settings: 64 directions take about 9 s at 320 x 240 on two cores.
_CONVERGED_MAX_PIXELS = 320 * 240

_GUTTER = 4
_LABEL_H = 36


#: The demo's radius on a scene without committed truths (``synthetic``, about 2 units deep).
_GENERATED_RADIUS = 0.5


def demo_params(scene: str) -> HBAOParams:
    """The demo's settings on ``scene``: :data:`DEMO_PARAMS` for the bunny; on another bundled scene the
    same at the radius of its committed truths (``data/<scene>/converged_b0.json``), so that the sheet
    can show them; 0.5 on the generated ``synthetic`` scene."""
    if scene == DEMO_SCENE:
        return DEMO_PARAMS
    found = None if scene == "synthetic" else _truth(scene, "converged_b0")
    try:
        radius = float(found[1]["radius"]) if found is not None else _GENERATED_RADIUS
    except (KeyError, TypeError, ValueError):
        radius = _GENERATED_RADIUS
    return DEMO_PARAMS.replace(radius=radius)


def display_contrast(params: HBAOParams) -> float:
    """The demo PNG's display contrast ``K``: the SDK's ``1.4 / (1 - sin(bias))``, or 1 when ``params``
    set a contrast of their own (it is then in the EXR already)."""
    if params.contrast != 1.0:
        return 1.0
    return SDK_HOST_CONTRAST / (1.0 - math.sin(math.radians(params.angle_bias_deg)))


@dataclass
class Panel:
    """One panel of the contact sheet: its image (accessibility), label, RMSE against converged and time."""

    title: str
    image: np.ndarray
    _: KW_ONLY
    seconds: float | None = None
    timing: str = ""
    rmse: float | None = None


@dataclass
class DemoResult:
    """What :func:`run_demo` made: the AO, the files written, the mean accessibility over the foreground."""

    scene: str
    params: HBAOParams
    ao: np.ndarray
    mean_accessibility: float
    foreground_pixels: int
    contrast: float
    _: KW_ONLY
    outputs: list[Path] = field(default_factory=list)
    panels: list[Panel] = field(default_factory=list)


def _truth(scene: str, kind: str):
    """A committed truth ``(A, metadata)`` of ``scene``, or ``None``."""
    from .scenes import load_truth

    try:
        a, _, meta = load_truth(scene, kind=kind)
    except (ValueError, OSError):
        return None
    return a, meta


def _matches(meta: dict, params: HBAOParams, *, bias: bool) -> bool:
    """Whether a truth's recorded settings are ``params``' (radius, falloff; the bias for converged)."""
    try:
        same = math.isclose(float(meta["radius"]), params.radius, rel_tol=1e-9) and meta["falloff"] == params.falloff
        if bias:
            same = (same and math.isclose(float(meta["angle_bias_deg"]), params.angle_bias_deg, abs_tol=1e-9)
                    and meta.get("offscreen", "clamp") == params.offscreen)
    except (KeyError, TypeError, ValueError):
        return False
    if bias:
        defaults = HBAOParams()
        same = same and all(getattr(params, f) == getattr(defaults, f)
                            for f in ("angle_bias_mode", "tangent", "sky_depth", "contrast", "max_radius_px",
                                      "background_depth"))
    return same


def _foreground(depth, params: HBAOParams) -> np.ndarray:
    """The pixels with geometry: finite depth, > 0, nearer than ``params.background_depth``."""
    d = np.asarray(depth)
    return np.isfinite(d) & (d > 0) & (d < params.background_depth)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def sheet_panels(scene: str, depth, camera, normals, params: HBAOParams, *, blur: BlurParams | None = BlurParams(),
                 dtype=np.float64, workers: int | None = None, full=None) -> list[Panel]:
    """The panels of the contact sheet, computed (and timed) here, truths read from the scene's files.

    The panels: ``params`` raw (no blur), with ``blur`` (``None``: the default ``BlurParams()``), at half
    resolution with it, converged HBAO and the ray-traced truth. ``full``: ``(ao, seconds)`` of the
    blurred panel if already computed. The converged panel is the scene's committed
    ``converged_b<bias>`` when its settings are ``params``', else computed with 64 directions for an
    image of at most 320 x 240 pixels, else left out (and the RMSEs with it); the ray-traced panel is
    the scene's ``truth_uniform`` when its radius and falloff are ``params``'.
    """
    from .converged import converged_hbao
    from .pipeline import render

    blur = BlurParams() if blur is None else blur
    run = dict(normals=normals, dtype=dtype, workers=workers)
    raw, t_raw = _timed(lambda: render(depth, camera, params, blur=None, **run))
    blurred, t_blur = full if full is not None else _timed(lambda: render(depth, camera, params, blur=blur, **run))
    half, t_half = _timed(lambda: render(depth, camera, params, blur=blur, resolution="half", **run))
    n, s = params.directions, params.steps
    panels = [Panel(f"{n}x{s} raw", raw, seconds=t_raw),
              Panel(f"{n}x{s} + {2 * blur.radius_px + 1}x{2 * blur.radius_px + 1} blur", blurred, seconds=t_blur),
              Panel(f"half res. + {2 * blur.radius_px + 1}x{2 * blur.radius_px + 1} blur", half, seconds=t_half)]

    conv = None
    bias_name = f"converged_b{params.angle_bias_deg:g}"
    found = _truth(scene, bias_name) if float(params.angle_bias_deg).is_integer() else None
    if found is not None and _matches(found[1], params, bias=True):
        a, meta = found
        conv = Panel(f"converged, {meta.get('directions', '?')} dirs", a, seconds=meta.get("seconds"), timing="recorded")
    elif depth.size <= _CONVERGED_MAX_PIXELS:
        a, t = _timed(lambda: converged_hbao(depth, camera, params, directions=64, normals=normals,
                                             workers=workers))
        conv = Panel("converged, 64 dirs", a, seconds=t)
    if conv is not None:
        panels.append(conv)
    found = _truth(scene, "truth_uniform")
    if found is not None and _matches(found[1], params, bias=False):
        a, meta = found
        panels.append(Panel(f"ray-traced, {meta.get('samples', '?')} rays", a, seconds=meta.get("seconds"), timing="recorded"))
    if conv is not None:
        fg = _foreground(depth, params)
        ref = np.asarray(conv.image, dtype=np.float64)[fg]
        for p in panels:
            p.rmse = float(np.sqrt(np.mean((np.asarray(p.image, dtype=np.float64)[fg] - ref) ** 2)))
    return panels


def _label_font():
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=13)
    except (TypeError, OSError, ImportError):  # Pillow < 10.1, or without FreeType: the bitmap font
        return ImageFont.load_default()


def contact_sheet(panels: list[Panel], contrast: float) -> np.ndarray:
    """The panels side by side, each shown as ``clamp(1 - contrast (1 - A), 0, 1)`` in 8 bits, with a
    two-line label under it (title; RMSE against converged and time). Returns ``(H, W)`` uint8."""
    from PIL import Image, ImageDraw

    h, w = panels[0].image.shape
    sheet = np.full((_GUTTER + h + _LABEL_H, _GUTTER + len(panels) * (w + _GUTTER)), 255, np.uint8)
    for k, p in enumerate(panels):
        shown = np.clip(1.0 - contrast * (1.0 - np.asarray(p.image, dtype=np.float64)), 0.0, 1.0)
        x = _GUTTER + k * (w + _GUTTER)
        sheet[_GUTTER:_GUTTER + h, x:x + w] = np.rint(shown * 255.0).astype(np.uint8)
    img = Image.fromarray(sheet, mode="L")
    draw, font = ImageDraw.Draw(img), _label_font()
    for k, p in enumerate(panels):
        x, y = _GUTTER + k * (w + _GUTTER) + 2, _GUTTER + h + 3
        rmse = "RMSE 0 (the reference)" if p.rmse == 0.0 else ("" if p.rmse is None else f"RMSE {p.rmse:.4f}")
        t = "" if p.seconds is None else f"{p.seconds:.2f} s" + (f" {p.timing}" if p.timing else "")
        draw.text((x, y), p.title, fill=0, font=font)
        draw.text((x, y + 16), ", ".join(s for s in (rmse, t) if s), fill=0, font=font)
    return np.asarray(img)


def run_demo(outdir: str | Path, *, scene: str = DEMO_SCENE, params: HBAOParams | None = None,
             blur: BlurParams | None = BlurParams(), resolution: str = "full", dtype=np.float64,
             workers: int | None = None, png_contrast: float | None = None, sheet: bool = True,
             progress: bool = False, outdir_name: str = "outdir") -> DemoResult:
    """Run the pipeline on ``scene`` and write ``<scene>_ao.exr``, ``_ao.png`` and ``_sheet.png`` into ``outdir``.

    Parameters
    ----------
    outdir : path
        Output directory, made if missing. The outputs are written all or nothing
        (docs/stability.md, "The file contract").
    scene : str
        A bundled scene (:data:`hbao_ref.scenes.SCENES`, :data:`hbao_ref.scenes.SEED_SCALE_SCENES`;
        ``bunny`` ships in the package, the others need the repository's ``data/`` or ``HBAO_REF_DATA``).
    params : HBAOParams, optional
        Estimator settings; default :func:`demo_params` of ``scene``.
    blur : BlurParams or None
        Of the main output: default ``BlurParams()`` (3 x 3); ``None``: no blur (the sheet then
        shows the default blur).
    resolution : {"full", "half"}
        Of the main output (the sheet shows both).
    dtype, workers, progress
        As for :func:`hbao_ref.render`.
    png_contrast : float, optional
        The PNG's and the sheet's ``K``; default :func:`display_contrast`.
    sheet : bool
        Also write the contact sheet (:func:`sheet_panels`, :func:`contact_sheet`).
    outdir_name : str
        How error messages name ``outdir`` (the command line passes ``"--outdir"``).

    Returns
    -------
    DemoResult
    """
    from .io import output_transaction, write_ao_exr, write_png
    from .pipeline import render
    from .scenes import load_scene

    params = demo_params(scene) if params is None else params
    if png_contrast is None:
        k = display_contrast(params)
    elif not (math.isfinite(png_contrast) and png_contrast > 0):
        raise ValueError(f"png_contrast must be a finite number > 0, got {png_contrast}")
    else:
        k = float(png_contrast)
    with output_transaction() as tx:
        out = tx.output_dir(outdir, what=outdir_name)
        exr, png, sheet_png = out / f"{scene}_ao.exr", out / f"{scene}_ao.png", out / f"{scene}_sheet.png"
        outputs = [exr, png] + ([sheet_png] if sheet else [])
        for f in outputs:
            tx.output(f, what=f"{outdir_name} {f.suffix[1:].upper()}")
        depth, cam, normals = load_scene(scene)
        ao, t = _timed(lambda: render(depth, cam, params, normals=normals, blur=blur, resolution=resolution,
                                      dtype=dtype, workers=workers, progress=progress))
        write_ao_exr(exr, ao)
        write_png(png, np.clip(1.0 - k * (1.0 - ao), 0.0, 1.0))
        panels = []
        if sheet:
            panels = sheet_panels(scene, depth, cam, normals, params, blur=blur, dtype=dtype, workers=workers,
                                  full=(ao, t) if resolution == "full" and blur is not None else None)
            write_png(sheet_png, contact_sheet(panels, k))
    fg = _foreground(depth, params)
    mean = float(ao[fg].mean()) if fg.any() else 1.0
    return DemoResult(scene, params, ao, mean, int(fg.sum()), k, outputs=outputs, panels=panels)
