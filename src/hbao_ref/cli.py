"""The ``hbao-ref`` command line (also ``python -m hbao_ref``).

Subcommands:

* ``hbao-ref ao``      depth (+ normals) EXR in, AO EXR (+ PNG) out;
* ``hbao-ref demo``    the whole pipeline on a bundled scene;
* ``hbao-ref compare`` a port's output against the reference, with an exit code (:func:`add_compare_arguments`,
  :func:`run_compare`; the comparing itself is :mod:`hbao_ref.comparison` and :mod:`hbao_ref.comparison_stages`);
* ``hbao-ref batch``   ``ao`` over frame sequences on Dask's distributed, resumable (docs/batch.md).

Exit codes (docs/stability.md, "The parameter contract"): 0 success (compare:
within tolerance), 1 compare beyond tolerance, 2 bad input (one line on
standard error naming the file, channel, option or parameter; no traceback, no
output file; argparse's own errors included), 3 an internal error (a bug: one
line naming the exception; ``HBAO_REF_TRACEBACK=1`` prints the traceback too),
130 interrupted. No crash exits 1. Conventions: docs/conventions.md; file
formats: docs/io.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .comparison_stages import Recompute, compare_files, compare_stages
from .io import InputError, _atomic_write, output_transaction, parse_spec
from .params import BORDERS, FALLOFFS, NOISE, OFFSCREEN, RANGE_REFERENCES, UPSAMPLINGS, BlurParams, HBAOParams
from .scenes import SCENES, SEED_SCALE_SCENES, data_dir, load_scene  # noqa: F401  (re-exported: hbao_ref.cli.load_scene)
from .stages_io import INDEX_NAME

EXIT_OK, EXIT_BEYOND, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


#: AO radius of ``hbao-ref demo`` unless given, for a scene without committed truths (``synthetic``);
#: a bundled scene's default is the radius of its truths (``data/<scene>/converged_b30.json``).
DEMO_RADIUS = 0.5

#: ... and for a seed-scale scene without them: R_px of tens of pixels at 1600 x 1200 (data/README.md).
SEED_SCALE_RADIUS = 0.1

#: The scene of ``hbao-ref demo``: the bunny at the seed's 1600 x 1200 (issue 15), where the 15 x 15
#: blur covers 1 % of the width as in the seed, not 5 % as at 320 x 240.
DEMO_SCENE = "bunny_1600"

#: The DX10 SDK's host contrast (``m_Contrast = 1.4`` in HorizonBasedAOEngine.cpp), which its
#: ``UpdateContrast`` uploads as ``m_Contrast / (1 - sin(m_AngleBias))``: how the SDK displays AO.
SDK_HOST_CONTRAST = 1.4


class CLIError(ValueError):
    """Bad command-line input (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with the exit contract: a usage error is one line on standard error, exit 2."""

    def error(self, message):
        message = " ".join(message.split())  # argparse's messages may span lines
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _integer_arg(text: str) -> int:
    """An integer option: decimal digits, or an integral number such as ``1e6`` (validated later
    by HBAOParams/BlurParams, which name the parameter and its bounds)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid integer value: {text!r}") from None
    if not (v == v and abs(v) != float("inf") and v.is_integer()):
        raise argparse.ArgumentTypeError(f"invalid integer value: {text!r}")
    return int(v)


_integer_arg.__name__ = "integer"


# ----------------------------------------------------------------------------- arguments

#: The estimator's options: HBAOParams field -> its flag (a bad value's one line names both).
_ESTIMATOR_FLAGS = {
    "radius": "--radius", "directions": "--directions", "steps": "--steps", "angle_bias_deg": "--bias",
    "falloff": "--falloff", "max_radius_px": "--max-radius-px", "offscreen": "--offscreen", "noise": "--noise",
    "noise_size": "--noise-size", "seed": "--seed", "background_depth": "--background-depth",
    "angle_bias_mode": "--angle-bias-mode", "tangent": "--tangent", "snapping": "--snapping",
    "step_count": "--step-count", "sky_depth": "--sky-depth", "contrast": "--contrast",
    "spacing_power": "--spacing-power", "jitter": "--jitter", "depth_mip": "--depth-mip",
    "mip_footprint": "--mip-footprint",
}

#: The blur's options: BlurParams field -> its flag.
_BLUR_FLAGS = {
    "radius_px": "--blur-radius", "sigma_spatial": "--sigma-spatial", "sigma_range": "--sigma-range",
    "range_mode": "--range-mode", "border": "--border", "normal_power": "--normal-power",
    "range_reference": "--range-reference", "upsample": "--upsample",
}


def _flag_error(what, e, over, flags) -> "CLIError":
    """The one line of a bad estimator or blur option: the flag of the field the message names (the
    params' messages start with the field's name, hbao_ref._validate), when that field was given."""
    flag = next((f for k, f in flags.items() if k in over and re.match(rf"{k}\b", str(e))), None)
    return CLIError(f"{what} parameter{' ' + flag if flag else ''}: {e}")


def _add_estimator_args(p: argparse.ArgumentParser):
    from .params import ANGLE_BIAS_MODES, DEPTH_MIPS, JITTERS, PRESETS, SNAPPINGS, STEP_COUNTS, TANGENTS

    d = HBAOParams()
    g = p.add_argument_group("estimator (HBAOParams; docs/algorithm.md)")
    g.add_argument("--params", metavar="JSON", help="HBAOParams JSON file; the options below override its fields")
    g.add_argument("--preset", choices=tuple(PRESETS),
                   help="named settings: a port's (docs/porting.md, 'Presets'), or low_bias, issue 19's sample "
                        "placement; the options below override them (not with --params)")
    g.add_argument("--radius", type=float, help=f"eye-space AO radius R, depth units (default {d.radius})")
    g.add_argument("--directions", type=_integer_arg, help=f"directions per pixel (default {d.directions})")
    g.add_argument("--steps", type=_integer_arg, help=f"samples per direction (default {d.steps})")
    g.add_argument("--bias", dest="angle_bias_deg", type=float, metavar="DEG",
                   help=f"angle bias in degrees, [0, 90) (default {d.angle_bias_deg})")
    g.add_argument("--falloff", choices=FALLOFFS, help=f"W(r) = 1 - r^2 or 1 (default {d.falloff})")
    g.add_argument("--max-radius-px", type=float,
                   help="limit of the projected radius, pixels: clamps it (--step-count floor) or cuts the step "
                        "count as the SDK's MaxRadiusPixels (--step-count sdk) (default: none)")
    g.add_argument("--offscreen", choices=OFFSCREEN, help=f"off-screen samples (default {d.offscreen})")
    g.add_argument("--angle-bias-mode", choices=ANGLE_BIAS_MODES,
                   help=f"bias added to the angle, or tan(bias) to tan t (DX11 TanAngleBias) "
                        f"(default {d.angle_bias_mode})")
    g.add_argument("--tangent", choices=TANGENTS,
                   help=f"per-sample slice tangent, or one SDK tangent per direction (default {d.tangent})")
    g.add_argument("--snapping", choices=SNAPPINGS,
                   help=f"snap each sample, or round the jitter offset and step vector (SDK) (default {d.snapping})")
    g.add_argument("--step-count", choices=STEP_COUNTS,
                   help=f"min(steps, floor(R_px)), or the SDK's ComputeSteps (default {d.step_count})")
    g.add_argument("--sky-depth", type=float, metavar="DEPTH",
                   help="background texels read as geometry at this depth (default: background never occludes)")
    g.add_argument("--contrast", type=float,
                   help=f"output clamp(1 - contrast (1 - A), 0, 1) (default {d.contrast})")
    g.add_argument("--noise", choices=NOISE, help=f"per-pixel rotation and jitter (default {d.noise})")
    g.add_argument("--noise-size", type=_integer_arg, help=f"noise tile size (default {d.noise_size})")
    g.add_argument("--seed", type=_integer_arg, help=f"noise seed (default {d.seed})")
    g.add_argument("--background-depth", type=float,
                   help="depth at or beyond which a pixel is background (default inf)")
    # issue 19's sample placement (docs/algorithm.md, "Sample placement"); all need --snapping sample
    g.add_argument("--spacing-power", type=float, metavar="P",
                   help="sample j of n at (n + 1) step ((j + 1 + s) / (n + 1))^P, XeGTAO's power-law spacing, "
                        f"P in [0.25, 4] (default {d.spacing_power:g}: the seed's uniform spacing)")
    g.add_argument("--jitter", choices=JITTERS,
                   help=f"the pixel's jitter for every sample, or varied per direction or per step "
                        f"(default {d.jitter})")
    g.add_argument("--depth-mip", choices=DEPTH_MIPS,
                   help=f"nearest: each sample reads the nearest depth over the footprint it stands for "
                        f"(default {d.depth_mip})")
    g.add_argument("--mip-footprint", type=float, metavar="F",
                   help=f"scale of --depth-mip's footprint, (0, 4] (default {d.mip_footprint:g})")


def _add_blur_args(p: argparse.ArgumentParser):
    d = BlurParams()
    g = p.add_argument_group("blur (BlurParams; docs/algorithm.md)")
    g.add_argument("--blur-params", metavar="JSON", help="BlurParams JSON file; the options below override it")
    g.add_argument("--no-blur", action="store_true", help="skip the cross bilateral blur")
    g.add_argument("--blur-radius", dest="radius_px", type=_integer_arg,
                   help=f"kernel radius in pixels (default {d.radius_px}: {2 * d.radius_px + 1}x{2 * d.radius_px + 1}; the seed's 15x15 is 7)")
    g.add_argument("--sigma-spatial", type=float, help="spatial sigma, pixels (default (radius+1)/2)")
    g.add_argument("--sigma-range", type=float, help=f"range sigma (default {d.sigma_range})")
    g.add_argument("--range-mode", choices=("relative", "absolute"),
                   help=f"sigma-range relative to the centre depth, or in depth units (default {d.range_mode})")
    g.add_argument("--exact-blur", action="store_true", help="exact 2-D filter instead of X then Y")
    g.add_argument("--border", choices=BORDERS, help=f"taps outside the image (default {d.border})")
    g.add_argument("--normal-power", type=float, metavar="P",
                   help=f"normal term max(0, n.n')^P, 0 = off (default {d.normal_power}; docs/blur.md)")
    g.add_argument("--range-reference", choices=RANGE_REFERENCES,
                   help="range term against the centre's depth, or against its tangent plane "
                        f"(default {d.range_reference}; docs/blur.md)")
    g.add_argument("--upsample", choices=UPSAMPLINGS,
                   help="half resolution: blur with half-res taps (joint), or NVIDIA's nearest-depth upsampling "
                        f"then the full-res blur (default {d.upsample}; docs/blur.md)")


def _add_input_args(p: argparse.ArgumentParser, required=True):
    from .io import DEPTH_ENCODINGS, NORMAL_ENCODINGS

    g = p.add_argument_group("input (docs/io.md)")
    g.add_argument("--depth", required=required, metavar="FILE[:CHANNEL]",
                   help="depth EXR (or PNG/TIFF for hardware depth); channel found automatically unless given")
    g.add_argument("--depth-encoding", default="linear", choices=DEPTH_ENCODINGS,
                   help="how depth is stored (default linear eye depth)")
    g.add_argument("--near", type=float, help="near plane, for hardware depth")
    g.add_argument("--far", type=float, help="far plane, for hardware depth (inf allowed)")
    g.add_argument("--normals", metavar="FILE[:CHANNELS]",
                   help="normal image; default: the depth file's normals if it has any, else reconstructed")
    g.add_argument("--normal-encoding", choices=NORMAL_ENCODINGS,
                   help="how normals are stored (default eye_gl; world for a Blender multilayer file)")
    g.add_argument("--no-normals", action="store_true", help="ignore normals in the files: reconstruct from depth")
    cam = g.add_mutually_exclusive_group(required=required)
    cam.add_argument("--camera", metavar="CAMERA.json", help="camera file (schema: docs/io.md)")
    cam.add_argument("--fovy", type=float, metavar="DEG", help="symmetric perspective camera, vertical fov")
    cam.add_argument("--ortho-height", type=float, metavar="H", help="orthographic camera showing H units vertically")


def _add_run_args(p: argparse.ArgumentParser):
    g = p.add_argument_group("run")
    g.add_argument("--resolution", choices=("full", "half"), default="full", help="AO resolution (default full)")
    g.add_argument("--float32", action="store_true", help="work in float32 (as GPU ports do) instead of float64")
    g.add_argument("--workers", type=_integer_arg, help="threads (default: number of CPUs); the result does not depend on it")
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="hbao-ref",
        description="Reference horizon-based ambient occlusion (HBAO). Output is accessibility in [0, 1], "
                    "1 = unoccluded (docs/conventions.md).",
        epilog="Exit codes: 0 ok, 1 compare beyond tolerance, 2 bad input, 3 internal error.")
    p.add_argument("--version", action="version", version=f"hbao-ref {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    ao = sub.add_parser("ao", help="AO of a depth (and normal) image", description=(
        "Compute AO from a depth EXR (and normals) and write a float32 grey EXR (channel Y) and a PNG preview. "
        "A Blender multilayer EXR given as --depth supplies its own normals (world-space: the camera file's "
        "camera_to_world converts them)."))
    _add_input_args(ao)
    _add_estimator_args(ao)
    _add_blur_args(ao)
    _add_run_args(ao)
    g = ao.add_argument_group("output")
    g.add_argument("-o", "--output", required=True, metavar="OUT.exr", help="AO EXR to write")
    g.add_argument("--png", metavar="OUT.png", help="8-bit PNG preview to write")
    g.add_argument("--dump-stages", metavar="DIR", help="write every intermediate stage (docs/stages.md) into DIR")

    demo = sub.add_parser("demo", help="run the whole pipeline on a bundled scene", description=(
        "Run estimator + blur on a bundled scene (data/) and write OUTDIR/<scene>_ao.exr (the accessibility) "
        "and .png (shown with the SDK's display contrast, docs/io.md). 'synthetic' is generated and needs no "
        "files. The radius defaults to the one of the scene's committed truths (bunny_1600: 0.1, a projected "
        f"radius of 43-95 px), {DEMO_RADIUS} for synthetic."))
    demo.add_argument("--scene", choices=SCENES + SEED_SCALE_SCENES, default=DEMO_SCENE,
                      help=f"bundled scene (default {DEMO_SCENE}: the bunny at the seed's 1600 x 1200)")
    demo.add_argument("-o", "--outdir", default="out", help="output directory (default ./out)")
    demo.add_argument("--png-contrast", type=float, metavar="K",
                      help="the PNG shows clamp(1 - K (1 - A), 0, 1); default: the DX10 SDK's display contrast "
                           f"{SDK_HOST_CONTRAST} / (1 - sin(angle bias)), 2.8 at 30 degrees, or 1 when the params "
                           "set a contrast of their own; 1: the accessibility itself")
    _add_estimator_args(demo)
    _add_blur_args(demo)
    _add_run_args(demo)

    cmp_ = sub.add_parser("compare", help="compare a port's AO with the reference", description=(
        "Compare a candidate AO EXR with a reference EXR (or with the reference recomputed from inputs). "
        "Exit 0 within tolerance, 1 beyond, 2 on bad input. Tolerances: docs/tolerances.md."))
    add_compare_arguments(cmp_)

    batch = sub.add_parser("batch", help="ao over a frame sequence on a Dask cluster, resumable", description=(
        "Run 'hbao-ref ao' on every frame of a sequence (patterns ####, %%04d), on Dask's distributed: a local "
        "cluster of worker processes, or --scheduler tcp://host:8786. Each frame equals 'hbao-ref ao' on it with "
        "the same options. Finished frames are recorded in a manifest and skipped when re-run unchanged. "
        "Exit 0 when every frame was written, 2 when any failed (named). docs/batch.md."))
    from .batch import add_batch_arguments

    add_batch_arguments(batch)
    return p


