"""The ``hbao-ref`` command line (also ``python -m hbao_ref``).

Subcommands:

* ``hbao-ref ao``      depth (+ normals) EXR in, AO EXR (+ PNG) out;
* ``hbao-ref demo``    the whole pipeline on a bundled scene;
* ``hbao-ref compare`` a port's output against the reference, with an exit code.

Exit codes: 0 success (compare: within tolerance), 1 compare beyond tolerance,
2 bad input (one line on standard error naming the file, channel or
parameter; no traceback, no output file). Conventions: docs/conventions.md;
file formats: docs/io.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .params import BORDERS, FALLOFFS, NOISE, OFFSCREEN, BlurParams, HBAOParams
from .scenes import SCENES, data_dir, load_scene  # noqa: F401  (re-exported: hbao_ref.cli.load_scene)

EXIT_OK, EXIT_BEYOND, EXIT_BAD_INPUT = 0, 1, 2


#: AO radius of ``hbao-ref demo`` unless given: the bundled scenes are about 2 eye-space units deep.
DEMO_RADIUS = 0.5


class CLIError(ValueError):
    """Bad command-line input (exit code 2)."""


# ----------------------------------------------------------------------------- arguments

def _add_estimator_args(p: argparse.ArgumentParser):
    from .params import ANGLE_BIAS_MODES, PRESETS, SNAPPINGS, STEP_COUNTS, TANGENTS

    d = HBAOParams()
    g = p.add_argument_group("estimator (HBAOParams; docs/algorithm.md)")
    g.add_argument("--params", metavar="JSON", help="HBAOParams JSON file; the options below override its fields")
    g.add_argument("--preset", choices=tuple(PRESETS),
                   help="a port's settings (docs/porting.md, 'Presets'); the options below override them "
                        "(not with --params)")
    g.add_argument("--radius", type=float, help=f"eye-space AO radius R, depth units (default {d.radius})")
    g.add_argument("--directions", type=int, help=f"directions per pixel (default {d.directions})")
    g.add_argument("--steps", type=int, help=f"samples per direction (default {d.steps})")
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
    g.add_argument("--noise-size", type=int, help=f"noise tile size (default {d.noise_size})")
    g.add_argument("--seed", type=int, help=f"noise seed (default {d.seed})")
    g.add_argument("--background-depth", type=float,
                   help="depth at or beyond which a pixel is background (default inf)")


def _add_blur_args(p: argparse.ArgumentParser):
    d = BlurParams()
    g = p.add_argument_group("blur (BlurParams; docs/algorithm.md)")
    g.add_argument("--blur-params", metavar="JSON", help="BlurParams JSON file; the options below override it")
    g.add_argument("--no-blur", action="store_true", help="skip the cross bilateral blur")
    g.add_argument("--blur-radius", dest="radius_px", type=int,
                   help=f"kernel radius in pixels (default {d.radius_px}: 15x15)")
    g.add_argument("--sigma-spatial", type=float, help="spatial sigma, pixels (default (radius+1)/2)")
    g.add_argument("--sigma-range", type=float, help=f"range sigma (default {d.sigma_range})")
    g.add_argument("--range-mode", choices=("relative", "absolute"),
                   help=f"sigma-range relative to the centre depth, or in depth units (default {d.range_mode})")
    g.add_argument("--exact-blur", action="store_true", help="exact 2-D filter instead of X then Y")
    g.add_argument("--border", choices=BORDERS, help=f"taps outside the image (default {d.border})")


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
    g.add_argument("--workers", type=int, help="threads (default: number of CPUs); the result does not depend on it")
    g.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hbao-ref",
        description="Reference horizon-based ambient occlusion (HBAO). Output is accessibility in [0, 1], "
                    "1 = unoccluded (docs/conventions.md).",
        epilog="Exit codes: 0 ok, 1 compare beyond tolerance, 2 bad input.")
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
        "Run estimator + blur on a bundled scene (data/) and write OUTDIR/<scene>_ao.exr and .png. "
        f"'synthetic' is generated and needs no files. The radius defaults to {DEMO_RADIUS} (the bundled "
        "scenes are about 2 units deep)."))
    demo.add_argument("--scene", choices=SCENES, default="bunny", help="bundled scene (default bunny)")
    demo.add_argument("-o", "--outdir", default="out", help="output directory (default ./out)")
    _add_estimator_args(demo)
    _add_blur_args(demo)
    _add_run_args(demo)

    cmp_ = sub.add_parser("compare", help="compare a port's AO with the reference", description=(
        "Compare a candidate AO EXR with a reference EXR (or with the reference recomputed from inputs). "
        "Exit 0 within tolerance, 1 beyond, 2 on bad input. Tolerances: docs/tolerances.md."))
    from .comparison import add_compare_arguments

    add_compare_arguments(cmp_)
    return p


# ----------------------------------------------------------------------------- helpers

def _params_from_args(args) -> HBAOParams:
    base = {}
    preset = getattr(args, "preset", None)
    if getattr(args, "params", None):
        if preset:
            raise CLIError("--preset and --params cannot be combined: a params file sets every field")
        base = _read_json(args.params, "--params")
    over = {k: getattr(args, k) for k in ("radius", "directions", "steps", "angle_bias_deg", "falloff",
                                           "max_radius_px", "offscreen", "noise", "noise_size", "seed",
                                           "background_depth", "angle_bias_mode", "tangent", "snapping",
                                           "step_count", "sky_depth", "contrast") if getattr(args, k, None) is not None}
    try:
        if preset:
            return HBAOParams.preset(preset, **over)
        p = HBAOParams.from_dict(base) if base else HBAOParams()
        return p.replace(**over)
    except ValueError as e:
        raise CLIError(f"estimator parameter: {e}") from None


def _blur_from_args(args) -> BlurParams | None:
    if args.no_blur:
        return None
    base = {}
    if getattr(args, "blur_params", None):
        base = _read_json(args.blur_params, "--blur-params")
    b = BlurParams.from_dict(base) if base else BlurParams()
    over = {k: getattr(args, k) for k in ("radius_px", "sigma_spatial", "sigma_range", "range_mode", "border")
            if getattr(args, k, None) is not None}
    if args.exact_blur:
        over["separable"] = False
    try:
        return b.replace(**over)
    except ValueError as e:
        raise CLIError(f"blur parameter: {e}") from None


def _read_json(path, what):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise CLIError(f"{what}: file not found: {path}") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CLIError(f"{what}: cannot read JSON from {path}: {e}") from None


def _check_output(path, what):
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise CLIError(f"{what}: output directory does not exist: {parent}")
    if Path(path).is_dir():
        raise CLIError(f"{what}: is a directory: {path}")


def _dtype(args):
    return np.float32 if args.float32 else np.float64


def _compute_and_write(depth, cam, normals, params, blur, args, out_exr, out_png, dump_dir=None):
    from .io import write_ao_exr, write_png
    from .pipeline import render

    stages = None
    result = render(depth, cam, params, normals=normals, blur=blur, resolution=args.resolution, dtype=_dtype(args),
                    workers=args.workers, return_stages=dump_dir is not None, progress=not args.quiet)
    if dump_dir is not None:
        ao, stages = result
    else:
        ao = result
    write_ao_exr(out_exr, ao)
    if out_png:
        write_png(out_png, np.clip(ao, 0, 1))
    if stages is not None:
        from .stages_io import write_stages

        # the switches tell compare_stages which stages can change the AO (docs/tolerances.md)
        write_stages(dump_dir, stages, meta={"params": params.to_dict(),
                                             "normals": "given" if normals is not None else "reconstructed"})
    return ao


def _summary(args, ao, depth, outputs):
    if args.quiet:
        return
    fg = np.isfinite(depth) & (depth > 0)
    mean = float(ao[fg].mean()) if fg.any() else 1.0
    print(f"hbao-ref: {ao.shape[1]}x{ao.shape[0]} px, mean accessibility {mean:.4f} over {int(fg.sum())} "
          f"foreground px; wrote {', '.join(map(str, outputs))}")


# ----------------------------------------------------------------------------- commands

def cmd_ao(args) -> int:
    from .camera import Camera
    from .io import _exr_names_quiet, find_normal_channels, load_camera, parse_spec, read_depth, read_image, read_normals

    _check_output(args.output, "--output")
    if args.png:
        _check_output(args.png, "--png")
    if args.dump_stages and not Path(args.dump_stages).parent.resolve().is_dir():
        raise CLIError(f"--dump-stages: parent directory does not exist: {args.dump_stages}")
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
                except ValueError:
                    spec = None
        if spec is not None:
            encoding = encoding or "eye_gl"
            c2w = None
            if encoding.endswith("world"):
                c2w = camfile.camera_to_world if camfile is not None else None
                if c2w is None:
                    raise CLIError(f"normals in {spec} are world-space ({encoding}): "
                                   "give --camera with a camera_to_world matrix")
            normals = read_normals(spec, depth=depth, camera=cam, encoding=encoding, camera_to_world=c2w)
    ao = _compute_and_write(depth, cam, normals, params, blur, args, args.output, args.png, args.dump_stages)
    _summary(args, ao, depth, [p for p in (args.output, args.png, args.dump_stages) if p])
    return EXIT_OK


def cmd_demo(args) -> int:
    out = Path(args.outdir)
    if out.exists() and not out.is_dir():
        raise CLIError(f"--outdir: not a directory: {out}")
    params = _params_from_args(args)
    if args.radius is None and not getattr(args, "params", None):
        params = params.replace(radius=DEMO_RADIUS)
    blur = _blur_from_args(args)
    depth, cam, normals = load_scene(args.scene)
    out.mkdir(parents=True, exist_ok=True)
    exr, png = out / f"{args.scene}_ao.exr", out / f"{args.scene}_ao.png"
    ao = _compute_and_write(depth, cam, normals, params, blur, args, exr, png)
    _summary(args, ao, depth, [exr, png])
    return EXIT_OK


def cmd_compare(args) -> int:
    from .comparison import run_compare

    return run_compare(args)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    commands = {"ao": cmd_ao, "demo": cmd_demo, "compare": cmd_compare}
    try:
        return commands[args.command](args)
    except (CLIError, ValueError) as e:  # io.InputError is a ValueError
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"hbao-ref {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print(f"hbao-ref {args.command}: error: not enough memory for this image "
              "(try --resolution half or --float32)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"hbao-ref {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
