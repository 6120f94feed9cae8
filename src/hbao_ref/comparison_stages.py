"""Comparing against stages: a reference recomputed from inputs, and stage dumps, stage by stage.

The names are re-exported by :mod:`hbao_ref.comparison`.

* :func:`compare_files` compares files, or a file against a reference
  recomputed from inputs and parameters (:class:`Recompute`, e.g. a golden
  case directory of ``data/golden/``); it decides the foreground from the
  depth, or from the stage dump a reference file lies in.
* :func:`compare_stages` compares two stage-dump directories
  (``docs/stages.md``) stage by stage, in the order of the algorithm, each by
  its rule of :data:`STAGE_RULES` (the table of ``docs/tolerances.md``), and
  names the first stage where the candidate departs at values that change
  the AO.

The pass rule and the error of a pixel are :func:`hbao_ref.comparison.compare`'s.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import KW_ONLY, dataclass, field, replace
from pathlib import Path

import numpy as np

from ._compat import keyword_only_options
from ._compare_images import EXIT_FAIL, EXIT_PASS, CompareReport, check_tolerance, compare, pixel_errors
from .geometry import background_mask
from .io import InputError, load_image, parse_spec, read_exr, read_json
from .stages import AO_STAGES, PER_PIXEL, STAGE_ORDER  # the order of the algorithm: the stage registry
from .stages_io import INDEX_NAME, read_stages

__all__ = [
    "Recompute",
    "StagesReport",
    "StageRule",
    "STAGE_ORDER",
    "STAGE_RULES",
    "stage_rules_markdown",
    "compare_files",
    "compare_stages",
]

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
    _: KW_ONLY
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
        from .jobs import AOJob, read_job_inputs
        from .noise import noise_texture
        from .params import BlurParams, HBAOParams
        from .pipeline import RESOLUTIONS, render

        if self.resolution not in RESOLUTIONS:
            raise InputError(f"resolution must be one of {', '.join(RESOLUTIONS)}, got {self.resolution!r}")
        params = _load_params(self.params, HBAOParams, "params") or HBAOParams()
        blur = _load_params(self.blur, BlurParams, "blur")
        # the inputs are read as hbao-ref ao reads them (hbao_ref.jobs); no normals given: reconstructed
        try:
            job = AOJob(depth=self.depth, camera=self.camera, normals=self.normals, no_normals=self.normals is None,
                        depth_encoding=self.depth_encoding, normal_encoding=self.normal_encoding, params=params,
                        blur=blur, resolution=self.resolution)
        except ValueError as e:
            raise InputError(f"recompute: {e}") from None
        depth, cam, normals, _ = read_job_inputs(job)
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
            return st, ~background_mask(depth, background_depth=params.background_depth)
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


@keyword_only_options
def compare_files(candidate_path, *, reference_path=None, recompute=None, output: str = "blurred_ao",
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
_PER_PIXEL = PER_PIXEL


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
    _: KW_ONLY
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
    tol_all = None if tolerance is None else check_tolerance(tolerance, 0)[0]
    frac_all = None if max_fraction is None else check_tolerance(0, max_fraction)[1]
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
        c, r = np.asarray(cand[n], np.float64), np.asarray(ref[n], np.float64)
        if c.shape[:2] != r.shape[:2]:  # before any arithmetic on the two: a half- against a full-resolution dump
            raise InputError(f"stage {n!r}: the dumps differ in resolution ({c.shape[1]}x{c.shape[0]} in the candidate "
                             f"'{os.fspath(candidate_dir)}', {r.shape[1]}x{r.shape[0]} in the reference); compare "
                             "dumps of the same --resolution")
        if c.shape != r.shape:
            raise InputError(f"stage {n!r}: candidate and reference differ in shape: {c.shape} vs {r.shape}")
        c, r = _scaled(rule, c, r)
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
        if n not in AO_STAGES:
            rep = replace(rep, sense="value")
        reports[n] = rep
        if not rep.passed:
            e, _ = pixel_errors(c, r)
            if counts is not None:
                e = np.where(counts, e, 0.0)
            departing[n] = (e if e.ndim == 2 else np.max(e, axis=-1)) > tol
    if not departing and not any(a in reports for a in AO_STAGES):
        # Every stage passed, but none of them is the AO: a pass would say nothing about the result.
        raise InputError("nothing that determines the AO was compared: no AO stage (" + ", ".join(AO_STAGES)
                         + ") is in both dumps with pixels that count"
                         + (f" (compared: {', '.join(reports)})" if reports else "")
                         + (f"; skipped, no pixel counts: {', '.join(skipped)}" if skipped else ""))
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
    return StagesReport(reports, first, missing, no_effect=no_effect, skipped=skipped)