# ----------------------------------------------------------------------------- helpers

def _params_from_args(args) -> HBAOParams:
    base = None
    preset = getattr(args, "preset", None)
    if getattr(args, "params", None):
        if preset:
            raise CLIError("--preset and --params cannot be combined: a params file sets every field")
        base = _read_json(args.params, "--params")
    try:
        p = HBAOParams.from_dict(base) if base is not None else HBAOParams()
    except ValueError as e:
        raise CLIError(f"--params {args.params}: {e}") from None
    over = {k: getattr(args, k) for k in _ESTIMATOR_FLAGS if getattr(args, k, None) is not None}
    try:
        if preset:
            return HBAOParams.preset(preset, **over)
        return p.replace(**over)
    except ValueError as e:
        raise _flag_error("estimator", e, over, _ESTIMATOR_FLAGS) from None


def _blur_from_args(args) -> BlurParams | None:
    if args.no_blur:
        if getattr(args, "upsample", None) == "nearest_depth" and getattr(args, "resolution", "full") == "half":
            return BlurParams(radius_px=0, upsample="nearest_depth")  # no blur, only the upsampling rule
        return None
    base = None
    if getattr(args, "blur_params", None):
        base = _read_json(args.blur_params, "--blur-params")
    try:
        b = BlurParams.from_dict(base) if base is not None else BlurParams()
    except ValueError as e:
        raise CLIError(f"--blur-params {args.blur_params}: {e}") from None
    over = {k: getattr(args, k) for k in _BLUR_FLAGS if getattr(args, k, None) is not None}
    if args.exact_blur:
        over["separable"] = False
    try:
        return b.replace(**over)
    except ValueError as e:
        raise _flag_error("blur", e, over, _BLUR_FLAGS) from None


def _read_json(path, what):
    from .io import read_json

    return read_json(path, what=f"{what} JSON file")  # any failure: InputError naming the file (exit 2)


def _dtype(args):
    return np.float32 if args.float32 else np.float64


def _compute_and_write(depth, cam, normals, params, blur, args, out_exr, out_png, dump_dir=None):
    """Compute the AO and write the outputs into the open output transaction (committed by the caller)."""
    from .io import write_ao_exr, write_png
    from .pipeline import render

    run = dict(normals=normals, blur=blur, resolution=args.resolution, dtype=_dtype(args), workers=args.workers,
               progress=not args.quiet)
    if dump_dir is None:
        ao, stages = render(depth, cam, params, **run), None
    else:
        ao, stages = render(depth, cam, params, return_stages=True, **run)
    write_ao_exr(out_exr, ao)
    if out_png:
        write_png(out_png, np.clip(ao, 0, 1))
    if stages is not None:
        from .stages_io import write_stages

        # the switches tell compare_stages which stages can change the AO (docs/tolerances.md)
        write_stages(dump_dir, stages, meta={"params": params.to_dict(),
                                             "normals": "given" if normals is not None else "reconstructed"})
    return ao


def _ao_inputs(args) -> list[tuple[str, str]]:
    """``(option, path)`` of every file ``ao`` reads (outputs must be none of them)."""
    from .io import parse_spec

    out = []
    for opt, v in (("--depth", args.depth), ("--normals", args.normals)):
        if v:
            out.append((opt, str(parse_spec(v)[0])))
    for opt, v in (("--camera", args.camera), ("--params", getattr(args, "params", None)),
                   ("--blur-params", getattr(args, "blur_params", None))):
        if v:
            out.append((opt, v))
    return out


def _summary(args, ao, depth, outputs):
    if args.quiet:
        return
    fg = np.isfinite(depth) & (depth > 0)
    mean = float(ao[fg].mean()) if fg.any() else 1.0
    print(f"hbao-ref: {ao.shape[1]}x{ao.shape[0]} px, mean accessibility {mean:.4f} over {int(fg.sum())} "
          f"foreground px; wrote {', '.join(map(str, outputs))}")


# ----------------------------------------------------------------------------- commands

def cmd_ao(args) -> int:
    from .io import output_transaction

    # All or nothing (docs/stability.md, "The file contract"): every output is validated (and its
    # temporary created) before any input is read, and renamed into place only when all are written.
    with output_transaction() as tx:
        for opt, path in _ao_inputs(args):
            tx.add_input(path, what=opt)
        tx.output(args.output, what="--output")
        if args.png:
            tx.output(args.png, what="--png")
        if args.dump_stages:
            tx.output(args.dump_stages, what="--dump-stages", directory=True)
        ao, depth = _ao(args)
    _summary(args, ao, depth, [p for p in (args.output, args.png, args.dump_stages) if p])
    return EXIT_OK


def _normals_error(e, path: str) -> CLIError:
    """The one message for ambiguous normals, whether or not --normals was given (issue 14)."""
    first = e.candidates[0].split(",")[0].rsplit(".", 1)[0]
    return CLIError(f"{e.kind} in {e.where}: ambiguous, candidates {', '.join(e.candidates)}; "
                    f"pass --normals {path}:CHANNELS (e.g. --normals {path}:{first}) or --no-normals")


def _ao(args):
    """Read the inputs of ``ao``, compute, write into the open output transaction; ``(ao, depth)``."""
    from .camera import Camera
    from .io import _exr_names_quiet, find_normal_channels, load_camera, parse_spec, read_depth, read_image, read_normals
    from .io.exr import AmbiguousChannels

    params = _params_from_args(args)
    blur = _blur_from_args(args)
    camfile = None
    if args.camera:
        camfile = load_camera(args.camera)
    depth_kw = {}
    if args.depth_encoding != "linear":
        if args.near is not None or args.far is not None:
            depth_kw = {"near": args.near, "far": args.far}
        elif camfile is not None:
            depth_kw = camfile.depth_kwargs()
    if camfile is not None:
        cam = camfile.camera
    else:
        # Only a field of view (or ortho height) is given: the size comes from the depth image.
        H, W = read_image(args.depth, kind="depth")[0].shape[:2]
        try:
            cam = (Camera.perspective(args.fovy, W, H) if args.fovy is not None
                   else Camera.orthographic(args.ortho_height, W, H))
        except ValueError as e:
            raise CLIError(f"camera: {e}") from None
    if args.depth_encoding not in ("linear", "ray") and not depth_kw:
        raise CLIError(f"--depth-encoding {args.depth_encoding} needs --near/--far or a camera file with them "
                       "(or its projection)")
    depth = read_depth(args.depth, camera=cam, encoding=args.depth_encoding, **depth_kw)
    if depth.shape != cam.shape:
        raise CLIError(f"--depth {args.depth}: image is {depth.shape[1]}x{depth.shape[0]} but the camera is "
                       f"{cam.width}x{cam.height}")
    normals = None
    if not args.no_normals:
        spec, encoding = args.normals, args.normal_encoding
        if spec is None:
            # A multilayer file (Blender) given as --depth may hold normals too.
            path, _ = parse_spec(args.depth)
            names = _exr_names_quiet(str(path)) if str(path).lower().endswith(".exr") else None
            if names:  # the channel names from the header alone, no pixels read
                try:
                    find_normal_channels(names, source=str(path))
                    spec = str(path)
                    blender = any(n.endswith("Normal.X") and "." in n[: -len("Normal.X")] for n in names)
                    encoding = encoding or ("world" if blender else "eye_gl")
                except AmbiguousChannels as e:  # loud, as with --normals: never reconstruct silently
                    raise _normals_error(e, str(path)) from None
                except ValueError:  # no normals in the depth file: reconstructed
                    spec = None
        if spec is not None:
            encoding = encoding or "eye_gl"
            c2w = None
            if encoding.endswith("world"):
                c2w = camfile.camera_to_world if camfile is not None else None
                if c2w is None:
                    raise CLIError(f"normals in {spec} are world-space ({encoding}): "
                                   "give --camera with a camera_to_world matrix")
            try:
                normals = read_normals(spec, depth=depth, camera=cam, encoding=encoding, camera_to_world=c2w)
            except AmbiguousChannels as e:
                raise _normals_error(e, str(parse_spec(spec)[0])) from None
    ao = _compute_and_write(depth, cam, normals, params, blur, args, args.output, args.png, args.dump_stages)
    return ao, depth


def cmd_demo(args) -> int:
    from .io import output_transaction

    with output_transaction() as tx:
        out = tx.output_dir(args.outdir, what="--outdir")  # made if missing; removed again if the run fails
        exr, png = out / f"{args.scene}_ao.exr", out / f"{args.scene}_ao.png"
        tx.output(exr, what="--outdir EXR")
        tx.output(png, what="--outdir PNG")
        for opt in ("params", "blur_params"):
            tx.add_input(getattr(args, opt, None), what="--" + opt.replace("_", "-"))
        params = _params_from_args(args)
        if args.radius is None and not getattr(args, "params", None):
            params = params.replace(radius=_demo_radius(args.scene))
        k = _png_contrast(args.png_contrast, params)
        blur = _blur_from_args(args)
        depth, cam, normals = load_scene(args.scene)
        ao = _compute_and_write(depth, cam, normals, params, blur, args, exr, None)
        from .io import write_png

        write_png(png, np.clip(1.0 - k * (1.0 - ao), 0.0, 1.0))
    _summary(args, ao, depth, [exr, png])
    if not args.quiet:
        print(f"hbao-ref: radius {params.radius:g}; the PNG shows clamp(1 - {k:.3g} (1 - A), 0, 1), the EXR A itself")
    return EXIT_OK


def _demo_radius(scene: str) -> float:
    """The radius of ``scene``'s committed truths (what the benchmark uses), else :data:`DEMO_RADIUS`."""
    root = data_dir()
    f = None if root is None or scene == "synthetic" else root / scene / "converged_b30.json"
    if f is not None and f.is_file():
        try:
            return float(json.loads(f.read_text(encoding="utf-8"))["radius"])
        except (ValueError, KeyError, TypeError, OSError):
            pass
    return SEED_SCALE_RADIUS if scene in SEED_SCALE_SCENES else DEMO_RADIUS


def _png_contrast(value, params) -> float:
    """The demo PNG's display contrast: ``value``, else the SDK's ``1.4 / (1 - sin bias)`` (or 1, see --help)."""
    if value is not None:
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"--png-contrast must be a finite number > 0, got {value}")
        return float(value)
    if params.contrast != 1.0:
        return 1.0
    return SDK_HOST_CONTRAST / (1.0 - math.sin(math.radians(params.angle_bias_deg)))


# =============================================================================================
# hbao-ref compare (moved from hbao_ref.comparison, issue 17; re-exported there)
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
            rep = compare_files(args.candidate, reference_path=args.reference, **kw)
        if args.json_out:
            _write_json(args.json_out, rep.to_dict())
    return rep


def _write_json(path, obj):

    text = json.dumps(obj, indent=2) + "\n"

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    _atomic_write(path, write, "JSON report")


def cmd_compare(args) -> int:
    return run_compare(args)


def cmd_batch(args) -> int:
    from .batch import cmd_batch as run

    return run(args)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if text else type(e).__name__


def main(argv=None) -> int:
    """Run the command line; returns the exit code (see the module docstring). Never raises."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version (0) and usage errors (2, one line: _Parser.error)
        return e.code if isinstance(e.code, int) else EXIT_BAD_INPUT
    if args.command is None:
        print("hbao-ref: error: a command is required: ao, demo or compare (see hbao-ref --help)", file=sys.stderr)
        return EXIT_BAD_INPUT
    commands = {"ao": cmd_ao, "demo": cmd_demo, "compare": cmd_compare, "batch": cmd_batch}
    where = f"hbao-ref {args.command}"
    try:
        return commands[args.command](args)
    except (CLIError, ValueError) as e:  # io.InputError is a ValueError
        print(f"{where}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print(f"{where}: error: not enough memory for this image (try --resolution half or --float32)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:  # the operating system refused a file (its name is in the message)
        print(f"{where}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # a bug: never exit 1 (reserved for compare), never a traceback unless asked
        if os.environ.get("HBAO_REF_TRACEBACK"):
            import traceback

            traceback.print_exc()
        print(f"{where}: internal error: {type(e).__name__}: {_one_line(e)[:300]} "
              "(a bug; HBAO_REF_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
